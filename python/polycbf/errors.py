"""Errors raised by the client.

Every failure is a :class:`PolycbfError` with the server's machine-readable ``code``
(``"unknown_map"``, ``"bad_polygon"``, ...) and its ``message``, which names the
offending field. The client adds three codes of its own:

- ``"no_reply"`` (:class:`NoReplyError`): nobody answered within the timeout: no server
  at the endpoint, another key prefix, or a server too slow to answer in time;
- ``"bad_reply"``: a reply that is not a well-formed polycbf message;
- ``"bad_key"`` and ``"non_finite"`` are also raised *before* sending, for a map or robot
  name that cannot be a key chunk and for a NaN or infinite number (JSON cannot carry
  one), with the same messages the server would give.

An outcome of the filter is not an error: a ``relaxed`` or ``infeasible`` solve comes
back as :attr:`FilterReply.status`.
"""

from __future__ import annotations

__all__ = ["PolycbfError", "NoReplyError"]


class PolycbfError(Exception):
    """A request the service refused, or a reply that never came or does not decode.

    ``code`` is the server's code exactly as sent (see docs/protocol.md's errors), or one
    of the client's own (``no_reply``, ``bad_reply``); ``message`` says what and which
    field.
    """

    def __init__(self, code: str, message: str) -> None:
        super().__init__(code, message)
        self.code = code
        self.message = message

    def __str__(self) -> str:
        return f"{self.code}: {self.message}"

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.code!r}, {self.message!r})"

    def __eq__(self, other: object) -> bool:
        return (
            type(other) is type(self)
            and self.code == other.code  # type: ignore[attr-defined]
            and self.message == other.message  # type: ignore[attr-defined]
        )

    def __hash__(self) -> int:
        return hash((type(self), self.code, self.message))


class NoReplyError(PolycbfError):
    """No reply within the timeout (code ``"no_reply"``).

    Zenoh ends a query that no queryable matches with zero replies and no error; this
    client turns that, and a query that timed out, into this exception rather than
    returning nothing.
    """

    def __init__(self, message: str) -> None:
        super().__init__("no_reply", message)

    def __reduce__(self):  # pickling: the constructor takes the message alone
        return (type(self), (self.message,))
