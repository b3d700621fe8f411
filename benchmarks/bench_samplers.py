"""Benchmark of the continuous-posterior samplers (effective samples per second).

For k in {4, 16}, M in {1e2, 1e4, 1e6} and beta in {1, 10} it builds a synthetic posterior
(random standard-normal features, M alternatives in one shared choice set, standard-normal
prior, 5 demonstrations drawn *from the Boltzmann model* at the row's beta with a true
theta*, a seeded random unit vector; see :func:`synthetic_posterior`), runs
single-chain MH, 64-chain RWMH and the fast methods on it, and reports bulk ESS per second
(min over dimensions), the max R-hat, and whether the posterior means lie within 3 MCSE of a
long reference run (HMC with 4x the draws, or IMH with 2x at M = 1e6, and another seed).

ESS/s is computed over the wall time of the whole call, the ArviZ diagnostics included
(``wall s``); ``PosteriorSamples.seconds`` (set-up, Laplace, warm-up and sampling, without the
diagnostics) is printed beside it. ``--demos uniform`` gives the earlier problem, demos drawn
uniformly from the choice set whatever beta: a much easier posterior at beta = 10 (the demos
are then not the high-reward alternatives a rational demonstrator picks), kept only for
comparison with older results.

Run::

    python benchmarks/bench_samplers.py --quick          # M <= 1e4, short runs (~1-2 min)
    python benchmarks/bench_samplers.py                  # everything (M = 1e6 included)
    python benchmarks/bench_samplers.py --ms 1000000 --ks 16 --betas 1

    python benchmarks/bench_samplers.py --quick --joint  # beta inferred too (see below)

``--prior sphere`` uses a uniform prior on the unit sphere for theta instead of N(0, I) (the
natural combination with ``--joint``: direction on the sphere, scale beta). With ``--joint``
beta is not fixed but inferred jointly with theta under a Gamma(2, 2 / beta)
prior (prior mean = the row's beta): ESS/s, R-hat and the reference check then cover beta
too, and the results go to ``results/samplers_joint.json`` unless ``--out`` is given.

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
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

import choiceset as cs  # noqa: E402

#: How the benchmark's demonstrations are drawn: "boltzmann" (the model) or "uniform".
DEMOS = "boltzmann"


def true_theta(k: int, seed: int) -> np.ndarray:
    """The documented true reward weights of the benchmark: a uniformly random unit vector
    (an N(0, I_k) draw, normalised), so that rewards have unit standard deviation over the
    standard-normal features and beta alone sets how rational the demonstrator is."""
    th = np.random.default_rng([seed, k, 7919]).standard_normal(k)
    return th / np.linalg.norm(th)


def synthetic_posterior(
    k: int, m: int, beta: float, seed: int, num_demos: int = 5
) -> tuple[np.ndarray, np.ndarray]:
    """``(demo_features (num_demos, k), choice_set (m, k))`` of the benchmark.

    Features are i.i.d. standard normal. With ``DEMOS == "boltzmann"`` (the default) the
    ``num_demos`` demonstrations are i.i.d. Boltzmann choices from the one shared set,
    ``P(xi) ~ exp(beta * theta* . Phi(xi))`` with ``theta* = true_theta(k, seed)``, i.e. data
    from the model that the posterior assumes; with ``"uniform"`` they are uniform draws from
    the set (whatever beta: the earlier, much easier problem).
    """
    rng = np.random.default_rng([seed, k, m])
    feats = rng.standard_normal((m, k))
    if DEMOS == "uniform":
        return feats[rng.choice(m, size=num_demos)], feats
    logits = beta * (feats @ true_theta(k, seed))
    p = np.exp(logits - logits.max())
    return feats[rng.choice(m, size=num_demos, p=p / p.sum())], feats


def _plan(m: int, quick: bool) -> dict[str, dict]:
    """Per-method settings by regime: chains, warm-up, draws (smaller for big M and --quick).

    Chains per regime: at M = 1e2 an evaluation is Python overhead, so many chains (1024 IMH,
    256 HMC) are nearly free; at M >= 1e4 the cost is proportional to chains x M, so few,
    longer chains (16-32) waste less on warm-up and give R-hat enough draws per chain
    (R-hat - 1 is about 1 / (2 ESS per split chain) even for a converged sampler). The
    ``auto`` rows at M >= 1e4 take the library's default chains (``default_chains``), i.e.
    what a user who names no ``num_chains`` gets.
    """
    scale = 0.5 if quick else 1.0
    if m <= 100:
        plan = {
            "mh": dict(num_samples=5000, warmup=1000),
            "rwmh": dict(num_chains=64, num_samples=1000, warmup=1000),
            "imh": dict(num_chains=1024, num_samples=300, warmup=60),
            "hmc": dict(num_chains=256, num_samples=500, warmup=200),
            "auto": dict(num_chains=1024, num_samples=300, warmup=None),
        }
    elif m <= 10_000:
        plan = {
            "mh": dict(num_samples=3000, warmup=1000),
            "rwmh": dict(num_chains=64, num_samples=1000, warmup=1000),
            "imh": dict(num_chains=32, num_samples=1000, warmup=100),
            "hmc": dict(num_chains=16, num_samples=1000, warmup=300),
            # the library's default chains (default_chains: 8 at k 16, 16 at k 4)
            "auto": dict(num_chains=None, num_samples=1000, warmup=None),
            # the study's budget: stop at min bulk ESS 400 with R-hat <= 1.01, or after 20 s
            "auto-budget": dict(
                num_chains=None, num_samples=8000, warmup=None, target_ess=400, max_seconds=20
            ),
        }
    else:  # M = 1e6: one short baseline MH run for scale and the auto method only
        plan = {
            "mh": dict(num_samples=200, warmup=50),
            "auto": dict(num_chains=None, num_samples=800, warmup=None),  # default: 8 chains
        }
    for name, p in plan.items():
        if name != "auto-budget":  # its num_samples is only a cap
            p["num_samples"] = max(50, int(p["num_samples"] * scale))
    return plan


#: ``--joint``: infer beta under Gamma(2, 2 / beta); ``--prior``: the theta prior (set by
#: :func:`main`).
JOINT = False
PRIOR = "gaussian"


def _run(demos, feats, beta, method, seed, **kw):
    k = demos.shape[1]
    prior = cs.SpherePrior(k) if PRIOR == "sphere" else cs.GaussianPrior(np.zeros(k))
    kw = {k: v for k, v in kw.items() if v is not None}
    if JOINT:
        from choiceset._continuous import GammaPrior

        kw["rationality_prior"] = GammaPrior(2.0, 2.0 / beta)
        beta = None
    if method == "auto-budget":
        method = "auto"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        t0, c0 = time.perf_counter(), time.process_time()
        res = cs.sample_posterior(demos, feats, beta, prior=prior, method=method, rng=seed, **kw)
        wall = time.perf_counter() - t0  # diagnostics included
        cpu = time.process_time() - c0
    object.__setattr__(res, "wall_seconds", wall)  # a frozen dataclass: benchmark-only fields
    object.__setattr__(res, "cpu_seconds", cpu)
    return res


def _row(k, m, beta, method, res, ref, **extra) -> dict:
    err = np.abs(res.mean - ref.mean) / np.sqrt(res.mcse**2 + ref.mcse**2)
    rhat, min_ess = float(res.rhat.max()), float(res.ess.min())
    wall = float(getattr(res, "wall_seconds", res.seconds))
    cpu = float(getattr(res, "cpu_seconds", np.nan))
    if getattr(res, "rationality_samples", None) is not None:
        b_err = abs(res.rationality_mean - ref.rationality_mean) / np.hypot(
            res.rationality_mcse, ref.rationality_mcse
        )
        err = np.append(err, b_err)
        rhat, min_ess = max(rhat, res.rationality_rhat), min(min_ess, res.rationality_ess)
        extra = dict(extra, joint=True, rationality_mean=res.rationality_mean)
    return dict(
        k=k,
        M=m,
        beta=beta,
        method=method,
        resolved=res.method,
        chains=res.num_chains,
        draws=res.num_draws,
        ess_per_second=min_ess / wall,
        # CPU seconds of this process, all its threads (JAX's included): much less sensitive
        # than wall time to other users' load on a shared machine
        ess_per_cpu_second=min_ess / cpu,
        cpu_seconds=cpu,
        ess_per_sampling_second=res.ess_per_second,
        min_ess=min_ess,
        rhat=rhat,
        seconds=wall,
        sampling_seconds=res.seconds,
        acceptance=res.acceptance,
        max_err_mcse=float(err.max()),
        within_3_mcse=bool(err.max() <= 3.0),
        converged=bool(rhat <= 1.01 and min_ess >= 100),
        ref_rhat=float(ref.rhat.max()),
        stopped_by=getattr(res, "stopped_by", None),
        target_reached=getattr(res, "target_reached", None),
        **extra,
    )


def describe_problem(k: int, m: int, beta: float, demos: np.ndarray, feats: np.ndarray) -> str:
    """One line that says which posterior a block of rows measures."""
    prior = "uniform on the unit sphere" if PRIOR == "sphere" else "N(0, I)"
    if DEMOS == "uniform":
        how = "drawn UNIFORMLY from the set (not from the model; an easier posterior)"
    else:
        th = true_theta(k, 0)
        ranks = [int((feats @ th > d @ th).sum()) for d in demos]
        how = (
            f"drawn from the Boltzmann model at beta {beta:g}, theta* = true_theta({k}, 0) "
            f"(a random unit vector); reward ranks of the "
            f"demos in the set: {ranks}"
        )
    beta_txt = "inferred (Gamma(2, 2 / beta) prior)" if JOINT else f"beta {beta:g} fixed"
    return (
        f"problem: k {k}, M {m:g} standard-normal features in one shared set, {beta_txt}, "
        f"prior {prior}, {demos.shape[0]} demos {how}"
    )


def bench_one(k: int, m: int, beta: float, quick: bool, nuts: bool = False) -> list[dict]:
    demos, feats = synthetic_posterior(k, m, beta, seed=0)
    problem = describe_problem(k, m, beta, demos, feats)
    print(problem)
    plan = _plan(m, quick)
    if m <= 10_000:  # reference: 4x longer HMC, another seed
        ref_method, rp = "hmc", dict(plan["hmc"])
        rp["num_samples"] *= 4
    else:  # M = 1e6: the method auto picks, 2x longer, another seed
        ref_method = "auto"
        rp = dict(plan["auto"])
        rp["num_samples"] *= 2
    ref = _run(demos, feats, beta, ref_method, 999, **rp)
    rows = []
    for method, opts in plan.items():
        res = _run(demos, feats, beta, method, 1, **opts)
        rows.append(_row(k, m, beta, method, res, ref))
    if nuts and m <= 10_000:
        rows.extend(_bench_nuts(k, m, beta, demos, feats, ref, quick))
    for r in rows:
        r["problem"] = problem
    return rows


# -- NUTS baselines (only where jax + blackjax / numpyro are installed) --------------------------
class _Timed:
    """A PosteriorSamples-like record of an external sampler's draws (for :func:`_row`)."""

    def __init__(
        self, method: str, samples: np.ndarray, seconds: float, acceptance: float, cpu: float
    ):
        from choiceset._continuous._diagnostics import summarize

        self.method, self.samples, self.seconds = method, samples, seconds
        t0, c0 = time.perf_counter(), time.process_time()
        self.ess, self.rhat, self.mcse = summarize(samples)
        self.wall_seconds = seconds + time.perf_counter() - t0  # the same diagnostics counted
        self.cpu_seconds = cpu + time.process_time() - c0
        self.mean = samples.reshape(-1, samples.shape[2]).mean(axis=0)
        self.num_chains, self.num_draws = samples.shape[:2]
        self.acceptance = acceptance
        self.ess_per_second = float(self.ess.min() / seconds)


