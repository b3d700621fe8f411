"""Lavaworld: dynamics, features, planner, the limited human and the Boltzmann choice helper."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import minimize

from choiceset import ConfigError, NonFiniteError, ShapeError
from choiceset.tasks import make
from choiceset.tasks._human import boltzmann_choice, boltzmann_log_probs
from choiceset.tasks.lavaworld import (
    LavaworldHuman,
    LavaworldModel,
    LavaworldParams,
    make_lavaworld,
)

T = 20
# lava close to the diagonal (seen early), off to one side, and out of sight (> 0.3 away)
NEAR = np.array([0.45, 0.55])
SIDE = np.array([0.62, 0.38])
HIDDEN = np.array([0.26, 0.74])


@pytest.fixture(scope="module")
def task():
    return make("lavaworld-v0")


@pytest.fixture(scope="module")
def quiet():
    """The same task with a noise-free human (deterministic policy)."""
    return make_lavaworld(noise_std=0.0, draws_per_hypothesis=2)


def min_dist(states: np.ndarray, lava: np.ndarray) -> np.ndarray:
    return np.linalg.norm(states - lava, axis=-1).min(axis=-1)


# ---------------------------------------------------------------- shapes, bounds, params
def test_shapes_and_bounds(task):
    m = task.model
    assert (m.horizon, m.input_dim, m.state_dim, m.context_dim) == (T, 2, 2, 2)
    assert m.feature_names == ("smoothness", "lava_distance")
    assert m.hypotheses.shape == (6, 2)
    np.testing.assert_allclose(m.hypotheses[:, 1], [0, 0.2, 0.4, 0.6, 0.8, 1.0])
    np.testing.assert_array_equal(m.hypotheses[:, 0], 1.0)
    np.testing.assert_array_equal(task.true_weights, [1.0, 1.0])
    assert np.all(np.isfinite(m.input_low)) and np.all(m.input_low < m.input_high)
    assert m.discrete_inputs is None
    ctx = task.sample_contexts(50, np.random.default_rng(0))
    assert ctx.shape == (50, 2) and np.all((ctx >= 0.25) & (ctx <= 0.75))
    u = m.random_inputs(64, NEAR, np.random.default_rng(1))
    assert u.shape == (64, T, 2)
    assert np.all(u >= m.input_low) and np.all(u <= m.input_high)
    x = m.rollout(u, NEAR)
    assert x.shape == (64, T + 1, 2)
    np.testing.assert_allclose(x[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(x[:, -1], 1.0, atol=1e-12)
    assert m.features(x, NEAR).shape == (64, 2)
    # broad: detours of many sizes
    dev = np.abs(x - m.straight_line).max(axis=(1, 2))
    assert dev.min() < 0.03 and dev.max() > 0.4
    for w in m.hypotheses:
        p = m.plan(w, NEAR)
        assert p.shape == (T, 2) and np.all(np.abs(p) <= m.input_high)


def test_params_validation():
    with pytest.raises(ConfigError, match="visiblity_radius"):
        LavaworldParams.from_dict({"visiblity_radius": 0.3})
    with pytest.raises(ConfigError, match="visiblity_radius"):
        make("lavaworld-v0", visiblity_radius=0.3)
    for bad in (
        {"horizon": 1},
        {"horizon": 2.5},
        {"input_max": 0.0},
        {"correction_rate": 1.5},
        {"noise_std": -1.0},
        {"lava_low": 0.8},
        {"true_lava_weight": 0.5},
        {"lava_weights": (0.0, 0.0)},
        {"feature_scale": float("nan")},
        {"start": (1.0, 1.0)},
        {"goal": (1.0,)},
    ):
        with pytest.raises(ConfigError):
            LavaworldParams.from_dict(bad)
    p = LavaworldParams(visibility_radius=0.2, lava_weights=[0, 0.5, 1])
    assert LavaworldParams.from_dict(p.to_dict()) == p
    t = make("lavaworld-v0", visibility_radius=0.2)
    assert t.params["visibility_radius"] == 0.2 and t.params["horizon"] == T


def test_bad_inputs_raise(task):
    m = task.model
    with pytest.raises(ShapeError):
        m.rollout(np.zeros((3, T, 2)), np.zeros(3))
    with pytest.raises(ShapeError):
        m.rollout(np.zeros((3, T + 1, 2)), NEAR)
    with pytest.raises(NonFiniteError):
        m.rollout(np.full((1, T, 2), np.nan), NEAR)
    with pytest.raises(ShapeError):
        m.plan(np.ones(3), NEAR)
    with pytest.raises(ConfigError):
        task.human.demonstrate(NEAR, -1.0, 0)
    with pytest.raises(ConfigError):
        m.random_inputs(2, NEAR, None)


# ---------------------------------------------------------------- dynamics and features
@settings(max_examples=25, deadline=None)
@given(
    u=arrays(np.float64, (3, T, 2), elements=st.floats(-0.2, 0.2)),
    lava=arrays(np.float64, (2,), elements=st.floats(0.25, 0.75)),
)
def test_rollout_is_affine(u, lava):
    m = LavaworldModel()
    g, c0 = m.linear_dynamics(lava)
    assert g.shape == (2 * (T + 1), 2 * T) and c0.shape == (2 * (T + 1),)
    x = m.rollout(u, lava)
    np.testing.assert_allclose(x.reshape(3, -1), u.reshape(3, -1) @ g.T + c0, atol=1e-12)
    # the recursive form stated in the docs: autopilot toward the goal plus the input
    xr = np.zeros((3, T + 1, 2))
    for t in range(T - 1):
        xr[:, t + 1] = xr[:, t] + (m.goal - xr[:, t]) / (T - t) + u[:, t]
    xr[:, T] = m.goal
    np.testing.assert_allclose(x, xr, atol=1e-12)
    # inverse dynamics recovers the effective inputs
    u_eff = u.copy()
    u_eff[:, -1] = 0.0
    np.testing.assert_allclose(m.inputs_for(x), u_eff, atol=1e-12)


def test_features_vectorised_equal_naive(task):
    m, p = task.model, LavaworldParams()
    x = m.rollout(m.random_inputs(16, SIDE, np.random.default_rng(2)), SIDE)
    got = m.features(x, SIDE)
    unit = 2.0 / T  # |goal - start|^2 / T
    for b in range(x.shape[0]):
        energy = sum(
            (x[b, t + 1, 0] - x[b, t, 0]) ** 2 + (x[b, t + 1, 1] - x[b, t, 1]) ** 2
            for t in range(T)
        )
        dist = sum(np.hypot(*(x[b, t] - SIDE)) for t in range(T + 1)) / (T + 1)
        want = p.feature_scale * np.array([-energy / unit, dist / p.lava_distance_unit])
        np.testing.assert_allclose(got[b], want, rtol=1e-12)
    np.testing.assert_allclose(m.features(m.straight_line, SIDE)[0], -p.feature_scale)


def test_reward_gradient_matches_finite_differences(task):
    m = task.model
    u = m.random_inputs(1, NEAR, np.random.default_rng(3))[0]
    theta = np.array([1.0, 0.7])
    _, g = m.reward_and_input_grad(u, NEAR, theta)
    h = 1e-6
    num = np.zeros_like(u)
    for i in range(T):
        for j in range(2):
            d = np.zeros_like(u)
            d[i, j] = h
            num[i, j] = (
                m.reward_and_input_grad(u + d, NEAR, theta)[0]
                - m.reward_and_input_grad(u - d, NEAR, theta)[0]
            ) / (2 * h)
    np.testing.assert_allclose(g, num, atol=1e-6 * max(1.0, np.abs(g).max()))
    assert np.all(g[-1] == 0.0)  # the last input has no effect


# ---------------------------------------------------------------- planner
@pytest.mark.parametrize("lava", [NEAR, SIDE], ids=["near", "side"])
@pytest.mark.parametrize("w", [0.4, 1.0])
def test_planner_matches_generic_optimiser(task, lava, w):
    """L-BFGS-B with the analytic gradient vs. finite-difference L-BFGS-B from random starts."""
    m = task.model
    theta = np.array([1.0, w])

    def reward(v):
        u = np.zeros((T, 2))
        u[:-1] = v.reshape(T - 1, 2)
        return float(m.features(m.rollout(u, lava), lava) @ theta)

    planned = reward(m.plan(theta, lava)[:-1].reshape(-1))
    starts = m.random_inputs(8, lava, np.random.default_rng(4))
    bounds = [(-m.input_high[0], m.input_high[0])] * (2 * (T - 1))
    best = -np.inf
    for u0 in starts:
        res = minimize(lambda v: -reward(v), u0[:-1].reshape(-1), method="L-BFGS-B", bounds=bounds)
        best = max(best, -res.fun)
    assert planned >= best - 1e-5 * abs(best)


def test_planner_straight_for_zero_lava_weight_and_detours_otherwise(task):
    m = task.model
    for lava in (NEAR, SIDE, HIDDEN):
        u0 = m.plan(m.hypotheses[0], lava)
        np.testing.assert_array_equal(u0, 0.0)
        np.testing.assert_allclose(m.rollout(u0, lava), m.straight_line, atol=1e-15)
    d = [min_dist(m.rollout(m.plan(w, NEAR), NEAR), NEAR) for w in m.hypotheses]
    assert np.all(np.diff(d) > 0)  # more lava weight, wider berth
    # the detour goes away from the lava: SIDE is below the diagonal, so the path bends up
    x = m.rollout(m.plan(m.hypotheses[-1], SIDE), SIDE)
    assert np.all((x[1:-1, 1] - x[1:-1, 0]) > 0)


# ---------------------------------------------------------------- the limited human
def test_human_starts_ends_and_deviates_only_after_seeing_lava(quiet):
    m, h = quiet.model, quiet.human
    r_vis = quiet.params["visibility_radius"]
    for lava in (NEAR, SIDE):
        x = m.rollout(h.choice_set(lava, 0), lava)
        np.testing.assert_allclose(x[:, 0], np.zeros((x.shape[0], 2)), atol=1e-15)
        np.testing.assert_allclose(x[:, -1], np.ones((x.shape[0], 2)), atol=1e-12)
        for xi in x:
            near = np.linalg.norm(xi - lava, axis=-1) <= r_vis
            first = int(np.argmax(near))  # the first waypoint from which the lava is seen
            assert near.any()
            # the input at step `first` is the first that may steer: waypoints up to `first`
            # are on the straight line
            np.testing.assert_allclose(xi[: first + 1], m.straight_line[: first + 1], atol=1e-14)
        # w = 0 stays straight; w = 1 does deviate
        np.testing.assert_allclose(x[0], m.straight_line, atol=1e-14)
        assert np.abs(x[-1] - m.straight_line).max() > 0.05
    # lava never within sight: every hypothesis goes straight
    x = m.rollout(h.choice_set(HIDDEN, 0), HIDDEN)
    np.testing.assert_allclose(x, np.broadcast_to(m.straight_line, x.shape), atol=1e-14)


def test_human_noise_is_small_and_inputs_within_bounds(task):
    m, h = task.model, task.human
    u = h.choice_set(HIDDEN, np.random.default_rng(5))
    assert u.shape == (120, T, 2)
    assert np.all(u >= m.input_low) and np.all(u <= m.input_high)
    np.testing.assert_array_equal(u[:, -1], 0.0)
    # unseen lava: the inputs are pure N(0, sigma^2) noise; chi-square bound on its scale
    sigma = task.params["noise_std"]
    z = u[:, :-1].reshape(-1) / sigma
    n = z.size
    assert abs(np.mean(z**2) - 1.0) < 5 * np.sqrt(2.0 / n)


def test_choice_set_covers_every_hypothesis(task, quiet):
    m = task.model
    n_h, draws = m.hypotheses.shape[0], task.params["draws_per_hypothesis"]
    ref = m.rollout(quiet.human.choice_set(NEAR, 0)[::2], NEAR)  # noise-free run per hypothesis
    x = m.rollout(task.human.choice_set(NEAR, 1), NEAR)
    assert x.shape[0] == n_h * draws
    blocks = x.reshape(n_h, draws, T + 1, 2)
    # the draws of block h scatter around the noise-free run of hypothesis h (their mean is
    # closest to it), so Xi_H holds what the person would do for every hypothesis
    d = np.linalg.norm(blocks.mean(axis=1)[:, None] - ref[None], axis=-1).max(axis=-1)
    np.testing.assert_array_equal(d.argmin(axis=-1), np.arange(n_h))
    # and the runs differ across hypotheses by more than the noise
    assert np.all(np.diff(min_dist(ref, NEAR)) > 0)


def test_same_seed_same_choice_set_and_demos(task):
    h = task.human
    a = h.choice_set(SIDE, np.random.default_rng(7))
    np.testing.assert_array_equal(a, h.choice_set(SIDE, np.random.default_rng(7)))
    np.testing.assert_array_equal(a, h.choice_set(SIDE, 7))
    assert not np.array_equal(a, h.choice_set(SIDE, 8))
    d1 = [h.demonstrate(SIDE, 1.0, s) for s in range(5)]
    d2 = [h.demonstrate(SIDE, 1.0, s) for s in range(5)]
    np.testing.assert_array_equal(np.stack(d1), np.stack(d2))
    # demonstrate = choice_set(rng) then one uniform from the same rng: the demo is a member
    for s in range(3):
        g = np.random.default_rng(s)
        xi_h = h.choice_set(SIDE, g)
        idx = int(h.demonstration_indices(h.rewards(xi_h, SIDE), [1.0], g.random())[0])
        np.testing.assert_array_equal(h.demonstrate(SIDE, 1.0, s), xi_h[idx])


def test_human_is_limited(task):
    """The human's best trajectory for w = 1 passes closer to the lava than the optimum."""
    m, h = task.model, task.human
    theta = m.hypotheses[-1]
    for lava in (NEAR, SIDE, np.array([0.5, 0.5]), np.array([0.35, 0.45])):
        xi_h = h.choice_set(lava, 11)
        x = m.rollout(xi_h, lava)
        best = x[np.argmax(m.features(x, lava) @ theta)]
        opt = m.rollout(m.plan(theta, lava), lava)
        assert min_dist(best, lava) < min_dist(opt, lava) - 0.05
        # and the optimum is better than anything the person can do
        assert m.features(opt, lava) @ theta > np.max(m.features(x, lava) @ theta)


