"""Learners (Ours, Noise, BIRL, BIRL-optima, Ideal), user-registered learners, one repetition."""

from __future__ import annotations

import inspect
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from choiceset import ConfigError, NonFiniteError, ShapeError, UnknownNameError
from choiceset.learners import (
    BUILTIN_LEARNERS,
    LEARNERS,
    ROW_KEYS,
    Alternatives,
    LearnerConfig,
    boltzmann_indices,
    build_ideal,
    demo_features,
    get_learner,
    learn,
    learner_stream,
    register_learner,
    repetition_streams,
    run_repetition,
    unregister_learner,
)
from choiceset.learners._builders import birl_optima_fn, ideal_fn, ours_count
from choiceset.tasks import Demonstration, Task, register, registered, rollouts
from choiceset.tasks._human import boltzmann_choice

# -- a tiny task with a closed-form planner ----------------------------------------------------

T = 4


class LineModel:
    """1-D point x_{t+1} = x_t + u_t from x_0 = 0, |u| <= 1; context = goal c.

    Features: [-(x_T - c)^2, -sum u^2]. Planner (a, b > 0): the optimum is the constant input
    u* = a c / (a T + b), clipped to [-1, 1].
    """

    horizon = T
    input_dim = 1
    state_dim = 1
    context_dim = 1
    feature_names = ("goal", "effort")
    hypotheses = np.array([[1.0, 0.05], [1.0, 2.0], [0.05, 1.0]])
    input_low = np.array([-1.0])
    input_high = np.array([1.0])
    discrete_inputs = None

    def rollout(self, inputs, context):
        u = np.asarray(inputs, dtype=float)
        x = np.concatenate([np.zeros((u.shape[0], 1, 1)), np.cumsum(u, axis=1)], axis=1)
        return x

    def features(self, states, context):
        c = float(np.asarray(context)[0])
        u = np.diff(states[..., 0], axis=1)
        return np.stack([-((states[:, -1, 0] - c) ** 2), -(u**2).sum(axis=1)], axis=1)

    def linear_dynamics(self, context):
        g = np.tril(np.ones((T + 1, T)), k=-1)
        return g, np.zeros(T + 1)

    def plan(self, weights, context):
        a, b = float(weights[0]), float(weights[1])
        u = np.clip(a * float(context[0]) / (a * T + b), -1.0, 1.0)
        return np.full((T, 1), u)

    def random_inputs(self, n, context, rng):
        return rng.uniform(-1.0, 1.0, size=(n, T, 1))


class WeakHuman:
    """Can only press 0 or 0.5 per step: Xi_H = {0, 0.5}^4 (16 trajectories)."""

    def __init__(self, model, true_w):
        self.model, self.true_w = model, np.asarray(true_w)
        grid = np.array(np.meshgrid(*[[0.0, 0.5]] * T, indexing="ij")).reshape(T, -1).T
        self._xi = grid[:, :, None]

    def choice_set(self, context, rng):
        return self._xi.copy()

    def demonstrate(self, context, rationality, rng):
        feats = self.model.features(self.model.rollout(self._xi, context), context)
        i = int(boltzmann_choice(feats @ self.true_w, [rationality], rng.random())[0])
        return self._xi[i]


def make_tiny_task(true_index: int = 1) -> Task:
    model = LineModel()
    human = WeakHuman(model, model.hypotheses[true_index])
    return Task(
        "tiny-line-v0",
        model,
        human,
        true_index,
        lambda n, rng: rng.uniform(1.0, 3.0, size=(n, 1)),
        {"true_index": true_index},
    )


if "tiny-line-v0" not in registered():
    register("tiny-line-v0", f"{__name__}:make_tiny_task")


def _demos(task: Task, n: int, beta: float, seed: int) -> list[Demonstration]:
    rng = np.random.default_rng(seed)
    ctx = task.sample_contexts(n, rng)
    out = []
    for c in ctx:
        u = task.human.demonstrate(c, beta, rng)
        out.append(Demonstration(c, u, task.model.rollout(u[None], c)[0]))
    return out


def _build(name, demos, task, rng=0, config=None):
    learner = get_learner(name)
    cfg = config or LearnerConfig()
    if learner.needs_human:
        return learner.build(demos, task.model, task.human, rng, cfg)
    return learner.build(demos, task.model, rng, cfg)


# -- known answers -----------------------------------------------------------------------------


