"""`filter`: barrier values against `polycbf sdf`, the filter's own guarantees, numpy input."""

from __future__ import annotations

import json
import math
import random
import subprocess

import pytest

from polycbf import FilterReply, Params
from support import TRIANGLE, binary, square

#: Absolute tolerance between the service and `polycbf sdf`: both run the same f64 code on
#: the same input and JSON carries f64 exactly (shortest round-trip form), so anything
#: beyond rounding-level differences (~1e-15) is a real discrepancy.
SDF_TOL = 1e-9
#: The QP's constraints and bounds hold to solver precision; 1e-9 leaves ample room.
QP_TOL = 1e-9

HEXAGON = [[0.5 * math.cos(k * math.pi / 3), 0.3 * math.sin(k * math.pi / 3)] for k in range(6)]
OBSTACLES = [
    ("square", square(0.0, 0.0, 0.5)),
    ("pentagon", [[-1.2, 2.6], [1.0, 2.2], [1.9, 4.0], [0.4, 5.6], [-1.4, 4.6]]),
    ("sliver", [[3.0, -1.0], [5.0, -0.8], [3.2, -0.6]]),
    ("tilted", [[4.0, 3.0], [5.0, 4.0], [4.3, 4.7], [3.3, 3.7]]),
]
# gamma this small makes the skipping horizon (|p'|max + r |θ'|max + ε) / γ thousands of
# metres: every obstacle is evaluated, so every barrier can be compared. The robots of these
# tests share the map; peers off keeps each one's barriers to the obstacles (see test_fleet).
PARAMS = {"gamma": 1e-3, "d_safe": 0.1, "peers": False}

# (model, state dimension, how a pose (x, y, θ) and a speed make a state)
MODELS = {
    "single_integrator": lambda x, y, th, v: [x, y],
    "unicycle": lambda x, y, th, v: [x, y, th, v],
    "kinematic_unicycle": lambda x, y, th, v: [x, y, th],
}


def poses(seed: int, n: int):
    """``n`` seeded poses over the obstacles' area, and one at each obstacle's first vertex
    (overlapping, so that sd < 0 is covered)."""
    rng = random.Random(seed)
    out = [
        (rng.uniform(-2, 6), rng.uniform(-2, 6.5), rng.uniform(-math.pi, math.pi)) for _ in range(n)
    ]
    out += [(v[0][0], v[0][1], 0.4 * k) for k, (_, v) in enumerate(OBSTACLES)]
    return out


def sdf(cases):
    """`polycbf sdf` on every case, one JSON line each."""
    lines = "".join(json.dumps(c) + "\n" for c in cases)
    run = subprocess.run(
        [binary("POLYCBF_BIN"), "sdf"], input=lines, capture_output=True, text=True, timeout=60
    )
    assert run.returncode == 0, run.stderr + run.stdout
    answers = [json.loads(line) for line in run.stdout.splitlines()]
    assert len(answers) == len(cases)
    return answers


@pytest.fixture(scope="module")
def obstacle_map(client):
    name = "sdf-check"
    client.put_map(name, OBSTACLES, shapes={"tri": TRIANGLE, "hex": HEXAGON})
    return name


def close(a, b, tol=SDF_TOL):
    return len(a) == len(b) and all(abs(x - y) <= tol for x, y in zip(a, b))


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("shape", ["tri", "hex"])
def test_barriers_equal_polycbf_sdf(client, obstacle_map, model, shape):
    robot = TRIANGLE if shape == "tri" else HEXAGON
    speed = 0.7
    replies, cases = [], []
    seed = sorted(MODELS).index(model) * 10 + len(shape)  # fixed per case
    # A robot of its own for each pose: one robot does not jump between them.
    for k, (x, y, theta) in enumerate(poses(seed=seed, n=12)):
        if model == "single_integrator":
            theta = 0.0  # pure translation at heading 0
        state = MODELS[model](x, y, theta, speed)
        reply = client.filter(obstacle_map, f"{shape}-{model}-{k}", shape, model, state, [0.0, 0.0], PARAMS)
        kinds_ids = [(b.kind, b.id) for b in reply.barriers]
        assert kinds_ids == [("obstacle", o) for o, _ in OBSTACLES], "none skipped"
        replies.append((state, reply))
        cases += [{"robot": robot, "pose": [x, y, theta], "obstacle": v} for _, v in OBSTACLES]
    answers = iter(sdf(cases))
    signs = set()
    for state, reply in replies:
        for b in reply.barriers:
            want = next(answers)
            signs.add(want["sd"] > 0)
            g = want["grad"]  # ∂sd/∂(x, y, θ)
            assert abs(b.sd - want["sd"]) <= SDF_TOL, (state, b, want)
            assert abs(b.h - (want["sd"] - PARAMS["d_safe"])) <= SDF_TOL
            assert close(b.z, want["z"]), (b.z, want["z"])
            if model == "single_integrator":
                grad, lf, lg = g[:2], 0.0, g[:2]
            elif model == "unicycle":
                th, v = state[2], state[3]
                grad, lf, lg = (
                    g + [0.0],
                    v * (math.cos(th) * g[0] + math.sin(th) * g[1]),
                    [g[2], 0.0],
                )
            else:
                th = state[2]
                grad, lf, lg = g, 0.0, [math.cos(th) * g[0] + math.sin(th) * g[1], g[2]]
            assert close(b.grad, grad), (b.grad, grad)
            assert abs(b.lf_h - lf) <= SDF_TOL and close(b.lg_h, lg), (b, lf, lg)
    assert signs == {True, False}, "both disjoint and overlapping pairs were checked"


