"""Response counterfactuals (``[generators.response]``): two-sided along the hypotheses,
model-only, deterministic, strict config."""

from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np
import pytest

from choiceset import ConfigError
from choiceset.generators import (
    GeneratorConfig,
    ResponseConfig,
    generate_counterfactuals,
    response_counterfactuals,
)
from choiceset.generators._response import _aim_evidence, fit_response, simulate_response
from choiceset.tasks import Demonstration
from choiceset.tasks.toy import PointMass, TanhMass

WEIGHTS = (0.25, 0.5, 0.75)  # hypotheses: reward w * x_final - effort


@dataclass
class Reach(PointMass):
    """PointMass with a known optimum: under ``(w, 0, -1)`` (``w x_final - sum |u|^2``) the
    best input is ``(w / 2, 0)`` at every step."""

    def plan(self, weights, context):
        w = np.asarray(weights, dtype=float)
        u = np.array([w[0], w[1]]) / (-2.0 * w[2])
        return np.clip(np.tile(u, (self.horizon, 1)), -self.bound, self.bound)


@dataclass
class TanhReach(TanhMass):
    def plan(self, weights, context):
        w = np.asarray(weights, dtype=float)
        return np.tile(np.arctanh(np.array([w[0], w[1]]) / (-2.0 * w[2])), (self.horizon, 1))


def _model(cls=Reach) -> PointMass:
    return cls(horizon=12, bound=1.0, hypotheses=np.array([[w, 0.0, -1.0] for w in WEIGHTS]))


def _limited_demo(model, aimed: int, gain: float, onset: int, seed: int = 0) -> Demonstration:
    """The limited person: from ``onset`` on, closes ``gain`` of the gap to the plan of
    hypothesis ``aimed`` per step, with a little execution noise."""
    ctx = np.zeros(2)
    T = model.horizon
    plan = model.plan(model.hypotheses[aimed], ctx)
    target = model.rollout(plan[None], ctx)[0]
    G = np.kron(np.vstack([np.zeros((1, T)), np.tril(np.ones((T, T)))]), np.eye(2))
    u = simulate_response(
        G,
        np.zeros(2 * (T + 1)),
        target[None],
        np.array([gain]),
        np.array([onset]),
        model.input_low,
        model.input_high,
    )[0]
    u = u + 0.002 * np.random.default_rng(seed).standard_normal(u.shape)
    return Demonstration(ctx, u, model.rollout(u[None], ctx)[0])


def test_fit_recovers_the_response_and_alternatives_lie_on_both_sides() -> None:
    model = _model()
    demo = _limited_demo(model, aimed=1, gain=0.3, onset=3)
    h, k, t0 = fit_response(demo, model, ResponseConfig(enabled=True))[:3]
    assert (h, t0) == (1, 3) and abs(k - 0.3) < 0.01
    out = response_counterfactuals(demo, model)
    assert len(out) == 2 and set(out.meta["param"]) == {0.0, 2.0}
    assert set(out.meta["generator"]) == {"response"}
    x_demo = demo.states[-1, 0]
    x_alt = out.states[:, -1, 0]
    lower = x_alt[out.meta["param"] == 0.0][0]
    upper = x_alt[out.meta["param"] == 2.0][0]
    assert lower < x_demo < upper  # less and more of what the person did: two-sided
    # the person's own noise is kept: the change from the demo is the noise-free response
    # difference, nearly the same for another noise draw of the same person (only the fitted
    # gain moves with the noise)
    resid = out.inputs - demo.inputs[None]
    other = _limited_demo(model, aimed=1, gain=0.3, onset=3, seed=1)
    np.testing.assert_allclose(
        response_counterfactuals(other, model).inputs - other.inputs[None],
        resid,
        atol=0.05 * np.abs(resid).max(),
    )
    # never faster than the person: nothing before the fitted onset
    assert np.all(resid[:, :3] == 0.0)
    # the demo's reward is its aimed hypothesis' best among the set; the others beat it
    # under their own reward (evidence both ways)
    F = np.vstack([model.features(demo.states[None], demo.context), out.features])
    r = F @ model.hypotheses.T  # (3, H): rows demo, h = 0, h = 2
    assert r[0, 1] >= r[1:, 1].max()
    assert r[1, 0] > r[0, 0] and r[2, 2] > r[0, 2]


