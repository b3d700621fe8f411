"""The simulator-free waypoint model: the TaskModel contract, joint limits, the noise level
across recording rates, features, planning, learning-only tasks and task files."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import choiceset as cs
from choiceset.generators import KINDS, generate_counterfactuals, input_noise_level
from choiceset.learners import learn
from choiceset.robots import panda
from choiceset.tasks import Demonstration, TaskModel
from choiceset.trajectories import (
    Feature,
    LearningTask,
    Trajectory,
    TrajectoryModel,
    check_learning_task,
    constant,
    distance_to,
    ee_distance,
    ee_height,
    load_task,
    path_length,
    reducer,
    resample_time,
    roughness,
    state_value,
    tool_tilt,
)

EXAMPLES = Path(__file__).resolve().parents[1] / "docs" / "examples" / "recordings"
sys.path.insert(0, str(EXAMPLES))
from record_panda import TARGET, simulate  # noqa: E402

LO, HI = panda.joint_limits()


def _model(waypoints: int = 11, **kw) -> TrajectoryModel:
    feats = (ee_distance(TARGET, "final", name="to_target"), tool_tilt("max"), ee_height("mean"))
    hyps = [[-1, 0, 0], [-1, -1, 0], [-1, 0, 1], [0, -1, 0]]
    return TrajectoryModel(waypoints, feats, hyps, LO, HI, origin=panda.HOME, **kw)


@pytest.fixture(scope="module")
def recordings():
    return [Trajectory(t, x, state_names=panda.JOINT_NAMES) for t, x in simulate(4, 100.0)]


def test_panda_kinematics_are_public():
    p, rot = panda.forward_kinematics(panda.HOME)
    assert p.shape == (3,) and rot.shape == (3, 3)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert panda.tool_tilt(panda.HOME) < 1e-6  # home: the tool points straight down
    q = np.stack([panda.HOME, panda.HOME + 0.1])
    jac = panda.jacobian(q)
    assert jac.shape == (2, 6, 7)
    h = 1e-6  # the linear rows are the derivative of the tool position
    dq = np.zeros(7)
    dq[3] = h
    fd = (panda.forward_kinematics(q[0] + dq)[0] - panda.forward_kinematics(q[0] - dq)[0]) / 2 / h
    np.testing.assert_allclose(jac[0, :3, 3], fd, atol=1e-6)
    assert panda.JOINT_NAMES[0] == "panda_joint1" and np.all(LO < HI)
    with pytest.raises(cs.ShapeError):
        panda.forward_kinematics(np.zeros(6))


def test_panda_features_share_one_kinematics_pass_and_agree_with_separate_calls():
    m = _model()
    x = m.rollout(m.random_inputs(5, panda.HOME, np.random.default_rng(2)), panda.HOME)
    joint = m.features(x, panda.HOME)
    alone = np.stack([f(x.copy()) for f in m.feature_set], axis=1)
    np.testing.assert_array_equal(joint, alone)
    pos = panda.forward_kinematics(x)[0]
    np.testing.assert_allclose(joint[:, 2], pos[..., 2].mean(axis=1))
    np.testing.assert_allclose(joint[:, 0], np.linalg.norm(pos[:, -1] - TARGET, axis=1))


def test_planner_is_batched_deterministic_and_beats_standing_still():
    m = _model(11)
    many = m.plan_many(m.hypotheses, panda.HOME)
    one = np.stack([m.plan(w, panda.HOME) for w in m.hypotheses])
    np.testing.assert_array_equal(many, one)  # the batched search is the same search
    r = np.sum(m.features(m.rollout(many, panda.HOME), panda.HOME) * m.hypotheses, axis=1)
    still = m.features(m.rollout(np.zeros((1, 10, 7)), panda.HOME), panda.HOME)[0]
    assert np.all(r >= m.hypotheses @ still - 1e-12)
    assert r[0] > -0.02  # "reach the target": within 2 cm
    assert r[1] > -0.2  # reach it keeping the cup upright (the demonstrations get ~ -0.08)


def test_model_is_an_affine_task_model_and_passes_the_learning_only_contract():
    m = _model()
    assert isinstance(m, TaskModel) and m.horizon == 10 and m.input_dim == 7
    lines = check_learning_task(m, panda.HOME)
    assert any("linear_dynamics: agrees" in line for line in lines)
    assert any("generators" in line for line in lines)
    G, c0 = m.linear_dynamics(panda.HOME)
    u = m.random_inputs(3, panda.HOME, np.random.default_rng(1))
    np.testing.assert_allclose(
        (u.reshape(3, -1) @ G.T + c0).reshape(3, 11, 7), m.rollout(u, panda.HOME)
    )


def test_no_counterfactual_leaves_the_joint_limits(recordings):
    """Every shipped generator, on demonstrations that touch the limits and on real ones."""
    m = _model()
    demos = m.demonstrations(recordings)
    # a demonstration pressed against the limits: large deformations must be projected
    edge = np.clip(demos[0].states + np.where(np.arange(7) % 2, 3.0, -3.0), LO, HI)
    edge[0] = demos[0].states[0]
    demos.append(Demonstration(edge[0], edge[1:] - m.origin, edge))
    for i, d in enumerate(demos):
        r = generate_counterfactuals(d, m, np.random.default_rng(i), kinds=KINDS)
        assert len(r) > 0
        assert np.all(r.states >= LO - 1e-12) and np.all(r.states <= HI + 1e-12)
    # BIRL's broad set and the planner optima too (up to rounding of origin + input)
    rnd = m.rollout(m.random_inputs(200, panda.HOME, np.random.default_rng(0)), panda.HOME)
    assert np.all(rnd >= LO - 1e-12) and np.all(rnd <= HI + 1e-12)
    for w in m.hypotheses:
        p = m.plan(w, panda.HOME) + m.origin
        assert np.all(p >= LO - 1e-12) and np.all(p <= HI + 1e-12)


def test_noise_level_agrees_across_recording_rates(recordings):
    """The same motion at 100 Hz, at 10 Hz and subsampled to 11 waypoints: the model's inputs
    give the generators the same noise level (within 1.1 here; the issue asks 1.5)."""
    m = _model(11)
    for tr in recordings:
        variants = (tr, Trajectory(tr.time[::10], tr.states[::10]), resample_time(tr, 11))
        sig = [input_noise_level(m.demonstration(v).inputs) for v in variants]
        assert max(sig) / min(sig) < 1.5, sig
        # per-sample increments (the recording's own rate) disagree by an order of magnitude
        raw = [input_noise_level(np.diff(v.states, axis=0)) for v in variants]
        assert max(raw) / min(raw) > 5


def test_recordings_are_checked_against_the_model(recordings):
    m = _model(21)
    with pytest.raises(cs.ConfigError, match="fewer than the model's 21 waypoints"):
        m.demonstration(resample_time(recordings[0], 11))
    up = TrajectoryModel(
        21, m.feature_set, m.hypotheses, LO, HI, origin=panda.HOME, upsample=True
    ).demonstration(resample_time(recordings[0], 11))
    assert up.states.shape == (21, 7)
    far = recordings[0].replace(states=recordings[0].states + np.array([0, 0, 0, 3.5, 0, 0, 0]))
    with pytest.raises(cs.ConfigError, match="leaves the bounds: panda_joint4"):
        m.demonstration(far)
    with pytest.raises(cs.ConfigError, match="state columns"):
        m2 = _model(21, state_names=tuple(f"j{i}" for i in range(7)))
        m2.demonstrations([recordings[0]])
    with pytest.raises(cs.ShapeError, match="state columns"):
        m.demonstration(Trajectory([0.0, 1.0], np.zeros((2, 3))))
    d = m.demonstration(recordings[0])
    np.testing.assert_array_equal(d.context, d.states[0])
    np.testing.assert_allclose(d.inputs + m.origin, d.states[1:])


def test_model_construction_errors():
    f = (state_value(0),)
    bad = [
        (dict(waypoints=2), "waypoints"),
        (dict(feature_set=()), "at least one feature"),
        (dict(feature_set=(state_value(0, name="a"), state_value(1, name="a"))), "distinct"),
        (dict(hypotheses=[[1.0, 2.0]]), "feature columns"),
        (dict(lower=[0.0, -np.inf]), "finite"),
        (dict(upper=[1.0, -2.0]), "exceed"),
        (dict(origin=[5.0, 0.0]), "inside the bounds"),
        (dict(resample="spline"), "resample"),
    ]
    base = dict(waypoints=5, feature_set=f, hypotheses=[[1.0]], lower=[-1, -1], upper=[1, 1])
    for kw, msg in bad:
        with pytest.raises(cs.ChoiceSetError, match=msg):
            TrajectoryModel(**{**base, **kw})


def test_features_nonlinear_constant_and_indicator():
    x = np.zeros((2, 5, 2))
    x[1, :, 0] = np.linspace(0, 4, 5)
    assert path_length()(x).tolist() == [0.0, 4.0]
    assert distance_to([4.0, 0.0])(x).tolist() == [4.0, 0.0]
    assert roughness()(x).tolist() == [0.0, 0.0]
    assert constant(2.5)(x).tolist() == [2.5, 2.5]
    assert state_value(0, "below:1.5")(x).tolist() == [1.0, 0.4]  # a count feature
    assert Feature("k", lambda s: 3.0)(x).tolist() == [3.0, 3.0]  # a constant from a scalar
    with pytest.raises(cs.NumericalError, match="'bad'"):
        Feature("bad", lambda s: np.full(s.shape[0], np.nan))(x)
    with pytest.raises(cs.ShapeError, match="'wide'"):
        Feature("wide", lambda s: s[:, 0])(x)
    with pytest.raises(cs.ConfigError, match="unknown reduce"):
        reducer("median")
    # a model with a constant and an indicator feature learns and plans without gradients
    m = TrajectoryModel(
        6,
        (constant(), state_value(0, "above:0.5", name="far"), path_length()),
        [[0, 1, -0.1], [0, -1, -0.1]],
        [-1, -1],
        [1, 1],
    )
    start = np.zeros(2)
    plan_far = m.plan(m.hypotheses[0], start) + m.origin
    assert np.mean(plan_far[:, 0] > 0.5) >= 0.6
    assert np.array_equal(m.plan(m.hypotheses[0], start), m.plan(m.hypotheses[0], start))
    t = np.linspace(0, 1, 30)
    demo = m.demonstration(Trajectory(t, np.stack([np.minimum(2 * t, 0.9), 0 * t], axis=1)))
    post = learn("ours", [demo], m, 5.0, np.random.default_rng(0)).posterior
    assert post.map_index == 0 and np.all(np.isfinite(post.log_probs))


def test_three_learners_learn_from_recordings_and_ideal_is_refused(recordings):
    m = _model(11)
    demos = m.demonstrations(recordings)
    for name in ("ours", "noise", "birl"):
        post = learn(name, demos, m, 5.0, np.random.default_rng(0)).posterior
        assert np.isclose(post.probs.sum(), 1.0) and post.map_index in (0, 1)
    with pytest.raises(cs.ConfigError, match="needs the simulated human"):
        learn("ideal", demos, m, 5.0, np.random.default_rng(0))


def test_learning_task_from_factory_and_errors(tmp_path):
    f = tmp_path / "mytask.py"
    f.write_text(
        "from choiceset.trajectories import TrajectoryModel, state_value, LearningTask\n"
        "def model():\n"
        "    return TrajectoryModel(5, (state_value(0),), [[1.0], [-1.0]], [-1], [1])\n"
        "def task():\n"
        "    return LearningTask('mine', model(), table={'time': 't'})\n"
        "def broken():\n"
        "    return 3\n"
    )
    t = load_task(f"{f}:model")
    assert isinstance(t, LearningTask) and t.id.endswith(":model")
    assert load_task(f"{f}:task").table["time"] == "t"
    for spec, msg in [
        (f"{f}:broken", "must return a LearningTask"),
        (f"{f}:nope", "no attribute"),
        (f"{tmp_path}/none.py:x", "no such file"),
        ("no_such_module_xyz:f", "cannot import"),
        ("justaname", "module:name"),
    ]:
        with pytest.raises(cs.ConfigError, match=msg):
            load_task(spec)


def _toml(tmp_path, text):
    p = tmp_path / "task.toml"
    p.write_text(text)
    return p


def test_task_file_builds_the_model_and_names_its_mistakes(tmp_path):
    t = load_task(EXAMPLES / "panda_cup.toml")
    assert t.id == "panda-cup" and t.model.feature_names == ("to_target", "tilt", "height")
    assert t.table["states"] == list(panda.JOINT_NAMES) and t.model.horizon == 20
    np.testing.assert_array_equal(t.model.origin, panda.HOME)
    grid = load_task(
        _toml(
            tmp_path,
            "[task]\nlower = [-1, -1]\nupper = [1, 1]\nwaypoints = 5\n"
            '[[features]]\nkind = "path_length"\nname = "len"\n'
            '[[features]]\nkind = "distance"\npoint = [1, 0]\n'
            "[hypotheses]\ngrid = [-1, 0, 1]\n",
        )
    )
    assert grid.model.hypotheses.shape == (8, 2)
    head = '[task]\nlower = [-1]\nupper = [1]\n[[features]]\nkind = "state"\ncolumn = 0\n'
    cases = {
        "[[features]]\nkind = 'nope'\n[hypotheses]\nweights = [[1]]": "unknown kind",
        "[hypotheses]\nweights = [[1, 2]]": "one weight per feature",
        "[hypotheses]\nweights = [[1]]\ngrid = [1]": "exactly one",
        "[hypotheses]\nweights = [[1]]\n[extra]\na = 1": "unknown section",
        "[hypotheses]\nweights = [[1]]\n[table]\ncolumns = 1": "table.columns",
        "[[features]]\nkind = 'state'\nbogus = 1\n[hypotheses]\nweights = [[1, 1]]": "bad keys",
    }
    for body, msg in cases.items():
        with pytest.raises(cs.ConfigError, match=msg) as err:
            load_task(_toml(tmp_path, head + body))
        assert "task.toml" in str(err.value)
    # a feature written in Python, next to the task file
    (tmp_path / "feats.py").write_text(
        "import numpy as np\n"
        "def spread(x):\n"
        "    return x[..., 0].max(axis=1) - x[..., 0].min(axis=1)\n"
        "def above(level):\n"
        "    return lambda x: np.mean(x[..., 0] > level, axis=1)\n"
    )
    py = load_task(
        _toml(
            tmp_path,
            head
            + '[[features]]\nkind = "python"\nname = "spread"\nfunction = "feats.py:spread"\n'
            + '[[features]]\nkind = "python"\nname = "up"\nfunction = "feats.py:above"\n'
            + "level = 0.5\n[hypotheses]\nweights = [[1, 0, 0], [0, 1, 1]]\n",
        )
    )
    x = np.zeros((1, 21, 1))
    x[0, :, 0] = np.linspace(0, 1, 21)
    np.testing.assert_allclose(py.model.features(x, x[0, 0]), [[0.5, 1.0, 10 / 21]])
    with pytest.raises(cs.ConfigError, match="not a TOML"):
        load_task(_toml(tmp_path, "[task"))
    with pytest.raises(cs.ConfigError, match="robot"):
        load_task(
            _toml(tmp_path, '[task]\nrobot = "ur5"\n' + head[6:] + "[hypotheses]\nweights=[[1]]")
        )
