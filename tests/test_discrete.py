"""The discrete core (Eq. 1-4): arbitrary-precision checks, choice-set handling, bad inputs."""

from __future__ import annotations

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import choiceset as cs
from choiceset._choicesets import ChoiceSets
from choiceset._likelihood import (
    log_partition,
    loglik_and_grad_prepared,
    loglik_prepared,
    prepare,
)

# ------------------------------------------------------------------------------------------
# brute force: direct exp() with 60 significant digits
# ------------------------------------------------------------------------------------------


def _mp_posterior(demos, sets, hyps, beta, prior=None):
    """Eq. 2-3 literally: prior * prod_i exp(beta r(xi_i)) / sum_{xi' in C_i} exp(beta r(xi'))."""
    h = hyps.shape[0]
    prior = np.ones(h) if prior is None else np.asarray(prior, float)
    with mpmath.workdps(60):
        b = mpmath.mpf(beta)
        vals, lls = [], []
        for j in range(h):
            th = [mpmath.mpf(float(x)) for x in hyps[j]]

            def reward(phi, th=th):
                return mpmath.fsum(t * mpmath.mpf(float(f)) for t, f in zip(th, phi, strict=True))

            lik = mpmath.mpf(1)
            for phi, s in zip(demos, sets, strict=True):
                rows = list(s)
                if not any(np.array_equal(r, phi) for r in rows):
                    rows.append(phi)
                lik *= mpmath.exp(b * reward(phi)) / mpmath.fsum(
                    mpmath.exp(b * reward(r)) for r in rows
                )
            lls.append(mpmath.log(lik))
            vals.append(mpmath.mpf(float(prior[j])) * lik)
        total = mpmath.fsum(vals)
        return [v / total for v in vals], lls


def _world(rng, scale, offset=0.0, n=3, m=6, h=5, k=3, shared=True):
    feats = offset + scale * rng.normal(size=(m if shared else n * m, k))
    hyps = rng.normal(size=(h, k))
    hyps /= np.linalg.norm(hyps, axis=1, keepdims=True)
    if shared:
        demos = feats[rng.choice(m, size=n)]
        sets = [feats] * n
        choice = feats
    else:
        blocks = feats.reshape(n, m, k)
        demos = blocks[np.arange(n), rng.integers(0, m, size=n)]
        sets = list(blocks)
        choice = sets
    return demos, choice, sets, hyps