def test_generate_counterfactuals_appends_response_rows_by_default_and_not_when_off() -> None:
    model = _model()
    demo = _limited_demo(model, aimed=1, gain=0.5, onset=1)
    off_cfg = GeneratorConfig.from_dict({"response": {"enabled": False}})
    off = generate_counterfactuals(demo, model, 0, off_cfg)
    assert "response" not in set(off.meta["generator"])
    on = generate_counterfactuals(demo, model, 0, GeneratorConfig(), kinds=("noisy",))
    gens = list(on.meta["generator"])
    assert gens.count("response") == 2 and gens[-1] == "response"
    assert GeneratorConfig().response.enabled
    # the dict form names the section (cache keys tell the two settings apart)
    assert GeneratorConfig().to_dict()["response"]["enabled"] is True
    assert off_cfg.to_dict()["response"]["enabled"] is False
    for cfg in (GeneratorConfig(), off_cfg):
        assert GeneratorConfig.from_dict(cfg.to_dict()) == cfg


PROTOCOL = frozenset(
    (
        "horizon input_dim state_dim context_dim feature_names hypotheses input_low "
        "input_high discrete_inputs rollout features linear_dynamics plan random_inputs"
    ).split()
)


class Guarded:
    """A model wrapper that fails on any attribute outside the TaskModel protocol (the
    optional ``plan_many`` is looked up and absent here)."""

    def __init__(self, inner) -> None:
        object.__setattr__(self, "_inner", inner)
        object.__setattr__(self, "touched", set())

    def __getattr__(self, name: str):
        if name == "plan_many":
            raise AttributeError(name)
        if name not in PROTOCOL:
            raise AssertionError(f"generator touched non-protocol attribute {name!r}")
        self.touched.add(name)
        return getattr(self._inner, name)


def test_touches_only_the_model_protocol() -> None:
    model = _model()
    demo = _limited_demo(model, aimed=1, gain=0.3, onset=3)
    guarded = Guarded(model)
    out = response_counterfactuals(demo, guarded)
    assert len(out) == 2
    assert {"plan", "hypotheses", "rollout", "linear_dynamics"} <= guarded.touched


def test_model_only_and_seed_deterministic() -> None:
    params = inspect.signature(response_counterfactuals).parameters
    assert list(params)[:2] == ["demo", "model"] and "human" not in params
    model = _model()
    demo = _limited_demo(model, aimed=2, gain=0.2, onset=2, seed=4)
    cfg = GeneratorConfig.from_dict({"response": {"enabled": True}})
    a = generate_counterfactuals(demo, model, 7, cfg)
    b = generate_counterfactuals(demo, model, 7, cfg)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    np.testing.assert_array_equal(a.features, b.features)
    assert np.all(np.isfinite(a.features)) and a.inputs.dtype == np.float64
    assert np.all(np.abs(a.inputs) <= model.bound)


def test_nonlinear_dynamics_use_the_jacobian_and_discrete_gets_nothing() -> None:
    model = _model(TanhReach)
    demo = _limited_demo(_model(), aimed=1, gain=0.4, onset=2)
    demo = Demonstration(
        demo.context,
        np.arctanh(demo.inputs),
        model.rollout(np.arctanh(demo.inputs)[None], demo.context)[0],
    )
    out = response_counterfactuals(demo, model)
    assert len(out) == 2
    x = out.states[:, -1, 0]
    assert x.min() < demo.states[-1, 0] < x.max()
    disc = Reach(horizon=12, discrete=True, hypotheses=_model().hypotheses)
    d = Demonstration(np.zeros(2), np.zeros((12, 2)), np.zeros((13, 2)))
    off = ResponseConfig(discrete=False)
    assert len(response_counterfactuals(d, disc, off)) == 0


