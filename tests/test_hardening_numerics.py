"""Numerical hardening: huge rationality, huge magnitudes, complex input, degenerate samplers.

Every check compares with a known answer (arbitrary precision, a closed form or an exact
limit), never with a picked seed.
"""

from __future__ import annotations

import mpmath
import numpy as np
import pytest

import choiceset as cs
from choiceset._discrete import PROB_SUM_TOL, _normalise
from choiceset._likelihood import loglik_parts, prepare
from choiceset._validation import MAX_RATIONALITY, as_float_array
from choiceset.tasks._human import boltzmann_choice, boltzmann_log_probs
from choiceset.tasks.toy import PointMass

# ------------------------------------------------------------------------------------------
# 1. discrete posteriors are normalised at any rationality
# ------------------------------------------------------------------------------------------


def _mp_probs(demos, choice, hyps, beta, prior=None):
    """Eq. 2-4 literally with 50 digits: prior * prod_i exp(b r_i) / sum_C exp(b r)."""
    h = hyps.shape[0]
    prior = np.ones(h) if prior is None else np.asarray(prior, float)
    with mpmath.workdps(50):
        b = mpmath.mpf(beta)
        vals = []
        for j in range(h):
            th = [mpmath.mpf(float(x)) for x in hyps[j]]

            def rew(phi, th=th):
                return mpmath.fsum(t * mpmath.mpf(float(f)) for t, f in zip(th, phi, strict=True))

            lik = mpmath.mpf(prior[j])
            for phi in demos:
                rows = [r for r in choice]
                if not any(np.array_equal(r, phi) for r in rows):
                    rows.append(phi)
                top = max(rew(r) for r in rows)  # exact rewards: shift for mpmath's exp only
                lik *= mpmath.exp(b * (rew(phi) - top)) / mpmath.fsum(
                    mpmath.exp(b * (rew(r) - top)) for r in rows
                )
            vals.append(lik)
        total = mpmath.fsum(vals)
        return np.array([float(v / total) for v in vals])


def test_tied_hypotheses_at_huge_rationality_are_normalised():
    # both hypotheses prefer the alternative by the same margin: the posterior is uniform
    for h in (2, 5):
        post = cs.discrete_posterior([[0.0, 3.0]], [[1.0, 3.0]], [[1.0, 0.0]] * h, MAX_RATIONALITY)
        np.testing.assert_allclose(post.probs, np.full(h, 1.0 / h), rtol=1e-14)
        assert abs(post.probs.sum() - 1.0) <= PROB_SUM_TOL
    post = cs.discrete_posterior([[0.0, 3.0]], [[1.0, 3.0]], [[1.0, 0.0], [1.0, 5.0]], 1e12)
    np.testing.assert_allclose(post.probs, [0.5, 0.5], rtol=1e-14)


@pytest.mark.parametrize("beta", [1e3, 1e6, 1e9, 1e12])
@pytest.mark.parametrize("world", range(12))
def test_integer_worlds_with_ties_match_mpmath_at_huge_beta(beta, world):
    # small integer features and weights: rewards are exact integers, ties are frequent, and
    # in the limit the posterior is decided by tie counts and the prior (the exact answer)
    rng = np.random.default_rng(world)
    feats = rng.integers(-2, 3, size=(5, 3)).astype(float)
    hyps = rng.integers(-1, 2, size=(6, 3)).astype(float)
    demos = feats[rng.integers(0, 5, size=2)]
    prior = rng.integers(1, 4, size=6).astype(float)
    post = cs.discrete_posterior(demos, feats, hyps, beta, prior=prior)
    exact = _mp_probs(demos, feats, hyps, beta, prior)
    np.testing.assert_allclose(post.probs, exact, rtol=1e-12, atol=1e-300)
    assert abs(post.probs.sum() - 1.0) <= PROB_SUM_TOL


@pytest.mark.parametrize("beta", [1e13, 1e16, 1e100, 1e300])
def test_likelihood_parts_are_exact_in_the_limit(beta):
    # beyond MAX_RATIONALITY (refused by the API) the internal math is still the exact limit
    demos, c = prepare(np.array([[0.0, 3.0]]), np.array([[1.0, 3.0], [1.0, 3.0], [-1.0, 0.0]]))
    hyps = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 1.0], [1.0, 5.0]])
    gap, spread = loglik_parts(hyps, demos, c, beta)
    log_probs = _normalise(gap, np.full(4, -np.log(4)) - spread, beta)
    # theta_0, theta_3 prefer an alternative by 1: likelihood exp(-beta) -> 0; theta_1 ties
    # the demo with two alternatives (likelihood 1/3); theta_2 makes it the unique best (1)
    np.testing.assert_allclose(np.exp(log_probs), [0, 0.25, 0.75, 0], rtol=1e-14, atol=0)
    assert gap[1] == gap[2] == 0.0 and spread[2] == 0.0
    assert spread[1] == pytest.approx(np.log(3), rel=1e-15)


