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