def _check_against_mp(post, exact_p, exact_ll, rtol):
    assert np.all(np.isfinite(post.probs)) and np.all(~np.isnan(post.log_probs))
    ep = np.array([float(p) for p in exact_p])
    big = ep > 1e-250
    np.testing.assert_allclose(post.probs[big], ep[big], rtol=rtol)
    assert np.all(post.probs[~big] <= 1e-240)
    ell = np.array([float(x) for x in exact_ll])
    np.testing.assert_allclose(post.log_likelihood, ell, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("scale", [1.0, 1e3, 1e6])
@pytest.mark.parametrize("beta", [0.0, 1.0, 30.0, 1e3])
@pytest.mark.parametrize("shared", [True, False])
def test_posterior_matches_mpmath_extreme(scale, beta, shared):
    rng = np.random.default_rng(int(np.log10(scale)) * 100 + int(beta) + 7 * shared)
    demos, choice, sets, hyps = _world(rng, scale, shared=shared)
    prior = rng.dirichlet(np.ones(hyps.shape[0]))
    post = cs.discrete_posterior(demos, choice, hyps, beta, prior=prior)
    exact_p, exact_ll = _mp_posterior(demos, sets, hyps, beta, prior)
    _check_against_mp(post, exact_p, exact_ll, rtol=1e-9)


@pytest.mark.parametrize("beta", [1e2, 1e3])
def test_posterior_matches_mpmath_large_common_offset(beta):
    """Rewards ~1e9 that differ by O(1): the belief is non-trivial and needs no cancellation."""
    rng = np.random.default_rng(int(beta))
    demos, choice, sets, hyps = _world(rng, scale=1e-3, offset=1e6, shared=False)
    post = cs.discrete_posterior(demos, choice, hyps, beta)
    exact_p, exact_ll = _mp_posterior(demos, sets, hyps, beta)
    assert 0.01 < float(max(exact_p)) < 0.9999  # really non-trivial
    _check_against_mp(post, exact_p, exact_ll, rtol=1e-9)


def test_demo_missing_from_its_set_is_added():
    rng = np.random.default_rng(1)
    feats = rng.normal(size=(5, 2))
    demo = rng.normal(size=(1, 2))
    hyps = rng.normal(size=(4, 2))
    with_demo = cs.discrete_posterior(demo, np.vstack([feats, demo]), hyps, 2.0)
    without = cs.discrete_posterior(demo, feats, hyps, 2.0)
    np.testing.assert_allclose(without.log_probs, with_demo.log_probs, rtol=1e-13, atol=1e-13)
    exact_p, _ = _mp_posterior(demo, [feats], hyps, 2.0)
    np.testing.assert_allclose(without.probs, [float(p) for p in exact_p], rtol=1e-12)
    # present demos are not duplicated
    c = ChoiceSets.shared(np.vstack([feats, demo]), 1)
    assert c.including_demos(demo) is c
    assert ChoiceSets.shared(feats, 1).including_demos(demo).features.shape == (6, 2)


def test_shared_set_is_the_all_equal_special_case():
    rng = np.random.default_rng(2)
    feats = rng.normal(size=(7, 3))
    demos = feats[[0, 3, 3, 5]]
    hyps = rng.normal(size=(6, 3))
    a = cs.discrete_posterior(demos, feats, hyps, 1.5)
    b = cs.discrete_posterior(demos, [feats] * 4, hyps, 1.5)
    c = cs.discrete_posterior(demos, ChoiceSets.shared(feats, 4), hyps, 1.5)
    np.testing.assert_allclose(a.log_probs, b.log_probs, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(a.log_probs, c.log_probs)
    # Eq. 4: beta sum_i r(xi_i) - N log sum exp(beta r(xi'))
    r = hyps @ feats.T
    eq4 = 1.5 * (hyps @ demos.sum(0)) - 4 * np.logaddexp.reduce(1.5 * r, axis=1)
    np.testing.assert_allclose(a.log_likelihood, eq4, rtol=1e-12)


def test_per_demo_sets_differ_from_shared():
    rng = np.random.default_rng(3)
    s1, s2 = rng.normal(size=(4, 2)), rng.normal(size=(6, 2))
    demos = np.vstack([s1[0], s2[1]])
    hyps = rng.normal(size=(3, 2))
    post = cs.discrete_posterior(demos, [s1, s2], hyps, 1.0)
    r1, r2 = hyps @ s1.T, hyps @ s2.T
    ll = hyps @ demos.sum(0) - np.logaddexp.reduce(r1, axis=1) - np.logaddexp.reduce(r2, axis=1)
    np.testing.assert_allclose(post.log_likelihood, ll, rtol=1e-12)


def test_prior_handling():
    rng = np.random.default_rng(4)
    feats = rng.normal(size=(5, 2))
    hyps = rng.normal(size=(4, 2))
    uni = cs.discrete_posterior(feats[:1], feats, hyps, 1.0)
    ones = cs.discrete_posterior(feats[:1], feats, hyps, 1.0, prior=np.ones(4))
    huge = cs.discrete_posterior(feats[:1], feats, hyps, 1.0, prior=np.full(4, 1e308))
    np.testing.assert_allclose(uni.probs, ones.probs, rtol=1e-14)
    np.testing.assert_allclose(uni.probs, huge.probs, rtol=1e-14)
    pr = np.array([0.0, 2.0, 1.0, 0.0])
    post = cs.discrete_posterior(feats[:1], feats, hyps, 1.0, prior=pr)
    assert post.probs[0] == 0.0 and post.probs[3] == 0.0 and np.isneginf(post.log_probs[0])
    assert np.isclose(post.probs.sum(), 1.0) and not np.any(np.isnan(post.log_probs))
    exact_p, _ = _mp_posterior(feats[:1], [feats], hyps, 1.0, pr)
    np.testing.assert_allclose(post.probs, [float(p) for p in exact_p], rtol=1e-12)
    assert np.isfinite(post.entropy)


def test_prior_is_normalised_in_log_space():
    # beta * gap = 1e6 nats for hypothesis 0 beats a prior ratio of 1e330 (760 nats)
    post = cs.discrete_posterior([[1.0]], [[0.0]], [[1.0], [-1.0]], 1e6, prior=[1e-320, 1e10])
    assert post.probs.tolist() == [1.0, 0.0] and post.map_index == 0
    # and the prior itself keeps its exact log: log(1e-320 / (1e-320 + 1e10))
    flat = cs.discrete_posterior([[0.0]], [[0.0]], [[1.0], [-1.0]], 1.0, prior=[1e-320, 1e10])
    np.testing.assert_allclose(flat.log_probs, [np.log(1e-320) - np.log(1e10), 0.0], rtol=1e-14)


@pytest.mark.parametrize(
    ("args", "what"),
    [
        (([["1.0"]], [[0.0]], [[1.0]], 1.0), "demo features"),
        (([[1.0]], np.array([[0.0]], dtype=object).astype(str), [[1.0]], 1.0), "text"),
        (([[1.0]], [[0.0]], [[1.0]], "1.0"), "rationality"),
    ],
)
def test_numeric_text_is_refused(args, what):
    with pytest.raises(cs.ChoiceSetError, match=what):
        cs.discrete_posterior(*args)


def test_caller_arrays_are_not_frozen():
    hyps = np.eye(2)
    feats = np.eye(2)
    post = cs.discrete_posterior(feats[:1], feats, hyps, 1.0)
    assert hyps.flags.writeable and feats.flags.writeable
    assert not post.hypotheses.flags.writeable and not post.log_probs.flags.writeable


F = np.array([[0.0, 1.0], [1.0, 0.0], [0.5, 0.5]])
H = np.eye(2)


@pytest.mark.parametrize(
    ("kwargs", "err"),
    [
        ({"demo_features": [[np.nan, 0.0]]}, cs.NonFiniteError),
        ({"demo_features": [[np.inf, 0.0]]}, cs.NonFiniteError),
        ({"choice_sets": np.array([[0.0, np.inf]])}, cs.NonFiniteError),
        ({"hypotheses": [[np.nan, 1.0]]}, cs.NonFiniteError),
        ({"demo_features": [[0.0, 1.0, 2.0]]}, cs.ShapeError),
        ({"choice_sets": np.ones((3, 3))}, cs.ShapeError),
        ({"demo_features": np.zeros((0, 2))}, cs.EmptyError),
        ({"demo_features": []}, cs.EmptyError),
        ({"choice_sets": np.zeros((0, 2))}, cs.EmptyError),
        ({"choice_sets": [F, F]}, cs.ShapeError),  # 2 per-demo sets for 1 demo
        ({"rationality": -0.1}, cs.ConfigError),
        ({"rationality": float("nan")}, cs.NonFiniteError),
        ({"rationality": "high"}, cs.ConfigError),
        ({"hypotheses": np.ones((2, 3))}, cs.ShapeError),
        ({"hypotheses": np.zeros((0, 2))}, cs.EmptyError),
        ({"prior": [1.0]}, cs.ShapeError),
        ({"prior": [1.0, -1.0]}, cs.ConfigError),
        ({"prior": [0.0, 0.0]}, cs.ConfigError),
        ({"prior": [np.nan, 1.0]}, cs.NonFiniteError),
    ],
)
def test_bad_inputs_raise_named_errors(kwargs, err):
    args = {
        "demo_features": F[:1],
        "choice_sets": F,
        "hypotheses": H,
        "rationality": 1.0,
        "prior": None,
    }
    args.update(kwargs)
    with pytest.raises(err) as info:
        cs.discrete_posterior(**args)
    assert isinstance(info.value, cs.ChoiceSetError) and str(info.value)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_overflow_raises_not_nan():
    feats = np.array([[1e300, 0.0], [-1e300, 0.0]])
    hyps = np.array([[1e8, 0.0], [0.0, 1.0]])
    # the demo beats the alternative by an infinite margin under theta_0: exact limit, no NaN
    post = cs.discrete_posterior(feats[:1], feats, hyps, 1e3)
    np.testing.assert_allclose(post.probs, [2 / 3, 1 / 3])
    # an alternative better than the demo by an overflowing margin: NumericalError, not NaN
    with pytest.raises(cs.NumericalError):
        cs.discrete_posterior(feats[1:], feats, hyps, 1e3)


@settings(max_examples=100, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.floats(0.0, 1e3),
    st.sampled_from([1e-6, 1.0, 1e3, 1e6]),
    st.integers(1, 4),
    st.booleans(),
)
def test_no_nan_belief_ever(seed, beta, scale, n, shared):
    rng = np.random.default_rng(seed)
    demos, choice, _, hyps = _world(rng, scale, n=n, m=4, h=4, k=2, shared=shared)
    post = cs.discrete_posterior(demos, choice, hyps, beta)
    assert np.all(np.isfinite(post.probs)) and not np.any(np.isnan(post.log_probs))
    assert np.isclose(post.probs.sum(), 1.0, rtol=1e-12)
    assert np.all(post.log_probs <= 1e-12)
    assert 0.0 <= post.entropy <= np.log(4) + 1e-12


def test_grad_path_agrees_with_loglik_and_finite_differences():
    rng = np.random.default_rng(5)
    demos, choice, _, _ = _world(rng, 1.0, n=3, m=5, shared=False)
    d, c = prepare(demos, choice)
    w = rng.normal(size=(4, 3))
    ll, grad = loglik_and_grad_prepared(w, d, c, 2.0)
    np.testing.assert_allclose(ll, loglik_prepared(w, d, c, 2.0), rtol=1e-12)
    eps = 1e-6
    for j in range(3):
        e = np.zeros(3)
        e[j] = eps
        fd = (loglik_prepared(w + e, d, c, 2.0) - loglik_prepared(w - e, d, c, 2.0)) / (2 * eps)
        np.testing.assert_allclose(grad[:, j], fd, rtol=1e-6, atol=1e-7)


def test_log_partition_definition():
    rng = np.random.default_rng(6)
    sets = [rng.normal(size=(3, 2)), rng.normal(size=(5, 2))]
    c = ChoiceSets.per_demo(sets)
    w = rng.normal(size=(4, 2))
    lp = log_partition(w, c, 0.7)
    for g, s in enumerate(sets):
        np.testing.assert_allclose(lp[:, g], np.logaddexp.reduce(0.7 * w @ s.T, axis=1))


def test_log_likelihood_public_wrapper():
    ll1 = cs.log_likelihood(H[0], F[:1], F, 1.0)
    lln = cs.log_likelihood(H, F[:1], F, 1.0)
    assert np.ndim(ll1) == 0 and ll1 == pytest.approx(lln[0])


@pytest.mark.parametrize("layout", ["shared", "few_large", "many_small"])
@pytest.mark.parametrize("scale,beta", [(1.0, 1.0), (100.0, 10.0), (3.0, 1e6)])
def test_fast_path_is_identical_to_unclipped_unblocked(monkeypatch, layout, scale, beta):
    """Raising far-negative exponents to -700 changes no bit of the result, at any block size;
    the block size changes at most BLAS's rounding of the rewards."""
    import choiceset._likelihood as lik

    rng = np.random.default_rng(3)
    k, n = 6, 4
    if layout == "shared":
        sets = scale * rng.normal(size=(3000, k))
        demos = sets[rng.choice(3000, size=n, replace=False)]
    else:
        size = 700 if layout == "few_large" else 20
        sets = [scale * rng.normal(size=(size, k)) for _ in range(n)]
        demos = np.array([s[rng.integers(size)] for s in sets])
    hyps = rng.normal(size=(97, k))
    d, c = prepare(demos, sets)
    monkeypatch.setattr(lik, "_DISCRETE_BLOCK_ENTRIES", 1 << 30)
    one_block = lik.loglik_parts(hyps, d, c, beta)
    for block in (1 << 12, 1 << 18, 1 << 30):
        monkeypatch.setattr(lik, "_DISCRETE_BLOCK_ENTRIES", block)
        monkeypatch.setattr(lik, "_EXP_FLOOR", -np.inf)  # np.maximum(x, -inf): no clipping
        ref = lik.loglik_parts(hyps, d, c, beta)
        monkeypatch.setattr(lik, "_EXP_FLOOR", -700.0)
        got = lik.loglik_parts(hyps, d, c, beta)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])
        np.testing.assert_allclose(got[1], one_block[1], rtol=1e-14)
        np.testing.assert_allclose(got[0], one_block[0], rtol=1e-14, atol=1e-12 * scale)


