"""A heading bias with a grade: the model's run starts at the IMU's (biased) heading, which on flat ground is the
true run rotated by the bias (the measurement effect rotates it back, no simulation of its own); on a grade the
robot would meet the slope at another angle, so the run is simulated from the true heading
(polibot_sim.effects.catalog.simulated_effects; found on coverage case 28, whose truth the model could not
express: it left 153,000 of the cost against its copies' 2,000-12,500)."""
import math

import numpy as np
import pytest

from polibot_sim.bags import read_field_bag
from polibot_sim.config import load_config
from polibot_sim.diagnosis.diagnose import SIG, BagCase
from polibot_sim.diagnosis.search import Search
from polibot_sim.effects import make_effect, simulated_effects
from polibot_sim.tools.fieldgen import Run, Segment, generate
from polibot_sim.validation.replay_sim import simulate_bag
from polibot_sim.validation.validate import validate_data

SEGMENTS = [Segment("stop", 0.5), Segment("straight", 3.0, 0.5), Segment("pivot", math.pi / 2, 0.5),
            Segment("straight", 3.0, 0.5), Segment("stop", 0.5)]


def _effects(grade, bias):
    return [make_effect("terrain_slope", grade_deg=grade), make_effect("imu_heading_bias", bias_deg=bias)]


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """Noise-free runs up a grade of 8 deg (up it, a quarter turn, across it), with and without a 10 deg bias."""
    cfg, out = load_config(), tmp_path_factory.mktemp("bias_grade")
    return {b: read_field_bag(generate(Run(f"grade_bias_{b:g}", "flat", SEGMENTS, "none"), out, cfg=cfg,
                                       effects=_effects(8.0, b), noise=False, seed=3)) for b in (0.0, 10.0)}


def test_the_true_heading_bias_and_grade_explain_the_run_as_well_as_the_grade_alone_does(bags):
    """A heading bias changes what the IMU reads, not how the robot drives: the model with the true bias and grade
    must leave the position error the grade alone leaves on the same run without the bias (E_p, Eq. 13, in % of
    the distance from the start: the replay's own gap on a grade, 0.128 % here, 3 mm), within 10 % of it and
    0.005 points.  Started at the biased heading on the grade, it left 3.34 %."""
    cfg = load_config()
    e_ref = validate_data(bags[0.0], cfg, _effects(8.0, 0.0), name="grade").metrics["E_p"]
    e_bias = validate_data(bags[10.0], cfg, _effects(8.0, 10.0), name="grade_bias").metrics["E_p"]
    assert e_bias <= 1.1 * e_ref + 0.005, (e_bias, e_ref)
    assert e_ref < 0.5  # the grade alone is modelled (under 0.5 %): a reference that means something


def test_on_flat_ground_the_run_from_the_true_heading_is_the_rotated_run(bags):
    """Flat ground is the same in every direction: the run simulated from the true heading and rotated into the
    frame of the IMU's heading is the run started there (the shortcut the flat case takes), to rounding."""
    cfg, bias = load_config(), [make_effect("imu_heading_bias", bias_deg=10.0)]
    fd = bags[10.0]
    rotated = simulate_bag(fd, cfg, bias, terrain="flat")
    from_true = simulate_bag(fd, cfg, bias, terrain="slope", terrain_params={"grade_deg": 0.0})  # a plane, shaped
    assert simulated_effects(bias, "flat") == [] and simulated_effects(bias, "slope") == bias
    assert np.max(np.abs(rotated.gps - from_true.gps)) < 1e-9
    assert np.max(np.abs(rotated.yaw - from_true.yaw)) < 1e-9


def test_the_search_simulates_a_heading_bias_only_where_a_grade_is_in_the_model(bags):
    names = ["terrain_slope", "imu_heading_bias"]
    s = Search([BagCase("grade_bias", bags[10.0])], load_config(), [], names, SIG, workers=1, copies=2)
    try:
        n0 = s.n_sim
        s.evaluate_many([s.effects_at(names, np.array([0.0, b])) for b in (4.0, 9.0)])  # flat: no simulation
        assert s.n_sim == n0
        out = s.evaluate_many([s.effects_at(names, np.array([8.0, b])) for b in (4.0, 10.0)])  # a grade: each
        assert s.n_sim == n0 + 2
    finally:
        s.close()
    cost = [0.5 * sum(float(np.sum(v ** 2)) for k, v in blocks[0].items() if k == "world_pos") for _, blocks in out]
    assert cost[1] < cost[0]  # the true bias leaves less of the world-frame position error than a wrong one
