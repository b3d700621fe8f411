"""``choiceset study check``: simulated participants through a study's learning (private).

Each simulated participant is the task's own simulated person (``task.human``, the one the
experiments use) demonstrating in the study's demonstration contexts at the study's
rationality; participant ``n`` gets the learner order a real participant ``n`` would get. Their
demonstrations go through exactly the server's learning (:meth:`StudyRuntime.learn`: the
learners, the replay plans, the check of the replays and the study's ``on_indistinguishable``),
so the report says how often a real study would show a participant two robots that look the
same. Seeds: demonstrations ``SeedSequence(seed, spawn_key=(participant, task))``.
"""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .._errors import ChoiceSetError, ConfigError
from ._assign import assigned_order
from ._config import StudyConfig
from ._runtime import StudyRuntime

__all__ = ["check_study", "format_check", "hypothesis_separations", "smoke_participant"]


def simulated_demonstrations(
    rt: StudyRuntime, task: int, participant: int, seed: int
) -> list[dict[str, Any]]:
    """The demonstrations simulated participant ``participant`` records in ``task``."""
    t = rt.tasks[task]
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(participant, task)))
    out = []
    for ctx in t.contexts:
        u = np.asarray(t.task.human.demonstrate(ctx, rt.config.rationality, rng))
        u = rt.check_inputs(task, u)
        out.append({"context": ctx, "inputs": u, "states": rt.rollout(task, u, ctx)})
    return out


def _json(value: Any) -> None:
    json.dumps(value, allow_nan=False)  # what the server would answer (ValueError if not JSON)


def smoke_participant(cfg: StudyConfig, *, seed: int = 0) -> float:
    """One simulated participant end to end, as the server runs it: every demonstration's
    scene and recording, every task's learning, replays, their scenes and traces, each as the
    JSON the server sends. A study that would fail for a participant raises ConfigError (one
    line naming the task); returns the seconds it took."""
    t0 = time.perf_counter()
    rt = StudyRuntime(cfg)
    n = len(cfg.learners)
    i = 0
    try:
        for i in range(len(cfg.tasks)):
            _json(rt.scene(i, rt.tasks[i].practice_context))
            demos = simulated_demonstrations(rt, i, 0, seed)
            for d in demos:
                _json(rt.scene(i, d["context"]))
                _json({"states": d["states"].tolist(), **rt.trace(i, d["states"])})
            rows, check = rt.learn(i, 0, list(assigned_order(0, n)), demos)
            _json(check)
            for r in rows:
                for rp in r["replays"]:
                    _json(rt.scene(i, np.asarray(rp["context"])))
                    _json({"states": rp["states"], **rt.trace(i, rp["states"])})
    except ChoiceSetError as exc:
        raise ConfigError(
            f"{cfg.source}: a simulated participant fails in task {i} ({cfg.tasks[i].id}): {exc}"
        ) from None
    except (ValueError, ArithmeticError, MemoryError, OverflowError) as exc:
        raise ConfigError(
            f"{cfg.source}: a simulated participant fails in task {i} ({cfg.tasks[i].id}): "
            f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
        ) from None
    return time.perf_counter() - t0


def hypothesis_separations(rt: StudyRuntime, task: int) -> dict[str, Any]:
    """The separations (as in the replay check) between the robot's optima for every pair of
    the task's hypotheses in its replay contexts: how far apart any two learned robots can be
    when each learner's weights are one hypothesis."""
    hyp = np.asarray(rt.model(task).hypotheses, dtype=np.float64)
    plans = [rt._plan(task, h) for h in hyp]
    idx = list(itertools.combinations(range(len(hyp)), 2))
    d = [rt.separation(task, plans[a], plans[b]) for a, b in idx]
    pairs = [{"hypotheses": [a, b], "distance": x} for (a, b), x in zip(idx, d, strict=True)]
    return {
        "pairs": pairs,
        "min": float(min(d)) if d else None,
        "max": float(max(d)) if d else None,
        "below_threshold": int(sum(x < rt.config.replay.threshold for x in d)),
    }


