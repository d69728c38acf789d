"""The replay's initial heading: the IMU's, averaged over the standstill after the first fix (offline:
replay_sim.initial_state; live: FixInitialiser, the simulator's drive_source:=joint_states mode).  The paper takes
the one sample at the fix, whose noise (the IMU's orientation noise, 0.005 rad = 0.29 deg in the config) rotates
the whole replayed path: a diagnosis fitting a heading bias took it in as bias (coverage cases 2, 18, 21, 24, 28:
the bias fits missed the truth by -0.37, 0.58, 0.23, -0.33, 0.33 deg where their first samples were off by -0.44,
0.41, 0.22, -0.25, 0.15 deg)."""
import math

import numpy as np
import pytest

from polibot_sim.bags import read_field_bag
from polibot_sim.common import yaw_from_quat
from polibot_sim.config import load_config
from polibot_sim.sensors.encoder import count_angle
from polibot_sim.tools.fieldgen import Run, Segment, generate
from polibot_sim.validation.live import (MOVE_COUNTS, STANDSTILL_WINDOW, FixInitialiser, SprocketSpeedEstimator,
                                         standstill_end, start_heading)
from polibot_sim.validation.replay_sim import initial_state

CFG = load_config()
SIGMA = float(CFG["sensors.imu_orientation_noise"])
COUNT = count_angle(CFG)


def test_the_mean_over_the_standstill_has_the_noise_of_one_sample_over_root_n():
    """White heading noise sigma on n samples: the estimator's error has the standard deviation sigma / sqrt(n)
    (2000 trials: the sample deviation is within 6 % of it at 4 standard errors, 1 / sqrt(2 * 2000) = 1.6 %);
    one sample at the fix, as the paper's, has sigma itself.  About a heading of 179 deg, where a plain mean
    of the wrapped angles would be near 0: the mean is circular."""
    rng = np.random.default_rng(7)
    t = 0.01 * np.arange(300)  # 100 Hz; the fix at 0.1 s, the first move at 1.02 s
    t0, t_end = 0.1, 1.02
    truth = math.radians(179.0)
    err_mean, err_first = [], []
    for _ in range(2000):
        yaw = np.angle(np.exp(1j * (truth + rng.normal(0.0, SIGMA, len(t)))))
        h = start_heading(t0, t, yaw, t_end)
        err_mean.append(math.remainder(h.yaw - truth, 2 * math.pi))
        err_first.append(math.remainder(yaw[np.searchsorted(t, t0)] - truth, 2 * math.pi))
    n = int(np.count_nonzero((t >= t0) & (t < t_end)))
    assert h.n == n == 92
    assert np.std(err_mean) == pytest.approx(SIGMA / math.sqrt(n), rel=0.06)
    assert abs(np.mean(err_mean)) < 4 * SIGMA / math.sqrt(n) / math.sqrt(2000)  # unbiased
    assert np.std(err_first) == pytest.approx(SIGMA, rel=0.06)


def test_the_standstill_ends_at_the_first_move_not_at_a_count_of_quantisation():
    """A sprocket flickering by one count (quantisation of a robot at rest) does not end the standstill; the
    first sample past MOVE_COUNTS counts does; with no move, the window ends it; a bag whose encoders end
    before the window closes does not decide it (None)."""
    t = 0.02 * np.arange(100)  # 50 Hz encoders
    rest = np.zeros((100, 2))
    rest[10::7, 0] = COUNT  # one count, on and off
    assert standstill_end(0.1, t, rest, COUNT) == pytest.approx(0.1 + STANDSTILL_WINDOW)
    moving = rest.copy()
    moving[40:, 1] = -(MOVE_COUNTS + 0.5) * COUNT  # the right sprocket turns back at 0.8 s
    assert standstill_end(0.1, t, moving, COUNT) == pytest.approx(t[40])
    assert standstill_end(0.1, t[:30], rest[:30], COUNT) is None
    assert start_heading(0.1, t, np.full(100, 0.3), standstill_end(0.1, t, moving, COUNT)).n == 35


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    """A noisy run from rest: 1 s standing at heading 0 (the field twin's start), 2 m ahead."""
    run = Run("start_heading", "flat", [Segment("stop", 1.0), Segment("straight", 2.0, 0.5), Segment("stop", 0.5)],
              None)
    return read_field_bag(generate(run, tmp_path_factory.mktemp("start"), cfg=CFG, effects=[], noise=True, seed=11))


def test_on_a_generated_bag_the_start_heading_is_the_true_one_within_its_noise(bag):
    """The field twin starts at heading 0: the estimate is within 4 sigma / sqrt(n) of it, n the IMU samples from
    the first fix to the first move (100 Hz over about 0.9 s)."""
    t0 = float(bag.gps.t[0])
    h = initial_state(bag, CFG, t0)
    assert 80 <= h.n <= 100 and t0 < h.t_end <= t0 + STANDSTILL_WINDOW
    assert abs(h.yaw) < 4 * SIGMA / math.sqrt(h.n), math.degrees(h.yaw)


def test_the_live_initialiser_forms_the_offline_heading_whatever_order_the_topics_arrive_in(bag):
    """The simulator's replay mode feeds FixInitialiser message by message; the topics are not ordered with each
    other (here the encoders lag 0.3 s behind the IMU, the first IMU samples come before the fix).  It must give
    the offline heading, from the same samples, to the bit, and not before the standstill is decided."""
    t0 = float(bag.gps.t[0])
    offline = initial_state(bag, CFG, t0)
    ok = np.isfinite(bag.imu.quat).all(axis=1)
    events = [(t, "imu", q) for t, q in zip(bag.imu.t[ok], bag.imu.quat[ok])]
    events += [(t + 0.3, "joint", (t, p)) for t, p in zip(bag.joints.t, bag.joints.position)]
    events += [(t0 + 0.05, "fix", None)]
    init, est = FixInitialiser(COUNT), SprocketSpeedEstimator()
    for when, kind, data in sorted(events, key=lambda e: e[0]):
        if kind == "imu":
            st = init.add_imu(when, data)
        elif kind == "joint":
            est.add(data[0], data[1], None)
            st = init.add_joint(data[0], est.a[-1])
        else:
            st = init.add_fix(t0, float(bag.gps.lat[0]), float(bag.gps.lon[0]), float(bag.gps.alt[0]), 0)
        if st is not None:
            break
    assert st is not None and when >= offline.t_end + 0.3  # decided once the late encoders showed the move
    assert (st.t0, st.yaw0, st.n_heading) == (t0, offline.yaw, offline.n)
    assert st.yaw0 != float(yaw_from_quat(bag.imu.quat[ok][np.searchsorted(bag.imu.t[ok], t0)]))  # not one sample
