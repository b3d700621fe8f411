"""The demonstrated input envelope (``[generators.envelope]``): no counterfactual pushes an
input axis harder than its demonstration did; on by default, never in Noise's sets."""

from __future__ import annotations

import numpy as np
import pytest

from choiceset import ConfigError
from choiceset.generators import EnvelopeConfig, GeneratorConfig, generate_counterfactuals
from choiceset.tasks import Demonstration
from choiceset.tasks.toy import PointMass

ON = GeneratorConfig.from_dict({"envelope": {"enabled": True}})
OFF = GeneratorConfig.from_dict({"envelope": {"enabled": False}})


def _model(discrete: bool = False) -> PointMass:
    hyps = np.array([[w, 0.5, -1.0] for w in (0.25, 0.5, 0.75)])
    return PointMass(horizon=10, bound=1.0, discrete=discrete, hypotheses=hyps)


def _demo(model: PointMass, seed: int = 0) -> Demonstration:
    """A weak person: the first axis pushed to at most 0.3, the second to at most 0.05."""
    rng = np.random.default_rng(seed)
    u = np.column_stack(
        [0.3 * np.sin(np.linspace(0, 3, model.horizon)), 0.05 * rng.uniform(-1, 1, model.horizon)]
    )
    ctx = np.zeros(2)
    return Demonstration(ctx, u, model.rollout(u[None], ctx)[0])


def test_every_counterfactual_stays_within_the_demonstrations_envelope() -> None:
    model = _model()
    demo = _demo(model)
    e = np.max(np.abs(demo.inputs), axis=0)
    off = generate_counterfactuals(demo, model, 0, OFF)
    assert np.any(np.abs(off.inputs) > e + 1e-12)  # without it some rows push harder
    on = generate_counterfactuals(demo, model, 0, ON)
    assert len(on) > 0 and np.all(np.abs(on.inputs) <= e + 1e-15)
    # rows clipped onto the demonstration itself are dropped, the meta stays aligned
    assert not np.any(np.all(on.inputs == demo.inputs[None], axis=(1, 2)))
    assert len(on.meta["generator"]) == len(on) == on.features.shape[0]
    # the states and features are those of the clipped inputs
    np.testing.assert_allclose(on.states, model.rollout(on.inputs, demo.context))
    # same rng, same rows
    again = generate_counterfactuals(demo, model, 0, ON)
    np.testing.assert_array_equal(on.inputs, again.inputs)


def test_discrete_interfaces_are_unchanged_and_on_is_the_default() -> None:
    model = _model(discrete=True)
    allowed = np.asarray(model.discrete_inputs)
    u = allowed[np.arange(model.horizon) % allowed.shape[0]]
    demo = Demonstration(np.zeros(2), u, model.rollout(u[None], np.zeros(2))[0])
    a = generate_counterfactuals(demo, model, 0, OFF, kinds=("noisy",))
    b = generate_counterfactuals(demo, model, 0, ON, kinds=("noisy",))
    np.testing.assert_array_equal(a.inputs, b.inputs)
    assert GeneratorConfig().envelope.enabled
    assert GeneratorConfig().to_dict()["envelope"] == {"enabled": True}
    assert GeneratorConfig.from_dict(ON.to_dict()) == ON


def test_noise_never_gets_the_envelope() -> None:
    from choiceset.learners import LearnerConfig
    from choiceset.learners._builders import noise_alternatives

    model = _model()
    demo = _demo(model)
    base = noise_alternatives(demo, model, np.random.default_rng(0), LearnerConfig(), 12)
    cfg = LearnerConfig(generators={"envelope": {"enabled": False}})
    same = noise_alternatives(demo, model, np.random.default_rng(0), cfg, 12)
    np.testing.assert_array_equal(base.inputs, same.inputs)


@pytest.mark.parametrize(
    ("section", "match"),
    [
        ({"enabled": 1}, "envelope.enabled"),
        ({"margin": 0.1}, "unknown key envelope.margin"),
        ("yes", "envelope must be a table"),
    ],
)
def test_bad_envelope_config_is_refused_by_name(section, match) -> None:
    with pytest.raises(ConfigError, match=match):
        GeneratorConfig.from_dict({"envelope": section})
    assert EnvelopeConfig(enabled=True).enabled


def test_the_response_rows_hold_the_envelope_longer_instead_of_pushing_harder() -> None:
    """Inside the envelope the fitted response saturates at the person's own largest input,
    so a row aimed at a larger intent stays at that input for longer: still more of what the
    person did (two-sided), never a harder push."""
    from choiceset.generators._response import simulate_response
    from choiceset.tasks.toy import PointMass as Base

    class Reach(Base):
        def plan(self, weights, context):
            w = np.asarray(weights, dtype=float)
            u = np.array([w[0], w[1]]) / (-2.0 * w[2])
            return np.clip(np.tile(u, (self.horizon, 1)), -self.bound, self.bound)

    model = Reach(
        horizon=12, bound=1.0, hypotheses=np.array([[w, 0.0, -1.0] for w in (0.3, 0.6, 0.9)])
    )
    ctx, T = np.zeros(2), model.horizon
    target = model.rollout(model.plan(model.hypotheses[1], ctx)[None], ctx)[0]
    G = np.kron(np.vstack([np.zeros((1, T)), np.tril(np.ones((T, T)))]), np.eye(2))
    cap = np.array([0.4, 0.4])  # a weak person: catching up on h = 1's plan needs more
    u = simulate_response(
        G, np.zeros(2 * (T + 1)), target[None], np.array([0.5]), np.array([2]), -cap, cap
    )[0]
    u = u + 0.002 * np.random.default_rng(0).standard_normal(u.shape)
    demo = Demonstration(ctx, u, model.rollout(u[None], ctx)[0])
    out = generate_counterfactuals(demo, model, 0, ON, kinds=("noisy",))
    resp = out.meta["generator"] == "response"
    e = np.max(np.abs(demo.inputs), axis=0)
    assert np.all(np.abs(out.inputs[resp]) <= e + 1e-15)
    more = out.inputs[resp][out.meta["param"][resp] == 2.0]
    assert more.shape[0] == 1
    # more input in total than the demonstration, within the envelope at every step
    assert np.sum(more[0, :, 0]) > np.sum(demo.inputs[:, 0]) + 0.05
