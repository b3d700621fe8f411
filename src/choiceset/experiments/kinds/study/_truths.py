"""The participant's truth permuted in a study entry (private): parsing ``truths``, the
number of hypotheses of a task and the pooling of study rows over (truth, participant) units.

The design is the simulation kind's (``truths = "all"`` or a list of hypothesis indices on a
``[[tasks]]`` entry); kinds do not import each other, so the few helpers live here too."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

#: ``truths = "all"``: every hypothesis of the task.
ALL_TRUTHS = "all"

#: Column of the truth a study row was simulated with, where the entry sweeps it.
TRUTH_COLUMN = "truth"

#: (truth, participant) units of a swept entry: ``truth * UNIT_STRIDE + participant``.
UNIT_STRIDE = 1_000_000


def parse_truths(src: str, where: str, raw: Any, params: dict[str, Any]) -> str | tuple[int, ...]:
    """``"all"`` or a tuple of distinct non-negative hypothesis indices (one-line errors that
    name ``<where>.truths``)."""
    from ..._checks import err, integer

    key = f"{where}.truths"
    if "truth" in params:
        raise err(src, key, f"conflicts with {where}.params.truth; give one of them")
    if raw == ALL_TRUTHS:
        return ALL_TRUTHS
    if not isinstance(raw, list) or not raw:
        raise err(src, key, f'must be "all" or a non-empty list of hypothesis indices, got {raw!r}')
    out = tuple(integer(src, f"{key}[{i}]", v, 0) for i, v in enumerate(raw))
    if len(set(out)) != len(out):
        raise err(src, key, "contains duplicate indices")
    return out


_N_HYPOTHESES: dict[tuple[str, str], int] = {}


def n_hypotheses(task_id: str, params: dict[str, Any]) -> int:
    """Number of hypotheses of ``make(task_id, **params)`` (cached per process)."""
    from ....tasks import make

    key = (task_id, json.dumps(params, sort_keys=True))
    if key not in _N_HYPOTHESES:
        _N_HYPOTHESES[key] = int(np.shape(make(task_id, **params).model.hypotheses)[0])
    return _N_HYPOTHESES[key]


def check_truths(
    src: str, where: str, task_id: str, params: dict[str, Any], truths: str | tuple[int, ...]
) -> None:
    """Every swept truth is a hypothesis of the task, which accepts ``truth=`` (nothing to
    check while the task cannot be made here, e.g. its extra is missing)."""
    from ..._checks import check_task_params, err, task_unavailable

    if task_unavailable(task_id) is not None:
        return
    n_h = n_hypotheses(task_id, params)
    indices: tuple[int, ...] = tuple(range(n_h)) if isinstance(truths, str) else truths
    for i, h in enumerate(indices):
        if h >= n_h:
            raise err(src, f"{where}.truths[{i}]", f"{h} is out of range for {n_h} hypotheses")
    check_task_params(src, where, task_id, {**params, "truth": indices[0]})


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
