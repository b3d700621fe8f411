"""Cost of the simulated user study: seconds per participant cell, per learner and sampler.

Runs the ``"study"`` cells of a shipped spec's ``[[studies]]`` entries (paper-quick, or
paper-full with ``--full``) in this process, one after the other, for the study tasks that are
registered here, and reports per task: CPU and wall seconds per participant cell, and per
learner and sampler the mean seconds of building the choice sets and of sampling (wall, from
the rows) with the resolved sampler and the share of cells whose ESS target was met. CPU time
is the number to compare on a shared machine (wall time grows with the load). Never asserts on
time.

Run: ``python benchmarks/bench_study.py [--quick] [--full] [--participants N] [--out PATH]``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from choiceset.experiments import execute_cell, load_spec  # noqa: E402
from choiceset.experiments.kinds.study._study import available_studies, expand_study_cells  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="3 participants per task")
    ap.add_argument("--full", action="store_true", help="paper-full's budgets")
    ap.add_argument("--participants", type=int, default=None)
    ap.add_argument("--out", default=str(Path(__file__).with_name("results") / "study.json"))
    args = ap.parse_args()
    spec = load_spec("paper-full" if args.full else "paper-quick")
    ok, skipped = available_studies(spec)
    n = args.participants or (3 if args.quick else 10)
    cells = [c for c in expand_study_cells(spec, ok) if c["participant"] < n]
    out: dict = {
        "spec": spec.name,
        "machine": platform.platform(),
        "sampler_options": spec.sampler_options,
        "skipped": skipped,
        "tasks": {},
    }
    print(f"{spec.name}: {len(cells)} cells ({n} participants x {len(ok)} tasks)")
    for task in ok:
        per = [c for c in cells if c["task"] == task]
        cpu, wall, rows = [], [], []
        for cell in per:
            c0, w0 = time.process_time(), time.perf_counter()
            res = execute_cell(cell)
            cpu.append(time.process_time() - c0)
            wall.append(time.perf_counter() - w0)
            rows += res["rows"]
        entry = {
            "cells": len(per),
            "cpu_s_per_cell": float(np.mean(cpu)),
            "wall_s_per_cell": float(np.mean(wall)),
            "learners": {},
        }
        print(
            f"\n{task}: {entry['cpu_s_per_cell']:.2f} s CPU, {entry['wall_s_per_cell']:.2f} s "
            f"wall per participant cell ({len(per)} cells)"
        )
        print(
            f"  {'learner':8} {'sampler':7} {'ran':8} {'generate s':>10} {'sample s':>9} "
            f"{'target met':>10} {'max R-hat':>9}"
        )
        keys = sorted({(r["method"], r["sampler"]) for r in rows})
        for m, s in keys:
            sub = [r for r in rows if r["method"] == m and r["sampler"] == s]
            gen = float(np.mean([r["generate_s"] for r in sub]))
            smp = float(np.mean([r["sampler_s"] for r in sub]))
            met = sum(bool(r["target_reached"]) for r in sub)
            has_target = any(r["target_reached"] is not None for r in sub)
            rh = max((r["rhat_max"] for r in sub if r["rhat_max"] is not None), default=np.nan)
            ran = ",".join(sorted({r["sampler_method"] for r in sub}))
            entry["learners"][f"{m}/{s}"] = {
                "generate_s": gen,
                "sampler_s": smp,
                "sampler_method": ran,
                "target_met": f"{met}/{len(sub)}" if has_target else "no target",
                "rhat_max": rh,
            }
            tm = f"{met}/{len(sub)}" if has_target else "-"
            print(f"  {m:8} {s:7} {ran:8} {gen:10.3f} {smp:9.3f} {tm:>10} {rh:9.3f}")
        out["tasks"][task] = entry
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2, default=str))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
