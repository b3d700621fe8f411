"""A memo of each demonstration's alternatives (``alternatives_memo``): learning from the
first demonstrations as they come and then from all of them gives the numbers of one call
at the end, and the last call computes only the new demonstration's set."""

from __future__ import annotations

import numpy as np
import pytest

import choiceset.tasks as tasks
from choiceset.learners import alternatives_memo, learn
from choiceset.tasks import Demonstration


def _demos(task_id: str, n: int) -> tuple[object, list[Demonstration]]:
    task = tasks.make(task_id)
    model = task.model
    ctxs = task.sample_contexts(n, np.random.default_rng(0))
    demos = []
    for j, c in enumerate(ctxs):
        u = model.random_inputs(1, c, np.random.default_rng(10 + j))
        demos.append(Demonstration(c, u[0], model.rollout(u, c)[0]))
    return model, demos


def _rng() -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(7, spawn_key=(1, 2)))


@pytest.mark.parametrize(
    ("task_id", "learner"),
    [
        ("lavaworld-v0", "ours"),
        ("lavaworld-v0", "noise"),
        ("lavaworld-v0", "birl"),
        ("cartpole-v0", "ours"),
    ],
)
def test_incremental_learning_gives_the_numbers_of_one_call(task_id, learner):
    model, demos = _demos(task_id, 3)
    once = learn(learner, demos, model, 1.0, _rng())
    memo: dict = {}
    with alternatives_memo(memo):
        for i in range(1, len(demos)):  # as the demonstrations come in
            learn(learner, demos[:i], model, 1.0, _rng())
        assert len(memo) == len(demos) - 1
        last = learn(learner, demos, model, 1.0, _rng())
    assert len(memo) == len(demos)
    np.testing.assert_array_equal(last.posterior.probs, once.posterior.probs)
    np.testing.assert_array_equal(last.choice_sets.features, once.choice_sets.features)
    np.testing.assert_array_equal(last.choice_sets.offsets, once.choice_sets.offsets)


def test_the_memo_tells_demonstrations_and_streams_apart():
    model, demos = _demos("lavaworld-v0", 2)
    memo: dict = {}
    with alternatives_memo(memo):
        learn("ours", demos, model, 1.0, _rng())
        learn("ours", demos, model, 1.0, np.random.default_rng(99))  # another stream
        learn("ours", demos[::-1], model, 1.0, _rng())  # other demonstrations at each index
        learn("noise", demos, model, 1.0, _rng())  # another learner
    assert len(memo) == 8
    plain = learn("ours", demos[::-1], model, 1.0, _rng())
    with alternatives_memo(memo):
        again = learn("ours", demos[::-1], model, 1.0, _rng())
    np.testing.assert_array_equal(again.posterior.probs, plain.posterior.probs)
