"""Tests of continuous reward-weight inference (priors, density, samplers, MAP, Laplace)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import choiceset as cs
from choiceset._continuous import (
    GammaPrior,
    JointLogDensity,
    JointMode,
    LogNormalPrior,
    _density,
)
from choiceset._continuous._api import choose_truncation
from choiceset._likelihood import loglik_and_grad_prepared, prepare

FAST_METHODS = ("imh", "hmc", "mala", "rwmh")


def _problem(k: int, m: int, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random Gaussian features, one shared set of m alternatives, n demos drawn uniformly."""
    rng = np.random.default_rng(seed)
    feats = rng.standard_normal((m, k))
    return feats[rng.choice(m, size=n)], feats


def _grid_moments(ld: cs.LogDensity, lim: float = 6.0, n: int = 481, centre=(0.0, 0.0)):
    """Exact posterior mean and variance of theta in 2-D by quadrature on a fine grid of
    half-width ``lim`` around ``centre``."""
    x0 = np.linspace(centre[0] - lim, centre[0] + lim, n)
    x1 = np.linspace(centre[1] - lim, centre[1] + lim, n)
    g = np.stack(np.meshgrid(x0, x1, indexing="ij"), axis=-1).reshape(-1, 2)
    lp = ld(g)
    w = np.exp(lp - lp.max())
    w /= w.sum()
    mean = w @ g
    var = w @ (g - mean) ** 2
    return mean, var, w.reshape(n, n)


def _check_moments(res: cs.PosteriorSamples, mean: np.ndarray, var: np.ndarray) -> None:
    """|mean - exact| <= 4 sd / sqrt(ESS); |var - exact| <= 4 sqrt(2) var / sqrt(ESS) (x1.5)."""
    ess = res.ess
    sd = np.sqrt(var)
    assert np.all(np.abs(res.mean - mean) <= 4 * sd / np.sqrt(ess)), (res.mean, mean, ess)
    v = res.flat.var(axis=0)
    tol = 1.5 * 4 * np.sqrt(2.0) * var / np.sqrt(ess)
    assert np.all(np.abs(v - var) <= tol), (v, var, ess)


# -- moments against a grid ------------------------------------------------------------------
@pytest.fixture(scope="module")
def grid_case():
    demos, feats = _problem(2, 30, 5, seed=11)
    beta = 1.5
    prior = cs.GaussianPrior(np.zeros(2))
    ld = cs.make_log_density(demos, feats, beta, prior)
    mean, var, _ = _grid_moments(ld)
    return demos, feats, beta, prior, mean, var


@pytest.mark.parametrize("method", FAST_METHODS)
def test_moments_match_grid(grid_case, method):
    demos, feats, beta, prior, mean, var = grid_case
    res = cs.sample_posterior(
        demos, feats, beta, prior=prior, method=method, rng=123, num_samples=400, num_chains=32
    )
    assert res.method == method
    assert res.samples.shape == (32, 400, 2)
    assert np.all(res.rhat < 1.05)
    _check_moments(res, mean, var)


def test_auto_picks_a_fast_method(grid_case):
    demos, feats, beta, prior, mean, var = grid_case
    res = cs.sample_posterior(demos, feats, beta, prior=prior, rng=5, num_samples=300)
    assert res.method in ("imh", "hmc")
    _check_moments(res, mean, var)


def test_sphere_prior_matches_angular_density():
    demos, feats = _problem(2, 25, 5, seed=3)
    beta = 2.0
    prior = cs.SpherePrior(2)
    a = np.linspace(-np.pi, np.pi, 20001)[:-1]
    u = np.column_stack([np.cos(a), np.sin(a)])
    ll = cs.log_likelihood(u, demos, feats, beta)  # uniform prior on the circle
    w = np.exp(ll - ll.max())
    w /= w.sum()
    mean = w @ u
    var = w @ (u - mean) ** 2
    for method in ("hmc", "rwmh"):
        res = cs.sample_posterior(
            demos,
            feats,
            beta,
            prior=prior,
            method=method,
            rng=7,
            num_samples=400,
            num_chains=32,
        )
        assert np.allclose(np.linalg.norm(res.flat, axis=1), 1.0)
        _check_moments(res, mean, var)


def test_box_prior_matches_grid():
    demos, feats = _problem(2, 30, 5, seed=4)
    beta = 2.0
    prior = cs.BoxPrior([-1.0, -0.5], [1.0, 2.0])
    n = 601
    x = np.linspace(-1, 1, n)
    y = np.linspace(-0.5, 2, n)
    g = np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1).reshape(-1, 2)
    ll = cs.log_likelihood(g, demos, feats, beta)
    w = np.exp(ll - ll.max())
    w /= w.sum()
    mean = w @ g
    var = w @ (g - mean) ** 2
    res = cs.sample_posterior(
        demos, feats, beta, prior=prior, method="hmc", rng=8, num_samples=400, num_chains=32
    )
    assert np.all((res.flat >= prior.low) & (res.flat <= prior.high))
    _check_moments(res, mean, var)


# -- the density -----------------------------------------------------------------------------
PRIORS = [
    cs.GaussianPrior(np.zeros(3)),
    cs.GaussianPrior(np.array([0.1, -0.2, 0.3]), cov=[[1, 0.3, 0], [0.3, 2, 0.1], [0, 0.1, 0.5]]),
    cs.BoxPrior(-1.0, [1.0, 2.0, 3.0]),
    cs.SpherePrior(3),
]


@pytest.mark.parametrize("prior", PRIORS, ids=lambda p: p.kind)
@pytest.mark.parametrize("per_demo", [False, True])
def test_gradient_and_hessian_match_finite_differences(prior, per_demo):
    rng = np.random.default_rng(0)
    sets = [rng.standard_normal((20, 3)) for _ in range(4)]
    demos = np.stack([s[0] for s in sets])
    choice = sets if per_demo else sets[0]
    ld = cs.make_log_density(demos, choice, 1.7, prior)
    z = rng.standard_normal((5, 3))
    val, grad = ld.value_and_grad(z)
    np.testing.assert_allclose(val, ld(z))
    eps = 1e-6
    eye = np.eye(3)
    fd = np.stack([(ld(z + eps * eye[j]) - ld(z - eps * eye[j])) / (2 * eps) for j in range(3)], 1)
    np.testing.assert_allclose(grad, fd, atol=1e-6, rtol=1e-6)
    h = ld.hessian(z[0])
    fdh = np.stack(
        [
            (
                ld.value_and_grad(z[:1] + eps * eye[j])[1]
                - ld.value_and_grad(z[:1] - eps * eye[j])[1]
            )[0]
            / (2 * eps)
            for j in range(3)
        ],
        1,
    )
    np.testing.assert_allclose(h, fdh, atol=1e-5, rtol=1e-5)