@pytest.mark.parametrize("model", MODELS)
def test_the_filter_meets_every_constraint_within_the_bounds(client, obstacle_map, model):
    # The first-order constraint, as checked below (the unicycle defaults to the high order).
    params = {
        "gamma": 2.0,
        "epsilon": 0.01,
        "u_min": [-1.0, -1.5],
        "u_max": [1.0, 1.5],
        "order": "first",
        "peers": False,
    }
    rng = random.Random(7)
    statuses = set()
    for k, (x, y, theta) in enumerate(poses(seed=11, n=25)):
        state = MODELS[model](x, y, theta, 0.5)
        u_nom = [rng.uniform(-3, 3), rng.uniform(-3, 3)]
        reply = client.filter(obstacle_map, f"{model}-{k}", "tri", model, state, u_nom, params)
        statuses.add(reply.status)
        assert all(
            lo - QP_TOL <= u <= hi + QP_TOL
            for u, lo, hi in zip(reply.u, params["u_min"], params["u_max"])
        )
        if reply.status == "optimal":
            assert reply.violation == 0.0
            for b in reply.barriers:
                lhs = b.lf_h + sum(g * u for g, u in zip(b.lg_h, reply.u)) + params["gamma"] * b.h
                assert lhs >= params["epsilon"] - QP_TOL, (state, b, reply.u)
        else:
            assert reply.status in ("relaxed", "infeasible")
    assert "optimal" in statuses


def test_far_from_everything_u_is_u_nom(client, obstacle_map):
    reply = client.filter(obstacle_map, "r3", "tri", "single_integrator", [50.0, 50.0], [0.3, -0.2])
    assert isinstance(reply, FilterReply)
    assert (reply.status, reply.barriers, reply.min_h, reply.violation) == (
        "optimal",
        (),
        math.inf,
        0.0,
    )
    # The QP returns u_nom only to rounding (0.29999999999999993 for 0.3).
    assert close(reply.u, (0.3, -0.2), tol=1e-12)


def test_map_defaults_apply_and_request_params_override_them(client, name):
    client.put_map(name, [("box", square(1.0, 0.0, 0.5))], defaults={"d_safe": 0.2, "gamma": 1e-3})
    at = ([0.0, 0.0], [0.0, 0.0])
    by_default = client.filter(name, "r", TRIANGLE, "single_integrator", *at)
    overridden = client.filter(
        name, "r", TRIANGLE, "single_integrator", *at, params=Params(d_safe=0.0)
    )
    (b1,), (b2,) = by_default.barriers, overridden.barriers
    assert b1.sd == b2.sd and abs(b1.h - (b1.sd - 0.2)) < 1e-12 and b2.h == b2.sd


def test_numpy_input_gives_the_same_reply_as_lists(client, obstacle_map):
    np = pytest.importorskip("numpy")
    kwargs = dict(model="unicycle", state=[0.9, 0.8, 0.3, 0.5], u_nom=[0.5, -1.0])
    params = {"gamma": 0.5, "u_min": [-2.0, -3.0], "u_max": [2.0, 3.0], "peers": False}
    want = client.filter(obstacle_map, "r", TRIANGLE, params=params, **kwargs)
    got = client.filter(
        obstacle_map,
        "r",
        np.array(TRIANGLE),
        "unicycle",
        np.array(kwargs["state"]),
        np.array(kwargs["u_nom"], dtype=np.float32).astype(np.float64),
        Params(
            gamma=np.float64(0.5),
            u_min=np.array([-2.0, -3.0]),
            u_max=np.array([2, 3]),
            peers=False,
        ),
    )
    assert (got.u, got.barriers) == (want.u, want.barriers)
    # numpy vertices for maps and shapes too.
    ack = client.put_map(
        "numpy-map", [("box", np.array(square(1, 0, 0.5)))], shapes={"tri": np.array(TRIANGLE)}
    )
    assert ack.obstacles == 1
    assert client.get_map("numpy-map").shapes["tri"] == tuple(tuple(v) for v in TRIANGLE)
