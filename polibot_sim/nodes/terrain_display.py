"""The simulator's scene for RViz and Foxglove: the ground around the robot, the posts and rows, and two paths.

* ``/terrain/markers`` (``visualization_msgs/MarkerArray``, reliable, transient local, depth 1: a late viewer gets
  the newest): ``terrain`` 0, a TRIANGLE_LIST of the ground (:func:`polibot_sim.terrain.display.terrain_mesh`: fine
  by the robot, coarser away from it) in ``odom``; ``posts`` 0..n-1, a CYLINDER a post; ``rows`` 0, a LINE_LIST
  along each row's post tops.  Every message holds them all.  The window is re-centred (and the array published
  again) when the robot is more than half the fine square's half size from its centre, at most once every
  :data:`MIN_WALL_PERIOD` s of wall time; the robot is looked at ``rates.display`` times a second of simulation
  time.  A window is built on a thread of its own (the heights of the nodes not seen before, the mesh, the
  bytes) and published by the node's thread at the next look once built.  The array is serialised with numpy
  (:mod:`.marker_cdr`): rclpy builds a point at a time.
* ``/ground_truth/path`` (``nav_msgs/Path``, ``odom``, transient local): ``base_link``'s trail, a pose every
  :data:`TRAIL_STEP` m, the newest :data:`TRAIL_POSES`; ``/gps/path``: the primary antenna's fixes (noise
  included) in the same ENU frame, for RViz, which has no NavSatFix display (Foxglove's map takes ``/gps/fix``).
  Published with the window check when they changed, at most once every :data:`TRAIL_WALL_PERIOD` s of wall
  time.  A jump of more than :data:`TRAIL_JUMP` m (``~/reset``, a replay's start) starts a trail afresh.

The mesh has no colours: RViz lights a TRIANGLE_LIST by its face normals only when it has none (with colours it
turns the lighting off), and Foxglove lights it as well, so the relief shows as shading.
"""
from __future__ import annotations

import math
import threading
import time

import numpy as np
from nav_msgs.msg import Path
from visualization_msgs.msg import MarkerArray

from ..terrain.display import DisplayGrid, MeshCache, post_shapes, rows, terrain_world
from .description import LATCHED
from .marker_cdr import ADD, CYLINDER, LINE_LIST, TRIANGLE_LIST, MarkerSpec, _Writer, marker_array_cdr

MIN_WALL_PERIOD = 0.5  # s: the most often the terrain is published (at real_time_factor:=0 too)
TRAIL_STEP = 0.1  # m between two poses of a trail
TRAIL_POSES = 2000  # poses a trail keeps (200 m at TRAIL_STEP; rclpy serialises a 2000-pose Path in some 20 ms)
TRAIL_WALL_PERIOD = 1.0  # s: the most often a trail is published (its cost is the node's thread's)
TRAIL_JUMP = 2.0  # m: a step this long between two samples is a restart, not motion
GROUND_RGBA = (0.56, 0.47, 0.35, 1.0)
POST_RGBA = (0.45, 0.30, 0.15, 1.0)
ROW_RGBA = (0.15, 0.55, 0.15, 1.0)
ROW_WIDTH = 0.04  # m


def display_world(twin):
    """The World the twin stands on (a 1-D terrain through :func:`~polibot_sim.terrain.display.terrain_world`)."""
    world = getattr(twin.terrain, "world", None)  # a 2-D world's Terrain (terrain.window.world_terrain) carries it
    return world if world is not None else terrain_world(twin.terrain)


def scene_markers(world, mesh, stamp=(0, 0), frame: str = "odom") -> list[MarkerSpec]:
    """The markers of *world* with ground *mesh* (:func:`terrain_mesh`)."""
    out = []
    if len(mesh.triangles):
        out.append(MarkerSpec("terrain", 0, TRIANGLE_LIST, frame, stamp, color=GROUND_RGBA,
                              points=mesh.corners.reshape(-1, 3)))
    for i, p in enumerate(post_shapes(world)):
        out.append(MarkerSpec("posts", i, CYLINDER, frame, stamp, position=p.centre,
                              scale=(2 * p.radius, 2 * p.radius, p.height), color=POST_RGBA))
    lines = [seg for r in rows(world) for seg in zip(r[:-1], r[1:])]
    if lines:
        out.append(MarkerSpec("rows", 0, LINE_LIST, frame, stamp, action=ADD, scale=(ROW_WIDTH, 0.0, 0.0),
                              color=ROW_RGBA, points=np.array(lines).reshape(-1, 3)))
    return out