def _jax_logdensity(demos, feats, beta):
    import jax.numpy as jnp
    from jax.scipy.special import logsumexp

    f = jnp.asarray(feats)
    sum_phi = jnp.asarray(demos.sum(axis=0))
    n = demos.shape[0]  # the demos are rows of the set already (choiceset adds missing ones)

    def logdensity(theta):
        return beta * theta @ sum_phi - n * logsumexp(beta * (f @ theta)) - 0.5 * theta @ theta

    return logdensity


#: NUTS runs of ``--nuts`` (label, library, dense mass, key); ``--issue`` keeps the ones in
#: :data:`ISSUE_NUTS` (the second BlackJAX call reuses the compiled function; NumPyro re-traces
#: part of it on a second call, which is why its first call is the one kept).
NUTS_RUNS = (
    ("blackjax-nuts (+compile)", "blackjax", False, 0),
    ("blackjax-nuts", "blackjax", False, 1),
    ("numpyro-nuts (+compile)", "numpyro", False, 0),
    ("numpyro-nuts", "numpyro", False, 1),
    ("numpyro-nuts-dense (+compile)", "numpyro", True, 0),
    ("numpyro-nuts-dense", "numpyro", True, 1),
)
ISSUE_NUTS = ("blackjax-nuts (+compile)", "blackjax-nuts", "numpyro-nuts-dense (+compile)")
SELECTED_NUTS: tuple[str, ...] = tuple(r[0] for r in NUTS_RUNS)


