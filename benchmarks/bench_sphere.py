"""Sphere posteriors of the simulated user study: method "grid" vs HMC (the former auto choice)
vs the paper's MH, against a brute-force quadrature.

The posteriors are the full-spec study's (``paper-full.toml``): for each task and participant
the demonstrations of :func:`choiceset.experiments.kinds.study._study.participant_session` and each
learner's choice sets from :func:`choiceset.learners._continuous.build_choice_sets`, exactly
as the study cell builds them (theta on the unit sphere, k = 3 for the arm tasks, 2 for
Lavaworld, beta = the study's learner rationality). Per posterior:

* ``hmc``: what ``"auto"`` chose for these posteriors before ``"grid"`` existed (64 chains,
  default warm-up 300, ``--hmc-draws`` draws per chain; ``paper-full.toml`` asks for 1000);
* ``grid``: ``method="grid"`` at the study's ``[sampler_options.auto]`` (64 chains x 1000);
* ``mh``: the paper's Metropolis-Hastings (one chain, 10,000 draws after 2,000 warm-up);
* the reference: posterior mean by an equal-area Fibonacci rule on ``--reference`` directions
  (equally spaced angles for k = 2; chunked), with its error estimated as the difference to
  the rule on a quarter of them.

Reported: wall seconds of ``sample_posterior`` (diagnostics included), min bulk ESS, max R-hat,
max |mean - reference| and whether every coordinate is within 3 MCSE (plus the reference's
error), the grid's cells and estimated efficiency, the acceptance rate. Never asserts on time.

    python benchmarks/bench_sphere.py                      # 3 arm tasks x p0-2 + Lavaworld p0
    python benchmarks/bench_sphere.py --tasks arm-constraint-v0 --participants 0 --hmc-draws 1000
    python benchmarks/bench_sphere.py --quick                  # participant 0, short HMC

Writes benchmarks/results/sphere.json (``--out``).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import choiceset as cs  # noqa: E402
from choiceset.experiments import load_spec  # noqa: E402
from choiceset.experiments.kinds.study._study import (  # noqa: E402
    _keyed,
    expand_study_cells,
    participant_session,
)
from choiceset.learners._builders import demo_features, resolve_generator_config  # noqa: E402
from choiceset.learners._config import LearnerConfig  # noqa: E402
from choiceset.learners._continuous import build_choice_sets, continuous_learner  # noqa: E402

TASKS = ("arm-constraint-v0", "arm-precision-v0", "arm-coupling-v0", "lavaworld-v0")


def posteriors(tasks: list[str], participants: list[int], learners: list[str]):
    """(name, demo features, ChoiceSets, beta) of the full-spec study cells."""
    spec = load_spec("paper-full")
    for cell in expand_study_cells(spec, tasks):
        if cell["participant"] not in participants:
            continue
        if cell["task"].startswith("lavaworld") and cell["participant"] != participants[0]:
            continue  # one Lavaworld participant
        ses = participant_session(cell)
        model = ses.task.model
        cfg = LearnerConfig.from_dict(dict(cell["learner_config"] or {}))
        if cell["generators"]:
            cfg = replace(cfg, generators=cell["generators"])
        cfg = replace(cfg, generators=resolve_generator_config(cfg))
        feats = demo_features(list(ses.demos), model)
        for name in cell["learners"]:
            if name not in learners:
                continue
            lr = continuous_learner(name)
            lss = _keyed(ses.root, 3, *lr.stream)
            sets, _, _ = build_choice_sets(
                name, list(ses.demos), model, np.random.default_rng(_keyed(lss, 0)), cfg, human=None
            )
            yield (
                f"{cell['task']} p{cell['participant']} {name}",
                feats,
                sets,
                float(cell["learner_rationality"]),
            )


def fibonacci(n: int, k: int = 3) -> np.ndarray:
    """n equal-area directions on S^(k-1): the Fibonacci lattice (k = 3) or equally spaced
    angles (k = 2, the periodic trapezoid rule)."""
    if k == 2:
        a = 2 * np.pi * (np.arange(n) + 0.5) / n
        return np.column_stack([np.cos(a), np.sin(a)])
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5**0.5) * i
    return np.column_stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)])


def reference(ld: cs.LogDensity, n: int) -> tuple[np.ndarray, np.ndarray, float]:
    """Posterior mean by the Fibonacci rule on n and n / 4 directions; their difference."""
    t0 = time.perf_counter()
    means = []
    for m in (n, n // 4):
        u = fibonacci(m, ld.dim)
        ll = np.concatenate([ld.log_likelihood(u[a : a + 50_000]) for a in range(0, m, 50_000)])
        w = np.exp(ll - ll.max())
        means.append((w @ u) / w.sum())
    return means[0], np.abs(means[0] - means[1]), time.perf_counter() - t0


def run(method: str, feats, sets, beta: float, hmc_draws: int) -> tuple[object, float]:
    kw: dict = {"num_chains": 64, "num_samples": 1000}
    if method == "hmc":
        kw["num_samples"] = hmc_draws
    if method == "mh":
        kw = {"num_samples": 10_000, "warmup": 2_000}
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = cs.sample_posterior(
            feats, sets, beta, prior=cs.SpherePrior(feats.shape[1]), method=method, rng=1, **kw
        )
    return res, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--participants", default="0,1,2")
    ap.add_argument("--learners", default="ours,noise,birl")
    ap.add_argument("--methods", default="grid,hmc,mh")
    ap.add_argument("--hmc-draws", type=int, default=250)
    ap.add_argument("--reference", type=int, default=1_000_000)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results") / "sphere.json"))
    ap.add_argument(
        "--quick",
        action="store_true",
        help="a smoke run: participant 0, 100 HMC draws, 250,000 reference directions",
    )
    args = ap.parse_args()
    if args.quick:
        args.participants, args.hmc_draws, args.reference = "0", 100, 250_000
    tasks = [t for t in args.tasks.split(",") if t]
    parts = [int(p) for p in args.participants.split(",")]
    methods = args.methods.split(",")
    rows = []
    for name, feats, sets, beta in posteriors(tasks, parts, args.learners.split(",")):
        ld = cs.make_log_density(feats, sets, beta, cs.SpherePrior(feats.shape[1]))
        ref, ref_err, ref_s = reference(ld, args.reference)
        for method in methods:
            res, wall = run(method, feats, sets, beta, args.hmc_draws)
            dev = np.abs(res.mean - ref)
            g = res.grid
            row = {
                "posterior": name,
                "rows": int(ld.rows),
                "method": method,
                "chains_x_draws": f"{res.num_chains}x{res.num_draws}",
                "wall_s": round(wall, 2),
                "sampler_s": round(res.seconds, 2),
                "ess_min": round(float(res.ess.min()), 1),
                "rhat_max": round(float(res.rhat.max()), 4),
                "mean": np.round(res.mean, 4).tolist(),
                "reference": np.round(ref, 4).tolist(),
                "reference_error": float(ref_err.max()),
                "reference_s": round(ref_s, 2),
                "abs_dev_max": float(dev.max()),
                "mcse_max": float(res.mcse.max()),
                "within_3_mcse": bool(np.all(dev <= 3 * res.mcse + ref_err)),
                "acceptance": round(float(res.acceptance), 3),
                "cells": None if g is None else g.cells,
                "depth": None if g is None else g.depth,
                "efficiency": None if g is None else round(g.efficiency, 3),
                "grid_s": None if g is None else round(g.seconds, 3),
                "grid_stopped_by": None if g is None else g.stopped_by,
            }
            rows.append(row)
            print(
                f"{name:32s} {method:5s} wall {wall:6.2f}s ess {row['ess_min']:8.0f} "
                f"rhat {row['rhat_max']:.3f} |dev| {dev.max():.4f} "
                f"ok {row['within_3_mcse']} cells {row['cells']}",
                flush=True,
            )
    out = {
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average": os.getloadavg()[0],
        "hmc_draws": args.hmc_draws,
        "reference_directions": args.reference,
        "rows": rows,
    }
    Path(args.out).parent.mkdir(exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    _table(rows, methods)


def _table(rows: list[dict], methods: list[str]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title="sphere posteriors of the study: grid vs HMC vs MH")
    for col in (
        "posterior",
        "rows",
        "method",
        "wall s",
        "min ESS",
        "max R-hat",
        "max |dev|",
        "<= 3 MCSE",
        "cells",
        "eff.",
        "acc.",
    ):
        t.add_column(col)
    for r in rows:
        t.add_row(
            r["posterior"],
            str(r["rows"]),
            r["method"],
            f"{r['wall_s']:.2f}",
            f"{r['ess_min']:.0f}",
            f"{r['rhat_max']:.3f}",
            f"{r['abs_dev_max']:.4f}",
            "yes" if r["within_3_mcse"] else "NO",
            "" if r["cells"] is None else str(r["cells"]),
            "" if r["efficiency"] is None else f"{r['efficiency']:.2f}",
            f"{r['acceptance']:.2f}",
        )
    Console(width=170).print(t)
    s = Table(title="totals per method")
    for col in (
        "method",
        "posteriors",
        "wall s (sum)",
        "within 3 MCSE",
        "R-hat <= 1.01",
        "min ESS >= 400",
    ):
        s.add_column(col)
    for m in methods:
        rs = [r for r in rows if r["method"] == m]
        if not rs:
            continue
        s.add_row(
            m,
            str(len(rs)),
            f"{sum(r['wall_s'] for r in rs):.1f}",
            str(sum(r["within_3_mcse"] for r in rs)),
            str(sum(r["rhat_max"] <= 1.01 for r in rs)),
            str(sum(r["ess_min"] >= 400 for r in rs)),
        )
    Console(width=170).print(s)


if __name__ == "__main__":
    main()
