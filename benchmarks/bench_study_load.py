"""Load on a live study server: N concurrent scripted participants, each a full session.

Starts ``choiceset study serve`` (uvicorn, SQLite WAL store) on a free port with the tests'
quick Lavaworld study (3 demonstrations, BIRL / Noise / Ours, one replay context), runs N
participants at once (threads, one ``httpx.Client`` each) through consent, demonstrations,
learning (the page's long poll of the learned behaviours; ``--wait-s 0``: asked every 50 ms)
and questionnaires, and reports requests/s and the latency percentiles of every request, of
the writes alone (demonstrations and answers), the server's CPU seconds and the replay wait:
per participant and task, the seconds from the answer to the last demonstration to the first
answer holding the learned behaviours' replays (goal: at most 3 s). Learning runs in one
thread of the server (or ``--learn-processes N`` processes), so the wait grows with N.

    python benchmarks/bench_study_load.py [--participants 20] [--study PATH]
        [--learn-processes 2]     # the server's learning processes (default 0: one thread)
        [--wait-s 0]              # ask for the learned behaviours every 50 ms, no long poll
        [--settle-s 3]            # seconds from the server's start to the participants'
        [--demo-s 0]              # seconds a participant takes per demonstration

Writes benchmarks/results/study_load.json (``study_load_lp<N>.json`` with another
``--learn-processes``; another study and ``--demo-s`` add ``_<study>`` and ``_demo<S>s``).
With ``--demo-s`` the server prefetches each learner's alternatives of a participant's
demonstrations while the next one is recorded. Never asserts on time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from choiceset.study._simulate import ParticipantRun, run_participant, start_server

HERE = Path(__file__).resolve().parent
STUDY = HERE.parent / "tests" / "study_quick.toml"


def _shown(path: Path) -> str:
    """``path`` relative to the repository when it lies inside it (no machine's folders)."""
    try:
        return path.resolve().relative_to(HERE.parent.resolve()).as_posix()
    except ValueError:
        return path.name


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) of process ``pid`` and its live children (Linux /proc;
    NaN elsewhere)."""
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    total, todo = 0.0, [pid]
    try:
        while todo:
            q = todo.pop()
            fields = Path(f"/proc/{q}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
            for t in Path(f"/proc/{q}/task").iterdir():
                kids = (t / "children").read_text().split()
                todo.extend(int(k) for k in kids)
    except OSError:
        return float("nan")
    return total


class _Timed(httpx.Client):
    """A client that records (path, seconds) of every request."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.log: list[tuple[str, str, float]] = []

    def request(self, method, url, **kw):
        t0 = time.perf_counter()
        r = super().request(method, url, **kw)
        self.log.append((method, str(url), time.perf_counter() - t0))
        return r


#: The goal: seconds from a participant's last demonstration to the first replay, per task.
GOAL_WAIT_S = 3.0


