"""A picture of what RViz or Foxglove shows of the simulator, drawn from the very messages they would get (received
over DDS), where neither viewer can run (a headless machine, CI).

    python -m polibot_sim.nodes.scene_view --viewer rviz --out docs/scene_rviz.png
    python -m polibot_sim.nodes.scene_view --viewer foxglove --out docs/scene_foxglove.png

It reads the viewer's shipped config for what to draw: ``config/polibot.rviz`` (its displays' topics, the orbit
view's pitch and yaw about ``base_link``) or ``config/foxglove_layout.json`` (the ``3D!live`` panel's topics, its
URDF layer and camera angles, and the map panel's ``/gps/fix``).  It subscribes as those displays do (latched
topics transient local), waits until each has come, and draws with matplotlib: the ground (``/terrain/markers``'
triangles lit from above, as both viewers light a TRIANGLE_LIST without colours), the posts and rows, the robot (its
URDF's visuals, each link placed by TF: ``/tf`` and ``/tf_static``, or, where tf2_msgs is missing, by
``/ground_truth/odom`` and the URDF's joints at ``/joint_states``), the TF frames, the paths, and for Foxglove the
fixes on a map.  Exit 0 with the PNG written, 1 when a topic never came (named), 2 for bad arguments.
"""
from __future__ import annotations

if __name__ == "__main__":  # before the heavy imports: a SIGINT while they run is a shutdown request as well
    from polibot_sim.nodes import STOP
    STOP.install()

import math
import sys
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
FRAMES = ("odom", "base_link", "imu_link", "gps_link", "gps_aux_link")
LIGHT = np.array([0.3, -0.4, 0.87]) / np.linalg.norm([0.3, -0.4, 0.87])


