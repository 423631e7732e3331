"""The README's Python examples and the paper's Case I example run against the server."""

from __future__ import annotations

import re
import subprocess
import sys

from support import REPO

README = REPO / "README.md"
EXAMPLE = REPO / "python" / "examples" / "paper_case1.py"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def readme_python_blocks() -> list:
    """The ```python blocks of `## Python`."""
    text = README.read_text()
    section = text[text.index("\n## Python\n") :]
    section = section[: section.index("\n## ", 1)]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def readme_python_block() -> str:
    """The first ```python block after `## Python`."""
    return readme_python_blocks()[0]


def run_python(args, timeout=60):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, timeout=timeout)


def test_the_python_section_comes_right_before_measured():
    text = README.read_text()
    assert text.index("\n## Python\n") < text.index("\n## Measured\n")
    between = text[text.index("\n## Python\n") + 1 : text.index("\n## Measured\n")]
    assert "\n## " not in between


def test_the_readme_example_runs(server):
    code = readme_python_block()
    assert DEFAULT_ENDPOINT in code
    run = run_python(["-c", code.replace(DEFAULT_ENDPOINT, server.endpoint)])
    assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    u = re.fullmatch(r"u = \((\S+), (\S+)\) optimal", lines[0])
    h = re.fullmatch(r"obstacle box h = (\S+) grad = \((\S+), (\S+)\)", lines[1])
    assert u and h and len(lines) == 2, lines
    # The box's face is 0.4 m ahead (h = 0.3 with d_safe 0.1); gamma 2 holds vx to 0.6.
    # 1e-9: the service's values are exact to a few ulps.
    got = [float(v) for v in (*u.groups(), *h.groups())]
    assert all(abs(a - b) <= 1e-9 for a, b in zip(got, [0.6, 0.0, 0.3, -1.0, 0.0])), got


def test_the_readme_agent_example_runs_after_the_first(server):
    first, agent = readme_python_blocks()
    assert DEFAULT_ENDPOINT in agent
    for code in (first, agent):
        run = run_python(["-c", code.replace(DEFAULT_ENDPOINT, server.endpoint)])
        assert run.returncode == 0, run.stderr
    lines = run.stdout.splitlines()
    assert lines == [
        "[('agent', 'person-3'), ('obstacle', 'box')]",
        "['r1'] ['person-3']",
    ], lines


def check_case1_output(run) -> None:
    assert run.returncode == 0, run.stdout + run.stderr
    reached = re.search(r"^reached goal: (\d+\.\d+) s$", run.stdout, re.M)
    min_h = re.search(r"^min h: (-?\d+\.\d+) m", run.stdout, re.M)
    assert reached and min_h, run.stdout
    assert 0 < float(reached.group(1)) < 20.0  # the scenario's t_max
    assert float(min_h.group(1)) >= 0.0  # printed to 0.1 mm; the script checks h >= -1e-6
    assert "FAILED" not in run.stdout


def test_paper_case1_reaches_the_goal_safely(server):
    run = run_python([str(EXAMPLE), "--connect", server.endpoint, "--no-plot"])
    check_case1_output(run)
    assert "plot:" not in run.stdout


def test_paper_case1_plots_when_matplotlib_is_there(server, tmp_path):
    out = tmp_path / "case1.png"
    run = run_python([str(EXAMPLE), "--connect", server.endpoint, "--out", str(out)])
    check_case1_output(run)
    try:
        import matplotlib  # noqa: F401 - only whether it imports
    except ImportError:
        # The test extra leaves matplotlib out: the run still succeeds, without a plot.
        assert "plot: skipped" in run.stdout and not out.exists()
        return
    assert f"plot: {out}" in run.stdout
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_paper_case1_fails_without_a_server():
    from support import free_port

    run = run_python(
        [str(EXAMPLE), "--connect", f"tcp/127.0.0.1:{free_port()}", "--no-plot", "--timeout", "0.5"]
    )
    assert run.returncode == 2
    assert "no_reply" in run.stderr
