"""Props. 1-4 and the coffee example: exact limit invariants, the bound, the CLI."""

from __future__ import annotations

import itertools
import json

import mpmath
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import choiceset as cs
from choiceset._theory import (
    TheoryResult,
    coffee_beliefs,
    limit_likelihood,
    limit_posterior,
    prop4_bound,
    prop4_monte_carlo,
    run_theory_checks,
)
from choiceset.cli import main

# ------------------------------------------------------------------------------------------
# strategies: one small world with integer features (reward ties are likely)
# ------------------------------------------------------------------------------------------


@st.composite
def worlds(draw):
    p = draw(st.integers(3, 7))
    k = draw(st.integers(1, 3))
    h = draw(st.integers(1, 5))
    ints = st.integers(-3, 3)
    feats = np.array(draw(st.lists(st.lists(ints, min_size=k, max_size=k), min_size=p, max_size=p)))
    hyps = np.array(draw(st.lists(st.lists(ints, min_size=k, max_size=k), min_size=h, max_size=h)))
    true = draw(st.integers(0, h - 1))
    ideal = np.array(draw(st.lists(st.booleans(), min_size=p, max_size=p)))
    ideal[draw(st.integers(0, p - 1))] = True
    r_true = np.where(ideal, hyps[true] @ feats.T, -np.inf)
    demo = int(np.argmax(r_true))
    keep = np.array(draw(st.lists(st.booleans(), min_size=p, max_size=p)))
    extra = np.array(draw(st.lists(st.booleans(), min_size=p, max_size=p)))
    sub = ideal & keep
    sub[demo] = True
    sup = ideal | extra
    prior = np.array(draw(st.lists(st.floats(0.01, 1.0), min_size=h, max_size=h)))
    return feats.astype(float), hyps.astype(float), true, demo, ideal, sub, sup, prior / prior.sum()


def _lik(feats, hyps, demo, mask):
    rew = (hyps @ feats.T)[None, None]  # (1, 1, H, P)
    return limit_likelihood(rew, mask[None, None], np.array([[demo]]))


@settings(max_examples=150, deadline=None)
@given(worlds())
def test_limit_support_ordering_subsets_supersets(world):
    feats, hyps, true, demo, ideal, sub, sup, prior = world
    l_id, l_sub, l_sup = (_lik(feats, hyps, demo, m) for m in (ideal, sub, sup))
    # pointwise likelihood order (also with ties: the maximisers only grow with the set)
    assert np.all(l_sup <= l_id) and np.all(l_id <= l_sub)
    for pr in (np.full_like(prior, 1 / prior.size), prior):
        b_id, d_id = limit_posterior(pr[None], l_id)
        b_sub, _ = limit_posterior(pr[None], l_sub)
        b_sup, _ = limit_posterior(pr[None], l_sup)
        assert d_id[0]  # theta* explains its own demo over Xi_H
        assert b_id[0, true] > 0 and b_sub[0, true] > 0
        s_sup, s_id, s_sub = b_sup[0] > 0, b_id[0] > 0, b_sub[0] > 0
        assert np.all(~s_sup | s_id) and np.all(~s_id | s_sub)
        assert not np.any(np.isnan(b_sup))


@settings(max_examples=80, deadline=None)
@given(worlds(), st.floats(0.0, 50.0))
def test_prop3_singleton_gives_prior_exactly(world, beta):
    feats, hyps, _, demo, *_, prior = world
    single = np.zeros(feats.shape[0], dtype=bool)
    single[demo] = True
    b, _ = limit_posterior(prior[None], _lik(feats, hyps, demo, single))
    assert np.array_equal(b[0], prior / prior.sum())
    post = cs.discrete_posterior(feats[demo], feats[demo][None], hyps, beta, prior=prior)
    assert np.all(post.log_likelihood == 0.0)
    np.testing.assert_allclose(post.probs, prior, rtol=1e-14)


def test_limit_likelihood_ties_split_mass():
    feats = np.array([[1.0], [1.0], [0.0]])  # xi and a duplicate: two maximisers for theta=+1
    hyps = np.array([[1.0], [-1.0]])
    lik = _lik(feats, hyps, 0, np.array([True, True, True]))
    np.testing.assert_array_equal(lik, [[0.5, 0.0]])
    # product over several demos
    rew = np.broadcast_to((hyps @ feats.T)[None, None], (1, 2, 2, 3))
    lik2 = limit_likelihood(rew, np.ones((1, 2, 3), bool), np.array([[0, 0]]))
    np.testing.assert_array_equal(lik2, [[0.25, 0.0]])


