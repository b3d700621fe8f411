"""Where the time of ``choiceset reproduce`` goes: CPU seconds per task and per stage.

Runs ``python -m choiceset reproduce`` (the quick spec, every available task) into a temporary
folder in a fresh process and reads the per-cell timings its manifest stores
(``results/manifest.json``: ``timings.per_cell``, one entry per cell with its kind, task,
wall seconds and stage timings). Prints one row per (kind of work, task):

* **cells**, **wall-s** (summed cell wall seconds) and **CPU-s** (summed CPU seconds of the
  threads that ran the cells);
* the stages in CPU seconds: **rollouts** (``simulate``: contexts, the person's choice set
  Xi_H and the demonstrations), **generation** (``generate``: the learners' counterfactuals
  and BIRL's random sets), **planning** (``plan``: planner calls), **likelihood / sampling**
  (``infer``: the discrete posteriors, or the studies' samplers over the sphere) and
  **other** (the cell's CPU not in a stage: task set-up, diagnostics, rows);
* the worlds cells (one per generated world; no stage split), the theory checks and the report
  (seconds, from the command's own progress lines), the command's total wall and CPU seconds
  (every worker included) and the load.

Never asserts on time; the numbers depend on the machine's load, printed beside them.

    python benchmarks/bench_reproduce.py                  # quick spec, --jobs 2
    python benchmarks/bench_reproduce.py --jobs 1
    python benchmarks/bench_reproduce.py --spec my.toml   # any spec with the quick layout
    python benchmarks/bench_reproduce.py --keep report/   # run into report/ and keep it
    python benchmarks/bench_reproduce.py --from report/   # tabulate a finished run's folder
    python benchmarks/bench_reproduce.py --base 08aca26 --pairs 2
        # the whole quick reproduction with the source of git revision REV and with this
        # tree, alternating (REV, this tree) N times: wall and CPU seconds of each, their
        # ratios per pair (the machine's speed drifts over minutes: compare within a pair),
        # and whether the rows of the two are the same
    python benchmarks/bench_reproduce.py --sharing lavaworld-v0 cartpole-v0
        # per task, the truths of one quick-spec repetition alone and as one batch (sharing
        # what does not depend on the truth): CPU seconds side by side, rows compared
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

HERE = Path(__file__).resolve().parent
#: (column, timing key) of the stages, in the table's order.
STAGES = (
    ("rollouts", "simulate"),
    ("generation", "generate"),
    ("planning", "plan"),
    ("likelihood/sampling", "infer"),
)


def _load() -> float:
    return os.getloadavg()[0]


def _src_env(src: str | None = None) -> dict[str, str]:
    src = src or str(HERE.parent / "src")
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": src + (os.pathsep + path if path else "")}


def _rows_digest(folder: Path) -> dict[str, str]:
    """Per kind of row, a digest of the results table without its timing columns."""
    import hashlib

    import pandas as pd

    t = pd.read_parquet(folder / "results" / "results.parquet")
    t = t.drop(columns=[c for c in ("generate_s", "sampler_s") if c in t.columns])
    keys = [c for c in ("cell_key", "method", "rationality", "repetition", "world_repetition",
                        "person", "participant") if c in t.columns]  # fmt: skip
    t = t.sort_values(keys, kind="stable").reset_index(drop=True)
    kind = t["cell_kind"].fillna("simulation").astype(str) if "cell_kind" in t else None
    out = {}
    for k in sorted(set(kind)) if kind is not None else ["all"]:
        sub = t[kind == k] if kind is not None else t
        out[k] = hashlib.sha256(sub.to_csv(index=False).encode()).hexdigest()[:16]
    return out


def bench_pairs(base: str, pairs: int, jobs: int) -> dict[str, Any]:
    """``pairs`` alternating quick reproductions, (``base``, this tree), each into its own
    folder: wall and CPU seconds, the per-pair ratios base / now and the rows' digests."""
    from bench_perf import _base_src  # the same extraction as the perf benchmark's A/B parts

    runs: dict[str, list[dict[str, Any]]] = {"base": [], "now": []}
    with tempfile.TemporaryDirectory() as tmp:
        srcs = {"base": _base_src(base, tmp), "now": str(HERE.parent / "src")}
        for i in range(pairs):
            for label, src in srcs.items():
                folder = Path(tmp) / f"{label}-{i}"
                r = run_reproduce(None, jobs, folder, src=src)
                r["rows"] = _rows_digest(folder) if r["status"] == 0 else {}
                runs[label].append(r)
                print(
                    f"{label} ({base if label == 'base' else 'this tree'}) pair {i + 1}: "
                    f"{r['wall_s']:.1f} s, {r['cpu_s']:.0f} CPU-s, load "
                    + "/".join(f"{v:.1f}" for v in r["load_1min"]),
                    flush=True,
                )
    ratio = {
        m: [b[m] / n[m] for b, n in zip(runs["base"], runs["now"], strict=True)]
        for m in ("wall_s", "cpu_s")
    }
    both = list(zip(runs["base"], runs["now"], strict=True))
    same = {
        k: all(x["rows"].get(k) == y["rows"].get(k) for x, y in both)
        for k in runs["now"][0]["rows"]
    }
    return {"base": base, "runs": runs, "ratios": ratio, "rows_identical": same}


