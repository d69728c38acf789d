"""The search's simulations (polibot_sim/diagnosis/search.py): a run of the physics only, read through the
measurement effects afterwards, is the full run to the bit, and evaluations that differ in a measurement effect
only share one simulation."""
import math

import numpy as np
import pytest

from polibot_sim.bags import read_field_bag
from polibot_sim.config import load_config
from polibot_sim.diagnosis.diagnose import SIG, BagCase
from polibot_sim.diagnosis.search import Search, with_measurement
from polibot_sim.diagnosis.stepwise import blocks_of
from polibot_sim.effects import make_effect
from polibot_sim.tools.fieldgen import Run, Segment, generate
from polibot_sim.validation.replay_sim import simulate_bag
from polibot_sim.validation.validate import validate_data

TINY = Run("tiny", "flat", [Segment("stop", 0.5), Segment("straight", 1.0, 0.5), Segment("pivot", math.pi / 4, 0.5),
                            Segment("stop", 0.5)], "asphalt")
FIELDS = ("t", "gps", "yaw", "acc_z", "torque_motor", "sprocket_speed", "base", "battery", "attitude")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return read_field_bag(generate(TINY, tmp_path_factory.mktemp("tiny"), seed=5))


def _effects(slip, dx, dy, delay, bias):
    return [make_effect("track_slip", k=slip), make_effect("gps_antenna_offset", dx=dx, dy=dy),
            make_effect("gps_latency", delay=delay), make_effect("imu_heading_bias", bias_deg=bias)]


def test_the_physics_run_read_through_the_measurement_effects_is_the_full_run_to_the_bit(tiny):
    cfg = load_config()
    effs = _effects(0.2, 0.1, -0.05, 0.1, 3.0)
    full = simulate_bag(tiny, cfg, effs, name="tiny")
    phys = simulate_bag(tiny, cfg, [e for e in effs if e.kind == "physical"], name="tiny")
    assert phys.gps.tobytes() != full.gps.tobytes()  # the measurement effects do change what the GNSS reads
    read = with_measurement(phys, effs)
    for f in FIELDS:
        assert getattr(read, f).tobytes() == getattr(full, f).tobytes(), f


def test_evaluations_that_differ_in_a_measurement_effect_only_share_one_simulation(tiny):
    cfg = load_config()
    names = ["track_slip", "gps_antenna_offset", "gps_latency", "imu_heading_bias"]
    s = Search([BagCase("tiny", tiny)], cfg, [], names, SIG, workers=1, copies=2)
    try:
        n0, shared0 = s.n_sim, s.n_shared
        thetas = [np.array([0.2, 0.1, -0.05, 0.1, 3.0]), np.array([0.2, -0.2, 0.1, 0.0, -2.0])]
        out = s.evaluate_many([s.effects_at(names, th) for th in thetas])
        assert (s.n_sim - n0, s.n_shared - shared0) == (1, 1)
        s.evaluate_many([s.effects_at(names, np.array([0.25, 0.1, -0.05, 0.1, 3.0]))])  # other physics: a run
        assert (s.n_sim - n0, s.n_shared - shared0) == (2, 1)
    finally:
        s.close()
    for th, (vals, blocks) in zip(thetas, out):  # each the validation of a full simulation of its effects
        effs = _effects(*th)
        fresh = validate_data(tiny, cfg, effs, name="tiny", sim=simulate_bag(tiny, cfg, effs, name="tiny"))
        want = blocks_of(fresh, SIG)
        assert set(want) == set(blocks[0])
        for b in want:
            assert want[b].tobytes() == blocks[0][b].tobytes(), b