def test_limit_posterior_undefined_is_flagged_not_nan():
    b, defined = limit_posterior(np.array([[0.5, 0.5]]), np.zeros((1, 2)))
    assert not defined[0] and np.all(b == 0)


def test_limit_likelihood_refuses_demo_outside_set():
    with pytest.raises(cs.ConfigError):
        _lik(np.eye(3), np.eye(3), 0, np.array([False, True, True]))


# ------------------------------------------------------------------------------------------
# Prop. 4
# ------------------------------------------------------------------------------------------


def _bound_mp(n, beta, big_n):
    with mpmath.workdps(1000):  # enough digits that 1 - 1/(n - 1 + e^1000) is not rounded to 1
        e = mpmath.exp(mpmath.mpf(beta))
        return 1 - ((n - 2 + e) / (n - 1 + e)) ** big_n


def test_prop4_worked_example_29_percent():
    b = prop4_bound(2, 5.0, 50)
    assert b == pytest.approx(0.2852, abs=5e-4)
    assert b == pytest.approx(float(_bound_mp(2, 5, 50)), rel=1e-13)


@pytest.mark.parametrize("beta", [0.0, 1.0, 30.0, 200.0, 700.0, 1000.0])
@pytest.mark.parametrize("n", [2, 7, 1000])
def test_prop4_bound_stable_against_mpmath(n, beta):
    b = prop4_bound(n, beta, 25)
    assert np.isfinite(b) and 0.0 <= b <= 1.0
    exact = _bound_mp(n, beta, 25)
    # relative accuracy in the normal float range; below it (beta >~ 700) a tiny number or 0
    assert b == pytest.approx(float(exact), rel=1e-12, abs=1e-300)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.floats(0.0, 1.0), min_size=2, max_size=12),
    st.floats(0.0, 60.0),
    st.integers(1, 200),
)
def test_prop4_bound_dominates_exact_probability(raw, beta, big_n):
    r = np.asarray(raw)
    if r.max() == r.min():
        return  # cannot be normalised to [0, 1]
    r = (r - r.min()) / (r.max() - r.min())
    logits = beta * r
    p_min = np.exp(logits[np.argmin(r)] - np.logaddexp.reduce(logits))
    exact = -np.expm1(big_n * np.log1p(-p_min))  # P(a minimal xi appears in N demos)
    assert exact <= prop4_bound(r.size, beta, big_n) * (1 + 1e-12) + 1e-300


def test_prop4_monotone_in_beta_and_n():
    betas = [0.0, 0.5, 2.0, 10.0, 100.0]
    vals = [prop4_bound(4, b, 10) for b in betas]
    assert all(a >= b for a, b in itertools.pairwise(vals))
    assert prop4_bound(4, 2.0, 11) > prop4_bound(4, 2.0, 10)


@pytest.mark.parametrize(("n", "beta", "big_n"), [(2, 5.0, 50), (6, 1.0, 8)])
def test_prop4_monte_carlo_matches_bound_within_se(n, beta, big_n):
    sims = 20_000
    est, se = prop4_monte_carlo(n, beta, big_n, rng=np.random.default_rng(7), num_sims=sims)
    bound = prop4_bound(n, beta, big_n)
    exact_se = np.sqrt(bound * (1 - bound) / sims)
    assert se == pytest.approx(exact_se, rel=0.1)
    assert abs(est - bound) <= 4.5 * exact_se  # worst-case layout attains the bound


def test_prop4_monte_carlo_random_layout_below_bound():
    r = np.array([0.0, 1.0, 0.9, 0.3])
    sims = 20_000
    est, _ = prop4_monte_carlo(4, 3.0, 5, rng=11, num_sims=sims, rewards=r)
    logits = 3.0 * r
    p0 = np.exp(logits[0] - np.logaddexp.reduce(logits))
    exact = 1 - (1 - p0) ** 5
    assert exact < prop4_bound(4, 3.0, 5)
    assert abs(est - exact) <= 4.5 * np.sqrt(exact * (1 - exact) / sims)


def test_prop4_monte_carlo_deterministic_in_seed():
    assert prop4_monte_carlo(3, 1.0, 4, rng=5, num_sims=500) == prop4_monte_carlo(
        3, 1.0, 4, rng=5, num_sims=500
    )


