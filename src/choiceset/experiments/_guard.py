"""The fixed-answer guard (private): every claim about Ours recomputed with Ours replaced by a
learner that always gives one fixed answer.

A claim that such a learner can pass does not measure inference: it measures which hypothesis
the truth happened to be. The guard is computed from a run's own rows, so every report shows
it for the spec that was run. For each task setting and each fixed answer ``k`` (each
hypothesis in turn; in Lavaworld the grid's largest lava weight is one of them) the rows of
Ours are replaced by the rows of a learner whose belief is ``1 - EPS`` on hypothesis ``k`` at
every beta and ``EPS`` spread over the others, with every score computed from that belief as
for a real learner (belief in the truth and its log, entropy, MAP and MAP hit, risk against
Ideal); the kind's own claims are then computed again and the claims about Ours that the
fixed answer *passes* are listed. A guard row that passes a claim is a defect of the claim set
(or of a setting that does not permute the truth).

Kinds of work provide the guard through :meth:`Kind.guard`; this module holds what they
share: :data:`GUARD_COLUMNS`, :data:`EPS`, :func:`constant_scores` and :func:`guard_rows`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

#: Probability a fixed answer leaves to the hypotheses it does not name (spread evenly).
EPS = 1e-6

#: Columns of a guard table: one row per (kind, task, setting, fixed answer).
GUARD_COLUMNS = (
    "kind",
    "task",
    "setting",
    "answer",
    "claims_tested",
    "claims_passed",
    "passed",
    "detail",
)


def constant_belief(k: int, n_h: int) -> np.ndarray:
    """The belief of the fixed answer ``k`` over ``n_h`` hypotheses (float64, sums to 1)."""
    if n_h < 2 or not 0 <= k < n_h:
        raise ValueError(f"fixed answer {k} needs 0 <= k < n_hypotheses = {n_h} (and n >= 2)")
    p = np.full(n_h, EPS / (n_h - 1), dtype=np.float64)
    p[k] = 1.0 - EPS
    return p


def constant_scores(ours: Any, k: int) -> Any:
    """Rows of the fixed answer ``k`` made from Ours' rows (a pandas DataFrame with
    ``n_hypotheses`` and ``true_index`` or ``truth``): the same units, betas and truths, the
    scores of the belief :func:`constant_belief` and the risk against Ideal's entropy of the
    same row (``risk`` of Ours is its entropy minus Ideal's, so Ideal's is recovered from it)."""
    out = ours.copy()
    n_h = out["n_hypotheses"].to_numpy(np.int64)
    truth = out["true_index" if "true_index" in out.columns else "truth"].to_numpy(np.int64)
    hit = truth == k
    wrong = np.log(EPS / np.maximum(n_h - 1, 1))
    log_true = np.where(hit, math.log1p(-EPS), wrong)
    # the entropy of constant_belief(k, n): 1 - EPS on k, EPS / (n - 1) on the n - 1 others
    entropy = -(1.0 - EPS) * math.log1p(-EPS) - EPS * wrong
    if "risk" in out.columns and "entropy" in out.columns:
        ideal = out["entropy"].astype(np.float64) - out["risk"].astype(np.float64)
        out["risk"] = entropy - ideal.to_numpy(np.float64)
    cols = {
        "belief_true": np.exp(log_true),
        "log_belief_true": log_true,
        "log_belief": log_true,
        "entropy": entropy,
        "map_index": np.full(len(out), k, dtype=np.int64),
        "map_correct": hit,
        "map_hit": hit.astype(np.float64),
    }
    for c, v in cols.items():
        if c in out.columns or c in ("belief_true", "log_belief", "entropy", "map_hit"):
            out[c] = v
    return out


def guard_rows(
    kind: str,
    groups: Iterable[tuple[str, str, Any, Iterable[Any]]],
    claims_fn: Callable[[Any], Any],
    about_ours: Callable[[str], bool],
    method: str = "ours",
    note: str = "",
    compared: tuple[str, ...] = ("noise", "birl", "ideal"),
    answer_rows: Callable[[Any, Any], Any] | None = None,
) -> list[dict[str, Any]]:
    """Guard rows of one kind: for each ``(task, setting, rows, answers)`` group, the rows with
    ``method``'s rows replaced by each fixed answer's (``answer_rows(ours, k)``, by default
    :func:`constant_scores`), the kind's ``claims_fn`` on them, and the claims
    (``about_ours(claim text)``) each answer passes. Only the rows of the learners the claims
    compare with (``compared``) are kept beside. An answer is an index, or ``(index,
    anything)`` for a maker that needs more (the index is what the guard table shows)."""
    make = answer_rows or constant_scores
    out = []
    for task, setting, rows, answers in groups:
        if answer_rows is None and (
            "n_hypotheses" not in rows or not ({"true_index", "truth"} & set(rows.columns))
        ):
            continue  # rows that do not say which hypothesis was the truth: nothing to guard
        is_a = (rows["method"] == method).to_numpy(bool)
        if not is_a.any():
            continue
        ours = rows[is_a]
        others = rows[~is_a & rows["method"].isin(compared).to_numpy(bool)]
        import pandas as pd

        for k in answers:
            table = pd.concat([others, make(ours, k)], ignore_index=True)
            claims = claims_fn(table)
            mine = claims[[about_ours(str(c)) for c in claims["claim"]]]
            tested = mine[mine["verdict"].isin(("reproduced", "not reproduced"))]
            passed = tested[tested["verdict"] == "reproduced"]
            out.append(
                {
                    "kind": kind,
                    "task": task,
                    "setting": setting,
                    "answer": int(k[0] if isinstance(k, tuple) else k),
                    "claims_tested": len(tested),
                    "claims_passed": len(passed),
                    "passed": "; ".join(str(c) for c in passed["claim"]),
                    "detail": note,
                }
            )
    return out


def guard_frame(rows: list[dict[str, Any]]) -> Any:
    """A guard table (pandas DataFrame with :data:`GUARD_COLUMNS`)."""
    import pandas as pd

    return pd.DataFrame(rows, columns=list(GUARD_COLUMNS))


def compute_guard(table: Any, alpha: float = 0.05) -> Any:
    """The fixed-answer guard of a results table: every kind's :meth:`Kind.guard` on its own
    rows, concatenated (an empty table with :data:`GUARD_COLUMNS` when no kind has one)."""
    from ._kinds import split_rows

    return guard_of_parts(split_rows(table), alpha)


def guard_of_parts(parts: dict[str, Any], alpha: float = 0.05) -> Any:
    """:func:`compute_guard` of a results table already split by kind."""
    import pandas as pd

    from ._kinds import kind_frames

    frames = kind_frames(parts, "guard", alpha)
    if not frames:
        return guard_frame([])
    return frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)


def fixed_answer_baseline(
    ours: Any,
    answers: Iterable[Any],
    make: Callable[[Any, Any], Any],
    metric: str,
    direction: int,
    unit: str,
    alpha: float,
    label: Callable[[Any], str] = str,
) -> str | None:
    """Whether Ours beats every fixed answer on ``metric``: ``None`` when it does, else why
    not (with the numbers).

    For each answer, ``make(ours, answer)`` gives that answer's rows (the same units, betas and
    truths) and its score is the mean of ``metric`` over them: a number fixed by the truths
    the units have, not a random quantity (a fixed answer ignores the data). The best of
    them (``direction`` +1: the highest, -1: the lowest) is the bar: Ours' per-unit means of
    ``metric`` (over the rows' betas) minus the bar are tested by the claims' own test
    (:func:`~choiceset.experiments._claims.paired_stats` and the verdict test of ``metric``,
    :func:`~choiceset.experiments._claims.verdict_test`, at ``alpha``, the effect's sign
    ``direction``). A fixed answer never scores above the best one, so a claim that requires
    this cannot be passed by a fixed answer (the guard's rows)."""
    from ._claims import paired_stats, verdict, verdict_p, verdict_test

    mine = ours.groupby(unit)[metric].mean()
    scores = [(float(make(ours, k).groupby(unit)[metric].mean().mean()), k) for k in answers]
    if not scores:
        return None
    bar, best = max(scores, key=lambda x: direction * x[0])
    d = (mine.dropna() - bar).to_numpy(np.float64)
    s = paired_stats(direction * d)
    test = verdict_test(metric)
    if verdict(s, +1, alpha, test) == "reproduced":
        return None
    p = verdict_p(s, test)
    return (
        f"but Ours does not beat the best fixed answer ({label(best)}) on {metric}: "
        f"{bar:.3f} against Ours' {float(mine.mean()):.3f}, mean over {d.size} units "
        f"({'t-test' if test == 'mean' else 'Wilcoxon'} p = {p:.2g}); a claim a fixed answer "
        "could pass does not show inference"
    )