def test_ideal_posterior_matches_direct_computation():
    task = make_tiny_task()
    demos = _demos(task, 3, 2.0, seed=1)
    beta = 2.0
    res = learn("ideal", demos, task.model, beta, rng=0, human=task.human)
    # direct Eq. 4, scalar loops, each demo against the 16 trajectories of its context
    logpost = []
    for w in task.model.hypotheses:
        total = 0.0
        for d in demos:
            xs = task.model.rollout(task.human.choice_set(d.context, None), d.context)
            phis = task.model.features(xs, d.context)
            phi = task.model.features(d.states[None], d.context)[0]
            z = sum(math.exp(beta * float(w @ p)) for p in phis)
            total += beta * float(w @ phi) - math.log(z)
        logpost.append(total)
    logpost = np.array(logpost)
    expected = np.exp(logpost - logpost.max())
    expected /= expected.sum()
    np.testing.assert_allclose(res.posterior.probs, expected, rtol=1e-10, atol=1e-14)
    assert res.info.sizes.tolist() == [16, 16, 16]  # exactly Xi_H, the demo counted once


def test_beta_zero_is_uniform_for_every_learner():
    task = make_tiny_task()
    demos = _demos(task, 2, 0.0, seed=2)
    for name in LEARNERS:
        human = task.human if get_learner(name).needs_human else None
        res = learn(name, demos, task.model, 0.0, rng=3, human=human)
        np.testing.assert_allclose(res.posterior.probs, 1 / 3, rtol=1e-12)


# -- set membership and sizes ------------------------------------------------------------------


@pytest.mark.parametrize("name", list(LEARNERS))
def test_every_set_contains_its_demo_first(name):
    task = make_tiny_task()
    demos = _demos(task, 3, 1.0, seed=4)
    cs, info = _build(name, demos, task)
    feats = demo_features(demos, task.model)
    assert cs.num_sets == 3 and cs.demo_set.tolist() == [0, 1, 2]
    for i in range(3):
        np.testing.assert_array_equal(cs.set_features(i)[0], feats[i])
    np.testing.assert_array_equal(info.sizes, cs.sizes)
    assert sum(info.counts.values()).tolist() == cs.sizes.tolist()
    assert info.counts["demo"].tolist() == [1, 1, 1]
    assert info.min_size <= info.mean_size <= info.max_size


def test_birl_contains_every_planner_optimum_and_random_set():
    task = make_tiny_task()
    demos = _demos(task, 2, 1.0, seed=5)
    cs, info = _build("birl", demos, task, config=LearnerConfig(birl_size=7))
    h = task.model.hypotheses.shape[0]
    assert info.counts["optimum"].tolist() == [h, h]
    assert info.counts["random"].tolist() == [7, 7]
    for i, d in enumerate(demos):
        s = cs.set_features(i)
        for w in task.model.hypotheses:
            u = task.model.plan(w, d.context)
            phi = task.model.features(task.model.rollout(u[None], d.context), d.context)[0]
            assert np.any(np.all(np.isclose(s, phi, rtol=0, atol=1e-12), axis=1))
    cs2, info2 = _build("birl-optima", demos, task)
    assert cs2.sizes.tolist() == [h + 1, h + 1]
    assert set(info2.counts) == {"demo", "optimum"}


def test_ours_has_all_three_kinds_and_noise_only_noisy_of_equal_size():
    task = make_tiny_task()
    demos = _demos(task, 2, 1.0, seed=6)
    cfg = LearnerConfig()
    _, ours = _build("ours", demos, task, config=cfg)
    _, noise = _build("noise", demos, task, config=cfg)
    for kind in ("noisy", "sparse", "consistent"):
        assert np.all(ours.counts[kind] >= 1), kind
    assert set(noise.counts) == {"demo", "noisy"}
    assert noise.sizes.tolist() == [1 + ours_count(cfg)] * 2
    # Algorithm 1's kinds, plus on a continuous interface at most H - 1 response rows
    h = task.model.hypotheses.shape[0]
    assert np.all(ours.counts["response"] <= h - 1)
    assert np.all(ours.sizes - ours.counts["response"] <= 1 + ours_count(cfg))


