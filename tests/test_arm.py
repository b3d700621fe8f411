"""The Franka Panda arm tasks: kinematics against PyBullet, joint limits, the interface versus
the robot's capability, simulated participants and the teleoperation command."""

from __future__ import annotations

import json

import numpy as np
import pytest

import choiceset
import choiceset.tasks as tasks
from choiceset import ConfigError, ShapeError

pybullet = pytest.importorskip("pybullet", reason="the arm tasks need the bullet extra")

from choiceset.tasks.arm import _panda  # noqa: E402
from choiceset.tasks.arm._model import participant_traits  # noqa: E402

IDS = ("arm-constraint-v0", "arm-precision-v0", "arm-coupling-v0")


@pytest.fixture(scope="module")
def bullet():
    import pybullet_data

    cid = pybullet.connect(pybullet.DIRECT)
    arm = pybullet.loadURDF(
        pybullet_data.getDataPath() + "/franka_panda/panda.urdf",
        useFixedBase=True,
        physicsClientId=cid,
    )
    yield cid, arm
    pybullet.disconnect(physicsClientId=cid)


@pytest.fixture(scope="module")
def made():
    return {tid: tasks.make(tid) for tid in IDS}


def _random_configurations(n: int, seed: int) -> np.ndarray:
    ch = _panda.panda()
    q = np.random.default_rng(seed).uniform(ch.lower, ch.upper, size=(n, 7))
    q[0] = _panda.HOME
    return q


