"""The diagnosis' statistics on cases with a known answer (no simulation): the stability test's level and
power, and the bounded Gauss-Newton's optimum and stopping."""
import numpy as np
import pytest

from polibot_sim.diagnosis.stepwise import gauss_newton, split_masks, stability


def _case(rng, n=400, B=6, k=1, shift=0.0):
    """Columns X, a residual r at the joint fit (noise, plus *shift* times the first column on the second half
    only: a parameter that changes halfway) and B null copies of the noise, with halves m1 / m2."""
    t = np.linspace(0, 1, n)
    X = np.stack([np.sin(2 * np.pi * (j + 1) * t) + 0.5 for j in range(k)], axis=1)
    m1, m2 = t < 0.5, t >= 0.5
    r = rng.standard_normal(n) + shift * X[:, 0] * m2
    r -= X @ np.linalg.lstsq(X, r, rcond=None)[0]  # the residual at the joint least-squares fit
    nulls = [rng.standard_normal(n) for _ in range(B)]
    return X, r, nulls, m1, m2


@pytest.mark.parametrize("k", [1, 2])
def test_stability_test_holds_its_level_on_a_constant_parameter(k):
    """With Gaussian noise and one constant parameter the statistic is Hotelling's T^2 with the copies'
    covariance, exactly F(k, B - k + 1) after scaling: over 2000 cases the 5 % test rejects 5 % of them
    (binomial sd 0.49 %; the bound is 2.5 sd)."""
    rng = np.random.default_rng(7)
    p = np.array([stability(*_case(rng, k=k))[0] for _ in range(2000)])
    assert abs(np.mean(p < 0.05) - 0.05) < 0.0123


def test_stability_test_finds_a_parameter_that_changes_halfway():
    """A parameter that is 0 on the first half and 1.5 noise sigmas per unit column on the second: the
    half-estimates differ by about 1.5, each with a standard error near sqrt(2 / 200 / 0.6): p far below 1e-3."""
    rng = np.random.default_rng(3)
    p, d1, d2 = stability(*_case(rng, shift=1.5))
    assert p < 1e-3
    assert d2[0] - d1[0] == pytest.approx(-1.5, abs=0.5)  # the correction each half asks for: -shift on the second


def test_stability_needs_both_parts_to_determine_the_parameter():
    rng = np.random.default_rng(1)
    X, r, nulls, m1, m2 = _case(rng)
    X[m2] = 0.0  # the second half says nothing about the parameter
    assert stability(X, r, nulls, m1, m2) is None


def test_split_masks_follow_the_rows_of_each_block():
    class V:
        residuals = {"head_err_deg": np.zeros(4), "yaw_rate": np.array([0.2, -0.2, 0.0, 0.2])}
    blocks = [{"seg_head": np.zeros(4), "seg_pos": np.zeros(8), "torque": np.zeros(3)}]
    m1, m2 = split_masks([V()], blocks, ("seg_head", "seg_pos", "torque"), "left and right turns")
    # vec() order: sorted block names: seg_head (4), seg_pos (fwd 4, lat 4), torque (no time base: neither part)
    np.testing.assert_array_equal(m1, [1, 0, 0, 1] + [1, 0, 0, 1] * 2 + [0] * 3)
    np.testing.assert_array_equal(m2, [0, 1, 0, 0] + [0, 1, 0, 0] * 2 + [0] * 3)


def test_gauss_newton_finds_a_bounded_optimum_and_stops_when_the_next_step_gains_nothing():
    """A linear residual: from the right Jacobian one step reaches the box-constrained optimum (here on the
    bound of the first parameter), and the predicted gain of a further step is zero, so one evaluation."""
    A = np.array([[1.0, 0.2], [0.1, 1.0], [0.5, 0.5]])
    b = np.array([2.0, -0.5, 1.0])
    calls = []

    def evaluate(th):
        calls.append(th.copy())
        return A @ th - b

    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    th, r, cost, n_eval, _J = gauss_newton(evaluate, np.zeros(2), A, lo, hi, r0=-b)
    from scipy.optimize import lsq_linear
    best = lsq_linear(A, b, bounds=(lo, hi)).x
    np.testing.assert_allclose(th, best, atol=1e-9)
    assert th[0] == pytest.approx(1.0) and n_eval == 1 == len(calls)
    assert cost == pytest.approx(0.5 * float(np.sum((A @ best - b) ** 2)))


def test_gauss_newton_stops_where_before_eval_says_and_only_after_the_first_evaluation():
    """before_eval sees the cost and the linear model's gain over the box before every evaluation after the
    first; True ends the fit there, at the last point evaluated."""
    A = np.array([[1.0, 0.2], [0.1, 2.0], [0.3, 0.4]])
    b = np.array([1.0, -2.0, 0.5])
    calls, seen = [], []

    def evaluate(th):
        calls.append(th.copy())
        return A @ th - b + 0.05 * np.array([th[0] ** 2, th[1] ** 2, th[0] * th[1]])  # mildly nonlinear

    def before(n, c, g):
        seen.append((n, c, g))
        return True

    r0 = A @ np.zeros(2) - b  # the refit's case: the residual at the start is known
    box = (np.full(2, -5.0), np.full(2, 5.0))
    th, r, c, n, _J = gauss_newton(evaluate, np.zeros(2), A, *box, r0=r0, before_eval=before)
    assert n == 1 and len(calls) == 1 and [s[0] for s in seen] == [1]
    assert c == pytest.approx(0.5 * float(r @ r)) and seen[0][1] == pytest.approx(c) and seen[0][2] >= 0.0
    free = gauss_newton(evaluate, np.zeros(2), A, *box, r0=r0)
    assert free[3] > 1 and free[2] < c


