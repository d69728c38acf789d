"""The simulator node over real DDS: one node process shared by the module's tests (they run in order and
build on each other's state: rest, drive, watchdog stop, turn, bad input, PWM, reset).

Times are simulation times from /clock and the header stamps; the node runs at real_time_factor 2, its
watchdog on simulation time (cmd_timeout_clock:=sim; test_cmd_timeout_clock.py tests the wall-clock default).
The node's process and its client (every topic subscribed, the command held at 50 Hz): support/sim_node.py."""
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from ros_client import node_env, ros_domain

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ros")]

DOMAIN_ID = ros_domain(150)
DOMAIN_ID_STAMPED = ros_domain(160)  # a second node, alone in its own domain
ROOT = Path(__file__).resolve().parents[2]
YAW0 = 0.3  # rad: initial heading, not zero so that frame mix-ups show
X0, Y0 = -0.7, 0.4
ORIGIN = (44.9, 7.5, 200.0)
RTF = 2.0
# cmd_timeout, s of simulation time: 0.75 s of wall time at RTF 2. At 0.5 s (0.25 s of wall time) a CI run on a
# loaded machine failed the drive test at 0.40 m/s for 0.5: the client's 50 Hz sender had stalled past the timeout
TIMEOUT = 1.5
V0_BATT, R_MOTOR = 25.2, 0.18  # config drive.battery_voltage, drive.motor_resistance

pytest.importorskip("rclpy")
from geometry_msgs.msg import Twist  # noqa: E402
from sim_node import TOPICS, simulator, speed  # noqa: E402
from sim_node import yaw as _yaw  # noqa: E402
from std_msgs.msg import Float32MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from polibot_sim.nodes.sim_params import BY_NAME  # noqa: E402


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    with simulator(tmp_path_factory.mktemp("sim") / "simulator.log", DOMAIN_ID, real_time_factor=RTF, noise=True,
                   seed=1, cmd_timeout=TIMEOUT, cmd_timeout_clock="sim", **{"initial_pose.x": X0, "initial_pose.y": Y0,
                                                  "initial_pose.yaw": YAW0, "origin.latitude": ORIGIN[0],
                                                  "origin.longitude": ORIGIN[1], "origin.altitude": ORIGIN[2],
                                                  "diagnostics_period": 1.0}) as client:
        yield client


def alive(sim):
    assert sim.proc.poll() is None, "the simulator died:\n" + sim.log.read_text()[-3000:]
    t = sim.now()
    sim.wait(0.05)  # and its clock still runs
    assert sim.now() > t


