"""Test plugin: learners that always answer one fixed hypothesis.

The cell kind ``"repetition+constants"`` runs the simulation's own repetition cell and adds,
for every hypothesis ``k`` of the task, the rows of a learner ``const-k`` whose belief is
``1 - EPS`` on hypothesis ``k`` at every beta (``EPS`` spread over the others), and the rows of
``const-max``: the same for the hypothesis with the largest weights (the largest norm; in
Lavaworld the largest lava weight). Every score is computed from that belief exactly as for a
real learner (belief in the truth, its log, entropy, MAP and MAP hit, risk against Ideal,
posterior-mean weights), so the claims see a learner with a constant answer.
"""

from __future__ import annotations

import math

import numpy as np

from choiceset.experiments import register_cell_kind
from choiceset.experiments.kinds.simulation._section import repetition_cell

EPS = 1e-6


def constant_answer(k: int, n_h: int) -> np.ndarray:
    p = np.full(n_h, EPS / (n_h - 1), dtype=np.float64)
    p[k] = 1.0 - EPS
    return p


def constant_rows(rows: list[dict], hypotheses: np.ndarray, k: int, name: str) -> list[dict]:
    n_h = hypotheses.shape[0]
    p = constant_answer(k, n_h)
    entropy = float(-(p * np.log(p)).sum())
    mean_w = p @ hypotheses
    ideal = {r["rationality"]: r["entropy"] for r in rows if r["method"] == "ideal"}
    out = []
    for r in rows:
        if r["method"] != "ours":
            continue
        t = int(r["true_index"])
        row = dict(r)
        row.update(
            method=name,
            belief_true=float(p[t]),
            log_belief_true=math.log(p[t]),
            log_belief=math.log(p[t]),
            entropy=entropy,
            map_index=k,
            map_correct=k == t,
            map_hit=1.0 if k == t else 0.0,
            alt_stats="",
            birl_size_belief="",
        )
        if r["rationality"] in ideal:
            row["risk"] = entropy - ideal[r["rationality"]]
        for f, w in enumerate(mean_w):
            row[f"mean_w{f}"] = float(w)
        out.append(row)
    return out


def repetition_with_constants(cell: dict) -> tuple[list[dict], dict[str, float]]:
    from choiceset.tasks import make

    rows, timings = repetition_cell(cell)
    hyps = np.asarray(make(cell["task"], **cell["task_params"]).model.hypotheses, np.float64)
    extra = []
    for k in range(hyps.shape[0]):
        extra += constant_rows(rows, hyps, k, f"const-{k}")
    largest = int(np.argmax(np.linalg.norm(hyps, axis=1)))
    extra += constant_rows(rows, hyps, largest, "const-max")
    return rows + extra, timings


register_cell_kind("repetition+constants", repetition_with_constants)
