"""Key expressions of the service, built in one place (mirrors ``proto/src/keys.rs``).

| key | what |
|---|---|
| ``{prefix}/maps/{map}`` | get a map |
| ``{prefix}/admin/maps/{map}`` | update a map (the payload says how) |
| ``{prefix}/filter/{map}/{robot}`` | one robot's filter request |
| ``{prefix}/batch/{map}`` | many robots in one request |
| ``{prefix}/fleet/{map}`` | the robots and agents the service sees on a map |
| ``{prefix}/agents/{map}/{agent}`` | put: a moving agent's latest sample |
| ``{prefix}/status`` | server health |
"""

from __future__ import annotations

import json
import re

from .errors import PolycbfError

__all__ = ["DEFAULT_PREFIX", "MAX_NAME_LEN", "Keys", "check_name"]

#: The server's default prefix.
DEFAULT_PREFIX = "polycbf"
#: Characters in a map, robot or agent name.
MAX_NAME_LEN = 128

_NAME = re.compile(r"[A-Za-z0-9_.\-]{1,%d}" % MAX_NAME_LEN)


def check_name(what: str, name: str) -> str:
    """``name`` if it can be one key chunk, else ``PolycbfError("bad_key", ...)``.

    A map, robot or agent name is 1 to 128 characters from ``[A-Za-z0-9_.-]``; anything else
    (a ``/``, a wildcard, a space) would address another key or none, so it is refused
    before sending, with the server's message.
    """
    if not isinstance(name, str):
        raise TypeError(f"a {what} name must be a string, got {name!r}")
    if _NAME.fullmatch(name) is None:
        raise PolycbfError(
            "bad_key",
            f"{what} name {json.dumps(name)} must be 1 to {MAX_NAME_LEN} characters "
            "from [A-Za-z0-9_.-]",
        )
    return name


class Keys:
    """The service's keys under one prefix (one or more chunks; a trailing ``/`` is
    ignored)."""

    def __init__(self, prefix: str = DEFAULT_PREFIX) -> None:
        self.prefix = prefix.rstrip("/")

    def map(self, map: str) -> str:
        """``{prefix}/maps/{map}``: where a map is read."""
        return f"{self.prefix}/maps/{check_name('map', map)}"

    def map_write(self, map: str) -> str:
        """``{prefix}/admin/maps/{map}``: where a map is written."""
        return f"{self.prefix}/admin/maps/{check_name('map', map)}"

    def filter(self, map: str, robot: str) -> str:
        """``{prefix}/filter/{map}/{robot}``."""
        return f"{self.prefix}/filter/{check_name('map', map)}/{check_name('robot', robot)}"

    def batch(self, map: str) -> str:
        """``{prefix}/batch/{map}``."""
        return f"{self.prefix}/batch/{check_name('map', map)}"

    def fleet(self, map: str) -> str:
        """``{prefix}/fleet/{map}``."""
        return f"{self.prefix}/fleet/{check_name('map', map)}"

    def agent(self, map: str, agent: str) -> str:
        """``{prefix}/agents/{map}/{agent}``: where an agent's samples are put."""
        return f"{self.prefix}/agents/{check_name('map', map)}/{check_name('agent', agent)}"

    def agents(self) -> str:
        """``{prefix}/agents/*/*``: every agent sample, the key the server subscribes to."""
        return f"{self.prefix}/agents/*/*"

    def status(self) -> str:
        """``{prefix}/status``."""
        return f"{self.prefix}/status"
