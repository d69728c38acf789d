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


class _Node:  # what a Trail asks of its node
    def create_publisher(self, *args):
        return None


def _drive(trail, n, step=0.25):
    from builtin_interfaces.msg import Time
    for k in range(n):
        yaw = 0.01 * k
        trail.add(Time(sec=k // 10, nanosec=(k % 10) * 100_000_000), (step * k, 0.5 * np.sin(0.1 * k), 0.01 * k),
                  (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)))


def test_a_trail_holds_its_poses_in_fixed_arrays_however_far_the_robot_drives():
    """The display's paths (/ground_truth/path, /gps/path) kept a PoseStamped message a pose (~840 B of Python
    objects): 3.4 MiB for the two trails' 2000 poses each, filling over the first 200 m of a soak's drive."""
    import tracemalloc

    from polibot_sim.nodes.terrain_display import TRAIL_POSES, Trail
    trail = Trail(_Node(), "/ground_truth/path")
    tracemalloc.start()
    try:
        _drive(trail, 100)
        before = tracemalloc.get_traced_memory()[0]
        _drive(trail, 3 * TRAIL_POSES)  # 1500 m
        grown = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    assert trail.count == TRAIL_POSES
    assert grown < 64 * 1024  # the old trail: 1.04 MB here (a PoseStamped a pose)


def test_a_trail_is_published_as_rclpy_serialises_the_same_path():
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    from rclpy.serialization import deserialize_message, serialize_message

    from polibot_sim.nodes.terrain_display import TRAIL_POSES, Trail
    for frame, n in (("odom", 0), ("odom", 1), ("map", 7), ("o", 3), ("gps_enu", 5), ("odom", TRAIL_POSES + 37)):
        trail = Trail(_Node(), "/p", frame)
        _drive(trail, n)
        ref = Path()
        ref.header.frame_id, ref.header.stamp = frame, Time(sec=12, nanosec=345)
        for (sec, nsec), p in zip(trail.stamps[:trail.count], trail.poses[:trail.count]):
            ps = PoseStamped()
            ps.header.frame_id, ps.header.stamp = frame, Time(sec=int(sec), nanosec=int(nsec))
            q, o = ps.pose.position, ps.pose.orientation
            q.x, q.y, q.z, o.x, o.y, o.z, o.w = (float(v) for v in p)
            ref.poses.append(ps)
        assert trail.count == min(n, TRAIL_POSES)
        if n > TRAIL_POSES:  # the newest kept: the last pose added is the last one
            assert trail.poses[-1, 0] == 0.25 * (n - 1)
        ours, theirs = trail.message(Time(sec=12, nanosec=345)), serialize_message(ref)
        assert len(ours) == len(theirs), (frame, n)  # the same layout (rclpy's padding bytes are left as they were)
        assert deserialize_message(ours, Path) == ref, (frame, n)
