"""Maps in 3D (protocol version 9): put and read back, edited, and refused where a
vertex is of the other dimension than the map's."""

from __future__ import annotations

import pytest

from polycbf import MapAck, Obstacle, PolycbfError
from support import TRIANGLE, square


def cuboid(lo, hi) -> list:
    """The box between corners ``lo`` and ``hi``: its eight corners."""
    return [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]


PILLAR = cuboid((1, 1, 0), (1.5, 1.5, 4))
SHELF = cuboid((3, 0, 2), (5, 1, 2.2))
DRONE = cuboid((-0.3, -0.3, -0.1), (0.3, 0.3, 0.1))


def as_floats(vertices) -> tuple:
    return tuple(tuple(float(c) for c in v) for v in vertices)


def refusal(call) -> PolycbfError:
    with pytest.raises(PolycbfError) as e:
        call()
    return e.value


def test_a_3d_map_reads_back_as_written(client, name):
    ack = client.put_map(
        name,
        [("pillar", PILLAR), Obstacle("shelf", SHELF)],
        shapes={"drone": DRONE},
        dimension=3,
    )
    assert ack == MapAck(name, 1, 2)
    state = client.get_map(name)
    assert (state.version, state.dimension) == (1, 3)
    assert [(o.id, o.vertices) for o in state.obstacles] == [
        ("pillar", as_floats(PILLAR)),
        ("shelf", as_floats(SHELF)),
    ]
    assert state.shapes == {"drone": as_floats(DRONE)}
    # Edits keep the dimension; a put without one keeps the map's.
    client.update_map(name, upsert=[("crate", cuboid((6, 6, 0), (7, 7, 1)))], remove=["shelf"])
    state = client.get_map(name)
    assert (state.version, state.dimension) == (2, 3)
    assert [o.id for o in state.obstacles] == ["pillar", "crate"]
    assert client.put_map(name, [("pillar", PILLAR)]).version == 3
    assert client.get_map(name).dimension == 3


def test_a_2d_map_says_its_dimension(client, name):
    client.put_map(name, [("box", square(5, 5, 0.5))], shapes={"tri": TRIANGLE})
    assert client.get_map(name).dimension == 2


def test_a_2d_obstacle_on_a_3d_map_is_refused_naming_it(client, name):
    client.put_map(name, [("pillar", PILLAR)], dimension=3)
    e = refusal(lambda: client.update_map(name, upsert=[("mat", square(0, 0, 1))]))
    assert e.code == "bad_request", e
    assert e.message.startswith(
        f'upsert[0] (mat): map "{name}" is 3D (dimension 3) and takes [x, y, z] vertices; '
        "this has [x, y]"
    ), e.message
    e = refusal(lambda: client.put_map(name, [("pillar", PILLAR), ("mat", square(0, 0, 1))]))
    assert (e.code, e.message.split(":")[0]) == ("bad_request", "obstacles[1] (mat)"), e
    # And a 3D one on a 2D map; a mixed vertex list is no list of either.
    client.put_map(f"{name}-2d", [("box", square(5, 5, 0.5))])
    e = refusal(lambda: client.update_map(f"{name}-2d", upsert=[("pillar", PILLAR)]))
    assert e.code == "bad_request" and "is 2D (dimension 2)" in e.message, e
    e = refusal(lambda: client.put_map(name, [("odd", [[0, 0, 0], [1, 0], [0, 1, 0]])], dimension=3))
    assert e.code == "bad_request" and "a list of [x, y] or [x, y, z] vertices" in e.message, e
    state = client.get_map(name)
    assert (state.version, [o.id for o in state.obstacles]) == (1, ["pillar"])


def test_bad_polyhedra_and_dimensions_are_refused(client, name):
    flat = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
    e = refusal(lambda: client.put_map(name, [("slab", flat)], dimension=3))
    assert (e.code, e.message.split(":")[0]) == ("bad_polygon", "obstacles[0] (slab)"), e
    assert "flat" in e.message, e
    e = refusal(lambda: client.put_map(name, [("pillar", PILLAR)], dimension=4))
    assert e.code == "bad_request" and e.message.startswith("dimension: 4"), e
    # A put replaces all of a map (its shapes too), so it may change its dimension; a 2D
    # shape kept on the 3D map would be refused.
    client.put_map(name, [("box", square(5, 5, 0.5))], shapes={"tri": TRIANGLE})
    e = refusal(
        lambda: client.put_map(name, [("pillar", PILLAR)], shapes={"tri": TRIANGLE}, dimension=3)
    )
    assert (e.code, e.message.split(":")[0]) == ("bad_request", "shapes.tri"), e
    assert client.put_map(name, [("pillar", PILLAR)], dimension=3).version == 2
    state = client.get_map(name)
    assert (state.dimension, state.shapes) == (3, {})


def test_a_filter_on_a_3d_map_is_refused_for_now(client, name):
    client.put_map(name, [("pillar", PILLAR)], shapes={"drone": DRONE}, dimension=3)
    e = refusal(lambda: client.filter(name, "r1", "drone", "single_integrator", [0, 0], [0, 0]))
    assert e.code == "bad_request", e
    assert e.message == f'map "{name}" is 3D: filtering in 3D is not served yet', e