def test_noise_is_smooth_deformations_sized_from_the_demo_and_independent_of_ours():
    """The Noise baseline (the paper's D-REX-like one): xi' = g(U + A sigma) with A the smooth
    (order 3) deformation shape, sized as fractions of the demo's input RMS, whatever Ours'
    generator config says."""
    from choiceset.generators import deformation_basis
    from choiceset.learners._builders import noise_alternatives

    task = make_tiny_task()
    (demo,) = _demos(task, 1, 1.0, seed=8)
    model = task.model
    r = noise_alternatives(demo, model, 3, LearnerConfig(), 12)
    assert len(r) == 12 and set(r.meta["generator"]) == {"noisy"}
    assert set(r.meta["param_name"]) == {"scale_rms"}
    assert set(r.meta["param"]) <= {0.25, 0.5, 1.0}
    # each deformation lies in the span of the smooth shape A (up to the input box)
    T = model.horizon
    A = deformation_basis(T, 3)
    d = (r.inputs - demo.inputs[None]).reshape(len(r), T, -1)
    inside = np.all((r.inputs > model.input_low) & (r.inputs < model.input_high), axis=(1, 2))
    for k in np.flatnonzero(inside):
        z = np.linalg.solve(A, d[k])
        rough = np.sum(np.diff(d[k], 2, axis=0) ** 2) / max(np.sum(d[k] ** 2), 1e-300)
        white = np.sum(np.diff(z, 2, axis=0) ** 2) / max(np.sum(z**2), 1e-300)
        assert rough < white  # smoother than the white sigma it came from
    other = LearnerConfig(generators={"noisy": {"scales": [1.0], "order": 0}})
    r2 = noise_alternatives(demo, model, 3, other, 12)
    np.testing.assert_array_equal(r.inputs, r2.inputs)  # Ours' config does not move Noise
    white = LearnerConfig(noise_deformations={"order": 0, "scales": [4.0], "reference": "noise"})
    assert not np.array_equal(noise_alternatives(demo, model, 3, white, 12).inputs, r.inputs)
    cfg = LearnerConfig.from_dict({"noise_deformations": {"order": 0}})
    assert LearnerConfig.from_dict(cfg.to_dict()) == cfg
    assert "noise_deformations" not in LearnerConfig().to_dict()


def test_builders_are_deterministic_in_the_seed():
    task = make_tiny_task()
    demos = _demos(task, 2, 1.0, seed=7)
    for name in ("ours", "noise", "birl"):
        a, _ = _build(name, demos, task, rng=11)
        b, _ = _build(name, demos, task, rng=11)
        c, _ = _build(name, demos, task, rng=12)
        np.testing.assert_array_equal(a.features, b.features)
        assert a.features.shape != c.features.shape or not np.array_equal(a.features, c.features)


# -- honesty: only Ideal can reach the human ---------------------------------------------------


def test_only_ideal_builder_takes_the_human():
    for name, learner in LEARNERS.items():
        params = list(inspect.signature(learner.build).parameters)
        if name == "ideal":
            assert learner.needs_human and params == ["demos", "model", "human", "rng", "config"]
        else:
            assert not learner.needs_human
            assert params == ["demos", "model", "rng", "config"], name
    assert LEARNERS["ideal"].build is build_ideal
    task = make_tiny_task()
    demos = _demos(task, 1, 1.0, seed=8)
    with pytest.raises(ConfigError, match="must not be given the human"):
        learn("birl", demos, task.model, 1.0, rng=0, human=task.human)
    with pytest.raises(ConfigError, match="needs the simulated human"):
        learn("ideal", demos, task.model, 1.0, rng=0)


def test_unknown_learner_names_the_known_ones():
    with pytest.raises(UnknownNameError, match="ours, noise, birl, birl-optima, ideal"):
        get_learner("maxent")


@pytest.mark.parametrize(
    "bad",
    [
        {"bogus": 1},
        {"birl_size": 0},
        {"birl_size": 2.5},
        {"noise_size": True},
        {"include_demo": False},
        {"generators": {"bogus": {}}},
        {"generators": {"noisy": {"samples": 0}}},
        {"generators": 3},
        {"ours_kinds": []},
        {"ours_kinds": "noisy"},
        {"ours_kinds": ["noisy", "bogus"]},
        {"ours_kinds": ["sparse", "sparse"]},
        {"ours_kinds": [1]},
    ],
)
def test_bad_learner_config_is_config_error(bad):
    with pytest.raises(ConfigError):
        LearnerConfig.from_dict(bad)


