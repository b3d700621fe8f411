"""Cartpole: dynamics against Gymnasium, features, the reaction-limited person, generators."""

from __future__ import annotations

import numpy as np
import pytest

from choiceset import tasks
from choiceset._errors import ConfigError
from choiceset.generators import discrete_slips, generate_counterfactuals
from choiceset.tasks.cartpole import (
    CartpoleModel,
    CartpoleParams,
    choice_set_spread,
    make_cartpole,
    make_gym_env,
)

SHORT = {"horizon": 60, "draws_per_hypothesis": 5}


def _demo(task, beta=1.0, seed=1):
    rng = np.random.default_rng(seed)
    ctx = task.sample_contexts(1, rng)[0]
    u = task.human.demonstrate(ctx, beta, rng)
    return tasks.Demonstration(ctx, u, task.model.rollout(u[None], ctx)[0])


def test_rollout_matches_gymnasium_step_for_step():
    gym = pytest.importorskip("gymnasium")
    model = CartpoleModel(CartpoleParams(horizon=120))
    rng = np.random.default_rng(0)
    u = model.random_inputs(4, np.zeros(4), rng)
    for b, ctx in enumerate(model.sample_contexts(4, rng)):
        x = model.rollout(u[b : b + 1], ctx)[0]
        env = gym.make("CartPole-v1")
        env.reset(seed=b)
        env.unwrapped.state = np.array(ctx, dtype=np.float64)
        for t in range(model.horizon):
            env.unwrapped.steps_beyond_terminated = None  # keep stepping past the failure angle
            env.step(int(u[b, t, 0] > 0))
            np.testing.assert_allclose(
                np.asarray(env.unwrapped.state, dtype=np.float64), x[t + 1], rtol=0, atol=1e-12
            )
        env.close()


def test_features_are_band_fractions():
    model = CartpoleModel(CartpoleParams(horizon=4, feature_scale=1.0))
    states = np.zeros((1, 5, 4))
    states[0, 1:, 2] = [0.0, np.pi / 12, 0.5, -0.1]  # upright, tilted, fallen, upright
    states[0, 1:, 0] = [-1.0, 0.0, 0.6, 0.2]  # left, centre, right, centre
    np.testing.assert_allclose(model.features(states, np.zeros(4)), [[0.5, 0.25, 0.25, 0.25]])
    assert model.linear_dynamics(np.zeros(4)) is None
    np.testing.assert_array_equal(model.hypotheses, np.eye(4))


def test_planner_is_competent_for_every_hypothesis():
    model = CartpoleModel()
    ctx = model.sample_contexts(1, np.random.default_rng(3))[0]
    for h, w in enumerate(model.hypotheses):
        u = model.plan(w, ctx)
        phi = model.features(model.rollout(u[None], ctx), ctx)[0] / model.params.feature_scale
        assert phi[h] > 0.85, (h, phi)
        assert set(np.unique(u)) <= {-1.0, 1.0}


def test_human_reacts_only_every_reaction_steps():
    task = make_cartpole(slip_prob=0.0, **SHORT)
    ctx = task.sample_contexts(1, np.random.default_rng(0))[0]
    xi = task.human.choice_set(ctx, np.random.default_rng(1))
    assert xi.shape == (20, 60, 1)
    for u in xi[:, :, 0]:
        switches = np.flatnonzero(u[1:] != u[:-1]) + 1
        # all switches share one phase of the 7-step reaction clock
        assert len({int(s) % 7 for s in switches}) <= 1


def test_human_is_limited_and_deterministic():
    task = make_cartpole(draws_per_hypothesis=10)
    m, h = task.model, task.human
    ctx = task.sample_contexts(1, np.random.default_rng(4))[0]
    xi = h.choice_set(ctx, np.random.default_rng(5))
    np.testing.assert_array_equal(xi, h.choice_set(ctx, np.random.default_rng(5)))
    upright_runs = m.features(m.rollout(xi[:10], ctx), ctx)[:, 0]
    r_plan = m.features(m.rollout(m.plan(task.true_weights, ctx)[None], ctx), ctx)[0, 0]
    assert np.all(upright_runs < r_plan)  # the 140 ms person never matches the planner


