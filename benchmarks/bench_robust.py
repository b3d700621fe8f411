"""Benchmark of the uncertain-membership (robust) likelihood beside Eq. 3, in one run.

``robust_log_likelihood`` (exact marginalisation over which alternatives are in the person's
set, by quadrature) against ``log_likelihood`` (Eq. 3) on the same inputs, and against the
brute-force enumeration of all 2^M subsets where that is feasible (M <= 12), at the sizes of
the experiments: N demonstrations, one set per demonstration of M alternatives, H hypotheses.
Reports microseconds per call (best of repeats), the ratio to Eq. 3, and the largest relative
difference to the brute force. Never asserts on time.

Run: ``python benchmarks/bench_robust.py [--quick] [--out PATH]``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import itertools  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

import choiceset as cs  # noqa: E402


def _best(fn: Any, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _brute(demos: np.ndarray, sets: list[np.ndarray], hyps: np.ndarray, beta: float, rho: float):
    """log P by enumeration of every subset of every set (float64, log-sum-exp)."""
    from scipy.special import logsumexp

    out = np.zeros(hyps.shape[0])
    for d, s in zip(demos, sets, strict=True):
        alts = s[1:]
        z = beta * ((alts - d) @ hyps.T)  # (M, H)
        m = alts.shape[0]
        terms = []
        for mask in itertools.product((0, 1), repeat=m):
            sel = np.asarray(mask, dtype=bool)
            k = int(sel.sum())
            lw = k * np.log(rho) + (m - k) * np.log1p(-rho)
            den = logsumexp(np.vstack([np.zeros((1, z.shape[1])), z[sel]]), axis=0)
            terms.append(lw - den)
        out += logsumexp(np.asarray(terms), axis=0)
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default="benchmarks/results/robust.json")
    args = ap.parse_args(argv)
    repeats = 3 if args.quick else 7
    cases = [(10, 8, 6), (10, 23, 6), (10, 126, 6), (10, 1000, 6)]
    if args.quick:
        cases = cases[:3]
    rng = np.random.default_rng(0)
    rows = []
    for n, m, h in cases:
        hyps = np.column_stack([np.ones(h), np.linspace(0, 1, h)])
        sets = [rng.normal(size=(m + 1, 2)) * 3 for _ in range(n)]
        demos = np.stack([s[0] for s in sets])
        for beta in (1.0, 10.0):
            t_plain = _best(lambda: cs.log_likelihood(hyps, demos, sets, beta), repeats)  # noqa: B023
            t_rob = _best(
                lambda: cs.robust_log_likelihood(hyps, demos, sets, beta, 0.9),  # noqa: B023
                repeats,
            )
            err = float("nan")
            if m <= 12:
                ref = _brute(demos, sets, hyps, beta, 0.9)
                got = cs.robust_log_likelihood(hyps, demos, sets, beta, 0.9)
                err = float(np.max(np.abs(got - ref) / np.maximum(1.0, np.abs(ref))))
            rows.append(
                {
                    "N": n,
                    "M": m,
                    "H": h,
                    "beta": beta,
                    "eq3_us": 1e6 * t_plain,
                    "robust_us": 1e6 * t_rob,
                    "ratio": t_rob / t_plain,
                    "max_rel_err_vs_enumeration": err,
                }
            )
            print(rows[-1], flush=True)
    try:
        from rich.console import Console
        from rich.table import Table

        t = Table(title="robust likelihood vs Eq. 3 (microseconds per call, best of repeats)")
        for c in ("N", "M", "H", "beta", "Eq. 3", "robust", "robust / Eq. 3", "err vs 2^M"):
            t.add_column(c, justify="right")
        for r in rows:
            t.add_row(
                str(r["N"]),
                str(r["M"]),
                str(r["H"]),
                f"{r['beta']:g}",
                f"{r['eq3_us']:.0f}",
                f"{r['robust_us']:.0f}",
                f"{r['ratio']:.1f}x",
                f"{r['max_rel_err_vs_enumeration']:.1e}",
            )
        Console(width=140).print(t)
    except ImportError:  # pragma: no cover
        pass
    payload = {
        "benchmark": "robust",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "results": rows,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=2, allow_nan=True))
    print(f"wrote {out}")
    return payload


if __name__ == "__main__":
    main()