def _bench_nuts(k, m, beta, demos, feats, ref, quick) -> list[dict]:
    rows: list[dict] = []
    try:
        import jax

        jax.config.update("jax_enable_x64", True)
    except ImportError:
        return rows
    chains, warm, draws = 4, 500, (500 if quick else 1000)
    logdensity = _jax_logdensity(demos, feats, beta)
    try:
        import blackjax

        def one_chain(x0, kw, kr):
            wa = blackjax.window_adaptation(blackjax.nuts, logdensity, target_acceptance_rate=0.8)
            (state, params), _ = wa.run(kw, x0, num_steps=warm)
            kernel = blackjax.nuts(logdensity, **params).step

            def body(s, kk):
                s, info = kernel(kk, s)
                return s, (s.position, info.acceptance_rate)

            _, (pos, acc) = jax.lax.scan(body, state, jax.random.split(kr, draws))
            return pos, acc

        run_chains = jax.jit(jax.vmap(one_chain))  # compiled once, on the first call

        def run_blackjax(key):
            k_init, k_warm, k_run = jax.random.split(key, 3)
            init = 0.1 * jax.random.normal(k_init, (chains, k))
            pos, acc = run_chains(
                init, jax.random.split(k_warm, chains), jax.random.split(k_run, chains)
            )
            return np.asarray(pos), float(np.mean(np.asarray(acc)))

        for label, key in (("blackjax-nuts (+compile)", 0), ("blackjax-nuts", 1)):
            if label not in SELECTED_NUTS:
                continue
            t0, c0 = time.perf_counter(), time.process_time()
            pos, acc = run_blackjax(jax.random.PRNGKey(key))
            sec, cpu = time.perf_counter() - t0, time.process_time() - c0
            rows.append(_row(k, m, beta, label, _Timed(label, pos, sec, acc, cpu), ref))
    except ImportError:
        pass
    try:
        import numpyro
        from numpyro.infer import MCMC, NUTS

        for dense in (False, True):
            kern = NUTS(potential_fn=lambda th: -logdensity(th), dense_mass=dense)
            mc = MCMC(
                kern,
                num_warmup=warm,
                num_samples=draws,
                num_chains=chains,
                chain_method="vectorized",
                progress_bar=False,
            )
            name = "numpyro-nuts" + ("-dense" if dense else "")
            for label, key in ((name + " (+compile)", 0), (name, 1)):
                if label not in SELECTED_NUTS:
                    continue
                init = 0.1 * np.random.default_rng(key).standard_normal((chains, k))
                t0, c0 = time.perf_counter(), time.process_time()
                mc.run(
                    jax.random.PRNGKey(key),
                    init_params=jax.numpy.asarray(init),
                    extra_fields=("accept_prob",),
                )
                pos = np.asarray(mc.get_samples(group_by_chain=True))
                sec, cpu = time.perf_counter() - t0, time.process_time() - c0
                acc = float(np.mean(mc.get_extra_fields()["accept_prob"]))
                rows.append(_row(k, m, beta, label, _Timed(label, pos, sec, acc, cpu), ref))
        del numpyro
    except ImportError:
        pass
    return rows