@pytest.mark.parametrize("layout", ["shared", "few_large", "many_small"])
def test_shift_free_form_equals_the_max_shifted_form(monkeypatch, layout):
    """Hypotheses whose rewards stay within +-_SHIFT_FREE_BOUND skip the max subtraction; the
    log-likelihood is the same as with it, and a mix of both forms in one call (large-norm
    hypotheses take the shifted form) is consistent with either."""
    import choiceset._likelihood as lik

    rng = np.random.default_rng(11)
    k, n = 5, 3
    if layout == "shared":
        sets = rng.normal(size=(2500, k))
        demos = sets[rng.choice(2500, size=n, replace=False)]
    else:
        size = 600 if layout == "few_large" else 15
        sets = [rng.normal(size=(size, k)) for _ in range(n)]
        demos = np.array([s[rng.integers(size)] for s in sets])
    hyps = rng.normal(size=(40, k))
    hyps /= np.linalg.norm(hyps, axis=1, keepdims=True)
    hyps[::7] *= 1e4  # beta |w| |Phi - ref| far above the bound: the shifted form
    d, c = prepare(demos, sets)
    for beta in (0.3, 1.0, 2.0):
        gap, spread = lik.loglik_parts(hyps, d, c, beta)
        monkeypatch.setattr(lik, "_SHIFT_FREE_BOUND", -1.0)  # every hypothesis shifted
        gap_s, spread_s = lik.loglik_parts(hyps, d, c, beta)
        monkeypatch.undo()
        ll, ll_s = beta * gap - spread, beta * gap_s - spread_s
        np.testing.assert_allclose(ll, ll_s, rtol=1e-13, atol=1e-11)
        big = np.zeros(len(hyps), bool)
        big[::7] = True
        np.testing.assert_array_equal(gap[big], gap_s[big])  # same form, same numbers
        assert np.all(gap_s <= 0)  # the shifted form's gap: demos vs each set's best
        post = cs.discrete_posterior(demos, sets, hyps, beta)
        np.testing.assert_allclose(post.log_likelihood, ll_s, rtol=1e-13, atol=1e-11)