def test_forward_kinematics_and_jacobian_match_pybullet(bullet):
    cid, arm = bullet
    ch = _panda.panda()
    q = _random_configurations(25, 0)
    pos, rot, jac = ch.jacobian(q)
    tool = 11  # panda_grasptarget
    assert pybullet.getJointInfo(arm, tool, physicsClientId=cid)[12] == b"panda_grasptarget"
    for k, qk in enumerate(q):
        for i in range(7):
            pybullet.resetJointState(arm, i, qk[i], physicsClientId=cid)
        state = pybullet.getLinkState(arm, tool, computeForwardKinematics=True, physicsClientId=cid)
        np.testing.assert_allclose(pos[k], state[4], atol=1e-6, rtol=0)
        r = np.array(pybullet.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        np.testing.assert_allclose(rot[k], r, atol=1e-6, rtol=0)
        # calculateJacobian needs every movable joint: the seven arm joints and both fingers
        lin, ang = pybullet.calculateJacobian(
            arm, tool, [0.0, 0.0, 0.0], [*qk, 0.0, 0.0], [0.0] * 9, [0.0] * 9, physicsClientId=cid
        )
        full = np.vstack([np.asarray(lin), np.asarray(ang)])
        assert full.shape == (6, 9)
        np.testing.assert_allclose(jac[k], full[:, :7], atol=1e-6, rtol=0)
        np.testing.assert_allclose(full[:, 7:], 0.0, atol=1e-12)  # fingers do not move it


def test_jacobian_is_the_derivative_of_forward_kinematics():
    ch = _panda.panda()
    q = _random_configurations(4, 1)
    _, _, jac = ch.jacobian(q)
    h = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        num = (ch.forward(q + dq)[0] - ch.forward(q - dq)[0]) / (2 * h)
        np.testing.assert_allclose(jac[:, :3, i], num, atol=1e-8)


def test_damped_pseudo_inverse_is_the_regularised_least_squares_step():
    ch = _panda.panda()
    q = _random_configurations(3, 2)
    _, _, jac = ch.jacobian(q)
    twist = np.random.default_rng(0).standard_normal((3, 6))
    for lam in (0.05, 0.01):
        qd = _panda.damped_pinv_step(jac, twist, lam)
        # argmin |J qd - v|^2 + lam^2 |qd|^2 = (J^T J + lam^2 I)^-1 J^T v
        jt = jac.transpose(0, 2, 1)
        ref = np.linalg.solve(jt @ jac + lam**2 * np.eye(7), (jt @ twist[..., None]))[..., 0]
        np.testing.assert_allclose(qd, ref, atol=1e-8)
    achieved = np.einsum("bij,bj->bi", jac, _panda.damped_pinv_step(jac, twist, 1e-6))
    np.testing.assert_allclose(achieved, twist, atol=1e-6)  # undamped: the twist exactly


@pytest.mark.parametrize("task_id", IDS)
def test_joint_limits_hold_under_extreme_inputs(task_id):
    task = tasks.make(task_id, horizon=40)
    ch = _panda.panda()
    for model in (task.model, task.model.robot):
        t_len, m = model.horizon, model.input_dim
        signs = np.sign(np.random.default_rng(0).standard_normal((16, 1, m)))
        u = np.broadcast_to(signs * model.input_high, (16, t_len, m))
        ctx = task.sample_contexts(1, np.random.default_rng(1))[0]
        x = model.rollout(u, ctx)
        assert np.all(x[..., :7] >= ch.lower - 1e-12) and np.all(x[..., :7] <= ch.upper + 1e-12)
        step = np.abs(np.diff(x[..., :7], axis=1)) / model.params.dt
        assert np.all(step <= ch.velocity + 1e-9)  # joint speed limits


@pytest.mark.parametrize("task_id", IDS)
def test_shared_prefixes_give_the_states_of_rows_integrated_alone(made, task_id):
    """The engine integrates each distinct input prefix once; every row's states are bit for
    bit those of rolling it out on its own (central-difference rows, duplicates, rows that
    differ only in their last input, and rows that share nothing)."""
    task = made[task_id]
    rng = np.random.default_rng(3)
    for model in (task.model, task.model.robot):
        t_len, m = model.horizon, model.input_dim
        ctx = task.sample_contexts(1, rng)[0]
        base = rng.uniform(-1, 1, (t_len, m)) * model.input_high
        rows = [base, base.copy()]  # a duplicate
        for t in (0, 1, t_len // 2, t_len - 1):  # one-input perturbations, either sign
            for sign in (1.0, -1.0):
                r = base.copy()
                r[t, t % m] += sign * 1e-4
                rows.append(r)
        late = base.copy()
        late[t_len - 1] = 0.0
        rows.append(late)
        rows.extend(rng.uniform(-1, 1, (3, t_len, m)) * model.input_high)
        u = np.stack(rows)[rng.permutation(len(rows))]
        together = model.rollout(u, ctx)
        alone = np.concatenate([model.rollout(r[None], ctx) for r in u])
        assert np.array_equal(together, alone)


@pytest.mark.parametrize("task_id", IDS)
def test_state_is_consistent_with_the_kinematics(made, task_id):
    task = made[task_id]
    model = task.model
    ctx = task.sample_contexts(1, np.random.default_rng(0))[0]
    x = model.rollout(model.random_inputs(3, ctx, np.random.default_rng(1)), ctx)
    pos, rot, _, _ = _panda.panda().forward(x.reshape(-1, 13)[:, :7])
    np.testing.assert_allclose(x.reshape(-1, 13)[:, 7:10], pos, atol=1e-12)
    np.testing.assert_allclose(x.reshape(-1, 13)[:, 10:13], rot[:, :, 2], atol=1e-12)
    np.testing.assert_allclose(x[:, 0, 7:10], np.tile(model.scene.start, (3, 1)), atol=1e-9)


@pytest.mark.parametrize("task_id", IDS)
def test_robot_embeds_the_interface(made, task_id):
    """The robot's capability reproduces every joystick motion (it is a superset)."""
    task = made[task_id]
    model, robot = task.model, task.model.robot
    assert robot is tasks.robot_model(model) and robot.input_dim >= model.input_dim
    ctx = task.sample_contexts(1, np.random.default_rng(3))[0]
    u = model.random_inputs(6, ctx, np.random.default_rng(4))
    x_iface = model.rollout(u, ctx)
    x_robot = robot.rollout(model.embed(u, ctx), ctx)
    np.testing.assert_allclose(x_robot, x_iface, atol=1e-9)


@pytest.mark.parametrize("task_id", IDS)
def test_robot_does_better_than_the_joystick_for_the_true_reward(made, task_id):
    """The limitation costs reward: the robot's plan beats the interface's (and the interface's
    plan a typical run of the person's)."""
    task = made[task_id]
    model, robot, w = task.model, task.model.robot, task.true_weights
    ctx = task.sample_contexts(1, np.random.default_rng(5))[0]

    def reward(mdl, u):
        return float(mdl.features(mdl.rollout(u[None], ctx), ctx)[0] @ w)

    r_robot, r_iface = reward(robot, robot.plan(w, ctx)), reward(model, model.plan(w, ctx))
    xi_h = task.human.choice_set(ctx, np.random.default_rng(6))
    r_person = model.features(model.rollout(xi_h, ctx), ctx) @ w
    assert r_robot >= r_iface - 1e-9 and r_iface >= np.median(r_person)
    if task_id != "arm-precision-v0":  # there the interface's planner knows the noise
        assert r_robot > r_iface + 0.5  # the capability is worth more than half a nat


def test_limitations_show_in_the_features(made):
    """Position-only: orientation is held; coupling: crossing tilts the cup; precision: the
    injected noise moves the tool."""
    rng = np.random.default_rng(7)
    c = made["arm-constraint-v0"]
    ctx = c.sample_contexts(1, rng)[0]
    x = c.model.rollout(c.model.random_inputs(4, ctx, rng), ctx)
    np.testing.assert_allclose(
        x[..., 10:13], np.broadcast_to([0, 0, -1.0], x[..., 10:13].shape), atol=0.02
    )
    np.testing.assert_allclose(x[..., 9], c.model.scene.start[2], atol=0.01)  # height held
    k = made["arm-coupling-v0"]
    ctx = k.sample_contexts(1, rng)[0]
    u = np.zeros((1, k.model.horizon, 2))
    u[..., 0] = 1.0
    x = k.model.rollout(u, ctx)
    tilt = np.degrees(np.arccos(np.clip(-x[0, -1, 12], -1, 1)))
    moved = x[0, -1, 8] - x[0, 0, 8]
    assert moved > 0.4 and abs(tilt - np.degrees(1.2 * moved)) < 3.0
    p = made["arm-precision-v0"]
    ctx = p.sample_contexts(1, rng)[0]
    still = np.zeros((1, p.model.horizon, 2))
    noisy = p.model.rollout(still, ctx)[0, :, 7:9]
    clean = p.model.rollout(still, p.model.scene.noise_free(ctx))[0, :, 7:9]
    assert np.max(np.abs(noisy - clean)) > 0.005 and np.allclose(clean, clean[0], atol=5e-3)
    np.testing.assert_allclose(p.model.rollout(still, ctx)[0, -1, 9], 0.2, atol=2e-3)


def test_participants_vary_deterministically():
    traits = [participant_traits(p, "coupling") for p in range(10)]
    assert traits == [participant_traits(p, "coupling") for p in range(10)]
    assert len({t.speed for t in traits}) == 10 and len({t.reaction_steps for t in traits}) > 1
    assert all(0.75 <= t.speed <= 1.15 and 0.02 <= t.tremor <= 0.12 for t in traits)
    a, b = (
        tasks.make("arm-coupling-v0", participant=0),
        tasks.make("arm-coupling-v0", participant=1),
    )
    assert a.params["participant"] == 0 and b.params["participant"] == 1
    np.testing.assert_array_equal(a.true_weights, b.true_weights)
    ctx = a.sample_contexts(1, np.random.default_rng(0))[0]
    da = a.human.demonstrate(ctx, 1.0, np.random.default_rng(1))
    db = b.human.demonstrate(ctx, 1.0, np.random.default_rng(1))
    assert not np.allclose(da, db)
    np.testing.assert_array_equal(da, a.human.demonstrate(ctx, 1.0, np.random.default_rng(1)))
    # the robot's model does not depend on who teleoperates
    np.testing.assert_array_equal(a.model.rollout(da[None], ctx), b.model.rollout(da[None], ctx))


def test_intended_demonstrator_ignores_beta():
    task = tasks.make("arm-precision-intended-v0", participant=4)
    ctx = task.sample_contexts(1, np.random.default_rng(0))[0]
    d0 = task.human.demonstrate(ctx, 0.0, np.random.default_rng(2))
    d1 = task.human.demonstrate(ctx, 50.0, np.random.default_rng(2))
    np.testing.assert_array_equal(d0, d1)
    assert task.params["demonstrator"] == "intended"


@pytest.mark.parametrize("task_id", IDS)
def test_unit_norm_true_weights_and_documented_hypotheses(made, task_id):
    task = made[task_id]
    np.testing.assert_allclose(np.linalg.norm(task.model.hypotheses, axis=1), 1.0)
    assert task.model.hypotheses.shape == (4, 3)
    assert task.true_index == task.model.scene.true_index()


def test_bad_input_raises_clear_errors(made):
    task = made["arm-constraint-v0"]
    with pytest.raises(ShapeError, match="context"):
        task.model.rollout(np.zeros((1, 20, 2)), np.zeros(3))
    with pytest.raises(ShapeError, match="inputs"):
        task.model.rollout(np.zeros((1, 19, 2)), np.zeros(4))
    with pytest.raises(choiceset.NonFiniteError):
        task.model.rollout(np.full((1, 20, 2), np.nan), np.zeros(4))
    with pytest.raises(ShapeError, match="weights"):
        task.model.plan(np.ones(2), np.zeros(4))
    with pytest.raises(ConfigError, match="unknown arm parameter"):
        tasks.make("arm-constraint-v0", speed=3)
    with pytest.raises(ConfigError, match="participant"):
        tasks.make("arm-constraint-v0", participant=-1)
    with pytest.raises(ConfigError, match="control_hz"):
        tasks.make("arm-constraint-v0", control_hz=100)
    with pytest.raises(ConfigError, match="task"):
        tasks.make("arm-constraint-v0", task="coupling")


def test_draw_hook(made, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3)
    for ax, task in zip(axes, made.values(), strict=True):
        ctx = task.sample_contexts(1, np.random.default_rng(0))[0]
        x = task.model.rollout(task.model.random_inputs(2, ctx, np.random.default_rng(1)), ctx)
        task.model.draw(ax, ctx, {"demo": x[:1], "alternatives": x[1:]})
    fig.savefig(tmp_path / "arm.png")
    plt.close(fig)
    assert (tmp_path / "arm.png").stat().st_size > 0


def test_teleop_headless_script_round_trip(tmp_path, monkeypatch):
    from choiceset.cli import main

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    t_len = tasks.make("arm-coupling-v0").model.horizon
    script = tmp_path / "stick.json"
    rng = np.random.default_rng(0)
    values = np.clip(rng.uniform(-1, 1, size=(2, t_len, 2)), -1, 1).round(3)
    script.write_text(json.dumps(values.tolist()))
    out = tmp_path / "demos.npz"
    args = ["teleop", "arm-coupling-v0", "--out", str(out), "--participant", "3", "--demos", "2"]
    args += ["--input", f"script:{script}", "--headless"]
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 0
    f = choiceset.load_demonstrations(out)
    assert f.task_id == "arm-coupling-v0" and len(f) == 2
    assert f.info["participant"] == 3 and f.info["input_device"].startswith("script:")
    assert f.task_params["participant"] == 3
    task = tasks.make(f.task_id, **f.task_params)
    for d, v in zip(f.demos, values, strict=True):
        np.testing.assert_array_equal(d.inputs, v)
        np.testing.assert_allclose(task.model.rollout(d.inputs[None], d.context)[0], d.states)
    # the same contexts as the task's sampler under the default seed
    np.testing.assert_array_equal(
        np.stack([d.context for d in f.demos]), task.sample_contexts(2, np.random.default_rng(0))
    )
    # an existing file is kept; a short script fails with status 2 and writes nothing
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    short = tmp_path / "short.csv"
    short.write_text("a1,a2\n0.1,0.2\n")
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "teleop",
                "arm-coupling-v0",
                "--out",
                str(tmp_path / "x.npz"),
                "--headless",
                "--input",
                f"script:{short}",
            ]
        )
    assert exc.value.code == 2 and not (tmp_path / "x.npz").exists()
    with pytest.raises(SystemExit) as exc:
        main(["teleop", "arm-coupling-v0", "--out", str(tmp_path / "y.npz"), "--headless"])
    assert exc.value.code == 2  # keyboard needs the window