# -- the issue's five regimes against the anchors, with repeats ------------------------------
#: (k, M, beta) of the performance goals: ours >= 10x the best converged anchor, and at
#: k 16, M 10^4, beta 10 also under 20 s of wall time.
ISSUE_ROWS = ((4, 100, 1.0), (16, 100, 10.0), (4, 10_000, 1.0), (16, 10_000, 10.0),
              (16, 1_000_000, 1.0))  # fmt: skip
GOAL_RATIO = 10.0
GOAL_WALL = {(16, 10_000, 10.0): 20.0}
OURS = ("auto", "auto-budget")
NUMPY_ANCHORS = ("rwmh", "mh")  # 64-chain NumPy random-walk MH; the paper's one-chain MH


def _ok(r: dict) -> bool:
    return bool(r["converged"] and r["within_3_mcse"])


def _issue_plan(m: int) -> dict[str, dict]:
    plan = {name: opts for name, opts in _plan(m, quick=False).items()
            if name in OURS or name in NUMPY_ANCHORS}  # fmt: skip
    if m > 10_000:  # a short 64-chain RWMH for scale (1000 + 1000 steps would take minutes)
        plan["rwmh"] = dict(num_chains=64, num_samples=200, warmup=200)
    return plan


def bench_issue(repeats: int, nuts: bool, big_repeats: int = 1) -> tuple[list[dict], list[dict]]:
    """Every row of :data:`ISSUE_ROWS`: ours and the NumPy anchors ``repeats`` times
    interleaved (seeds 1..repeats; ``big_repeats`` at M = 10^6), the NUTS anchors once."""
    rows: list[dict] = []
    summary: list[dict] = []
    for k, m, beta in ISSUE_ROWS:
        demos, feats = synthetic_posterior(k, m, beta, seed=0)
        problem = describe_problem(k, m, beta, demos, feats)
        print(problem, flush=True)
        # reference: 4x longer HMC (2x longer auto at M = 10^6), another seed
        ref_method, times = ("hmc", 4) if m <= 10_000 else ("auto", 2)
        rp = dict(_plan(m, False)[ref_method])
        rp["num_samples"] *= times
        ref = _run(demos, feats, beta, ref_method, 999, **rp)
        plan = _issue_plan(m)
        block: list[dict] = []
        for rep in range(repeats if m <= 10_000 else big_repeats):
            for method, opts in plan.items():
                res = _run(demos, feats, beta, method, 1 + rep, **opts)
                block.append(_row(k, m, beta, method, res, ref, repeat=rep))
        if nuts and m <= 10_000:  # 4 chains x 1000 draws: enough for R-hat <= 1.01
            block.extend(_bench_nuts(k, m, beta, demos, feats, ref, quick=False))
        for r in block:
            r["problem"] = problem
        _print(block)
        rows.extend(block)
        summary.append(_summarise(k, m, beta, block, problem))
    return rows, summary


