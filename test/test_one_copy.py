"""Issue 11: what was written several times is written once; the shared pieces agree with the references
they replace (scipy's Euler angles, numpy's unwrap and interp)."""
import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from polibot_sim.common import atomic_write, pitch_roll_from_quat, wrap_angle, yaw_from_quat
from polibot_sim.validation.live import SprocketSpeedEstimator


def wrapped_encoder(n=400, seed=3):
    """Two sprocket angles that turn several times, wrapped into [-pi, pi) as some drivers report them, with
    steps across the wrap and one exactly at +-pi (numpy's ambiguous boundary)."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.015, 0.025, n))
    true = np.stack([np.cumsum(rng.normal(0.3, 0.2, n)), np.cumsum(rng.normal(-0.25, 0.2, n))], axis=1)
    p = np.mod(true + np.pi, 2 * np.pi) - np.pi
    p[100] = p[99] + np.pi  # a step of exactly pi
    return t, p


def test_speed_estimator_keeps_numpys_unwrap_and_interp_to_the_bit():
    """The SprocketSpeedEstimator (the one implementation the live node and the offline replay share) keeps
    np.unwrap's and np.interp's arithmetic: with wrapped angles and an exact pi step, its period speeds fed
    sample by sample (live) and over the whole recording (period_speeds, offline) are both those of
    np.unwrap / np.interp / diff, to the bit; a period past the last sample takes the last angle (np.interp
    clamps), where the live estimator waits (None)."""
    t, p = wrapped_encoder()
    est = SprocketSpeedEstimator(keep_s=1e9)
    for tk, pk in zip(t, p):
        est.add(tk, pk)
    t0, dt = float(t[3]) + 0.0037, 0.01
    n = int((t[-1] - t0) / dt) - 1
    track = np.unwrap(p, axis=0)
    ang = np.stack([np.interp(t0 + dt * np.arange(n + 3), t, track[:, i]) for i in range(2)], axis=1)
    reference = np.diff(ang, axis=0) / dt  # n + 2 periods, the last ends past the last sample
    live = np.array([est.period_speed(t0, dt, k) for k in range(n)])
    assert np.array_equal(live, reference[:n])
    assert est.period_speed(t0, dt, n + 1) is None
    assert np.array_equal(SprocketSpeedEstimator.period_speeds(t, p, t0, dt, n + 2), reference)


def test_quaternion_angles_are_scipys_zyx_euler_angles():
    rng = np.random.default_rng(1)
    r = Rotation.random(500, random_state=rng)
    zyx = r.as_euler("ZYX")  # yaw, pitch, roll
    q = r.as_quat(scalar_first=True) * rng.uniform(0.5, 2.0, (500, 1))  # need not be normalised
    np.testing.assert_allclose(yaw_from_quat(q), zyx[:, 0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(pitch_roll_from_quat(q), zyx[:, [1, 2]], rtol=0, atol=1e-7)


def test_wrap_angle_is_half_open_at_minus_pi():
    assert wrap_angle(np.pi) == pytest.approx(np.pi) and wrap_angle(-np.pi) == pytest.approx(np.pi)
    x = np.linspace(-20, 20, 2001)
    w = wrap_angle(x)
    assert np.all((w > -np.pi) & (w <= np.pi)) and np.allclose(np.cos(w), np.cos(x)) and np.allclose(np.sin(w),
                                                                                                       np.sin(x))


def test_atomic_write_leaves_the_old_file_on_failure(tmp_path):
    f = tmp_path / "a.json"
    atomic_write(f, "old")


    with pytest.raises(TypeError):
        atomic_write(f, 42)  # neither str nor bytes: fails while writing the temporary file
    assert f.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]
    atomic_write(f, b"\x00new")
    assert f.read_bytes() == b"\x00new"


def test_effect_state_belongs_to_the_effect_per_twin():
    """The traction low-pass of track_slip and the moment of skid_resistance were written onto the Twin; they
    are the effect's, one value per twin, and a copy (the diagnosis's worker processes) starts without."""
    from polibot_sim.effects import make_effect

    class FakeTwin:
        pass

    e = make_effect("track_slip", k=0.1)
    a, b = FakeTwin(), FakeTwin()
    e.set_twin_state(a, np.array([1.0, 2.0]))
    assert e.twin_state(b) is None and e.twin_state(a).tolist() == [1.0, 2.0]
    assert not [k for k in vars(a) if k.startswith("_")]
    clone = pickle.loads(pickle.dumps(e))
    assert clone.twin_state(a) is None and clone.values == e.values
