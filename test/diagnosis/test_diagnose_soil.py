"""The diagnosis names the soil (issue 22): bags driven on sandy loam and on clayey soil, diagnosed with the
firm-ground model and the whole catalog.

Each bag is made by the field generator on the named soil of config/polibot.yaml (Wong's table), with the
config's sensor noise and no other hidden effect: ``pivot_speeds`` (a quarter pivot each way at two speeds,
then a short straight; 12 s), the manoeuvre where the soil shows most (the pivots' turning resistance is the
soil's lateral strength).  The soil effects (``soil_shear``: c, phi, K; ``soil_sinkage``: z0, n) are judged by a
fit from a loam, not by columns at "off" (firm ground, another law): polibot_sim.diagnosis.diagnose's
``_nonlinear_stage``.  The bounds are the issue's: the soil kept first, its parameters within 25 % of the
truth and inside their 95 % intervals, no soil on firm ground, and the fitted model's E, E_p and E_psi within
1.5x of what the firm model leaves on a firm-ground bag of the same run and noise.
"""
import math

import pytest

from polibot_sim.bags import read_field_bag
from polibot_sim.config import load_config
from polibot_sim.diagnosis.diagnose import BagCase, diagnose
from polibot_sim.effects import effect_from_dict
from polibot_sim.physics.terramechanics import soil_from_config
from polibot_sim.tools.fieldgen import RUNS, generate
from polibot_sim.validation.validate import validate_bag

# one xdist worker runs the module: its module fixtures (two soil diagnoses, the longest of the suite) are made
# once, not once on each worker that runs one of its tests
pytestmark = pytest.mark.xdist_group("soil_diagnosis")

SOILS = ("sandy_loam", "clayey_soil")
SEED = 3
KEYS = ("E", "E_p", "E_psi_deg")


def _truth(name: str) -> dict:
    s = soil_from_config(load_config(), name)
    return {"c": s.c / 1e3, "phi": math.degrees(s.phi), "K": s.K * 1e3}


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("soil_diag")
    out = {s: generate(RUNS["pivot_speeds"], root / s, effects=[], seed=SEED, soil=s) for s in SOILS}
    out["firm"] = generate(RUNS["pivot_speeds"], root / "firm", effects=[], seed=SEED)
    return out


@pytest.fixture(scope="module")
def diagnoses(bags):
    return {s: diagnose([BagCase(s, read_field_bag(bags[s]))], load_config(), workers=2) for s in SOILS}


def _show(res):
    for s in res["steps"]:
        print(f"step {s['step']} {s.get('stage', '')}: chosen {s['chosen']}")
        for c in s["candidates"][:3]:
            print(f"   {c['effect']:<22} fitted {c['gain_fitted']} p {c['p']:.2g} {c.get('screen', '')}")
    for e in res["ranking"]:
        if e["significant"]:
            print(f"  kept {e['effect']}: {e['params']} 95 % {e['ci']}")


@pytest.mark.slow
@pytest.mark.parametrize("soil", SOILS)
def test_the_firm_models_diagnosis_keeps_the_soil_first_within_25_percent(diagnoses, soil):
    res = diagnoses[soil]
    _show(res)
    assert res["selected"] and res["selected"][0] == "soil_shear"
    # no stand-in beside the soil: everything kept is a soil effect
    assert all(n.startswith("soil_") for n in res["selected"]), res["selected"]
    kept = {e["effect"]: e for e in res["ranking"] if e["significant"]}
    for k, v in _truth(soil).items():
        got, (lo, hi) = kept["soil_shear"]["params"][k], kept["soil_shear"]["ci"][k]
        print(f"{soil} {k}: fitted {got:.4g} [{lo:.4g}, {hi:.4g}], truth {v:.4g}")
        assert abs(got - v) <= 0.25 * v, (k, got, v)
        assert lo <= v <= hi, (k, lo, hi, v)


@pytest.mark.slow
def test_after_the_fit_the_errors_are_those_of_the_firm_model_on_firm_ground(bags, diagnoses):
    cfg = load_config()
    firm = validate_bag(bags["firm"], cfg).metrics
    for soil in SOILS:
        effects = [effect_from_dict(e) for e in diagnoses[soil]["model"]["effects"]]
        before = validate_bag(bags[soil], cfg).metrics
        after = validate_bag(bags[soil], cfg, effects=effects).metrics
        print(f"{soil}: firm model {[round(before[k], 3) for k in KEYS]}, fitted {[round(after[k], 3) for k in KEYS]}; "
              f"the firm model on a firm bag {[round(firm[k], 3) for k in KEYS]} ({', '.join(KEYS)})")
        for k in KEYS:
            assert after[k] <= 1.5 * firm[k], (soil, k, after[k], firm[k])
        assert after["E_psi_deg"] < 0.2 * before["E_psi_deg"]


def test_fitting_the_sinkage_without_the_shear_is_one_clear_error():
    """soil_sinkage requires soil_shear (a soil that sinks but shears as the rubber does is none of the table's)."""
    from pathlib import Path

    from polibot_sim.diagnosis.diagnose import fit_model
    from polibot_sim.errors import UserError
    bag = Path(__file__).resolve().parents[2] / "bags" / "asphalt_turns"
    with pytest.raises(UserError, match=r"effect 'soil_sinkage' is fitted only with soil_shear"):
        fit_model([BagCase("asphalt_turns", read_field_bag(bag))], load_config(), ["soil_sinkage"], workers=1)


def test_every_corner_of_the_sinkage_box_builds_a_valid_soil():
    """soil_sinkage's box (z0 0.02-30 mm, n 0.3-1.6) maps to k = p0 / z0^n; its stiff corner (z0 0.02 mm at n 1.6,
    k 1.2e11) was past the soil's own k_phi bound (1e9), so the fitted soil was refused and a whole diagnosis ended
    there (bench/coverage.py case 1, after 20 min).  Every corner now builds a soil, k held at the bound, and a
    soft corner keeps its own k."""
    import itertools

    from polibot_sim.effects import make_effect
    from polibot_sim.physics.terramechanics import SOIL_LIMITS, uniform_track_pressure
    cfg = load_config()
    shear = make_effect("soil_shear", c=3.1, phi=29.8, K=10.0)
    for z0, n in itertools.product((0.02, 30.0), (0.3, 1.6)):
        soil = make_effect("soil_sinkage", z0=z0, n=n).modify_soil(shear.modify_soil(None, cfg), cfg)
        k = uniform_track_pressure(cfg) / (1e-3 * z0) ** n
        assert soil.k_phi == (min(k, SOIL_LIMITS["k_phi"][1])), (z0, n, soil.k_phi, k)
    assert make_effect("soil_sinkage", z0=0.02, n=1.6).modify_soil(None, cfg).k_phi == SOIL_LIMITS["k_phi"][1]