def test_learner_config_round_trip():
    cfg = LearnerConfig(birl_size=10, noise_size=5)
    assert LearnerConfig.from_dict(cfg.to_dict()) == cfg
    g = LearnerConfig.from_dict({"generators": {"noisy": {"samples": 2}}})
    assert ours_count(g) == 3 * 2 + 4 + 4
    assert LearnerConfig.from_dict(g.to_dict()) == g
    a = LearnerConfig.from_dict({"ours_kinds": ["sparse", "noisy"]})
    assert a.ours_kinds == ("noisy", "sparse")  # canonical order
    assert a.to_dict()["ours_kinds"] == ["noisy", "sparse"]
    assert LearnerConfig.from_dict(a.to_dict()) == a
    assert ours_count(a) == ours_count(LearnerConfig())  # Noise's default size is unchanged


# -- common random numbers for the simulated demonstrations --------------------------------------


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-5, 5), min_size=1, max_size=12),
    st.floats(0, 0.999999),
)
def test_crn_draws_have_non_decreasing_reward_in_beta(rewards, u):
    r = np.array(rewards)
    betas = np.linspace(0.0, 10.0, 21)
    idx = boltzmann_indices(r, betas, u)
    assert np.all(np.diff(r[idx]) >= 0)


def test_crn_draws_follow_the_boltzmann_law():
    r = np.array([0.0, 1.0, -0.5, 2.0, 2.0])
    beta = 0.7
    p = np.exp(beta * r) / np.exp(beta * r).sum()
    n = 20000
    u = np.random.default_rng(123).random(n)
    idx = np.array([boltzmann_indices(r, np.array([beta]), x)[0] for x in u])
    freq = np.bincount(idx, minlength=r.size) / n
    # 5 binomial standard errors per category
    np.testing.assert_array_less(np.abs(freq - p), 5 * np.sqrt(p * (1 - p) / n))


# -- one repetition ------------------------------------------------------------------------------


def _check_rows(res, learners, betas, n_demos, k):
    assert len(res.rows) == len(learners) * len(betas)
    assert [r["method"] for r in res.rows] == [m for m in learners for _ in betas]
    for r in res.rows:
        for key in (*ROW_KEYS, *(f"mean_w{i}" for i in range(k))):
            assert key in r, key
        for key, v in r.items():
            if isinstance(v, float):
                assert math.isfinite(v), key
        assert 0.0 <= r["belief_true"] <= 1.0 and r["entropy"] >= 0.0
        assert r["n_demos"] == n_demos
        assert r["choice_set_size_min"] <= r["choice_set_size"] <= r["choice_set_size_max"]
    assert set(res.timings) >= {"generate", "plan", "infer", "simulate"}
    assert set(res.timings) >= {"cpu_generate", "cpu_plan", "cpu_infer", "cpu_simulate"}


def test_run_repetition_tiny_task_contract():
    learners = ("ours", "noise", "birl", "birl-optima", "ideal")
    res = run_repetition(
        "tiny-line-v0", learners=learners, rationalities=[0.0, 3.0], n_demos=3, seed=1
    )
    _check_rows(res, learners, [0.0, 3.0], 3, 2)
    ideal = [r for r in res.rows if r["method"] == "ideal"]
    assert all(r["risk"] == 0.0 for r in ideal)
    assert all(r["choice_set_size"] == 16 for r in ideal)
    birl = [r for r in res.rows if r["method"] == "birl"]
    assert all(r["choice_set_size"] == 1 + 3 + 16 for r in birl)  # demo + optima + |Xi_H|
    for r in res.rows:
        if r["rationality"] == 0.0:
            assert r["belief_true"] == pytest.approx(1 / 3, rel=1e-12)
    # which learners run does not change any learner's numbers
    sub = run_repetition(
        "tiny-line-v0", learners=("birl",), rationalities=[0.0, 3.0], n_demos=3, seed=1
    )
    assert [r for r in sub.rows] == [{**r, "risk": None} for r in birl]


def test_run_repetition_without_ideal_has_no_risk():
    res = run_repetition("tiny-line-v0", learners=("birl-optima",), rationalities=[1.0], n_demos=2)
    assert res.rows[0]["risk"] is None


def test_run_repetition_bad_inputs():
    kw = dict(rationalities=[1.0], n_demos=1)
    with pytest.raises(ConfigError):
        run_repetition("tiny-line-v0", learner_config={"birl_sizes": 3}, **kw)
    with pytest.raises(ConfigError):
        run_repetition("tiny-line-v0", generators={"noisy": {"samples": 0}}, **kw)
    with pytest.raises(ConfigError):
        run_repetition("tiny-line-v0", rationalities=[-1.0])
    with pytest.raises(ConfigError):
        run_repetition("tiny-line-v0", rationalities=[])
    with pytest.raises(UnknownNameError):
        run_repetition("tiny-line-v0", learners=("ours", "gail"), **kw)
    with pytest.raises(ConfigError):
        run_repetition("tiny-line-v0", n_demos=0, rationalities=[1.0])


