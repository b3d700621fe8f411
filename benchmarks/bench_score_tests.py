"""Error rates of the claims' two tests on skewed per-unit differences whose mean is zero.

A claim on the log belief in the truth is a claim about its mean, and its verdict's test is
the paired t-test (docs/experiments.md, "Claims methodology"). Score differences between two
learners are skewed: one learner is a little better in most units and the other much better
in a few (a confident error costs tens of nats). This measures, under a mean of exactly zero,
how often each test at alpha = 0.05 (two-sided) calls a winner, and in which direction: the
direction of the few large differences ("tail") or that of the many small ones ("bulk").

The differences are ``-Exp(0.3)`` with probability 0.85 and ``+Exp(5)`` with probability
0.15, shifted to mean zero. Usage::

    python benchmarks/bench_score_tests.py [--draws 5000] [--seed 0]

Writes ``benchmarks/results/score_tests.json``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

BULK, TAIL, P_TAIL = 0.3, 5.0, 0.15


def draw(rng: np.random.Generator, n: int) -> np.ndarray:
    big = rng.random(n) < P_TAIL
    x = np.where(big, rng.exponential(TAIL, n), -rng.exponential(BULK, n))
    return x - (P_TAIL * TAIL - (1 - P_TAIL) * BULK)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    out = {"draws": args.draws, "seed": args.seed, "alpha": 0.05, "sizes": {}}
    print(f"{'n':>4} {'test':>9} {'calls tail':>11} {'calls bulk':>11}   (+- 2 SE)")
    for n in (6, 12, 51):
        calls = {"t": [0, 0], "wilcoxon": [0, 0]}
        for _ in range(args.draws):
            d = draw(rng, n)
            t = stats.ttest_1samp(d, 0.0)
            if t.pvalue < 0.05:
                calls["t"][0 if t.statistic > 0 else 1] += 1
            w = stats.wilcoxon(d)
            if w.pvalue < 0.05:
                calls["wilcoxon"][0 if np.median(d) > 0 else 1] += 1
        row = {}
        for test, (tail, bulk) in calls.items():
            rt, rb = tail / args.draws, bulk / args.draws
            se = 2 * math.sqrt(max(rb * (1 - rb), 1e-12) / args.draws)
            row[test] = {"calls_tail": rt, "calls_bulk": rb}
            print(f"{n:>4} {test:>9} {rt:>11.4f} {rb:>11.4f}   ({se:.4f})")
        out["sizes"][str(n)] = row
    path = Path(__file__).with_name("results") / "score_tests.json"
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
