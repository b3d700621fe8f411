"""Experiment-engine benchmark: the same small sweep with 1 and 2 workers.

Reports the wall time of each, the speed-up, the per-cell cost split (generate / plan /
infer / simulate) from the cells' own timings, and where the serial part of a run goes:
``before cells`` (loading the spec, planning the cells, opening the store, the manifest,
starting the pool), ``first result`` (from the start of cell iteration to the first finished
cell, minus that cell's own wall time: worker spawn, imports and first-call warm-up), ``cells``
(iteration until the last result) and ``after`` (consolidating results.parquet and the final
manifest). With ``--repeats`` the 1- and N-worker runs alternate and medians are reported.
Results go to fresh temporary folders.

    python benchmarks/bench_engine.py                        # lavaworld, 10 repetitions x 6 truths
    python benchmarks/bench_engine.py --n-demos 2 --rationalities 0 0.5 1   # short cells
    python benchmarks/bench_engine.py --repetitions 6 --n-demos 5 --jobs 1 2
    python benchmarks/bench_engine.py --spec my.toml --json   # any spec
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any


def _instrument() -> dict[str, float]:
    """Wrap the engine's cell iteration and consolidation to time the phases of a run."""
    from choiceset.experiments import _engine, _store

    marks: dict[str, float] = {}
    iterate, consolidate = _engine._iterate, _store.ResultsStore.consolidate
    start_pool = _engine._start_pool

    def timed_start_pool(*a: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return start_pool(*a, **kw)
        finally:
            marks["pool_start_s"] = time.perf_counter() - t0

    def timed_iterate(*a: Any, **kw: Any) -> Any:
        marks["iter_start"] = time.perf_counter()
        first = True
        for item in iterate(*a, **kw):
            if first:
                marks["first_result"] = time.perf_counter()
                marks["first_cell_wall"] = float(item[2]["wall_s"])
                first = False
            yield item
        marks["iter_end"] = time.perf_counter()

    def timed_consolidate(self: Any, *a: Any, **kw: Any) -> Any:
        t0 = time.perf_counter()
        try:
            return consolidate(self, *a, **kw)
        finally:
            marks["consolidate_s"] = time.perf_counter() - t0

    _engine._iterate = timed_iterate  # type: ignore[assignment]
    _engine._start_pool = timed_start_pool  # type: ignore[assignment]
    _store.ResultsStore.consolidate = timed_consolidate  # type: ignore[method-assign]
    return marks


#: The issue's goal for ``--jobs 2`` against ``--jobs 1`` on 2 cores, specs of >= 10 cells.
GOAL_SPEEDUP = 1.85


def engine_table(out: dict) -> Any:
    """The jobs table of one benchmark run (also printed by ``run_all.py``)."""
    from rich.table import Table

    base = min(out["runs"], key=int)
    t = Table(
        title=f"experiment engine: {out['spec']} / {out['task']}, {out['cells']} cells, medians "
        f"of {out.get('repeats', '?')} alternating runs; workers start by "
        f"{out.get('start_method', '?')}; goal: jobs 2 >= {GOAL_SPEEDUP:g}x jobs 1 on 2 cores; "
        f"then the HTML report, serial: {out.get('report_s', float('nan')):.2f} s"
    )
    for col in ("jobs", "wall s (min-max)", "speed-up (paired)", "before cells", "pool start",
                "first result +", "after cells", "cells s vs cell walls / jobs",
                "cell slowdown", "engine-bound speed-up", "goal met"):  # fmt: skip
        t.add_column(col, justify="right")
    for jobs, run in sorted(out["runs"].items(), key=lambda kv: int(kv[0])):
        ph = run["phases_s"]
        paired = run.get("paired_speedups")
        t.add_row(
            str(jobs),
            f"{run['wall_s']:.1f} ({min(run['walls_s']):.1f}-{max(run['walls_s']):.1f})",
            f"x{run['speedup']:.2f}"
            + (f" ({', '.join(f'{v:.2f}' for v in paired)})" if paired else ""),
            f"{ph['before_cells_s']:.2f}",
            f"{ph.get('pool_start_s', 0.0):.2f}",
            f"{ph['first_result_overhead_s']:.2f}",
            f"{ph['after_cells_s']:.2f}",
            f"{ph['cells_s']:.1f} vs {run['cell_wall_sum_s'] / int(jobs):.1f}",
            f"x{run['cell_slowdown']:.2f}",
            "-" if str(jobs) == str(base) else f"x{run['engine_bound_speedup']:.2f}",
            "-" if str(jobs) == str(base) else ("yes" if run["speedup"] >= GOAL_SPEEDUP else "no"),
        )
    return t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="paper-quick", help="shipped spec name or TOML path")
    ap.add_argument("--task", default="lavaworld-v0", help="task id of the spec to run")
    ap.add_argument("--repetitions", type=int, default=10, help="repetitions per truth of the task")
    ap.add_argument("--repeats", type=int, default=1, help="alternating runs per job count")
    ap.add_argument("--n-demos", type=int, default=None, help="default: the spec's")
    ap.add_argument(
        "--rationalities", type=float, nargs="+", default=None, help="default: the spec's"
    )
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--json", action="store_true", help="print JSON instead of text")
    ap.add_argument("--out", default=None, help="also write the JSON to this file")
    args = ap.parse_args()

    from choiceset.experiments import load_spec, run_experiment
    from choiceset.experiments._engine import start_method

    marks = _instrument()

    import dataclasses

    from choiceset.experiments import spec_cells

    spec = load_spec(args.spec)
    spec = spec.replace(
        repetitions=args.repetitions,
        n_demos=spec.n_demos if args.n_demos is None else args.n_demos,
        rationalities=spec.rationalities
        if args.rationalities is None
        else tuple(sorted(args.rationalities)),
        # --repetitions per truth for the task (its entry's own count replaced): the pool
        # runs the truths of one repetition as one batch, so the repetitions are the units
        # of parallel work
        tasks=tuple(
            dataclasses.replace(t, repetitions=args.repetitions)
            for t in spec.tasks
            if t.id == args.task
        ),
        studies=(),  # only the task's repetition cells: its truths x --repetitions
        worlds=dataclasses.replace(spec.worlds, enabled=False),
    )
    out: dict = {
        "spec": args.spec,
        "task": args.task,
        "cells": len(spec_cells(spec)[0]),
        "repeats": args.repeats,
        "runs": {},
    }
    tables = []
    samples: dict[int, list[dict]] = {j: [] for j in args.jobs}
    with tempfile.TemporaryDirectory() as tmp:
        for rep in range(args.repeats):
            for jobs in args.jobs:
                marks.clear()
                load_before = os.getloadavg()[0]
                t0 = time.perf_counter()
                r = run_experiment(
                    spec, jobs=jobs, output=Path(tmp) / f"j{jobs}-{rep}", progress=False
                )
                t1 = time.perf_counter()
                load_after = os.getloadavg()[0]
                per_cell = list(r.manifest["timings"]["per_cell"].values())
                split = {}
                for k in ("generate", "plan", "infer", "simulate"):
                    vals = [c["timings"].get(k, 0.0) for c in per_cell]
                    split[k] = statistics.fmean(vals) if vals else 0.0
                phases = {
                    "before_cells_s": marks["iter_start"] - t0,
                    "first_result_overhead_s": marks["first_result"]
                    - marks["iter_start"]
                    - marks["first_cell_wall"],
                    "cells_s": marks["iter_end"] - marks["iter_start"],
                    "consolidate_s": marks["consolidate_s"],
                    "after_cells_s": t1 - marks["iter_end"],
                    "pool_start_s": marks.get("pool_start_s", 0.0),
                }
                samples[jobs].append(
                    {
                        "wall_s": t1 - t0,
                        "cell_wall_s": statistics.fmean(c["wall_s"] for c in per_cell),
                        "cell_wall_sum_s": sum(c["wall_s"] for c in per_cell),
                        "split_s": split,
                        "phases_s": phases,
                        "load_1min": [load_before, load_after],
                    }
                )
                if rep == 0:
                    tables.append(r.table)
        # the HTML report of the last run (what `choiceset run` and `reproduce` do next; not
        # part of run_experiment, and the same whatever --jobs)
        from choiceset.experiments import build_report

        t0 = time.perf_counter()
        build_report(r.folder, Path(tmp) / "report")
        report_s = time.perf_counter() - t0
    for jobs, runs in samples.items():
        med = {
            key: statistics.median(x[key] for x in runs)
            for key in ("wall_s", "cell_wall_s", "cell_wall_sum_s")
        }
        med["split_s"] = {
            k: statistics.median(x["split_s"][k] for x in runs) for k in runs[0]["split_s"]
        }
        med["phases_s"] = {
            k: statistics.median(x["phases_s"][k] for x in runs) for k in runs[0]["phases_s"]
        }
        med["walls_s"] = [x["wall_s"] for x in runs]
        med["load_1min"] = [x["load_1min"] for x in runs]
        out["runs"][jobs] = med
    base_run = out["runs"][args.jobs[0]]
    base = base_run["wall_s"]
    for jobs, run in out["runs"].items():
        run["speedup"] = base / run["wall_s"]
        # what the engine itself allows: this run's serial part plus the 1-worker cell walls
        # shared among the workers (cells that ran slower side by side, e.g. on a loaded
        # machine or sharing caches and memory bandwidth, explain the rest)
        serial = run["wall_s"] - run["phases_s"]["cells_s"]
        run["engine_bound_speedup"] = base / (serial + base_run["cell_wall_sum_s"] / jobs)
        run["cell_slowdown"] = run["cell_wall_sum_s"] / base_run["cell_wall_sum_s"]
    if len(args.jobs) > 1:  # paired ratios: run rep of the first job count over the same rep
        for jobs in args.jobs[1:]:
            out["runs"][jobs]["paired_speedups"] = [
                a["wall_s"] / b["wall_s"]
                for a, b in zip(samples[args.jobs[0]], samples[jobs], strict=True)
            ]
    out["report_s"] = report_s
    out["start_method"] = start_method()
    out["cpu_count"] = os.cpu_count()
    out["identical_tables"] = all(t.equals(tables[0]) for t in tables)
    out["differing_columns"] = sorted(
        {c for t in tables[1:] for c in t.columns if not t[c].equals(tables[0][c])}
    )
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=2))
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(
        f"{args.spec} / {args.task}: {out['cells']} cells, {spec.n_demos} demos, "
        f"betas {list(spec.rationalities)}, medians of {args.repeats} alternating run(s); "
        f"workers start by {out['start_method']}; {os.cpu_count()} cores"
    )
    for jobs, run in out["runs"].items():
        split = ", ".join(f"{k} {v:.2f}s" for k, v in run["split_s"].items())
        ph = run["phases_s"]
        ideal = run["cell_wall_sum_s"] / jobs
        print(
            f"  jobs={jobs}: wall {run['wall_s']:.1f}s, speed-up x{run['speedup']:.2f}, "
            f"per cell {run['cell_wall_s']:.2f}s ({split})\n"
            f"          walls {', '.join(f'{w:.1f}' for w in run['walls_s'])}s, "
            f"1-min load before/after {', '.join(f'{a:.1f}/{b:.1f}' for a, b in run['load_1min'])}"
            + (
                f", paired speed-ups {', '.join(f'x{v:.2f}' for v in run['paired_speedups'])}"
                if "paired_speedups" in run
                else ""
            )
            + "\n"
            f"          serial part: before cells {ph['before_cells_s']:.2f}s, pool start "
            f"{ph['pool_start_s']:.2f}s, first result "
            f"+{ph['first_result_overhead_s']:.2f}s (spawn, imports, warm-up), after cells "
            f"{ph['after_cells_s']:.2f}s (consolidate {ph['consolidate_s']:.2f}s); cells "
            f"{ph['cells_s']:.1f}s vs sum of cell walls / jobs {ideal:.1f}s\n"
            f"          cells ran x{run['cell_slowdown']:.2f} slower than with "
            f"{args.jobs[0]} worker(s); speed-up the engine allows at {args.jobs[0]}-worker "
            f"cell speed: x{run['engine_bound_speedup']:.2f}"
        )
    print(f"  identical tables: {out['identical_tables']} {out['differing_columns'] or ''}")
    print(f"  then the HTML report (serial, the same for every --jobs): {report_s:.2f}s")


if __name__ == "__main__":
    main()
