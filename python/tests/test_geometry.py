"""The parameter `geometry` through the real server: barriers on the exact polygons (the
default) or on every body's bounding circle, per request and as a map default."""

from __future__ import annotations

import math

import pytest

from polycbf import GEOMETRIES, Params, PolycbfError
from support import square

#: A square robot of side 0.4 m, body frame: its bounding circle has radius sqrt(0.08).
BOX = square(0.0, 0.0, 0.2)
#: A 1 m x 2 m shelf, [1.2, 2.2] x [-1, 1]: 1 m ahead of the robot's face, its bounding
#: circle about (1.7, 0) of radius sqrt(1.25).
SHELF = ("shelf", [[1.2, -1.0], [2.2, -1.0], [2.2, 1.0], [1.2, 1.0]])
#: h between the polygons: the gap from the robot's face at x = 0.2 to the shelf's at 1.2.
POLYGONS_H = 1.0
#: h between the bounding circles: the centres' distance less both radii.
CIRCLES_H = 1.7 - math.sqrt(1.25) - math.sqrt(0.08)
#: The service's distances are exact to a few ulps of numbers near 1; 1e-9 leaves room.
TOL = 1e-9


def driving(client, name, params=None):
    """The robot at the origin asking for 1 m/s towards the shelf, peers off and not
    turned right when the shelf holds it."""
    p = dict({"peers": False, "keep_right": False}, **(params or {}))
    return client.filter(name, "r1", BOX, "single_integrator", [0.0, 0.0], [1.0, 0.0], p)


def test_the_geometries_are_named():
    assert GEOMETRIES == ("polygons", "circles")


def test_circles_keep_the_bounding_circles_apart(client, name):
    client.put_map(name, [SHELF])
    default = driving(client, name)
    polygons = driving(client, name, {"geometry": "polygons"})
    circles = driving(client, name, {"geometry": "circles"})
    for reply in (default, polygons, circles):
        assert (reply.least.kind, reply.least.id) == ("obstacle", "shelf"), reply
    assert abs(default.least.h - POLYGONS_H) <= TOL, default.least
    assert abs(polygons.least.h - POLYGONS_H) <= TOL, polygons.least
    assert abs(circles.least.h - CIRCLES_H) <= TOL, (circles.least, CIRCLES_H)
    # Gamma 1 lets the robot close in at h: the polygons leave it its 1 m/s, the circles,
    # centred on the x axis, hold u_x to their h.
    assert all(abs(a - b) <= TOL for a, b in zip(polygons.u, (1.0, 0.0))), polygons.u
    assert all(abs(a - b) <= TOL for a, b in zip(circles.u, (CIRCLES_H, 0.0))), circles.u


def test_geometry_is_a_map_default_too(client, name):
    defaults = Params(geometry="circles")
    client.put_map(name, [SHELF], defaults=defaults)
    assert client.get_map(name).defaults == defaults
    on_circles = driving(client, name)
    assert abs(on_circles.least.h - CIRCLES_H) <= TOL, on_circles.least
    # A request's own geometry overrides the map's.
    on_polygons = driving(client, name, {"geometry": "polygons"})
    assert abs(on_polygons.least.h - POLYGONS_H) <= TOL, on_polygons.least


def test_an_unknown_geometry_is_refused(client, name):
    client.put_map(name, [SHELF])
    with pytest.raises(PolycbfError) as e:
        driving(client, name, {"geometry": "spheres"})
    assert e.value.code == "bad_request", e.value
    assert all(g in e.value.message for g in ("spheres", *GEOMETRIES)), e.value
    with pytest.raises(PolycbfError) as e:
        client.put_map(name, [SHELF], defaults=Params(geometry="spheres"))
    assert e.value.code == "bad_request", e.value
    assert all(g in e.value.message for g in ("spheres", *GEOMETRIES)), e.value
    # The refused write changed nothing.
    assert client.get_map(name).defaults == Params()
