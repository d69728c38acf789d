"""The ground as viewers get it (polibot_sim.terrain.display): a mesh whose nodes lie on World.z, exact on a plane,
converging at second order on a curved ground, fine around the robot and unchanged there by a re-centring, clipped
to the world; posts on the ground and rows through them."""
import math

import numpy as np
import pytest

from polibot_sim.terrain import make_terrain
from polibot_sim.terrain.display import (DisplayGrid, MeshCache, height_on_triangles, post_shapes, rows, terrain_mesh,
                                         terrain_world)
from polibot_sim.terrain.world import Post, World

RNG = np.random.default_rng(3)


def _wavy(x, y):
    return 0.05 * np.sin(2 * np.pi * x / 0.8) * np.cos(2 * np.pi * y / 1.3) + 0.02 * x


WAVY = World("wavy", "two waves on a grade", _wavy, resolution=0.05)


def _inside_fine(mesh, grid, n=200):
    """Random points within the fine square (away from its edge by a cell)."""
    h = grid.fine_half - grid.spacing
    return [mesh.centre[k] + RNG.uniform(-h, h, n) for k in (0, 1)]


def test_nodes_lie_on_the_ground_and_a_plane_is_exact_everywhere():
    plane = World("plane", "", lambda x, y: 0.06 * x - 0.03 * y + 1.0, resolution=0.1)
    mesh = terrain_mesh(plane, (3.27, -1.4))
    v = mesh.vertices
    np.testing.assert_allclose(v[:, 2], plane.z(v[:, 0], v[:, 1]), rtol=0, atol=1e-12)
    c = mesh.corners
    normal_z = ((c[:, 1, 0] - c[:, 0, 0]) * (c[:, 2, 1] - c[:, 0, 1])
                - (c[:, 1, 1] - c[:, 0, 1]) * (c[:, 2, 0] - c[:, 0, 0]))
    assert np.all(normal_z > 0)  # every triangle counter-clockwise from above: its normal up (lit from above)
    x = RNG.uniform(mesh.xs[0], mesh.xs[-1], 300)
    y = RNG.uniform(mesh.ys[0], mesh.ys[-1], 300)
    np.testing.assert_allclose(height_on_triangles(c, x, y), plane.z(x, y), atol=1e-9)  # linear: exact


def test_a_curved_ground_converges_at_second_order_near_the_robot():
    """Between nodes the mesh is linear: halving the spacing quarters its largest departure from the ground."""
    errs = []
    for s in (0.1, 0.05, 0.025):
        g = DisplayGrid(spacing=s, fine_half=1.0, half_size=1.0)
        mesh = terrain_mesh(WAVY, (0.4, 0.2), g)
        x, y = _inside_fine(mesh, g, 400)
        errs.append(np.max(np.abs(height_on_triangles(mesh.corners, x, y) - WAVY.z(x, y))))
    # the bound (1/8) |z''| L^2 over an edge of length L, the longest a cell's diagonal (L^2 = 2 h^2); along any
    # direction the waves' |z''| <= 0.05 (2 pi / 0.8)^2 (1 + (0.8 / 1.3)^2)
    bound = 0.125 * 0.05 * (2 * np.pi / 0.8) ** 2 * (1 + (0.8 / 1.3) ** 2) * 2 * 0.1 ** 2
    assert errs[0] < bound
    assert 3.0 < errs[0] / errs[1] < 5.5 and 3.0 < errs[1] / errs[2] < 5.5, errs