def test_intended_person_aims_at_the_true_reward():
    task = tasks.make("cartpole-intended-v0", **SHORT)
    idx = task.human.demonstration_indices(np.zeros(20), [0.0, 1.0, 10.0], 0.5)
    np.testing.assert_array_equal(idx, [2, 2, 2])  # draw 2 of hypothesis 0 (upright)


def test_feature_scale_rule():
    # the documented rule: best member of Xi_H beats the median one by about 5 nats (beta = 1)
    spread = choice_set_spread(make_cartpole(), n_contexts=8, seed=5)
    assert 3.0 < np.median(spread) < 7.0


def test_params_validated():
    with pytest.raises(ConfigError, match="unknown cartpole parameter 'horizn'"):
        make_cartpole(horizn=10)
    with pytest.raises(ConfigError, match="demonstrator"):
        make_cartpole(demonstrator="oracle")
    with pytest.raises(ConfigError, match="slip_prob"):
        make_cartpole(slip_prob=2.0)


def test_random_inputs_are_hold_patterns():
    model = CartpoleModel()
    u = model.random_inputs(50, np.zeros(4), np.random.default_rng(0))
    assert set(np.unique(u)) <= {-1.0, 1.0}
    n_switch = np.sum(u[:, 1:, 0] != u[:, :-1, 0], axis=1)
    assert n_switch.min() < 10 and n_switch.max() > 30  # broad: long holds and quick chatter


def test_discrete_slips_move_a_switch_by_at_most_two_steps():
    rng = np.random.default_rng(0)
    allowed = np.array([[-1.0], [1.0]])
    model = CartpoleModel(CartpoleParams(horizon=80))
    for u in model.random_inputs(30, np.zeros(4), rng):
        v = discrete_slips(u, 1, rng, allowed)
        assert set(np.unique(v)) <= {-1.0, 1.0}
        changed = np.flatnonzero(v[:, 0] != u[:, 0])
        if changed.size:
            assert changed.max() - changed.min() <= 1  # one contiguous run of <= 2 steps


class _NoHuman:
    """Fails the test if a generator touches anything beyond the TaskModel protocol."""

    def __init__(self, model):
        self._model = model

    def __getattr__(self, name):
        allowed = (
            "horizon input_dim state_dim context_dim feature_names hypotheses input_low "
            "input_high discrete_inputs rollout features linear_dynamics plan random_inputs "
            "decisions run_decisions"  # the optional closed-loop decisions of the robot
        ).split()
        if name not in allowed:
            raise AssertionError(f"generator touched {name!r}")
        return getattr(self._model, name)


def test_generators_on_cartpole_see_only_the_model():
    task = make_cartpole(horizon=100)
    demo = _demo(task)
    cf = generate_counterfactuals(demo, _NoHuman(task.model), rng=0)
    kinds = np.asarray(cf.meta["generator"])
    # sparse degenerates with two actions
    assert set(kinds) == {"noisy", "consistent", "response"}
    assert np.all(np.isin(cf.inputs, [-1.0, 1.0]))
    noisy = cf.inputs[kinds == "noisy"]
    assert np.all(np.any(noisy != demo.inputs[None], axis=(1, 2)))  # every slip changes it
    # consistent: the causal filter only ever switches later than the person (or not at all)
    u = demo.inputs[:, 0]
    first = int(np.flatnonzero(u != u[0])[0]) if np.any(u != u[0]) else len(u)
    for v in cf.inputs[kinds == "consistent"][:, :, 0]:
        assert np.all(v[:first] == u[0])
        assert np.any(v != u)  # a slower person, never the demo itself
    frac = np.asarray(cf.meta["param"])[kinds == "consistent"]
    achieved = np.asarray(cf.meta["achieved"])[kinds == "consistent"]
    assert np.all(achieved >= frac - 1e-12)  # at least the requested change removed
    np.testing.assert_allclose(cf.states, task.model.rollout(cf.inputs, demo.context))