def test_reward_spread_is_several_nats(task):
    """Feature scale: the best of Xi_H beats its median by several nats (beta = 1)."""
    h = task.human
    gaps = []
    for i, lava in enumerate(task.sample_contexts(8, np.random.default_rng(12))):
        r = h.rewards(h.choice_set(lava, i), lava)
        gaps.append(r.max() - np.median(r))
    assert 2.0 < np.median(gaps) < 10.0


def test_model_does_not_reference_human(task):
    seen: set[int] = set()
    stack = [task.model]
    while stack:
        obj = stack.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        assert obj is not task.human and not isinstance(obj, LavaworldHuman)
        if isinstance(obj, dict):
            stack.extend(obj.values())
        elif isinstance(obj, list | tuple | set):
            stack.extend(obj)
        elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            stack.extend(getattr(obj, f.name) for f in dataclasses.fields(obj))
        elif hasattr(obj, "__dict__") and not isinstance(obj, type):
            stack.extend(vars(obj).values())
    assert task.human.model is task.model  # the reference goes one way only


# ---------------------------------------------------------------- Boltzmann choice
def test_boltzmann_choice_exact_frequencies():
    """Inverse-CDF at a stratified grid of n uniforms: each count is within 1 of n * p."""
    r = np.array([0.0, 1.0, -2.0, 3.0, 0.5])
    n = 10_000
    u = (np.arange(n) + 0.5) / n
    for beta in (0.0, 0.3, 1.0, 4.0):
        idx = boltzmann_choice(r, beta, u)
        p = np.exp(boltzmann_log_probs(r, beta))
        assert np.all(np.abs(np.bincount(idx, minlength=r.size) - n * p) <= 1.0)


