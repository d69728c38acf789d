"""The diagnosis' open failures of issue 25 (item 1), each on bags the test generates itself: its own manoeuvres and
noise seeds (none of test_diagnosis*.py's or bench/coverage_cases.json's), diagnosed against the whole catalog.

* a grade plus track slip: both kept, nothing else (no stand-in), and both 95 % intervals hold the truth;
* a grade plus a large slip plus rolling resistance: all three kept;
* a look-alike pair present together (skid resistance and a CoG shift): both kept with intervals that hold the
  truth, or the kept one's interval (which allows for the other, where they are named alike) holds its truth.

The fourth, a look-alike pair separated by adding the recommended run, is
test_diagnosis_null.py::test_the_recommended_run_separates_the_look_alikes.  ``pytest -s`` prints the figures.
"""
import math

import pytest

from polibot_sim.bags import read_field_bag
from polibot_sim.config import load_config
from polibot_sim.diagnosis.diagnose import BagCase, diagnose
from polibot_sim.effects import make_effect
from polibot_sim.tools.fieldgen import Run, Segment, generate

# The hidden grade rises along the world's +x, the robot's heading at the start.  Up the grade forward and back
# down in reverse, then a half turn on the spot and down it forward and back up in reverse: the traction (and so
# the slip) is uphill on all four legs while the direction of travel and the heading both change sign, so a
# constant lever arm (an antenna offset) or a pitch from the load (a CoG shift) cannot stand in for the slip (about
# 45 s)
UP_AND_DOWN = Run("up_and_down", "flat", [
    Segment("stop", 1.0), Segment("straight", 5.0, 0.5), Segment("stop", 1.0), Segment("straight", 5.0, -0.5),
    Segment("stop", 1.0), Segment("pivot", math.pi, 0.45), Segment("stop", 1.0), Segment("straight", 4.0, 0.5),
    Segment("stop", 1.0), Segment("straight", 4.0, -0.5), Segment("stop", 1.0)], "asphalt")
# up and down the grade, then a quarter turn and across it both ways: across the grade the traction is the
# rolling resistance's alone, so the grade's share of the torque (and of the slip) is told from the rolling
# resistance's (about 40 s)
UP_DOWN_ACROSS = Run("up_down_across", "flat", [
    Segment("stop", 1.0), Segment("straight", 5.0, 0.6), Segment("stop", 1.0), Segment("straight", 5.0, -0.6),
    Segment("stop", 1.0), Segment("pivot", math.pi / 2, 0.45), Segment("stop", 0.5), Segment("straight", 3.0, 0.5),
    Segment("stop", 0.5), Segment("straight", 3.0, -0.5), Segment("stop", 1.0)], "asphalt")
# a figure eight: a full circle left at 1.5 m radius, then one right (about 42 s)
FIGURE_EIGHT = Run("figure_eight", "flat", [
    Segment("stop", 1.0), Segment("arc", 2 * math.pi * 1.5, 0.5, 1.5), Segment("stop", 0.5),
    Segment("arc", 2 * math.pi * 1.5, 0.5, -1.5), Segment("stop", 1.0)], "asphalt")


def _diagnose(tmp_path, run, truth, seed):
    """The bag of *run* with the effects of *truth* ({effect: {param: value}}) hidden, diagnosed against the
    whole catalog; the kept effects and their intervals printed beside the truth."""
    hidden = [make_effect(n, **ps) for n, ps in truth.items()]
    p = generate(run, tmp_path, effects=hidden, seed=seed)
    res = diagnose([BagCase(run.name, read_field_bag(p))], load_config(), workers=2)
    for s in res["steps"]:
        print(f"step {s['step']}: chosen {s['chosen']}" + (f", dropped {s['dropped']}" if s.get("dropped") else ""))
    print(f"truth {truth}; selected {res['selected']}")
    for e in res["ranking"]:
        if e["significant"]:
            print(f"  kept {e['effect']:<24} {e['params']} ci {e['ci']} alike {e['confounded_with']}"
                  + (f" ({e['ci_alike']})" if e.get("ci_alike") else ""))
    if res["next_run"] is not None:
        print(res["next_run"]["text"])
    return res, {e["effect"]: e for e in res["ranking"] if e["significant"]}


def _holds(entry, truth: dict) -> bool:
    """Whether the entry's 95 % interval of every parameter holds its true value."""
    return all(entry["ci"][k][0] <= v <= entry["ci"][k][1] for k, v in truth.items())


@pytest.mark.slow
def test_a_grade_plus_track_slip_keeps_both_and_nothing_else(tmp_path):
    """An unknown 6 deg grade with track slip k 0.2, driven up and down it both ways: the grade and the slip are
    kept, no other effect stands in for either (a CoG shift, an antenna offset), and both intervals hold the
    truth."""
    truth = {"terrain_slope": {"grade_deg": 6.0}, "track_slip": {"k": 0.2}}
    res, got = _diagnose(tmp_path, UP_AND_DOWN, truth, seed=61)
    assert set(got) == set(truth), (res["selected"], {n: (e["params"], e["ci"]) for n, e in got.items()})
    for n, t in truth.items():
        assert _holds(got[n], t), (n, got[n]["params"], got[n]["ci"], t)


@pytest.mark.slow
def test_a_grade_plus_a_large_slip_plus_rolling_resistance_keeps_all_three(tmp_path):
    """A 4 deg grade, a large track slip (k 0.3) and rolling resistance c_rr 0.06 at once, driven up, down and
    across the grade: all three are kept."""
    truth = {"terrain_slope": {"grade_deg": 4.0}, "track_slip": {"k": 0.3}, "rolling_resistance": {"c_rr": 0.06}}
    res, got = _diagnose(tmp_path, UP_DOWN_ACROSS, truth, seed=62)
    assert set(truth) <= set(got), (res["selected"], {n: (e["params"], e["ci"]) for n, e in got.items()})


@pytest.mark.slow
def test_a_look_alike_pair_present_together_is_kept_or_covered(tmp_path):
    """Skid resistance (mu_t 0.08) and a forward CoG shift (dx 0.06 m), the look-alike pair of an arc, both
    hidden, on a figure eight.  Either both are kept, each with intervals that hold the truth (and, where they
    were named alike, the report says the two together beat each alone), or one is kept and its interval holds
    its truth; where the other was named alike with it, that interval is the one that allows for the other (the
    joint fit's), and the run that separates the two is recommended."""
    truth = {"skid_resistance": {"mu_t": 0.08}, "cog_offset": {"dx": 0.06, "dz": 0.0}}
    res, got = _diagnose(tmp_path, FIGURE_EIGHT, truth, seed=63)
    kept = [n for n in truth if n in got]
    seen = {n: (e["params"], e["ci"], e["confounded_with"]) for n, e in got.items()}
    assert kept, ("neither kept", res["selected"], seen)
    if len(kept) == 2:
        for n, t in truth.items():
            assert _holds(got[n], t), (n, seen)
            if set(truth) - {n} <= set(got[n]["confounded_with"]):  # named alike, then both kept: the joint test
                assert "both kept, with their joint intervals" in got[n]["evidence"], (n, got[n]["evidence"])
    else:
        (n,) = kept
        other = next(m for m in truth if m != n)
        assert _holds(got[n], truth[n]), (n, seen)
        if other in got[n]["confounded_with"]:  # named alike: the joint fit's interval, and a run to tell them
            assert other in got[n].get("ci_alike", ""), got[n]
            rec = res["next_run"]
            assert rec is not None and set(rec["effects"]) == set(truth), rec