@pytest.mark.parametrize(
    ("section", "match"),
    [
        ({"enabled": 1}, "response.enabled"),
        ({"gain_range": []}, "response.gain_range"),
        ({"gain_range": [0.5, 1.5]}, r"response.gain_range\[1\]"),
        ({"gain_range": [0.5, 0.5]}, "response.gain_range must be"),
        ({"gain_range": [0.1, 0.2, 0.3]}, "response.gain_range must be"),
        ({"gain_range": [0.0, 1.0]}, r"response.gain_range\[0\]"),
        ({"gain_range": "0.5"}, "response.gain_range"),
        ({"fd_step": -1.0}, "response.fd_step"),
        ({"min_evidence": -0.5}, "response.min_evidence must be >= 0"),
        ({"min_evidence": "2"}, "response.min_evidence must be a real number"),
        ({"min_evidence": float("nan")}, "response.min_evidence must be finite"),
        ({"gains": [0.5]}, "unknown key response.gains"),
    ],
)
def test_bad_config_is_refused_by_name(section, match) -> None:
    with pytest.raises(ConfigError, match=match):
        GeneratorConfig.from_dict({"response": section})


def test_ours_has_it_by_default_and_a_learner_config_turns_it_off() -> None:
    from choiceset.learners import learn

    model = _model()
    demos = [_limited_demo(model, aimed=2, gain=0.4, onset=2, seed=s) for s in range(3)]
    res = learn("ours", demos, model, 2.0, 0, {"ours_kinds": ["noisy"]})
    assert np.all(res.info.counts["response"] == 2)
    assert int(np.argmax(res.posterior.log_probs)) == 2  # the aimed hypothesis
    cfg = {"ours_kinds": ["noisy"], "generators": {"response": {"enabled": False}}}
    off = learn("ours", demos, model, 2.0, 0, cfg)
    assert "response" not in off.info.counts


def test_noise_never_gets_response_rows() -> None:
    """Noise is the noisy deformations only, whatever Ours' generator defaults are."""
    from choiceset.learners import learn

    model = _model()
    demos = [_limited_demo(model, aimed=2, gain=0.4, onset=2, seed=s) for s in range(2)]
    res = learn("noise", demos, model, 2.0, 0)
    assert set(res.info.counts) == {"demo", "noisy"}


def test_aim_evidence_is_the_profile_likelihood_ratio_with_an_ar1_correction() -> None:
    rng = np.random.default_rng(0)
    white = rng.standard_normal((400, 2))
    sse = np.array([3.0, 0.0, 8.0]) + float(np.sum(white**2))
    s2 = float(np.sum(white**2)) / (white.size - 3)
    ev = _aim_evidence(sse, white, n_params=3)
    # white residuals: the sample lag-1 autocorrelation is ~0, so the factor is ~1
    np.testing.assert_allclose(ev, np.array([3.0, 0.0, 8.0]) / (2 * s2), rtol=0.1)
    # residuals correlated in time carry less information: AR(1) with rho 0.8 -> ~1/9
    ar = np.zeros_like(white)
    for t in range(1, ar.shape[0]):
        ar[t] = 0.8 * ar[t - 1] + white[t]
    sse_ar = np.array([3.0, 0.0, 8.0]) + float(np.sum(ar**2))
    ev_ar = _aim_evidence(sse_ar, ar, n_params=3)
    s2_ar = float(np.sum(ar**2)) / (ar.size - 3)
    raw = np.array([3.0, 0.0, 8.0]) / (2 * s2_ar)
    np.testing.assert_allclose(ev_ar[[0, 2]] / raw[[0, 2]], 0.2 / 1.8, rtol=0.25)
    # a perfect fit rejects every worse aim outright, never the best
    perfect = _aim_evidence(np.array([0.0, 1e-3]), np.zeros((5, 2)), n_params=3)
    assert perfect[0] == 0.0 and np.isinf(perfect[1])