def test_teleop_script_values_are_checked(tmp_path):
    from choiceset.tasks.arm._teleop import ScriptInput, parse_input

    bad = tmp_path / "bad.json"
    bad.write_text("[[0.1, 2.0]]")
    with pytest.raises(ConfigError, match=r"\[-1, 1\]"):
        ScriptInput(bad)
    csv_file = tmp_path / "ok.csv"
    csv_file.write_text("0.5,-0.5\n0.25,0\n")
    s = ScriptInput(csv_file)
    np.testing.assert_array_equal(s.read(0), [0.5, -0.5])
    with pytest.raises(ConfigError, match="--input"):
        parse_input("mouse")


def test_teleop_gamepad_without_a_controller(monkeypatch):
    pytest.importorskip("pygame")
    from choiceset.tasks.arm._teleop import GamepadInput

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_JOYSTICK_DEVICE", "/nonexistent")
    try:
        pad = GamepadInput()
    except ConfigError as exc:
        assert "no gamepad" in str(exc)
    else:  # a controller is plugged in: it reads values in range
        pad.start(0)
        assert np.all(np.abs(pad.read(0)) <= 1.0)
        pad.close()


def test_plan_many_rows_compete_and_are_deterministic(made):
    task = made["arm-coupling-v0"]
    model = task.model
    ctx = task.sample_contexts(1, np.random.default_rng(8))[0]
    w = np.vstack([model.hypotheses[:2], [[-0.3, 0.9, 0.3]]])
    many = model.plan_many(w, ctx)
    np.testing.assert_array_equal(many, model.plan_many(w, ctx))
    r = model.features(model.rollout(many, ctx), ctx) @ w.T  # (plan, weights)
    assert np.all(np.diag(r) >= r.max(axis=0) - 1e-9)  # each row is the best row for its w
    lib = model.library(ctx)
    r_lib = model.features(model.rollout(lib, ctx), ctx) @ w.T
    assert np.all(np.diag(r) >= r_lib.max(axis=0) - 1e-9)  # and beats every hypothesis' plan
