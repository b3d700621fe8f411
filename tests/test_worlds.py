"""Generated worlds: deterministic per seed, honest (the robot's model does not depend on the
person), the person's limitation shows in their runs, Ideal recovers the truth, and the
benchmark's rows and summary."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from choiceset import ConfigError, tasks
from choiceset.worlds import (
    LIMITATIONS,
    BenchmarkConfig,
    Limitation,
    WorldHuman,
    benchmark,
    make_world,
    summarize,
    world_rows,
)
from choiceset.worlds._world import _draw

MODEL_ARRAYS = ("a", "b", "c", "points", "widths", "hypotheses", "offsets", "scales")


def _same_model(m1, m2):
    for name in MODEL_ARRAYS:
        np.testing.assert_array_equal(getattr(m1, name), getattr(m2, name))
    assert m1.kinds == m2.kinds and m1.horizon == m2.horizon
    assert m1.feature_scale == m2.feature_scale


def test_a_world_is_a_pure_function_of_its_seed():
    fresh = _draw.__wrapped__  # bypass the cache: draw the world twice from scratch
    a, b = fresh(3, 0, None), fresh(3, 0, None)
    _same_model(a.model, b.model)
    assert a.limitation.kind == b.limitation.kind and a.true_index == b.true_index
    np.testing.assert_array_equal(a.limitation.mixing, b.limitation.mixing)
    other = fresh(3, 1, None)
    assert not np.array_equal(other.model.a, a.model.a) or other.model.a.shape != a.model.a.shape
    t1, t2 = make_world(world=3), tasks.make("world-v0", world=3, seed=0)
    ctx = t1.sample_contexts(2, np.random.default_rng(0))[1]
    np.testing.assert_array_equal(
        t1.human.choice_set(ctx, np.random.default_rng(4)),
        t2.human.choice_set(ctx, np.random.default_rng(4)),
    )


def test_worlds_vary_and_are_not_one_parameter_families():
    draws = [_draw(w, 0, None) for w in range(16)]
    assert len({d.limitation.kind for d in draws}) >= 5
    assert len({(d.model.position_dim, d.model.input_dim) for d in draws}) >= 3
    for d in draws:
        h = d.model.hypotheses
        np.testing.assert_allclose(np.linalg.norm(h, axis=1), 1.0, rtol=1e-12)
        assert 4 <= h.shape[0] <= 8
        cos = h @ h.T - 2 * np.eye(h.shape[0])
        assert cos.max() <= np.cos(np.deg2rad(35)) + 1e-12  # distinct directions
        assert np.linalg.matrix_rank(h) >= min(3, h.shape[1])  # not a line of rewards
        rho = np.max(np.abs(np.linalg.eigvals(d.model.a)))
        assert rho < 1.0  # stable dynamics
        assert 0 <= d.true_index < h.shape[0]


@pytest.mark.parametrize("kind", LIMITATIONS)
def test_the_robot_model_does_not_depend_on_the_person(kind):
    """Honesty: the limitation and the truth live in the person; the model is the same."""
    base = make_world(world=5)
    task = make_world(world=5, limitation=kind, truth=0)
    _same_model(base.model, task.model)
    assert task.human.limitation.kind == kind and task.true_index == 0
    for v in vars(task.model).values():
        assert not isinstance(v, Limitation | WorldHuman)


def _runs(kind, world=5):
    task = make_world(world=world, limitation=kind)
    ctx = task.sample_contexts(1, np.random.default_rng(1))[0]
    return task, task.human.choice_set(ctx, np.random.default_rng(2))


def test_the_limitation_shows_in_the_persons_runs():
    sd = 5 * 0.03  # five standard deviations of the base execution noise
    task, u = _runs("narrowed")
    unused = np.flatnonzero(task.human.limitation.mixing.sum(axis=1) == 0)
    assert unused.size >= 1 and np.all(np.abs(u[..., unused]) <= sd)
    task, u = _runs("effort")
    assert np.all(np.abs(u) <= task.human.limitation.cap + sd)
    task, u = _runs("delay")
    hold = task.human.limitation.hold
    blocks = u[:, : (u.shape[1] // hold) * hold].reshape(u.shape[0], -1, hold, u.shape[2])
    assert np.all(np.abs(blocks - blocks[:, :, :1]) <= 2 * sd)
    task, u = _runs("coupled")
    mix = task.human.limitation.mixing
    proj = mix @ np.linalg.pinv(mix)
    resid = u - u @ proj.T  # off the joystick's span: only noise (and clipping)
    assert np.quantile(np.abs(resid), 0.99) <= 2 * sd
    task, u = _runs("noise")
    robot = task.model.plan_many(
        task.model.hypotheses, task.sample_contexts(1, np.random.default_rng(1))[0]
    )
    assert task.human.limitation.noise >= 0.2 and robot.shape[1:] == u.shape[1:]


def test_world_params_and_errors():
    t = tasks.make("world-intended-v0", world=2, seed=7, truth=1)
    assert t.params == {"world": 2, "seed": 7, "demonstrator": "intended", "truth": 1}
    assert t.true_index == 1 and t.id == "world-intended-v0"
    assert tasks.make(t.id, **t.params).true_index == 1
    for bad in (dict(world=-1), dict(seed=1.5), dict(limitation="blind"), dict(truth=99)):
        with pytest.raises(ConfigError):
            make_world(**bad)
    with pytest.raises(ConfigError):
        tasks.make("world-intended-v0", demonstrator="boltzmann")


def test_ideal_recovers_the_truth_at_high_beta_on_generated_worlds():
    """Statistical: over 10 worlds (the first ten, not picked), Ideal's MAP is the truth at
    beta 16 in at least 7. In the measured benchmark (100 worlds, docs/worlds.md) Ideal's MAP
    hit rate at beta 16 is 0.93; even at a rate of 0.9, P(hits <= 6 of 10) = 0.013."""
    cfg = BenchmarkConfig(("ideal",), (16.0,), 4, ("intended",), seed=0)
    rows = [r for w in range(10) for r in world_rows(w, cfg)]
    hits = sum(r["map_hit"] for r in rows)
    assert hits >= 7, [(r["world"], r["limitation"], r["map_hit"]) for r in rows]
    assert all(math.isfinite(r["log_belief"]) for r in rows)


def test_benchmark_rows_do_not_depend_on_jobs():
    kw = dict(learners=("ideal", "birl-optima"), rationalities=(4.0,), n_demos=2, seed=0)
    one = benchmark(2, jobs=1, first_world=8, **kw)
    two = benchmark(2, jobs=2, first_world=8, **kw)
    pd.testing.assert_frame_equal(one.table, two.table)
    assert set(one.table["world"]) == {8, 9} and set(one.table["person"]) == {
        "boltzmann",
        "intended",
    }
    assert one.table["log_belief"].notna().all()


def test_summarize_closed_form():
    rows = []
    # world 0: ours right and confident; world 1: ours wrong and more confident than ideal
    for w, (lo, ln, li, hit_o, ent_o) in enumerate(
        [(-0.1, -1.0, -0.2, 1.0, 0.1), (-3.0, -1.0, -0.5, 0.0, 0.2)]
    ):
        for m, lb, hit, ent in (
            ("ours", lo, hit_o, ent_o),
            ("noise", ln, 0.0, 1.5),
            ("ideal", li, 1.0, 0.5),
        ):
            rows.append(
                dict(
                    world=w,
                    person="intended",
                    rationality=4.0,
                    method=m,
                    log_belief=lb,
                    belief_true=math.exp(lb),
                    map_hit=hit,
                    entropy=ent,
                    risk=ent - 0.5,
                    n_hypotheses=4,
                    repetition=0,
                )
            )
    s = summarize(pd.DataFrame(rows)).set_index("method")
    assert s.loc["ours", "mean_log_belief"] == pytest.approx((-0.1 - 3.0) / 2)
    assert s.loc["ours", "prior_log_belief"] == pytest.approx(-math.log(4))
    assert s.loc["ours", "beats_noise"] == 0.5 and s.loc["ours", "beats_ideal"] == 0.5
    assert s.loc["noise", "beats_ours"] == 0.5 and s.loc["ideal", "beats_noise"] == 1.0
    assert s.loc["ours", "confidently_wrong"] == 0.5 and s.loc["noise", "confidently_wrong"] == 0.0
    share = (math.exp(-0.1) + math.exp(-3.0)) / (math.exp(-0.2) + math.exp(-0.5))
    assert s.loc["ours", "share_of_ideal"] == pytest.approx(share)
    assert s.loc["ours", "map_hit"] == 0.5 and s.loc["ours", "n_worlds"] == 2
    # a tie within TIE_NATS is half a win
    tied = pd.DataFrame(rows).assign(
        log_belief=lambda t: np.where(t["method"] == "noise", t["log_belief"], t["log_belief"])
    )
    tied.loc[tied["method"] == "ours", "log_belief"] = (
        tied.loc[tied["method"] == "ideal", "log_belief"].to_numpy() + 1e-6
    )
    assert summarize(tied).set_index("method").loc["ours", "beats_ideal"] == 0.5
    with pytest.raises(ConfigError, match="lacks columns"):
        summarize(pd.DataFrame({"world": [0]}))


def test_benchmark_config_is_checked():
    for bad in (
        dict(people=("robot",)),
        dict(learners=()),
        dict(n_demos=0),
        dict(rationalities=()),
    ):
        with pytest.raises(ConfigError):
            BenchmarkConfig(**bad)
    with pytest.raises(ConfigError, match="unknown"):
        BenchmarkConfig.from_dict({"worlds": 3})
    assert BenchmarkConfig.from_dict(BenchmarkConfig().to_dict()) == BenchmarkConfig()


def test_kept_plans_are_the_searched_ones_and_callers_cannot_change_them():
    model = make_world(world=3, seed=0).model
    ctx = np.zeros(model.position_dim)
    hyps = np.asarray(model.hypotheses)
    first = model.plan_many(hyps, ctx)
    first[:] = 9.0  # a caller's array, not the kept one
    again = model.plan_many(hyps, ctx)
    fresh = make_world(world=3, seed=0).model.plan_many(hyps, ctx)
    assert np.array_equal(again, fresh) and np.abs(again).max() <= 1.0
    one = model.plan(hyps[1], ctx)
    assert np.array_equal(one, make_world(world=3, seed=0).model.plan(hyps[1], ctx))


def test_rollouts_are_row_by_row_and_match_the_impulse_responses():
    """A world's rollout is one matrix-vector product per row: each row's states are those of
    rolling it out alone (any batch), and they are the sum over the impulse responses
    ``x_t = A^t s_0 + sum_s A^(t-1-s) B u_s + drift_t`` (the einsum of the definition)."""
    model = make_world(world=3).model
    rng = np.random.default_rng(0)
    u = rng.uniform(-1.0, 1.0, (7, model.horizon, model.input_dim))
    ctx = rng.standard_normal(model.position_dim)
    x = model.rollout(u, ctx)
    for b in range(u.shape[0]):
        np.testing.assert_array_equal(model.rollout(u[b : b + 1], ctx)[0], x[b])
    s0 = np.concatenate([ctx, np.zeros(model.input_dim)])
    ref = (
        np.einsum("tij,j->ti", model._pow, s0)[None]
        + np.einsum("tsim,bsm->bti", model._imp, u)
        + model._drift
    )
    np.testing.assert_allclose(x, ref, rtol=0, atol=1e-12)
    # a prefix (the person's limited lookahead plans over fewer steps)
    n = model.horizon // 2
    part = model._roll(np.tile(s0, (u.shape[0], 1)), u[:, :n])
    np.testing.assert_allclose(part, x[:, : n + 1], rtol=0, atol=1e-12)
    # no rows, and a zero-step prefix
    assert model.rollout(u[:0], ctx).shape == (0, model.horizon + 1, model.state_dim)
    np.testing.assert_array_equal(model._roll(s0[None], u[:1, :0])[:, 0], x[:1, 0])
