"""Exports of a study's data (private): tables as CSV and Parquet, demonstrations as the
project's demonstration files (``choiceset.save_demonstrations``, one per participant and task).

Files (``export_study``):

* ``participants.csv|.parquet``: participant, seq, learner_order (learner names, shown order),
  created, finished (Unix seconds), indistinguishable (some pair of their robots was, in some
  task, after any redraws), excluded (left out of the statistics: ``on_indistinguishable =
  "exclude"``).
* ``checks.csv|.parquet``: one row per participant, task and pair of learners: distance (the
  separation of their replays over the view's extent), threshold, indistinguishable, action,
  redraws, indistinguishable_first (before any redraw).
* ``attempts.csv|.parquet``: every recorded attempt at a demonstration (redos included):
  participant, task, idx, attempt, used (the one kept as the demonstration), device, created,
  inputs (JSON).
* ``answers.csv|.parquet``: participant, seq, task, task_id, learner, label, position (0-based
  rank in the participant's order), scale, value (1..points; jsPsych's 0-based answer + 1).
* ``comments.csv``: participant, task, learner, label, text.
* ``learned.csv|.parquet``: participant, task, learner, position, weights and probs (JSON
  lists), plan_source (``mean`` or ``draw``), plan_draw, plan_weights (the weights the replay
  was planned for), seconds (learning and planning time).
* CSV files are spreadsheet-safe: a text cell starting with ``= + - @``, a tab or a carriage
  return (a formula to a spreadsheet program) is written with a single quote in front; the
  Parquet files keep the text exactly as it was given.
* ``demonstrations/<participant>_task<i>.npz``: ``load_demonstrations`` reads them back.
* ``statistics.json`` and ``ratings.png``/``.svg``: :func:`choiceset.study.analyse` and the
  Fig.-5-like plot.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ._config import StudyConfig
from ._db import StudyDB

__all__ = ["answers_frame", "csv_text", "export_study", "spreadsheet_safe", "statistics"]


def _labels(cfg: StudyConfig) -> dict[str, str]:
    return {e.name: e.label for e in cfg.learners}


def answers_frame(db: StudyDB, cfg: StudyConfig, pid: str | None = None) -> pd.DataFrame:
    seqs = {p["id"]: p["seq"] for p in db.participants()}
    labels = _labels(cfg)
    rows = [
        {
            "participant": a["participant"],
            "seq": seqs.get(a["participant"]),
            "task": a["task"],
            "task_id": cfg.tasks[a["task"]].id,
            "learner": a["learner"],
            "label": labels.get(a["learner"], a["learner"]),
            "position": a["position"],
            "scale": a["scale"],
            "value": a["value"],
        }
        for a in db.answers(pid)
    ]
    cols = ["participant", "seq", "task", "task_id", "learner", "label", "position", "scale"]
    return pd.DataFrame(rows, columns=[*cols, "value"])


def excluded(db: StudyDB) -> set[str]:
    """Participants left out of the statistics (a check excluded them)."""
    return {c["participant"] for c in db.checks() if c["excluded"]}


def analysed_frame(db: StudyDB, cfg: StudyConfig) -> pd.DataFrame:
    """The answers the statistics use: learners by their labels, excluded participants out."""
    df = answers_frame(db, cfg)
    df = df[~df["participant"].isin(excluded(db))]
    return df.assign(learner=df["label"])


def statistics(db: StudyDB, cfg: StudyConfig) -> dict[str, Any]:
    """:func:`analyse` of the study's answers, learners by their labels (participants that a
    check excluded are left out and listed)."""
    from ._stats import analyse

    df = analysed_frame(db, cfg)
    labels, scales = [e.label for e in cfg.learners], [s.name for s in cfg.scales]
    out = analyse(df, labels, scales)
    out["participants"] = len(db.participants())
    out["excluded"] = sorted(excluded(db))
    if len(cfg.tasks) > 1:  # the pooled analysis averages over tasks; each task on its own
        out["by_task"] = [
            {"task": i, "task_id": t.id, **analyse(df[df["task"] == i], labels, scales)}
            for i, t in enumerate(cfg.tasks)
        ]
    return out


def ratings_figure(db: StudyDB, cfg: StudyConfig) -> Any:
    from ._stats import figure

    df = analysed_frame(db, cfg)
    return figure(df, [e.label for e in cfg.learners], [s.name for s in cfg.scales], cfg.points)


def tables(db: StudyDB, cfg: StudyConfig) -> dict[str, pd.DataFrame]:
    names = [e.name for e in cfg.learners]
    labels = _labels(cfg)
    checks = db.checks()
    flagged = {c["participant"] for c in checks if c["indistinguishable"]}
    out_ = excluded(db)
    parts = pd.DataFrame(
        [
            {
                "participant": p["id"],
                "seq": p["seq"],
                "learner_order": json.dumps([names[i] for i in p["learner_order"]]),
                "created": p["created"],
                "finished": p["finished"],
                "indistinguishable": p["id"] in flagged,
                "excluded": p["id"] in out_,
            }
            for p in db.participants()
        ],
        columns=[
            "participant",
            "seq",
            "learner_order",
            "created",
            "finished",
            "indistinguishable",
            "excluded",
        ],
    )
    check_cols = [
        "participant",
        "task",
        "learner_a",
        "learner_b",
        "distance",
        "threshold",
        "indistinguishable",
        "action",
        "redraws",
        "indistinguishable_first",
    ]
    check_rows = pd.DataFrame(
        [
            {
                "participant": c["participant"],
                "task": c["task"],
                "learner_a": q["learners"][0],
                "learner_b": q["learners"][1],
                "distance": q["distance"],
                "threshold": c["threshold"],
                "indistinguishable": q["indistinguishable"],
                "action": c["action"],
                "redraws": c["redraws"],
                "indistinguishable_first": c["indistinguishable_first"],
            }
            for c in checks
            for q in c["pairs"]
        ],
        columns=check_cols,
    )
    attempt_cols = ["participant", "task", "idx", "attempt", "used", "device", "created"]
    attempts = pd.DataFrame(
        [
            {**{k: a[k] for k in attempt_cols}, "inputs": json.dumps(a["inputs"])}
            for a in db.attempts()
        ],
        columns=[*attempt_cols, "inputs"],
    )
    comments = pd.DataFrame(
        [{**c, "label": labels.get(c["learner"], c["learner"])} for c in db.comments()],
        columns=["participant", "task", "learner", "label", "text", "created"],
    )
    learned = pd.DataFrame(
        [
            {
                "participant": r["participant"],
                "task": r["task"],
                "learner": r["learner"],
                "position": r["position"],
                "weights": json.dumps(r["weights"]),
                "probs": json.dumps(r["probs"]),
                "plan_source": r["plan"].get("source", "mean"),
                "plan_draw": r["plan"].get("draw"),
                "plan_weights": json.dumps(r["plan"].get("weights", r["weights"])),
                "seconds": r["seconds"],
            }
            for r in db.learned()
        ],
        columns=[
            "participant",
            "task",
            "learner",
            "position",
            "weights",
            "probs",
            "plan_source",
            "plan_draw",
            "plan_weights",
            "seconds",
        ],
    )
    return {
        "participants": parts,
        "answers": answers_frame(db, cfg),
        "comments": comments,
        "learned": learned,
        "checks": check_rows,
        "attempts": attempts,
    }


def export_demonstrations(db: StudyDB, cfg: StudyConfig, folder: Path) -> list[Path]:
    """One demonstration file per (participant, task) with at least one demonstration."""
    from .._demofile import save_demonstrations
    from ..tasks import Demonstration

    folder.mkdir(parents=True, exist_ok=True)
    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for d in db.demonstrations():
        groups.setdefault((d["participant"], d["task"]), []).append(d)
    paths = []
    for (pid, task), ds in sorted(groups.items()):
        path = folder / f"{pid}_task{task}.npz"
        save_demonstrations(
            path,
            [Demonstration(d["context"], d["inputs"], d["states"]) for d in ds],
            task_id=cfg.tasks[task].id,
            task_params=cfg.tasks[task].params,
            info={
                "participant": pid,
                "study": cfg.title,
                "task_index": task,
                "devices": [d["device"] for d in ds],
                "recorded": [d["created"] for d in ds],
                "tool": "choiceset study",
            },
            overwrite=True,
        )
        paths.append(path)
    return paths


#: A text cell starting with one of these is a formula to a spreadsheet program.
FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def spreadsheet_safe(value: Any) -> Any:
    """A text cell a spreadsheet program shows as text: one starting with ``= + - @``, a tab or
    a carriage return gets a single quote in front (CSV formula injection); others unchanged."""
    if isinstance(value, str) and value.startswith(FORMULA_START):
        return "'" + value
    return value


def csv_text(df: pd.DataFrame) -> str:
    """``df`` as CSV with every text cell :func:`spreadsheet_safe` (numbers stay numbers)."""
    safe = df.copy()
    for col in safe.columns:
        kind = safe[col]
        if pd.api.types.is_object_dtype(kind) or pd.api.types.is_string_dtype(kind):
            safe[col] = kind.astype(object).map(spreadsheet_safe)
    return str(safe.to_csv(index=False))


def export_study(db: StudyDB, cfg: StudyConfig, out: str | Path) -> list[Path]:
    """Write every export (see the module doc) into folder ``out``; returns the files."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, df in tables(db, cfg).items():
        p = folder / f"{name}.csv"
        p.write_text(csv_text(df), encoding="utf-8")
        written.append(p)
        if name != "comments":
            q = folder / f"{name}.parquet"
            df.to_parquet(q, index=False)
            written.append(q)
    written += export_demonstrations(db, cfg, folder / "demonstrations")
    stats = folder / "statistics.json"
    stats.write_text(json.dumps(statistics(db, cfg), indent=2, default=_json_default))
    written.append(stats)
    fig = ratings_figure(db, cfg)
    for ext in ("png", "svg"):
        p = folder / f"ratings.{ext}"
        fig.savefig(p)
        written.append(p)
    return written


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