def test_kernel_matches_reference_likelihood_and_blocking(monkeypatch):
    rng = np.random.default_rng(1)
    sets = [rng.standard_normal((700, 3)) for _ in range(3)]
    demos = np.stack([s[5] for s in sets])
    w = rng.standard_normal((9, 3))
    d, c = prepare(demos, sets)
    ref_ll, ref_g = loglik_and_grad_prepared(w, d, c, 2.5)
    prior = cs.GaussianPrior(np.zeros(3), scale=100.0)
    for block in (1 << 20, 300):
        monkeypatch.setattr(_density, "_BLOCK_ENTRIES", block)
        for choice in (sets, sets[0]):
            ld = cs.make_log_density(demos if choice is sets else demos[:3], choice, 2.5, prior)
            if choice is sets:
                np.testing.assert_allclose(ld.log_likelihood(w), ref_ll, rtol=1e-12)
                np.testing.assert_allclose(ld._kernel.loglik_and_grad(w)[1], ref_g, atol=1e-10)
            d1, c1 = prepare(demos[:3], sets[0]) if choice is not sets else (d, c)
            ll1, g1 = loglik_and_grad_prepared(w, d1, c1, 2.5)
            np.testing.assert_allclose(ld._kernel.loglik_and_grad(w)[0], ll1, rtol=1e-12)
            np.testing.assert_allclose(ld._kernel.loglik_and_grad(w)[1], g1, atol=1e-10)


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    shift=st.lists(st.floats(-5, 5), min_size=3, max_size=3),
    beta=st.floats(0.0, 5.0),
)
def test_likelihood_invariant_to_feature_shift(seed, shift, beta):
    """Adding the same vector to every feature vector leaves Eq. 4 unchanged."""
    demos, feats = _problem(3, 15, 4, seed=seed % 1000)
    prior = cs.GaussianPrior(np.zeros(3))
    ld = cs.make_log_density(demos, feats, beta, prior)
    ld2 = cs.make_log_density(demos + shift, feats + shift, beta, prior)
    w = np.random.default_rng(seed).standard_normal((4, 3))
    np.testing.assert_allclose(ld.log_likelihood(w), ld2.log_likelihood(w), atol=1e-8)
    np.testing.assert_allclose(ld.value_and_grad(w)[1], ld2.value_and_grad(w)[1], atol=1e-8)


def test_priors_log_prob_and_sample():
    from scipy.stats import multivariate_normal

    cov = [[1.0, 0.4], [0.4, 0.5]]
    p = cs.GaussianPrior([1.0, -1.0], cov=cov)
    x = np.random.default_rng(0).standard_normal((6, 2))
    np.testing.assert_allclose(p.log_prob(x), multivariate_normal([1, -1], cov).logpdf(x))
    eps = 1e-6
    fd = np.stack(
        [(p.log_prob(x + eps * e) - p.log_prob(x - eps * e)) / (2 * eps) for e in np.eye(2)], 1
    )
    np.testing.assert_allclose(p.grad_log_prob(x), fd, atol=1e-6)
    s = p.sample(20000, rng=1)
    assert np.allclose(s.mean(0), [1, -1], atol=0.05)
    sp = cs.SpherePrior(4)
    u = sp.sample(100, rng=2)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0)
    np.testing.assert_allclose(sp.log_prob(u), -np.log(2 * np.pi**2))  # area of S^3
    b = cs.BoxPrior([0, 1], [2, 5])
    s = b.sample(500, rng=3)
    assert np.all(b.log_prob(s) == -np.log(8.0))
    assert b.log_prob([[3.0, 2.0]])[0] == -np.inf
    np.testing.assert_allclose(b.to_theta(b.from_theta(s)), s, atol=1e-9)


# -- MAP and Laplace ---------------------------------------------------------------------------
def test_find_map_stationary_for_each_prior():
    demos, feats = _problem(3, 40, 5, seed=2)
    theta = cs.find_map(demos, feats, 2.0, prior=cs.GaussianPrior(np.zeros(3)))
    ld = cs.make_log_density(demos, feats, 2.0, cs.GaussianPrior(np.zeros(3)))
    assert np.max(np.abs(ld.value_and_grad(theta)[1])) < 1e-6
    u = cs.find_map(demos, feats, 2.0, prior=cs.SpherePrior(3))
    assert abs(np.linalg.norm(u) - 1) < 1e-12
    _, g, _ = ld.loglik_grad_hess(u)
    assert np.max(np.abs(g - u * (u @ g))) < 1e-6  # Riemannian gradient vanishes
    cand = cs.SpherePrior(3).sample(4000, rng=0)
    assert ld.log_likelihood(u[None])[0] >= ld.log_likelihood(cand).max() - 1e-9
    box = cs.BoxPrior(-0.2, 0.2)
    tb = cs.find_map(demos, feats, 2.0, prior=box)
    assert np.all(np.abs(tb) <= 0.2 + 1e-12)
    _, g, _ = ld.loglik_grad_hess(tb)
    free = np.abs(np.abs(tb) - 0.2) > 1e-6
    assert np.all(np.abs(g[free]) < 1e-4)  # KKT: zero gradient off the bounds
    assert np.all(g[~free] * np.sign(tb[~free]) >= -1e-6)  # pushing outwards on the bounds


def test_laplace_near_gaussian_matches_grid():
    demos, feats = _problem(2, 200, 60, seed=5)
    prior = cs.GaussianPrior(np.zeros(2))
    ld = cs.make_log_density(demos, feats, 1.0, prior)
    mean, var, _ = _grid_moments(ld, lim=2.0, n=401)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        lap = cs.laplace(demos, feats, 1.0, prior=prior, rng=0)
    assert lap.space == "theta" and lap.converged
    assert lap.pareto_k < 0.7
    sd = np.sqrt(var)
    assert np.all(np.abs(lap.mean - mean) < 0.1 * sd)
    assert np.allclose(np.diag(lap.cov), var, rtol=0.1)
    draws = lap.sample(20000, rng=1)
    assert np.all(np.abs(draws.mean(0) - lap.mean) < 5 * np.sqrt(np.diag(lap.cov) / 20000))


def test_laplace_warns_on_skewed_posterior():
    demos, feats = _problem(16, 100, 5, seed=0)
    with pytest.warns(RuntimeWarning, match="Pareto"):
        lap = cs.laplace(demos, feats, 10.0, prior=cs.GaussianPrior(np.zeros(16)), rng=0)
    assert lap.pareto_k > 0.7


def test_laplace_sphere_and_box_samples_in_support():
    demos, feats = _problem(3, 40, 5, seed=6)
    lap = cs.laplace(demos, feats, 2.0, prior=cs.SpherePrior(3), rng=0)
    assert lap.space == "tangent"
    np.testing.assert_allclose(np.linalg.norm(lap.sample(50, rng=1), axis=1), 1.0)
    box = cs.BoxPrior(-1, 1)
    lapb = cs.laplace(demos, feats, 2.0, prior=box, rng=0)
    assert lapb.space == "logit"
    s = lapb.sample(200, rng=1)
    assert np.all((s > -1) & (s < 1))


# -- determinism, records, warnings ---------------------------------------------------------------
@pytest.mark.parametrize("method", ["mh", "rwmh", "hmc", "mala", "imh", "auto"])
def test_same_seed_same_samples(method):
    demos, feats = _problem(3, 20, 5, seed=9)
    kw = dict(prior=cs.GaussianPrior(np.zeros(3)), method=method, num_samples=30, warmup=20)
    if method != "mh":
        kw["num_chains"] = 4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        a = cs.sample_posterior(demos, feats, 1.0, rng=42, **kw)
        b = cs.sample_posterior(demos, feats, 1.0, rng=np.random.default_rng(42), **kw)
        c = cs.sample_posterior(demos, feats, 1.0, rng=43, **kw)
    np.testing.assert_array_equal(a.samples, b.samples)
    assert not np.array_equal(a.samples, c.samples)


