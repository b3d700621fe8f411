"""The demonstrated input envelope (``[generators.envelope]``): no counterfactual pushes an
input axis harder than its demonstration did; off by default, never in Noise's sets."""

from __future__ import annotations

import numpy as np
import pytest

from choiceset import ConfigError
from choiceset.generators import EnvelopeConfig, GeneratorConfig, generate_counterfactuals
from choiceset.tasks import Demonstration
from choiceset.tasks.toy import PointMass

ON = GeneratorConfig.from_dict({"envelope": {"enabled": True}})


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
    off = generate_counterfactuals(demo, model, 0, GeneratorConfig())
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


def test_discrete_interfaces_are_unchanged_and_off_is_the_default() -> None:
    model = _model(discrete=True)
    allowed = np.asarray(model.discrete_inputs)
    u = allowed[np.arange(model.horizon) % allowed.shape[0]]
    demo = Demonstration(np.zeros(2), u, model.rollout(u[None], np.zeros(2))[0])
    a = generate_counterfactuals(demo, model, 0, GeneratorConfig(), kinds=("noisy",))
    b = generate_counterfactuals(demo, model, 0, ON, kinds=("noisy",))
    np.testing.assert_array_equal(a.inputs, b.inputs)
    assert not GeneratorConfig().envelope.enabled
    assert GeneratorConfig().to_dict()["envelope"] == {"enabled": False}
    assert GeneratorConfig.from_dict(ON.to_dict()) == ON


def test_noise_never_gets_the_envelope() -> None:
    from choiceset.learners import LearnerConfig
    from choiceset.learners._builders import noise_alternatives

    model = _model()
    demo = _demo(model)
    base = noise_alternatives(demo, model, np.random.default_rng(0), LearnerConfig(), 12)
    cfg = LearnerConfig(generators={"envelope": {"enabled": True}})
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
