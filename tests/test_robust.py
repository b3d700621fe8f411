"""The uncertain-membership (robust) likelihood against brute-force enumeration of choice sets."""

from __future__ import annotations

import itertools

import mpmath as mp
import numpy as np
import pytest

import choiceset as cs
from choiceset import ConfigError
from choiceset._robust import _log_p_one


def _brute(z: np.ndarray, rho: float) -> float:
    """log E_S[1 / (1 + sum_{j in S} e^{z_j})] over all 2^M subsets, 50 digits."""
    with mp.workdps(50):
        tot = mp.mpf(0)
        r = mp.mpf(rho)
        for S in itertools.product((0, 1), repeat=len(z)):
            k = sum(S)
            den = 1 + mp.fsum(mp.e ** mp.mpf(float(zj)) for zj, s in zip(z, S, strict=True) if s)
            tot += r**k * (1 - r) ** (len(z) - k) / den
        return float(mp.log(tot))


@pytest.mark.parametrize("rho", [0.01, 0.3, 0.9, 0.99, 0.999])
@pytest.mark.parametrize("scale", [0.1, 3.0, 50.0, 2000.0])
def test_quadrature_matches_enumeration_of_all_subsets(rho: float, scale: float) -> None:
    rng = np.random.default_rng(int(rho * 1000) + int(scale))
    for m in (1, 4, 9):
        z = scale * rng.normal(size=m)
        got = _log_p_one(z[:, None], rho)[0]
        ref = _brute(z, rho)
        assert abs(got - ref) <= 1e-11 * max(1.0, abs(ref))


def test_limits_boltzmann_prop3_and_the_count_at_high_beta() -> None:
    rng = np.random.default_rng(1)
    feats = rng.normal(size=(8, 2))
    demo = feats[:1]
    hyps = rng.normal(size=(5, 2))
    # rho -> 1 is Eq. 3
    exact = cs.log_likelihood(hyps, demo, feats, 2.0)
    near = cs.robust_log_likelihood(hyps, demo, feats, 2.0, inclusion=1 - 1e-9)
    np.testing.assert_allclose(near, exact, atol=1e-6)
    # a set holding only the demonstration: nothing learned (Prop. 3), for any rho
    np.testing.assert_array_equal(cs.robust_log_likelihood(hyps, demo, demo, 5.0, 0.5), 0.0)
    # beta -> inf: log P -> (#alternatives beating the demo) * log(1 - rho)
    rho = 0.8
    ll = cs.robust_log_likelihood(hyps, demo, feats, 1e6, rho)
    beats = ((feats[1:] - demo) @ hyps.T > 0).sum(axis=0)
    np.testing.assert_allclose(ll, beats * np.log1p(-rho), atol=1e-9)
    # each alternative costs at most a factor (1 - rho)
    assert np.all(cs.robust_log_likelihood(hyps, demo, feats, 1e3, rho) >= 7 * np.log1p(-rho))


def test_mixture_over_rho_and_posterior_normalised() -> None:
    rng = np.random.default_rng(2)
    feats = [rng.normal(size=(6, 3)), rng.normal(size=(4, 3))]
    demos = np.stack([feats[0][2], feats[1][0]])
    hyps = rng.normal(size=(4, 3))
    rhos, wts = [0.5, 0.95], [1.0, 3.0]
    mix = cs.robust_log_likelihood(hyps, demos, feats, 1.5, rhos, wts)
    parts = np.stack([cs.robust_log_likelihood(hyps, demos, feats, 1.5, r) for r in rhos])
    ref = np.log(0.25 * np.exp(parts[0]) + 0.75 * np.exp(parts[1]))
    np.testing.assert_allclose(mix, ref, rtol=1e-12)
    post = cs.robust_discrete_posterior(demos, feats, hyps, 1.5, rhos, wts)
    assert post.probs.sum() == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(post.log_likelihood, mix)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"inclusion": 1.0}, "strictly between 0 and 1"),
        ({"inclusion": 0.0}, "strictly between 0 and 1"),
        ({"inclusion": [0.5, 0.7], "inclusion_weights": [1.0]}, "one entry per"),
        ({"inclusion": [0.5], "inclusion_weights": [-1.0]}, ">= 0"),
    ],
)
def test_bad_inclusion_is_an_error(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        cs.robust_log_likelihood([[1.0, 0.0]], [[0.0, 0.0]], [[1.0, 1.0]], 1.0, **kwargs)


def test_ours_robust_uses_ours_sets_and_config_inclusion() -> None:
    from choiceset import learners, tasks
    from choiceset.tasks import Demonstration

    task = tasks.make("lavaworld-v0")
    rng = np.random.default_rng(3)
    demos = []
    for ctx in task.sample_contexts(2, rng):
        u = task.human.demonstrate(ctx, 1.0, rng)
        demos.append(Demonstration(ctx, u, task.model.rollout(u[None], ctx)[0]))
    a = learners.learn("ours", demos, task.model, 1.0, rng=7)
    b = learners.learn("ours-robust", demos, task.model, 1.0, rng=7, config={"inclusion": [0.7]})
    np.testing.assert_array_equal(a.choice_sets.features, b.choice_sets.features)
    ref = cs.robust_discrete_posterior(
        learners.demo_features(demos, task.model), a.choice_sets, task.model.hypotheses, 1.0, 0.7
    )
    np.testing.assert_allclose(b.posterior.log_probs, ref.log_probs)
    with pytest.raises(ConfigError, match="inclusion"):
        learners.LearnerConfig.from_dict({"inclusion": [1.5]})


@pytest.mark.parametrize("rho", [0.05, 0.9, 0.999])
@pytest.mark.parametrize("scale", [0.01, 2.0, 300.0])
def test_windowed_sum_equals_every_factor_at_every_node(rho: float, scale: float) -> None:
    """Large sets take the O(M K) path; it agrees with the O(M Q) evaluation of every factor."""
    from choiceset._robust import _log_p_one_direct

    rng = np.random.default_rng(int(scale * 7) + int(rho * 100))
    for m in (40, 400):
        z = scale * rng.normal(size=(m, 3)) + scale * rng.normal()
        got = _log_p_one(z, rho)
        ref = _log_p_one_direct(z, rho)
        np.testing.assert_allclose(got, ref, rtol=1e-11, atol=1e-11)


def test_decaying_sums_match_the_sequential_recurrence():
    """The blocked closed form of y[q] = e^-h (x[q] + y[q-1]) equals the plain recurrence."""
    from choiceset._robust import _decaying_sums

    rng = np.random.default_rng(5)
    for q, h in ((1, 0.2), (7, 0.2), (400, 0.05), (1500, 0.3)):
        x = rng.exponential(size=(q, 3)) * np.exp(5 * rng.normal(size=(q, 3)))
        ref = np.empty_like(x)
        prev = np.zeros(3)
        e = np.exp(-h)
        for i in range(q):
            prev = e * x[i] + e * prev
            ref[i] = prev
        np.testing.assert_allclose(_decaying_sums(x, h), ref, rtol=1e-13, atol=0)