def test_gym_env_passes_the_checker():
    pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    model = CartpoleModel(CartpoleParams(horizon=30))
    env = make_gym_env(model, model.hypotheses[0])
    check_env(env, skip_render_check=True)
    env.reset(seed=0)
    ret, truncated, t = 0.0, False, 0
    us = []
    while not truncated:
        a = t % 2
        us.append(1.0 if a else -1.0)
        _, r, terminated, truncated, _ = env.step(a)
        assert not terminated
        ret += r
        t += 1
    assert t == 30
    env.reset(seed=0)  # the same initial state again: the return is weights . Phi
    start = env.unwrapped._state.copy()
    x = model.rollout(np.array(us)[None, :, None], start)
    np.testing.assert_allclose(ret, model.features(x, start)[0, 0], rtol=1e-12)


def test_run_repetition_on_cartpole_is_deterministic():
    from choiceset.learners import run_repetition

    kw = dict(
        task_params={"horizon": 60, "draws_per_hypothesis": 5},
        rationalities=[0.0, 1.0],
        n_demos=2,
        seed=3,
    )
    a = run_repetition("cartpole-intended-v0", **kw)
    b = run_repetition("cartpole-intended-v0", **kw)
    assert a.rows == b.rows  # bit-identical
    beliefs = {(r["method"], r["rationality"]): r["belief_true"] for r in a.rows}
    assert set(m for m, _ in beliefs) == {"ours", "noise", "birl", "ideal"}
    for m in ("ours", "noise", "birl", "ideal"):
        assert beliefs[(m, 0.0)] == pytest.approx(0.25)  # beta = 0: the uniform prior
        assert 0.0 <= beliefs[(m, 1.0)] <= 1.0


def test_gym_env_without_gymnasium_names_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "gymnasium", None)  # import gymnasium -> ImportError
    with pytest.raises(tasks.MissingExtraError, match=r"pip install 'choiceset\[gym\]'"):
        make_gym_env(make_cartpole(horizon=10), np.eye(4)[0])
    # the task itself is pure NumPy
    assert make_cartpole(horizon=10).model.rollout(np.ones((1, 10, 1)), np.zeros(4)).shape == (
        1,
        11,
        4,
    )


def test_the_lean_rollout_and_its_memo_give_step_for_step_numbers():
    """rollout (contiguous rows, buffers made once, a memo of the rows stepped) and
    run_controllers equal :func:`step` applied row by row, batch by batch."""
    from choiceset.tasks.cartpole import step

    def by_step(s0, u):
        out = np.empty((u.shape[0], u.shape[1] + 1, 4))
        out[:, 0] = s0
        for t in range(u.shape[1]):
            out[:, t + 1] = step(out[:, t], np.clip(u[:, t, 0], -1.0, 1.0))
        return out

    rng = np.random.default_rng(8)
    m = make_cartpole(horizon=80).model
    for _ in range(3):
        ctx = rng.uniform(-0.3, 0.3, 4)
        u = rng.uniform(-1.5, 1.5, (5, 80, 1))
        u[1] = np.sign(u[1])
        u[3] = u[1]  # a repeated row in the batch
        want = by_step(ctx, u)
        got = m.rollout(u, ctx)
        np.testing.assert_array_equal(got, want)
        got[:] = 0.0  # the caller's copy: the remembered rows are untouched
        again = m.rollout(u[[4, 1, 0]], ctx)  # recalled, in another batch
        np.testing.assert_array_equal(again, want[[4, 1, 0]])
        other = ctx + 1e-3  # another context: stepped anew
        np.testing.assert_array_equal(m.rollout(u[[4]], other), by_step(other, u[[4]]))
        c = m.controllers[rng.integers(0, len(m.controllers), size=6)]
        ph, sl = rng.integers(0, 7, size=6), rng.random((6, 80)) < 0.2
        acts = m.run_controllers(c, ctx, 7, ph, sl)
        state = np.broadcast_to(ctx, (6, 4)).copy()  # decide + step, as they read
        act = np.zeros(6)
        for t in range(80):
            new = m.decide(c, state)
            act = np.where(((t + ph) % 7 == 0) | (t == 0), np.where(sl[:, t], -new, new), act)
            np.testing.assert_array_equal(acts[:, t, 0], act)
            state = step(state, act)
