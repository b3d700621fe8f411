"""The one-sided proposition: one-parameter families, the ceiling, sidedness, monotone share."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import choiceset as cs
from choiceset._errors import ConfigError, ShapeError
from choiceset._onesided import (
    monotone_share,
    one_parameter_family,
    one_sided_bound,
    one_sided_log_bound,
    onesided_checks,
    sidedness,
)


def test_family_of_lavaworld_weights():
    hyps = np.array([[1.0, w] for w in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)])
    fam = one_parameter_family(hyps)
    assert fam is not None
    np.testing.assert_allclose(fam.direction, [0.0, 1.0])
    np.testing.assert_allclose(fam.positions, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    assert fam.order.tolist() == list(range(6))
    np.testing.assert_allclose(fam.base + fam.positions[:, None] * fam.direction, hyps)


def test_family_unordered_and_not_a_family():
    hyps = np.array([[0.0, 2.0, 1.0], [0.0, -1.0, 1.0], [0.0, 0.5, 1.0]])
    fam = one_parameter_family(hyps)
    assert fam is not None
    np.testing.assert_allclose(fam.base + fam.positions[:, None] * fam.direction, hyps)
    assert np.all(np.diff(fam.positions[fam.order]) > 0)
    assert one_parameter_family(np.eye(3)) is None  # Cartpole-like: three directions
    assert one_parameter_family(np.array([[1.0, 0.0], [1.0, 0.0]])) is None  # no spread
    assert one_parameter_family(np.array([[1.0, 0.0], [1.0, 1.0], [1.0, 1.0]])) is None
    with pytest.raises(ShapeError, match="hypotheses"):
        one_parameter_family(np.ones((1, 2)))


def test_bounds_closed_form():
    assert one_sided_bound(1) == 1.0
    assert one_sided_bound(6) == pytest.approx((1 + 1 / 2 + 1 / 3 + 1 / 4 + 1 / 5 + 1 / 6) / 6)
    assert one_sided_bound(6) < 0.5 < one_sided_bound(4)
    assert one_sided_log_bound(6) == pytest.approx(-math.log(720) / 6)
    with pytest.raises(ConfigError):
        one_sided_bound(0)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 7),
    st.integers(1, 4),
    st.floats(0.0, 20.0),
    st.integers(0, 2**32 - 1),
)
def test_one_sided_sets_give_monotone_posteriors_and_the_bound(h, n, beta, seed):
    """Any one-sided set: likelihood non-decreasing in w, belief_k <= 1/(H-k+1), and the
    truth-averaged belief and tie-shared MAP hit are <= H_H / H."""
    rng = np.random.default_rng(seed)
    k = 3
    e = rng.normal(size=k)
    e /= np.linalg.norm(e)
    w = np.sort(rng.choice(np.linspace(-3, 3, 61), size=h, replace=False))
    hyps = rng.normal(size=k) + w[:, None] * e
    demos = rng.normal(size=(n, k))
    sets = []
    for i in range(n):
        d = rng.normal(size=(int(rng.integers(1, 12)), k))
        d -= (np.abs(d @ e) + d @ e)[:, None] * e  # e . d <= 0
        sets.append(demos[i] + d)
    post = cs.discrete_posterior(demos, sets, hyps, beta)
    ll = post.log_likelihood
    assert np.all(np.diff(ll) >= -1e-9 * (1 + np.abs(ll[1:])))
    p = np.exp(post.log_probs)
    assert np.all(p <= 1.0 / (h - np.arange(h)) + 1e-12)
    # the truth does not enter a one-sided posterior here, so averaging over truths is
    # averaging b_k (and the tie-shared MAP hit) over k
    assert p.mean() <= one_sided_bound(h) + 1e-12
    top = np.isclose(p, p.max(), rtol=1e-12, atol=0)
    assert top[-1]
    assert (top / top.sum()).mean() <= one_sided_bound(h) + 1e-12
    assert np.mean(np.log(np.maximum(p, 1e-300))) <= one_sided_log_bound(h) + 1e-9


def test_constant_largest_answer_attains_the_map_ceiling():
    h = 6
    # a posterior that is all on the largest weight: MAP hit 1 for truth H, 0 otherwise
    hits = np.array([1.0 if k == h - 1 else 0.0 for k in range(h)])
    assert hits.mean() <= one_sided_bound(h)
    # the flattest monotone posterior, uniform: tie-shared hit 1/H each -> 1/H; the ceiling
    # is the harmonic one, reached truth by truth by b = uniform on {k..H}
    per_truth = [1.0 / (h - k) for k in range(h)]
    assert np.mean(per_truth) == pytest.approx(one_sided_bound(h))


def test_sidedness_counts():
    demos = np.array([[0.0, 0.0], [1.0, 1.0]])
    alts = [np.array([[1.0, -1.0], [0.0, 0.0], [2.0, 0.5]]), np.array([[0.0, 0.0]])]
    s = sidedness(demos, alts, [0.0, 1.0])
    assert (s.more, s.less, s.level, s.one_sided_demos, s.demos) == (1, 2, 1, 1, 2)
    assert s.share_more == pytest.approx(0.25)
    with pytest.raises(ShapeError, match="one"):
        sidedness(demos, alts[:1], [0.0, 1.0])
    with pytest.raises(ShapeError, match="direction"):
        sidedness(demos, alts, [1.0])
    with pytest.raises(ConfigError, match="tol"):
        sidedness(demos, alts, [0.0, 1.0], tol=float("nan"))


def test_monotone_share():
    ll = np.array([[0.0, 1.0, 1.0], [0.0, -1.0, 2.0]])
    assert monotone_share(ll, [0, 1, 2]) == 0.5
    assert monotone_share(ll, [2, 1, 0]) == 0.0
    with pytest.raises(ShapeError):
        monotone_share(ll, [0, 1])
    with pytest.raises(ShapeError):
        monotone_share(np.zeros((0, 3)), [0, 1, 2])


def test_theory_rows_hold_and_are_deterministic():
    rows = onesided_checks(np.random.default_rng(3), 40, [0.5, 10.0])
    assert [r.verdict for r in rows] == ["holds", "holds", "value"] * 2
    again = onesided_checks(np.random.default_rng(3), 40, [0.5, 10.0])
    assert [r.to_dict() for r in rows] == [r.to_dict() for r in again]
    names = {r.proposition for r in cs.run_theory_checks(num_worlds=20, seed=1)}
    assert "One-sided" in names
