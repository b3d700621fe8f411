"""Running a spec's cells: in-process, on a local process pool, or on Ray (private).

Whatever the engine, the parent process is the only writer: each finished cell is saved
atomically as soon as it arrives, and ``results.parquet`` is the canonically sorted union of
all cells, so 1 worker, N workers and Ray give bit-identical tables.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import platform
import socket
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._errors import ConfigError
from ..tasks import MissingExtraError
from ._cells import SCHEMA_VERSION, cell_key, execute_cell, expand_cells
from ._spec import ExperimentSpec, load_spec, task_unavailable
from ._store import ResultsStore, fingerprint

if TYPE_CHECKING:
    from rich.progress import Progress

ENGINES = ("process", "ray")


@dataclass(frozen=True)
class RunResult:
    """What :func:`run_experiment` did.

    Attributes:
        folder: the results folder.
        table: the consolidated results (pandas DataFrame, canonically sorted rows).
        manifest: the manifest written to ``folder/manifest.json``.
        cells_total: cells in the sweep (after skipping unavailable optional tasks).
        cells_computed: cells computed by this run.
        cells_reused: cells found already saved (a resumed run).
        skipped_tasks: ``(task id, reason)`` of optional tasks that could not run here.
        moved_to: where ``force_new`` moved an old folder, or ``None``.
    """

    folder: Path
    table: Any
    manifest: dict[str, Any]
    cells_total: int
    cells_computed: int
    cells_reused: int
    skipped_tasks: tuple[tuple[str, str], ...] = ()
    moved_to: str | None = None
    computed_keys: frozenset[str] = field(default_factory=frozenset)


def default_jobs() -> int:
    """Every core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def available_tasks(spec: ExperimentSpec) -> tuple[list[str], list[tuple[str, str]]]:
    """Task ids that can run here and ``(id, reason)`` of optional ones that cannot.

    Raises:
        MissingExtraError: a non-optional task needs an extra that is not installed.
    """
    from ..tasks import registered

    reg = registered()
    ok, skipped = [], []
    for entry in spec.tasks:
        if entry.id not in reg:
            skipped.append((entry.id, "not registered in this version of choiceset"))
            continue
        why = task_unavailable(entry.id)
        if why is None:
            ok.append(entry.id)
        elif entry.optional:
            skipped.append((entry.id, why))
        else:
            raise MissingExtraError(f"{spec.source}: task {entry.id!r} {why}")
    return ok, skipped


def run_experiment(
    spec: ExperimentSpec | str | Path,
    *,
    jobs: int | None = None,
    engine: str = "process",
    address: str | None = None,
    output: str | Path | None = None,
    force_new: bool = False,
    tasks: list[str] | None = None,
    progress: bool = True,
) -> RunResult:
    """Run (or resume) every cell of ``spec`` and consolidate ``results.parquet``.

    Args:
        spec: an :class:`ExperimentSpec`, a shipped spec name or a TOML path.
        jobs: worker processes (default: every core); ``1`` runs in this process.
        engine: ``"process"`` (local process pool, spawn context) or ``"ray"``.
        address: Ray cluster address (``ray.init(address=...)``); default a local Ray with
            ``num_cpus=jobs``.
        output: results folder (default ``spec.output``).
        force_new: move an existing folder aside (renamed ``<folder>.old-<time>``) and start
            over; nothing is deleted.
        tasks: run only these task ids of the spec.
        progress: show a rich progress bar on stderr.

    Raises:
        ConfigError: bad options, or an incompatible results folder (naming the mismatch).
    """
    if not isinstance(spec, ExperimentSpec):
        spec = load_spec(spec)
    if output is not None:
        spec = spec.replace(output=str(output))
    if engine not in ENGINES:
        raise ConfigError(f"engine: unknown engine {engine!r} (known: {', '.join(ENGINES)})")
    if jobs is None:
        jobs = default_jobs()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"jobs: must be an integer >= 1, got {jobs!r}")
    ok, skipped = available_tasks(spec)
    if tasks is not None:
        unknown = sorted(set(tasks) - {t.id for t in spec.tasks})
        if unknown:
            raise ConfigError(f"tasks: {unknown[0]!r} is not a task of spec {spec.source}")
        ok = [t for t in ok if t in tasks]
    cells = expand_cells(spec, ok)
    keys = [cell_key(c) for c in cells]
    config = spec.to_dict()
    store = ResultsStore(spec.output)
    started = time.time()
    with store.open_for(config, force_new=force_new) as moved:
        done = store.done_keys()
        todo = [(k, c) for k, c in zip(keys, cells, strict=True) if k not in done]
        manifest = _manifest(spec, config, engine, jobs, address, len(cells), skipped, started)
        manifest.update(status="running", cells_reused=len(cells) - len(todo))
        store.write_manifest(manifest)
        computed: set[str] = set()
        try:
            for key, cell, result in _iterate(todo, spec.plugins, engine, jobs, address, progress):
                store.write_cell(cell, result)
                computed.add(key)
        except BaseException as exc:
            manifest.update(status="interrupted", error=f"{type(exc).__name__}: {exc}")
            manifest["cells_computed"] = len(computed)
            store.write_manifest(manifest)
            raise
        table, metas = store.consolidate(keys)
        finished = time.time()
        manifest.update(_timings(metas, keys, computed))
        manifest.update(
            status="complete",
            cells_computed=len(computed),
            finished=_iso(finished),
            wall_s=finished - started,
        )
        store.write_manifest(manifest)
        (store.folder / "spec.toml").write_text(spec.to_toml(), encoding="utf-8")
    return RunResult(
        folder=store.folder,
        table=table.to_pandas(),
        manifest=manifest,
        cells_total=len(cells),
        cells_computed=len(computed),
        cells_reused=len(cells) - len(todo),
        skipped_tasks=tuple(skipped),
        moved_to=moved,
        computed_keys=frozenset(computed),
    )


