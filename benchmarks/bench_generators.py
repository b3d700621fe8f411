"""Benchmark of the counterfactual generators (``choiceset.generators``).

Seconds per demonstration of each generator (noisy, sparse Eq. 5, consistent Eq. 6, with the
default :class:`~choiceset.generators.GeneratorConfig`) on

- the registered Lavaworld task (T = 20, affine dynamics), demos at rationality 0..5;
- a 2-D single-integrator point mass (affine, box bounds |u| <= 1) at T = 20, 50, 100, 200;
- the same point mass with ``tanh`` inputs (nonlinear dynamics, Levenberg-Marquardt) at
  T = 12 and 50.

Side by side in the same run, the previous designs of two generators: sparse inputs over the
whole input box (``dominated=False``) and consistent inputs solved over the whole trajectory
(``mode="global"``); the table gives the default's time as a ratio of theirs.

Besides time it records the worst certificate reached (sparse: duality gap relative to
||xi - g(0)||^2; consistent: KKT residual) and the worst error of the achieved fraction, so a
faster solver that stopped certifying would show. Old-vs-new is not possible in one run:
absolute numbers are printed (a rich table) and written to
``benchmarks/results/generators.json``; before/after numbers are in docs/generators.md.

Run: ``python benchmarks/bench_generators.py [--quick] [--out PATH]``. Timings on a shared
machine are noisy: each number is the best of ``--repeats`` passes over the demos.
BLAS threads are pinned to 1 unless already set (as in the other benchmarks).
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

from choiceset.generators import (  # noqa: E402
    KINDS,
    ConsistentConfig,
    GeneratorConfig,
    SparseConfig,
    generate_counterfactuals,
)

#: The previous designs, timed beside the defaults: (row key, generator kind, config).
ALTERNATIVES = (
    ("sparse_box", "sparse", GeneratorConfig(sparse=SparseConfig(dominated=False))),
    (
        "consistent_global",
        "consistent",
        GeneratorConfig(consistent=ConsistentConfig(mode="global")),
    ),
)
from choiceset.tasks import Demonstration  # noqa: E402
from choiceset.tasks.toy import PointMass, TanhMass  # noqa: E402

#: The previous designs, timed beside the defaults: (row key, generator kind, config).
ALTERNATIVES = (
    ("sparse_box", "sparse", GeneratorConfig(sparse=SparseConfig(dominated=False))),
    (
        "consistent_global",
        "consistent",
        GeneratorConfig(consistent=ConsistentConfig(mode="global")),
    ),
)


def point_mass_demos(model: PointMass, n: int, seed: int) -> list[Demonstration]:
    """Smooth inputs plus noise, clipped to the box (the test suite's demo shape)."""
    rng = np.random.default_rng(seed)
    T = model.horizon
    t = np.linspace(0, 1, T)[:, None]
    base = np.hstack([np.sin(3 * t), np.cos(2 * t)]) * 0.6
    out = []
    for _ in range(n):
        u = np.clip(base + 0.3 * rng.standard_normal((T, 2)), model.input_low, model.input_high)
        ctx = rng.normal(size=2)
        out.append(Demonstration(ctx, u, model.rollout(u[None], ctx)[0]))
    return out


def lavaworld_demos(n: int, seed: int) -> tuple[Any, list[Demonstration]]:
    from choiceset.tasks import make

    task = make("lavaworld-v0")
    rng = np.random.default_rng(seed)
    ctxs = task.sample_contexts(n, rng)
    betas = np.linspace(0.0, 5.0, n)
    demos = []
    for c, b in zip(ctxs, betas, strict=True):
        u = task.human.demonstrate(c, float(b), rng)
        demos.append(Demonstration(c, u, task.model.rollout(u[None], c)[0]))
    return task.model, demos


def bench_case(model: Any, demos: list[Demonstration], repeats: int) -> dict[str, Any]:
    cfg = GeneratorConfig()
    row: dict[str, Any] = {}
    for kind in KINDS:
        best = np.inf
        outs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            outs = [generate_counterfactuals(d, model, 1, cfg, kinds=kind) for d in demos]
            best = min(best, time.perf_counter() - t0)
        cert, frac_err = np.nan, np.nan
        if kind != "noisy":
            certs, errs = [], []
            params = (
                cfg.sparse.effort_fractions if kind == "sparse" else cfg.consistent.change_fractions
            )
            for d, o in zip(demos, outs, strict=True):
                c = o.meta["certificate"]
                if kind == "sparse":
                    c = c / max(_zero_scale(model, d), 1e-300)
                certs.append(np.nanmax(c) if np.any(np.isfinite(c)) else np.nan)
                errs.append(float(np.max(np.abs(o.meta["achieved"] - np.asarray(params)))))
            fin = [c for c in certs if np.isfinite(c)]
            cert = float(max(fin)) if fin else float("nan")
            frac_err = float(max(errs))
        row[kind] = {
            "s_per_demo": best / len(demos),
            "worst_certificate": cert,
            "worst_fraction_error": frac_err,
        }
    for key, kind, alt in ALTERNATIVES:
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            for d in demos:
                generate_counterfactuals(d, model, 1, alt, kinds=kind)
            best = min(best, time.perf_counter() - t0)
        row[key] = {"s_per_demo": best / len(demos)}
    return row


def _zero_scale(model: Any, demo: Demonstration) -> float:
    """||xi - g(0)||^2, the scale of the sparse certificate's tolerance."""
    z = model.rollout(np.zeros((1, model.horizon, model.input_dim)), demo.context)[0]
    return float(np.sum((demo.states - z) ** 2))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few demos, smaller horizons")
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--out", default="benchmarks/results/generators.json")
    args = ap.parse_args(argv)
    quick = args.quick
    repeats = args.repeats or (1 if quick else 2)
    n = 2 if quick else 6
    cases: list[tuple[str, Any, list[Demonstration]]] = []
    lw_model, lw_demos = lavaworld_demos(n if quick else 11, seed=0)
    cases.append(("lavaworld T=20", lw_model, lw_demos))
    for T in (20, 50) if quick else (20, 50, 100, 200):
        m = PointMass(horizon=T)
        cases.append((f"point mass T={T}", m, point_mass_demos(m, n if T < 200 else 3, T)))
    for T in (12,) if quick else (12, 50):
        m = TanhMass(horizon=T)
        cases.append((f"tanh mass T={T}", m, point_mass_demos(m, 2 if T > 12 else n, T)))
    results = []
    for name, model, demos in cases:
        row = bench_case(model, demos, repeats)
        results.append({"case": name, "n_demos": len(demos), **row})
        print(
            f"{name}: " + ", ".join(f"{k} {row[k]['s_per_demo']:.4f}s" for k in KINDS), flush=True
        )
    _print_table(results)
    payload = {
        "benchmark": "generators",
        "quick": quick,
        "repeats": repeats,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "machine": platform.machine(),
        "results": results,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(payload, indent=2, allow_nan=True))
    print(f"wrote {out}")
    return payload


def _print_table(results: list[dict[str, Any]]) -> None:
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:  # pragma: no cover
        print(json.dumps(results, indent=2))
        return
    t = Table(title="counterfactual generators: seconds per demonstration (best of repeats)")
    t.add_column("case")
    t.add_column("demos", justify="right")
    for k in KINDS:
        t.add_column(f"{k} s", justify="right")
    t.add_column("sparse / box", justify="right")
    t.add_column("consistent / global", justify="right")
    t.add_column("sparse gap/scale", justify="right")
    t.add_column("consistent KKT", justify="right")
    t.add_column("frac err", justify="right")
    for r in results:
        fe = np.nanmax(
            [r["sparse"]["worst_fraction_error"], r["consistent"]["worst_fraction_error"]]
        )
        t.add_row(
            r["case"],
            str(r["n_demos"]),
            *(f"{r[k]['s_per_demo']:.4f}" for k in KINDS),
            f"{r['sparse']['s_per_demo'] / r['sparse_box']['s_per_demo']:.2f}x",
            f"{r['consistent']['s_per_demo'] / r['consistent_global']['s_per_demo']:.2f}x",
            f"{r['sparse']['worst_certificate']:.1e}",
            f"{r['consistent']['worst_certificate']:.1e}",
            f"{fe:.1e}",
        )
    Console(width=160).print(t)


if __name__ == "__main__":
    main()
