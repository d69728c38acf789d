"""What /terrain/markers costs (issue 23 item 4): per world, the window's size on the wire and the time to build it
(heights, mesh, bytes: on the display's own thread in the node), afresh and re-centred 1 m on (heights from
terrain.display.MeshCache), against building the same MarkerArray through rclpy's message objects; and the
publish call of the bytes with a transient-local subscriber matched (over DDS, this host).

    python bench/bench_terrain_display.py [--repeat 3]

Best of --repeat for each time (this machine is shared: compare within one run only).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from polibot_sim.nodes.marker_cdr import marker_array_cdr  # noqa: E402
from polibot_sim.nodes.terrain_display import scene_markers  # noqa: E402
from polibot_sim.terrain.display import DisplayGrid, MeshCache  # noqa: E402

DOMAIN = 101  # a benchmark's ROS domain (bench_node.py has 100)


def worlds():
    from polibot_sim.terrain.vineyard import node_ground
    from polibot_sim.terrain.world import make_world
    return {"flat (unbounded)": make_world("flat"), "iso_f (2-D, unbounded)": make_world("iso_f"),
            "vineyard (10 rows x 100 m)": node_ground("vineyard")}


def best(fn, repeat: int):
    out, t = None, float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        t = min(t, time.perf_counter() - t0)
    return out, t


def rclpy_bytes(specs) -> bytes:
    """The same markers through rclpy's message objects (the way this module avoids)."""
    from geometry_msgs.msg import Point
    from rclpy.serialization import serialize_message
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray
    arr = MarkerArray()
    for s in specs:
        m = Marker(ns=s.ns, id=s.id, type=s.type, action=s.action)
        m.header.frame_id = s.frame_id
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in s.position)
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in s.scale)
        m.color = ColorRGBA(r=s.color[0], g=s.color[1], b=s.color[2], a=s.color[3])
        m.points = [Point(x=a, y=b, z=c) for a, b, c in s.points.tolist()]
        arr.markers.append(m)
    return serialize_message(arr)


def publish_cost(data: bytes, repeat: int) -> float:
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN)
    node = rclpy.create_node("bench_terrain_display", context=ctx)
    q = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    pub = node.create_publisher(MarkerArray, "/terrain/markers", q)
    got = []
    node.create_subscription(MarkerArray, "/terrain/markers", lambda m: got.append(1), q, raw=True)
    while pub.get_subscription_count() < 1:
        rclpy.spin_once(node, timeout_sec=0.05)
    _, t = best(lambda: pub.publish(data), repeat)
    node.destroy_node()
    rclpy.shutdown(context=ctx)
    return t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    grid = DisplayGrid()
    print(f"window: {grid}; best of {args.repeat}")
    print(f"{'world':28s} {'triangles':>9s} {'posts':>5s} {'MB':>6s} {'afresh s':>9s} {'re-centred s':>12s} "
          f"{'heights new':>11s} {'CDR ms':>7s} {'rclpy msg s':>11s} {'publish ms':>10s}")
    for name, w in worlds().items():
        x, y, _ = w.start

        def afresh():
            return MeshCache(w, grid).mesh((x, y))
        mesh, t_fresh = best(afresh, args.repeat)
        cache = MeshCache(w, grid)
        cache.mesh((x, y))
        n0 = cache.evaluated
        _, t_re = best(lambda: MeshCache.mesh(cache, (x + 1.0, y)), 1)
        specs = scene_markers(w, mesh)
        data, t_cdr = best(lambda: marker_array_cdr(specs), args.repeat)
        _, t_rclpy = best(lambda: rclpy_bytes(specs), args.repeat)
        t_pub = publish_cost(data, args.repeat)
        print(f"{name:28s} {len(mesh.triangles):9d} {len(w.posts):5d} {len(data) / 1e6:6.2f} {t_fresh:9.3f} "
              f"{t_re:12.3f} {cache.evaluated - n0:11d} {t_cdr * 1e3:7.1f} {t_rclpy:11.2f} {t_pub * 1e3:10.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