# --------------------------------------------------------------------------------------------
# engines


def _iterate(
    todo: list[tuple[str, dict]],
    plugins: tuple[str, ...],
    engine: str,
    jobs: int,
    address: str | None,
    show: bool,
) -> Iterator[tuple[str, dict, dict]]:
    if not todo:
        return
    with _progress(len(todo), show) as advance:
        if engine == "ray":
            source = _run_ray(todo, plugins, jobs, address)
        elif jobs == 1:
            source = ((k, c, _execute_single_threaded(c, plugins)) for k, c in todo)
        else:
            source = _run_pool(todo, plugins, jobs)
        for item in source:
            yield item
            advance()


def _watch_parent(parent: int) -> None:  # pragma: no cover - runs in workers
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)  # the run was killed: do not keep computing orphaned cells


def _worker_init(parent: int, plugins: tuple[str, ...]) -> None:  # pragma: no cover - worker
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    from ._cells import import_plugins

    import_plugins(list(plugins))


#: Each worker is one core: BLAS/OpenMP thread pools of N workers would oversubscribe the
#: machine (measured: 10x slower cells with 2 workers on 2 cores). Ray does the same.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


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


@contextlib.contextmanager
def _blas_single_thread() -> Iterator[None]:
    """Run this process's BLAS single-threaded (restored after): every engine computes cells
    with one BLAS thread, so 1 worker, N workers and Ray give bit-identical numbers (threaded
    BLAS reductions can differ in the last bit). Uses threadpoolctl (OpenBLAS, MKL, BLIS)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _execute_single_threaded(cell: dict, plugins: tuple[str, ...]) -> dict:
    """:func:`execute_cell` with BLAS limited to one thread (what pool and Ray workers use)."""
    with _blas_single_thread():
        return execute_cell(cell, plugins)


def _run_pool(
    todo: list[tuple[str, dict]], plugins: tuple[str, ...], jobs: int
) -> Iterator[tuple[str, dict, dict]]:
    ctx = multiprocessing.get_context("spawn")
    queue = list(reversed(todo))
    with (
        _single_threaded_children(),
        ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=ctx,
            initializer=_worker_init,
            initargs=(os.getpid(), plugins),
        ) as pool,
    ):
        pending: dict[Any, tuple[str, dict]] = {}
        try:
            while queue or pending:
                while queue and len(pending) < 4 * jobs:
                    k, c = queue.pop()
                    pending[pool.submit(_execute_single_threaded, c, plugins)] = (k, c)
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    k, c = pending.pop(fut)
                    yield k, c, fut.result()
        finally:
            for fut in pending:
                fut.cancel()


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise MissingExtraError(
            "the ray engine needs the 'ray' extra: pip install 'choiceset[ray]'"
        ) from None
    return ray


def _run_ray(
    todo: list[tuple[str, dict]], plugins: tuple[str, ...], jobs: int, address: str | None
) -> Iterator[tuple[str, dict, dict]]:
    ray = _import_ray()
    started = not ray.is_initialized()
    if started:
        kwargs: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False}
        if address:
            kwargs["address"] = address
        else:
            kwargs["num_cpus"] = jobs
        ray.init(**kwargs)
    try:
        remote = ray.remote(num_cpus=1)(_execute_single_threaded)
        queue = list(reversed(todo))
        pending: dict[Any, tuple[str, dict]] = {}
        limit = 4 * max(jobs, int(ray.cluster_resources().get("CPU", jobs)))
        while queue or pending:
            while queue and len(pending) < limit:
                k, c = queue.pop()
                pending[remote.remote(c, plugins)] = (k, c)
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                k, c = pending.pop(ref)
                yield k, c, ray.get(ref)
    finally:
        if started:
            ray.shutdown()


class _progress:
    """A rich progress bar (cells done, rate, time left) on stderr; a no-op when hidden."""

    def __init__(self, total: int, show: bool) -> None:
        self.total, self.show = total, show
        self._bar: Progress | None = None

    def __enter__(self) -> Any:
        if not self.show:
            return lambda: None
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        bar = Progress(
            TextColumn("cells"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"),
            TimeElapsedColumn(),
            TextColumn("left"),
            TimeRemainingColumn(),
            console=Console(stderr=True),
            transient=False,
        )
        self._bar = bar
        bar.start()
        task = bar.add_task("cells", total=self.total, rate="")
        t0 = time.perf_counter()
        done = [0]

        def advance() -> None:
            done[0] += 1
            rate = done[0] / max(time.perf_counter() - t0, 1e-9)
            bar.update(task, advance=1, rate=f"{rate:.2f} cells/s")

        return advance

    def __exit__(self, *exc: Any) -> None:
        if self._bar is not None:
            self._bar.stop()


# --------------------------------------------------------------------------------------------
# manifest


def _iso(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(t))


def _versions(engine: str) -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": sys.version.split()[0]}
    names = ["choiceset", "numpy", "scipy", "pandas", "pyarrow", "matplotlib"]
    if engine == "ray":
        names.append("ray")
    for name in names:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def _manifest(
    spec: ExperimentSpec,
    config: dict[str, Any],
    engine: str,
    jobs: int,
    address: str | None,
    n_cells: int,
    skipped: list[tuple[str, str]],
    started: float,
) -> dict[str, Any]:
    return {
        "schema_version": SCHEMA_VERSION,
        "name": spec.name,
        "spec_source": spec.source,
        "fingerprint": fingerprint(config),
        "config": config,
        "engine": engine,
        "jobs": jobs,
        "address": address,
        "versions": _versions(engine),
        "machine": {
            "platform": platform.platform(),
            "machine": platform.machine(),
            "hostname": socket.gethostname(),
            "cpu_count": os.cpu_count(),
            "usable_cores": default_jobs(),
        },
        "seeds": {
            "experiment": spec.seed,
            "rule": "every cell runs with the experiment seed and its repetition index",
        },
        "hyperparameters": resolved_hyperparameters(config, {t for t, _ in skipped}),
        "cells_total": n_cells,
        "tasks_skipped": [{"task": t, "reason": r} for t, r in skipped],
        "started": _iso(started),
    }


def resolved_hyperparameters(config: dict[str, Any], skipped: set[str]) -> dict[str, Any]:
    """Every hyperparameter the cells used, defaults filled in (reported in the manifest).

    The spec may leave ``[generators]``, ``[learner_config]`` and task ``params`` empty; this
    records the values those defaults resolve to, so a report says exactly what ran. Only for
    the default cell kind (other kinds define their own configs).
    """
    if config.get("experiment", {}).get("kind", "repetition") != "repetition":
        return {}
    from ..generators import GeneratorConfig
    from ..learners import LearnerConfig
    from ..tasks import make

    tasks: list[dict[str, Any]] = []
    for t in config.get("tasks", []):
        if t["id"] in skipped:
            continue
        tasks.append({"id": t["id"], "params": make(t["id"], **t.get("params", {})).params})
    gens = config.get("generators", [{}])
    return {
        "tasks": tasks,
        "generators": [GeneratorConfig.from_dict(dict(g)).to_dict() for g in gens],
        "learner_config": LearnerConfig.from_dict(dict(config.get("learner_config", {}))).to_dict(),
    }


def _timings(
    metas: dict[str, dict[str, Any]], keys: list[str], computed: set[str]
) -> dict[str, Any]:
    per_cell: dict[str, dict[str, Any]] = {}
    total: dict[str, float] = {}
    for key in keys:
        m = metas.get(key, {})
        cell = m.get("cell", {})
        t = dict(m.get("timings", {}))
        for k, v in t.items():
            total[k] = total.get(k, 0.0) + float(v)
        total["cell_wall_s"] = total.get("cell_wall_s", 0.0) + float(m.get("wall_s", 0.0))
        per_cell[key] = {
            "task": cell.get("task"),
            "repetition": cell.get("repetition"),
            "wall_s": m.get("wall_s"),
            "timings": t,
            "computed_by_this_run": key in computed,
        }
    return {"timings": {"total": total, "per_cell": per_cell}}