def test_run_repetition_lavaworld_tiny():
    pytest.importorskip("choiceset.tasks.lavaworld")
    kw = dict(rationalities=[0.0, 1.0], n_demos=2, seed=3)
    a = run_repetition("lavaworld-v0", **kw)
    b = run_repetition("lavaworld-v0", **kw)
    c = run_repetition("lavaworld-v0", repetition=1, **kw)
    k = len(a.rows[0]) - len(ROW_KEYS)
    _check_rows(a, ("ours", "noise", "birl", "ideal"), [0.0, 1.0], 2, k)
    assert a.rows == b.rows  # bit-identical
    assert a.rows != c.rows


# -- user-registered learners --------------------------------------------------------------------


def mirror_fn(req):
    """Demo + its mirror image (inputs negated): scope "demo"."""
    u = np.clip(-req.demo.inputs, req.model.input_low, req.model.input_high)
    return Alternatives.from_rollouts(rollouts(req.model, u[None], req.context), kind="mirror")


def straight_fn(req):
    """Demo + the straight line to the goal (constant input): scope "context"."""
    assert req.demo is None and req.demo_features is None  # the demo is not shown
    with req.timed("plan"):
        u = np.full((1, T, 1), np.clip(float(req.context[0]) / T, -1.0, 1.0))
    return Alternatives.from_rollouts(rollouts(req.model, u, req.context), kind="straight")


def jitter_fn(req):
    """Demo + 3 random feasible trajectories from the learner's own stream."""
    u = req.model.random_inputs(3, req.context, req.rng)
    return Alternatives(rollouts(req.model, u, req.context).features)


def _unregister(*names):
    for name in names:
        if name in LEARNERS:
            unregister_learner(name)


@pytest.fixture
def user_learners():
    """Registers mirror (demo), straight (context), a copy of BIRL-optima and of Ideal."""
    added = [
        register_learner("mirror", mirror_fn, description="demo + its mirror image"),
        register_learner("straight", straight_fn, scope="context"),
        register_learner("optima-copy", birl_optima_fn, scope="context"),
        register_learner("ideal-copy", ideal_fn, needs_human=True),
    ]
    try:
        yield [lr.name for lr in added]
    finally:
        for lr in added:
            unregister_learner(lr.name)
    assert tuple(LEARNERS) == BUILTIN_LEARNERS


def test_user_learners_run_through_run_repetition(user_learners):
    learners = ("mirror", "straight", "birl", "optima-copy", "ideal-copy", "birl-optima", "ideal")
    betas = [0.0, 3.0]
    res = run_repetition("tiny-line-v0", learners=learners, rationalities=betas, n_demos=3, seed=2)
    _check_rows(res, learners, betas, 3, 2)
    by = {m: [r for r in res.rows if r["method"] == m] for m in learners}
    for m in ("mirror", "straight"):
        assert all(r["choice_set_size"] == 2 for r in by[m])
    # the generic path reproduces the built-ins bit for bit (deterministic learners)
    for copy, orig in (("optima-copy", "birl-optima"), ("ideal-copy", "ideal")):
        assert [{**r, "method": orig} for r in by[copy]] == by[orig]
    # adding user learners changes no built-in learner's numbers
    base = run_repetition(
        "tiny-line-v0", learners=("birl", "ideal"), rationalities=betas, n_demos=3, seed=2
    )
    assert [r for r in base.rows if r["method"] == "birl"] == by["birl"]
    # learn() uses the same function: the demo and its mirror image
    task = make_tiny_task()
    demos = _demos(task, 2, 1.0, seed=3)
    out = learn("mirror", demos, task.model, 1.0, rng=0)
    assert out.info.sizes.tolist() == [2, 2]
    assert out.info.counts["mirror"].tolist() == [1, 1]
    u = -demos[1].inputs
    phi = task.model.features(task.model.rollout(u[None], demos[1].context), demos[1].context)
    np.testing.assert_array_equal(out.choice_sets.set_features(1)[1], phi[0])
    with pytest.raises(ConfigError, match="needs the simulated human"):
        learn("ideal-copy", demos, task.model, 1.0, rng=0)


