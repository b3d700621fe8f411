"""Parts side by side in forked processes (``choiceset._parallel``): the same numbers as one
after the other, for a learner's demonstrations and for ``choiceset learn``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from choiceset import learners, save_demonstrations
from choiceset._parallel import current_demo_jobs, demo_jobs, run_parts
from choiceset.cli import main
from choiceset.tasks import Demonstration, make


def _demos(task, n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for c in task.sample_contexts(n, rng):
        u = task.human.demonstrate(c, 1.0, rng)
        out.append(Demonstration(c, u, task.model.rollout(u[None], c)[0]))
    return out


def test_demo_jobs_is_scoped_and_nests():
    assert current_demo_jobs() == 1
    with demo_jobs(2):
        assert current_demo_jobs() == 2
        with demo_jobs(1):
            assert current_demo_jobs() == 1
        assert current_demo_jobs() == 2
    assert current_demo_jobs() == 1


@pytest.mark.parametrize("name", ["ours", "noise", "birl"])
def test_a_learner_gives_the_same_sets_with_its_demonstrations_in_two_processes(name):
    task = make("lavaworld-v0")
    demos = _demos(task, 4)
    one = learners.learn(name, demos, task.model, 2.0, 7)
    with demo_jobs(2):
        two = learners.learn(name, demos, task.model, 2.0, 7)
    np.testing.assert_array_equal(one.choice_sets.features, two.choice_sets.features)
    np.testing.assert_array_equal(one.choice_sets.sizes, two.choice_sets.sizes)
    np.testing.assert_array_equal(one.posterior.log_probs, two.posterior.log_probs)


def test_no_pool_within_a_part():
    # a part that itself asks for parts gets them computed in its own process
    inner = lambda: run_parts([lambda: 1, lambda: 2], jobs=2)  # noqa: E731
    assert run_parts([inner, lambda: 3], jobs=2) == [[1, 2], 3]


def test_learn_jobs_one_and_two_write_the_same_summary(tmp_path, capsys):
    task = make("cartpole-v0")
    path = tmp_path / "d.npz"
    save_demonstrations(path, _demos(task, 3), task_id="cartpole-v0")
    for j in ("1", "2"):
        try:
            main(["learn", str(path), "-l", "ours", "-o", str(tmp_path / j), "--jobs", j])
        except SystemExit as exc:
            assert not exc.code, capsys.readouterr()
    a = json.loads((tmp_path / "1" / "summary.json").read_text())
    b = json.loads((tmp_path / "2" / "summary.json").read_text())
    assert a["probabilities"] == b["probabilities"] and a["map_index"] == b["map_index"]
