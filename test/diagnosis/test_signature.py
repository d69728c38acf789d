"""A kept effect must show where its physics says it must (issue 25, item 1): a CoG shift pitches the hull at rest
on its suspension (``Effect.must_show_on``), whatever it also does to the turns.

The test of the backward elimination (``forward._signature_tests``) on the search of a generated bag: the effect's
columns on the pitch rows of the attitude block off the turns alone, against the same fit on the nominal model's
own copies (F(k, k B) at ALPHA over the kept effects, the diagnosis' own level).  A CoG shift that is there pitches
the hull; a CoG shift fitted in place of a skid resistance on a steady arc (the two raise the turning resistance
alike: their columns are 0.99 collinear there) removes what the skid does to the path, but its pitch is not in the
IMU's data, and it fails.  (On the whole attitude block it passed, p 0.0008: in the turn the skid's lateral shear
pitches and rolls the hull, and the CoG shift's columns there take that up.)
"""
import numpy as np
import pytest

from polibot_sim.bags import read_field_bag
from polibot_sim.cache import SimCache
from polibot_sim.config import load_config
from polibot_sim.diagnosis.costs import half_cost, union_blocks
from polibot_sim.diagnosis.forward import _signature_tests
from polibot_sim.diagnosis.records import StepState
from polibot_sim.diagnosis.search import Search
from polibot_sim.diagnosis.settings import SIG
from polibot_sim.diagnosis.diagnose import BagCase
from polibot_sim.effects import make_effect
from polibot_sim.tools.fieldgen import RUNS, Run, Segment, generate
from polibot_sim.validation.validate import model_effects

ARC = Run("arc", "flat", [Segment("stop", 1.0), Segment("arc", 15.0, 0.5, 4.0), Segment("stop", 1.0)], "asphalt")
NAMES = ["cog_offset", "skid_resistance"]


def _search(tmp_path, run, hidden: dict, seed: int) -> Search:
    p = generate(run, tmp_path, effects=[make_effect(n, **v) for n, v in hidden.items()], seed=seed)
    cfg = load_config()
    return Search([BagCase(run.name, read_field_bag(p))], cfg, model_effects(cfg), NAMES, SIG, workers=2,
                  cache=SimCache(None))


def _test_at(search, kept, theta):
    theta = np.asarray(theta, float)
    vals, blocks = search.evaluation(kept, theta)
    st = StepState(kept=list(kept), theta=theta, vals=vals, blocks=blocks)
    (t,) = _signature_tests(search, st)
    return t


@pytest.mark.slow
def test_a_cog_shift_that_is_there_shows_in_the_hulls_pitch(tmp_path):
    search = _search(tmp_path, RUNS["diag_loop"], {"cog_offset": {"dx": 0.08}}, seed=5)
    try:
        t = _test_at(search, ["cog_offset"], [0.08, 0.0])
    finally:
        search.close()
    print(t)
    assert t.signal == ("static_pitch",)
    assert t.shows, t


@pytest.mark.slow
def test_a_cog_shift_standing_in_for_skid_resistance_does_not(tmp_path):
    search = _search(tmp_path, ARC, {"skid_resistance": {"mu_t": 0.1}}, seed=23)
    try:
        blocks = union_blocks(["cog_offset"], search.cat)
        th, _v, blk, cost, _n, _J = search.refit(["cog_offset"], [0.0, 0.0], None, blocks)
        gain = half_cost(search.base_blocks, blocks) - cost
        nulls = [0.5 * float(e @ e) for e in search.null_vecs(blocks)]
        t = _test_at(search, ["cog_offset"], th)
    finally:
        search.close()
    print(th, gain, np.mean(nulls), t)
    # the stand-in: it takes up much of what the skid does to the path (far more than the copies' whole cost),
    # with a forward shift that would pitch the hull
    assert th[0] > 0.02 and gain > 10 * max(nulls), (th, gain, nulls)
    assert not t.shows, t
