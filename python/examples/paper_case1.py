"""The paper's Case I as a closed loop through the polycbf service.

A triangular single-integrator robot (state ``[x, y]``, input ``[vx, vy]``) drives from
``x0`` to ``goal`` past one pentagonal obstacle that blocks the straight line, all taken
from ``scenarios/paper/case1.json``. The script stores the obstacle map (with the robot's
shape and the scenario's CBF parameters as the map's defaults), then every 10 ms tick:

1. computes a nominal go-to-goal velocity, proportional to the error and scaled down to
   fit the scenario's input bounds (direction kept);
2. asks the service for the safety-filtered input ``u``;
3. integrates ``x += u * dt`` (exact for a single integrator holding ``u``);

until the robot is within ``--tolerance`` of the goal or the scenario's ``t_max``. It
prints the least ``h`` seen and the time to goal, saves a plot when matplotlib is
importable, and exits non-zero if the goal was not reached or any ``h < -1e-6``.

The paper's run (``polycbf sim``) uses the CLF-CBF-QP; this one the service's safety filter
over a proportional nominal, so its time to goal and margin differ from the table in
docs/benchmarks.md.

    python python/examples/paper_case1.py --connect tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import os
import json
import math
import sys
import time
from pathlib import Path
from typing import List, Optional, Sequence

from polycbf import Client, Params, PolycbfError

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "paper" / "case1.json"
MAP = "paper-case1"
# One id per run: the service holds a robot's state to its live entry, so a second run
# started within the map's fleet TTL under the same id would be refused as implausible.
ROBOT = f"case1-{os.getpid()}"
DT = 0.01  # s, the simulator's tick
GAIN = 1.5  # 1/s, of the nominal velocity k (goal - x)
H_TOLERANCE = -1e-6  # m: any h below this is a violation


def nominal(x: Sequence[float], goal: Sequence[float], u_min, u_max) -> List[float]:
    """``k (goal − x)``, scaled down (direction kept) to fit ``u_min <= u <= u_max``."""
    u = [GAIN * (g - xi) for g, xi in zip(goal, x)]
    # Each entry's share of its bound; the largest over 1 says how much to scale down.
    share = [
        ui / hi if ui > 0 else ui / lo if ui < 0 else 0.0 for ui, lo, hi in zip(u, u_min, u_max)
    ]
    scale = max(1.0, *share)
    return [ui / scale for ui in u]


def run(args: argparse.Namespace) -> int:
    scenario = json.loads(Path(args.scenario).read_text())
    if scenario["model"] != "single_integrator":
        raise SystemExit(f"{args.scenario}: expected a single_integrator scenario")
    # The service's parameters, as the map's defaults (the scenario may hold others).
    cbf = {k: v for k, v in scenario["cbf"].items() if k in Params.__dataclass_fields__}
    goal = scenario["goal"]
    x = [float(v) for v in scenario["x0"]]

    ts: List[float] = []
    xs: List[List[float]] = [list(x)]
    hs: List[float] = []  # least h per tick, nan when every obstacle was skipped
    statuses: dict = {}
    round_trips: List[float] = []
    reached_at: Optional[float] = None

    with Client(args.connect, timeout=args.timeout) as client:
        ack = client.put_map(
            MAP,
            [(o["id"], o["vertices"]) for o in scenario["obstacles"]],
            # The paper's case is one robot among obstacles: no peers to meet.
            defaults={**cbf, "peers": False},
            shapes={"robot": scenario["robot"]},
        )
        print(f"map {ack.map!r} version {ack.version}: {ack.obstacles} obstacle(s)")
        steps = int(round(scenario["t_max"] / DT))
        for k in range(steps):
            t = k * DT
            if math.dist(x, goal) < args.tolerance:
                reached_at = t
                break
            u_nom = nominal(x, goal, cbf["u_min"], cbf["u_max"])
            start = time.perf_counter()
            reply = client.filter(MAP, ROBOT, "robot", "single_integrator", x, u_nom)
            round_trips.append(time.perf_counter() - start)
            statuses[reply.status] = statuses.get(reply.status, 0) + 1
            ts.append(t)
            hs.append(reply.min_h if reply.barriers else math.nan)
            x = [xi + ui * DT for xi, ui in zip(x, reply.u)]
            xs.append(list(x))

    evaluated = [(h, t) for h, t in zip(hs, ts) if not math.isnan(h)]
    min_h, min_h_t = min(evaluated) if evaluated else (math.inf, math.nan)
    if reached_at is not None:
        print(f"reached goal: {reached_at:.2f} s")
    else:
        print(f"reached goal: no, {math.dist(x, goal):.3f} m short after {scenario['t_max']} s")
    print(f"min h: {min_h:.4f} m at t = {min_h_t:.2f} s")
    print("ticks: " + ", ".join(f"{n} {s}" for s, n in sorted(statuses.items())))
    if round_trips:
        rt = sorted(round_trips)
        p50, p99 = rt[len(rt) // 2], rt[min(len(rt) - 1, int(0.99 * len(rt)))]
        print(f"filter round trip p50 / p99: {p50 * 1e3:.2f} / {p99 * 1e3:.2f} ms")

    if not args.no_plot:
        plot(args.out, scenario, xs, ts, hs)

    ok = reached_at is not None and min_h >= H_TOLERANCE
    if not ok:
        print("FAILED: " + ("goal not reached" if reached_at is None else f"h = {min_h} < 0"))
    return 0 if ok else 1


def plot(out: str, scenario: dict, xs, ts, hs) -> None:
    """Trajectory with robot outlines over the obstacles, and h over time."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("plot: skipped (matplotlib is not installed; pip install polycbf[plot])")
        return
    fig, (ws, hp) = plt.subplots(1, 2, figsize=(12, 5.5))
    for o in scenario["obstacles"]:
        ws.fill(*zip(*o["vertices"]), color="0.6", label=o["id"])
    every = max(1, int(0.25 / DT))
    for k in range(0, len(xs), every):
        px, py = xs[k]
        body = [(px + vx, py + vy) for vx, vy in scenario["robot"]]
        ws.fill(*zip(*body), fill=False, edgecolor="tab:blue", linewidth=0.8)
    ws.plot(*zip(*xs), color="tab:red", linewidth=1.2, label="trajectory")
    ws.plot(*scenario["x0"], "ko", label="start")
    ws.plot(*scenario["goal"], "k*", markersize=12, label="goal")
    ws.set_aspect("equal")
    ws.set_xlabel("x (m)")
    ws.set_ylabel("y (m)")
    ws.set_title(scenario.get("name", "Case I"))
    ws.legend(loc="lower right")
    hp.plot(ts, hs, color="tab:blue", label="min h over evaluated obstacles")
    hp.axhline(0.0, color="k", linewidth=0.8)
    if ts:
        hp.set_xlim(0.0, ts[-1])
    hp.set_xlabel("t (s)")
    hp.set_ylabel("h = sd - d_safe (m)")
    hp.set_title("barrier (gaps: obstacle too far to matter, skipped)")
    hp.legend()
    fig.tight_layout()
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"plot: {path}")


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="server endpoint")
    parser.add_argument("--out", default="out/paper_case1.png", help="where to save the plot")
    parser.add_argument("--no-plot", action="store_true", help="do not plot")
    parser.add_argument("--scenario", default=str(SCENARIO), help="scenario file (Case I)")
    parser.add_argument("--tolerance", type=float, default=0.05, help="goal tolerance, m")
    parser.add_argument("--timeout", type=float, default=5.0, help="per request, s")
    args = parser.parse_args(argv)
    try:
        return run(args)
    except PolycbfError as e:
        print(f"paper_case1: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
