"""Soak of the simulator node (issue 23): teleop-like random commands on a world, for a given wall time.

    python bench/soak.py --minutes 10 --rtf 0                       # the vineyard as fast as it goes
    python bench/soak.py --minutes 3 --rtf 0 --terrain flat         # flat ground beside it
    python bench/soak.py --minutes 60 --rtf 1 --out /tmp/soak.json  # an hour at the wall clock's pace

The simulator node (``python -m polibot_sim.nodes.simulator``, ``terrain:=<--terrain>``,
``real_time_factor:=<--rtf>``) runs as a process in its own ROS domain (--domain, default 60; the tests use 40-49
and 120-229 with their shifts, the other benchmarks 100, 101, 110) on localhost, driven over real DDS by the tests'
client (test/support/ros_client.py).  The commands on /cmd_vel are piecewise constant, as a person at a keyboard
or a joystick gives them: a new one every 0.5-3 s of simulated time (so the drive is the same at any pace), within
the robot's limits (drive.max_speed; w_max, the angular rate that puts one belt at max_speed with the other still),
one in --stop-share a stop; seeded (--seed), held at 20 Hz of wall time.  ``--mix forward`` (default) drives
mostly ahead, 0.3-1 max_speed turning within +-0.3 w_max, a fifth of the moves short back-offs (-0.1 to -0.5
max_speed); ``--mix uniform`` draws linear and angular velocity uniform over +-max_speed and +-w_max (a random walk
that stays within metres of the start).  A
driver keeps to the field: within --fence m of the world's edge and heading out, the command turns the robot back
towards the field's centre (counted apart: ``fence commands``); held where it is for 4 simulated s of them (its nose
on a post of the outer row as it turns in), it backs off 2 s, turning at random (``fence_backoff``).  Posts are left
in the way: a random command that drives into one stops against it until a later one backs off.

Every --sample s of wall time (10) it records the node's RSS (/proc/PID/status VmRSS), its CPU time, the simulated
time (/clock), the NaN seen in /ground_truth/odom and /imu/data (every message checked) and whether the robot is on
the world: base_link inside World.bounds (the flat plane's 120 m x 40 m for a 1-D terrain), and its height above
the ground under it within --dz m of its height at the start (checked every 0.05 s of wall time on the newest
odometry).  At the end: SIGINT, the exit status and the wall time to exit (SIGKILL after 30 s).  It prints RSS first
/ last / max and its slope over the second half, the real-time factor achieved (simulated / wall, between the first
and last samples), NaN count, off-world count, exit status, with the load average at the start and the end.
``--out FILE``: a JSON of the series.  Exit status 0 when RSS is flat (second-half slope under 1 MiB per 10 min),
no NaN, never off the world, and the node exits 0 within 2 s of SIGINT; 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test" / "support"))  # the tests' ROS client
sys.path.insert(0, str(ROOT))

from ros_client import RosClient, start_node, wait_for_text  # noqa: E402

START_LINE = "simulator: terrain"  # the node's line once it is built, before its loop
HOLD_HZ = 20.0  # wall Hz at which the current command is re-sent (a teleop's repeat)
POLL_S = 0.05  # wall s between looks at the clock and the newest pose
EXIT_TARGET_S = 2.0
# the fence's way out: the last this many fence commands in a row (0.5 simulated s each) having moved the robot less
# than STUCK_M m mean it is held (its nose on a post of the outer row while it turns in), and it backs off
STUCK_COMMANDS, STUCK_M = 8, 0.3


# -- the ground as the soak sees it ----------------------------------------------------------------------------------
def ground_of(terrain: str):
    """(height(x, y), bounds (xmin, xmax, ymin, ymax)) of what ``terrain:=<terrain>`` gives the node: a 2-D World's
    own, or for a 1-D terrain its profile and the extent of its plane or, lacking one, of its profile."""
    from polibot_sim.terrain import make_terrain
    from polibot_sim.terrain.vineyard import node_ground
    from polibot_sim.terrain.world import World
    g = node_ground(terrain, "")
    if isinstance(g, World):
        b = g.bounds if g.bounds is not None else (-math.inf, math.inf, -math.inf, math.inf)
        return (lambda x, y: float(g.z(x, y))), b, g
    t = make_terrain(g)
    m = re.search(r'type="plane" size="([\d.]+) ([\d.]+)', t.geoms)
    if m:
        sx, sy = float(m.group(1)), float(m.group(2))
        b = (-sx, sx, -sy, sy)
    else:  # a profile extruded 2 m wide
        b = (float(t.profile_x[0]), float(t.profile_x[-1]), -1.0, 1.0)
    return (lambda x, y: float(t.height(x))), b, None


# -- the driver ------------------------------------------------------------------------------------------------------
class Teleop:
    """Piecewise-constant random commands in simulated time, kept to the field by a fence."""

    def __init__(self, seed: int, bounds, max_speed: float, gauge: float, fence: float, stop_share: float,
                 mix: str = "forward"):
        self.rng, self.mix = np.random.default_rng(seed), mix
        self.bounds, self.fence, self.stop_share = bounds, fence, stop_share
        self.v_max, self.w_max = max_speed, 2.0 * max_speed / gauge
        x0, x1, y0, y1 = bounds
        self.centre = tuple((lo + hi) / 2 if math.isfinite(lo + hi) else 0.0 for lo, hi in ((x0, x1), (y0, y1)))
        self.n = {"random": 0, "stop": 0, "fence": 0, "fence_backoff": 0}
        self._streak = []  # the positions at the fence commands of the current run of them, the newest last

    def near_edge(self, x: float, y: float) -> bool:
        x0, x1, y0, y1 = self.bounds
        f = self.fence
        return x < x0 + f or x > x1 - f or y < y0 + f or y > y1 - f

    def next(self, pose) -> tuple[float, float, float]:
        """(v m/s, w rad/s, how long it holds in simulated s) given the newest pose (x, y, yaw) or None."""
        if pose is not None and self.near_edge(pose[0], pose[1]):
            x, y, yaw = pose
            self._streak = (self._streak + [(x, y)])[-STUCK_COMMANDS:]
            x0, y0 = self._streak[0]
            if len(self._streak) == STUCK_COMMANDS and math.hypot(x - x0, y - y0) < STUCK_M:
                # held against something (a post of the outer row, heading in past it): back off, turning
                self._streak = []
                self.n["fence_backoff"] += 1
                return -0.4 * self.v_max, float(self.rng.uniform(-0.5, 0.5)) * self.w_max, 2.0
            err = math.atan2(self.centre[1] - y, self.centre[0] - x) - yaw
            err = math.atan2(math.sin(err), math.cos(err))
            if abs(err) < math.pi / 2:  # already heading in: drive on in
                self.n["fence"] += 1
                return 0.6 * self.v_max, float(np.clip(1.5 * err, -1.0, 1.0)), 0.5
            self.n["fence"] += 1
            return 0.1 * self.v_max, math.copysign(0.5 * self.w_max, err), 0.5
        self._streak = []
        hold = float(self.rng.uniform(0.5, 3.0))
        if self.rng.random() < self.stop_share:
            self.n["stop"] += 1
            return 0.0, 0.0, hold
        self.n["random"] += 1
        if self.mix == "uniform":
            return (float(self.rng.uniform(-self.v_max, self.v_max)),
                    float(self.rng.uniform(-self.w_max, self.w_max)), hold)
        if self.rng.random() < 0.2:  # a short back-off, turning a little
            return (float(self.rng.uniform(-0.5, -0.1)) * self.v_max,
                    float(self.rng.uniform(-0.25, 0.25)) * self.w_max, min(hold, 1.5))
        return (float(self.rng.uniform(0.3, 1.0)) * self.v_max, float(self.rng.uniform(-0.3, 0.3)) * self.w_max, hold)


# -- the probe -------------------------------------------------------------------------------------------------------
def _finite(*vecs) -> bool:
    return all(math.isfinite(getattr(v, k)) for v in vecs for k in ("x", "y", "z") if hasattr(v, k)) and all(
        math.isfinite(v.w) for v in vecs if hasattr(v, "w"))


class Probe(RosClient):
    """The tests' client: /clock, /ground_truth/odom and /imu/data counted and checked for NaN, the newest pose
    kept, /cmd_vel held."""

    def __init__(self, domain: int):
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.qos import qos_profile_sensor_data
        from sensor_msgs.msg import Imu
        super().__init__(domain, "soak_probe")
        self.nan = {"/ground_truth/odom": 0, "/imu/data": 0}
        self.pose = None  # (x, y, z, yaw)
        self.Twist = Twist

        def on_odom(m):
            p, q = m.pose.pose.position, m.pose.pose.orientation
            if not _finite(p, q, m.twist.twist.linear, m.twist.twist.angular):
                self.nan["/ground_truth/odom"] += 1
                return
            self.pose = (p.x, p.y, p.z, math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))

        def on_imu(m):
            if not _finite(m.orientation, m.angular_velocity, m.linear_acceleration):
                self.nan["/imu/data"] += 1
        self.subscribe("/ground_truth/odom", Odometry, 10, keep="count", on_message=on_odom)
        self.subscribe("/imu/data", Imu, qos_profile_sensor_data, keep="count", on_message=on_imu)
        self.track_clock(10, keep="count")
        self.publisher("/cmd_vel", Twist, 10)

    def command(self, v: float, w: float) -> None:
        cmd = self.Twist()
        cmd.linear.x, cmd.angular.z = v, w
        self.hold("/cmd_vel", cmd, HOLD_HZ)


# -- the process -----------------------------------------------------------------------------------------------------
def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stop(proc) -> tuple[int | None, float]:
    """SIGINT, then the exit status and the wall seconds to exit (None: SIGKILLed after 30 s)."""
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    try:
        rc = proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        rc = None
    return rc, time.monotonic() - t0


# -- the soak --------------------------------------------------------------------------------------------------------
class OnWorld:
    """Whether base_link is on the world: inside its bounds, its height above the ground under it within *tol* m
    of the first one seen after *settle* s of simulated time."""

    def __init__(self, height, bounds, tol: float, settle: float = 1.0):
        self.height, self.bounds, self.tol, self.settle = height, bounds, tol, settle
        self.dz0 = None
        self.checks = self.off = 0
        self.dz_range = [math.inf, -math.inf]
        self.first_off = None

    def check(self, pose, t_sim: float) -> None:
        if pose is None or t_sim < self.settle:
            return
        x, y, z, _ = pose
        dz = z - self.height(x, y)
        if self.dz0 is None:
            self.dz0 = dz
        self.checks += 1
        self.dz_range = [min(self.dz_range[0], dz), max(self.dz_range[1], dz)]
        x0, x1, y0, y1 = self.bounds
        if not (x0 <= x <= x1 and y0 <= y <= y1) or abs(dz - self.dz0) > self.tol:
            self.off += 1
            if self.first_off is None:
                self.first_off = {"t_sim": t_sim, "x": x, "y": y, "dz": dz}


def sample(proc, probe: Probe, onw: OnWorld, t0: float) -> dict:
    with probe.lock:
        pose, clock, nan = probe.pose, probe.clock, dict(probe.nan)
        counts = {k: probe.counts[k] for k in ("/clock", "/ground_truth/odom", "/imu/data")}
    return {"wall_s": time.monotonic() - t0, "sim_s": clock, "rss_kib": rss_kib(proc.pid),
            "cpu_s": cpu_seconds(proc.pid), "nan": nan, "off_world": onw.off, "checks": onw.checks,
            "pose": None if pose is None else [round(v, 4) for v in pose], "counts": counts,
            "load1": os.getloadavg()[0]}


def drive(proc, probe: Probe, teleop: Teleop, onw: OnWorld, wall_s: float, every: float) -> list[dict]:
    """Commands until *wall_s* s of wall time have passed, a sample every *every* s; the samples."""
    t0 = time.monotonic()
    samples = [sample(proc, probe, onw, t0)]
    next_cmd, next_sample = -math.inf, every
    while time.monotonic() - t0 < wall_s:
        if proc.poll() is not None:
            print(f"the node exited early (rc {proc.poll()})", flush=True)
            break
        with probe.lock:
            t_sim, pose = probe.clock, probe.pose
        if t_sim >= next_cmd:
            v, w, hold = teleop.next(None if pose is None else (pose[0], pose[1], pose[3]))
            probe.command(v, w)
            next_cmd = t_sim + hold
        onw.check(pose, t_sim)
        if time.monotonic() - t0 >= next_sample:
            samples.append(sample(proc, probe, onw, t0))
            next_sample += every
            s = samples[-1]
            print(f"  wall {s['wall_s']:7.1f} s  sim {s['sim_s']:8.1f} s  RSS {s['rss_kib'] / 1024:7.1f} MiB  "
                  f"NaN {sum(s['nan'].values())}  off-world {s['off_world']}  pose {s['pose']}  "
                  f"load {s['load1']:.2f}", flush=True)
        time.sleep(POLL_S)
    samples.append(sample(proc, probe, onw, t0))
    return samples


def _movement(samples: list[dict]) -> tuple[float, float]:
    """The path length between the samples' poses (m), and the longest simulated time the robot stayed within
    STUCK_M of one place (s): a driver held at the field's side shows as a long stretch."""
    pts = [(s["sim_s"], s["pose"][:2]) for s in samples if s["pose"] is not None]
    if len(pts) < 2:
        return 0.0, 0.0
    t = np.array([p[0] for p in pts])
    xy = np.array([p[1] for p in pts], float)
    moved = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    still, i = 0.0, 0
    for j in range(1, len(pts)):
        while np.hypot(*(xy[j] - xy[i])) >= STUCK_M:
            i += 1
        still = max(still, float(t[j] - t[i]))
    return moved, still


