"""Benchmark of the discrete posterior (Eq. 4).

1. ``discrete_posterior`` against a straightforward research-script loop over hypotheses and
   trajectories computing ``exp()`` directly, for H = 6..1000, M = 10^2..10^5, k = 2..16. The
   loop is timed on a subset of the hypotheses (at most ``--loop-cap`` reward evaluations per
   cell) and its full time is extrapolated from the per-element cost; the table says so. Both
   run at a reward scale (features x100, beta = 10) where exp() overflows: the table records
   whether the loop's belief contains inf/NaN while the library's is finite.
2. The cost of one pass over the choice-set features against memory bandwidth, measured on this
   machine with a large numpy copy and sum: achieved GB/s of ``log_partition`` at large M.
3. Anchors at H = 1000, M = 10^4, k = 16, N = 5 (interleaved repeats, medians, one run):
   ``discrete_posterior`` with one shared set and with one set per demonstration (the same
   10^4 rows split into N sets), a plain NumPy log-sum-exp matrix form, and the floor (one
   blocked GEMM into a reused buffer plus the in-place exp of its 10^7 entries, on exp inputs
   in the fast range). Two data sets: features N(0, 1) at beta = 1 (exp inputs in [-10, 0]),
   and the table-1 scale (features x100, beta = 10) where almost every exp input is below
   -708; the fraction is printed, because exp() is 10-100x slower there (the library raises
   such inputs to -700 first, which cannot change the result, see ``_likelihood``).

Run: ``python benchmarks/bench_discrete.py [--quick] [--out benchmarks/results/discrete.json]``.
Timings on a shared machine are noisy: each number is the best of a few repeats.

BLAS threads: unless ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS`` are already set, this script
pins them to 1 before importing numpy. On the shared 2-core development machine threaded
OpenBLAS made the tall-skinny ``(M, k) @ (k, H)`` product of the likelihood 10-25x *slower*
(oversubscription); the value used is recorded in the JSON.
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
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from choiceset import discrete_posterior  # noqa: E402
from choiceset._choicesets import ChoiceSets  # noqa: E402
from choiceset._likelihood import log_partition  # noqa: E402

NUM_DEMOS = 5
FEATURE_SCALE = 100.0  # with BETA: rewards up to ~1e3-1e4, far beyond exp()'s range (709)
BETA = 10.0


def _best_time(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def loop_posterior(demos: np.ndarray, feats: np.ndarray, hyps: np.ndarray, beta: float):
    """What a research script does: Eq. 4 with direct exp(), one element at a time."""
    n = demos.shape[0]
    unnorm = []
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for theta in hyps:
            num = 1.0
            for phi in demos:
                num *= np.exp(beta * np.dot(theta, phi))
            z = 0.0
            for phi in feats:
                z += np.exp(beta * np.dot(theta, phi))
            unnorm.append(num / z**n)
        unnorm = np.array(unnorm)
        return unnorm / unnorm.sum()


def _problem(rng: np.random.Generator, h: int, m: int, k: int):
    feats = FEATURE_SCALE * rng.normal(size=(m, k))
    demos = feats[rng.choice(m, size=NUM_DEMOS, replace=False)]
    hyps = rng.normal(size=(h, k))
    hyps /= np.linalg.norm(hyps, axis=1, keepdims=True)
    return demos, feats, hyps


def bench_vs_loop(grid: dict[str, list[int]], loop_cap: int, repeats: int, seed: int) -> list:
    rng = np.random.default_rng(seed)
    rows = []
    for h in grid["H"]:
        for m in grid["M"]:
            for k in grid["k"]:
                demos, feats, hyps = _problem(rng, h, m, k)
                post = discrete_posterior(demos, feats, hyps, BETA)
                t_lib = _best_time(
                    lambda d=demos, f=feats, w=hyps: discrete_posterior(d, f, w, BETA), repeats
                )
                h_loop = int(max(1, min(h, loop_cap // m)))
                t0 = time.perf_counter()
                loop_b = loop_posterior(demos, feats, hyps[:h_loop], BETA)
                t_sub = time.perf_counter() - t0
                per_elem = t_sub / (h_loop * (m + NUM_DEMOS))
                t_loop = per_elem * h * (m + NUM_DEMOS)
                rows.append(
                    {
                        "H": h,
                        "M": m,
                        "k": k,
                        "library_s": t_lib,
                        "loop_s": t_loop,
                        "loop_extrapolated": h_loop < h,
                        "loop_hypotheses_timed": h_loop,
                        "loop_ns_per_element": per_elem * 1e9,
                        "speedup": t_loop / t_lib,
                        "loop_nonfinite": bool(not np.all(np.isfinite(loop_b))),
                        "library_finite": bool(np.all(np.isfinite(post.probs))),
                    }
                )
    return rows


def _correctness(seed: int) -> float:
    """Max |loop - library| on a problem at a scale where the loop does not overflow."""
    rng = np.random.default_rng(seed)
    demos, feats, hyps = _problem(rng, 20, 200, 4)
    demos, feats = demos / FEATURE_SCALE, feats / FEATURE_SCALE
    lib = discrete_posterior(demos, feats, hyps, 1.0).probs
    return float(np.max(np.abs(loop_posterior(demos, feats, hyps, 1.0) - lib)))


def bench_bandwidth(nbytes: int, m: int, k: int, hs: list[int], repeats: int, seed: int) -> dict:
    n = nbytes // 8
    src = np.random.default_rng(seed).random(n)
    dst = np.empty_like(src)
    t_copy = _best_time(lambda: np.copyto(dst, src), repeats)
    t_sum = _best_time(src.sum, repeats)
    copy_gbs = 2 * src.nbytes / t_copy / 1e9  # read + write
    sum_gbs = src.nbytes / t_sum / 1e9
    rng = np.random.default_rng(seed + 1)
    cs = ChoiceSets.shared(rng.normal(size=(m, k)), 1)
    feat_bytes = cs.features.nbytes
    rows = []
    for h in hs:
        w = rng.normal(size=(h, k))
        t = _best_time(lambda w=w: log_partition(w, cs, 1.0), repeats)
        floor = feat_bytes / (sum_gbs * 1e9)
        rows.append(
            {
                "H": h,
                "M": m,
                "k": k,
                "seconds": t,
                "achieved_GBps": feat_bytes / t / 1e9,
                "floor_seconds": floor,
                "time_over_floor": t / floor,
            }
        )
    return {
        "array_MB": nbytes / 1e6,
        "copy_GBps": copy_gbs,
        "sum_GBps": sum_gbs,
        "features_MB": feat_bytes / 1e6,
        "log_partition": rows,
    }


ANCHOR_SHAPE = {"H": 1000, "M": 10_000, "k": 16}


def _lse_anchor(demos: np.ndarray, feats: np.ndarray, hyps: np.ndarray, beta: float):
    """The plain NumPy matrix form: the whole (H, M) reward matrix, one log-sum-exp."""
    r = (beta * hyps) @ feats.T
    m = r.max(axis=1, keepdims=True)
    lse = m[:, 0] + np.log(np.exp(r - m).sum(axis=1))
    ll = (beta * hyps) @ demos.sum(axis=0) - demos.shape[0] * lse
    top = ll.max()
    return ll - (top + np.log(np.exp(ll - top).sum()))


def _floor(hyps: np.ndarray, feats: np.ndarray, block_entries: int = 1 << 18) -> None:
    """One blocked GEMM (reused buffer of ``block_entries`` floats, 2 MiB by default) plus the
    in-place exp of every entry (inputs ~N(0, 1)): no max, no sum, no log."""
    h, m = hyps.shape[0], feats.shape[0]
    step = max(2, block_entries // m)
    buf = np.empty(step * m)
    for lo in range(0, h, step):
        hi = min(h, lo + step)
        r = buf[: (hi - lo) * m].reshape(hi - lo, m)
        np.matmul(hyps[lo:hi], feats.T, out=r)
        np.exp(r, out=r)


def bench_anchors(repeats: int, seed: int) -> list:
    rng = np.random.default_rng(seed)
    h, m, k = ANCHOR_SHAPE["H"], ANCHOR_SHAPE["M"], ANCHOR_SHAPE["k"]
    rows = []
    for label, scale, beta in (("N(0,1), beta 1", 1.0, 1.0), ("x100, beta 10", 100.0, 10.0)):
        feats = scale * rng.normal(size=(m, k))
        hyps = rng.normal(size=(h, k))
        hyps /= np.linalg.norm(hyps, axis=1, keepdims=True)
        demos = feats[rng.choice(m, size=NUM_DEMOS, replace=False)]
        size = m // NUM_DEMOS
        sets = [feats[i * size : (i + 1) * size] for i in range(NUM_DEMOS)]
        demos_pd = np.array([st[rng.integers(size)] for st in sets])
        bench_feats = rng.normal(size=(m, k))
        r = hyps @ feats.T
        below = float(np.mean(beta * (r - r.max(axis=1, keepdims=True)) < -708.0))
        err = float(
            np.max(np.abs(_lse_anchor(demos, feats, hyps, beta)
                          - discrete_posterior(demos, feats, hyps, beta).log_probs))
        )  # fmt: skip
        fns = {
            "floor_2MiB": lambda w=hyps, f=bench_feats: _floor(w, f, 1 << 18),
            "floor_8MiB": lambda w=hyps, f=bench_feats: _floor(w, f, 1 << 20),
            "numpy_lse": lambda d=demos, f=feats, w=hyps, b=beta: _lse_anchor(d, f, w, b),
            "shared": lambda d=demos, f=feats, w=hyps, b=beta: discrete_posterior(d, f, w, b),
            "per_demo": lambda d=demos_pd, f=sets, w=hyps, b=beta: discrete_posterior(d, f, w, b),
        }
        times: dict[str, list[float]] = {name: [] for name in fns}
        names = list(fns)
        for rep in range(repeats):  # interleaved: every candidate sees the same machine load
            # rotated each repeat, so that no candidate always follows the NumPy form's 80 MB
            # temporary (which leaves the caches and the allocator cold for the next one)
            for name in names[rep % len(names) :] + names[: rep % len(names)]:
                t0 = time.perf_counter()
                fns[name]()
                times[name].append(time.perf_counter() - t0)
        med = {name: float(np.median(t)) for name, t in times.items()}
        # the floor is the faster of the two block sizes (their medians, same run)
        med["floor"] = min(med["floor_2MiB"], med["floor_8MiB"])
        spread = {name: [float(min(t)), float(max(t))] for name, t in times.items()}
        # the research loop, timed on a few hypotheses and extrapolated per element
        h_loop = 3 if repeats <= 5 else 6
        t0 = time.perf_counter()
        loop_posterior(demos, feats, hyps[:h_loop], beta)
        loop_s = (time.perf_counter() - t0) / h_loop * h
        rows.append(
            {
                "data": label,
                **ANCHOR_SHAPE,
                "beta": beta,
                "repeats": repeats,
                "exp_inputs_below_-708": below,
                "max_abs_logprob_diff_vs_numpy": err,
                "seconds": med,
                "min_max_seconds": spread,
                "loop_seconds_extrapolated": loop_s,
                "loop_hypotheses_timed": h_loop,
                "loop_over_shared": loop_s / med["shared"],
                "loop_over_floor": loop_s / med["floor"],
                "shared_over_floor": med["shared"] / med["floor"],
                "per_demo_over_floor": med["per_demo"] / med["floor"],
                "per_demo_over_shared": med["per_demo"] / med["shared"],
                "numpy_over_shared": med["numpy_lse"] / med["shared"],
            }
        )
    return rows


def _print(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=max(Console().width, 120))
    t = Table(
        title=f"discrete_posterior vs research loop (N={NUM_DEMOS} demos, beta={BETA:g}, "
        f"features x{FEATURE_SCALE:g})"
    )
    for col in ("H", "M", "k", "library", "loop", "speed-up", "loop ns/elem", "loop inf/nan",
                "library finite"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in result["vs_loop"]:
        loop = f"{r['loop_s']:.3g} s" + (" (extrap.)" if r["loop_extrapolated"] else "")
        t.add_row(
            str(r["H"]),
            str(r["M"]),
            str(r["k"]),
            f"{r['library_s'] * 1e3:.3g} ms",
            loop,
            f"{r['speedup']:.0f}x",
            f"{r['loop_ns_per_element']:.0f}",
            "yes" if r["loop_nonfinite"] else "no",
            "yes" if r["library_finite"] else "NO",
        )
    console.print(t)
    console.print(
        f"loop vs library at a non-overflowing scale: max |diff| = {result['loop_check']:.2e}"
    )
    bw = result["bandwidth"]
    t2 = Table(
        title=f"one pass over the choice-set features ({bw['features_MB']:.0f} MB) vs memory "
        f"bandwidth (copy {bw['copy_GBps']:.1f} GB/s r+w, sum {bw['sum_GBps']:.1f} GB/s)"
    )
    for col in ("H", "M", "k", "log_partition", "achieved GB/s", "floor", "time / floor"):
        t2.add_column(col, justify="right")
    for r in bw["log_partition"]:
        t2.add_row(
            str(r["H"]),
            str(r["M"]),
            str(r["k"]),
            f"{r['seconds'] * 1e3:.3g} ms",
            f"{r['achieved_GBps']:.2f}",
            f"{r['floor_seconds'] * 1e3:.3g} ms",
            f"{r['time_over_floor']:.1f}x",
        )
    console.print(t2)
    console.print(anchor_table(result["anchors"]))


def anchor_table(anchors: list[dict]) -> Any:
    """The anchors at H 1000, M 10^4, k 16 as a rich table (also used by ``run_all.py``)."""
    from rich.table import Table

    t3 = Table(
        title="discrete posterior, H 1000, M 10^4, k 16, N 5 (medians of "
        f"{anchors[0].get('repeats', '?')} interleaved repeats; floor = the faster of the "
        "2 / 8 MiB GEMM + exp; goals: shared <= 1.2x floor, per-demo <= 1.5x shared)"
    )
    for col in ("data", "exp in < -708", "floor 2 / 8 MiB", "numpy LSE", "shared", "per-demo",
                "loop (extrap.)", "shared/floor", "per-demo/shared", "numpy/shared",
                "loop/shared"):  # fmt: skip
        t3.add_column(col, justify="right")
    for r in anchors:
        sec = r["seconds"]
        t3.add_row(
            r["data"],
            f"{100 * r['exp_inputs_below_-708']:.1f} %",
            f"{sec['floor_2MiB'] * 1e3:.1f} / {sec['floor_8MiB'] * 1e3:.1f} ms",
            *(f"{sec[n] * 1e3:.1f} ms" for n in ("numpy_lse", "shared", "per_demo")),
            f"{r['loop_seconds_extrapolated']:.2f} s",
            f"{r['shared_over_floor']:.2f}x",
            f"{r['per_demo_over_shared']:.2f}x",
            f"{r['numpy_over_shared']:.2f}x",
            f"{r['loop_over_shared']:.0f}x",
        )
    return t3


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small grid, seconds")
    parser.add_argument("--out", default="benchmarks/results/discrete.json")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--loop-cap", type=int, default=None, help="max reward evaluations of the loop per cell"
    )
    parser.add_argument(
        "--anchors-only", action="store_true", help="only the H 1000, M 10^4, k 16 anchors"
    )
    parser.add_argument("--repeats", type=int, default=None, help="interleaved anchor repeats")
    args = parser.parse_args(argv)
    machine = {
        "platform": platform.platform(),
        "numpy": np.__version__,
        "cpu_count": os.cpu_count(),
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }
    anchor_repeats = args.repeats or (5 if args.quick else 15)
    if args.anchors_only:
        result = {"machine": machine, "anchors": bench_anchors(anchor_repeats, args.seed)}
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2))
        from rich.console import Console

        Console(width=max(Console().width, 150)).print(anchor_table(result["anchors"]))
        print(f"wrote {out}")
        return result
    if args.quick:
        grid = {"H": [6, 100], "M": [100, 1000], "k": [2, 16]}
        cap, repeats = args.loop_cap or 20_000, 2
        bw_args = {"nbytes": 32 << 20, "m": 250_000, "k": 16, "hs": [1, 6]}
    else:
        grid = {"H": [6, 100, 1000], "M": [100, 1000, 10_000, 100_000], "k": [2, 16]}
        cap, repeats = args.loop_cap or 200_000, 3
        bw_args = {"nbytes": 128 << 20, "m": 1_000_000, "k": 16, "hs": [1, 6, 100]}
    result = {
        "machine": machine,
        "settings": {
            "quick": args.quick,
            "loop_cap": cap,
            "repeats": repeats,
            "num_demos": NUM_DEMOS,
            "beta": BETA,
            "feature_scale": FEATURE_SCALE,
        },
        "vs_loop": bench_vs_loop(grid, cap, repeats, args.seed),
        "loop_check": _correctness(args.seed),
        "bandwidth": bench_bandwidth(repeats=repeats, seed=args.seed, **bw_args),
        "anchors": bench_anchors(anchor_repeats, args.seed),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    _print(result)
    print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
