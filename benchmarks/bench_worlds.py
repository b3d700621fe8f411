"""The world benchmark: every learner on generated worlds (docs/worlds.md).

    python benchmarks/bench_worlds.py --n 50 --jobs 2 --out benchmarks/results/worlds
    python benchmarks/bench_worlds.py --summarize DIR1 DIR2 --out DIR   # merge disjoint runs

Writes table.parquet, summary.csv/json, config.json and figure.png to --out and prints the
summary. Same arguments, same numbers, with any --jobs.
"""

from __future__ import annotations

import argparse
import time

import pandas as pd

from choiceset import worlds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--n", type=int, default=50, help="number of worlds")
    ap.add_argument("--first", type=int, default=0, help="index of the first world")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--demos", type=int, default=4)
    ap.add_argument("--betas", type=float, nargs="+", default=[1.0, 4.0, 16.0])
    ap.add_argument("--learners", nargs="+", default=["ours", "noise", "birl", "ideal"])
    ap.add_argument("--people", nargs="+", default=["boltzmann", "intended"])
    ap.add_argument("--summarize", nargs="+", default=None, metavar="DIR")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    t0 = time.perf_counter()
    if a.summarize:
        table = worlds.load_table(*a.summarize)
        import json
        from pathlib import Path

        cfg = worlds.BenchmarkConfig.from_dict(
            json.loads((Path(a.summarize[0]) / "config.json").read_text())
        )
        res = worlds.WorldBenchmark(table, worlds.summarize(table), cfg)
    else:
        res = worlds.benchmark(
            a.n, a.learners, a.betas, a.demos, a.seed, a.jobs, a.people, first_world=a.first
        )
    worlds.save_benchmark(res, a.out)
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(res.summary.round(3).to_string(index=False))
    print(f"{res.table['world'].nunique()} worlds, {time.perf_counter() - t0:.0f} s -> {a.out}")


if __name__ == "__main__":
    main()