def test_a_recentred_window_is_the_same_ground_near_the_robot_and_its_cache_the_same_heights():
    grid = DisplayGrid()
    cache = MeshCache(WAVY, grid)
    a = cache.mesh((0.0, 0.0))
    first = cache.evaluated
    b = cache.mesh((1.04, 0.33))  # a re-centring (the robot half the fine square away)
    assert cache.evaluated - first < 0.3 * first  # most nodes seen before
    np.testing.assert_allclose(b.vertices[:, 2], WAVY.z(b.vertices[:, 0], b.vertices[:, 1]), atol=1e-12)
    # fine spacing on both sides of the robot, and where both windows are fine they are one mesh
    for axis, c in ((b.xs, b.centre[0]), (b.ys, b.centre[1])):
        near = axis[np.abs(axis - c) <= grid.fine_half + 1e-9]
        np.testing.assert_allclose(np.diff(near), grid.spacing, atol=1e-9)
    x = RNG.uniform(0.0, 1.0, 200)
    y = RNG.uniform(-1.0, 1.0, 200)
    np.testing.assert_allclose(height_on_triangles(a.corners, x, y), height_on_triangles(b.corners, x, y), atol=1e-12)


def test_the_window_is_light_and_reaches_its_half_size():
    """The default window over an unbounded field: at least +-half_size, about 90 nodes a side, under 1.2 MB as
    a TRIANGLE_LIST (72 bytes a triangle); the cells grow geometrically (a level's cells twice the last's)."""
    grid = DisplayGrid()
    mesh = terrain_mesh(WAVY, (12.3, -7.7), grid)
    for axis, c in ((mesh.xs, mesh.centre[0]), (mesh.ys, mesh.centre[1])):
        assert axis[0] <= c - grid.half_size and axis[-1] >= c + grid.half_size
        cells = np.diff(axis)
        assert set(np.round(cells / grid.spacing).astype(int)) <= {2 ** k for k in range(12)}
    assert len(mesh.triangles) * 72 < 1.2e6


def test_the_window_stops_at_the_worlds_bounds():
    bounded = World("b", "", _wavy, resolution=0.1, bounds=(-5.0, 40.0, -3.0, 2.5))
    mesh = terrain_mesh(bounded, (39.0, 2.0))
    assert mesh.xs[-1] == 40.0 and mesh.ys[-1] == 2.5 and mesh.xs[0] == -5.0 and mesh.ys[0] == -3.0
    np.testing.assert_allclose(mesh.vertices[:, 2], _wavy(mesh.vertices[:, 0], mesh.vertices[:, 1]), atol=1e-12)
    assert len(terrain_mesh(bounded, (200.0, 0.0)).triangles) == 0  # a window off the world: nothing


def test_posts_stand_on_the_ground_and_rows_join_the_posts_of_a_row():
    """Posts listed row by row (as vineyard worlds list them): 3 rows of 5, 5 m apart along x, 2.5 m across."""
    posts = tuple(Post(5.0 * i, 2.5 * r, 0.04, 1.8) for r in range(3) for i in range(5))
    world = World("v", "", _wavy, resolution=0.1, posts=posts)
    shapes = post_shapes(world)
    for p, s in zip(posts, shapes):
        assert s.centre[2] - s.height / 2 == pytest.approx(float(_wavy(p.x, p.y)), abs=1e-12)  # the foot
    rs = rows(world)
    assert len(rs) == 3 and all(len(r) == 5 for r in rs)
    for r, y in zip(rs, (0.0, 2.5, 5.0)):
        np.testing.assert_allclose(r[:, 1], y)
        np.testing.assert_allclose(r[:, 2], _wavy(r[:, 0], r[:, 1]) + 1.8, atol=1e-12)  # the tops


@pytest.mark.parametrize("name", ["iso_f", "bump", "flat"])
def test_a_1d_terrain_is_its_profile_across_its_strip(name):
    t = make_terrain(name, mu=0.9)
    w = terrain_world(t)
    x = np.linspace(w.bounds[0], w.bounds[1], 50)
    for y in (w.bounds[2], 0.0, w.bounds[3]):
        np.testing.assert_allclose(w.z(x, y), t.height(x), atol=0)
    assert math.isclose(w.bounds[3] - w.bounds[2], 2.0) == ("hfield" in t.geoms)