def test_a_step_the_model_refuses_costs_the_step_not_the_fit():
    """An evaluation the model refuses (a UserError: the parameters map onto a config out of its range, as the
    soil sinkage's stiff corner once did) is a step that gains nothing: halved, and the fit goes on to the optimum
    inside the region the model accepts.  The start itself must evaluate."""
    from polibot_sim.errors import ConfigError
    refused = []

    def evaluate(th):
        if th[0] > 5.0:
            refused.append(float(th[0]))
            raise ConfigError(f"k = {th[0]} is out of range; allowed 0 .. 5")
        return np.array([th[0] - 2.0, 0.1 * (th[0] - 2.0)])

    J0 = np.array([[0.2], [0.02]])  # a linear model 5x too flat: its first step reaches the bound, 10
    th, r, c, n, _J = gauss_newton(evaluate, np.zeros(1), J0, np.zeros(1), np.full(1, 10.0), iters=20, rtol=1e-9)
    assert refused and refused[0] == 10.0
    assert th[0] == pytest.approx(2.0, abs=1e-6) and c == pytest.approx(0.0, abs=1e-9) and n > len(refused)
    with pytest.raises(ConfigError):
        gauss_newton(evaluate, np.full(1, 6.0), J0, np.zeros(1), np.full(1, 10.0))


def _rival(c0, null, k=1, effect="rival"):
    from polibot_sim.diagnosis.records import Candidate
    return Candidate(effect, c0=c0, null=np.asarray(null, float), k=k)


def test_never_significant_is_the_f_tests_own_bound():
    """The refit's stop rule and the significance test agree: a cost just under the bound is significant,
    just over it is not (p_value at alpha)."""
    from polibot_sim.diagnosis.diagnose import _never_significant
    from polibot_sim.diagnosis.stepwise import p_value
    c = _rival(1000.0, [20.0, 30.0, 25.0, 15.0, 22.0, 28.0], k=2)
    stop = _never_significant(c, 0.01)
    costs = np.linspace(100.0, 999.0, 2000)
    for x in costs:
        assert stop(x) == (p_value(c.c0 - x, c.null, c.k)[1] >= 0.01 - 1e-12)
    assert not stop(costs[0]) and stop(costs[-1])


def test_a_moot_runner_up_could_be_neither_chosen_nor_named_alike():
    """_moot says a rival's refit can stop exactly when no cost at or above its lowest reachable one could
    make _best keep it or make it a significant look-alike (_alike) of the lead, over a grid of costs."""
    from dataclasses import replace

    from polibot_sim.diagnosis.diagnose import _alike, _best, _moot
    from polibot_sim.diagnosis.stepwise import p_value
    alpha = 0.01
    for lead_null, rival_null, c0_r in [([20, 30, 25, 15, 22, 28], [40, 35, 50, 45, 38, 42], 1000.0),
                                        ([20, 30, 25, 15, 22, 28], [10, 12, 9, 11, 8, 10], 1000.0),
                                        ([20, 30, 25, 15, 22, 28], [10, 12, 9, 11, 8, 10], 800.0)]:
        lead, rival = _rival(1000.0, lead_null, effect="lead"), _rival(c0_r, rival_null)
        moot = _moot(lead, rival, alpha)
        for lead_cost in (300.0, 600.0, 980.0):
            def matters(cost):
                lc, rc = replace(lead, obs=lead.c0 - lead_cost, fit=(0, 1, 0)), replace(rival, obs=rival.c0 - cost,
                                                                                         fit=(0, 1, 0))
                for c in (lc, rc):
                    c.F_obs, c.p_obs = p_value(c.obs, c.null, c.k)
                best, ok = _best([lc, rc], alpha)  # not ok: the step keeps nothing, whichever is "best"
                return (ok and best is rc) or (rc.p_obs < alpha and _alike(lc, rc, alpha))
            grid = np.linspace(0.0, c0_r, 401)
            last = max([x for x in grid if matters(x)], default=-1.0)  # the highest cost at which it matters
            for lowest in grid:
                if moot(lead_cost, lowest):
                    assert lowest > last, (lead_cost, lowest, last)
            # and it is not too cautious: just above the last cost that matters, it stops
            if last + 2.0 * c0_r / 400 < c0_r:
                assert moot(lead_cost, last + 2.0 * c0_r / 400), (lead_cost, last)


@pytest.mark.parametrize("lead_delay,follow_delay", [(0.05, 0.0), (0.0, 0.05)])
def test_the_runner_up_follows_by_evaluation_counts_not_by_which_thread_is_faster(lead_delay, follow_delay):
    """The lead makes two evaluations and ends at cost 5; the follower, asking before its evaluations 2, 3 and
    4 with a lowest reachable cost of 6, goes on while the lead is still at it at that count and then stops,
    whichever of the two threads runs faster."""
    import threading
    import time

    from polibot_sim.diagnosis.search import Race
    race = Race(lambda lead_cost, lowest: lowest >= lead_cost)
    answers = []

    def lead():
        for n in (1, 2):
            race.started(n)
            time.sleep(lead_delay)  # the point: this thread made the slower one (no event to wait on: a delay)
        race.finish(5.0)

    def follow():
        for n in (1, 2, 3):
            time.sleep(follow_delay)  # the point: this thread made the slower one (no event to wait on: a delay)
            answers.append(race.follow(n, 6.0))

    threads = [threading.Thread(target=lead), threading.Thread(target=follow)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=10)
    assert answers == [False, True, True]