def study_table(row: dict) -> Any:
    """The goal row of one run (also printed by ``run_all.py``)."""
    from rich.table import Table

    t = Table(
        title=f"study kit: last demonstration -> first replay, {row['participants']} "
        f"participants at once (goal <= {GOAL_WAIT_S:g} s per task)"
    )
    for col in ("p50 s", "p95 s", "max s", "server CPU s per participant and task", "goal met",
                "learning processes", "load 1-min"):  # fmt: skip
        t.add_column(col, justify="right")
    w = {str(k): v for k, v in row["replay_wait_s"].items()}
    t.add_row(
        f"{w['50']:.2f}",
        f"{w['95']:.2f}",
        f"{w['100']:.2f}",
        f"{row.get('server_cpu_s_per_participant_task', float('nan')):.3f}",
        "yes" if w["100"] <= GOAL_WAIT_S else ("p50 only" if w["50"] <= GOAL_WAIT_S else "no"),
        str(row["learn_processes"]),
        "/".join(f"{v:.1f}" for v in row["load_average_1min"]),
    )
    return t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--participants", type=int, default=20)
    ap.add_argument("--study", type=Path, default=STUDY)
    ap.add_argument("--learn-processes", type=int, default=0, help="of the server (0: a thread)")
    ap.add_argument(
        "--wait-s",
        type=float,
        default=10.0,
        help="the learned behaviours' long poll, as the page's (0: ask every 50 ms)",
    )
    ap.add_argument(
        "--demo-s",
        type=float,
        default=0.0,
        help="seconds each participant takes to record a demonstration (0: at once)",
    )
    ap.add_argument(
        "--settle-s",
        type=float,
        default=3.0,
        help="seconds between the server's start and the participants' (its warm-up runs then)",
    )
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        server = start_server(
            args.study,
            Path(tmp) / "load.sqlite",
            args=("--learn-processes", str(args.learn_processes)),
        )
        try:
            time.sleep(args.settle_s)  # a study's server starts before its first participant
            load_before = os.getloadavg()[0]
            logs: list[list[tuple[str, str, float]]] = []
            cpu0 = _cpu_s(server.proc.pid)  # start-up (imports, learning processes) excluded

            def one(n: int) -> ParticipantRun:
                with _Timed(base_url=server.url, timeout=120) as c:
                    run = run_participant(c, n, wait_s=args.wait_s, demo_s=args.demo_s)
                    logs.append(c.log)
                    return run

            t0 = time.perf_counter()
            with ThreadPoolExecutor(args.participants) as pool:
                runs = list(pool.map(one, range(args.participants)))
            wall = time.perf_counter() - t0
            server_cpu = _cpu_s(server.proc.pid) - cpu0
        finally:
            server.stop()
    assert all(r.final_phase == "done" for r in runs)
    every = np.array([s for log in logs for _, _, s in log])
    waits = np.array([w for r in runs for w in r.replay_wait_s.values()])
    writes = np.array([s for log in logs for m, u, s in log if m == "POST"])
    row = {
        "participants": args.participants,
        "requests": int(every.size),
        "wall_s": wall,
        "requests_per_s": every.size / wall,
        "latency_ms": {q: float(np.percentile(every, q)) * 1e3 for q in (50, 95, 99)},
        "write_latency_ms": {q: float(np.percentile(writes, q)) * 1e3 for q in (50, 95, 99)},
        "max_latency_ms": float(every.max()) * 1e3,
        "learn_processes": args.learn_processes,
        "learned_wait_s": args.wait_s,
        "settle_s": args.settle_s,
        "demo_s": args.demo_s,
        "study": _shown(args.study),
        "replay_wait_s": {q: float(np.percentile(waits, q)) for q in (50, 95, 100)},
        "replay_waits": int(waits.size),
        # the server's CPU seconds (its learning processes included) during the sessions, in
        # all and per participant and task (learning and every request of the sessions)
        "server_cpu_s": server_cpu,
        "server_cpu_s_per_participant_task": server_cpu / max(1, waits.size),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "cpus": os.cpu_count(),
        "load_average_1min": [load_before, os.getloadavg()[0]],  # before, after
    }
    print(
        f"{row['participants']} participants, {row['requests']} requests in {wall:.2f} s: "
        f"{row['requests_per_s']:.0f} requests/s; latency p50 {row['latency_ms'][50]:.1f} ms, "
        f"p95 {row['latency_ms'][95]:.1f} ms, p99 {row['latency_ms'][99]:.1f} ms; writes p50 "
        f"{row['write_latency_ms'][50]:.1f} ms, p95 {row['write_latency_ms'][95]:.1f} ms; "
        f"last demonstration -> first replay p50 {row['replay_wait_s'][50]:.2f} s, p95 "
        f"{row['replay_wait_s'][95]:.2f} s, max {row['replay_wait_s'][100]:.2f} s (goal <= 3 s; "
        f"{args.learn_processes} learning processes); server CPU {server_cpu:.2f} s, "
        f"{row['server_cpu_s_per_participant_task']:.3f} s per participant and task "
        f"({row['cpus']} CPUs, 1-min load average {load_before:.1f} before, "
        f"{os.getloadavg()[0]:.1f} after)"
    )
    name = "study_load" + ("" if args.learn_processes == 0 else f"_lp{args.learn_processes}")
    if args.study.resolve() != STUDY.resolve():
        name += f"_{args.study.stem}"
    if args.demo_s > 0:
        name += f"_demo{args.demo_s:g}s"
    out = HERE / "results" / f"{name}.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(row, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
