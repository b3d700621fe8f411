"""Run the benchmarks in one go (``make bench``) and print the goal tables side by side.

    python benchmarks/run_all.py            # the goal tables: samplers, discrete, engine, perf
                                            # (perf: a Lander cell before/now, a cell per task,
                                            # `choiceset learn`, import times), the study kit's
                                            # replay wait under 20 participants
    python benchmarks/run_all.py --nuts     # with the NUTS anchors (needs the `bench` extra)
    python benchmarks/run_all.py --all      # also every other benchmark (generators, robust,
                                            # the full discrete grid)
    python benchmarks/run_all.py --quick    # a short smoke run (fewer repeats)
    python benchmarks/run_all.py --reproduce   # also `choiceset reproduce` quick (15-20 min on
                                               # 2 loaded cores): CPU-s per task and stage

Each benchmark runs in its own process, one after the other (never side by side, so that they
do not compete for the cores), writes its JSON under ``benchmarks/results/`` and prints its own
tables; at the end the goal tables are printed together with the machine description and
the machine's load, and the whole summary is saved as ``benchmarks/results/run_all.txt`` and
``run_all.json``. Benchmarks never assert on time: read the ratios within one run, not the
absolute numbers (on a shared machine the load of other users changes them).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

# one BLAS thread in every benchmark process (each script also sets this itself)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
#: Further benchmarks of ``--all`` (a script missing from this checkout is skipped).
OTHERS = (
    "bench_generators.py",
    "bench_robust.py",
    "bench_swarm.py",
    "bench_arm.py",
    "bench_study.py",
    "bench_sphere.py",
)


def machine() -> dict:
    """What the numbers were measured on."""
    import numpy as np
    import scipy

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return {
        "platform": platform.platform(),
        "cpu": cpu,
        "cores": cores,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }


def _load() -> float:
    return os.getloadavg()[0]


def _run(script: str, *args: str) -> tuple[int, float, list[float]]:
    """Run one benchmark script; return its status, wall seconds and 1-min load before/after."""
    cmd = [sys.executable, str(HERE / script), *args]
    print(f"\n=== {script} {' '.join(args)} ===", flush=True)
    before = _load()
    t0 = time.perf_counter()
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=1"}
    status = subprocess.call(cmd, env=env)
    return status, time.perf_counter() - t0, [before, _load()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    ap.add_argument("--nuts", action="store_true", help="NUTS anchors (the `bench` extra)")
    ap.add_argument("--all", action="store_true", help="also the other benchmarks")
    ap.add_argument(
        "--reproduce", action="store_true", help="also choiceset reproduce (CPU-s per stage)"
    )
    ap.add_argument(
        "--rerun",
        choices=("samplers", "discrete", "engine", "perf", "reproduce"),
        action="append",
        default=None,
        help="rerun only this part (repeatable) and print the tables with the saved others",
    )
    args = ap.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    reps = 1 if args.quick else 3
    tag = "_quick" if args.quick else ""
    files = {
        "samplers": RESULTS / f"samplers_issue{tag}.json",
        "discrete": RESULTS / f"discrete_anchors{tag}.json",
        "engine": RESULTS / f"engine{tag}.json",
        "perf": RESULTS / f"perf{tag}.json",
        "reproduce": RESULTS / "reproduce.json",
        "study": RESULTS / "study_load.json",
    }
    info = {"machine": machine(), "load_1min_start": _load(), "runs": {}}
    t_all = time.perf_counter()
    plan = [
        ("samplers", "bench_samplers.py",
         ["--issue", "--repeats", str(reps), "--out", str(files["samplers"]), "--one-core"]
         + (["--nuts"] if args.nuts else [])),
        ("discrete", "bench_discrete.py",
         ["--anchors-only", "--repeats", "5" if args.quick else "15",
          "--out", str(files["discrete"])]),
        ("engine", "bench_engine.py",
         ["--repeats", str(reps), "--out", str(files["engine"])]),
        ("perf", "bench_perf.py",
         ["--out", str(files["perf"])] + (["--quick"] if args.quick else [])),
        ("study", "bench_study_load.py", ["--participants", "20"]),
    ] + ([("reproduce", "bench_reproduce.py", ["--out", str(files["reproduce"])])]
         if args.reproduce or "reproduce" in (args.rerun or []) else [])  # fmt: skip
    status = 0
    if args.rerun:  # keep the saved record of the parts not rerun
        saved = RESULTS / ("run_all_quick.json" if args.quick else "run_all.json")
        if saved.exists():
            old = json.loads(saved.read_text())
            info["runs"] = {n: r for n, r in old.get("runs", {}).items() if n not in args.rerun}
            info["rerun"] = sorted(set(args.rerun))
            info["load_1min_start"] = old.get("load_1min_start", info["load_1min_start"])
            info["first_run_seconds"] = old.get("seconds")
        plan = [p for p in plan if p[0] in args.rerun]
    for name, script, extra in plan:
        rc, wall, load = _run(script, *extra)
        info["runs"][name] = {"status": rc, "wall_s": wall, "load_1min": load, "args": extra}
        status |= rc
    if args.all:
        rc, wall, load = _run("bench_discrete.py", *(["--quick"] if args.quick else []))
        status |= rc
        for script in (s for s in OTHERS if (HERE / s).exists()):
            rc, wall, load = _run(script, *(["--quick"] if args.quick else []))
            info["runs"][script] = {"status": rc, "wall_s": wall, "load_1min": load}
            status |= rc
    info["load_1min_end"] = _load()
    info["seconds"] = time.perf_counter() - t_all
    if info.get("first_run_seconds"):
        info["rerun_seconds"] = info["seconds"]
        info["seconds"] = info["first_run_seconds"]
    _summary(info, files, args)
    return status


def _summary(info: dict, files: dict[str, Path], args: argparse.Namespace) -> None:
    sys.path.insert(0, str(HERE))
    from rich.console import Console

    import bench_discrete
    import bench_engine
    import bench_perf
    import bench_reproduce
    import bench_samplers
    import bench_study_load

    txt = RESULTS / ("run_all_quick.txt" if args.quick else "run_all.txt")  # beside the JSONs
    console = Console(width=200, record=True)
    m = info["machine"]
    console.print(
        f"\n=== run_all: the goal tables, one run ({info['seconds'] / 60:.1f} min) ===\n"
        f"machine: {m['cpu']}, {m['cores']} cores, {m['platform']}, Python {m['python']}, "
        f"NumPy {m['numpy']}, SciPy {m['scipy']}, BLAS threads {m['blas_threads'] or 'default'}\n"
        f"contention: 1-min load average {info['load_1min_start']:.1f} at the start, "
        f"{info['load_1min_end']:.1f} at the end; per benchmark (before/after): "
        + ", ".join(
            f"{n} {r['load_1min'][0]:.1f}/{r['load_1min'][1]:.1f}" for n, r in info["runs"].items()
        )
        + ". A load above 0 is other users' work on the same cores: read the ratios (measured "
        "side by side, interleaved), not the absolute times."
        + (
            f" Rerun later, alone: {', '.join(info['rerun'])} (the other tables are the saved "
            "ones of the run)."
            if info.get("rerun")
            else ""
        )
    )
    data = {}
    for name, path in files.items():
        if not path.exists() and name == "reproduce":  # only with --reproduce
            continue
        if not path.exists():
            console.print(f"[red]{name}: no results ({path} missing)[/red]")
            continue
        data[name] = json.loads(path.read_text())
    if "samplers" in data:
        meta = data["samplers"]["meta"]
        reps = meta.get("repeats")
        cores = meta.get("cores")
        where = f" of {reps}"
        if cores:
            where += f"; the process (ours and NUTS) on {cores} core(s)"
        console.print(bench_samplers.summary_table(data["samplers"]["summary"], where))
        if not data["samplers"]["meta"].get("nuts"):
            console.print("  (no NUTS anchors: run with --nuts and the `bench` extra installed)")
    if "discrete" in data:
        console.print(bench_discrete.anchor_table(data["discrete"]["anchors"]))
    if "engine" in data:
        console.print(bench_engine.engine_table(data["engine"]))
    if "perf" in data:
        console.print(bench_perf.perf_table(data["perf"]))
    if "study" in data:
        console.print(bench_study_load.study_table(data["study"]))
    if "reproduce" in data and "stages" in data["reproduce"]:
        console.print(bench_reproduce.reproduce_table(data["reproduce"]))
    txt.write_text(console.export_text())
    info["files"] = {k: str(v) for k, v in files.items()}
    txt.with_suffix(".json").write_text(json.dumps(info, indent=2))
    print(f"wrote {txt} and {txt.with_suffix('.json')}")


if __name__ == "__main__":
    raise SystemExit(main())
