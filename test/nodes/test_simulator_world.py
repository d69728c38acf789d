"""The simulator node on a world file (issue 23 item 2): ``world:=FILE`` builds the twin on any world YAML, its
start is the file's, and its ``origin:`` is the geodetic origin the GNSS fixes are computed from (over real DDS);
a bad world file is one line, exit 2; ``terrain:=vineyard`` names the shipped example."""
import math
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pymap3d
import pytest
from ros_client import node_env, ros_domain

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ros")]

DOMAIN_ID = ros_domain(40)
ROOT = Path(__file__).resolve().parents[2]
ORIGIN = (41.108, 16.878, 12.0)  # Bari (Politecnico): not the config's origin (Piedmont)
WORLD = f"""name: two_rows
rows: {{count: 2, spacing: 2.5, length: 10, headland: 4}}
posts: {{spacing: 5}}
ground: {{slope_along: 3.0}}
start: {{x: 2.0, y: 0.4, yaw_deg: 30}}
origin: {{latitude: {ORIGIN[0]}, longitude: {ORIGIN[1]}, altitude: {ORIGIN[2]}}}
"""

pytest.importorskip("rclpy")
from sim_node import simulator  # noqa: E402

from polibot_sim.config import load_config  # noqa: E402


def test_world_file_sets_the_start_and_the_gnss_origin(tmp_path):
    (tmp_path / "w.yaml").write_text(WORLD)
    with simulator(tmp_path / "world.log", DOMAIN_ID, world=str(tmp_path / "w.yaml"), real_time_factor=0.0,
                   noise=False, **{"rates.imu": 0.0}) as sim:
        sim.wait_for(lambda: "/gps/fix" in sim.latest and "/ground_truth/odom" in sim.latest, 60.0,
                     "/gps/fix and /ground_truth/odom received")
        t = sim.now()
        sim.wait_until(t + 0.2)
        fix = sim.window("/gps/fix", t, t + 0.2)[-1][1]
        odom = sim.window("/ground_truth/odom", t, t + 0.2)[-1][1]
        log = sim.log.read_text()
    assert "terrain two_rows" in log, log[-2000:]
    p = odom.pose.pose.position
    assert math.hypot(p.x - 2.0, p.y - 0.4) < 0.02  # the file's start, at rest
    # the fix is the primary antenna (config sensors.gps_position, in base_link's frame) in the file's ENU origin
    q = odom.pose.pose.orientation
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.array([q.w, q.x, q.y, q.z]))
    want = np.array([p.x, p.y, p.z]) + R.reshape(3, 3) @ np.array(load_config()["sensors.gps_position"])
    e, n, u = pymap3d.geodetic2enu(fix.latitude, fix.longitude, fix.altitude, *ORIGIN)
    print(f"\nfix at ENU ({e:.4f}, {n:.4f}, {u:.4f}) of the world's origin; the antenna at "
          f"({want[0]:.4f}, {want[1]:.4f}, {want[2]:.4f})")
    assert np.abs(np.array([e, n, u]) - want).max() < 0.005


def test_a_bad_world_file_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "w.yaml").write_text("rows: {count: 2, spacing: 0.1, length: 10}\n")
    proc = subprocess.run([sys.executable, "-m", "polibot_sim.nodes.simulator", "--ros-args", "-p",
                           f"world:={tmp_path / 'w.yaml'}"], cwd=ROOT, env=node_env(DOMAIN_ID), capture_output=True,
                          text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2 and "Traceback" not in out, out
    lines = [ln for ln in out.splitlines() if ln.startswith("simulator:")]
    assert lines == [f"simulator: world '{tmp_path / 'w.yaml'}': rows.spacing = 0.1; expected a number in [0.5, 50] "
                     "m (row centre to row centre)"], out


def test_terrain_vineyard_is_the_shipped_world():
    from polibot_sim.terrain.vineyard import load_world, node_ground, shipped_world
    w, ref = node_ground("vineyard"), load_world(shipped_world("vineyard"))
    assert (w.name, w.bounds, w.posts, w.start) == (ref.name, ref.bounds, ref.posts, ref.start)
    assert len(w.posts) == 210 and node_ground("flat") == "flat"