def _pose_dtype(frame: bytes, first: int) -> np.dtype:
    """One ``geometry_msgs/PoseStamped`` of a Path's sequence in CDR, starting at offset *first* (mod 8) after the
    encapsulation header: stamp (i32 sec, u32 nanosec), frame_id (u32 length, bytes, NUL), the pose's 7 doubles
    aligned to 8 (position x y z, orientation x y z w)."""
    name = f"S{len(frame) + 1}"
    head = 12 + len(frame) + 1
    pose = head + (-(first + head) % 8)
    return np.dtype({"names": ["sec", "nsec", "len", "frame", "pose"],
                     "formats": ["<i4", "<u4", "<u4", name, ("<f8", 7)],
                     "offsets": [0, 4, 8, 12, pose], "itemsize": pose + 56})


def path_cdr(frame_id: str, stamp, stamps: np.ndarray, poses: np.ndarray) -> bytes:
    """The serialised ``nav_msgs/Path`` (header *frame_id*, *stamp* (sec, nanosec)) of the poses *poses* (n, 7:
    x y z, qx qy qz qw) stamped *stamps* (n, 2), each in *frame_id*, as rmw publishes it (marker_cdr's CDR)."""
    w = _Writer()
    w.i32(int(stamp[0]))
    w.u32(int(stamp[1]))
    w.string(frame_id)
    w.u32(len(poses))
    frame = frame_id.encode()
    for lo, hi in ((0, min(1, len(poses))), (1, len(poses))):  # the first from the header's offset, the rest at 0
        if hi <= lo:
            continue
        pad = -w.n % 4
        arr = np.zeros(hi - lo, dtype=_pose_dtype(frame, (w.n + pad) % 8))
        arr["sec"], arr["nsec"] = stamps[lo:hi, 0], stamps[lo:hi, 1]
        arr["len"], arr["frame"], arr["pose"] = len(frame) + 1, frame, poses[lo:hi]
        w._put(arr.tobytes(), 4)
    return w.bytes()


class Trail:
    """A ``nav_msgs/Path`` that grows by a pose every TRAIL_STEP m, published when it changed.  The poses are kept
    in two preallocated arrays of TRAIL_POSES rows and published as bytes (:func:`path_cdr`): a PoseStamped
    message each (its six Python objects, some 840 B) grew the simulator's RSS by ~3.4 MiB over the first 200 m
    of a drive (two trails; issue 23's soak), and rclpy serialised them one object at a time every publish."""

    def __init__(self, node, topic: str, frame: str = "odom"):
        self.pub = node.create_publisher(Path, topic, LATCHED)
        self.frame = frame
        self.stamps = np.zeros((TRAIL_POSES, 2), dtype=np.int64)  # sec, nanosec
        self.poses = np.zeros((TRAIL_POSES, 7))  # x y z, qx qy qz qw (the message's order)
        self.count = 0
        self.last = None
        self.changed = False
        self.wall = -math.inf  # when it was last published

    def add(self, stamp, xyz, quat_wxyz=(1.0, 0.0, 0.0, 0.0)) -> None:
        x, y, z = (float(v) for v in xyz)
        if self.last is not None:
            d = math.dist(self.last, (x, y, z))
            if d < TRAIL_STEP:
                return
            if d > TRAIL_JUMP:
                self.count = 0
        if self.count == TRAIL_POSES:  # the newest TRAIL_POSES: drop the oldest
            self.stamps[:-1], self.poses[:-1] = self.stamps[1:], self.poses[1:]
            self.count -= 1
        w, qx, qy, qz = (float(v) for v in quat_wxyz)
        self.stamps[self.count] = (stamp.sec, stamp.nanosec)
        self.poses[self.count] = (x, y, z, qx, qy, qz, w)
        self.count += 1
        self.last, self.changed = (x, y, z), True

    def message(self, stamp) -> bytes:
        """The Path now, stamped *stamp* (builtin_interfaces/Time), serialised."""
        n = self.count
        return path_cdr(self.frame, (stamp.sec, stamp.nanosec), self.stamps[:n], self.poses[:n])

    def publish(self, stamp) -> None:
        if self.changed and time.monotonic() - self.wall >= TRAIL_WALL_PERIOD:
            self.pub.publish(self.message(stamp))
            self.changed, self.wall = False, time.monotonic()