def test_boltzmann_choice_common_random_numbers_and_limits():
    r = np.array([0.1, 2.0, -1.0, 1.5])
    betas = np.array([0.0, 0.5, 1.0, 1e4])
    idx = boltzmann_choice(r, betas, 0.3)
    assert idx.shape == (4,) and idx[0] == int(0.3 * r.size) and idx[-1] == np.argmax(r)
    many = boltzmann_choice(r, betas[:, None], np.linspace(0, 0.999, 7)[None, :])
    assert many.shape == (4, 7) and np.all(many[-1] == np.argmax(r))
    assert boltzmann_choice(np.array([1e300, -1e300]), 1.0, 0.99) == 0
    with pytest.raises(ConfigError):
        boltzmann_choice(r, 1.0, 1.0)
    with pytest.raises(ConfigError):
        boltzmann_choice(r, -1.0, 0.5)


@settings(max_examples=50, deadline=None)
@given(
    r=arrays(np.float64, st.integers(1, 8), elements=st.floats(-50, 50)),
    beta=st.floats(0, 20),
    u=st.floats(0, 1, exclude_max=True),
)
def test_boltzmann_choice_is_valid_index(r, beta, u):
    i = int(boltzmann_choice(r, beta, u))
    assert 0 <= i < r.size
    # every other item has probability < 8 e^-50, i.e. a sliver of [0, 1) at its ends
    if r.size > 1 and beta * (np.max(r) - np.sort(r)[-2]) > 50 and 1e-6 < u < 1 - 1e-6:
        assert i == np.argmax(r)