def summary(samples: list[dict], rc, exit_s: float, teleop: Teleop, onw: OnWorld) -> dict:
    rss = np.array([s["rss_kib"] for s in samples], dtype=float) / 1024.0
    wall = np.array([s["wall_s"] for s in samples])
    half = wall >= wall[-1] / 2
    slope = float(np.polyfit(wall[half], rss[half], 1)[0]) * 600.0 if half.sum() >= 2 else math.nan
    a, b = samples[0], samples[-1]
    moved, still = _movement(samples)
    return {"distance_m": moved, "longest_still_sim_s": still,
            "rss_first_mib": float(rss[0]), "rss_last_mib": float(rss[-1]), "rss_max_mib": float(rss.max()),
            "rss_slope_second_half_mib_per_10min": slope,
            "rtf": (b["sim_s"] - a["sim_s"]) / (b["wall_s"] - a["wall_s"]), "sim_s": b["sim_s"],
            "wall_s": b["wall_s"], "node_cores": (b["cpu_s"] - a["cpu_s"]) / (b["wall_s"] - a["wall_s"]),
            "nan": b["nan"], "off_world": onw.off, "on_world_checks": onw.checks, "first_off": onw.first_off,
            "dz0": onw.dz0, "dz_range": onw.dz_range, "commands": teleop.n, "exit_status": rc, "exit_s": exit_s,
            "load_start": a["load1"], "load_end": b["load1"]}


