"""Numerical hardening: huge rationality, huge magnitudes, complex input, degenerate samplers.

Every check compares with a known answer (arbitrary precision, a closed form or an exact
limit), never with a picked seed.
"""

from __future__ import annotations

import warnings
from typing import Any

import mpmath
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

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


@pytest.mark.filterwarnings("error")
def test_complex_rewards_and_betas_of_the_theory_checks_are_refused():
    from choiceset._theory import coffee_beliefs, prop4_monte_carlo

    with pytest.raises(cs.ShapeError, match="complex"):
        prop4_monte_carlo(3, 1.0, 3, rng=0, rewards=np.array([0.0, 1.0, 0.5 + 1j]))
    with pytest.raises(cs.ShapeError, match="complex"):
        coffee_beliefs(np.array([1.0 + 1j]))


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
        if set(_blas_threads()) != {2}:  # a BLAS built or started for one thread only
            pytest.skip("BLAS cannot run two threads here")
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


# ------------------------------------------------------------------------------------------
# 4. the continuous and discrete APIs on random (well-formed and malformed) inputs
# ------------------------------------------------------------------------------------------

_FEATURE_KINDS = ("normal", "repeated", "integers", "zeros", "huge")
_BAD = ("none", "nan", "complex", "ragged", "width", "empty", "negative_beta", "huge_beta")


@st.composite
def _problems(draw):
    """A small random problem, possibly with one malformed input."""
    seed = draw(st.integers(0, 2**16))
    r = np.random.default_rng(seed)
    k = draw(st.integers(1, 3))
    n = draw(st.integers(1, 3))
    m = draw(st.integers(1, 4))
    kind = draw(st.sampled_from(_FEATURE_KINDS))
    if kind == "repeated":
        feats = np.tile(r.normal(size=k), (m, 1))
    elif kind == "integers":
        feats = r.integers(-1, 2, size=(m, k)).astype(float)
    elif kind == "zeros":
        feats = np.zeros((m, k))
    else:
        feats = r.normal(size=(m, k)) * (1e6 if kind == "huge" else 1.0)
    demos = feats[r.integers(0, m, size=n)] if draw(st.booleans()) else r.normal(size=(n, k))
    layout = draw(st.sampled_from(["shared", "per_demo", "rows"]))
    if layout == "per_demo":
        choice: Any = [r.normal(size=(int(r.integers(1, 4)), k)) for _ in range(n)]
    elif layout == "rows":
        choice = feats.tolist()
    else:
        choice = feats
    joint = draw(st.booleans())
    beta: Any = None if joint else draw(st.sampled_from([0.0, 1e-3, 1.0, 30.0, 1e3]))
    bad = draw(st.sampled_from(_BAD)) if draw(st.booleans()) else "none"
    if bad == "nan":
        demos = demos.copy()
        demos[0, 0] = np.nan
    elif bad == "complex":
        demos = demos + 1j
    elif bad == "ragged":
        rows = [list(x) for x in np.atleast_2d(feats)]
        rows[0] = [*rows[0], 1.0]
        choice = rows if layout != "per_demo" else [rows] * n
    elif bad == "width":
        demos = np.column_stack([demos, np.ones(n)])
    elif bad == "empty":
        demos = np.zeros((0, k))
    elif bad == "negative_beta":
        beta = -1.0
    elif bad == "huge_beta":
        beta = 10 * MAX_RATIONALITY
    prior_kind = draw(st.sampled_from(["gauss", "sphere", "box"]))
    if prior_kind == "sphere" and k >= 2:
        prior: Any = cs.SpherePrior(k)
    elif prior_kind == "box":
        prior = cs.BoxPrior(-np.ones(k), np.ones(k))
    else:
        prior = cs.GaussianPrior(np.zeros(k), scale=draw(st.sampled_from([0.1, 1.0, 10.0])))
    rp = None
    if joint:
        rp = cs.GammaPrior(2.0, 1.0) if draw(st.booleans()) else cs.LogNormalPrior(0.0, 1.0)
    return {
        "k": k,
        "demos": demos,
        "choice": choice,
        "beta": beta,
        "prior": prior,
        "rationality_prior": rp,
        "seed": seed,
    }


def _finite(*arrays):
    for a in arrays:
        a = np.asarray(a, dtype=float)
        assert np.all(np.isfinite(a)), a


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    _problems(),
    st.sampled_from(["auto", "mh", "rwmh", "hmc", "mala", "imh", "grid"]),
    st.sampled_from([1, 2, 5]),
    st.sampled_from([1, 2, 3]),
    st.sampled_from([0, 1, 4]),
)
def test_fuzz_sample_posterior_gives_a_result_or_a_named_error(p, method, ns, chains, warm):
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out = cs.sample_posterior(
                p["demos"],
                p["choice"],
                p["beta"],
                prior=p["prior"],
                method=method,
                rng=p["seed"],
                num_samples=ns,
                num_chains=1 if method == "mh" else chains,
                warmup=warm,
                rationality_prior=p["rationality_prior"],
            )
    except cs.ChoiceSetError as exc:
        assert str(exc)
        return
    assert out.samples.shape == (out.num_chains, ns, p["k"])
    _finite(out.samples, out.mean)
    if p["rationality_prior"] is not None:
        assert out.rationality_samples is not None
        _finite(out.rationality_samples)
    if ns < 4:  # no diagnostics from so few draws: NaN, and said so
        assert any("too few" in w for w in out.warnings)