def _summarise(k: int, m: int, beta: float, block: list[dict], problem: str) -> dict:
    by: dict[str, list[dict]] = {}
    for r in block:
        by.setdefault(r["method"], []).append(r)
    med = {}
    for name, rs in by.items():
        ess_s = [r["ess_per_second"] for r in rs]
        med[name] = {
            "ess_per_cpu_second": float(np.median([r["ess_per_cpu_second"] for r in rs])),
            "resolved": rs[0]["resolved"],
            "ess_per_second": float(np.median(ess_s)),
            "ess_per_second_min_max": [float(min(ess_s)), float(max(ess_s))],
            "wall_s": float(np.median([r["seconds"] for r in rs])),
            "wall_s_max": float(max(r["seconds"] for r in rs)),
            "rhat_max": float(max(r["rhat"] for r in rs)),
            "ok": sum(_ok(r) for r in rs),
            "runs": len(rs),
            "stopped_by": rs[0].get("stopped_by"),
        }
    anchors = {n: v for n, v in med.items() if n not in OURS}
    converged = {n: v for n, v in anchors.items() if 2 * v["ok"] > v["runs"]}
    pool = converged or anchors
    best = max(pool, key=lambda n: pool[n]["ess_per_second"])
    out = {"k": k, "M": m, "beta": beta, "problem": problem, "methods": med,
           "best_anchor": best, "best_anchor_converged": bool(converged)}  # fmt: skip
    for name in OURS:
        if name in med:
            ratio = med[name]["ess_per_second"] / pool[best]["ess_per_second"]
            wall_goal = GOAL_WALL.get((k, m, beta))
            out[f"{name}_ratio"] = ratio
            out[f"{name}_cpu_ratio"] = (
                med[name]["ess_per_cpu_second"] / pool[best]["ess_per_cpu_second"]
            )
            out[f"{name}_meets_goal"] = bool(
                ratio >= GOAL_RATIO
                and 2 * med[name]["ok"] > med[name]["runs"]
                and (wall_goal is None or med[name]["wall_s"] < wall_goal)
            )
    return out