def test_rates_frames_clock_and_imu_at_rest(sim):
    t0 = sim.now()
    sim.wait(3.0)
    t1 = t0 + 3.0
    for topic, (_, rate, frame) in TOPICS.items():
        got = sim.window(topic, t0, t1)
        assert len(got) > 5, f"{topic}: {len(got)} messages"
        stamps = np.array([t for t, _ in got])
        if frame is None:
            # no header: the client's own clock lags when it is loaded and stamps a backlog with one time (58.7 and
            # 60.2 Hz measured for 50 by the first-to-last span and by the count, under full load); the time the
            # node published each one (source_times: its source timestamp between the /clock messages') does not
            src = sim.source_times(topic)
            stamps = src[(src >= t0) & (src <= t1)]
            assert len(stamps) > 5, f"{topic}: {len(stamps)} messages published in the window"
        measured = (len(stamps) - 1) / (stamps[-1] - stamps[0])
        assert measured == pytest.approx(rate, rel=0.10), topic
        if frame is not None:
            assert {m.header.frame_id for _, m in got} == {frame}, topic
    gt = sim.window("/ground_truth/odom", t0, t1)
    assert {m.child_frame_id for _, m in gt} == {"base_link"}
    clock = np.array([t for t, _ in sim.window("/clock", t0, t1)])
    # the node's clock steps one control period (10 ms) a message, 100 Hz of simulated time. The client keeps its
    # /clock queue shallow (depth 100, so that its "now" does not lag) and, loaded, drops some: 86 Hz received in a
    # CI rehearsal, every gap a whole number of periods. So: each step it saw is a whole number of periods, most
    # of them one, and it saw most of the window's
    periods = np.diff(clock) / 0.01
    assert np.all(periods > 0.5) and np.allclose(periods, np.round(periods), atol=1e-6), periods
    assert np.median(np.round(periods)) == 1 and len(clock) >= 0.5 * 100 * (t1 - t0), len(clock)
    js = sim.window("/joint_states", t0, t1)[-1][1]
    assert js.name[:2] == ["left_sprocket_joint", "right_sprocket_joint"] and len(js.name) > 2
    assert len(js.position) == len(js.velocity) == len(js.effort) == len(js.name)
    # IMU at rest: specific force +g on z (mean of ~300 samples, sigma 0.02 each), heading = ground truth
    imu = sim.window("/imu/data", t0, t1)
    acc = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for _, m in imu])
    assert acc[:, 2].mean() == pytest.approx(9.81, abs=0.05)
    assert np.abs(acc[:, :2].mean(axis=0)).max() < 0.05
    assert imu[0][1].orientation_covariance[0] > 0 and imu[0][1].linear_acceleration_covariance[8] > 0
    gt_yaw = {round(t, 3): _yaw(m.pose.pose.orientation) for t, m in gt}
    dyaw = [_yaw(m.orientation) - gt_yaw[round(t, 3)] for t, m in imu if round(t, 3) in gt_yaw]
    assert len(dyaw) > 100
    assert abs(np.mean(dyaw)) < 0.005 and abs(gt_yaw[round(gt[-1][0], 3)] - YAW0) < 0.01
    p = gt[-1][1].pose.pose.position
    assert (p.x, p.y) == pytest.approx((X0, Y0), abs=0.02)
    bat = sim.window("/battery", t0, t1)[-1][1]
    assert 20.0 < bat.voltage <= V0_BATT + 1e-5  # float32
    diag = sim.window("/diagnostics", 0.0, 1e9)
    assert diag and any(kv.key == "real_time_factor" for kv in diag[-1][1].status[0].values)


def test_forward_at_half_a_metre_per_second(sim):
    msg = Twist()
    msg.linear.x = 0.5
    sim.hold(msg)
    sim.wait(1.0)  # 0.5 s ramp at max_accel 1 m/s^2, then settle
    t0 = sim.now()
    sim.wait(2.0)
    t1 = t0 + 2.0
    gt = sim.window("/ground_truth/odom", t0, t1)
    (ta, a), (tb, b) = gt[0], gt[-1]
    pa, pb = a.pose.pose.position, b.pose.pose.position
    d = math.hypot(pb.x - pa.x, pb.y - pa.y)
    gap = sim.max_send_gap  # a stalled sender lets the watchdog stop the robot: say so when it did
    assert d / (tb - ta) == pytest.approx(0.5, rel=0.10), f"the longest gap between commands {gap:.2f} s of wall time"
    assert math.atan2(pb.y - pa.y, pb.x - pa.x) == pytest.approx(YAW0, abs=0.05)  # along the heading
    assert np.mean([m.twist.twist.linear.x for _, m in gt]) == pytest.approx(0.5, rel=0.10)  # body frame x
    bat = [m for _, m in sim.window("/battery", t0, t1)]
    assert max(b.current for b in bat) < 0  # sensor_msgs/BatteryState: negative while discharging
    assert max(b.voltage for b in bat) < V0_BATT  # the pack sags under load
    for topic in ("/gps/fix", "/gps/aux/fix"):
        fixes = sim.window(topic, t0, t1)
        ts = np.array([t for t, _ in fixes])
        enu = np.array([pymap3d.geodetic2enu(m.latitude, m.longitude, m.altitude, *ORIGIN) for _, m in fixes])
        ve, vn = (np.polyfit(ts, enu[:, k], 1)[0] for k in (0, 1))  # least squares over ~20 noisy fixes
        assert math.hypot(ve, vn) == pytest.approx(0.5, rel=0.10), topic
        assert math.atan2(vn, ve) == pytest.approx(YAW0, abs=0.1), topic