def report(r: dict, a) -> None:
    print(f"\nsoak: terrain:={a.terrain} real_time_factor:={a.rtf:g}, {r['wall_s'] / 60:.1f} min wall, "
          f"{r['sim_s']:.0f} s simulated, seed {a.seed}, --mix {a.mix}; load average {r['load_start']:.2f} at the "
          f"start, {r['load_end']:.2f} at the end (1 min, {os.cpu_count()} cores)")
    print(f"  RSS first {r['rss_first_mib']:.1f} MiB, last {r['rss_last_mib']:.1f}, max {r['rss_max_mib']:.1f}; "
          f"slope over the second half {r['rss_slope_second_half_mib_per_10min']:+.2f} MiB per 10 min")
    print(f"  real-time factor achieved {r['rtf']:.2f}x (simulated / wall), node CPU {r['node_cores']:.2f} cores")
    print(f"  NaN: /ground_truth/odom {r['nan']['/ground_truth/odom']}, /imu/data {r['nan']['/imu/data']}")
    dz = r["dz_range"]
    print(f"  off the world: {r['off_world']} of {r['on_world_checks']} checks (base_link above the ground "
          f"{dz[0]:.3f}-{dz[1]:.3f} m, {r['dz0']:.3f} at the start; tolerance {a.dz} m); first off: {r['first_off']}")
    print(f"  commands: {r['commands']}; driven {r['distance_m']:.0f} m between the samples, the longest still "
          f"{r['longest_still_sim_s']:.0f} simulated s")
    print(f"  SIGINT: exit status {r['exit_status']} after {r['exit_s']:.2f} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="wall minutes of driving")
    ap.add_argument("--rtf", type=float, default=0.0, help="the node's real_time_factor (0: as fast as it goes)")
    ap.add_argument("--terrain", default="vineyard", help="the node's terrain (vineyard, flat, iso_f, ...)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--domain", type=int, default=60, help="ROS_DOMAIN_ID (the tests use 40-49, 120-229)")
    ap.add_argument("--sample", type=float, default=10.0, help="wall seconds between samples")
    ap.add_argument("--fence", type=float, default=3.0, help="m from the world's edge where the driver turns in")
    ap.add_argument("--stop-share", type=float, default=0.15, help="share of the commands that are stops")
    ap.add_argument("--mix", choices=("forward", "uniform"), default="forward",
                    help="forward: mostly ahead (0.3-1 of max_speed, turning within 0.3 of the angular limit), "
                         "a fifth short back-offs; uniform: linear and angular uniform over their whole limits")
    ap.add_argument("--dz", type=float, default=0.1, help="m: base_link's height above the ground may move so much")
    ap.add_argument("--out", help="a JSON of the series")
    a = ap.parse_args(argv)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    from polibot_sim.config import load_config
    cfg = load_config()
    height, bounds, _ = ground_of(a.terrain)
    teleop = Teleop(a.seed, bounds, cfg["drive.max_speed"], cfg["geometry.track_gauge"], a.fence, a.stop_share,
                    a.mix)
    onw = OnWorld(height, bounds, a.dz)
    log = Path(tempfile.mkdtemp(prefix="soak_")) / "simulator.log"
    print(f"soak: terrain:={a.terrain} real_time_factor:={a.rtf:g} for {a.minutes:g} min, ROS_DOMAIN_ID={a.domain}, "
          f"bounds {bounds}, node log {log}", flush=True)
    proc = start_node("simulator", log, a.domain, [f"terrain:={a.terrain}", f"real_time_factor:={a.rtf:g}",
                                                   "diagnostics_period:=10.0"])
    probe = None
    try:
        wait_for_text(log, START_LINE, 180.0, proc)
        probe = Probe(a.domain)
        probe.wait_clock(0.1, timeout=60.0)
        samples = drive(proc, probe, teleop, onw, a.minutes * 60.0, a.sample)
        probe.release()
    finally:
        if probe is not None:
            probe.close()
        rc, exit_s = stop(proc) if proc.poll() is None else (proc.poll(), 0.0)
        proc.log_handle.close()
    r = summary(samples, rc, exit_s, teleop, onw)
    report(r, a)
    if a.out:
        Path(a.out).write_text(json.dumps({"args": vars(a), "summary": r, "samples": samples}, indent=1))
    ok = (abs(r["rss_slope_second_half_mib_per_10min"]) < 1.0 and not sum(r["nan"].values()) and not r["off_world"]
          and rc == 0 and exit_s <= EXIT_TARGET_S)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
