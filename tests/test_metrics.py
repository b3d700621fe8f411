"""Metrics: belief in the true reward, entropy, risk, weight error, regret."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import choiceset as cs
from choiceset import belief_in_true, entropy, regret, risk, weight_error


def _post():
    feats = np.array([[0.0, 1.0], [1.0, 0.0], [0.6, 0.6]])
    return cs.discrete_posterior(feats[2:], feats, np.eye(2), 2.0)


def test_belief_in_true_posterior_and_probs():
    post = _post()
    assert belief_in_true(post, 1) == pytest.approx(post.probs[1])
    assert belief_in_true([0.25, 0.75], 1) == 0.75
    for bad, err in (
        (([0.5, 0.5], 2), cs.ShapeError),
        (([0.5, 0.5], -1), cs.ShapeError),
        (([0.5, 0.5], 1.0), cs.ConfigError),
        (([0.5, 0.6], 0), cs.ConfigError),
        (([1.5, -0.5], 0), cs.ConfigError),
        (([np.nan, 1.0], 0), cs.NonFiniteError),
        (([], 0), cs.ShapeError),
    ):
        with pytest.raises(err):
            belief_in_true(*bad)


def test_entropy_known_values():
    assert entropy([1.0, 0.0, 0.0]) == 0.0
    assert entropy([0.5, 0.5]) == pytest.approx(np.log(2))
    assert entropy(np.full(7, 1 / 7)) == pytest.approx(np.log(7))
    post = _post()
    assert entropy(post) == pytest.approx(post.entropy)
    with pytest.raises(cs.ShapeError):
        entropy(np.ones((2, 2)) / 4)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=20))
def test_entropy_bounds(raw):
    p = np.asarray(raw)
    if p.sum() == 0:
        return
    p = p / p.sum()
    if abs(p.sum() - 1) > 1e-9:
        return
    h = entropy(p)
    assert 0.0 <= h <= np.log(np.count_nonzero(p)) + 1e-12


def test_risk_sign_convention():
    assert risk(0.2, 0.5) == pytest.approx(-0.3)  # more confident than Ideal: risk-seeking
    assert risk(0.9, 0.5) == pytest.approx(0.4)
    with pytest.raises(cs.ConfigError):
        risk(-0.1, 0.5)
    with pytest.raises(cs.NonFiniteError):
        risk(float("nan"), 0.5)
    with pytest.raises(cs.ConfigError):
        risk("x", 0.5)


def test_weight_error_directions_and_samples():
    t = np.array([2.0, 0.0])
    assert weight_error(t, [5.0, 0.0]) == pytest.approx(0.0)
    assert weight_error(t, [-1.0, 0.0]) == pytest.approx(2.0)
    assert weight_error(t, [0.0, 3.0]) == pytest.approx(np.sqrt(2))
    samples = np.array([[[1.0, 1.0], [1.0, -1.0]], [[3.0, 1.0], [3.0, -1.0]]])  # mean (2, 0)
    assert weight_error(t, samples) == pytest.approx(0.0, abs=1e-15)
    with pytest.raises(cs.ConfigError):
        weight_error([0.0, 0.0], [1.0, 0.0])
    with pytest.raises(cs.NumericalError):
        weight_error(t, [[1.0, 0.0], [-1.0, 0.0]])  # posterior mean is zero
    with pytest.raises(cs.ShapeError):
        weight_error(t, [1.0, 0.0, 0.0])
    with pytest.raises(cs.ShapeError):
        weight_error([[1.0, 0.0]], [1.0, 0.0])
    with pytest.raises(cs.NonFiniteError):
        weight_error(t, [np.inf, 0.0])


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(-10, 10), min_size=3, max_size=3),
    st.lists(st.floats(-10, 10), min_size=3, max_size=3),
    st.floats(0.01, 100),
)
def test_weight_error_scale_invariant_and_bounded(a, b, c):
    a, b = np.asarray(a), np.asarray(b)
    if np.linalg.norm(a) < 1e-6 or np.linalg.norm(b) < 1e-6:
        return
    e = weight_error(a, b)
    assert 0.0 <= e <= 2.0 + 1e-12
    assert weight_error(c * a, b) == pytest.approx(e, abs=1e-9)


def _plan_over(trajectories):
    def plan(w):
        return trajectories[int(np.argmax(trajectories @ w))]

    return plan


def test_regret_with_finite_planner():
    traj = np.array([[1.0, 0.0], [0.0, 1.0], [0.7, 0.7]])
    plan = _plan_over(traj)
    t = np.array([1.0, 0.0])
    assert regret(t, t, plan) == 0.0
    assert regret(t, [0.0, 1.0], plan) == pytest.approx(1.0)
    assert regret(t, [1.0, 1.1], plan) == pytest.approx(0.3)
    assert regret(t, np.array([[0.0, 1.0], [0.0, 3.0]]), plan) == pytest.approx(1.0)  # samples


def test_regret_bad_inputs():
    plan = _plan_over(np.eye(2))
    with pytest.raises(cs.ConfigError):
        regret([1.0, 0.0], [1.0, 0.0], "not callable")
    with pytest.raises(cs.ShapeError):
        regret([1.0, 0.0], [1.0, 0.0], lambda w: np.ones(3))
    with pytest.raises(cs.NonFiniteError):
        regret([1.0, 0.0], [1.0, 0.0], lambda w: np.array([np.nan, 0.0]))
    with pytest.raises(cs.ShapeError):
        regret([1.0, 0.0], [1.0, 0.0, 0.0], plan)
    with pytest.raises(cs.NonFiniteError):
        regret([np.nan, 0.0], [1.0, 0.0], plan)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_regret_nonnegative_for_exact_planner(seed):
    rng = np.random.default_rng(seed)
    traj = rng.normal(size=(10, 3))
    assert regret(rng.normal(size=3), rng.normal(size=3), _plan_over(traj)) >= 0.0


# ---------------------------------------------------------------- proper scores


def _two_hypothesis_post(beta):
    """One demo (1, 0) among {(0, 1), (1, 0), (0.6, 0.6)}, hypotheses e0 and e1: the
    posterior is b(e1) = 1 / (1 + e^beta) in closed form (the partition functions agree)."""
    feats = np.array([[0.0, 1.0], [1.0, 0.0], [0.6, 0.6]])
    return cs.discrete_posterior(feats[1:2], feats, np.eye(2), beta)


@pytest.mark.parametrize("beta", [0.0, 0.5, 3.0, 40.0, 800.0, 5000.0])
def test_log_belief_in_true_closed_form_and_finite_when_belief_underflows(beta):
    post = _two_hypothesis_post(beta)
    softplus = float(np.logaddexp(0.0, beta))  # log(1 + e^beta)
    np.testing.assert_allclose(cs.log_belief_in_true(post, 1), -softplus, rtol=1e-12)
    expect = -np.logaddexp(0.0, -beta)  # normalised in log space: absolute error ~1e-16
    np.testing.assert_allclose(cs.log_belief_in_true(post, 0), expect, rtol=1e-12, atol=1e-15)
    if beta >= 800:
        assert belief_in_true(post, 1) == 0.0  # underflows; the log score does not
        assert np.isfinite(cs.log_belief_in_true(post, 1))


def test_log_belief_in_true_of_probability_vectors():
    assert cs.log_belief_in_true(np.full(4, 0.25), 2) == pytest.approx(-np.log(4))
    assert cs.log_belief_in_true([0.5, 0.5, 0.0], 2) == -np.inf  # an exact zero, honestly
    with pytest.raises(cs.ShapeError):
        cs.log_belief_in_true([0.5, 0.5], 2)
    with pytest.raises(cs.ConfigError):
        cs.log_belief_in_true([0.5, 0.5], True)
    with pytest.raises(cs.ConfigError):
        cs.log_belief_in_true([0.5, 0.6], 0)


def test_map_hit_counts_ties_fractionally():
    assert cs.map_hit([0.1, 0.7, 0.2], 1) == 1.0
    assert cs.map_hit([0.1, 0.7, 0.2], 0) == 0.0
    assert cs.map_hit(np.full(5, 0.2), 3) == pytest.approx(0.2)  # flat: exactly chance
    assert cs.map_hit([0.4, 0.4, 0.2], 0) == 0.5
    assert cs.map_hit([0.4, 0.4, 0.2], 2) == 0.0
    assert cs.map_hit(_two_hypothesis_post(0.0), 0) == 0.5  # beta = 0: a flat posterior
    assert cs.map_hit(_two_hypothesis_post(2.0), 0) == 1.0
    with pytest.raises(cs.ConfigError):
        cs.map_hit([0.5, 0.5], 0, tol=-1.0)


def test_posterior_mean_error_is_the_angle():
    assert cs.posterior_mean_error([1.0, 0.0], [3.0, 0.0]) == 0.0
    assert cs.posterior_mean_error([1.0, 0.0], [1.0, 1.0]) == pytest.approx(np.pi / 4)
    assert cs.posterior_mean_error([1.0, 0.0], [0.0, -2.0]) == pytest.approx(np.pi / 2)
    assert cs.posterior_mean_error([1.0, 0.0], [-1.0, 0.0]) == pytest.approx(np.pi)
    # tiny angles are exact (no arccos of a rounded cosine)
    assert cs.posterior_mean_error([1.0, 0.0], [1.0, 1e-9]) == pytest.approx(1e-9, rel=1e-6)
    # samples are averaged before normalising: mean (1, 1) / 2
    samples = np.array([[[1.0, 0.0], [0.0, 1.0]]])
    assert cs.posterior_mean_error([1.0, 0.0], samples) == pytest.approx(np.pi / 4)
    rng = np.random.default_rng(0)
    for _ in range(20):
        t, e = rng.standard_normal(3), rng.standard_normal((50, 3))
        a = cs.posterior_mean_error(t, e)
        assert 2 * np.sin(a / 2) == pytest.approx(weight_error(t, e), rel=1e-12)
    post = _two_hypothesis_post(3.0)
    b1 = 1 / (1 + np.exp(3.0))
    assert cs.posterior_mean_error([1.0, 0.0], post) == pytest.approx(np.arctan2(b1, 1 - b1))
    with pytest.raises(cs.ConfigError):
        cs.posterior_mean_error([0.0, 0.0], [1.0, 0.0])
    with pytest.raises(cs.NumericalError):
        cs.posterior_mean_error([1.0, 0.0], [[1.0, 0.0], [-1.0, 0.0]])