@settings(max_examples=80, deadline=None, suppress_health_check=list(HealthCheck))
@given(_problems(), st.sampled_from(["map", "laplace", "discrete"]))
def test_fuzz_map_laplace_discrete_give_a_result_or_a_named_error(p, fn):
    k = p["k"]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            if fn == "map":
                out = cs.find_map(
                    p["demos"],
                    p["choice"],
                    p["beta"],
                    prior=p["prior"],
                    rationality_prior=p["rationality_prior"],
                )
            elif fn == "laplace":
                out = cs.laplace(
                    p["demos"],
                    p["choice"],
                    p["beta"],
                    prior=p["prior"],
                    rng=p["seed"],
                    rationality_prior=p["rationality_prior"],
                    check_draws=64,
                )
            else:
                hyps = np.random.default_rng(p["seed"]).normal(size=(4, k))
                beta = 1.0 if p["beta"] is None else p["beta"]
                out = cs.discrete_posterior(p["demos"], p["choice"], hyps, beta)
    except cs.ChoiceSetError as exc:
        assert str(exc)
        return
    if fn == "map":
        theta = out.theta if p["rationality_prior"] is not None else out
        assert np.shape(theta) == (k,)
        _finite(theta)
        if p["rationality_prior"] is not None:
            assert np.isfinite(out.rationality) and out.rationality > 0
    elif fn == "laplace":
        d = k + (p["rationality_prior"] is not None)
        assert np.shape(out.mean) == (d,) and np.shape(out.cov) == (d, d)
        _finite(out.mean, out.cov)
    else:
        assert out.probs.shape == (4,)
        _finite(out.log_likelihood)
        assert abs(out.probs.sum() - 1.0) <= PROB_SUM_TOL


def test_single_draw_and_ragged_choice_sets():
    row = np.array([[0.5, -1.0, 2.0]])
    choice = np.vstack([row, row + 1])
    with pytest.warns(RuntimeWarning, match="too few"):
        out = cs.sample_posterior(
            row, choice, 1.0, prior=cs.SpherePrior(3), method="mh", rng=0, num_samples=1
        )
    assert out.samples.shape == (1, 1, 3) and np.all(np.isnan(out.ess))
    with pytest.raises(cs.ShapeError, match="numeric array"):
        cs.sample_posterior(row, [[1.0, 2.0, 3.0], [1.0, 2.0]], 1.0, prior=cs.SpherePrior(3), rng=0)
    with pytest.raises(cs.ShapeError):
        cs.discrete_posterior(row, [[[1.0, 2.0, 3.0], [1.0, 2.0]]], [[1.0, 0.0, 0.0]], 1.0)


@pytest.mark.filterwarnings("ignore:find_map:RuntimeWarning")  # converged or not, it is the MAP
def test_sphere_map_at_a_huge_hessian_scale():
    # features ~1e9 and beta = 1e6: Hessian entries ~1e24 swamped the unit normal-direction
    # term of the Riemannian Newton system (a NumericalError before); the MAP must be at
    # least as good as the best of 20,000 random directions (the prior is uniform)
    choice = np.array(
        [
            [1.0089317006475587e09, 8.1937953732457340e08],
            [-2.9086219724584646e09, 1.1977053423332341e09],
            [6.4495727994639821e07, 8.3139676409932092e07],
            [1.4402983805457766e09, -7.0464863230396199e08],
            [-1.0244886067789429e09, -1.9490569873283021e09],
        ]
    )
    demos = choice[4:]
    theta = cs.find_map(demos, choice, 1e6, prior=cs.SpherePrior(2))
    assert np.linalg.norm(theta) == pytest.approx(1.0, abs=1e-12)
    u = np.random.default_rng(0).normal(size=(20000, 2))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    best = cs.log_likelihood(u, demos, choice, 1e6).max()
    assert cs.log_likelihood(theta, demos, choice, 1e6) >= best - 1e-9


def test_sphere_laplace_with_a_numerically_singular_curvature():
    # beta = 1e3: at the mode the tangent curvature has eigenvalues ~1e6 next to ~1e-10, so
    # its inverse overflowed or LinAlgError'd; the fit must be finite and flagged, not raise
    demos = np.array(
        [
            [-1.1768061030292636, 0.6869869944107455, -0.3466351357738626, -0.38559766063148204],
            [1.1484244364390426, 0.25534856874156914, 0.4253008916617232, 1.0499953540223048],
        ]
    )
    choice = np.zeros((3, 4))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lap = cs.laplace(demos, choice, 1e3, prior=cs.SpherePrior(4), rng=0, check_draws=64)
    assert np.all(np.isfinite(lap.cov)) and lap.cov.shape == (4, 4)
    assert np.all(np.linalg.eigvalsh(lap.cov) >= -1e-9 * np.abs(lap.cov).max())


