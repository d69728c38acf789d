"""The heading a replay starts at: the mean of the IMU's orientation over the standstill the bag starts with,
not one sample (the replay's start heading turns the whole path; one sample's noise made most of a fitted heading
bias's error on coverage case 2: -0.379 deg at seed 0, -0.064 with that sample made noise-free)."""
import math

import numpy as np
import pytest

from polibot_sim.bags import read_field_bag
from polibot_sim.common import yaw_from_quat
from polibot_sim.config import load_config
from polibot_sim.diagnosis.null import start_heading_sigma
from polibot_sim.tools.fieldgen import Run, Segment, generate
from polibot_sim.validation.replay_sim import initial_state, simulate_bag, standstill_samples

SEGMENTS = [Segment("stop", 1.5), Segment("straight", 2.0, 0.5), Segment("pivot", math.pi / 3, 0.5),
            Segment("stop", 0.5)]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """One run, with noise (five seeds) and without."""
    out = tmp_path_factory.mktemp("start_heading")
    run = Run("start_heading", "flat", SEGMENTS, "none")
    clean = read_field_bag(generate(run, out / "clean", effects=[], noise=False))
    noisy = [read_field_bag(generate(run, out / f"s{s}", effects=[], noise=True, seed=s)) for s in range(11, 16)]
    return clean, noisy


def test_the_start_heading_is_the_standstill_mean_within_its_noise(bags):
    """Every orientation sample of the first 1.5 s stop after the first fix is averaged (the IMU at the run's
    rate, less the samples before the first fix and those the sprockets' first motion ends), and the mean holds
    the noise-free bag's heading within 4 sigma / sqrt(n) (a false alarm once in 16,000 bags); one sample's error
    is sigma (the config's 0.005 rad), the mean's here about 0.0004 rad."""
    clean, noisy = bags
    cfg = load_config()
    sig = float(cfg["sensors.imu_orientation_noise"])
    yaw_true, _ = initial_state(clean, float(clean.gps.t[0]))
    for fd in noisy:
        t0 = float(fd.gps.t[0])
        yaw, n = initial_state(fd, t0)
        still = fd.imu.t[standstill_samples(fd, t0)]
        assert n == len(still) and n > 50, n  # the stop's samples at the IMU's 100 Hz (1.5 s, less the start)
        assert still[-1] < 1.5 + 0.05 and still[0] < t0  # the stop, before the first motion, back to the start
        assert abs(yaw - yaw_true) < 4 * sig / math.sqrt(n), (yaw - yaw_true, sig / math.sqrt(n))
        assert start_heading_sigma(fd, cfg) == pytest.approx(sig / math.sqrt(n))  # what the null copies use


def test_a_robot_moving_at_the_start_starts_at_one_sample(bags):
    """Started in the straight (its sprockets turning), no standstill: the sample at or after the start, n = 1,
    as the paper's replay does."""
    fd = bags[1][0]
    t_mid = 2.5  # in the straight (1.5 s stop, then 2 m at 0.5 m/s)
    assert len(standstill_samples(fd, t_mid)) == 0
    yaw, n = initial_state(fd, t_mid)
    assert n == 1 and yaw == pytest.approx(yaw_from_quat(fd.imu.quat[int(np.searchsorted(fd.imu.t, t_mid))]))


def test_the_replay_starts_at_the_standstill_mean(bags):
    """The simulated run's first heading is the start heading (no measurement effect on it), and the noisy bag's
    replay ends turned from the noise-free bag's by the difference of their start headings (the sprockets' angles
    drive both, the same encoder readings in the two bags: the same run but for the rotation, to 1e-6 rad)."""
    clean, noisy = bags
    cfg = load_config()
    fd = noisy[0]
    yaw0, _ = initial_state(fd, float(fd.gps.t[0]))
    yaw0_clean, _ = initial_state(clean, float(clean.gps.t[0]))
    tr, tc = simulate_bag(fd, cfg, effects=[]), simulate_bag(clean, cfg, effects=[])
    assert tr.yaw[0] == pytest.approx(yaw0, abs=1e-9) and tc.yaw[0] == pytest.approx(yaw0_clean, abs=1e-9)
    assert abs((tr.yaw[-1] - tc.yaw[-1]) - (yaw0 - yaw0_clean)) < 1e-6