def test_user_learner_streams_depend_on_the_name_only():
    kw = dict(learners=("jitter-a", "jitter-b"), rationalities=[1.0], n_demos=2, seed=4)
    try:
        register_learner("jitter-a", jitter_fn)
        register_learner("jitter-b", jitter_fn)
        first = run_repetition("tiny-line-v0", **kw).rows
    finally:
        _unregister("jitter-a", "jitter-b")
    try:  # the other registration order
        register_learner("jitter-b", jitter_fn)
        register_learner("jitter-a", jitter_fn)
        second = run_repetition("tiny-line-v0", **kw).rows
        ka = learner_stream("tiny-line-v0", 4, 0, "jitter-a").spawn_key
        assert ka != learner_stream("tiny-line-v0", 4, 0, "jitter-b").spawn_key
    finally:
        _unregister("jitter-a", "jitter-b")
    assert first == second
    assert first[0]["mean_w0"] != first[1]["mean_w0"]  # two names, two streams
    # the built-in learners keep their streams exactly
    streams = repetition_streams("tiny-line-v0", 4, 0)
    for name in BUILTIN_LEARNERS:
        own = get_learner(name).alternatives_of or name  # ours-robust uses Ours' stream
        a, b = learner_stream("tiny-line-v0", 4, 0, name), streams[own]
        assert a.spawn_key == b.spawn_key and a.entropy == b.entropy


def test_register_learner_errors(user_learners):
    with pytest.raises(ConfigError, match="already registered"):
        register_learner("mirror", mirror_fn)
    with pytest.raises(ConfigError, match="already registered"):
        register_learner("ours", mirror_fn)
    with pytest.raises(ConfigError, match="scope"):
        register_learner("x1", mirror_fn, scope="trajectory")
    with pytest.raises(ConfigError, match="not callable"):
        register_learner("x2", 3)
    with pytest.raises(ConfigError, match="learner name"):
        register_learner("has space", mirror_fn)
    with pytest.raises(ConfigError, match="cannot be unregistered"):
        unregister_learner("birl")
    with pytest.raises(
        UnknownNameError, match="ours, noise, birl, birl-optima, ideal, ours-robust, mirror"
    ):
        get_learner("maxent")
    with pytest.raises(UnknownNameError, match="known learners: ours, noise"):
        run_repetition("tiny-line-v0", learners=("mirror", "gail"), rationalities=[1.0])
    assert "x1" not in LEARNERS and "x2" not in LEARNERS


@pytest.mark.parametrize(
    ("fn", "err", "match"),
    [
        (lambda req: req.demo.inputs, ConfigError, "must return an Alternatives"),
        (lambda req: Alternatives(np.ones((2, 3))), ShapeError, "feature columns"),
        (lambda req: Alternatives(np.full((1, 2), np.nan)), NonFiniteError, "NaN"),
        (lambda req: Alternatives(np.ones((2, 2)), {"a": 1}), ShapeError, "add up"),
        (lambda req: req.human_choice_set(), ConfigError, "needs_human=True"),
        (lambda req: req.timed("think").__enter__(), ConfigError, "timing bucket"),
    ],
)
def test_bad_user_learner_is_an_error(fn, err, match):
    register_learner("bad", fn)
    try:
        with pytest.raises(err, match=match):
            run_repetition("tiny-line-v0", learners=("bad",), rationalities=[1.0], n_demos=1)
    finally:
        _unregister("bad")


def test_ours_kinds_ablation_changes_only_ours_rows():
    kw = dict(learners=tuple(BUILTIN_LEARNERS), rationalities=[0.0, 2.0], n_demos=2, seed=6)
    base = run_repetition("tiny-line-v0", **kw).rows
    same = run_repetition(
        "tiny-line-v0", learner_config={"ours_kinds": ["consistent", "noisy", "sparse"]}, **kw
    ).rows
    assert same == base  # the explicit default is the default
    # the kinds of Algorithm 1 only (the response rows have their own switch)
    only = {"ours_kinds": ["noisy"], "generators": {"response": {"enabled": False}}}
    abl = run_repetition("tiny-line-v0", learner_config=only, **kw).rows
    for a, b in zip(abl, base, strict=True):
        if a["method"] in ("ours", "ours-robust"):  # ours-robust uses Ours' sets
            assert a["choice_set_size"] == 1 + 15 < b["choice_set_size"]
        else:
            assert a == b


