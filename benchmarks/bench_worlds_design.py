"""Ours with a generator design against default Ours, Noise, BIRL and Ideal on generated worlds.

    python benchmarks/bench_worlds_design.py --design response+default --n 24 \
        --out benchmarks/results/worlds-response

For worlds ``first .. first + n - 1`` (docs/worlds.md) it runs
:func:`choiceset.worlds.world_rows` twice with the same seeds: once with the default learner
config (``--learners``, default ours noise birl ideal) and once with the learner config of
``--design`` (a name of ``bench_truths.DESIGNS``) for ``--design-learners`` (default ours),
whose rows are labelled ``<learner>-<design>``. Both runs see the same demonstrations (same
world, person and run seed).
Prints and writes (``table.parquet``, ``summary.csv``) :func:`choiceset.worlds.summarize`:
per person and beta the mean log score and the share of worlds each learner beats each other
on the log score (ties within ``TIE_NATS`` count one half). BLAS threads pinned to 1.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import pandas as pd  # noqa: E402

from choiceset import worlds  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from bench_truths import DESIGNS  # noqa: E402


def _rows(args: tuple[int, dict, str, tuple[str, ...], tuple[str, ...]]) -> list[dict]:
    world, cfg, design, learners, design_learners = args
    base = worlds.world_rows(world, {**cfg, "learners": list(learners)})
    alt = worlds.world_rows(
        world, {**cfg, "learners": list(design_learners)}, learner_config=DESIGNS[design] or None
    )
    for r in alt:
        r["method"] = f"{r['method']}-{design}"
    return base + alt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--design", required=True, choices=sorted(DESIGNS))
    ap.add_argument("--n", type=int, default=24)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--demos", type=int, default=4)
    ap.add_argument("--betas", type=float, nargs="+", default=[1.0, 4.0, 16.0])
    ap.add_argument("--learners", nargs="+", default=["ours", "noise", "birl", "ideal"])
    ap.add_argument("--design-learners", nargs="+", default=["ours"])
    ap.add_argument("--people", nargs="+", default=["boltzmann", "intended"])
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    t0 = time.perf_counter()
    cfg = {
        "rationalities": a.betas,
        "n_demos": a.demos,
        "people": a.people,
        "seed": a.seed,
    }
    jobs = [
        (w, cfg, a.design, tuple(a.learners), tuple(a.design_learners))
        for w in range(a.first, a.first + a.n)
    ]
    parts = []
    if a.jobs == 1:
        for j in jobs:
            parts.append(_rows(j))
            print(f"world {j[0]} done ({time.perf_counter() - t0:.0f} s)", flush=True)
    else:
        with ProcessPoolExecutor(a.jobs) as ex:
            parts = list(ex.map(_rows, jobs))
    table = pd.DataFrame([r for p in parts for r in p])
    summary = worlds.summarize(table)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    table.to_parquet(out / "table.parquet")
    summary.to_csv(out / "summary.csv", index=False, float_format="%.4f")
    cols = ["person", "rationality", "method", "n_worlds", "mean_log_belief", "map_hit"]
    cols += [c for c in summary.columns if c.startswith("beats_")]
    with pd.option_context("display.width", 250, "display.max_columns", 30):
        print(summary[cols].round(3).to_string(index=False))
    print(f"{table['world'].nunique()} worlds, {time.perf_counter() - t0:.0f} s -> {out}")


if __name__ == "__main__":
    main()