def test_rationality_above_the_bound_is_refused():
    assert MAX_RATIONALITY == cs._validation.MAX_RATIONALITY
    with pytest.raises(cs.ConfigError, match="MAX_RATIONALITY"):
        cs.discrete_posterior([[0.0, 3.0]], [[1.0, 3.0]], [[1.0, 0.0], [1.0, 5.0]], 1e16)
    with pytest.raises(cs.ConfigError, match="MAX_RATIONALITY"):
        boltzmann_choice([0.0, 1.0], 1e308, 0.5)


# ------------------------------------------------------------------------------------------
# 2. Boltzmann sampling is exact for huge beta * reward
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "rewards, beta",
    [
        ([0.0, 1e300, 1e300, -1e300], 1e10),  # beta * r overflows
        ([0.0, 1.0, 1.0, -5.0], MAX_RATIONALITY),  # the bound itself
        ([-1e308, 1e308, 1e308, 0.0], 1.0),  # reward differences overflow
    ],
)
def test_boltzmann_choice_is_the_argmax_limit_with_uniform_ties(rewards, beta):
    u = (np.arange(1000) + 0.5) / 1000  # a uniform grid: the exact distribution, no noise
    idx = boltzmann_choice(rewards, beta, u)
    counts = np.bincount(idx, minlength=4)
    np.testing.assert_array_equal(counts, [0, 500, 500, 0])
    logp = boltzmann_log_probs(rewards, beta)
    assert not np.any(np.isnan(logp))
    np.testing.assert_allclose(np.exp(logp), [0, 0.5, 0.5, 0], atol=0, rtol=1e-15)


def test_boltzmann_choice_never_returns_a_zero_probability_trajectory():
    u = np.nextafter(1.0, 0.0)  # u * total may round up to total
    for rewards in ([1.0, 1.0, 1.0, -1e300], [5.0, 0.0], [0.0, 3.0, 3.0, 3.0, -2.0]):
        i = int(boltzmann_choice(rewards, 1e6, u))
        assert np.exp(boltzmann_log_probs(rewards, 1e6))[i] > 0


def test_boltzmann_beta_zero_is_uniform_even_for_huge_rewards():
    logp = boltzmann_log_probs([-1e308, 1e308, 0.0], 0.0)
    np.testing.assert_allclose(np.exp(logp), np.full(3, 1 / 3), rtol=1e-15)


# ------------------------------------------------------------------------------------------
# 3. complex input is refused; finite huge vectors give finite metrics
# ------------------------------------------------------------------------------------------


@pytest.mark.filterwarnings("error")  # no ComplexWarning either: an error, before converting
@pytest.mark.parametrize(
    "value",
    [np.array([1 + 2j, 0.0]), np.array([1.0, 0.0], dtype=complex), [1.0, 2j], [[1 + 0j, 2.0]]],
)
def test_complex_input_is_refused(value):
    with pytest.raises(cs.ShapeError, match="complex"):
        as_float_array(value, "x")
    with pytest.raises(cs.ShapeError, match="complex"):
        cs.weight_error(value if np.ndim(value) == 1 else value[0], [1.0, 0.0])
    with pytest.raises(cs.ChoiceSetError, match="complex"):
        cs.discrete_posterior([[0.0, 1.0]], [[1.0, 1.0]], np.atleast_2d(value), 1.0)
    with pytest.raises(cs.ChoiceSetError, match="complex"):
        cs.discrete_posterior([[0.0, 1.0]], [[1.0, 1.0]], [[1.0, 0.0]], 1.0 + 0j)
    with pytest.raises(cs.ChoiceSetError):
        boltzmann_choice([0.0, 1.0], 1.0, 0.5 + 0j)


@pytest.mark.parametrize("scale", [1e-300, 1e-200, 1.0, 1e200, 1e300])
def test_metrics_are_scale_invariant_for_any_finite_magnitude(scale):
    t = np.array([3.0, 4.0, 0.0])
    e = np.array([4.0, 3.0, 0.0])
    exact = float(np.sqrt(2 * (1 / 25)))  # |(3,4) - (4,3)| / 5
    assert cs.weight_error(t * scale, e * scale) == pytest.approx(exact, rel=1e-14)
    assert cs.weight_error(t * scale, e) == pytest.approx(exact, rel=1e-14)
    samples = np.stack([e * scale, e * scale * 0.5, e * scale])[None]  # (1, 3, k) draws
    assert cs.weight_error(t, samples) == pytest.approx(exact, rel=1e-14)
    assert cs.weight_error([1e200, 0.0], [1.0, 0.0]) == 0.0