def hypothesis_line(rt: StudyRuntime, task: int) -> str:
    h = hypothesis_separations(rt, task)
    n = len(h["pairs"])
    return (
        f"  task {task} {rt.config.tasks[task].id}: the optima of its "
        f"{len(rt.model(task).hypotheses)} hypotheses in the replay contexts are "
        f"{h['min']:.3f} to {h['max']:.3f} of the view apart; {h['below_threshold']} of {n} "
        f"pairs below the threshold {rt.config.replay.threshold:g}"
    )


def check_study(
    cfg: StudyConfig,
    participants: int = 20,
    *,
    seed: int = 0,
    echo: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run ``participants`` simulated participants through every task's learning; the report
    (JSON-ready) gives, per task and over the study, the share of participants whose robots
    were all distinguishable, each pair's indistinguishable share and median separation."""
    if isinstance(participants, bool) or not isinstance(participants, int) or participants < 1:
        raise ConfigError(f"participants must be an integer >= 1, got {participants!r}")
    rt = StudyRuntime(cfg)
    n_learners = len(cfg.learners)
    flagged = np.zeros((participants, len(cfg.tasks)), dtype=bool)
    flagged_first = np.zeros_like(flagged)
    tasks = []
    t_start = time.perf_counter()
    for i, t in enumerate(cfg.tasks):
        pair_d: dict[tuple[str, str], list[float]] = {
            (cfg.learners[a].name, cfg.learners[b].name): []
            for a, b in itertools.combinations(range(n_learners), 2)
        }
        redraws = 0
        t0 = time.perf_counter()
        for n in range(participants):
            demos = simulated_demonstrations(rt, i, n, seed)
            _, check = rt.learn(i, n, list(assigned_order(n, n_learners)), demos)
            flagged[n, i] = check["indistinguishable"]
            flagged_first[n, i] = check["indistinguishable_first"]
            redraws += check["redraws"]
            for q in check["pairs"]:
                a_, b_ = sorted(q["learners"], key=[e.name for e in cfg.learners].index)
                key = (a_, b_)
                pair_d[key].append(q["distance"])
        thr = cfg.replay.threshold
        row = {
            "task": i,
            "task_id": t.id,
            "distinguishable_share": float(1.0 - flagged[:, i].mean()),
            "distinguishable_share_before_redraw": float(1.0 - flagged_first[:, i].mean()),
            "redraws": redraws,
            "pairs": [
                {
                    "learners": list(k),
                    "indistinguishable_share": float(np.mean(np.asarray(v) < thr)),
                    "median_distance": float(np.median(v)),
                    "min_distance": float(np.min(v)),
                }
                for k, v in pair_d.items()
            ],
            "seconds": time.perf_counter() - t0,
            "hypotheses": hypothesis_separations(rt, i),
        }
        tasks.append(row)
        if echo is not None:
            echo(_task_line(row))
    return {
        "study": cfg.source,
        "participants": participants,
        "seed": seed,
        "threshold": cfg.replay.threshold,
        "posterior": cfg.replay.posterior,
        "on_indistinguishable": cfg.replay.on_indistinguishable,
        "distinguishable_share": float(1.0 - flagged.any(axis=1).mean()),
        "distinguishable_share_before_redraw": float(1.0 - flagged_first.any(axis=1).mean()),
        "tasks": tasks,
        "seconds": time.perf_counter() - t_start,
    }


def _task_line(row: dict[str, Any]) -> str:
    pairs = ", ".join(
        f"{'/'.join(p['learners'])} {100 * p['indistinguishable_share']:.0f}% "
        f"(median {p['median_distance']:.3f})"
        for p in row["pairs"]
    )
    return (
        f"  task {row['task']} {row['task_id']}: all robots distinguishable for "
        f"{100 * row['distinguishable_share']:.0f}% of participants "
        f"({100 * row['distinguishable_share_before_redraw']:.0f}% before redraws, "
        f"{row['redraws']} redraws); indistinguishable pairs: {pairs}"
    )


def format_check(report: dict[str, Any]) -> str:
    """The report's last line: the study's distinguishable share and the threshold used."""
    return (
        f"{report['study']}: {report['participants']} simulated participants: all robots "
        f"distinguishable in every task for {100 * report['distinguishable_share']:.0f}% "
        f"(before redraws {100 * report['distinguishable_share_before_redraw']:.0f}%; "
        f"threshold {report['threshold']:g} of the view, replays from the posterior "
        f"{report['posterior']}, on_indistinguishable = {report['on_indistinguishable']})"
    )