def summary_table(summary: list[dict], repeats: str = "") -> Any:
    """The issue's goals table (also printed by ``run_all.py``)."""
    from rich.table import Table

    t = Table(
        title="samplers vs the best converged anchor (ESS/s = min bulk ESS / wall s of the "
        "call, set-up, Laplace, warm-up, compile and diagnostics included; medians"
        f"{repeats}; ok = R-hat <= 1.01, ESS >= 100, means within 3 MCSE of a long reference; "
        f"goal >= {GOAL_RATIO:g}x, and < 20 s wall at k 16, M 1e4, beta 10; 'per CPU s': the "
        "same ratios from ESS per CPU second of the process, less sensitive to other users' "
        "load)"
    )
    for col in ("k, M, beta", "auto: ESS/s (min-max) picks", "wall s", "ok",
                "budget: ESS/s", "wall s", "best anchor", "anchor ESS/s", "anchor wall s",
                "ratio auto / budget", "per CPU s", "goal met"):  # fmt: skip
        t.add_column(col, justify="right")
    for r in summary:
        a, best = r["methods"]["auto"], r["methods"][r["best_anchor"]]
        b = r["methods"].get("auto-budget")
        anchor = r["best_anchor"] + ("" if r["best_anchor_converged"] else " (NOT converged)")
        ratios = f"{r['auto_ratio']:.1f}x" + (
            f" / {r['auto-budget_ratio']:.1f}x" if b is not None else ""
        )
        cpu_ratios = f"{r['auto_cpu_ratio']:.1f}x" + (
            f" / {r['auto-budget_cpu_ratio']:.1f}x" if b is not None else ""
        )
        met = ("yes" if r["auto_meets_goal"] else "no") + (
            f" / {'yes' if r['auto-budget_meets_goal'] else 'no'}" if b is not None else ""
        )
        lo, hi = a["ess_per_second_min_max"]
        t.add_row(
            f"{r['k']}, {r['M']:.0e}, {r['beta']:g}",
            f"{a['ess_per_second']:,.0f} ({lo:,.0f}-{hi:,.0f}) {a['resolved']}",
            f"{a['wall_s']:.1f}",
            f"{a['ok']}/{a['runs']}",
            "-" if b is None else f"{b['ess_per_second']:,.0f} ({b['ok']}/{b['runs']} ok)",
            "-" if b is None else f"{b['wall_s']:.1f}",
            anchor,
            f"{best['ess_per_second']:,.1f} ({best['ok']}/{best['runs']} ok, "
            f"R-hat {best['rhat_max']:.2f})",
            f"{best['wall_s']:.1f}",
            ratios,
            cpu_ratios,
            met,
        )
    return t