def test_sample_mean_near_the_float_limit_is_finite():
    samples = np.array([[1e308, 0.0], [1e308, 1e308]])  # mean (1e308, 5e307), direction (2, 1)
    exact = float(np.linalg.norm(np.array([1.0, 0.0]) - np.array([2.0, 1.0]) / np.sqrt(5)))
    assert cs.weight_error([1.0, 0.0], samples) == pytest.approx(exact, rel=1e-14)
    lost = cs.regret(
        [1e300, 0.0], samples, lambda w: np.array([1.0, 0.0]) if w[1] == 0 else np.zeros(2)
    )
    assert lost == 1e300  # 1e300 * 1 - 1e300 * 0, each product finite
    # t . phi overflows for both plans, their difference does not
    big = cs.regret(
        [1e200, 0.0], [1.0, 1.0], lambda w: np.array([3e108 if w[1] == 0 else 2e108, 0])
    )
    assert big == pytest.approx(1e308, rel=1e-14)


# ------------------------------------------------------------------------------------------
# 5. hot entry points run with one BLAS thread, and restore the caller's setting
# ------------------------------------------------------------------------------------------

_THREAD_VARS = ("CHOICESET_BLAS_THREADS", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")


def _blas_threads() -> list[int]:
    from threadpoolctl import threadpool_info

    return [int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]


class _RecordingPointMass(PointMass):
    """A PointMass whose planner and rollouts record the BLAS thread counts they run with."""

    def __init__(self) -> None:
        super().__init__(horizon=4)
        self.seen: list[list[int]] = []

    def plan(self, weights, context):
        self.seen.append(_blas_threads())
        return super().plan(weights, context)

    def rollout(self, inputs, context):
        self.seen.append(_blas_threads())
        return super().rollout(inputs, context)


@pytest.fixture
def two_blas_threads(monkeypatch):
    import scipy.linalg  # noqa: F401  (its BLAS must be loaded to be limited)
    from threadpoolctl import threadpool_limits

    for var in (*_THREAD_VARS, "MKL_NUM_THREADS", "BLIS_NUM_THREADS"):
        monkeypatch.delenv(var, raising=False)
    with threadpool_limits(limits=2, user_api="blas"):
        yield


def test_planner_and_generator_solvers_use_one_blas_thread(two_blas_threads):
    from choiceset.generators._common import gauss_newton
    from choiceset.learners._builders import planner_optima

    model = _RecordingPointMass()
    before = _blas_threads()
    planner_optima(model, np.zeros(2))
    u0 = np.zeros(8)
    gauss_newton(
        model,
        np.zeros(2),
        np.zeros(10),
        u0,
        lambda G, c0, tg, u: np.linalg.lstsq(G, tg - c0, rcond=None)[0],
        lambda x, u: (x**2).sum(axis=1),
        iters=2,
        fd_step=1e-6,
    )
    assert model.seen and all(set(s) == {1} for s in model.seen)
    assert _blas_threads() == before  # the caller's setting is restored
    assert set(before) == {2}  # the fixture really set two threads


def test_blas_limit_is_restored_after_errors_and_nesting(two_blas_threads):
    from choiceset._threads import blas_single_thread

    before = _blas_threads()
    with pytest.raises(RuntimeError):
        with blas_single_thread():
            with blas_single_thread():
                assert set(_blas_threads()) == {1}
            assert set(_blas_threads()) == {1}  # the outer block still holds the limit
            raise RuntimeError
    assert _blas_threads() == before


@pytest.mark.parametrize("var", _THREAD_VARS)
def test_an_explicit_user_thread_choice_is_respected(two_blas_threads, monkeypatch, var):
    from choiceset._threads import blas_single_thread

    monkeypatch.setenv(var, "2")
    before = _blas_threads()
    with blas_single_thread():
        assert _blas_threads() == before


def test_the_public_entry_points_are_limited():
    from choiceset import learners
    from choiceset.generators import _consistent, _sparse

    for fn in (
        learners.learn,
        learners.run_repetition,
        _sparse.solve_sparse,
        _sparse.solve_sparse_budget,
        _sparse.solve_sparse_budgets,
        _consistent.solve_consistent,
    ):
        assert hasattr(fn, "__wrapped__"), fn
