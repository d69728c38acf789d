"""The paper's challenging scenarios on the twin: stability, the suspension's benefit, determinism."""
import numpy as np
import pytest

from polibot_sim.scenarios.paper import paper_ratio
from polibot_sim.scenarios.runner import CHALLENGING, SCENARIOS, run_scenario
from polibot_sim.terrain import make_terrain

PENETRATION_BOUND = 0.010  # m: MuJoCo's soft contact at 2 dt timeconst sinks ~1 mm at rest; impacts add a few


@pytest.fixture(scope="module")
def results():
    return {(n, s): run_scenario(n, s) for n in CHALLENGING for s in ("locked", "unlocked")}


@pytest.mark.slow
@pytest.mark.parametrize("name", CHALLENGING)
def test_unlocked_suspension_lowers_rms_vertical_acceleration(results, name):
    q = "BA" if name == "bump" else "VA"
    lo, un = results[(name, "locked")], results[(name, "unlocked")]
    ratio = un.rms[q] / lo.rms[q]
    print(f"{name}: RMS {q} unlocked/locked {ratio:.2f} (paper {paper_ratio(name, q):.2f})")
    assert ratio < 1.0


@pytest.mark.slow
@pytest.mark.parametrize("name", CHALLENGING)
def test_challenging_scenarios_stable(results, name):
    for s in ("locked", "unlocked"):
        r = results[(name, s)]
        assert r.finite
        assert r.max_penetration < PENETRATION_BOUND
        # the robot made it across at roughly the commanded speed
        assert r.achieved_speed > 0.6 * r.scenario.speed


@pytest.mark.slow
@pytest.mark.parametrize("name", ["strips_0.1", "strips_0.2", "flat", "bump_0.25"])
def test_other_scenarios_stable(name):
    r = run_scenario(name, "unlocked")
    assert r.finite and r.max_penetration < PENETRATION_BOUND
    assert abs(r.achieved_speed - r.scenario.speed) / r.scenario.speed < 0.1


def test_same_inputs_give_identical_numbers():
    a = run_scenario("step", "unlocked")
    b = run_scenario("step", "unlocked")
    assert a.rms == b.rms and a.p2p == b.p2p
    np.testing.assert_array_equal(a.signals["VA"], b.signals["VA"])


def test_bump_profile_is_eq_15():
    t = make_terrain("bump")
    x0, H, W = t.facts["x0_m"], 0.035, 0.070
    x = x0 + np.linspace(-W / 2, W / 2, 15)
    # 0.5 mm: the height field samples Eq. (15) every 4 mm, so near the crest linear interpolation
    # is off by up to H/2 (1 - cos(2 pi 2 mm / W)) = 0.28 mm
    np.testing.assert_allclose(t.height(x), H / 2 * (1 + np.cos(2 * np.pi * (x - x0) / W)), atol=5e-4)


def test_iso_profile_rms_matches_psd_integral_on_average():
    """Averaged over seeds, the profile variance equals the PSD integrated over the stated band."""
    from polibot_sim.terrain.iso8608 import iso_profile
    var = [iso_profile("F", length=10.0, dx=0.04, seed=s, band=(0.1, 4.0)).rms ** 2 for s in range(200)]
    theory = iso_profile("F", length=10.0, dx=0.04, seed=0, band=(0.1, 4.0)).rms_theory
    assert abs(theory - 0.0400) < 0.0005  # G_d(n0) n0^2 (1/n1 - 1/n2) = 1.6384e-4 * 9.75
    # the sample variance of a 10 m profile scatters; its mean over 200 seeds is within 10 % of theory
    assert abs(np.mean(var) - theory ** 2) / theory ** 2 < 0.10
    # class G is 4x class F in PSD: twice the RMS
    g = iso_profile("G", length=10.0, dx=0.04, seed=3, band=(0.1, 4.0))
    f = iso_profile("F", length=10.0, dx=0.04, seed=3, band=(0.1, 4.0))
    assert g.rms == pytest.approx(2 * f.rms)


def test_iso_scenario_profile_has_papers_rms():
    t = make_terrain("iso", **SCENARIOS["iso"].terrain_params)
    assert abs(t.facts["rms_m"] - 0.0383) < 0.001


def test_ditch_and_step_dimensions():
    from polibot_sim.config import load_config
    from polibot_sim.model.templates import wheelbase
    cfg = load_config()
    d = make_terrain("ditch").facts
    assert d["depth_m"] == pytest.approx(cfg["geometry.road_wheel_radius"])
    assert d["length_m"] < wheelbase(cfg)
    s = make_terrain("step").facts
    assert s["height_m"] == pytest.approx(2 * cfg["geometry.road_wheel_radius"])
