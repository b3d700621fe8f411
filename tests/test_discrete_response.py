"""Discrete response counterfactuals (``[generators.response] discrete``): the robot's
decisions for every other hypothesis on the person's own decision clock, with the
demonstration's slips; model-only, deterministic."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from choiceset import ConfigError
from choiceset.generators import GeneratorConfig, ResponseConfig, generate_counterfactuals
from choiceset.generators._discrete_response import decision_clock, discrete_response_rows
from choiceset.tasks import Demonstration, make
from choiceset.tasks.toy import PointMass

ON = ResponseConfig(discrete=True)


def _held(T: int, hold: int, phase: int, values: np.ndarray) -> np.ndarray:
    """``(T, 1)`` inputs re-decided at t = 0 and every t with t % hold == phase."""
    t = np.arange(T)
    due = (t % hold == phase) | (t == 0)
    last = np.maximum.accumulate(np.where(due, t, 0))
    return values[last][:, None]


@pytest.mark.parametrize(("hold", "phase"), [(7, 3), (5, 0), (3, 2)])
def test_the_clock_is_the_slowest_that_explains_every_switch(hold: int, phase: int) -> None:
    rng = np.random.default_rng(hold)
    T = 120
    u = _held(T, hold, phase, rng.choice([-1.0, 1.0], size=T))
    clock = decision_clock(u)
    switches = np.flatnonzero(u[1:, 0] != u[:-1, 0]) + 1
    assert np.all(clock.due[switches])  # every switch is a decision
    assert clock.hold % hold == 0  # the person's period or a multiple of it
    assert clock.hold == hold  # (random values: enough switches to pin it)
    assert clock.phase == phase % clock.hold


def test_no_switch_is_one_decision_and_until_ignores_the_switches_after_it() -> None:
    c = decision_clock(np.ones((30, 2)))
    assert c.hold == 30 and np.flatnonzero(c.due).tolist() == [0]
    u = np.where((np.arange(40) - 1) // 4 % 2 == 0, 1.0, -1.0)[:, None]  # switches 5, 9, ...
    u[:1] = -1.0  # and at t = 1
    u[34:] = 0.0  # the episode ended at 34: a switch off the clock
    assert decision_clock(u).hold == 1
    assert decision_clock(u, until=34).hold == 4


def _cartpole(truth: int = 0):
    return make("cartpole-intended-v0", truth=truth)


def _demo(task, beta: float = 1.0, seed: int = 0) -> Demonstration:
    m = task.model
    rng = np.random.default_rng(seed)
    c = task.sample_contexts(1, rng)[0]
    u = np.asarray(task.human.demonstrate(c, beta, rng)).reshape(m.horizon, m.input_dim)
    return Demonstration(c, u, m.rollout(u[None], c)[0])


def test_cartpole_closed_loop_matches_the_controllers_run() -> None:
    """``run_decisions`` on a periodic clock is :meth:`run_controllers` with that reaction
    time, and every step due is the unlimited plan."""
    m = _cartpole().model
    ctx = np.array([0.01, -0.02, 0.03, 0.0])
    T = m.horizon
    t = np.arange(T)
    W = m.hypotheses
    c = np.stack([m.controller_for(w, ctx) for w in W])
    want = m.run_controllers(c, ctx, 7, np.full(len(W), 2))
    got = m.run_decisions(W, ctx, ((t + 2) % 7 == 0) | (t == 0), np.full((T, 1), np.nan))
    np.testing.assert_array_equal(got, want)
    every = m.run_decisions(W, ctx, np.ones(T, bool), np.full((T, 1), np.nan))
    np.testing.assert_array_equal(every[1], m.plan(W[1], ctx))
    # the decisions at the plan's own states are the plan's inputs
    plan = m.plan(W[2], ctx)
    x = m.rollout(plan[None], ctx)[0]
    np.testing.assert_array_equal(m.decisions(W[2:3], ctx, x[:T], t)[0], plan)


def test_rows_keep_the_clock_and_the_slips_and_never_the_aim() -> None:
    task = _cartpole(truth=0)
    m = task.model
    for seed in range(4):
        demo = _demo(task, seed=seed)
        U, cols = discrete_response_rows(demo, m, ON, 0)
        assert U.shape[0] >= 1 and set(cols["generator"]) == {"response"}
        clock = decision_clock(demo.inputs)
        for row in U:  # every switch of a row is on the person's clock
            sw = np.flatnonzero(row[1:, 0] != row[:-1, 0]) + 1
            assert np.all(clock.due[sw])
            assert not np.array_equal(row, demo.inputs)
        steps = np.flatnonzero(clock.due)
        D = m.decisions(m.hypotheses, demo.context, demo.states[steps], steps)
        agree = np.all(D == demo.inputs[steps][None], axis=2).sum(axis=1)
        aims = set(np.flatnonzero(agree == agree.max()).tolist())
        assert aims.isdisjoint(int(p) for p in cols["param"])
        h_hat = min(aims)
        slips = steps[~np.all(D[h_hat] == demo.inputs[steps], axis=1)]
        assert np.all(U[:, slips] == demo.inputs[slips][None])  # the slips are kept


def test_cartpole_rows_are_deterministic_on_by_default_and_off_when_asked() -> None:
    task = _cartpole(truth=2)
    demo = _demo(task, seed=3)
    a = generate_counterfactuals(demo, task.model, 5, GeneratorConfig())
    b = generate_counterfactuals(demo, task.model, 5, GeneratorConfig())
    np.testing.assert_array_equal(a.inputs, b.inputs)
    cfg = GeneratorConfig.from_dict({"response": {"discrete": False}})
    off = generate_counterfactuals(demo, task.model, 5, cfg)
    n_resp = int(np.sum(np.asarray(a.meta["generator"]) == "response"))
    assert n_resp >= 1 and "response" not in off.meta["generator"]
    np.testing.assert_array_equal(a.inputs[: len(off)], off.inputs)  # the rows come last


@dataclass
class OpenLoop(PointMass):
    """A 3x3 joystick whose plan for hypothesis h is a constant push; no ``decisions``."""

    def plan(self, weights, context):
        w = np.asarray(weights, dtype=float)
        return np.tile(np.sign(w[:2]) * self.bound, (self.horizon, 1))


class Guarded:
    """Fails on any attribute outside the TaskModel protocol (optional methods absent)."""

    PROTOCOL = frozenset(
        "horizon input_dim state_dim context_dim feature_names hypotheses input_low "
        "input_high discrete_inputs rollout features linear_dynamics plan random_inputs".split()
    )

    def __init__(self, inner) -> None:
        object.__setattr__(self, "_inner", inner)

    def __getattr__(self, name: str):
        if name in ("plan_many", "decisions", "run_decisions"):
            raise AttributeError(name)
        if name not in self.PROTOCOL:
            raise AssertionError(f"generator touched non-protocol attribute {name!r}")
        return getattr(self._inner, name)


def test_open_loop_fallback_touches_only_the_protocol() -> None:
    hyps = np.array([[1.0, 1.0, -0.1], [-1.0, 1.0, -0.1], [1.0, -1.0, -0.1]])
    model = OpenLoop(horizon=12, discrete=True, hypotheses=hyps)
    T = model.horizon
    u = np.zeros((T, 2))
    u[0:4] = [1.0, 1.0]  # aims at h = 0; one switch (t = 8): decisions at 0 and 8, a slip at 8
    u[4:8] = [1.0, 1.0]
    u[8:12] = [0.0, 1.0]
    demo = Demonstration(np.zeros(2), u, model.rollout(u[None], np.zeros(2))[0])
    U, cols = discrete_response_rows(demo, Guarded(model), ON, 0)
    assert sorted(cols["param"]) == [1.0, 2.0]
    for row, h in zip(U, cols["param"], strict=True):
        np.testing.assert_array_equal(row[:8], np.tile(np.sign(hyps[int(h), :2]), (8, 1)))
        np.testing.assert_array_equal(row[8:], u[8:])  # the slip, held to the next decision


def test_continuous_interfaces_are_unchanged_and_the_key_is_checked() -> None:
    with pytest.raises(ConfigError, match=r"response\.discrete must be true or false"):
        GeneratorConfig.from_dict({"response": {"discrete": 1}})
    model = PointMass(horizon=6)
    u = np.full((6, 2), 0.3)
    demo = Demonstration(np.zeros(2), u, model.rollout(u[None], np.zeros(2))[0])
    a = generate_counterfactuals(demo, model, 1, GeneratorConfig())
    b = generate_counterfactuals(
        demo, model, 1, GeneratorConfig.from_dict({"response": {"discrete": False}})
    )
    np.testing.assert_array_equal(a.inputs, b.inputs)


class NaNDecisions(OpenLoop):
    def decisions(self, weights, context, states, steps, inputs=None):
        return np.full((len(weights), len(steps), 2), np.nan)

    def run_decisions(self, weights, context, due, sent, inputs=None):
        return np.zeros((len(weights), self.horizon, 2))


def test_nan_decisions_of_a_model_are_an_error_that_names_them() -> None:
    from choiceset import NonFiniteError

    hyps = np.array([[1.0, 1.0, -0.1], [-1.0, 1.0, -0.1]])
    model = NaNDecisions(horizon=6, discrete=True, hypotheses=hyps)
    u = np.zeros((6, 2))
    u[3:] = 1.0
    demo = Demonstration(np.zeros(2), u, model.rollout(u[None], np.zeros(2))[0])
    with pytest.raises(NonFiniteError, match="decisions"):
        discrete_response_rows(demo, model, ON, 0)