def test_watchdog_stops_the_robot(sim):
    """The watchdog stops the sprockets; the hull, on the compliant belt-ground shear (K = 1 cm, a 5 Hz mode)
    and its suspension, rocks for a few tenths of a second and settles.  Bounds: still driving before the
    timeout; under 10 % of the speed from 0.4 s after it (two periods of the 5 Hz shear mode); and no more
    travel after it than the braking distance at the sliding friction, v^2 / (2 mu_d g) = 18 mm at 0.5 m/s,
    plus the shear limit 5 K = 50 mm."""
    t_last = sim.release()
    sim.wait_until(t_last + TIMEOUT + 1.0)
    gt = sim.window("/ground_truth/odom", t_last, t_last + TIMEOUT + 1.0)
    before = [speed(m) for t, m in gt if t <= t_last + TIMEOUT - 0.1]
    after = [speed(m) for t, m in gt if t >= t_last + TIMEOUT + 0.4]
    assert min(before) > 0.4  # still driving on the last command until the timeout
    assert max(after) < 0.05
    p = [(m.pose.pose.position.x, m.pose.pose.position.y) for t, m in gt if t >= t_last + TIMEOUT]
    assert math.hypot(p[-1][0] - p[0][0], p[-1][1] - p[0][1]) < 0.018 + 0.05


def test_raising_cmd_timeout_does_not_revive_a_stale_command(sim):
    """issue 14 cause 8: after the watchdog stopped the robot, raising cmd_timeout to 1000 s must not make it drive
    off on the stale command (an expired command stays expired); an out-of-range value is refused with the
    start-up check's reason."""
    msg = Twist()
    msg.linear.x = 0.5
    sim.hold(msg)
    sim.wait(1.0)
    t_last = sim.release()
    sim.wait_until(t_last + TIMEOUT + 0.5)  # stopped
    assert sim.set_param("cmd_timeout", 1000.0).successful
    t0 = sim.now()
    sim.wait(1.0)
    assert max(speed(m) for _, m in sim.window("/ground_truth/odom", t0, t0 + 1.0)) < 0.05  # not revived
    res = sim.set_param("cmd_timeout", 0.0)  # rclpy's own test of the descriptor's range: its words, our range
    lo, hi = BY_NAME["cmd_timeout"].range
    assert not res.successful and all(w in res.reason for w in ("cmd_timeout", "0.0", f"{lo}", f"{hi}")), res.reason
    assert sim.set_param("cmd_timeout", TIMEOUT).successful


def _turn(sim, w, seconds=2.0):
    msg = Twist()
    msg.angular.z = w
    sim.hold(msg)
    sim.wait(0.5)
    t0 = sim.now()
    sim.wait(seconds)
    gt = sim.window("/ground_truth/odom", t0, t0 + seconds)
    yaw = np.unwrap([_yaw(m.pose.pose.orientation) for _, m in gt])
    pa, pb = gt[0][1].pose.pose.position, gt[-1][1].pose.pose.position
    return (yaw[-1] - yaw[0]) / (gt[-1][0] - gt[0][0]), math.hypot(pb.x - pa.x, pb.y - pa.y)


def test_turns_on_the_spot_in_the_commanded_direction(sim):
    # kinematic yaw rate 0.6 rad/s; skid steering on Coulomb pads gives about half of it (physics notes)
    rate, drift = _turn(sim, 0.6)
    assert 0.15 < rate <= 0.6 * 1.05 and drift < 0.1
    rate, drift = _turn(sim, -0.6)
    assert -0.6 * 1.05 <= rate < -0.15 and drift < 0.1
    sim.release()
    sim.wait(TIMEOUT + 0.3)


