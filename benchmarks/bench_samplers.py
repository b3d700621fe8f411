"""Benchmark of the continuous-posterior samplers (effective samples per second).

For k in {4, 16}, M in {1e2, 1e4, 1e6} and beta in {1, 10} it builds the issue's synthetic
posterior (random standard-normal features, M alternatives in one shared choice set, 5 demos
drawn uniformly from it, standard-normal prior), runs single-chain MH, 64-chain RWMH and the
fast methods on it, and reports bulk ESS per second (min over dimensions, warm-up included),
the max R-hat, and whether the posterior means lie within 3 MCSE of a long reference run (HMC
with 4x the draws, or IMH with 2x at M = 1e6, and another seed).

Run::

    python benchmarks/bench_samplers.py --quick          # M <= 1e4, short runs (~1-2 min)
    python benchmarks/bench_samplers.py                  # everything (M = 1e6 included)
    python benchmarks/bench_samplers.py --ms 1000000 --ks 16 --betas 1

Results are printed as a rich table and written as JSON to ``--out``.
"""

from __future__ import annotations

import os

# One BLAS thread: on a small shared machine multi-threaded OpenBLAS makes the tiny
# (M, k) @ (k, C) products 100x slower under contention. Set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import choiceset as cs  # noqa: E402


def synthetic_posterior(
    k: int, m: int, beta: float, seed: int, num_demos: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """``(demo_features (num_demos, k), choice_set (m, k))`` of the issue's benchmark.

    Features are i.i.d. standard normal; the demonstrations are ``num_demos`` alternatives drawn
    uniformly from the one shared choice set. (``beta`` is not used to draw them: at beta=10,
    k=16 this gives the anisotropic, skewed posterior of the issue, Hessian condition ~1000.)
    """
    rng = np.random.default_rng([seed, k, m])
    feats = rng.standard_normal((m, k))
    return feats[rng.choice(m, size=num_demos)], feats


def _plan(m: int, quick: bool) -> dict[str, dict]:
    """Per-method settings: chains, warm-up, draws (smaller for big M and --quick)."""
    scale = 0.5 if quick else 1.0
    if m <= 100:
        plan = {
            "mh": dict(num_samples=5000, warmup=1000),
            "rwmh": dict(num_chains=64, num_samples=1000, warmup=1000),
            "imh": dict(num_chains=1024, num_samples=300, warmup=60),
            "hmc": dict(num_chains=256, num_samples=500, warmup=300),
            "auto": dict(num_chains=256, num_samples=500, warmup=None),
        }
    elif m <= 10_000:
        plan = {
            "mh": dict(num_samples=3000, warmup=1000),
            "rwmh": dict(num_chains=64, num_samples=1000, warmup=1000),
            "imh": dict(num_chains=256, num_samples=400, warmup=60),
            "hmc": dict(num_chains=64, num_samples=500, warmup=300),
            "auto": dict(num_chains=64, num_samples=500, warmup=None),
        }
    else:
        plan = {
            "mh": dict(num_samples=300, warmup=100),
            "rwmh": dict(num_chains=64, num_samples=60, warmup=60),
            "imh": dict(num_chains=64, num_samples=150, warmup=40),
            "auto": dict(num_chains=64, num_samples=150, warmup=40),
        }
    for p in plan.values():
        p["num_samples"] = max(50, int(p["num_samples"] * scale))
    return plan


def _run(demos, feats, beta, method, seed, **kw):
    prior = cs.GaussianPrior(np.zeros(demos.shape[1]))
    kw = {k: v for k, v in kw.items() if v is not None}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return cs.sample_posterior(demos, feats, beta, prior=prior, method=method, rng=seed, **kw)


def bench_one(k: int, m: int, beta: float, quick: bool) -> list[dict]:
    demos, feats = synthetic_posterior(k, m, beta, seed=0)
    plan = _plan(m, quick)
    ref_method = "hmc" if m <= 10_000 else "imh"
    rp = dict(plan[ref_method])
    rp["num_samples"] *= 4 if m <= 10_000 else 2
    ref = _run(demos, feats, beta, ref_method, 999, **rp)
    rows = []
    for method, opts in plan.items():
        res = _run(demos, feats, beta, method, 1, **opts)
        err = np.abs(res.mean - ref.mean) / np.sqrt(res.mcse**2 + ref.mcse**2)
        rows.append(
            dict(
                k=k,
                M=m,
                beta=beta,
                method=method,
                resolved=res.method,
                chains=res.num_chains,
                draws=res.num_draws,
                ess_per_second=res.ess_per_second,
                min_ess=float(res.ess.min()),
                rhat=float(res.rhat.max()),
                seconds=res.seconds,
                acceptance=res.acceptance,
                max_err_mcse=float(err.max()),
                within_3_mcse=bool(err.max() <= 3.0),
                converged=bool(res.rhat.max() <= 1.01 and res.ess.min() >= 100),
                ref_rhat=float(ref.rhat.max()),
            )
        )
    return rows


def _print(rows: list[dict]) -> None:
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:  # pragma: no cover
        for r in rows:
            print(r)
        return
    t = Table(title="choiceset samplers: ESS/s (min over dims, warm-up included)")
    for col in (
        "k",
        "M",
        "beta",
        "method",
        "chains",
        "ESS/s",
        "min ESS",
        "R-hat",
        "s",
        "acc",
        "|err|/MCSE",
        "ok",
    ):
        t.add_column(col, justify="right")
    for r in rows:
        ok = r["converged"] and r["within_3_mcse"]
        t.add_row(
            str(r["k"]),
            f"{r['M']:.0e}",
            f"{r['beta']:g}",
            r["resolved"] + ("*" if r["method"] == "auto" else ""),
            str(r["chains"]),
            f"{r['ess_per_second']:,.0f}",
            f"{r['min_ess']:,.0f}",
            f"{r['rhat']:.3f}",
            f"{r['seconds']:.2f}",
            f"{r['acceptance']:.2f}",
            f"{r['max_err_mcse']:.1f}",
            "yes" if ok else "no",
        )
    Console(width=150).print(t)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="M <= 1e4 only, shorter runs")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "samplers.json"))
    ap.add_argument("--ks", default="4,16")
    ap.add_argument("--ms", default=None, help="comma list (default 100,10000,1000000)")
    ap.add_argument("--betas", default="1,10")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    ms = args.ms or ("100,10000" if args.quick else "100,10000,1000000")
    rows: list[dict] = []
    t0 = time.perf_counter()
    for m in [int(float(x)) for x in ms.split(",")]:
        for k in [int(x) for x in args.ks.split(",")]:
            for beta in [float(x) for x in args.betas.split(",")]:
                rows.extend(bench_one(k, m, beta, args.quick))
                _print(rows[-len(_plan(m, args.quick)) :])
    _print(rows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(
        quick=args.quick,
        seconds=time.perf_counter() - t0,
        machine=platform.platform(),
        python=platform.python_version(),
    )
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
