"""The participant's truth permuted in a study entry (private): parsing ``truths``, the
number of hypotheses of a task and the pooling of study rows over (truth, participant) units.

The design is the simulation kind's (``truths = "all"`` or a list of hypothesis indices on a
``[[tasks]]`` entry); parsing and checking ``truths`` are the core's
(``choiceset.experiments._checks``: ``parse_truths``, ``check_truths``, ``n_hypotheses``)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

#: Column of the truth a study row was simulated with, where the entry sweeps it.
TRUTH_COLUMN = "truth"

#: (truth, participant) units of a swept entry: ``truth * UNIT_STRIDE + participant``.
UNIT_STRIDE = 1_000_000


def pool_study_truths(study: Any) -> Any:
    """Study rows with the truth taken out of ``task_params`` where the entry sweeps it, a
    ``truth`` column, ``truth_permuted`` and ``repetition`` made the (truth, participant)
    unit. Without a ``truth`` column (no entry sweeps it) the rows are returned unchanged;
    rows of unswept entries keep their unit (the participant) and ``truth_permuted`` False."""
    if not len(study) or "task_params" not in study.columns or TRUTH_COLUMN not in study.columns:
        return study
    params: list[Any] = [
        json.loads(p) if isinstance(p, str) and p else (p if isinstance(p, dict) else {})
        for p in study["task_params"]
    ]
    permuted = np.asarray([isinstance(p, dict) and "truth" in p for p in params])
    out = study.copy()
    out["task_params"] = [
        json.dumps(
            {k: v for k, v in p.items() if k != "truth"}, sort_keys=True, separators=(",", ":")
        )
        if keep
        else raw
        for p, keep, raw in zip(params, permuted, study["task_params"], strict=True)
    ]
    truth = out[TRUTH_COLUMN].fillna(-1).to_numpy().astype(np.int64)
    part = out["participant"].to_numpy().astype(np.int64)
    out["repetition"] = np.where(permuted, truth * UNIT_STRIDE + part, part)
    out[TRUTH_COLUMN] = truth
    out["truth_permuted"] = permuted
    return out
