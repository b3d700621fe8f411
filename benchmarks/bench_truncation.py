"""The truncated log-partition against the dense one, per evaluation, side by side.

``python benchmarks/bench_truncation.py [--repeats 5] [--out PATH]``

For each shape (k, M, beta, chains) of the table: the benchmark's synthetic posterior
(standard-normal features, one shared set of M, N(0, I) prior, 5 Boltzmann-drawn demos at beta;
see ``bench_samplers.synthetic_posterior``), 20 batches of ``chains`` posterior draws (from a
short HMC run), and the time of one ``_Kernel.logz_and_expected`` call (value and gradient
terms) with the truncated form on and off, interleaved, min over ``--repeats`` rounds of all
20 batches. "kept" is the median fraction of the terms the truncated form keeps there, and
"rule" says whether the samplers' rule (``choose_truncation``) switches it on at such draws.
"on: form" says which form an evaluation takes with it on (the dense one above 3 % kept, after
the screen). Both forms are exact to rounding; the script also reports their largest relative
difference.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import timeit
import warnings
from pathlib import Path

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import choiceset as cs
from bench_samplers import synthetic_posterior
from choiceset._continuous._api import choose_truncation

#: (k, M, beta, chains): the skewed sampler regime and its neighbours.
SHAPES = (
    (16, 10_000, 10.0, 8),
    (16, 10_000, 10.0, 64),
    (16, 100_000, 10.0, 8),
    (32, 10_000, 10.0, 8),
    (8, 10_000, 10.0, 8),
    (4, 10_000, 60.0, 8),
    (16, 1_000, 30.0, 64),
    (16, 1_000, 10.0, 64),
    (16, 3_000, 10.0, 8),
    (4, 10_000, 10.0, 8),
    (16, 10_000, 3.0, 8),
)


def measure(k: int, m: int, beta: float, chains: int, repeats: int) -> dict:
    demos, feats = synthetic_posterior(k, m, beta, seed=0)
    prior = cs.GaussianPrior(np.zeros(k))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = cs.sample_posterior(
            demos, feats, beta, prior=prior, method="hmc", rng=1, num_samples=60,
            num_chains=8, warmup=150,
        )  # fmt: skip
    draws = res.flat
    batches = [draws[np.random.default_rng(i).choice(len(draws), chains)] for i in range(20)]
    ld = cs.make_log_density(demos, feats, beta, prior)
    kern = ld._kernel
    kept = float(np.median(np.concatenate([kern.kept_fraction(w) for w in batches])))
    rule = choose_truncation(ld, np.concatenate(batches)).truncate
    used = kern._truncated(kern.beta * batches[0], True) is not None
    diff = 0.0
    for w in batches[:5]:
        a, b = kern.logz_and_expected(w, True), kern.logz_and_expected(w, False)
        diff = max(diff, float(np.max(np.abs(a[0] - b[0]) / np.maximum(1.0, np.abs(b[0])))))

    def run(flag: bool):
        return lambda: [kern.logz_and_expected(w, flag) for w in batches]

    t_on, t_off = [], []
    for _ in range(repeats):
        t_on.append(timeit.timeit(run(True), number=1) / len(batches))
        t_off.append(timeit.timeit(run(False), number=1) / len(batches))
    on, off = min(t_on), min(t_off)
    return dict(
        k=k, m=m, beta=beta, chains=chains, kept=kept, rule_on=bool(rule),
        truncated_us=1e6 * on, dense_us=1e6 * off, ratio=off / on, max_rel_diff=diff,
        truncated_form_used=bool(used),
    )  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "truncation.json"))
    args = ap.parse_args(argv)
    from rich.console import Console
    from rich.table import Table

    t0 = time.perf_counter()
    rows = [measure(*shape, args.repeats) for shape in SHAPES]
    table = Table(
        title="truncated vs dense log-partition, one evaluation (value + gradient terms), "
        f"min of {args.repeats}, one BLAS thread"
    )
    for col in ("k, M, beta, chains", "kept", "rule", "on: form", "on", "off (dense)",
                "off / on", "max rel diff"):  # fmt: skip
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(
            f"{r['k']}, {r['m']:.0e}, {r['beta']:g}, {r['chains']}",
            f"{100 * r['kept']:.1f} %",
            "on" if r["rule_on"] else "off",
            "truncated" if r["truncated_form_used"] else "dense (> 3 %)",
            f"{r['truncated_us']:,.0f} us",
            f"{r['dense_us']:,.0f} us",
            f"{r['ratio']:.2f}x",
            f"{r['max_rel_diff']:.1e}",
        )
    Console(width=160).print(table)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(
        seconds=time.perf_counter() - t0,
        machine=platform.platform(),
        python=platform.python_version(),
        command=" ".join(["python benchmarks/bench_truncation.py", *(argv or sys.argv[1:])]),
        load_average=os.getloadavg(),
    )
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
