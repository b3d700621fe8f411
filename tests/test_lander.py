"""Lander (LunarLander-v3 through Box2D): replay, features, the limited pilot, generators."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("Box2D")

import gymnasium as gym

from choiceset import ConfigError, ShapeError
from choiceset.generators import generate_counterfactuals, hold_segments
from choiceset.tasks import Demonstration, Rollouts, make
from choiceset.tasks.lander import LANDER_ACTIONS, controller_action, make_gym_env


@pytest.fixture(scope="module")
def task():
    return make("lander-v0", draws_per_hypothesis=2)


def test_rollout_replays_the_real_simulator_bit_for_bit(task):
    m = task.model
    ctx = np.array([12345.0])
    u = m.random_inputs(3, ctx, 0)
    X = m.rollout(u, ctx)
    np.testing.assert_array_equal(X, m.rollout(u, ctx))  # replay from reset is exact
    env = gym.make("LunarLander-v3").unwrapped  # a fresh simulator (with its particles)
    obs, _ = env.reset(seed=12345)
    np.testing.assert_array_equal(np.asarray(obs, float), X[0, 0, :8])
    for t, a in enumerate(m.actions(u[0])):
        obs, _, term, trunc, _ = env.step(int(a))
        np.testing.assert_array_equal(np.asarray(obs, float), X[0, t + 1, :8])
        if term or trunc:
            break
    # absorbing after the episode ended
    end = np.flatnonzero(X[0, :, 8] + X[0, :, 9])
    if end.size:
        assert np.all(X[0, end[0] :] == X[0, end[0]])


def test_features_are_defined_on_the_trajectory(task):
    m = task.model
    ctx = np.array([7.0])
    u, x = m.run_policy(ctx, lambda t, s: controller_action(s, "pad"))
    f = m.features(x[None], ctx)[0] / m.params.feature_scale
    final = x[-1]
    assert f[0] == pytest.approx(-abs(final[0]) / 0.2)
    assert f[1] == 1.0 and f[2] == 0.0  # the unlimited pad controller lands
    fired = m.actions(u)
    used = np.sum(fired == 2) + 0.1 * np.sum(np.isin(fired, [1, 3]))
    assert f[4] == pytest.approx(-used / m.horizon)
    _, crash = m.run_policy(ctx, lambda t, s: 0)  # engines off: a crash
    fc = m.features(crash[None], ctx)[0] / m.params.feature_scale
    assert fc[1] == 0.0 and fc[2] == 1.0 and fc[3] < f[3]  # hits harder than the landing


def test_the_pilot_is_reaction_limited_and_deterministic(task):
    h = task.human
    ctx = np.array([99.0])
    a = h.choice_set(ctx, np.random.default_rng(5))
    np.testing.assert_array_equal(a, h.choice_set(ctx, np.random.default_rng(5)))
    acts = task.model.actions(a)
    x = task.model.rollout(a, ctx)
    d = task.model.params.t_delay
    for row, xs in zip(acts, x, strict=True):  # changes only at decision steps of one phase
        ended = np.flatnonzero(xs[1:, 8] + xs[1:, 9])
        stop = int(ended[0]) if ended.size else len(row)
        changes = np.flatnonzero(row[1:stop] != row[: stop - 1]) + 1
        if changes.size:
            assert len({int(c) % d for c in changes}) == 1
    # the paper's demonstrator flies the true hypothesis' controller at every beta
    hi = make("lander-intended-v0", horizon=200, draws_per_hypothesis=2).human
    idx = hi.demonstration_indices(np.arange(6.0), [0.0, 1.0, 50.0], 0.7)
    assert np.all(idx == 1)  # draw 1 of hypothesis 0 (pad)


def test_bad_inputs_and_params(task):
    with pytest.raises(ShapeError, match="seed"):
        task.model.rollout(np.zeros((1, 300, 2)), np.array([0.5]))
    with pytest.raises(ShapeError, match="inputs"):
        task.model.rollout(np.zeros((1, 10, 2)), np.array([1.0]))
    with pytest.raises(ConfigError, match="t_delay"):
        make("lander-v0", t_delay=0)
    with pytest.raises(ConfigError, match="unknown lander parameter"):
        make("lander-v0", wind=3)


def test_gym_env_passes_the_checker():
    from gymnasium.utils.env_checker import check_env

    env = make_gym_env(make("lander-v0", horizon=60))
    check_env(env, skip_render_check=True)
    env.reset(seed=3)
    total, done = 0.0, False
    while not done:
        _obs, r, term, trunc, _ = env.step(0)
        total += r
        done = term or trunc
    assert total != 0.0  # the episode's reward comes at its end


def test_sparse_switches_off_whole_segments_better_than_random(task):
    m, h = task.model, task.human
    rng = np.random.default_rng(11)
    ctx = m.sample_contexts(1, rng)[0]
    u = h.demonstrate(ctx, 1.0, rng)
    demo = Demonstration(ctx, u, m.rollout(u[None], ctx)[0])
    sp = generate_counterfactuals(demo, m, 0, kinds=("sparse",))
    keep = np.asarray(sp.meta["generator"]) == "sparse"  # the response rows come after
    sp = Rollouts(
        sp.context,
        sp.inputs[keep],
        sp.states[keep],
        sp.features[keep],
        {k: [v for v, s in zip(col, keep, strict=True) if s] for k, col in sp.meta.items()},
    )
    effort = np.sum(np.abs(u))
    for i, f in enumerate(sp.meta["param"]):
        v = sp.inputs[i]
        assert np.all(np.isin(m.actions(v), [0, 1, 2, 3]))
        assert np.all(np.abs(v) <= np.abs(u) + 1e-12)  # dominated: never more input
        assert np.sum(np.abs(v)) == pytest.approx((1 - f) * effort, abs=1.0 + 1e-9)
    # against random choices of the same amount of switched-off effort
    segs = [(a, b) for a, b in hold_segments(u) if np.any(u[a] != 0)]
    dist = np.sum((sp.states - demo.states[None]) ** 2, axis=(1, 2))
    worse = 0
    for _ in range(8):
        v = u.copy()
        need = 0.5 * effort
        for j in rng.permutation(len(segs)):
            a, b = segs[j]
            if need <= 0:
                break
            k = min(b - a, int(np.ceil(need / np.sum(np.abs(u[a])))))
            v[b - k : b] = 0.0
            need -= k * np.sum(np.abs(u[a]))
        x = m.rollout(v[None], ctx)[0]
        worse += np.sum((x - demo.states) ** 2) >= dist[1] - 1e-9
    assert worse >= 5  # the ranked greedy is at least as close as most random choices
    assert set(LANDER_ACTIONS.sum(axis=1)) <= {0.0, 1.0, -1.0}


def test_a_cell_gives_the_recorded_rows():
    """The rows of two small Lander cells equal the ones recorded before the replay was made
    faster (tests/golden/lander_cells.json: gymnasium's own step, no memo of replays), with
    the generator sets of that recording (no discrete response rows: those came in 0.4)."""
    import json
    from pathlib import Path

    from choiceset import learners

    golden = json.loads((Path(__file__).parent / "golden" / "lander_cells.json").read_text())
    for task_id, want in sorted(golden.items()):
        res = learners.run_repetition(
            task_id,
            task_params={"draws_per_hypothesis": 2},
            learners=["ours", "noise", "birl", "ideal", "ours-robust"],
            rationalities=[0.0, 0.5, 1.0],
            n_demos=2,
            repetition=1,
            seed=3,
            learner_config={"generators": {"response": {"discrete": False}}},
        )
        got = json.loads(json.dumps(res.rows))  # the same encoding as the recording
        assert got == want, task_id


def _replay_with_gym_step(seed, acts, horizon):
    """The replay as Gymnasium steps it (``env.step``, its own particles, its checks)."""
    env = gym.make("LunarLander-v3").unwrapped
    obs, _ = env.reset(seed=seed)
    x = np.concatenate([np.asarray(obs, float), [0.0, 0.0, 0.0]])
    out, done = [x], False
    for t in range(horizon):
        if not done:
            a = int(acts[t])
            obs, _, term, trunc, _ = env.step(a)
            o = np.asarray(obs, float)
            crashed = bool(env.game_over or abs(o[0]) >= 1.0)
            rested = not env.lander.awake
            done = bool(term or trunc or crashed or rested)
            fuel = x[10] + (1.0 if a == 2 else 0.1 if a in (1, 3) else 0.0)
            x = np.concatenate([o, [float(crashed), float(rested and not crashed), fuel]])
        out.append(x)
    return np.stack(out)


def test_the_lean_replay_and_its_memo_equal_gymnasiums_step_bit_for_bit():
    m = make("lander-v0", horizon=120).model
    rng = np.random.default_rng(4)
    for seed in (0, 77, 2**31 - 5):
        ctx = np.array([float(seed)])
        u = m.random_inputs(4, ctx, rng)
        _, pad = m.run_policy(ctx, lambda t, s: controller_action(s, "pad"))
        X = m.rollout(u, ctx)
        for b in range(4):
            np.testing.assert_array_equal(X[b], _replay_with_gym_step(seed, m.actions(u[b]), 120))
        # a row that differs from a replayed one only after its episode ended is recalled
        ended = np.flatnonzero(X[:, -1, 8] + X[:, -1, 9])
        for b in ended:
            stop = int(np.flatnonzero(X[b, :, 8] + X[b, :, 9])[0])
            v = u[b].copy()
            v[stop:] = LANDER_ACTIONS[2]
            fresh = make("lander-v0", horizon=120).model.rollout(v[None], ctx)[0]
            np.testing.assert_array_equal(m.rollout(v[None], ctx)[0], fresh)
            np.testing.assert_array_equal(fresh, X[b])
        # run_policy's replays are remembered: the same numbers as a fresh replay
        u_pad = m.run_policy(ctx, lambda t, s: controller_action(s, "pad"))[0]
        np.testing.assert_array_equal(m.rollout(u_pad[None], ctx)[0], pad)
        fresh = make("lander-v0", horizon=120).model.rollout(u_pad[None], ctx)[0]
        np.testing.assert_array_equal(fresh, pad)


def test_the_lean_reset_builds_gymnasiums_world_bit_for_bit():
    """The model's reset (its own definitions, not pybox2d's keyword path) leaves the world
    ``env.reset`` leaves: the same bodies, fixtures and joints, and the same flights after."""
    from choiceset.tasks.lander import _reset_world, _Scene

    def world(env):
        rows = []
        for b in [env.moon, env.lander, *env.legs]:
            rows.append((b.type, *b.position, b.angle, *b.linearVelocity, b.angularVelocity))
            rows.append((b.mass, b.inertia, b.awake))
            for f in b.fixtures:
                fd = f.filterData
                rows.append((f.friction, f.density, f.restitution, fd.categoryBits, fd.maskBits))
                rows.append(tuple(np.ravel(getattr(f.shape, "vertices", ()))))
        for j in env.world.joints:
            rows.append((j.angle, j.lowerLimit, j.upperLimit, j.motorSpeed, *j.anchorA, *j.anchorB))
        return rows, env.helipad_y, env.np_random.random(3).tolist()

    task = make("lander-v0", horizon=150, draws_per_hypothesis=1)
    m = task.model
    scene = _Scene()
    rng = np.random.default_rng(11)
    for seed in rng.integers(0, 2**31, size=6):
        seed = int(seed)
        gym_env = gym.make("LunarLander-v3").unwrapped
        gym_env.reset(seed=seed)
        ours = gym.make("LunarLander-v3").unwrapped
        _reset_world(ours, scene, seed)
        ours.step(0)  # the reset's closing step, as LunarLander.reset takes it
        assert world(ours) == world(gym_env)
        ctx = np.array([float(seed)])
        u = task.human.trajectories(ctx, np.arange(3), rng)  # all engines, ground contact
        X = m.rollout(u, ctx)
        for b in range(3):
            np.testing.assert_array_equal(X[b], _replay_with_gym_step(seed, m.actions(u[b]), 150))
