"""Tests of continuous reward-weight inference (priors, density, samplers, MAP, Laplace)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import choiceset as cs
from choiceset._continuous import _density
from choiceset._likelihood import loglik_and_grad_prepared, prepare

FAST_METHODS = ("imh", "hmc", "mala", "rwmh")


def _problem(k: int, m: int, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Random Gaussian features, one shared set of m alternatives, n demos drawn uniformly."""
    rng = np.random.default_rng(seed)
    feats = rng.standard_normal((m, k))
    return feats[rng.choice(m, size=n)], feats


def _grid_moments(ld: cs.LogDensity, lim: float = 6.0, n: int = 481):
    """Exact posterior mean and variance of theta in 2-D by quadrature on a fine grid."""
    x = np.linspace(-lim, lim, n)
    g = np.stack(np.meshgrid(x, x, indexing="ij"), axis=-1).reshape(-1, 2)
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
    assert [default_chains("hmc", m) for m in (100, 10**4, 10**6)] == [256, 64, 16]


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