def test_nan_command_rejected_last_valid_kept(sim):
    good = Twist()
    good.linear.x = 0.4
    sim.hold(good)
    sim.wait(1.2)
    bad = Twist()
    bad.linear.x = float("nan")
    sim.hold(bad)
    t0 = sim.now()
    sim.wait(0.3)  # shorter than the timeout: the last valid command still drives
    gt = sim.window("/ground_truth/odom", t0 + 0.05, t0 + 0.3)
    assert np.mean([speed(m) for _, m in gt]) == pytest.approx(0.4, rel=0.10)
    inf = Twist()
    inf.angular.z = float("inf")
    sim.hold(inf)
    sim.wait(0.1)
    sim.release()
    alive(sim)
    assert "/cmd_vel rejected" in sim.log.read_text()
    sim.wait(TIMEOUT + 0.3)  # rejected commands do not feed the watchdog: the robot stops
    assert speed(sim.window("/ground_truth/odom", sim.now() - 0.1, sim.now())[-1][1]) < 0.05


def test_pwm_wrong_length_and_nan_rejected(sim):
    t0 = sim.now()
    # first (the warning is throttled to one a second): issue 14 cause 10, printed whole it was a 60 KB log line
    sim.hold(Float32MultiArray(data=[0.25] * 10_000))
    sim.wait(0.3)
    sim.hold(Float32MultiArray(data=[0.5, 0.5, 0.5]))
    sim.wait(0.3)
    sim.hold(Float32MultiArray(data=[float("nan"), 0.5]))
    sim.wait(0.3)
    sim.release()
    alive(sim)
    gt = sim.window("/ground_truth/odom", t0, sim.now())
    assert max(speed(m) for _, m in gt) < 0.05  # never driven
    lines = [ln for ln in sim.log.read_text().splitlines() if "/motors/pwm rejected" in ln]
    assert any("got 10000: 10000 values [0.25, 0.25, 0.25, 0.25, ...]" in ln for ln in lines), lines
    assert max(len(ln) for ln in lines) < 300  # summarised: the length and the first values


def test_pwm_above_one_is_clamped_and_logged_once_then_reset(sim):
    t0 = sim.now()
    sim.hold(Float32MultiArray(data=[2.0, 2.0]))
    sim.wait(0.15)
    sim.release()
    alive(sim)
    text = sim.log.read_text()
    assert text.count("clamped to [-1, 1]") == 1  # many messages above 1, one log line
    cur = np.array([m.data for _, m in sim.window("/motors/current", t0, sim.now())])
    # |i| <= |d| V_batt / R while the motor speeds up from rest: duty 1 bounds it by V0/R (+ sensor noise);
    # an unclamped duty of 2 could draw up to twice that
    assert len(cur) > 3 and cur.max() <= V0_BATT / R_MOTOR + 0.5
    gt = sim.window("/ground_truth/odom", t0, sim.now())
    assert gt[-1][1].pose.pose.position.x > gt[0][1].pose.pose.position.x  # it drove forward
    # ~/reset: back to the initial pose, the clock keeps running forward
    assert sim.reset_cli.wait_for_service(timeout_sec=5.0)
    t_before = sim.now()
    res = sim.call(sim.reset_cli, Trigger.Request(), timeout=10.0)
    assert res.success, res
    sim.wait(0.3)
    gt = sim.window("/ground_truth/odom", t_before, sim.now())
    p = gt[-1][1].pose.pose.position
    assert (p.x, p.y) == pytest.approx((X0, Y0), abs=0.02)
    assert _yaw(gt[-1][1].pose.pose.orientation) == pytest.approx(YAW0, abs=0.01)
    clock = [t for t, _ in sim.window("/clock", t_before - 1.0, 1e9)]
    assert np.all(np.diff(clock) > 0)
    alive(sim)


def test_a_burst_of_300_resets_is_answered(sim):
    """300 asynchronous ~/reset calls at once are all answered (the service's queue was rclpy's default 10:
    22 of 300 answered)."""
    assert sim.burst_cli.wait_for_service(timeout_sec=5.0)
    futs = [sim.burst_cli.call_async(Trigger.Request()) for _ in range(300)]
    sim.wait_futures(futs, 120.0, "resets answered")
    assert sum(f.done() for f in futs) == 300
    assert all(f.result().success for f in futs)
    alive(sim)


