"""The task contract, Gymnasium-checker style, for every registered task and the docs example.

A task passes when its model and human expose the documented attributes and methods with the
documented shapes and dtypes, stay within their input bounds, are deterministic under a seed,
and the model (all a generator or learner sees) holds no reference to the simulated human.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import json
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import choiceset.tasks as tasks
from choiceset import ConfigError
from choiceset.tasks import (
    Demonstration,
    MissingExtraError,
    SimulatedHuman,
    Task,
    TaskModel,
    rollouts,
)

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "examples" / "custom_task.py"
EXAMPLE_ID = "docs_custom_reach-v0"
EXAMPLE_MODULE = "choiceset_docs_custom_task"


@pytest.fixture
def example_registered():
    """Register docs/examples/custom_task.py under a test id, only for the test's duration."""
    spec = importlib.util.spec_from_file_location(EXAMPLE_MODULE, EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[EXAMPLE_MODULE] = module
    spec.loader.exec_module(module)
    tasks.register(EXAMPLE_ID, f"{EXAMPLE_MODULE}:make_reach", description="docs example")
    yield
    if EXAMPLE_ID in tasks.registered():
        tasks.unregister(EXAMPLE_ID)
    sys.modules.pop(EXAMPLE_MODULE, None)


def _references(root: object, target: object, max_objects: int = 100_000) -> list[str]:
    """Paths from ``root`` to ``target`` through instance attributes, containers and closures.

    Modules, classes and function globals are not followed (they are shared code, not state).
    """
    found, seen = [], set()
    stack: list[tuple[object, str]] = [(root, "model")]
    while stack and len(seen) < max_objects:
        obj, path = stack.pop()
        if id(obj) in seen or isinstance(obj, types.ModuleType | type):
            continue
        seen.add(id(obj))
        if obj is target:
            found.append(path)
            continue
        if isinstance(obj, str | bytes | int | float | complex | bool | type(None)):
            continue
        if isinstance(obj, np.ndarray):
            if obj.dtype == object:
                stack.extend((v, f"{path}[...]") for v in obj.ravel())
            continue
        if isinstance(obj, dict):
            stack.extend((v, f"{path}[{k!r}]") for k, v in obj.items())
            continue
        if isinstance(obj, list | tuple | set | frozenset):
            stack.extend((v, f"{path}[{i}]") for i, v in enumerate(obj))
            continue
        if isinstance(obj, functools.partial):
            stack.extend([(obj.func, f"{path}.func"), (obj.args, f"{path}.args")])
            stack.append((obj.keywords, f"{path}.keywords"))
            continue
        if isinstance(obj, types.MethodType):
            stack.append((obj.__self__, f"{path}.__self__"))
            continue
        if isinstance(obj, types.FunctionType):
            cells = obj.__closure__ or ()
            stack.extend((c.cell_contents, f"{path}.<closure>") for c in cells)
            stack.append((obj.__defaults__, f"{path}.__defaults__"))
            continue
        if dataclasses.is_dataclass(obj):
            for f in dataclasses.fields(obj):
                stack.append((getattr(obj, f.name, None), f"{path}.{f.name}"))
        if hasattr(obj, "__dict__"):
            stack.extend((v, f"{path}.{k}") for k, v in vars(obj).items())
        for cls in type(obj).__mro__:
            for name in getattr(cls, "__slots__", ()):
                if isinstance(name, str) and hasattr(obj, name):
                    stack.append((getattr(obj, name), f"{path}.{name}"))
    return found


def _in_bounds(u: np.ndarray, model: TaskModel) -> bool:
    tol = 1e-9
    return bool(np.all(u >= model.input_low - tol) and np.all(u <= model.input_high + tol))


def _on_grid(u: np.ndarray, model: TaskModel) -> bool:
    if model.discrete_inputs is None:
        return True
    a = np.asarray(model.discrete_inputs)
    flat = u.reshape(-1, model.input_dim)
    return bool(np.all(np.min(np.abs(flat[:, None] - a[None]).max(-1), axis=1) <= 1e-9))


@pytest.mark.parametrize("task_id", [*sorted(tasks.registered()), EXAMPLE_ID])
def test_task_contract(task_id, request):
    if task_id == EXAMPLE_ID:
        request.getfixturevalue("example_registered")
    try:
        task = tasks.make(task_id)
    except MissingExtraError as exc:  # the message names the extra to install
        pytest.skip(f"{task_id}: optional extra not installed ({exc})")
    assert isinstance(task, Task)
    model, human = task.model, task.human

    # --- attributes (protocol membership, types, shapes, dtypes)
    assert isinstance(model, TaskModel), "model lacks TaskModel attributes/methods"
    assert isinstance(human, SimulatedHuman), "human lacks choice_set/demonstrate"
    ints = ("horizon", "input_dim", "state_dim", "context_dim")
    for name in ints:
        v = getattr(model, name)
        assert isinstance(v, int | np.integer) and not isinstance(v, bool) and v >= 1, name
    t_len, m, d, c = (int(getattr(model, n)) for n in ints)
    names = model.feature_names
    assert isinstance(names, tuple) and names and all(isinstance(s, str) for s in names)
    k = len(names)
    hyp = model.hypotheses
    assert isinstance(hyp, np.ndarray) and hyp.dtype == np.float64
    assert hyp.ndim == 2 and hyp.shape[0] >= 1 and hyp.shape[1] == k and np.all(np.isfinite(hyp))
    for name in ("input_low", "input_high"):
        b = getattr(model, name)
        assert isinstance(b, np.ndarray) and b.shape == (m,) and b.dtype == np.float64, name
        assert not np.any(np.isnan(b)), name
    assert np.all(model.input_low < model.input_high)
    if model.discrete_inputs is not None:
        a = np.asarray(model.discrete_inputs)
        assert a.ndim == 2 and a.shape[1] == m and a.shape[0] >= 1
        assert _in_bounds(a[None], model)
    ti = task.true_index
    assert isinstance(ti, int | np.integer) and 0 <= ti < hyp.shape[0]
    np.testing.assert_array_equal(task.true_weights, hyp[ti])
    json.dumps(task.params)  # recorded in results as JSON

    # --- contexts
    ctx = task.sample_contexts(3, np.random.default_rng(0))
    assert isinstance(ctx, np.ndarray) and ctx.shape == (3, c) and np.all(np.isfinite(ctx))
    np.testing.assert_array_equal(ctx, task.sample_contexts(3, np.random.default_rng(0)))
    context = ctx[0]

    # --- random inputs, rollout, features
    b = 5
    u = model.random_inputs(b, context, np.random.default_rng(1))
    assert isinstance(u, np.ndarray) and u.shape == (b, t_len, m) and u.dtype == np.float64
    assert np.all(np.isfinite(u)) and _in_bounds(u, model) and _on_grid(u, model)
    np.testing.assert_array_equal(u, model.random_inputs(b, context, np.random.default_rng(1)))
    x = model.rollout(u, context)
    assert x.shape == (b, t_len + 1, d) and x.dtype == np.float64 and np.all(np.isfinite(x))
    phi = model.features(x, context)
    assert phi.shape == (b, k) and phi.dtype == np.float64 and np.all(np.isfinite(phi))
    # batching: one trajectory at a time gives the same answer
    np.testing.assert_allclose(model.rollout(u[:1], context), x[:1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(model.features(x[:1], context), phi[:1], rtol=1e-12, atol=1e-12)
    ro = rollouts(model, u, context, source=["random"] * b)
    assert len(ro) == b and ro.features.shape == (b, k)
    Demonstration(context, u[0], x[0])

    # --- linear dynamics
    lin = model.linear_dynamics(context)
    if lin is not None:
        g, c0 = lin
        assert g.shape == ((t_len + 1) * d, t_len * m) and c0.shape == ((t_len + 1) * d,)
        np.testing.assert_allclose(
            x.reshape(b, -1), u.reshape(b, -1) @ np.asarray(g).T + c0, rtol=1e-9, atol=1e-9
        )

    # --- planner: within bounds, and at least as good as a typical random input
    for i in sorted({0, int(ti), hyp.shape[0] - 1}):
        plan = model.plan(hyp[i], context)
        assert plan.shape == (t_len, m) and np.all(np.isfinite(plan))
        assert _in_bounds(plan, model) and _on_grid(plan, model)
        r_plan = model.features(model.rollout(plan[None], context), context)[0] @ hyp[i]
        assert r_plan >= np.median(phi @ hyp[i]) - 1e-9

    # --- the human: choice set and demonstrations, deterministic under a seed
    xi_h = human.choice_set(context, np.random.default_rng(2))
    assert xi_h.ndim == 3 and xi_h.shape[0] >= 1 and xi_h.shape[1:] == (t_len, m)
    assert np.all(np.isfinite(xi_h)) and _in_bounds(xi_h, model) and _on_grid(xi_h, model)
    np.testing.assert_array_equal(xi_h, human.choice_set(context, np.random.default_rng(2)))
    for beta in (0.0, 1.0):
        demo = human.demonstrate(context, beta, np.random.default_rng(3))
        assert demo.shape == (t_len, m) and np.all(np.isfinite(demo)) and _in_bounds(demo, model)
        again = human.demonstrate(context, beta, np.random.default_rng(3))
        np.testing.assert_array_equal(demo, again)

    # --- honesty: the robot's model never references the simulated human
    assert not isinstance(model, SimulatedHuman)
    paths = _references(model, human)
    assert not paths, f"the model references the human via {paths}"
    assert not _references(task.sample_contexts, human), "sample_contexts references the human"

    # --- the robot's own capability (model.robot, when the interface is narrower)
    robot = tasks.robot_model(model)
    if robot is not model:
        assert isinstance(robot, TaskModel), "model.robot lacks TaskModel attributes/methods"
        assert robot.feature_names == names and int(robot.context_dim) == c
        np.testing.assert_array_equal(robot.hypotheses, hyp)
        assert _references(robot, human) == [], "model.robot references the human"
        ru = robot.random_inputs(b, context, np.random.default_rng(4))
        rt, rm = int(robot.horizon), int(robot.input_dim)
        assert ru.shape == (b, rt, rm) and np.all(np.isfinite(ru)) and _in_bounds(ru, robot)
        rphi = robot.features(robot.rollout(ru, context), context)
        assert rphi.shape == (b, k) and np.all(np.isfinite(rphi))
        rplan = robot.plan(hyp[ti], context)
        assert rplan.shape == (rt, rm) and _in_bounds(rplan, robot)
        # the robot can do at least what the interface lets the person do
        r_robot = robot.features(robot.rollout(rplan[None], context), context)[0] @ hyp[ti]
        r_iface = (
            model.features(model.rollout(model.plan(hyp[ti], context)[None], context), context)[0]
            @ hyp[ti]
        )
        assert r_robot >= r_iface - 1e-6 * (1 + abs(r_iface))


@pytest.mark.parametrize("task_id", [*sorted(tasks.registered()), EXAMPLE_ID])
def test_truth_is_a_parameter_of_every_task(task_id, request):
    """``make(id, truth=h)`` makes hypothesis h the truth, by index and by name, records it in
    ``params`` (JSON) and hands the simulated person h's weights; no truth changes nothing.
    Every shipped task and the docs example support it; a user task (e.g. one a test
    registers) either supports it or is refused by name."""
    if task_id == EXAMPLE_ID:
        request.getfixturevalue("example_registered")
    try:
        base = tasks.make(task_id)
    except MissingExtraError as exc:
        pytest.skip(f"{task_id}: optional extra not installed ({exc})")
    assert "truth" not in base.params
    assert tasks.make(task_id, truth=None).params == base.params
    shipped = task_id == EXAMPLE_ID or tasks.spec(task_id).entry_point.startswith("choiceset.")
    if not shipped:  # optional for user tasks: supported, or refused by name
        try:
            tasks.make(task_id, truth=0)
        except ConfigError as exc:
            assert "does not take truth" in str(exc)
            return
    hyp = base.model.hypotheses
    names = tasks.hypothesis_names(base.model)
    for h in range(hyp.shape[0]):
        for truth in (h, np.int64(h)) + ((names[h],) if names is not None else ()):
            task = tasks.make(task_id, truth=truth)
            assert task.true_index == h
            np.testing.assert_array_equal(task.true_weights, hyp[h])
            np.testing.assert_array_equal(np.asarray(task.human.true_weights), hyp[h])
            np.testing.assert_array_equal(task.model.hypotheses, hyp)
            recorded = json.loads(json.dumps(task.params))["truth"]
            assert recorded == (truth if isinstance(truth, str) else int(truth))
            assert tasks.make(task_id, **task.params).true_index == h  # params round-trip
    with pytest.raises(ConfigError, match="out of range"):
        tasks.make(task_id, truth=hyp.shape[0])
    with pytest.raises(ConfigError, match="truth"):
        tasks.make(task_id, truth="no-such-hypothesis")


# the legacy field of each built-in task, and its value for hypothesis 0 / the last one
LEGACY = {
    "lavaworld-v0": ("true_lava_weight", 0.0, 1.0),
    "cartpole-v0": ("true_hypothesis", 0, 3),
    "lander-v0": ("true_index", 0, 2),
    "swarm-v0": ("true_index", 0, 2),
    "arm-precision-v0": ("true_index", 0, 3),
}


@pytest.mark.parametrize("task_id", sorted(LEGACY))
def test_legacy_truth_fields_are_aliases(task_id):
    field, first, last = LEGACY[task_id]
    try:
        n_h = tasks.make(task_id).model.hypotheses.shape[0]
    except MissingExtraError as exc:
        pytest.skip(f"{task_id}: optional extra not installed ({exc})")
    assert tasks.make(task_id, **{field: first}).true_index == 0
    assert tasks.make(task_id, **{field: last}).true_index == n_h - 1
    assert tasks.make(task_id, **{field: last}, truth=n_h - 1).true_index == n_h - 1
    with pytest.raises(ConfigError, match="conflicts"):
        tasks.make(task_id, **{field: first}, truth=n_h - 1)


def test_a_factory_without_truth_is_refused_by_name():
    def make_plain():
        return tasks.make("lavaworld-v0")

    tasks.register("plain_truthless-v0", make_plain)
    try:
        assert tasks.make("plain_truthless-v0").true_index == 5
        with pytest.raises(ConfigError, match="does not take truth"):
            tasks.make("plain_truthless-v0", truth=1)
    finally:
        tasks.unregister("plain_truthless-v0")


# ---- the learning-only profile (what a learner needs: no person, no truth, no contexts) ------


@pytest.mark.parametrize("task_id", sorted(tasks.registered()))
def test_every_registered_model_passes_the_learning_profile(task_id):
    """The robot's model of every task passes the learning-only contract of
    ``choiceset check-task`` (``choiceset.trajectories.check_learning_task``), every shipped
    generator's counterfactuals inside its input bounds included."""
    from choiceset.trajectories import check_learning_task

    try:
        task = tasks.make(task_id)
    except MissingExtraError as exc:
        pytest.skip(f"{task_id}: optional extra not installed ({exc})")
    context = task.sample_contexts(1, np.random.default_rng(0))[0]
    heavy = task_id.startswith(("lander", "swarm"))  # one physics replay per counterfactual
    lines = check_learning_task(task.model, context, seed=0, generators=not heavy)
    assert lines and all(isinstance(line, str) for line in lines)