# -- the paper's demonstrator (lavaworld-intended-v0) ------------------------------------------


def test_intended_demonstrator_aims_at_the_true_reward_whatever_beta():
    task = make("lavaworld-intended-v0")
    p = task.human.params
    assert p.demonstrator == "intended" and p.correction_rate == 0.1
    assert task.id == "lavaworld-intended-v0"
    rewards = np.arange(len(task.model.hypotheses) * p.draws_per_hypothesis, dtype=float)
    betas = np.array([0.0, 0.5, 2.0, 50.0])
    for u in (0.0, 0.37, 0.999):
        idx = task.human.demonstration_indices(rewards, betas, u)
        assert np.all(idx == idx[0])  # the same demonstration at every beta
        assert idx[0] // p.draws_per_hypothesis == task.true_index  # aimed at the truth
    # demonstrate() gives that member of a fresh Xi_H, independent of beta
    ctx = np.array([0.5, 0.45])
    a = task.human.demonstrate(ctx, 0.0, np.random.default_rng(3))
    b = task.human.demonstrate(ctx, 7.0, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)
    # the Boltzmann person's picks do depend on beta
    bz = make("lavaworld-v0").human
    picks = bz.demonstration_indices(rewards, betas, 0.37)
    assert picks[-1] == rewards.argmax() and len(set(picks.tolist())) > 1


def test_demonstrator_is_validated():
    with pytest.raises(ConfigError, match="demonstrator"):
        make("lavaworld-v0", demonstrator="oracle")
    with pytest.raises(ConfigError, match="demonstrator"):
        make("lavaworld-v0", demonstrator=3)


def test_run_repetition_uses_the_persons_own_demonstrations():
    from choiceset.learners import run_repetition

    rows = run_repetition(
        "lavaworld-intended-v0",
        learners=("ours",),
        rationalities=[0.5, 2.0],
        n_demos=2,
        seed=1,
        learner_config={"generators": {"noisy": {"samples": 1}}},
    ).rows
    a, b = (json_stats(r) for r in rows)
    # same demonstrations at both betas: the same alternatives, beating the demo as often
    assert a["noisy"]["n"] == b["noisy"]["n"]
    assert {k: v["beats_demo"] for k, v in a.items()} == {k: v["beats_demo"] for k, v in b.items()}


def json_stats(row):
    import json

    return json.loads(row["alt_stats"])
