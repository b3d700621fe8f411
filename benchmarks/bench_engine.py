"""Experiment-engine benchmark: the same small sweep with 1 and 2 workers.

Reports the wall time of each, the speed-up, and the per-cell cost split (generate / plan /
infer / simulate) from the cells' own timings. Results go to fresh temporary folders.

    python benchmarks/bench_engine.py                        # lavaworld, 4 cells, 2 demos
    python benchmarks/bench_engine.py --repetitions 6 --n-demos 5 --jobs 1 2
    python benchmarks/bench_engine.py --spec my.toml --json   # any spec
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="paper-quick", help="shipped spec name or TOML path")
    ap.add_argument("--task", default="lavaworld-v0", help="task id of the spec to run")
    ap.add_argument("--repetitions", type=int, default=4)
    ap.add_argument("--n-demos", type=int, default=2)
    ap.add_argument("--rationalities", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--json", action="store_true", help="print JSON instead of text")
    args = ap.parse_args()

    from choiceset.experiments import load_spec, run_experiment

    spec = load_spec(args.spec)
    spec = spec.replace(
        repetitions=args.repetitions,
        n_demos=args.n_demos,
        rationalities=tuple(sorted(args.rationalities)),
        tasks=tuple(t for t in spec.tasks if t.id == args.task),
    )
    out: dict = {"spec": args.spec, "task": args.task, "cells": args.repetitions, "runs": {}}
    tables = []
    with tempfile.TemporaryDirectory() as tmp:
        for jobs in args.jobs:
            t0 = time.perf_counter()
            r = run_experiment(spec, jobs=jobs, output=Path(tmp) / f"j{jobs}", progress=False)
            wall = time.perf_counter() - t0
            per_cell = r.manifest["timings"]["per_cell"].values()
            split = {}
            for k in ("generate", "plan", "infer", "simulate"):
                vals = [c["timings"].get(k, 0.0) for c in per_cell]
                split[k] = statistics.fmean(vals) if vals else 0.0
            cell_wall = statistics.fmean(c["wall_s"] for c in per_cell)
            out["runs"][jobs] = {"wall_s": wall, "cell_wall_s": cell_wall, "split_s": split}
            tables.append(r.table)
    base = out["runs"][args.jobs[0]]["wall_s"]
    for run in out["runs"].values():
        run["speedup"] = base / run["wall_s"]
    out["identical_tables"] = all(t.equals(tables[0]) for t in tables)
    out["differing_columns"] = sorted(
        {c for t in tables[1:] for c in t.columns if not t[c].equals(tables[0][c])}
    )
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(
        f"{args.spec} / {args.task}: {args.repetitions} cells, {args.n_demos} demos, "
        f"betas {args.rationalities}"
    )
    for jobs, run in out["runs"].items():
        split = ", ".join(f"{k} {v:.2f}s" for k, v in run["split_s"].items())
        print(
            f"  jobs={jobs}: wall {run['wall_s']:.1f}s, speed-up x{run['speedup']:.2f}, "
            f"per cell {run['cell_wall_s']:.2f}s ({split})"
        )
    print(f"  identical tables: {out['identical_tables']} {out['differing_columns'] or ''}")


if __name__ == "__main__":
    main()
