"""Benchmark: what vine-row posts cost the physics (issue 23 item 2), and why the model holds only those near the
robot (polibot_sim.model.posts.PostPool).

    python bench/posts_cost.py            # 3 rounds, 6 s simulated each
    python bench/posts_cost.py --rounds 5 --seconds 10

Side by side, alternating (a busy machine moves all alike), best of the rounds: the real-time factor (simulated s per
CPU s of Twin.step, after the build) driving straight down a lane at 0.8 m/s of the shipped vineyard's rows and
posts on level ground without roughness (so only the posts differ), with

* ``none``: the rows without posts;
* ``pool``: the posts near the robot in the model (the default: POOL_RADIUS 3 m, a handful of geoms);
* ``all``: every post of the field in the model (the pool's radius beyond the field: 210 geoms).
"""
import argparse
import time

from polibot_sim.config import load_config
from polibot_sim.physics.core import Twin
from polibot_sim.terrain.vineyard import load_world

WORLD = """rows: {count: 10, spacing: 2.5, length: 100, headland: 8}
%s
start: {lane: 5, end: head}
"""
POSTS = "posts: {spacing: 5, radius: 0.04, height: 1.8}"


def _world(tmp, posts: bool):
    p = tmp / f"w_{int(posts)}.yaml"
    p.write_text(WORLD % (POSTS if posts else ""))
    return load_world(p)


def rtf(cfg, world, seconds: float, radius: float | None) -> tuple[float, int]:
    import polibot_sim.model.posts as P
    keep = P.POOL_RADIUS, P.MAX_SLOTS
    if radius is not None:
        P.POOL_RADIUS, P.MAX_SLOTS = radius, 100_000
    try:
        tw = Twin(cfg, terrain=world)
    finally:
        P.POOL_RADIUS, P.MAX_SLOTS = keep
    w = 0.8 / tw.r_s
    tw.set_sprocket_speed(w, w)
    tw.advance(0.5)
    t0 = time.process_time()
    tw.advance(seconds)
    return seconds / (time.process_time() - t0), (tw.posts.slots if tw.posts is not None else 0)


def main(argv=None) -> int:
    import tempfile
    from pathlib import Path
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=6.0)
    a = ap.parse_args(argv)
    cfg = load_config()
    with tempfile.TemporaryDirectory() as d:
        worlds = {"none": (_world(Path(d), False), None), "pool": (_world(Path(d), True), None),
                  "all": (_world(Path(d), True), 1.0e4)}
        best: dict[str, float] = {}
        geoms: dict[str, int] = {}
        for _ in range(a.rounds):
            for name, (world, radius) in worlds.items():
                r, n = rtf(cfg, world, a.seconds, radius)
                best[name] = max(best.get(name, 0.0), r)
                geoms[name] = n
    for name in worlds:
        print(f"{name:5s} {geoms[name]:4d} post geoms: {best[name]:6.1f}x real time (best of {a.rounds}), "
              f"{best['none'] / best[name]:.3f} the cost without posts")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