@pytest.mark.parametrize(
    ("args", "err"),
    [
        ((1, 1.0, 5), cs.ConfigError),
        ((2, -1.0, 5), cs.ConfigError),
        ((2, float("nan"), 5), cs.NonFiniteError),
        ((2, 1.0, 0), cs.ConfigError),
        ((2.5, 1.0, 5), cs.ConfigError),
    ],
)
def test_prop4_bad_inputs(args, err):
    with pytest.raises(err):
        prop4_bound(*args)


def test_prop4_monte_carlo_bad_inputs():
    with pytest.raises(cs.ConfigError):
        prop4_monte_carlo(2, 1.0, 3, rng=None)
    with pytest.raises(cs.ConfigError):
        prop4_monte_carlo(3, 1.0, 3, rng=0, rewards=[0.5, 1.0, 0.0])
    with pytest.raises(cs.ShapeError):
        prop4_monte_carlo(3, 1.0, 3, rng=0, rewards=[0.0, 1.0])


# ------------------------------------------------------------------------------------------
# coffee example
# ------------------------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(st.floats(1e-3, 1e3))
def test_coffee_birl_prefers_spill_underestimate_recovers_upright(beta):
    b = coffee_beliefs([beta])
    assert 1 - b["full"][0] > 0.5  # BIRL: r_spill
    assert b["full"][0] == pytest.approx(b["full_closed_form"][0], abs=1e-12)
    assert b["under"][0] > 0.5 and b["ideal"][0] > 0.5  # r_upright


# ------------------------------------------------------------------------------------------
# the table and the CLI
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_run():
    return run_theory_checks(num_worlds=40, seed=3, rationalities=(1.0,))


def test_run_theory_checks_rows(small_run):
    props = {r.proposition for r in small_run}
    assert props == {"Prop. 1", "Prop. 2", "Prop. 3", "Prop. 4", "One-sided", "Coffee"}
    for r in small_run:
        assert isinstance(r, TheoryResult)
        assert r.holds + r.violations <= r.worlds
        d = r.to_dict()
        assert set(d) == {
            "proposition", "check", "setting", "prior", "worlds", "holds", "violations",
            "verdict", "detail",
        }  # fmt: skip
    theorems = [
        r
        for r in small_run
        if r.check.startswith(
            ("support(", "P(xi|", "Ideal and", "constructed world", "Xi_R = {xi}")
        )
        or r.proposition == "Coffee"
        or (r.proposition == "One-sided" and r.verdict != "value")
        or r.check.startswith(("MC of", "random normalised"))
    ]
    assert len(theorems) >= 10
    assert all(r.verdict == "holds" for r in theorems), [
        r for r in theorems if r.verdict != "holds"
    ]
    inj = next(r for r in small_run if r.check.startswith("constructed injective"))
    assert inj.verdict == "counterexamples found" and "b_ideal=" in inj.detail
    uni = next(r for r in small_run if r.prior == "uniform, injective rewards")
    assert uni.verdict == "holds"  # uniform prior + injective rewards: H = log|support|
    ex = next(r for r in small_run if "worked example" in r.check)
    assert "0.285" in ex.detail


def test_run_theory_checks_deterministic(small_run):
    again = run_theory_checks(num_worlds=40, seed=3, rationalities=(1.0,))
    assert [r.to_dict() for r in again] == [r.to_dict() for r in small_run]


def test_run_theory_checks_bad_config():
    with pytest.raises(cs.ConfigError):
        run_theory_checks(num_worlds=0)
    with pytest.raises(cs.ConfigError):
        run_theory_checks(num_worlds=5, rationalities=())
    with pytest.raises(cs.ConfigError):
        run_theory_checks(num_worlds=5, rationalities=(-1.0,))


def test_theory_result_validates():
    with pytest.raises(cs.ConfigError):
        TheoryResult("Prop. 1", "x", "limit", "uniform", 1, 2, 0, "holds")
    with pytest.raises(cs.ConfigError):
        TheoryResult("Prop. 1", "x", "limit", "uniform", 1, 1, 0, "maybe")


def test_cli_json_parses(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["theory", "--json", "--worlds", "12", "--seed", "1"])
    assert exc.value.code in (0, None)
    rows = json.loads(capsys.readouterr().out)
    assert isinstance(rows, list) and rows and all("verdict" in r for r in rows)


def test_cli_table(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["theory", "--worlds", "8"])
    assert exc.value.code in (0, None)
    assert "Prop. 4" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [["theory", "--worlds", "0"], ["theory", "--seed", "-2"]])
def test_cli_bad_input_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("choiceset: error:") and "\n" not in err