# ---------------------------------------------------------------------------------------------------- geometry
def rpy_matrix(r: float, p: float, y: float) -> np.ndarray:
    """URDF's fixed-axis roll, pitch, yaw: Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def quat_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def pose(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def axis_angle(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def box_faces(size) -> list[np.ndarray]:
    h = np.asarray(size, float) / 2
    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return [c[list(q)] for q in quads]


def cylinder_faces(radius: float, length: float, n: int = 16) -> list[np.ndarray]:
    a = np.linspace(0, 2 * np.pi, n + 1)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], 1)
    lo, hi = np.c_[ring, np.full(n + 1, -length / 2)], np.c_[ring, np.full(n + 1, length / 2)]
    return [np.array([lo[k], lo[k + 1], hi[k + 1], hi[k]]) for k in range(n)] + [lo[:-1], hi[:-1][::-1]]


def sphere_faces(radius: float, n: int = 8) -> list[np.ndarray]:
    th, ph = np.linspace(0, np.pi, n + 1), np.linspace(0, 2 * np.pi, 2 * n + 1)
    p = radius * np.stack([np.sin(th)[:, None] * np.cos(ph), np.sin(th)[:, None] * np.sin(ph),
                           np.cos(th)[:, None] * np.ones_like(ph)], -1)
    return [np.array([p[i, j], p[i + 1, j], p[i + 1, j + 1], p[i, j + 1]]) for i in range(n) for j in range(2 * n)]


# ---------------------------------------------------------------------------------------------------- the robot
@dataclass
class Urdf:
    visuals: dict = field(default_factory=dict)  # link -> [(faces in the link frame, rgba)]
    joints: dict = field(default_factory=dict)  # child -> (parent, T origin, type, axis, name)


def parse_urdf(text: str) -> Urdf:
    u = Urdf()
    for link in ET.fromstring(text).iter("link"):
        out = []
        for vis in link.iter("visual"):
            o = vis.find("origin")
            T = pose(rpy_matrix(*map(float, o.get("rpy", "0 0 0").split())), list(map(float, o.get("xyz").split())))
            g = vis.find("geometry")[0]
            faces = (box_faces(list(map(float, g.get("size").split()))) if g.tag == "box" else
                     cylinder_faces(float(g.get("radius")), float(g.get("length"))) if g.tag == "cylinder" else
                     sphere_faces(float(g.get("radius"))))
            col = vis.find("material/color")
            rgba = tuple(map(float, col.get("rgba").split())) if col is not None else (0.7, 0.7, 0.7, 1.0)
            out.append(([f @ T[:3, :3].T + T[:3, 3] for f in faces], rgba))
        u.visuals[link.get("name")] = out
    for j in ET.fromstring(text).iter("joint"):
        o = j.find("origin")
        T = pose(rpy_matrix(*map(float, o.get("rpy", "0 0 0").split())), list(map(float, o.get("xyz").split())))
        ax = j.find("axis")
        axis = list(map(float, ax.get("xyz").split())) if ax is not None else [1, 0, 0]
        u.joints[j.find("child").get("link")] = (j.find("parent").get("link"), T, j.get("type"), axis, j.get("name"))
    return u


def link_poses(u: Urdf, base: np.ndarray, tf: dict, q: dict) -> dict[str, np.ndarray]:
    """odom -> link of every link: TF's parent -> child transform where TF has it (*tf*), else the URDF joint at
    position *q* (0 when not given); *base*: odom -> base_link."""
    out = {"base_link": base}

    def of(link):
        if link not in out:
            parent, T0, kind, axis, name = u.joints[link]
            if (parent, link) in tf:
                T = tf[(parent, link)]
            elif kind in ("revolute", "continuous"):
                T = T0 @ pose(axis_angle(axis, q.get(name, 0.0)), [0, 0, 0])
            elif kind == "prismatic":
                T = T0 @ pose(np.eye(3), np.asarray(axis) * q.get(name, 0.0))
            else:
                T = T0
            out[link] = of(parent) @ T
        return out[link]
    for link in u.visuals:
        of(link)
    return out


# ---------------------------------------------------------------------------------------------------- the messages
@dataclass
class Seen:
    """The newest of each message a viewer would have."""
    urdf: str | None = None
    markers: object = None  # visualization_msgs/MarkerArray
    paths: dict = field(default_factory=dict)  # topic -> nav_msgs/Path
    fixes: list = field(default_factory=list)  # (lat, lon) of /gps/fix
    tf: dict = field(default_factory=dict)  # (parent, child) -> 4x4, /tf_static and the newest /tf
    odom: object = None  # nav_msgs/Odometry
    joints: dict = field(default_factory=dict)  # name -> position, the newest /joint_states
    tf_available: bool = False

    def missing(self, want: set[str]) -> list[str]:
        have = {"/robot_description": self.urdf is not None, "/terrain/markers": self.markers is not None,
                "/gps/fix": len(self.fixes) > 1, "/ground_truth/odom": self.odom is not None}
        have |= {t: t in self.paths for t in want if t.endswith("path")}
        if self.tf_available:
            have["/tf"] = ("odom", "base_link") in self.tf
        return sorted(t for t in want if not have.get(t, True))


def _transform(t) -> np.ndarray:
    r, p = t.transform.rotation, t.transform.translation
    return pose(quat_matrix(r.w, r.x, r.y, r.z), [p.x, p.y, p.z])


def _subscribe(node, seen: Seen, want: set[str]) -> None:
    from nav_msgs.msg import Odometry, Path as PathMsg
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState, NavSatFix
    from std_msgs.msg import String
    from visualization_msgs.msg import MarkerArray

    from .description import tf_message_type
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    sensor = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    node.create_subscription(String, "/robot_description", lambda m: setattr(seen, "urdf", m.data), latched)
    node.create_subscription(MarkerArray, "/terrain/markers", lambda m: setattr(seen, "markers", m), latched)
    for topic in (t for t in want if t.endswith("path")):
        node.create_subscription(PathMsg, topic, lambda m, t=topic: seen.paths.__setitem__(t, m), latched)
    node.create_subscription(NavSatFix, "/gps/fix", lambda m: seen.fixes.append((m.latitude, m.longitude)), sensor)
    node.create_subscription(Odometry, "/ground_truth/odom", lambda m: setattr(seen, "odom", m), sensor)
    node.create_subscription(JointState, "/joint_states",
                             lambda m: seen.joints.update(zip(m.name, m.position)), sensor)
    tf_type = tf_message_type()
    seen.tf_available = tf_type is not None
    if tf_type is not None:
        def on_tf(m):
            for t in m.transforms:
                seen.tf[(t.header.frame_id, t.child_frame_id)] = _transform(t)
        node.create_subscription(tf_type, "/tf", on_tf, QoSProfile(depth=100))
        node.create_subscription(tf_type, "/tf_static", on_tf, latched)


def collect(want: set[str], wait: float, settle: float) -> Seen:
    """Subscribe as the viewer does and spin until every topic of *want* has come (then *settle* s more: TF and the
    paths' newest), at most *wait* s; a topic that never came is a RuntimeError naming it."""
    import rclpy

    from . import init_ros, running
    init_ros([sys.argv[0]])
    node = rclpy.create_node("scene_view")
    seen = Seen()
    try:
        _subscribe(node, seen, want)
        t_end, t_ok = time.monotonic() + wait, None
        while running() and time.monotonic() < t_end:
            rclpy.spin_once(node, timeout_sec=0.05)
            if t_ok is None and not seen.missing(want):
                t_ok = time.monotonic()
            if t_ok is not None and time.monotonic() - t_ok >= settle:
                return seen
        raise RuntimeError(f"within {wait:g} s, no message on {', '.join(seen.missing(want)) or '(interrupted)'}")
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


# ---------------------------------------------------------------------------------------------------- the viewers
@dataclass(frozen=True)
class View:
    viewer: str
    topics: frozenset  # what the config's displays subscribe
    elev: float  # deg, the camera above the horizon
    azim: float  # deg, the camera's bearing about the target (from +x, counter-clockwise)
    half: float  # m of ground drawn about base_link
    map: bool = False  # a map panel of /gps/fix beside


def rviz_view(path: Path, half: float) -> View:
    import yaml
    doc = yaml.safe_load(path.read_text())["Visualization Manager"]
    topics = {(d.get("Topic") or d.get("Description Topic") or {}).get("Value") for d in doc["Displays"]
              if d.get("Enabled", True)}
    if any(d["Class"] == "rviz_default_plugins/TF" for d in doc["Displays"]):
        topics.add("/tf")
    cam = doc["Views"]["Current"]
    return View("RViz (config/polibot.rviz)", frozenset(topics - {None}), math.degrees(cam["Pitch"]),
                math.degrees(cam["Yaw"]), half)


def foxglove_view(path: Path, half: float) -> View:
    import json
    doc = json.loads(path.read_text())["configById"]
    live = doc["3D!live"]
    topics = set(live["topics"]) | {live["layers"]["urdf"]["topic"], "/tf"}
    topics |= {t for t in doc["map!polibot"]["topicColors"] if not t.startswith("/validation")}
    cam = live["cameraState"]
    return View("Foxglove (config/foxglove_layout.json: 3D!live and the map)", frozenset(topics), 90 - cam["phi"],
                cam["thetaOffset"], half, map=True)


def _lit(faces, rgba) -> list:
    """Each face's colour lit from above (Lambert, both sides, 35 % ambient), as the viewers light solids."""
    out = []
    for f in faces:
        n = np.cross(f[1] - f[0], f[2] - f[0])
        k = 0.35 + 0.65 * abs(float(n @ LIGHT)) / (np.linalg.norm(n) or 1.0)
        out.append((rgba[0] * k, rgba[1] * k, rgba[2] * k, rgba[3]))
    return out


def _marker_polys(seen: Seen, centre, half) -> tuple[list, list, list]:
    """(faces, colours) of the ground and posts near *centre*, and the rows' segments."""
    faces, cols, lines = [], [], []
    for m in seen.markers.markers:
        pts = np.array([(p.x, p.y, p.z) for p in m.points]).reshape(-1, 3)
        rgba = (m.color.r, m.color.g, m.color.b, m.color.a)
        if m.type == 11:  # TRIANGLE_LIST
            tri = pts.reshape(-1, 3, 3)
            inside = (np.abs(tri[:, :, 0] - centre[0]) <= half) & (np.abs(tri[:, :, 1] - centre[1]) <= half)
            keep = tri[inside.all(axis=1)]
            faces += list(keep)
            cols += _lit(keep, rgba)
        elif m.type == 3:  # CYLINDER
            p = m.pose.position
            if abs(p.x - centre[0]) < half and abs(p.y - centre[1]) < half:
                f = [q * [m.scale.x, m.scale.y, m.scale.z] + [p.x, p.y, p.z]  # a unit-diameter, unit-long one
                     for q in cylinder_faces(0.5, 1.0, 10)]
                faces += f
                cols += _lit(f, rgba)
        elif m.type == 5:  # LINE_LIST
            seg = pts.reshape(-1, 2, 3)
            inside = (np.abs(seg[:, :, 0] - centre[0]) <= half) & (np.abs(seg[:, :, 1] - centre[1]) <= half)
            lines += list(seg[inside.all(axis=1)])
    return faces, cols, lines


def _robot_polys(seen: Seen) -> tuple[list, list, dict]:
    u = parse_urdf(seen.urdf)
    base = seen.tf.get(("odom", "base_link"))
    if base is None:
        p, o = seen.odom.pose.pose.position, seen.odom.pose.pose.orientation
        base = pose(quat_matrix(o.w, o.x, o.y, o.z), [p.x, p.y, p.z])
    poses = link_poses(u, base, seen.tf, seen.joints)
    faces, cols = [], []
    for link, visuals in u.visuals.items():
        T = poses[link]
        for fs, rgba in visuals:
            f = [q @ T[:3, :3].T + T[:3, 3] for q in fs]
            faces += f
            cols += _lit(f, rgba)
    return faces, cols, poses


def _draw_3d(ax, seen: Seen, view: View) -> str:
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection
    r_faces, r_cols, poses = _robot_polys(seen)
    c = poses["base_link"][:3, 3]
    g_faces, g_cols, rows = _marker_polys(seen, c, view.half)
    # one collection, so the painter's sort orders the robot, the posts and the ground face by face
    # (the lines after it: on top, as the viewers' paths drawn a few cm above the ground would be)
    ax.computed_zorder = False
    ax.add_collection3d(Poly3DCollection(g_faces + r_faces, facecolors=g_cols + r_cols, edgecolors="none",
                                         linewidths=0, antialiased=False, zorder=1))
    if rows:
        ax.add_collection3d(Line3DCollection(rows, colors="#2a8c2a", linewidths=1.5, zorder=3))
    for topic, colour in (("/ground_truth/path", "#ff7f0e"), ("/gps/path", "#1f77b4")):
        if topic in view.topics and topic in seen.paths:
            p = np.array([(q.pose.position.x, q.pose.position.y, q.pose.position.z) for q in seen.paths[topic].poses])
            near = p[(np.abs(p[:, 0] - c[0]) < view.half) & (np.abs(p[:, 1] - c[1]) < view.half)]
            if len(near):
                ax.plot(*near.T, color=colour, lw=2 if "ground" in topic else 1, label=topic, zorder=4)
    if "/tf" in view.topics:
        for name in FRAMES:
            T = poses.get(name, np.eye(4) if name == "odom" else None)
            if T is None or np.any(np.abs(T[:2, 3] - c[:2]) > view.half):
                continue
            for k, colour in enumerate(("r", "g", "b")):
                ax.plot(*np.stack([T[:3, 3], T[:3, 3] + 0.3 * T[:3, k]]).T, color=colour, lw=1.5, zorder=5)
            ax.text(*(T[:3, 3] + [0, 0, 0.12]), name, fontsize=6, zorder=6)
    z = np.concatenate([f[:, 2] for f in g_faces]) if g_faces else np.array([c[2]])
    ax.set_xlim(c[0] - view.half, c[0] + view.half)
    ax.set_ylim(c[1] - view.half, c[1] + view.half)
    ax.set_zlim(z.min(), z.min() + 2 * view.half * 0.35)
    ax.set_box_aspect((1, 1, 0.35))
    ax.view_init(elev=view.elev, azim=view.azim)
    ax.set_xlabel("x (m, odom)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper left", fontsize=7)
    tri = sum(len(m.points) // 3 for m in seen.markers.markers if m.type == 11)
    posts = sum(m.type == 3 for m in seen.markers.markers)
    links = len(parse_urdf(seen.urdf).visuals)
    return (f"/terrain/markers: {tri} triangles, {posts} posts; /robot_description: {links} links; robot placed by "
            f"{'TF (/tf, /tf_static)' if seen.tf_available else '/ground_truth/odom and /joint_states'}")


def args_note(seen: Seen) -> str:
    lat, lon = np.array(seen.fixes).T
    span = math.hypot((lat.max() - lat.min()) * 111_320, (lon.max() - lon.min()) * 111_320 * math.cos(math.radians(
        float(lat.mean()))))
    return f"{len(lat)} fixes over {span:.1f} m"


def draw(seen: Seen, view: View, out: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(14 if view.map else 10, 8))
    ax = fig.add_subplot(1, 2 if view.map else 1, 1, projection="3d")
    facts = _draw_3d(ax, seen, view)
    if view.map:
        m = fig.add_subplot(1, 2, 2)
        lat, lon = np.array(seen.fixes).T
        m.plot(lon, lat, ".", ms=2, color="#1f77b4", label="/gps/fix")
        k = math.cos(math.radians(float(np.mean(lat))))
        half = max(np.ptp(lat), np.ptp(lon) * k) * 0.6 + 1e-6  # a square of ground about the fixes
        m.set_xlim(float(np.mean(lon)) - half / k, float(np.mean(lon)) + half / k)
        m.set_ylim(float(np.mean(lat)) - half, float(np.mean(lat)) + half)
        m.set_aspect(1 / k)
        m.set_xlabel("longitude (deg)")
        m.set_ylabel("latitude (deg)")
        from matplotlib.ticker import MaxNLocator
        m.xaxis.set_major_locator(MaxNLocator(4))
        m.yaxis.set_major_locator(MaxNLocator(6))
        m.ticklabel_format(useOffset=False)
        m.set_title(f"map panel: /gps/fix as received ({args_note(seen)})")
        m.legend(fontsize=7)
    fig.suptitle(f"{view.viewer}, drawn from the messages received over DDS\n{facts}", fontsize=9)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="scene_view", description=__doc__.split("\n\n")[0])
    ap.add_argument("--viewer", choices=("rviz", "foxglove"), default="rviz")
    ap.add_argument("--out", required=True, type=Path, help="the PNG to write")
    ap.add_argument("--config", type=Path, help="the viewer's config (default: the shipped one)")
    ap.add_argument("--half", type=float, default=6.0, help="m of ground drawn about base_link (default 6)")
    ap.add_argument("--wait", type=float, default=30.0, help="s to wait for every topic (default 30)")
    ap.add_argument("--settle", type=float, default=1.0, help="s more once all came (default 1)")
    args = ap.parse_args(argv)
    if not (args.half > 0 and args.wait > 0 and args.settle >= 0):
        ap.error(f"--half {args.half:g}, --wait {args.wait:g} must be > 0 and --settle {args.settle:g} >= 0")
    cfg = args.config or ROOT / "config" / ("polibot.rviz" if args.viewer == "rviz" else "foxglove_layout.json")
    view = (rviz_view if args.viewer == "rviz" else foxglove_view)(cfg, args.half)
    try:
        seen = collect(set(view.topics) | {"/robot_description", "/ground_truth/odom"}, args.wait, args.settle)
    except RuntimeError as exc:
        print(f"scene_view: {exc}", file=sys.stderr)
        return 1
    print(f"scene_view: wrote {draw(seen, view, args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