def test_short_run_warns_and_record_is_consistent():
    demos, feats = _problem(3, 20, 5, seed=9)
    with pytest.warns(RuntimeWarning, match="ESS"):
        res = cs.sample_posterior(
            demos,
            feats,
            1.0,
            prior=cs.GaussianPrior(np.zeros(3)),
            method="mh",
            rng=0,
            num_samples=100,
            warmup=10,
        )
    assert res.samples.shape == (1, 100, 3)
    assert res.warnings and res.num_chains == 1
    assert res.ess.shape == res.rhat.shape == res.mcse.shape == res.mean.shape == (3,)
    assert res.ess_per_second == pytest.approx(res.ess.min() / res.seconds)
    assert not res.samples.flags.writeable
    with pytest.raises(AttributeError):
        res.method = "x"  # frozen


# -- bad inputs ------------------------------------------------------------------------------
def test_bad_inputs_raise_package_errors():
    demos, feats = _problem(3, 20, 5, seed=1)
    g = cs.GaussianPrior(np.zeros(3))
    bad = feats.copy()
    bad[2, 1] = np.nan
    with pytest.raises(cs.NonFiniteError):
        cs.make_log_density(demos, bad, 1.0, g)
    with pytest.raises(cs.NonFiniteError):
        cs.make_log_density(demos, feats, np.inf, g)
    with pytest.raises(cs.ShapeError):
        cs.make_log_density(demos[:, :2], feats, 1.0, g)
    with pytest.raises(cs.EmptyError):
        cs.make_log_density(np.zeros((0, 3)), feats, 1.0, g)
    with pytest.raises(cs.ConfigError):
        cs.make_log_density(demos, feats, -1.0, g)
    with pytest.raises(cs.ShapeError):
        cs.make_log_density(demos, feats, 1.0, cs.GaussianPrior(np.zeros(4)))
    with pytest.raises(cs.ShapeError):
        cs.sample_posterior(demos, feats, 1.0, prior=cs.SpherePrior(2), rng=0)
    with pytest.raises(cs.ConfigError):
        cs.make_log_density(demos, feats, 1.0, "gaussian")
    with pytest.raises(cs.UnknownNameError, match="hmc"):
        cs.sample_posterior(demos, feats, 1.0, prior=g, method="nuts", rng=0)
    with pytest.raises(cs.ConfigError, match="step_size"):
        cs.sample_posterior(demos, feats, 1.0, prior=g, method="hmc", rng=0, stepsize=0.1)
    with pytest.raises(cs.ConfigError):
        cs.sample_posterior(demos, feats, 1.0, prior=g, method="hmc", rng=None)
    with pytest.raises(cs.ConfigError):
        cs.sample_posterior(demos, feats, 1.0, prior=g, rng=0, num_samples=0)
    with pytest.raises(cs.ConfigError):
        cs.GaussianPrior(np.zeros(2), scale=-1.0)
    with pytest.raises(cs.ConfigError):
        cs.GaussianPrior(np.zeros(2), cov=[[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(cs.ConfigError):
        cs.BoxPrior([0, 1], [1, 1])
    with pytest.raises(cs.ConfigError):
        cs.SpherePrior(1)
    ld = cs.make_log_density(demos, feats, 1.0, g)
    with pytest.raises(cs.ShapeError):
        ld(np.zeros((2, 4)))
    with pytest.raises(cs.NonFiniteError):
        ld(np.full((1, 3), np.nan))


# -- round 2: HMC trajectory randomisation, IMH refit, auto rule, chain counts -----------------
def _lag1(x: np.ndarray) -> np.ndarray:
    """Lag-1 autocorrelation per dimension of ``x (chains, draws, k)``, pooled over chains."""
    d = x - x.mean(axis=1, keepdims=True)
    return (d[:, 1:] * d[:, :-1]).sum(axis=(0, 1)) / (d * d).sum(axis=(0, 1))


def test_hmc_draws_are_not_antithetic():
    """With a randomised quarter-period trajectory, successive HMC draws are nearly
    uncorrelated in theta *and* in |theta - median| (a half-period trajectory flips x -> -x:
    lag-1 of theta near -0.7 and of the folded draws near +0.7, which inflated the folded
    R-hat). The bound 0.35 is > 8 standard errors (1/sqrt(64 * 400) = 0.006) from both."""
    demos, feats = _problem(3, 100, 5, seed=12)
    res = cs.sample_posterior(
        demos,
        feats,
        1.0,
        prior=cs.GaussianPrior(np.zeros(3)),
        method="hmc",
        rng=3,
        num_chains=64,
        num_samples=400,
    )
    med = np.median(res.flat, axis=0)
    assert np.all(np.abs(_lag1(res.samples)) < 0.35)
    assert np.all(np.abs(_lag1(np.abs(res.samples - med))) < 0.35)
    assert res.rhat.max() < 1.01 and not res.warnings


def test_auto_rule_and_laplace_ess_fraction():
    """Near-Gaussian posterior (k=4, beta=1): the Laplace check's ESS fraction is high and auto
    picks the independence sampler; the skewed k=16, beta=10 posterior gets HMC."""
    demos, feats = _problem(4, 100, 5, seed=0)
    prior = cs.GaussianPrior(np.zeros(4))
    lap = cs.laplace(demos, feats, 1.0, prior=prior, rng=0, check_draws=256)
    assert 0.5 <= lap.ess_fraction <= 1.0
    res = cs.sample_posterior(demos, feats, 1.0, prior=prior, rng=1, num_samples=200)
    assert res.method == "imh" and res.num_chains == 256
    d16, f16 = _problem(16, 100, 5, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lap16 = cs.laplace(d16, f16, 10.0, prior=cs.GaussianPrior(np.zeros(16)), rng=0)
        assert lap16.ess_fraction < 0.5
        r16 = cs.sample_posterior(
            d16, f16, 10.0, prior=cs.GaussianPrior(np.zeros(16)), rng=1, num_samples=20, warmup=20
        )
    assert r16.method == "hmc"


def test_default_chains_by_regime():
    from choiceset._continuous._api import default_chains

    assert default_chains("mh", 10**6) == 1
    assert [default_chains("hmc", m, 16) for m in (100, 1000, 10**4, 10**6)] == [256, 64, 8, 8]
    assert [default_chains("imh", m, 3) for m in (100, 1044, 10**4)] == [256, 256, 32]


def test_weighted_proposal_fit_recovers_moments():
    """Importance-weighted refit: draws from a wide t proposal, weighted to N(mu, S), give mu
    and S back within a few standard errors of the weighted estimate (n = 20000)."""
    from scipy.stats import multivariate_normal

    from choiceset._continuous._samplers import TProposal, fit_proposal_weighted

    rng = np.random.default_rng(0)
    mu, cov = np.array([1.0, -2.0]), np.array([[1.0, 0.5], [0.5, 2.0]])
    q = TProposal(np.zeros(2), 2.5 * np.eye(2), 5.0)
    x, lq = q.sample_and_log_prob(rng, 20000)
    np.testing.assert_allclose(lq, q.log_prob(x), rtol=1e-12)
    lw = multivariate_normal(mu, cov).logpdf(x) - lq
    fit = fit_proposal_weighted(x, lw, np.inf)
    np.testing.assert_allclose(fit.mean, mu, atol=0.1)
    np.testing.assert_allclose(fit.chol @ fit.chol.T, cov, atol=0.2)


# -- joint inference of the rationality beta (rationality_prior=) ------------------------------
RPRIORS = [GammaPrior(2.0, 1.5), LogNormalPrior(0.3, 0.7)]


def test_rationality_priors_densities_and_draws():
    from scipy.stats import gamma, lognorm

    g, ln = GammaPrior(2.5, 1.5), LogNormalPrior(0.3, 0.7)
    beta = np.array([0.01, 0.5, 1.0, 3.0, 20.0])
    np.testing.assert_allclose(g.log_prob(beta), gamma(2.5, scale=1 / 1.5).logpdf(beta))
    np.testing.assert_allclose(ln.log_prob(beta), lognorm(0.7, scale=np.exp(0.3)).logpdf(beta))
    assert g.log_prob(np.array([0.0, -1.0])).tolist() == [-np.inf, -np.inf]
    s = np.linspace(-3, 3, 7)
    eps = 1e-6
    for p in (g, ln):
        np.testing.assert_allclose(p.log_prob_log_beta(s), p.log_prob(np.exp(s)) + s, atol=1e-12)
        fd = (p.log_prob_log_beta(s + eps) - p.log_prob_log_beta(s - eps)) / (2 * eps)
        np.testing.assert_allclose(p.grad_log_beta(s), fd, rtol=1e-6, atol=1e-6)
        fd2 = (p.grad_log_beta(s + eps) - p.grad_log_beta(s - eps)) / (2 * eps)
        np.testing.assert_allclose(p.hess_log_beta(s), fd2, rtol=1e-6, atol=1e-6)
    # draws: mean within 5 standard errors of the exact mean (n = 20000 independent draws)
    n = 20000
    for p, var in ((g, 2.5 / 1.5**2), (ln, (np.exp(0.49) - 1) * np.exp(0.6 + 0.49))):
        d = p.sample(n, rng=0)
        assert abs(d.mean() - p.mean) < 5 * np.sqrt(var / n)
    np.testing.assert_array_equal(g.sample(5, rng=1), g.sample(5, rng=np.random.default_rng(1)))


@pytest.mark.parametrize("rp", RPRIORS, ids=lambda p: p.kind)
@pytest.mark.parametrize("prior", PRIORS, ids=lambda p: p.kind)
@pytest.mark.parametrize("per_demo", [False, True])
def test_joint_density_gradient_hessian_and_value(prior, rp, per_demo):
    """x = (z, log beta): the value is the fixed-beta density at beta = e^s plus the log-beta
    prior; gradient (log beta included) and Hessian match central finite differences."""
    rng = np.random.default_rng(0)
    sets = [rng.standard_normal((20, 3)) for _ in range(4)]
    demos = np.stack([s[0] for s in sets])
    choice = sets if per_demo else sets[0]
    ld = cs.make_log_density(demos, choice, None, prior, rationality_prior=rp)
    assert isinstance(ld, JointLogDensity) and ld.dim == 4 and ld.theta_dim == 3
    x = rng.standard_normal((5, 4))
    val, grad = ld.value_and_grad(x)
    np.testing.assert_allclose(val, ld(x))
    ref = [cs.make_log_density(demos, choice, float(np.exp(xi[3])), prior)(xi[:3])[0] for xi in x]
    np.testing.assert_allclose(val, np.array(ref) + rp.log_prob_log_beta(x[:, 3]), atol=1e-10)
    eps = 1e-6
    eye = np.eye(4)
    fd = np.stack([(ld(x + eps * eye[j]) - ld(x - eps * eye[j])) / (2 * eps) for j in range(4)], 1)
    np.testing.assert_allclose(grad, fd, atol=1e-6, rtol=1e-6)
    h = ld.hessian(x[0])
    fdh = np.stack(
        [
            (
                ld.value_and_grad(x[:1] + eps * eye[j])[1]
                - ld.value_and_grad(x[:1] - eps * eye[j])[1]
            )[0]
            / (2 * eps)
            for j in range(4)
        ],
        1,
    )
    np.testing.assert_allclose(h, fdh, atol=1e-5, rtol=1e-5)


def test_dloglik_dbeta_formula():
    """d/dbeta log L = sum_i theta.phi_i - sum_g n_g E_softmax_g[theta.Phi] (finite differences
    of the reference likelihood), which is what the joint gradient in log beta uses."""
    rng = np.random.default_rng(2)
    sets = [rng.standard_normal((15, 3)) for _ in range(3)]
    demos = np.stack([s[1] for s in sets])
    theta = rng.standard_normal(3)
    beta, eps = 1.3, 1e-6
    fd = (
        cs.log_likelihood(theta, demos, sets, beta + eps)
        - cs.log_likelihood(theta, demos, sets, beta - eps)
    ) / (2 * eps)
    formula = 0.0
    for phi, alts in zip(demos, sets, strict=True):  # each demo is a row of its own set
        r = alts @ theta
        p = np.exp(beta * r - np.logaddexp.reduce(beta * r))
        formula += theta @ phi - p @ r
    np.testing.assert_allclose(fd, formula, rtol=1e-6)
    ld = cs.make_log_density(
        demos, sets, None, cs.GaussianPrior(np.zeros(3)), rationality_prior=RPRIORS[1]
    )
    x = np.append(theta, np.log(beta))[None]
    _, g = ld.value_and_grad(x)
    assert g[0, 3] == pytest.approx(
        beta * formula + RPRIORS[1].grad_log_beta(np.log(beta)), rel=1e-9
    )


def _arviz():
    """ArviZ, imported as the library imports it (its refactor announcement silenced)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        import arviz as az
    return az


def _ess(x: np.ndarray) -> float:
    """ArviZ ESS of the mean of ``x (chains, draws)``."""
    az = _arviz()
    return float(az.ess(az.convert_to_dataset({"x": x[:, :, None]}), method="mean")["x"].values[0])


def _check_joint(draws: np.ndarray, w: np.ndarray, grid_vals: np.ndarray) -> None:
    """Mean and variance of ``draws (chains, draws)`` against the exact grid posterior.

    |mean - exact| <= 4 sd / sqrt(ESS of the draws); |var - exact| <= 4 sqrt(m4 - var^2) /
    sqrt(ESS of the squared deviations), with the exact fourth central moment m4 of the grid.
    """
    mu = w @ grid_vals
    var = w @ (grid_vals - mu) ** 2
    m4 = w @ (grid_vals - mu) ** 4
    est = draws.mean()
    assert abs(est - mu) <= 4 * np.sqrt(var / _ess(draws)), (est, mu)
    sq = (draws - est) ** 2
    tol = 4 * np.sqrt((m4 - var**2) / _ess(sq))
    assert abs(sq.mean() - var) <= tol, (sq.mean(), var, tol)


@pytest.fixture(scope="module")
def joint_grid_case():
    """theta in 1-D (N(0, 1) prior), beta ~ Gamma(2, 1); exact posterior on an (theta, log beta)
    grid of 801 x 801 points (mass at the grid edges < 1e-9)."""
    rng = np.random.default_rng(11)
    feats = rng.standard_normal((30, 1))
    demos = feats[np.argsort(feats[:, 0])[-8:]][rng.choice(8, 6)]
    prior, rp = cs.GaussianPrior(np.zeros(1)), GammaPrior(2.0, 1.0)
    ld = cs.make_log_density(demos, feats, None, prior, rationality_prior=rp)
    t, s = np.linspace(-6, 6, 801), np.linspace(-8, 4, 801)
    g = np.stack(np.meshgrid(t, s, indexing="ij"), -1).reshape(-1, 2)
    lp = ld(g)
    w = np.exp(lp - lp.max())
    w /= w.sum()
    edge = w.reshape(801, 801)
    assert edge[[0, -1]].sum() + edge[:, [0, -1]].sum() < 1e-9
    return demos, feats, prior, rp, g, w


@pytest.mark.parametrize("method", ["hmc", "imh", "auto"])
def test_joint_moments_match_grid(joint_grid_case, method):
    demos, feats, prior, rp, g, w = joint_grid_case
    kw = {} if method == "auto" else {"num_chains": 32}
    res = cs.sample_posterior(
        demos,
        feats,
        prior=prior,
        rationality_prior=rp,
        method=method,
        rng=123,
        num_samples=400,
        **kw,
    )
    assert res.infers_rationality and res.rationality_samples.shape == res.samples.shape[:2]
    assert res.rhat.max() < 1.05 and res.rationality_rhat < 1.05
    _check_joint(res.samples[..., 0], w, g[:, 0])
    _check_joint(res.rationality_samples, w, np.exp(g[:, 1]))


def test_joint_sphere_matches_grid():
    """Sphere prior: direction u on the circle and scale beta; exact posterior on an
    (angle, log beta) grid, p(a, s) ~ L(e^s u(a)) p(s)."""
    rng = np.random.default_rng(3)
    feats = rng.standard_normal((25, 2))
    demos = feats[rng.choice(25, 5)]
    rp = LogNormalPrior(0.5, 0.8)
    a = np.linspace(-np.pi, np.pi, 721)[:-1]
    s = np.linspace(-6, 5, 661)
    A, S = np.meshgrid(a, s, indexing="ij")
    u = np.stack([np.cos(A), np.sin(A)], -1).reshape(-1, 2)
    sv = S.reshape(-1)
    lp = cs.log_likelihood(u * np.exp(sv)[:, None], demos, feats, 1.0) + rp.log_prob_log_beta(sv)
    w = np.exp(lp - lp.max())
    w /= w.sum()
    res = cs.sample_posterior(
        demos,
        feats,
        prior=cs.SpherePrior(2),
        rationality_prior=rp,
        method="hmc",
        rng=7,
        num_samples=400,
        num_chains=32,
    )
    np.testing.assert_allclose(np.linalg.norm(res.flat, axis=1), 1.0)
    assert res.rhat.max() < 1.05 and res.rationality_rhat < 1.05
    for j in range(2):
        _check_joint(res.samples[..., j], w, u[:, j])
    _check_joint(res.rationality_samples, w, np.exp(sv))


def test_joint_box_matches_grid():
    rng = np.random.default_rng(4)
    feats = rng.standard_normal((30, 1))
    demos = feats[rng.choice(30, 5)]
    prior, rp = cs.BoxPrior(-1.0, 2.0), GammaPrior(3.0, 1.0)
    t, s = np.linspace(-1, 2, 601), np.linspace(-8, 4.5, 601)
    T, S = np.meshgrid(t, s, indexing="ij")
    tv, sv = T.reshape(-1), S.reshape(-1)
    lp = cs.log_likelihood((tv * np.exp(sv))[:, None], demos, feats, 1.0)
    lp = lp + rp.log_prob_log_beta(sv)
    w = np.exp(lp - lp.max())
    w /= w.sum()
    res = cs.sample_posterior(
        demos,
        feats,
        prior=prior,
        rationality_prior=rp,
        method="hmc",
        rng=8,
        num_samples=400,
        num_chains=32,
    )
    assert np.all((res.flat >= -1) & (res.flat <= 2))
    assert res.rhat.max() < 1.05 and res.rationality_rhat < 1.05
    _check_joint(res.samples[..., 0], w, tv)
    _check_joint(res.rationality_samples, w, np.exp(sv))


def test_joint_map_and_laplace(joint_grid_case):
    demos, feats, prior, rp, g, w = joint_grid_case
    mode = cs.find_map(demos, feats, prior=prior, rationality_prior=rp)
    assert isinstance(mode, JointMode) and mode.converged
    best = g[np.argmax(w)]  # grid spacing 0.015 in both coordinates
    assert abs(mode.theta[0] - best[0]) < 0.015 and abs(np.log(mode.rationality) - best[1]) < 0.015
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lap = cs.laplace(demos, feats, prior=prior, rationality_prior=rp, rng=0)
    assert lap.joint and lap.dim == 1 and lap.mode.shape == (2,) and lap.cov.shape == (2, 2)
    assert lap.rationality_mode == pytest.approx(mode.rationality)
    theta, beta = lap.sample_joint(50, rng=1)
    assert theta.shape == (50, 1) and beta.shape == (50,) and np.all(beta > 0)
    rng = np.random.default_rng(5)
    feats3 = rng.standard_normal((40, 3))
    demos3 = feats3[:5]
    for p in (cs.SpherePrior(3), cs.BoxPrior(-0.3, 0.3)):
        m = cs.find_map(demos3, feats3, prior=p, rationality_prior=RPRIORS[0])
        assert m.converged
        ld = cs.make_log_density(demos3, feats3, m.rationality, p)
        _, gth, _ = ld.loglik_grad_hess(m.theta)
        s = np.log(m.rationality)
        gs = m.theta @ gth + RPRIORS[0].grad_log_beta(s)  # d/ds = beta d/dbeta
        assert abs(gs) < 1e-6
        if isinstance(p, cs.SpherePrior):
            assert abs(np.linalg.norm(m.theta) - 1) < 1e-12
            assert np.max(np.abs(gth - m.theta * (m.theta @ gth))) < 1e-6
        else:
            free = np.abs(np.abs(m.theta) - 0.3) > 1e-6
            assert np.all(np.abs(gth[free]) < 1e-4)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            lp = cs.laplace(demos3, feats3, prior=p, rationality_prior=RPRIORS[0], rng=0)
        t, b = lp.sample_joint(20, rng=0)
        assert np.all(b > 0) and t.shape == (20, 3)


@pytest.mark.parametrize("method", ["mh", "rwmh", "hmc", "mala", "imh", "auto"])
def test_joint_same_seed_same_samples(method):
    demos, feats = _problem(3, 20, 5, seed=9)
    kw = dict(
        prior=cs.GaussianPrior(np.zeros(3)),
        rationality_prior=RPRIORS[0],
        method=method,
        num_samples=30,
        warmup=20,
    )
    if method != "mh":
        kw["num_chains"] = 4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        a = cs.sample_posterior(demos, feats, rng=42, **kw)
        b = cs.sample_posterior(demos, feats, None, rng=np.random.default_rng(42), **kw)
        c = cs.sample_posterior(demos, feats, rng=43, **kw)
    np.testing.assert_array_equal(a.samples, b.samples)
    np.testing.assert_array_equal(a.rationality_samples, b.rationality_samples)
    assert not np.array_equal(a.rationality_samples, c.rationality_samples)


def test_joint_record_and_warnings():
    demos, feats = _problem(3, 20, 5, seed=9)
    with pytest.warns(RuntimeWarning, match="ESS"):
        res = cs.sample_posterior(
            demos,
            feats,
            prior=cs.GaussianPrior(np.zeros(3)),
            rationality_prior=RPRIORS[1],
            method="mh",
            rng=0,
            num_samples=100,
            warmup=10,
        )
    assert res.rationality_samples.shape == (1, 100) and not res.rationality_samples.flags.writeable
    assert np.all(res.rationality_samples > 0)
    assert np.isfinite([res.rationality_ess, res.rationality_rhat, res.rationality_mcse]).all()
    min_ess = min(res.ess.min(), res.rationality_ess)
    assert res.ess_per_second == pytest.approx(min_ess / res.seconds)
    assert res.rationality_mean == pytest.approx(res.rationality_samples.mean())
    init = np.column_stack([np.zeros((4, 3)), np.full(4, 2.0)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r2 = cs.sample_posterior(
            demos,
            feats,
            prior=cs.SpherePrior(3),
            rationality_prior=RPRIORS[0],
            method="rwmh",
            rng=0,
            num_samples=5,
            warmup=0,
            num_chains=4,
            init=init + np.array([1.0, 0, 0, 0]),
        )
    assert r2.rationality_samples.shape == (4, 5)
    fixed = cs.sample_posterior(
        demos,
        feats,
        1.0,
        prior=cs.GaussianPrior(np.zeros(3)),
        method="hmc",
        rng=0,
        num_samples=200,
        num_chains=16,
    )
    assert fixed.rationality_samples is None and np.isnan(fixed.rationality_ess)
    assert not fixed.infers_rationality and np.isnan(fixed.rationality_mean)


def test_joint_density_far_out_is_zero_not_nan():
    demos, feats = _problem(2, 20, 5, seed=1)
    ld = cs.make_log_density(
        demos, feats, None, cs.GaussianPrior(np.zeros(2)), rationality_prior=RPRIORS[1]
    )
    x = np.array([[1.0, -1.0, 150.0], [1.0, -1.0, -150.0], [1.0, 1.0, 90.0]])
    val, grad = ld.value_and_grad(x)
    assert val[0] == val[1] == -np.inf and np.isfinite(val[2])
    assert np.all(np.isfinite(grad)) and np.all(grad[:2] == 0)


def test_joint_bad_inputs_raise_package_errors():
    demos, feats = _problem(3, 20, 5, seed=1)
    g = cs.GaussianPrior(np.zeros(3))
    rp = RPRIORS[0]
    with pytest.raises(cs.ConfigError, match="both"):
        cs.sample_posterior(demos, feats, 1.0, prior=g, rationality_prior=rp, rng=0)
    with pytest.raises(cs.ConfigError, match="both"):
        cs.find_map(demos, feats, 1.0, prior=g, rationality_prior=rp)
    with pytest.raises(cs.ConfigError, match="both"):
        cs.laplace(demos, feats, 2.0, prior=g, rationality_prior=rp, rng=0)
    with pytest.raises(cs.ConfigError, match="rationality_prior"):
        cs.sample_posterior(demos, feats, prior=g, rng=0)
    with pytest.raises(cs.ConfigError, match="GammaPrior"):
        cs.sample_posterior(demos, feats, prior=g, rationality_prior=2.0, rng=0)
    for bad in (
        lambda: GammaPrior(-1.0, 1.0),
        lambda: GammaPrior(2.0, 0.0),
        lambda: GammaPrior(True, 1.0),
        lambda: GammaPrior("2", 1.0),
        lambda: LogNormalPrior(0.0, -0.5),
        lambda: LogNormalPrior(0.0, 0.0),
    ):
        with pytest.raises(cs.ConfigError):
            bad()
    with pytest.raises(cs.NonFiniteError):
        GammaPrior(np.nan, 1.0)
    with pytest.raises(cs.NonFiniteError):
        LogNormalPrior(np.inf, 1.0)
    kw = dict(prior=g, rationality_prior=rp, method="rwmh", rng=0, num_chains=2, num_samples=5)
    with pytest.raises(cs.ShapeError):
        cs.sample_posterior(demos, feats, init=np.zeros((2, 3)), **kw)
    with pytest.raises(cs.ConfigError, match="beta"):
        cs.sample_posterior(demos, feats, init=np.zeros((2, 4)), **kw)
    with pytest.raises(cs.ConfigError):
        cs.sample_posterior(demos, feats, init=np.full((2, 4), -1.0), **kw)
    ld = cs.make_log_density(demos, feats, None, g, rationality_prior=rp)
    with pytest.raises(cs.ShapeError):
        ld(np.zeros((2, 3)))
    with pytest.raises(cs.NonFiniteError):
        ld(np.full((1, 4), np.nan))
    with pytest.raises(cs.ConfigError):
        cs.laplace(demos, feats, 1.0, prior=g, rng=0).sample_joint(3, rng=0)


# -- the shared MAP / Laplace solvers (fixed and joint beta are thin wrappers) -------------------
def test_riemannian_newton_on_sphere_times_line():
    """f(u, s) = s a.u - s^2 / 2 on S^2 x R has its maximum at u = a / |a|, s = |a|."""
    from choiceset._continuous._laplace import _riemannian_newton

    a = np.array([0.3, -1.2, 0.5])

    def derivs(x):
        u, s = x[:3], x[3]
        h = np.zeros((4, 4))
        h[:3, 3] = h[3, :3] = a
        h[3, 3] = -1.0
        return np.append(s * a, a @ u - s), h

    x, ok = _riemannian_newton(
        lambda x: float(x[3] * (a @ x[:3]) - 0.5 * x[3] ** 2),
        derivs,
        np.array([1.0, 0.0, 0.0, 0.1]),
        3,
        100,
        1e-10,
    )
    assert ok
    np.testing.assert_allclose(x, np.append(a / np.linalg.norm(a), np.linalg.norm(a)), atol=1e-9)
    # k = 0: plain damped Newton on R^n; -sum log cosh(x - c) overshoots from far without
    # the line search
    c = np.array([0.5, -2.0])
    x, ok = _riemannian_newton(
        lambda x: float(-np.sum(np.log(np.cosh(x - c)))),
        lambda x: (-np.tanh(x - c), np.diag(-((1 / np.cosh(x - c)) ** 2))),
        c + 3.0,
        0,
        100,
        1e-10,
    )
    assert ok
    np.testing.assert_allclose(x, c, atol=1e-9)


@pytest.mark.parametrize("solver", ["ridge", "levenberg"])
def test_bounded_newton_known_box_optima(solver):
    from choiceset._continuous import _laplace as L

    solve = L._ridge_solve if solver == "ridge" else L._levenberg_solve
    c = np.array([0.5, 2.0, -1.0])  # concave quadratic: the answer is clip(c, 0, 1)
    x, ok = L._bounded_newton(
        lambda x: (-0.5 * float((x - c) @ (x - c)), c - x, -np.eye(3)),
        np.full(3, 0.3),
        np.zeros(3),
        np.ones(3),
        solve,
        100,
        1e-10,
    )
    assert ok
    np.testing.assert_allclose(x, [0.5, 1.0, 0.0], atol=1e-9)
    if solver == "levenberg":  # non-concave: -(x0^2 - 1)^2 - (x1 - 3)^2, maxima x0 = +-1, x1 = 1
        x, ok = L._bounded_newton(
            lambda x: (
                -((x[0] ** 2 - 1) ** 2) - (x[1] - 3) ** 2,
                np.array([-4 * x[0] * (x[0] ** 2 - 1), -2 * (x[1] - 3)]),
                np.diag([-12 * x[0] ** 2 + 4, -2.0]),
            ),
            np.array([0.2, 0.0]),
            np.array([-2.0, -1.0]),
            np.array([2.0, 1.0]),
            solve,
            100,
            1e-10,
        )
        assert ok
        np.testing.assert_allclose([abs(x[0]), x[1]], [1.0, 1.0], atol=1e-8)


@pytest.mark.parametrize(
    "prior", [cs.GaussianPrior(np.zeros(3)), cs.BoxPrior(-0.3, 0.3), cs.SpherePrior(3)]
)
def test_joint_with_pinned_beta_matches_fixed(prior):
    """A log-normal prior of sd 1e-4 on log beta pins beta; the joint mode and the theta block
    of the joint Laplace covariance then equal the fixed-beta ones up to O(sigma^2) ~ 1e-8."""
    demos, feats = _problem(3, 40, 5, seed=4)
    beta = 2.0
    rp = LogNormalPrior(np.log(beta), 1e-4)
    fixed = cs.find_map(demos, feats, beta, prior=prior)
    joint = cs.find_map(demos, feats, prior=prior, rationality_prior=rp)
    assert joint.converged and abs(np.log(joint.rationality / beta)) < 1e-6
    np.testing.assert_allclose(joint.theta, fixed, atol=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lf = cs.laplace(demos, feats, beta, prior=prior, rng=0, check_draws=0)
        lj = cs.laplace(demos, feats, prior=prior, rationality_prior=rp, rng=0, check_draws=0)
    assert lf.space == lj.space and lj.joint and not lf.joint
    np.testing.assert_allclose(lj.mean[:3], lf.mean, atol=1e-6)
    np.testing.assert_allclose(lj.cov[:3, :3], lf.cov, atol=1e-6 * np.abs(lf.cov).max())
    assert lj.cov[3, 3] == pytest.approx(1e-8, rel=1e-2)


# -- sampling budget (target_ess / max_seconds) ----------------------------------------------
@pytest.mark.parametrize("method", ["hmc", "imh", "rwmh"])
def test_target_ess_stops_early_and_matches_grid(grid_case, method):
    """An easy target stops sampling well before num_samples; the draws still match the grid."""
    demos, feats, beta, prior, mean, var = grid_case
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a reached target warns about nothing
        res = cs.sample_posterior(
            demos,
            feats,
            beta,
            prior=prior,
            method=method,
            rng=7,
            num_samples=20_000,
            num_chains=32,
            target_ess=400,
        )
    assert res.stopped_by == "target"
    assert res.target_reached is True
    assert res.samples.shape[1] < 20_000
    assert res.ess.min() >= 400 and res.rhat.max() <= 1.01
    _check_moments(res, mean, var)


def test_target_ess_is_reproducible(grid_case):
    """The ESS checks are spaced by draw count, never by time: same seed, same draws, even with
    another process competing for the core."""
    demos, feats, beta, prior, _, _ = grid_case
    kw = dict(prior=prior, method="imh", num_samples=20_000, num_chains=8, target_ess=300)
    a = cs.sample_posterior(demos, feats, beta, rng=3, **kw)
    _ = np.linalg.svd(np.random.default_rng(0).normal(size=(300, 300)))  # perturb the timing
    b = cs.sample_posterior(demos, feats, beta, rng=3, **kw)
    assert a.stopped_by == b.stopped_by == "target"
    np.testing.assert_array_equal(a.samples, b.samples)


@pytest.mark.filterwarnings("ignore:sample_posterior")
def test_target_not_reached_is_reported(grid_case):
    demos, feats, beta, prior, _, _ = grid_case
    with pytest.warns(RuntimeWarning, match="target not reached.*num_samples=60"):
        res = cs.sample_posterior(
            demos, feats, beta, prior=prior, method="hmc", rng=1, num_samples=60, target_ess=1e9
        )
    assert res.target_reached is False
    assert res.stopped_by == "num_samples"
    assert res.samples.shape[1] == 60
    assert any("target not reached" in w for w in res.warnings)


@pytest.mark.filterwarnings("ignore:sample_posterior")
def test_max_seconds_stops_sampling_and_is_reported(grid_case):
    """A budget spent before sampling starts stops after the fewest draws the diagnostics need
    (behaviour only: nothing here depends on how fast the machine is)."""
    demos, feats, beta, prior, _, _ = grid_case
    with pytest.warns(RuntimeWarning, match="max_seconds=1e-09 was spent"):
        res = cs.sample_posterior(
            demos,
            feats,
            beta,
            prior=prior,
            method="hmc",
            rng=2,
            num_samples=100_000,
            target_ess=1e9,
            max_seconds=1e-9,
        )
    assert res.stopped_by == "max_seconds"
    assert res.target_reached is False
    assert res.samples.shape[1] == 8
    plain = cs.sample_posterior(demos, feats, beta, prior=prior, method="mh", rng=2, num_samples=50)
    assert plain.target_reached is None and plain.stopped_by == "num_samples"


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), True, "10"])
def test_budget_options_are_checked(grid_case, bad):
    demos, feats, beta, prior, _, _ = grid_case
    for name in ("target_ess", "max_seconds"):
        with pytest.raises(cs.ConfigError, match=name):
            cs.sample_posterior(demos, feats, beta, prior=prior, rng=0, **{name: bad})


@pytest.mark.parametrize("ties", ["many", "few"])
@pytest.mark.parametrize("shape", [(1, 9, 2), (1, 50, 3), (4, 101, 3), (16, 200, 5), (64, 37, 2)])
def test_diagnostics_equal_arviz(shape, ties):
    """The NumPy bulk ESS, rank R-hat and MCSE of the mean are ArviZ's, to rounding: on
    autocorrelated draws with many exact ties (rounded values, like MH rejections) and a
    constant coordinate, or with a few ties only (a handful of repeated values, as folding
    about the median gives)."""
    import warnings

    from choiceset._continuous._diagnostics import summarize

    az = _arviz()

    rng = np.random.default_rng(sum(shape))
    x = rng.normal(size=shape)
    x = 0.1 * np.cumsum(x, axis=1) + x
    if ties == "many":
        x[..., -1] = np.round(x[..., -1])
        if shape[2] > 2:
            x[..., 1] = 0.5  # constant
    else:  # three values repeated once or twice each in the first coordinate
        flat = x[..., 0].reshape(-1)
        flat[[1, 2, 3]] = flat[0]
        flat[-1] = flat[-2]
        x[..., 0] = flat.reshape(x.shape[:2])
    c, n, k = shape
    half = n // 2
    split = x if c > 1 else x[0, : 2 * half].reshape(2, half, k)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = az.convert_to_dataset({"t": x})
        ess = az.ess(ds, method="bulk")["t"].values
        rhat = az.rhat(az.convert_to_dataset({"t": split}))["t"].values
        mcse = az.mcse(ds, method="mean")["t"].values
    got = summarize(x)
    for mine, theirs in zip(got, (ess, rhat, mcse), strict=True):
        np.testing.assert_allclose(mine, theirs, rtol=1e-12, atol=0, equal_nan=True)


# -- the truncated (screened) log-partition at high rationality ------------------------------
def _mp_reference(sets, refs, counts, beta, w):
    """log-partitions (C, G) of the sets shifted by their reference demo ``refs[g]`` and
    sum_g n_g E_softmax_g[Phi - ref_g] (C, k), in 50-digit arithmetic."""
    import mpmath

    mp = mpmath.mpf
    with mpmath.workdps(50):
        lse = np.zeros((w.shape[0], len(sets)))
        exp = np.zeros(w.shape)
        for c, wc in enumerate(w):
            for g, (feats, ref, n_g) in enumerate(zip(sets, refs, counts, strict=True)):
                rows = [[mp(float(b)) - mp(float(o)) for b, o in zip(row, ref, strict=True)]
                        for row in feats]  # fmt: skip
                r = [mp(beta) * mpmath.fsum(mp(float(a)) * b for a, b in zip(wc, row, strict=True))
                     for row in rows]  # fmt: skip
                top = max(r)
                e = [mpmath.exp(x - top) for x in r]
                s = mpmath.fsum(e)
                lse[c, g] = float(top + mpmath.log(s))
                for j in range(w.shape[1]):
                    num = mpmath.fsum(ei * row[j] for ei, row in zip(e, rows, strict=True))
                    exp[c, j] += float(n_g * num / s)
    return lse, exp


@pytest.mark.parametrize("per_demo", [False, True])
def test_truncated_log_partition_matches_arbitrary_precision(per_demo):
    """At high beta the kernel sums only the terms within log M + 37 nats of each set's
    largest, screened by a float32 product with a rigorous rounding margin: values and
    expectations equal a 50-digit reference to rounding, and the value-only path agrees."""
    rng = np.random.default_rng(4)
    k, m = 3, 400
    sets = [3.0 * rng.standard_normal((m, k)) for _ in range(3 if per_demo else 1)]
    if per_demo:  # one demonstration in each set
        demos = np.stack([sets[0][3], sets[1][7], sets[2][11]])
    else:
        demos = sets[0][[3, 7, 11, 13, 17]]
    beta = 12.0
    w = rng.standard_normal((4, k)) * 2.0
    ld = cs.make_log_density(
        demos, sets if per_demo else sets[0], beta, cs.GaussianPrior(np.zeros(k))
    )
    kern = ld._kernel
    screened = kern._truncated(beta * w, expected=True)
    assert screened is not None  # the truncated form is the one under test
    refs, counts = (demos, [1, 1, 1]) if per_demo else (demos[:1], [5])
    ref_lse, ref_exp = _mp_reference(sets, refs, counts, beta, w)
    scale = np.abs(ref_exp).max()
    for truncate in (True, False):  # the truncated and the dense forms
        lse, expected = kern.logz_and_expected(w, truncate=truncate)
        np.testing.assert_allclose(lse, ref_lse, rtol=1e-14, atol=1e-12)
        np.testing.assert_allclose(expected, ref_exp, rtol=0, atol=1e-12 * scale)
        np.testing.assert_array_equal(kern.logz(w, truncate=truncate), lse)


def test_truncated_form_is_used_only_where_it_pays():
    """Low beta (nothing within reach of the depth) and a spread-out softmax (more than 3 % of
    the terms kept) take the dense forms; both agree with the truncated form where it is on;
    the samplers switch it on from the Laplace fit's sigma points."""
    rng = np.random.default_rng(5)
    feats = rng.standard_normal((2000, 4))
    demos = feats[:5]
    prior = cs.GaussianPrior(np.zeros(4))
    low = cs.make_log_density(demos, feats, 0.5, prior)._kernel
    assert low._truncated(0.5 * rng.standard_normal((3, 4)), expected=True) is None
    high = cs.make_log_density(demos, feats, 1.0, prior)._kernel
    w_far = 200.0 * np.linalg.qr(rng.standard_normal((4, 4)))[0][:3]  # concentrated softmax
    w_near = np.full((3, 4), 4.0)  # spread > depth, but most terms kept
    assert high._truncated(w_far, expected=True) is not None
    assert high._truncated(w_near, expected=True) is None
    on = high.logz_and_expected(w_far, truncate=True)
    off = high.logz_and_expected(w_far)
    np.testing.assert_allclose(on[0], off[0], rtol=1e-14)
    np.testing.assert_allclose(on[1], off[1], rtol=1e-12, atol=1e-12)
    assert np.all(high.kept_fraction(w_far) < 0.03) and np.all(high.kept_fraction(w_near) > 0.03)
    # the run-level choice: off where the softmax is spread, on where it is concentrated
    ld_low = cs.make_log_density(demos, feats, 1.0, prior)
    ld_high = cs.make_log_density(demos, feats, 200.0, prior)
    pts = 0.5 + 0.05 * rng.standard_normal((9, 4))
    assert not choose_truncation(ld_low, pts).truncate
    assert choose_truncation(ld_high, pts).truncate
    assert not ld_high.truncate  # a copy: the given density is unchanged


@pytest.fixture(scope="module")
def high_beta_case():
    """A 2-D posterior at beta 150 from Boltzmann-drawn demos (the truncated kernel's regime:
    most evaluations keep under 3 % of the terms), with its exact moments by quadrature on a
    fine grid around the mode."""
    rng = np.random.default_rng(21)
    feats = rng.standard_normal((400, 2))
    theta = np.array([0.6, -0.8])
    logits = 150.0 * feats @ theta
    p = np.exp(logits - logits.max())
    demos = feats[rng.choice(400, size=5, p=p / p.sum())]
    prior = cs.GaussianPrior(np.zeros(2))
    ld = cs.make_log_density(demos, feats, 150.0, prior)
    _, _, w = _grid_moments(ld, lim=6.0, n=241)  # coarse: where the mode is
    i, j = np.unravel_index(np.argmax(w), w.shape)
    x = np.linspace(-6, 6, 241)
    mean, var, _ = _grid_moments(ld, lim=3.0, n=601, centre=(x[i], x[j]))
    return demos, feats, prior, mean, var


@pytest.mark.parametrize("method", ["hmc", "mala", "auto", "rwmh", "imh"])
def test_high_beta_moments_match_grid_with_the_truncated_kernel(
    high_beta_case, method, monkeypatch
):
    """HMC and ``auto`` (which picks HMC here) run on the truncated kernel, mix and match the
    exact moments; MALA (on the truncated kernel too), the random walk and the independence
    sampler (whose t proposal misses this skewed posterior's tail) match them or say they have
    not mixed in 500 draws."""
    demos, feats, prior, mean, var = high_beta_case
    calls = {"all": 0, "truncated": 0}
    orig = _density._Kernel._truncated
    orig_logz, orig_both = _density._Kernel.logz, _density._Kernel.logz_and_expected

    def counting(self, bw, expected):
        out = orig(self, bw, expected)
        calls["truncated"] += out is not None
        return out

    def logz(self, w, truncate=False):
        calls["all"] += 1
        return orig_logz(self, w, truncate)

    def both(self, w, truncate=False):
        calls["all"] += 1
        return orig_both(self, w, truncate)

    monkeypatch.setattr(_density._Kernel, "_truncated", counting)
    monkeypatch.setattr(_density._Kernel, "logz", logz)
    monkeypatch.setattr(_density._Kernel, "logz_and_expected", both)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = cs.sample_posterior(
            demos, feats, 150.0, prior=prior, method=method, rng=7, num_samples=500, num_chains=32
        )
    mixed = not any("have not mixed" in str(w.message) for w in caught)
    if method in ("hmc", "mala", "auto"):  # on from the chains' positions
        assert calls["truncated"] > 0.3 * calls["all"]
    if method in ("hmc", "auto"):
        assert mixed and res.method == "hmc"
    elif not mixed:  # one-step, random-walk or independence moves: slower, and it says so
        return
    _check_moments(res, mean, var)
