"""Swarm: determinism, simulation time, the interface, PyBullet (twin agreement, the client),
the Gymnasium env and the draw hook."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("pybullet")

from choiceset import tasks
from choiceset._errors import ConfigError
from choiceset.tasks import _swarm_physics as phys
from choiceset.tasks.swarm import (
    SWARM_COMMANDS,
    SWARM_INPUTS,
    SwarmModel,
    SwarmParams,
    held_from_indices,
)


@pytest.fixture(scope="module")
def task():
    return tasks.make("swarm-v0", horizon=12)


def test_same_seed_same_trajectory(task):
    ctx = task.sample_contexts(2, np.random.default_rng(0))
    np.testing.assert_array_equal(ctx, task.sample_contexts(2, np.random.default_rng(0)))
    a = task.human.choice_set(ctx[0], np.random.default_rng(1))
    b = task.human.choice_set(ctx[0], np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    xa, xb = task.model.rollout(a, ctx[0]), task.model.rollout(b, ctx[0])
    np.testing.assert_array_equal(xa, xb)
    other = task.human.choice_set(ctx[0], np.random.default_rng(2))
    assert not np.array_equal(a, other)  # the seed matters (slips, the re-selection phase)
    # a fresh task (a fresh process would be the same: nothing is cached across calls)
    fresh = tasks.make("swarm-v0", horizon=12)
    np.testing.assert_array_equal(a, fresh.human.choice_set(ctx[0], np.random.default_rng(1)))


def test_simulation_time_not_wall_clock(task, monkeypatch):
    ctx = task.sample_contexts(1, np.random.default_rng(3))[0]
    u = task.model.random_inputs(4, ctx, np.random.default_rng(4))
    ref = task.model.rollout(u, ctx)
    jumps = iter(np.cumsum(np.random.default_rng(5).exponential(7.0, 100_000)))
    for name in ("time", "perf_counter", "monotonic"):
        monkeypatch.setattr(time, name, lambda: float(next(jumps)))
    np.testing.assert_array_equal(task.model.rollout(u, ctx), ref)
    monkeypatch.undo()
    # fixed step: a car released from rest at full speed covers v (t - tau (1 - e^{-t/tau}))
    model = SwarmModel(SwarmParams(horizon=8, n_obstacles=0, twin_substeps=50))
    robot = model.robot
    cmd = np.tile([1.0, 0.0], (1, 8, 3))
    x = robot.rollout(cmd, np.zeros(0))[0]
    t = np.arange(9) * model.params.dt
    c = phys.TWIN
    expect = -4.0 + c.v_max * (t - c.tau * (1 - np.exp(-t / c.tau)))
    np.testing.assert_allclose(x[:, 1], expect, atol=5e-3)


def test_interface_one_car_at_a_time():
    K = SWARM_COMMANDS.shape[0]
    # car 1 full speed left, then car 2 stops; car 0 keeps the initial command throughout
    idx = np.array([[1 * K + 10, 1 * K + 10, 2 * K + 2, 2 * K + 2]])
    held = held_from_indices(idx)
    np.testing.assert_array_equal(held[0, :, 0], np.tile([0.5, 0.0], (4, 1)))
    np.testing.assert_array_equal(held[0, :, 1], np.tile(SWARM_COMMANDS[10], (4, 1)))
    np.testing.assert_array_equal(held[0, :2, 2], np.tile([0.5, 0.0], (2, 1)))
    np.testing.assert_array_equal(held[0, 2:, 2], np.tile(SWARM_COMMANDS[2], (2, 1)))
    m = SwarmModel(SwarmParams(horizon=4))
    np.testing.assert_array_equal(m.held_commands(SWARM_INPUTS[idx]), held)
    # a continuous input is snapped to the nearest of the 45
    noisy = SWARM_INPUTS[idx] + np.random.default_rng(0).normal(0, 0.05, (1, 4, 5))
    np.testing.assert_array_equal(m.snap(noisy), idx)


def test_generic_generators_respect_the_interface(task):
    """Sparse lowers a hold segment of the chosen car to 'stop' (never another car); the
    consistent filter only ever selects a car the person selected at that step or before."""
    from choiceset.generators import generate_counterfactuals

    ctx = task.sample_contexts(1, np.random.default_rng(7))[0]
    u = task.human.choice_set(ctx, np.random.default_rng(8))[0]
    demo = tasks.Demonstration(ctx, u, task.model.rollout(u[None], ctx)[0])
    cf = generate_counterfactuals(demo, task.model, rng=0)
    kinds = np.asarray(cf.meta["generator"])
    car_demo = np.argmax(u[:, :3], axis=1)
    for v in cf.inputs[kinds == "sparse"]:
        np.testing.assert_array_equal(np.argmax(v[:, :3], axis=1), car_demo)
        changed = np.any(v != u, axis=1)
        assert changed.any()
        np.testing.assert_array_equal(v[changed, 3:], np.zeros((int(changed.sum()), 2)))
    for v in cf.inputs[kinds == "consistent"]:
        car = np.argmax(v[:, :3], axis=1)
        for t in range(u.shape[0]):
            assert car[t] in set(car_demo[: t + 1].tolist())
    assert {"noisy", "sparse", "consistent"} <= set(kinds.tolist())


def test_bullet_deterministic_and_close_to_the_twin():
    model = SwarmModel(SwarmParams(horizon=8, n_obstacles=0))
    world = model.world(np.zeros(0))
    cmd = model.robot.random_inputs(2, np.zeros(0), np.random.default_rng(0)).reshape(2, 8, 3, 2)
    a = phys.bullet_rollout(cmd, world)
    np.testing.assert_array_equal(a, phys.bullet_rollout(cmd, world))
    twin = phys.twin_rollout(cmd, world)
    err = np.linalg.norm(a[..., 0:2] - twin[..., 0:2], axis=-1)  # (2, 9, 3) metres
    assert err.mean() < 0.1, err.mean()  # 2 s of driving; measured ~0.03 m (docs/tasks.md)
    # physics="bullet" makes PyBullet the task's dynamics
    bullet = tasks.make("swarm-v0", horizon=8, n_obstacles=0, physics="bullet")
    u = SWARM_INPUTS[np.zeros((1, 8), dtype=np.int64) + 14]
    x = bullet.model.rollout(u, np.zeros(0))
    held = bullet.model.held_commands(u)
    np.testing.assert_array_equal(x, phys.bullet_rollout(held, world).reshape(1, 9, -1))


def test_physics_client_is_closed():
    model = SwarmModel(SwarmParams(horizon=2, n_obstacles=0))
    cmd = np.zeros((1, 2, 3, 2))
    phys.bullet_rollout(cmd, model.world(np.zeros(0)))
    assert phys.client_open()
    cid = phys.client()
    phys.bullet_rollout(cmd, model.world(np.zeros(0)))
    assert phys.client() == cid  # one client per process, reused
    assert phys.close_client() and not phys.client_open()
    assert not phys.close_client()
    code = (
        "import atexit, numpy as np\n"
        "from choiceset.tasks import _swarm_physics as phys\n"
        "from choiceset.tasks.swarm import SwarmModel, SwarmParams\n"
        "m = SwarmModel(SwarmParams(horizon=2, n_obstacles=0))\n"
        "phys.bullet_rollout(np.zeros((1, 2, 3, 2)), m.world(np.zeros(0)))\n"
        "assert phys.client_open()\n"
        "atexit._run_exitfuncs()\n"
        "print(phys.client_open())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False"


def test_gymnasium_env_passes_check_env(task):
    pytest.importorskip("gymnasium")
    from gymnasium.utils.env_checker import check_env

    from choiceset.tasks.swarm import make_gym_env

    env = make_gym_env(task)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    ctx = info["context"]
    obs2, info2 = env.reset(seed=3)
    np.testing.assert_array_equal(obs, obs2)
    np.testing.assert_array_equal(ctx, info2["context"])
    acts = np.random.default_rng(0).integers(0, 45, task.model.horizon)
    total = 0.0
    for t, a in enumerate(acts):
        obs, r, term, trunc, _ = env.step(int(a))
        total += r
        assert not term and trunc == (t == task.model.horizon - 1)
    x = task.model.rollout(SWARM_INPUTS[acts][None], ctx)
    np.testing.assert_array_equal(obs, x[0, -1])
    assert total == pytest.approx(float(task.model.features(x, ctx)[0] @ task.true_weights))


def test_params_are_checked():
    with pytest.raises(ConfigError, match="unknown swarm parameter"):
        tasks.make("swarm-v0", lava=1)
    with pytest.raises(ConfigError, match="physics"):
        tasks.make("swarm-v0", physics="gpu")
    with pytest.raises(ConfigError, match="whole number"):
        tasks.make("swarm-v0", dt=0.013)


def test_draw_hook_and_report_section(task, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from choiceset.experiments.kinds.simulation import compared_section, compared_trajectories

    model, ctx, trajs = compared_trajectories(
        "swarm-v0", task_params={"horizon": 12}, n_demos=2, rationality=1.0
    )
    assert {"demo", "noisy", "sparse", "consistent", "birl", "optimum"} <= set(trajs)
    assert all(v.ndim == 3 and v.shape[1:] == (13, 18) for v in trajs.values())
    fig, ax = plt.subplots()
    model.draw(ax, ctx, trajs)
    n_lines = sum(3 * v.shape[0] for v in trajs.values())
    assert len(ax.lines) == n_lines + 1  # every car's path, plus the start markers
    assert len(ax.patches) == model.params.n_obstacles + 1  # the cubes and the goal
    plt.close(fig)
    table = pd.DataFrame(
        [{"task": "swarm-v0", "task_params": json.dumps({"horizon": 12}), "generators": "{}"}]
    )
    manifest = {
        "config": {
            "experiment": {"seed": 0, "kind": "repetition"},
            "learners": ["ours", "birl"],
            "rationalities": [0.0, 1.0],
            "n_demos": 2,
        }
    }
    html = compared_section(table, manifest, tmp_path)
    assert "What the learners compared" in html
    assert (tmp_path / "figures").exists()
    assert sorted(p.suffix for p in (tmp_path / "figures").iterdir()) == [".png", ".svg"]


def test_closed_loop_decisions_keep_the_persons_car_and_replay_a_slip_free_person():
    """With slip = 0 a demonstration is the robot's command search for its car schedule, so
    ``run_decisions`` on every step, given that schedule, flies it again; ``decisions`` at the
    demonstration's states agree with it everywhere and keep its car."""
    t = tasks.make("swarm-intended-v0", horizon=12, slip=0.0, truth=1)
    m = t.model
    ctx = t.sample_contexts(1, np.random.default_rng(3))[0]
    u = np.asarray(t.human.demonstrate(ctx, 1.0, np.random.default_rng(4)))
    x = m.rollout(u[None], ctx)[0]
    T = m.horizon
    W = m.hypotheses
    got = m.run_decisions(W[1:2], ctx, np.ones(T, bool), np.full((T, 5), np.nan), u)
    np.testing.assert_array_equal(got[0], u)
    d = m.decisions(W, ctx, x[:T], np.arange(T), u)
    np.testing.assert_array_equal(d[1], u)
    np.testing.assert_array_equal(
        np.argmax(d[..., :3], axis=2), np.tile(np.argmax(u[:, :3], 1), (3, 1))
    )
    plan = m.plan(W[0], ctx)
    px = m.rollout(plan[None], ctx)[0]
    np.testing.assert_array_equal(m.decisions(W[:1], ctx, px[:T], np.arange(T))[0], plan)
