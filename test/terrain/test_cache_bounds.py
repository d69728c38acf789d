"""The ground's caches stay the size of the robot's neighbourhood however far it drives (issue 23's soak: RSS flat).

The display's :class:`~polibot_sim.terrain.display.MeshCache` keeps the newest window's nodes only, and the
physics' :class:`~polibot_sim.terrain.window.Lattice` a few windows' worth of tiles: both used to keep whatever
ground the robot had seen (up to a million nodes, some 200 MB, and 2048 tiles, 16 MiB), so a long drive over new
ground grew the simulator's RSS by some 20 MiB per 10 minutes.  What they save is kept: a re-centred window
evaluates only its new nodes, and a tile evicted and met again is the same numbers."""
import numpy as np

from polibot_sim.terrain.display import DisplayGrid, MeshCache
from polibot_sim.terrain.window import WINDOWS_KEPT, Lattice, WindowSpec, tiles_kept, window_samples
from polibot_sim.terrain.world import World


def _wavy(x, y):
    return 0.05 * np.sin(2 * np.pi * x / 0.8) * np.cos(2 * np.pi * y / 1.3) + 0.02 * x


WAVY = World("wavy", "two waves on a grade", _wavy, resolution=0.04)


def test_the_display_cache_holds_one_window_however_far_the_robot_drives():
    grid = DisplayGrid()
    cache = MeshCache(WAVY, grid)
    first = cache.mesh((0.0, 0.0))
    n_first = cache.evaluated
    sizes, new_nodes = [], []
    for k in range(1, 61):  # 60 re-centrings 1 m apart (the robot half the fine square away each time): 60 m
        before = cache.evaluated
        mesh = cache.mesh((1.0 * k, 0.3 * np.sin(k)))
        new_nodes.append(cache.evaluated - before)
        sizes.append(len(cache.z))
        assert len(cache.z) <= len(mesh.xs) * len(mesh.ys)  # the newest window's nodes, no more
    assert max(sizes) <= 1.2 * len(first.xs) * len(first.ys)  # (a window's levels fall a little differently)
    assert max(new_nodes) < 0.3 * n_first  # a re-centring still evaluates only the nodes it had not seen
    np.testing.assert_allclose(mesh.vertices[:, 2], WAVY.z(mesh.vertices[:, 0], mesh.vertices[:, 1]), atol=1e-12)


def test_the_lattice_keeps_a_few_windows_of_tiles_and_an_evicted_tile_comes_back_the_same():
    spec = WindowSpec()
    lattice = Lattice(WAVY, spec)
    n = window_samples(WAVY.resolution, spec.half)
    h = (n - 1) // 2
    per_window = (-(-n // lattice.tile) + 1) ** 2
    assert lattice.max_tiles == tiles_kept(WAVY.resolution, spec) <= WINDOWS_KEPT * per_window
    start = lattice.block(-h, -h, n, n).copy()
    held = []
    for k in range(1, 80):  # windows re-centred every 1.5 m along x and back and forth in y: 120 m of new ground
        ic, jc = int(round(1.5 * k / WAVY.resolution)), int(round(2.0 * np.sin(0.3 * k) / WAVY.resolution))
        lattice.block(ic - h, jc - h, n, n)
        held.append(len(lattice._tiles))
    assert lattice.computed > 2 * lattice.max_tiles  # the drive met far more ground than the cache holds
    assert max(held) <= lattice.max_tiles
    again = lattice.block(-h, -h, n, n)  # the start, its tiles evicted long ago: computed afresh, the same numbers
    np.testing.assert_array_equal(again, start)
