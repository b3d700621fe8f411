"""Speed-ups keep the numbers: small cells of the shipped tasks give the rows recorded before
them (tests/golden/cells.json; Lander's own recording is checked in test_lander.py)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from choiceset import learners

GOLDEN = json.loads((Path(__file__).parent / "golden" / "cells.json").read_text())


@pytest.mark.parametrize("task_id", sorted(GOLDEN))
def test_a_small_cell_gives_the_recorded_rows(task_id):
    res = learners.run_repetition(
        task_id,
        learners=["ours", "noise", "birl", "ideal", "ours-robust"],
        rationalities=[0.0, 0.5, 1.0],
        n_demos=2,
        repetition=1,
        seed=3,
    )
    assert json.loads(json.dumps(res.rows)) == GOLDEN[task_id]


def test_lavaworld_plans_are_kept_and_handed_out_as_copies():
    from choiceset.tasks import make

    m = make("lavaworld-v0").model
    ctx = m.sample_contexts(1, 0)[0]
    w = m.hypotheses[2]
    first = m.plan(w, ctx)
    first[0] = 99.0  # the caller's copy; the kept plan is untouched
    again = m.plan(w, ctx)
    fresh = make("lavaworld-v0").model.plan(w, ctx)
    assert (again == fresh).all() and not (again == first).all()