SPEC = """learners = {learners}
rationalities = [0.0, 1.0]
n_demos = 2

[experiment]
name = "user-learner"
seed = 3
repetitions = 1
output = "{out}"
plugins = {plugins}

[[tasks]]
id = "{task}"
"""


def test_user_learner_in_an_experiment_spec(tmp_path, user_learners):
    from choiceset.experiments import load_spec, run_experiment

    spec = tmp_path / "spec.toml"
    spec.write_text(
        SPEC.format(
            learners='["mirror", "birl"]', out=tmp_path / "out", plugins="[]", task="tiny-line-v0"
        )
    )
    res = run_experiment(spec, jobs=1, progress=False)
    table = res.table
    assert sorted(set(table["method"])) == ["birl", "mirror"]
    direct = run_repetition(
        "tiny-line-v0", learners=("mirror", "birl"), rationalities=[0.0, 1.0], n_demos=2, seed=3
    )
    for row in direct.rows:
        got = table[
            (table["method"] == row["method"]) & (table["rationality"] == row["rationality"])
        ]
        assert got["belief_true"].tolist() == [row["belief_true"]]
    bad = tmp_path / "bad.toml"
    bad.write_text(
        SPEC.format(
            learners='["mirror", "gail"]', out=tmp_path / "o2", plugins="[]", task="tiny-line-v0"
        )
    )
    with pytest.raises(ConfigError, match=r"learners\[1\]: unknown learner 'gail' \(known: ours"):
        load_spec(bad)


PLUGIN_LEARNER = """
import numpy as np

from choiceset.learners import LEARNERS, Alternatives, register_learner
from choiceset.tasks import rollouts


def stand_still(req):
    u = np.clip(np.zeros_like(req.demo.inputs), req.model.input_low, req.model.input_high)
    return Alternatives.from_rollouts(rollouts(req.model, u[None], req.context), kind="still")


if "still" not in LEARNERS:  # importing the plugin twice is harmless
    register_learner("still", stand_still, description="demo + standing still")
"""


@pytest.mark.slow
def test_user_learner_from_a_plugin_in_worker_processes(tmp_path):
    pytest.importorskip("choiceset.tasks.lavaworld")
    from choiceset.experiments import run_experiment

    plugin = tmp_path / "my_learner.py"
    plugin.write_text(PLUGIN_LEARNER)
    spec = tmp_path / "spec.toml"
    spec.write_text(
        SPEC.format(
            learners='["still"]', out=tmp_path / "out", plugins=f'["{plugin}"]', task="lavaworld-v0"
        )
    )
    try:
        res = run_experiment(spec, jobs=2, progress=False)  # spawned workers import the plugin
        assert set(res.table["method"]) == {"still"} and len(res.table) == 2
        direct = run_repetition(
            "lavaworld-v0", learners=("still",), rationalities=[0.0, 1.0], n_demos=2, seed=3
        )
        assert res.table["belief_true"].tolist() == [r["belief_true"] for r in direct.rows]
    finally:
        _unregister("still")


def test_docs_example_runs():
    """The "write your own learner" example of docs/learners.md, verbatim."""
    pytest.importorskip("choiceset.tasks.lavaworld")
    doc = (Path(__file__).resolve().parents[1] / "docs" / "learners.md").read_text()
    code = doc.split("<!-- example:own-learner -->")[1].split("```python")[1].split("```")[0]
    ns: dict = {}
    try:
        exec(compile(code, "docs/learners.md", "exec"), ns)
    finally:
        _unregister("reversed")
    rows = ns["res"].rows
    assert [r["method"] for r in rows] == ["reversed"] * 2 + ["ours"] * 2 + ["ideal"] * 2
    assert rows[0]["choice_set_size"] == 2


# -- the harness's diagnostics -------------------------------------------------------------------


