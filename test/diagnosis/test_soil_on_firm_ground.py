"""The diagnosis refuses the soil on a firm-ground bag whose truth a soil can stand in for (issue 22): a hidden
grade and a radius asymmetry on arcs.

The soil effects enter in a first stage, fitted before any near-linear effect has taken up what it can
(polibot_sim.diagnosis.forward._nonlinear_stage).  On this bag a weak soil then stands in for the grade (it slows
the robot everywhere, as the grade does uphill): before the linear alternative (forward._linear_alternative, the
search made again without the soil) the diagnosis ended with soil_sinkage alone, z0 22.6 mm at n's bound 0.3
(this bag and seed diagnosed on e784da4, the tree before the change, 823 s with another diagnosis beside it).
The same happened in bench/coverage.py's cases 17 and 22.  Now the soil is dropped for the linear effects and
the grade is kept with an interval that holds it.  ``pytest -s`` prints the steps.
"""
import pytest

from polibot_sim.bags import read_field_bag
from polibot_sim.config import load_config
from polibot_sim.diagnosis.diagnose import BagCase, diagnose
from polibot_sim.effects import make_effect
from polibot_sim.tools.fieldgen import Run, Segment, generate

# an arc right, an arc left, a pivot, on flat asphalt with the grade hidden (rising along +x, the start heading);
# about 32 s
ARCS = Run("arcs_on_a_grade", "flat", [
    Segment("stop", 1.0), Segment("arc", 8.3, 0.55, -7.4), Segment("stop", 0.5), Segment("arc", 7.9, 0.37, 4.5),
    Segment("stop", 0.5), Segment("pivot", -2.45, 0.44), Segment("stop", 1.0)], "asphalt")
TRUTH = {"terrain_slope": {"grade_deg": 6.3}, "track_radius_asymmetry": {"d": -0.0142}}


@pytest.mark.slow
def test_a_soil_fitted_first_does_not_stay_in_place_of_a_grade_on_firm_ground(tmp_path):
    hidden = [make_effect(n, **ps) for n, ps in TRUTH.items()]
    res = diagnose([BagCase(ARCS.name, read_field_bag(generate(ARCS, tmp_path, effects=hidden, seed=71)))],
                   load_config(), workers=2)
    for s in res["steps"]:
        print(f"step {s['step']} {s.get('stage') or ''}: chosen {s['chosen']}"
              + (f" (cost with the soil {s['cost_with']:.4g}, without {s['cost_without']:.4g})"
                 if "cost_with" in s else ""))
    got = {e["effect"]: e for e in res["ranking"] if e["significant"]}
    for n, e in got.items():
        print(f"kept {n}: {e['params']} 95 % {e['ci']}")
    # the soil was fitted first and kept by its stage, then lost to the linear alternative
    first = res["steps"][0]
    assert first.get("stage") == "nonlinear" and first["chosen"], first
    assert not [n for n in got if n.startswith("soil_")], res["selected"]
    assert set(TRUTH) <= set(got), res["selected"]
    lo, hi = got["terrain_slope"]["ci"]["grade_deg"]
    assert lo <= TRUTH["terrain_slope"]["grade_deg"] <= hi, (lo, hi)