class SceneDisplay:
    """/terrain/markers, /ground_truth/path and /gps/path of a simulator node (see the module docstring)."""

    def __init__(self, node, world, grid: DisplayGrid, frame: str = "odom"):
        self.node, self.world, self.grid, self.frame = node, world, grid, frame
        self.cache = MeshCache(world, grid)
        self.pub = node.create_publisher(MarkerArray, "/terrain/markers", LATCHED)
        self.trail = Trail(node, "/ground_truth/path", frame)
        self.gnss = Trail(node, "/gps/path", frame)
        self.centre: tuple[float, float] | None = None  # of the newest window asked for
        self.wall = -math.inf  # when it was asked for
        self._job: threading.Thread | None = None
        self._ready: tuple | None = None  # (bytes, build seconds) of a finished job, not yet published
        self.published = 0  # terrain publications
        self.last_bytes = 0
        self.last_cost_s = 0.0  # wall s of the newest job (heights, mesh, bytes; on its own thread)
        self.last_publish_s = 0.0  # wall s of its publish call (the node's thread)
        self.last_triangles = 0

    def stats(self) -> dict:
        """What the display costs, for /diagnostics."""
        return {"terrain_windows": str(self.published), "terrain_bytes": str(self.last_bytes),
                "terrain_build_s": f"{self.last_cost_s:.3f}", "terrain_publish_s": f"{self.last_publish_s:.4f}",
                "terrain_heights_evaluated": str(self.cache.evaluated)}

    def due(self, x: float, y: float) -> bool:
        if self._job is not None:
            return False
        if self.centre is None:
            return True
        far = math.hypot(x - self.centre[0], y - self.centre[1]) > self.grid.fine_half / 2
        return far and time.monotonic() - self.wall >= MIN_WALL_PERIOD

    def _build(self, x: float, y: float) -> None:
        t0 = time.perf_counter()
        mesh = self.cache.mesh((x, y))
        # stamp 0: "the latest transform" (the ground is fixed in odom; a viewer on the wall clock finds it too)
        data = marker_array_cdr(scene_markers(self.world, mesh, (0, 0), self.frame))
        self.last_triangles = len(mesh.triangles)
        self._ready = (data, time.perf_counter() - t0)

    def tick(self, stamp, position) -> None:
        """At the display rate: the window re-centred on *position* if due (built on a thread of its own:
        numpy's loops and the height fields' matrix products release the GIL while the twin steps), published
        once built; the paths if they grew."""
        x, y = float(position[0]), float(position[1])
        if self._ready is not None:
            data, self.last_cost_s = self._ready
            self._ready, self._job = None, None
            t0 = time.perf_counter()
            self.pub.publish(data)
            self.published += 1
            self.last_bytes, self.last_publish_s = len(data), time.perf_counter() - t0
            if self.published == 1:
                self.node.get_logger().info(
                    f"terrain display: /terrain/markers {self.last_triangles} triangles, {len(data) / 1e6:.2f} MB, "
                    f"built in {self.last_cost_s:.2f} s (its own thread), published in {self.last_publish_s * 1e3:.1f}"
                    f" ms; re-centred when the robot is {self.grid.fine_half / 2:g} m from its centre")
        if self.due(x, y):
            self.centre, self.wall = (x, y), time.monotonic()
            self._job = threading.Thread(target=self._build, args=(x, y), name="terrain_display", daemon=True)
            self._job.start()
        self.trail.publish(stamp)
        self.gnss.publish(stamp)

    def wait(self, timeout: float = 30.0) -> None:
        """Until the window being built is published (at the next :meth:`tick`); for tools and tests."""
        if self._job is not None:
            self._job.join(timeout)


def display_grid(p: dict) -> DisplayGrid:
    """The DisplayGrid of the node's ``display.*`` parameters; an inconsistent set is a UserError."""
    from ..errors import UserError
    try:
        return DisplayGrid(spacing=p["display.spacing"], fine_half=p["display.fine_half_size"],
                           half_size=p["display.half_size"])
    except ValueError:
        raise UserError(f"parameters display.spacing = {p['display.spacing']:g}, display.fine_half_size = "
                        f"{p['display.fine_half_size']:g}, display.half_size = {p['display.half_size']:g}; "
                        "expected spacing <= fine_half_size <= half_size") from None