def test_gaussian_prior_scale_out_of_float_range_is_refused():
    for scale in (1e-200, 1e200):
        with pytest.raises(cs.ConfigError, match="finite inverse"):
            cs.GaussianPrior(np.zeros(2), scale=scale)
    cs.GaussianPrior(np.zeros(2), scale=1e-150)  # small but representable: fine


@pytest.mark.parametrize(
    "method, options",
    [
        ("mh", {"step_size": "x"}),
        ("mh", {"step_size": None}),
        ("mh", {"step_size": float("nan")}),
        ("rwmh", {"target_accept": 2.0}),
        ("hmc", {"max_steps": 0}),
        ("hmc", {"max_steps": "a"}),
        ("hmc", {"step_size": -1.0}),
        ("hmc", {"jitter": "a"}),
        ("mala", {"step_size": float("inf")}),
        ("imh", {"df": "a"}),
        ("imh", {"scale": 0.0}),
        ("imh", {"laplace_weight": -1.0}),
        ("hmc", {"reset_stuck": "yes"}),
    ],
)
def test_bad_method_options_raise_config_errors_naming_them(method, options):
    feats = np.array([[0.5, -1.0], [1.0, 0.3], [-0.2, 0.8]])
    with pytest.raises(cs.ConfigError, match=next(iter(options))):
        cs.sample_posterior(
            feats[:2],
            feats,
            1.0,
            prior=cs.GaussianPrior(np.zeros(2)),
            method=method,
            rng=0,
            num_samples=5,
            num_chains=1 if method == "mh" else 2,
            warmup=5,
            **options,
        )


def test_good_method_options_still_run():
    feats = np.array([[0.5, -1.0], [1.0, 0.3], [-0.2, 0.8]])
    prior = cs.GaussianPrior(np.zeros(2))
    for method, options in [
        ("imh", {"df": float("inf"), "refit": False}),
        ("hmc", {"num_steps": 3, "step_size": None, "reset_stuck": True}),
        ("rwmh", {"adapt_cov": True, "target_accept": 0.3}),
    ]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            out = cs.sample_posterior(
                feats[:2],
                feats,
                1.0,
                prior=prior,
                method=method,
                rng=0,
                num_samples=8,
                num_chains=2,
                warmup=8,
                **options,
            )
        assert np.all(np.isfinite(out.samples))


@pytest.mark.parametrize("tol", ["a", float("nan"), -1.0, 0.0, float("inf")])
def test_bad_mode_search_tolerances_are_refused(tol):
    feats = np.array([[0.5, -1.0], [1.0, 0.3], [-0.2, 0.8]])
    prior = cs.GaussianPrior(np.zeros(2))
    with pytest.raises(cs.ConfigError, match="tol"):
        cs.find_map(feats[:2], feats, 1.0, prior=prior, tol=tol)
    with pytest.raises(cs.ConfigError, match="tol"):
        cs.laplace(feats[:2], feats, 1.0, prior=prior, rng=0, tol=tol)


@pytest.mark.parametrize("beta", [1.0, 1e6, 1e9, 1e12])
@pytest.mark.parametrize("offset", [0.0, 1e6])
@pytest.mark.parametrize("demo_rows", [[0], [0, 3]])
def test_continuous_log_density_matches_mpmath_at_huge_beta_and_offset(beta, offset, demo_rows):
    # rewards of the order beta * offset ~ 1e18 with reward gaps ~1/beta: the raw
    # beta * theta . phi - logsumexp(beta * theta . Phi) cancelled to ~1e-4 and worse
    rng = np.random.default_rng(3)
    feats = offset + np.array([[0.0, 3.0], [1.0, 3.0], [1.0, 3.0], [0.0, 2.0]])
    demos = feats[demo_rows]
    theta = np.vstack([[1 / beta, 0.5], [-1.0, 0.5], rng.normal(size=(3, 2)) / beta])
    prior = cs.GaussianPrior(np.zeros(2))
    ld = cs.make_log_density(demos, feats, beta, prior)
    got = ld(ld.from_theta(theta)) - prior.log_prob(theta)
    with mpmath.workdps(60):
        b = mpmath.mpf(beta)
        exact = []
        for th in theta:
            t = [mpmath.mpf(float(x)) for x in th]

            def rew(phi, t=t):
                return t[0] * mpmath.mpf(float(phi[0])) + t[1] * mpmath.mpf(float(phi[1]))

            z = mpmath.fsum(mpmath.exp(b * rew(r)) for r in feats)
            exact.append(float(mpmath.fsum(b * rew(p) - mpmath.log(z) for p in demos)))
    np.testing.assert_allclose(got, exact, rtol=1e-12, atol=1e-9)