@pytest.mark.parametrize("name, value", [("initial_pose.x", ".nan"), ("rates.imu", "-5.0"), ("cmd_timeout", "0.0"),
                                         ("cmd_timeout", "-1"), ("seed", "-1"), ("noise", "5"),
                                         ("suspension", "loose"), ("config", "BINARY")])
def test_bad_start_up_parameter_exits_2_with_one_line(tmp_path, name, value):
    """issue 14 cause 9, issue 11 item 3: start-up parameters pass the run-time check (one declaration, one check
    for both; cmd_timeout:=-1 was accepted at start and refused at run time): one line, exit 2."""
    if value == "BINARY":
        value = tmp_path / "robot.yaml"
        value.write_bytes(bytes(range(256)) * 8)
    try:
        proc = subprocess.run([sys.executable, "-m", "polibot_sim.nodes.simulator", "--ros-args", "-p",
                               f"{name}:={value}"], cwd=ROOT, env=node_env(DOMAIN_ID_STAMPED), capture_output=True,
                              text=True, timeout=60)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"{name}:={value} accepted: the node was still running after 60 s") from exc
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out
    lines = [ln for ln in out.splitlines() if ln.startswith("simulator:")]
    assert len(lines) == 1 and f"parameter {name} = " in lines[0] and "Traceback" not in out, out
    if name != "config":  # the words of the one check, which set_parameters gives at run time too
        assert lines[0].endswith(f"; expected {BY_NAME[name].expected()}"), lines[0]


def test_twist_stamped_at_full_speed(tmp_path, sim):
    """cmd_vel_stamped:=true takes TwistStamped; at real_time_factor 0 the commands are still served."""
    sim.release()  # the shared node idles (watchdog) meanwhile
    # the watchdog on the wall clock, 5 s: at real_time_factor 0 the twin runs > 12x real time, and a watchdog of
    # 60 s of simulation time (a few seconds of wall time) was once tripped by the client's sender, stalled on a
    # machine loaded with a busy loop per core (bench/flaky.py: the window's mean speed 0.44 for 0.5)
    with simulator(tmp_path / "stamped.log", DOMAIN_ID_STAMPED, real_time_factor=0.0, cmd_vel_stamped=True,
                   noise=False, cmd_timeout=5.0, cmd_timeout_clock="wall",
                   **{"rates.imu": 0.0, "rates.gps": 0.0}) as fast:
        msg = Twist()
        msg.linear.x = 0.5
        fast.hold(msg)
        fast.wait_message("/ground_truth/odom")  # matched (the window below was once empty in CI)
        # at real_time_factor 0 the node runs tens of seconds of simulation a second of wall time, and the command
        # topic is discovered on its own: wait for the node's subscription, then for the command to reach the
        # robot (it moves), then the 1 s of simulation the speed takes to settle, before the window starts
        fast.wait_matched(fast.pubs["/cmd_vel"])
        odom = fast.msgs["/ground_truth/odom"]
        fast.wait_for(lambda: bool(odom) and speed(odom[-1][1]) > 0.05, 30.0, "the robot moving on the command")
        fast.wait(1.0)
        t0 = fast.now()
        fast.wait(1.0)
        fast.wait_message("/ground_truth/odom", after=t0 + 1.0)  # the whole window handled
        gt = fast.window("/ground_truth/odom", t0, t0 + 1.0)
        v = [m.twist.twist.linear.x for _, m in gt]
        assert np.mean(v) == pytest.approx(0.5, rel=0.10), \
            f"speeds {min(v):.3f} .. {max(v):.3f}; longest gap between commands {fast.max_send_gap:.2f} s (wall)"
        assert not fast.window("/imu/data", 0.0, 1e9)  # rate 0: off
        fast.release()