def test_rows_only_for_aims_the_demonstration_rejects() -> None:
    model = _model()
    demo = _limited_demo(model, aimed=1, gain=0.3, onset=3)
    fit = fit_response(demo, model, ResponseConfig(enabled=True))
    assert fit.aimed == 1 and fit.evidence[1] == 0.0 and np.all(fit.evidence[[0, 2]] > 0)
    cut = float(fit.evidence[[0, 2]].min())
    for threshold in (0.0, cut, np.nextafter(cut, np.inf)):
        cfg = GeneratorConfig.from_dict(
            {"response": {"min_evidence": float(threshold)}, "envelope": {"enabled": False}}
        )
        out = generate_counterfactuals(demo, model, 0, cfg, kinds=("noisy",))
        rows = set(out.meta["param"][out.meta["generator"] == "response"])
        assert rows == {float(h) for h in (0, 2) if fit.evidence[h] >= threshold}
    # 0: every other hypothesis gets a row (the sets of 0.2); above both: none
    assert len(rows) == 1
    # a noisier person gives less evidence per hypothesis (the gap is measured in noise)
    noisy = _limited_demo(model, aimed=1, gain=0.3, onset=3)
    noisy = Demonstration(
        noisy.context,
        noisy.inputs + 0.2 * np.random.default_rng(3).standard_normal(noisy.inputs.shape),
        noisy.states,
    )
    noisy = Demonstration(
        noisy.context, noisy.inputs, model.rollout(noisy.inputs[None], noisy.context)[0]
    )
    assert fit_response(noisy, model, ResponseConfig()).evidence.max() < fit.evidence.max()


def test_the_true_aim_is_rarely_rejected_when_the_model_is_the_persons() -> None:
    """Lavaworld's simulated person is a causal tracker of the family the fit assumes: with
    the aim drawn uniformly, a 2-nat threshold must reject the aim the person really had in
    few demonstrations (a likelihood-ratio bound of one parameter: about 5 %), while still
    rejecting most other hypotheses. Tolerance: 3 binomial standard errors."""
    from choiceset import tasks

    task = tasks.make("lavaworld-v0")
    m, hu = task.model, task.human
    H = m.hypotheses.shape[0]
    rng = np.random.default_rng(0)
    cfg = ResponseConfig(min_evidence=2.0)
    rejected_true, rejected_other, n = 0, 0, 0
    for c in task.sample_contexts(30, rng):
        eps = hu.params.noise_std * rng.standard_normal((1, m.horizon, 2))
        runs = hu.policy(c, hu.optimal_states(c), np.repeat(eps, H, axis=0))
        if not np.any(np.abs(runs[-1] - runs[0]) > 1e-12):
            continue  # the lava never seen: the aim is not identifiable, every run the same
        aimed = int(rng.integers(H))
        u = runs[aimed]
        ev = fit_response(Demonstration(c, u, m.rollout(u[None], c)[0]), m, cfg).evidence
        rejected_true += bool(ev[aimed] >= cfg.min_evidence)
        rejected_other += int(np.sum(np.delete(ev, aimed) >= cfg.min_evidence))
        n += 1
    assert n >= 20
    p = 0.05
    assert rejected_true / n <= p + 3 * np.sqrt(p * (1 - p) / n)
    assert rejected_other / (n * (H - 1)) >= 0.5


def test_the_input_pinvs_are_the_per_step_pseudo_inverses_bit_for_bit():
    """``_input_pinvs`` takes every step's ``pinv(B_t)`` in one stacked call: the same numbers
    as one call per step, with the steps whose input moves nothing marked."""
    from choiceset.generators._response import _input_pinvs

    rng = np.random.default_rng(1)
    T, d, m = 9, 5, 2
    Gb = rng.standard_normal((T + 1, d, T, m))
    Gb[4, :, 3, :] = 0.0  # B_3 moves nothing
    Gb[7, :, 6, 1] = 0.0  # B_6 has rank 1
    P, moves = _input_pinvs(Gb)
    for t in range(T):
        B = Gb[t + 1, :, t, :]
        assert moves[t] == bool(np.any(B))
        if moves[t]:
            np.testing.assert_array_equal(P[t], np.linalg.pinv(B))
        else:
            np.testing.assert_array_equal(P[t], 0.0)
