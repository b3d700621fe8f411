"""Independent parts of one call run by forked processes (private).

:func:`run_parts` runs zero-argument callables side by side in forked processes and returns
their results in order; the report uses it for its parts, and :func:`demo_jobs` lets a caller
(``choiceset learn``) have each demonstration's alternatives built that way. Parts must be
pure: a part computes the same numbers in a child as here (each demonstration has its own
random stream), so the results do not depend on the number of processes.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

#: Parts of one :func:`run_parts` call, read by its forked processes (set before they fork,
#: cleared after).
_PARTS: list[Callable[[], Any]] = []

#: Processes that build the demonstrations' alternatives in one learner call (1: here).
_DEMO_JOBS: contextvars.ContextVar[int] = contextvars.ContextVar("choiceset_demo_jobs", default=1)

#: Each worker is one core: BLAS/OpenMP thread pools of N workers would oversubscribe the
#: machine (measured: 10x slower cells with 2 workers on 2 cores). Ray does the same.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def cores() -> int:
    """Every core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def may_fork() -> bool:
    """Whether this process may fork workers: Linux, and no other Python thread running (a
    fork could copy a lock held by one)."""
    return sys.platform.startswith("linux") and threading.active_count() == 1


def _run_part(i: int) -> Any:  # pragma: no cover - runs in a forked process
    return _PARTS[i]()


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    old = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_parts(
    parts: list[Callable[[], Any]], jobs: int | None = None, costs: list[float] | None = None
) -> list[Any]:
    """The results of independent zero-argument callables, in their order.

    With ``jobs > 1`` (default: every core) and a process that may fork (:func:`may_fork`),
    they run in ``jobs`` forked processes, the costliest (``costs``) first; each returns its
    result to this process. Otherwise, and for a single part, they run here one after the
    other. An error in a part is raised here, as it would be in this process; a process that
    dies (killed, out of memory) makes them all run here instead, with a line on stderr.
    """
    jobs = cores() if jobs is None else int(jobs)
    if jobs <= 1 or len(parts) <= 1 or not may_fork() or _PARTS:
        return [p() for p in parts]  # (also inside a part: no pool within a pool)
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    order = sorted(range(len(parts)), key=lambda i: -(costs[i] if costs else 0.0))
    _PARTS[:] = parts
    try:
        ctx = multiprocessing.get_context("fork")
        with (
            _single_threaded_children(),
            ProcessPoolExecutor(max_workers=min(jobs, len(parts)), mp_context=ctx) as pool,
        ):
            futures = {i: pool.submit(_run_part, i) for i in order}
            return [futures[i].result() for i in range(len(parts))]
    except BrokenProcessPool as exc:
        print(
            f"choiceset: a worker process died ({exc}); computing its parts in this process",
            file=sys.stderr,
        )
        return [p() for p in parts]
    finally:
        _PARTS.clear()


@contextlib.contextmanager
def demo_jobs(jobs: int | None) -> Iterator[None]:
    """Within the block, a learner's alternatives for several demonstrations are built by
    ``jobs`` forked processes (default: every core), one demonstration per part, with the
    same numbers as one after the other. The experiment engine never sets it (its workers
    are the cores already)."""
    token = _DEMO_JOBS.set(cores() if jobs is None else max(1, int(jobs)))
    try:
        yield
    finally:
        _DEMO_JOBS.reset(token)


def current_demo_jobs() -> int:
    """The processes :func:`demo_jobs` set for this context (1 outside it)."""
    return _DEMO_JOBS.get()