def _print(rows: list[dict]) -> None:
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:  # pragma: no cover
        for r in rows:
            print(r)
        return
    t = Table(
        title="choiceset samplers: ESS/s = min bulk ESS / wall s of the call (set-up, Laplace, "
        "warm-up, compile and diagnostics included); 'sampling s' excludes the diagnostics"
    )
    for col in (
        "k",
        "M",
        "beta",
        "method",
        "chains",
        "ESS/s",
        "min ESS",
        "R-hat",
        "wall s",
        "sampling s",
        "CPU s",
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
            r["resolved"]
            + {"auto": "*", "auto-budget": f"* (budget: {r.get('stopped_by')})"}.get(
                r["method"], ""
            ),
            str(r["chains"]),
            f"{r['ess_per_second']:,.0f}",
            f"{r['min_ess']:,.0f}",
            f"{r['rhat']:.3f}",
            f"{r['seconds']:.2f}",
            f"{r['sampling_seconds']:.2f}",
            f"{r.get('cpu_seconds', float('nan')):.2f}",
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
    ap.add_argument(
        "--big-betas", default="1", help="betas of the M = 1e6 rows (default 1, as the issue)"
    )
    ap.add_argument("--nuts", action="store_true", help="also run BlackJAX / NumPyro NUTS")
    ap.add_argument(
        "--issue",
        action="store_true",
        help="the five goal regimes: ours and NumPy anchors --repeats times, NUTS once",
    )
    ap.add_argument("--repeats", type=int, default=3, help="--issue: interleaved repeats")
    ap.add_argument(
        "--big-repeats", type=int, default=1, help="--issue: repeats at M = 10^6 (slow)"
    )
    ap.add_argument("--joint", action="store_true", help="infer beta (Gamma(2, 2/beta) prior)")
    ap.add_argument("--prior", choices=("gaussian", "sphere"), default="gaussian")
    ap.add_argument(
        "--demos",
        choices=("boltzmann", "uniform"),
        default="boltzmann",
        help="how the demos are drawn (uniform: the earlier, easier problem)",
    )
    ap.add_argument(
        "--one-core",
        action="store_true",
        help="pin this process (ours and the NUTS anchors alike) to one CPU core",
    )
    args = ap.parse_args(argv)
    global JOINT, PRIOR, DEMOS
    JOINT, PRIOR, DEMOS = args.joint, args.prior, args.demos
    if args.one_core:
        # equal resources: NumPy runs one BLAS thread, but XLA's CPU client starts a thread
        # pool that spreads one NUTS run over every core the process may use (measured: 1.5
        # CPU-s per wall second on 2 cores); one core for the whole process makes both sides
        # single-core
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    if args.joint and args.nuts:
        ap.error("--nuts compares fixed-beta posteriors only")
    default_out = args.out == ap.get_default("out")
    if args.issue and default_out:
        args.out = str(Path(args.out).with_name("samplers_issue.json"))
    elif default_out:  # default file name by variant
        tag = "".join(
            [
                f"_{args.prior}" if args.prior != "gaussian" else "",
                "_joint" if args.joint else "",
                "_uniform_demos" if args.demos == "uniform" else "",
            ]
        )
        args.out = str(Path(args.out).with_name(f"samplers{tag}.json"))
    warnings.simplefilter("ignore")
    if args.issue:
        global SELECTED_NUTS
        SELECTED_NUTS = ISSUE_NUTS
        t0 = time.perf_counter()
        rows, summary = bench_issue(args.repeats, args.nuts, args.big_repeats)
        from rich.console import Console

        Console(width=200).print(summary_table(summary, f" of {args.repeats} repeats"))
        out = Path(args.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        meta = dict(
            seconds=time.perf_counter() - t0,
            machine=platform.platform(),
            python=platform.python_version(),
            command=" ".join(["python benchmarks/bench_samplers.py", *(argv or sys.argv[1:])]),
            blas_threads=os.environ.get("OPENBLAS_NUM_THREADS"),
            repeats=args.repeats,
            big_repeats=args.big_repeats,
            nuts=list(ISSUE_NUTS) if args.nuts else [],
            demos=args.demos,
            cores=len(os.sched_getaffinity(0)),
            seconds_note="ess_per_second and seconds: wall time of the call, diagnostics included",
        )
        out.write_text(json.dumps({"meta": meta, "rows": rows, "summary": summary}, indent=1))
        print(f"wrote {out}")
        return
    ms = args.ms or ("100,10000" if args.quick else "100,10000,1000000")
    rows: list[dict] = []
    t0 = time.perf_counter()
    for m in [int(float(x)) for x in ms.split(",")]:
        for k in [int(x) for x in args.ks.split(",")]:
            betas = args.big_betas if m > 10_000 else args.betas
            for beta in [float(x) for x in betas.split(",")]:
                new = bench_one(k, m, beta, args.quick, nuts=args.nuts)
                rows.extend(new)
                _print(new)
    _print(rows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = dict(
        quick=args.quick,
        seconds=time.perf_counter() - t0,
        machine=platform.platform(),
        python=platform.python_version(),
        command=" ".join(["python benchmarks/bench_samplers.py", *(argv or sys.argv[1:])]),
        blas_threads=os.environ.get("OPENBLAS_NUM_THREADS"),
        demos=args.demos,
        true_theta="true_theta(k, 0): np.random.default_rng([0, k, 7919]).standard_normal(k), "
        "normalised to unit length",
        seconds_note="ess_per_second and seconds: wall time of the call, diagnostics included",
    )
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
