"""Every learner with the truth permuted: per-truth and truth-averaged proper scores.

For each task the person's true reward is set to EVERY hypothesis in turn (Lavaworld:
``true_lava_weight`` over ``lava_weights``; Cartpole: ``true_hypothesis`` over 0..3) and
:func:`choiceset.learners.run_repetition` is run for a few repetitions. Per (task, truth,
learner, beta) it reports, from the rows ``run_repetition`` returns:

- ``belief``: mean posterior probability of the truth;
- ``logb``: mean log posterior probability of the truth (floored at log 1e-300), to compare
  with the flat prior's log(1/H);
- ``map``: MAP hit rate (the posterior's mode is the truth);
- ``ent``: mean entropy of the posterior (nats; the prior's is log H);

and the same averaged over the truths (each truth weighted equally). A learner that always
answers one fixed hypothesis scores chance (1/H) on ``map`` averaged over truths.

Generator designs (``--design``) are the named configurations of :data:`DESIGNS`; the
ablation in docs/generators.md is this script run once per design.

Run::

    PYTHONPATH=src python benchmarks/bench_truths.py --tasks lavaworld-v0 \
        lavaworld-intended-v0 cartpole-v0 cartpole-intended-v0 --reps 4 --betas 0.5 1 2 5

Results go to ``benchmarks/results/truths-<design>.json`` (or ``--out``);
``--summarise FILE ...`` prints the ablation table of docs/generators.md from such files.
BLAS threads are pinned to 1 unless already set (as in the other benchmarks).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from choiceset import learners  # noqa: E402

#: Truth parameter of each task: (task_params key, values).
TRUTHS: dict[str, tuple[str, tuple[Any, ...]]] = {
    "lavaworld-v0": ("true_lava_weight", (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)),
    "lavaworld-intended-v0": ("true_lava_weight", (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)),
    "cartpole-v0": ("true_hypothesis", (0, 1, 2, 3)),
    "cartpole-intended-v0": ("true_hypothesis", (0, 1, 2, 3)),
    "lander-v0": ("truth", (0, 1, 2)),
    "lander-intended-v0": ("truth", (0, 1, 2)),
    "swarm-v0": ("truth", (0, 1, 2)),
    "swarm-intended-v0": ("truth", (0, 1, 2)),
}

#: Named generator designs (``learner_config`` dicts) compared in the ablation; ``default`` is
#: the library's default learner config.
_OFF = {"response": {"enabled": False}, "envelope": {"enabled": False}}
#: The designs measured before 0.3 had no envelope.
_NO_ENV = {"envelope": {"enabled": False}}

DESIGNS: dict[str, dict[str, Any] | None] = {
    # the library's default (``mirror.keep_noise = true``, no mirrors, the response rows,
    # every row within the demonstration's input envelope)
    "default": None,
    # the default of 0.2: without the envelope
    "no-envelope": {"generators": {**_NO_ENV}},
    # response rows only for aims the demonstration rejects by >= 2 nats
    "aim-evidence": {"generators": {"response": {"min_evidence": 2.0}, **_NO_ENV}},
    # every counterfactual within the demonstration's input envelope (the default since 0.3;
    # the name of the saved truths-envelope.json / worlds-envelope)
    "envelope": {"generators": {"envelope": {"enabled": True}}},
    # the default before the response rows (``keep_noise = true`` only): the saved
    # ``truths-keep-noise.json`` / the earlier ``truths-default.json``
    "keep-noise": {"generators": {**_OFF}},
    # the paper's sets: sparse / consistent counterfactuals as Eq. 5 / 6 solve them
    "one-sided": {"generators": {"mirror": {"keep_noise": False}, **_OFF}},
    # two-sided: every sparse / consistent counterfactual also reflected through the demo
    "mirror": {
        "generators": {"mirror": {"of": ["sparse", "consistent"], "keep_noise": False}, **_OFF}
    },
    "mirror-keep-noise": {"generators": {"mirror": {"of": ["sparse", "consistent"]}, **_OFF}},
    "mirror-quarter-keep-noise": {
        "generators": {"mirror": {"of": ["sparse", "consistent"], "step": 0.25}, **_OFF}
    },
    # two-sided: the demo's smooth intent done 0.5 .. 1.5 times as strongly
    "scaled": {"generators": {"mirror": {"gains": [0.5, 0.75, 1.25, 1.5]}, **_OFF}},
    # Ours' noisy deformations with the smooth (order 3) shape instead of white
    "keep-noise-smooth": {"generators": {"noisy": {"order": 3}, **_OFF}},
    # two-sided within the person's limitation: every other hypothesis' plan passed through
    # the response (onset, gain) fitted to the demonstration, its execution noise kept (the
    # library's default since 0.2; the name of the saved truths-response+default.json)
    "response+default": {"generators": {"response": {"enabled": True}, **_NO_ENV}},
    # discrete interfaces: the robot's decisions for every other hypothesis on the person's
    # own decision clock, with the demonstration's slips
    "discrete-response": {"generators": {"response": {"discrete": True}}},
    # 0.3's sets: no discrete response rows (the default since 0.4)
    "no-discrete-response": {"generators": {"response": {"discrete": False}}},
    # the same, a row only for hypotheses the decisions reject as the aim by 2 nats
    "discrete-response-evidence": {
        "generators": {"response": {"discrete": True, "min_evidence": 2.0}}
    },
    # the same with only the noisy deformations besides (no sparse / consistent rows)
    "response": {
        "ours_kinds": ["noisy"],
        "generators": {"response": {"enabled": True}, **_NO_ENV},
    },
}

LOG_FLOOR = math.log(1e-300)


def _measure(
    task: str,
    reps: int,
    betas: list[float],
    n_demos: int,
    names: list[str],
    design: str,
    seed: int,
    params: dict[str, Any] | None = None,
) -> dict[str, Any]:
    key, values = TRUTHS[task]
    cfg = DESIGNS[design]
    per_truth: dict[str, Any] = {}
    t0 = time.perf_counter()
    for v in values:
        acc: dict[tuple[str, float], list[dict[str, float]]] = {}
        for r in range(reps):
            res = learners.run_repetition(
                task,
                task_params={**(params or {}), key: v},
                learners=names,
                rationalities=betas,
                n_demos=n_demos,
                repetition=r,
                seed=seed,
                learner_config=cfg,
            )
            for row in res.rows:
                lb = row["log_belief_true"]
                lb = LOG_FLOOR if lb is None or not math.isfinite(lb) else max(lb, LOG_FLOOR)
                acc.setdefault((row["method"], float(row["rationality"])), []).append(
                    {
                        "belief": float(row["belief_true"]),
                        "logb": float(lb),
                        "map": float(bool(row["map_correct"])),
                        "ent": float(row["entropy"]),
                        "n_hyp": float(row["n_hypotheses"]),
                    }
                )
        per_truth[str(v)] = {
            f"{m}@{b:g}": {s: float(np.mean([x[s] for x in xs])) for s in xs[0]}
            for (m, b), xs in acc.items()
        }
    avg: dict[str, dict[str, float]] = {}
    for cell in next(iter(per_truth.values())):
        avg[cell] = {
            s: float(np.mean([per_truth[t][cell][s] for t in per_truth]))
            for s in per_truth[next(iter(per_truth))][cell]
        }
    return {
        "truth_key": key,
        "truths": [str(v) for v in values],
        "per_truth": per_truth,
        "averaged": avg,
        "seconds": time.perf_counter() - t0,
    }


def _table(task: str, out: dict[str, Any], names: list[str], betas: list[float]) -> str:
    lines = []
    H = None
    for t in out["truths"]:
        rows = out["per_truth"][t]
        H = int(next(iter(rows.values()))["n_hyp"])
    lines.append(
        f"## {task}  (H = {H}, chance MAP = {1 / H:.3f}, prior log belief = {-math.log(H):.3f})"
    )
    head = "truth".ljust(7) + "".join(
        f"{m + '@' + format(b, 'g'):>26}" for m in names for b in [betas[-1]]
    )
    lines.append("per truth at top beta, belief / logb / map / ent")
    lines.append(head)
    for t in out["truths"]:
        cells = out["per_truth"][t]
        s = t.ljust(7)
        for m in names:
            c = cells[f"{m}@{betas[-1]:g}"]
            s += f"   {c['belief']:.3f} {c['logb']:7.2f} {c['map']:.2f} {c['ent']:.2f}"
        lines.append(s)
    lines.append("averaged over truths: belief / logb / map / ent")
    lines.append("beta".ljust(7) + "".join(f"{m:>26}" for m in names))
    for b in betas:
        s = f"{b:<7g}"
        for m in names:
            c = out["averaged"][f"{m}@{b:g}"]
            s += f"   {c['belief']:.3f} {c['logb']:7.2f} {c['map']:.2f} {c['ent']:.2f}"
        lines.append(s)
    return "\n".join(lines)


def summarise(paths: list[str], learner: str = "ours") -> str:
    """Markdown: one row per (design, task), ``learner``'s truth-averaged belief / log belief
    / MAP hit rate at every beta of the result files ``paths`` (``truths-<design>.json``)."""
    out = []
    for p in paths:
        res = json.loads(Path(p).read_text())
        betas = res["betas"]
        if not out:
            out.append("| design | task | " + " | ".join(f"beta {b:g}" for b in betas) + " |")
            out.append("|---" * (2 + len(betas)) + "|")
        for task, t in sorted(res["tasks"].items(), key=lambda kv: (kv[0][:4] != "lava", kv[0])):
            cells = []
            for b in betas:
                c = t["averaged"][f"{learner}@{b:g}"]
                cells.append(f"{c['belief']:.2f} / {c['logb']:.2f} / {c['map']:.2f}")
            label = Path(p).stem.removeprefix("truths-")  # the file names the design
            out.append(f"| {label} | {task} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def _task_params(text: str) -> dict[str, Any]:
    try:
        params = json.loads(text)
    except json.JSONDecodeError as err:
        raise SystemExit(f"--task-params is not JSON: {err}") from None
    if not isinstance(params, dict):
        raise SystemExit("--task-params must be a JSON object of task parameters")
    return params


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=["lavaworld-v0", "lavaworld-intended-v0"])
    ap.add_argument("--reps", type=int, default=4)
    ap.add_argument("--betas", type=float, nargs="+", default=[0.5, 1.0, 2.0, 5.0])
    ap.add_argument("--n-demos", type=int, default=10)
    ap.add_argument("--learners", nargs="+", default=["ours", "noise", "birl", "ideal"])
    ap.add_argument("--design", default="default", choices=sorted(DESIGNS))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--task-params", default="{}", help='JSON task parameters, e.g. {"reaction_steps": 3}'
    )
    ap.add_argument("--out", default=None)
    ap.add_argument(
        "--summarise", nargs="+", default=None, help="result files: print the ablation table"
    )
    a = ap.parse_args()
    if a.summarise:
        for name in a.learners:
            print(f"{name}: truth-averaged belief / log belief / MAP hit rate")
            print(summarise(a.summarise, name))
        return
    results: dict[str, Any] = {
        "design": a.design,
        "learner_config": DESIGNS[a.design],
        "reps": a.reps,
        "betas": a.betas,
        "n_demos": a.n_demos,
        "seed": a.seed,
        "task_params": _task_params(a.task_params),
        "tasks": {},
    }
    for task in a.tasks:
        out = _measure(
            task, a.reps, a.betas, a.n_demos, a.learners, a.design, a.seed, results["task_params"]
        )
        results["tasks"][task] = out
        print(_table(task, out, a.learners, a.betas), flush=True)
        print(f"({out['seconds']:.0f} s)\n", flush=True)
    path = Path(a.out or Path(__file__).parent / "results" / f"truths-{a.design}.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(results, indent=1, sort_keys=True) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