def stage_table(manifest: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Per (kind, task): cells, summed wall and CPU seconds and CPU seconds per stage."""
    out: dict[str, dict[str, float]] = {}
    for entry in manifest.get("timings", {}).get("per_cell", {}).values():
        t = entry.get("timings", {})
        kind = entry.get("kind") or "?"
        label = f"{kind} {entry.get('task') or ''}".strip()
        row = out.setdefault(label, {"cells": 0, "wall_s": 0.0, "cpu_s": 0.0})
        row["cells"] += 1
        row["wall_s"] += float(entry.get("wall_s") or 0.0)
        cpu = float(t.get("cpu_cell", t.get("cpu_total", 0.0)))
        row["cpu_s"] += cpu
        staged = 0.0
        for col, key in STAGES:
            if f"cpu_{key}" in t:
                row[col] = row.get(col, 0.0) + float(t[f"cpu_{key}"])
                staged += float(t[f"cpu_{key}"])
        if any(f"cpu_{key}" in t for _, key in STAGES):
            row["other"] = row.get("other", 0.0) + max(cpu - staged, 0.0)
    return dict(sorted(out.items()))


def _step_seconds(stderr: str) -> dict[str, float]:
    """The seconds of the steps after the cells, from the progress lines of ``reproduce``."""
    out = {}
    for m in re.finditer(r"choiceset reproduce: (\w+): .* in ([0-9.]+) s", stderr):
        out[m.group(1)] = float(m.group(2))
    return out


def run_reproduce(
    spec: str | None, jobs: int, folder: Path, src: str | None = None
) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "choiceset", "reproduce", "--out", str(folder), "--jobs"]
    cmd.append(str(jobs))
    env = _src_env(src)
    if spec is not None:  # reproduce takes the shipped spec; a copy goes through `run`
        cmd = [sys.executable, "-m", "choiceset", "run", spec, "--out", str(folder / "results")]
        cmd += ["--jobs", str(jobs)]
    load = [_load()]
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    load.append(_load())
    if res.returncode != 0:
        print(res.stdout[-3000:], res.stderr[-3000:], sep="\n")
    return {
        "command": " ".join(cmd[1:]),
        "status": res.returncode,
        "wall_s": wall,
        "cpu_s": (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime),
        "steps_s": _step_seconds(res.stderr),
        "load_1min": load,
    }


def bench_sharing(tasks: list[str], repetition: int = 0) -> dict[str, Any]:
    """Per task: every truth's quick-spec cell (10 demos, 11 betas, 5 learners) of one
    repetition, alone and then inside ``shared_across_truths`` (what the engine runs as one
    batch), CPU seconds side by side; the rows of the two must be equal (checked, printed)."""
    from choiceset.learners._repetition import run_repetition, shared_across_truths
    from choiceset.tasks import make

    learners = ["ours", "noise", "birl", "ideal", "ours-robust"]
    betas = [round(0.1 * i, 1) for i in range(11)]
    out = {}
    for task in tasks:
        n = len(make(task).model.hypotheses)

        def cells(task: str = task, n: int = n) -> tuple[list[Any], float]:
            c0 = time.process_time()
            rows = [
                json.dumps(run_repetition(task, task_params={"truth": t}, learners=learners,
                                          rationalities=betas, n_demos=10,
                                          repetition=repetition).rows)
                for t in range(n)
            ]  # fmt: skip
            return rows, time.process_time() - c0

        load = [_load()]
        alone, cpu_alone = cells()
        with shared_across_truths():
            shared, cpu_shared = cells()
        load.append(_load())
        out[task] = {
            "truths": n,
            "alone_cpu_s": cpu_alone,
            "batch_cpu_s": cpu_shared,
            "ratio": cpu_alone / cpu_shared,
            "rows_identical": alone == shared,
            "load_1min": load,
        }
        print(
            f"{task}: {n} truths alone {cpu_alone:.1f} CPU-s, as one batch {cpu_shared:.1f} "
            f"CPU-s (x{cpu_alone / cpu_shared:.2f}), rows identical {alone == shared}, load "
            + "/".join(f"{v:.1f}" for v in load),
            flush=True,
        )
    return out


#: The goal of the quick reproduction: wall seconds on 2 idle cores.
GOAL_QUICK_WALL_S = 180.0


def reproduce_table(out: dict[str, Any]) -> Any:
    """The table of one run (also printed by ``run_all.py --reproduce``)."""
    from rich.table import Table

    t = Table(title="choiceset reproduce (quick): CPU seconds per task and stage")
    cols = ("kind task", "cells", "wall-s", "CPU-s", *(c for c, _ in STAGES), "other")
    for c in cols:
        t.add_column(c, justify="right")
    total: dict[str, float] = {}
    for label, r in out["stages"].items():
        cells = [label, str(int(r["cells"])), f"{r['wall_s']:.1f}", f"{r['cpu_s']:.1f}"]
        for c in (*(c for c, _ in STAGES), "other"):
            cells.append(f"{r[c]:.1f}" if c in r else "")
        t.add_row(*cells)
        for k, v in r.items():
            total[k] = total.get(k, 0.0) + v
    if total:
        t.add_row(
            "all cells",
            str(int(total["cells"])),
            f"{total['wall_s']:.1f}",
            f"{total['cpu_s']:.1f}",
            *(f"{total.get(c, 0.0):.1f}" for c in (*(c for c, _ in STAGES), "other")),
        )
    run = out.get("run")
    if run:
        for step, s in run["steps_s"].items():
            t.add_row(f"{step} (after the cells)", "", f"{s:.1f}", "", "", "", "", "", "")
        load = "/".join(f"{v:.1f}" for v in run["load_1min"])
        met = "met" if run["wall_s"] <= GOAL_QUICK_WALL_S else "not met"
        t.add_row(
            f"command total (load {load}; status {run['status']}; goal <= "
            f"{GOAL_QUICK_WALL_S:.0f} s wall on 2 idle cores: {met})",
            "",
            f"{run['wall_s']:.1f}",
            f"{run['cpu_s']:.1f}",
            "",
            "",
            "",
            "",
            "",
        )
    return t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--spec", default=None, help="run this spec instead (choiceset run)")
    ap.add_argument("--from", dest="folder", default=None, help="a finished reproduce folder")
    ap.add_argument("--keep", default=None, help="run into this folder (kept) instead")
    ap.add_argument("--out", default=str(HERE / "results" / "reproduce.json"))
    ap.add_argument("--sharing", nargs="+", default=None, metavar="TASK",
                    help="only the alone-vs-batch comparison of these tasks")  # fmt: skip
    ap.add_argument("--base", default=None, help="git revision to compare with, alternating")
    ap.add_argument("--pairs", type=int, default=2, help="with --base: (base, now) pairs")
    args = ap.parse_args(argv)
    out: dict[str, Any] = {"jobs": args.jobs, "load_1min_start": _load()}
    if args.base:
        out["pairs"] = bench_pairs(args.base, args.pairs, args.jobs)
        out["load_1min_end"] = _load()
        path = Path(args.out).with_name("reproduce_ab.json")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=1))
        r = out["pairs"]["ratios"]
        print(
            "base / now per pair: wall "
            + ", ".join(f"x{v:.3f}" for v in r["wall_s"])
            + "; CPU "
            + ", ".join(f"x{v:.3f}" for v in r["cpu_s"])
            + f"; rows identical per kind: {out['pairs']['rows_identical']}"
        )
        print(f"wrote {path}")
        return 0
    if args.sharing:
        out["sharing"] = bench_sharing(args.sharing)
        path = Path(args.out).with_name("reproduce_sharing.json")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=1))
        print(f"wrote {path}")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.folder or args.keep or Path(tmp) / "report")
        if args.folder is None:
            out["run"] = run_reproduce(args.spec, args.jobs, folder)
        manifest_path = folder / "results" / "manifest.json"
        if not manifest_path.exists():
            manifest_path = folder / "manifest.json"
        manifest = json.loads(manifest_path.read_text())
        out["stages"] = stage_table(manifest)
    out["load_1min_end"] = _load()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    from rich.console import Console

    Console(width=200).print(reproduce_table(out))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