def test_alternative_stats_counts_and_masses_on_a_known_set():
    import json

    from choiceset.learners._repetition import alternative_stats

    hyps = np.array([[1.0, 0.0], [0.0, 1.0]])
    demo = np.array([[0.0, 0.0]])
    alts = [np.array([[1.0, -1.0], [-1.0, 2.0], [0.5, 0.5]])]
    kinds = [np.array(["sparse", "noisy", "noisy"], dtype=object)]
    out = json.loads(alternative_stats(demo, alts, kinds, hyps, 1, np.array([1.5]), 1.0))
    # true reward = second feature: sparse -1 (worse), noisy 2 and 0.5 (both beat the demo)
    assert out["sparse"]["n"] == 1 and out["sparse"]["beats_demo"] == 0
    assert out["noisy"]["n"] == 2 and out["noisy"]["beats_demo"] == 2
    assert out["noisy"]["beats_best"] == 1  # only 2 > the best run 1.5
    z = np.array([[0.0, 0.0], [1.0, -1.0], [-1.0, 2.0], [0.5, 0.5]]) @ hyps.T
    p = np.exp(z) / np.exp(z).sum(axis=0)
    np.testing.assert_allclose(out["demo"]["mass"], p[0], atol=1e-6)
    np.testing.assert_allclose(out["noisy"]["mass"], p[2] + p[3], atol=1e-6)
    total = sum(np.asarray(v["mass"]) for v in out.values())
    np.testing.assert_allclose(total, 1.0, atol=1e-5)


def _lavaworld_truths(task, learner):
    """MAP hits and log beliefs at beta = 5 over every lava weight as the truth (two
    repetitions each, the first two; nothing is seeded to pass)."""
    hits, logb = [], []
    for w in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0):
        for r in range(2):
            (row,) = run_repetition(
                task,
                task_params={"true_lava_weight": w},
                learners=(learner,),
                rationalities=[5.0],
                n_demos=10,
                repetition=r,
            ).rows
            hits.append(bool(row["map_correct"]))
            logb.append(max(float(row["log_belief_true"]), np.log(1e-300)))
    return hits, logb


@pytest.mark.parametrize("task", ["lavaworld-v0", "lavaworld-intended-v0"])
def test_ours_learns_whatever_the_person_wants_on_lavaworld(task):
    """The truth permuted: averaged over EVERY lava weight of the grid as the person's true
    reward, Ours' MAP hits the truth more often than chance at beta = 5, and with the robust
    likelihood (the same sets) its mean log belief in the truth is above the flat prior's. A
    learner that always answers one weight (e.g. the grid's largest, which the paper's
    one-sided sets drift to) fails both: its MAP hit rate is chance and its log belief in the
    other truths is far below the prior's."""
    chance = 1.0 / 6
    hits, _ = _lavaworld_truths(task, "ours")
    assert np.mean(hits) > chance, hits
    _, logb = _lavaworld_truths(task, "ours-robust")
    assert np.mean(logb) > np.log(chance), logb


@pytest.mark.xfail(
    strict=True,
    reason="known: at beta 5 a counterfactual that beats the demonstration makes Ours' Eq. 3 "
    "posterior confidently wrong for some truths (log belief -2.0 / -4.9 against the prior's "
    "-1.79, MAP hit 0.75 / 0.75; ours-robust bounds it: -0.03 / -1.11), docs/generators.md",
)
@pytest.mark.parametrize("task", ["lavaworld-v0", "lavaworld-intended-v0"])
def test_ours_log_belief_is_above_the_prior_at_beta_5_on_lavaworld(task):
    _, logb = _lavaworld_truths(task, "ours")
    assert np.mean(logb) > np.log(1.0 / 6), logb


def test_run_repetition_proper_score_columns_and_the_truth_parameter():
    kw = dict(learners=("ideal", "birl-optima"), rationalities=[0.0, 5.0], n_demos=2, seed=3)
    by_truth = run_repetition("lavaworld-v0", task_params={"truth": 2}, **kw)
    by_name = run_repetition("lavaworld-v0", task_params={"truth": "lava=0.4"}, **kw)
    legacy = run_repetition("lavaworld-v0", task_params={"true_lava_weight": 0.4}, **kw)
    assert by_truth.rows == by_name.rows == legacy.rows  # truth= is the legacy field's alias
    for r in by_truth.rows:
        assert r["truth"] == r["true_index"] == 2
        assert r["log_belief"] == r["log_belief_true"] and math.isfinite(r["log_belief"])
        assert 0.0 <= r["map_hit"] <= 1.0
        if r["rationality"] == 0.0:  # a flat posterior: the MAP hit is exactly chance
            assert r["map_hit"] == pytest.approx(1 / 6, rel=1e-12)
        else:
            assert r["map_hit"] == float(r["map_correct"]) or 0 < r["map_hit"] < 1
    default = run_repetition("lavaworld-v0", **kw)
    assert {r["truth"] for r in default.rows} == {5}
