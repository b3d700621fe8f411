"""Run every benchmark in one go (``make bench``); pass ``--quick`` for a short smoke run.

Each benchmark prints its own side-by-side table and writes JSON under benchmarks/results/.
Benchmarks never assert on time; they measure ratios within one run on one machine.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
SCRIPTS = (
    "bench_discrete.py",
    "bench_samplers.py",
    "bench_generators.py",
    "bench_robust.py",
    "bench_engine.py",
    "bench_study.py",
)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    quick = ["--quick"] if "--quick" in args else []
    status = 0
    for script in SCRIPTS:
        extra = quick if script != "bench_engine.py" else []
        print(f"\n=== {script} {' '.join(extra)} ===", flush=True)
        status |= subprocess.call([sys.executable, str(HERE / script), *extra])
    return status


if __name__ == "__main__":
    raise SystemExit(main())
