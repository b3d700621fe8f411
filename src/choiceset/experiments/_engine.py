"""Running a spec's cells (private): every kind of work's cells, in-process, on a local
process pool, or on Ray; the manifest and the run's bookkeeping.

Whatever the engine, the parent process is the only writer: each finished cell is saved
atomically as soon as it arrives, and ``results.parquet`` is the canonically sorted union of
all cells, so 1 worker, N workers and Ray give bit-identical tables.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import platform
import signal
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
from .._parallel import _single_threaded_children, cores, may_fork
from ..tasks import MissingExtraError
from ._cells import SCHEMA_VERSION, batch_key, cell_key, execute_batch, execute_cell
from ._checks import split_available
from ._kinds import kinds
from ._spec import ExperimentSpec, load_spec
from ._store import ResultsStore, atomic_write_bytes, fingerprint

if TYPE_CHECKING:
    from rich.progress import Progress

ENGINES = ("process", "ray")

#: Upper bound of ``jobs`` (worker processes of one machine).
MAX_JOBS = 1024

#: Seconds to wait for a Ray cluster address to answer before giving up.
RAY_CONNECT_TIMEOUT_S = 10.0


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
        computed_keys: keys of the cells computed by this run.
        quarantined: ``(file, reason, moved to)`` of saved cell files that failed verification
            (unreadable, truncated, another cell's rows); they were moved to
            ``cells/quarantine/`` and recomputed.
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
    quarantined: tuple[tuple[str, str, str], ...] = ()


def default_jobs() -> int:
    """Every core this process may use."""
    return cores()


def available_tasks(spec: ExperimentSpec) -> tuple[list[str], list[tuple[str, str]]]:
    """Entry ids of every kind of work that can run here, and ``(id, reason)`` of the optional
    ones that cannot (each listed once).

    Raises:
        MissingExtraError: a non-optional entry needs an extra that is not installed.
    """
    ok: list[str] = []
    skipped: list[tuple[str, str]] = []
    for _, ids, gone in _available(spec):
        ok += [i for i in ids if i not in ok]
        skipped += [s for s in gone if s not in skipped]
    return ok, skipped


def _available(spec: ExperimentSpec) -> list[tuple[Any, list[str], list[tuple[str, str]]]]:
    """``(kind, ids that can run here, skipped)`` per registered kind of work."""
    out = []
    for kind in kinds():
        section = spec.section(kind.name)
        if section is None:
            continue
        entries = kind.entries(section)
        ids, gone = split_available(entries, str(spec.source), kind.entry_label or "task")
        out.append((kind, ids, gone))
    return out


def spec_cells(
    spec: ExperimentSpec, tasks: list[str] | None = None
) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """Every kind's cells of the entries that can run here (only ``tasks``' entries when
    given: then a kind without entries runs no cells), and the skipped ``(id, reason)``.

    Raises:
        ConfigError: a name of ``tasks`` is no entry of the spec.
    """
    groups = _available(spec)
    if tasks is not None:
        entries = {e.id for kind, _, _ in groups for e in kind.entries(spec.section(kind.name))}
        unknown = sorted(set(tasks) - entries)
        if unknown:
            raise ConfigError(f"tasks: {unknown[0]!r} is not a task of spec {spec.source}")
    cells: list[dict[str, Any]] = []
    skipped: list[tuple[str, str]] = []
    for kind, ids, gone in groups:
        skipped += [s for s in gone if s not in skipped]
        chosen = [i for i in ids if tasks is None or i in tasks]
        if tasks is not None and not chosen:
            continue  # only the named entries run (a kind without entries runs nothing)
        cells += kind.cells(spec.section(kind.name), spec, chosen)
    return cells, skipped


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
        progress: show progress on stderr: a rich bar on a terminal, else plain lines at
            least every 30 s (``CHOICESET_PROGRESS_INTERVAL``).

    Raises:
        ConfigError: bad options, or an incompatible results folder (naming the mismatch).
    """
    spec = _resolve_run(spec, output, engine, jobs, address)
    jobs = default_jobs() if jobs is None else jobs
    session = _ray_session(address, jobs) if engine == "ray" else contextlib.nullcontext()
    cells, skipped = spec_cells(spec, tasks)
    keys = [cell_key(c) for c in cells]
    config = spec.to_dict()
    store = ResultsStore(spec.output)
    run = _Run(spec, config, store, cells, keys, engine, jobs, address, skipped)
    with session, _terminate_as_interrupt(), store.open_for(config, force_new=force_new) as moved:
        table = run.execute(progress)
    return RunResult(
        folder=store.folder,
        table=table.to_pandas(),
        manifest=run.manifest,
        cells_total=len(cells),
        cells_computed=len(run.computed),
        cells_reused=run.reused,
        skipped_tasks=tuple(skipped),
        moved_to=moved,
        computed_keys=frozenset(run.computed),
        quarantined=tuple((str(p), w, str(m)) for p, w, m in run.bad),
    )


def _resolve_run(
    spec: ExperimentSpec | str | Path,
    output: str | Path | None,
    engine: str,
    jobs: int | None,
    address: str | None,
) -> ExperimentSpec:
    """The spec to run (loaded, output replaced), after checking the run's options."""
    if not isinstance(spec, ExperimentSpec):
        spec = load_spec(spec)
    if output is not None:
        spec = spec.replace(output=str(output))
    if engine not in ENGINES:
        raise ConfigError(f"engine: unknown engine {engine!r} (known: {', '.join(ENGINES)})")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ConfigError(f"jobs: must be an integer >= 1, got {jobs!r}")
    if jobs is not None and jobs > MAX_JOBS:
        raise ConfigError(f"jobs: at most {MAX_JOBS} worker processes, got {jobs}")
    if address is not None and engine != "ray":
        raise ConfigError("address: only used with the ray engine (add --engine ray)")
    return spec


class _Run:
    """One run's bookkeeping inside the locked results folder: which cells are saved, the
    manifest, computing the rest and consolidating ``results.parquet``."""

    def __init__(
        self,
        spec: ExperimentSpec,
        config: dict[str, Any],
        store: ResultsStore,
        cells: list[dict[str, Any]],
        keys: list[str],
        engine: str,
        jobs: int,
        address: str | None,
        skipped: list[tuple[str, str]],
    ) -> None:
        self.spec, self.config, self.store = spec, config, store
        self.cells, self.keys = cells, keys
        self.engine, self.jobs, self.address, self.skipped = engine, jobs, address, skipped
        self.computed: set[str] = set()
        self.bad: list[tuple[Path, str, Path]] = []
        self.reused = 0
        self.manifest: dict[str, Any] = {}

    def execute(self, progress: bool) -> Any:
        """Compute the cells not saved yet and return the consolidated table (pyarrow)."""
        store, keys = self.store, self.keys
        started = time.time()
        done, self.bad = store.verified_keys(dict(zip(keys, self.cells, strict=True)))
        for path, why, moved_bad in self.bad:
            _say(f"corrupt cell file {path.name}: {why}; moved to {moved_bad}, recomputing it")
        todo = [(k, c) for k, c in zip(keys, self.cells, strict=True) if k not in done]
        self.reused = len(self.cells) - len(todo)
        self._start_manifest(started)
        try:
            lock = store.lock_fds()
            for key, cell, result in _iterate(
                todo, self.spec.plugins, self.engine, self.jobs, self.address, progress, lock
            ):
                store.write_cell(cell, result)
                self.computed.add(key)
            table, metas = store.consolidate(keys)
        except BaseException as exc:
            _record_failure(store, self.manifest, exc, set(keys), self.reused)
            raise
        finished = time.time()
        self.manifest.update(_timings(metas, keys, self.computed))
        self.manifest.update(
            status="complete",
            cells_computed=len(self.computed),
            finished=_iso(finished),
            wall_s=finished - started,
        )
        store.write_manifest(self.manifest)
        atomic_write_bytes(store.folder / "spec.toml", self.spec.to_toml().encode("utf-8"))
        return table

    def _start_manifest(self, started: float) -> None:
        m = _manifest(
            self.spec,
            self.config,
            self.engine,
            self.jobs,
            self.address,
            len(self.cells),
            self.skipped,
            started,
        )
        m.update(status="running", cells_reused=self.reused)
        if self.bad:
            m["cells_quarantined"] = [
                {"file": str(p), "reason": w, "moved_to": str(mv)} for p, w, mv in self.bad
            ]
        self.manifest = m
        self.store.write_manifest(m)


class RunInterrupt(BaseException):
    """A signal (SIGTERM; Ctrl-C under the CLI) raised in the main thread so that a run unwinds
    like Ctrl-C: finished cells are saved and the manifest says "interrupted"."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = signum


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM into an exception (main thread only) while a run holds its folder."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise RunInterrupt(signum)

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _say(line: str) -> None:
    print(f"choiceset: {line}", file=sys.stderr, flush=True)


def _record_failure(
    store: ResultsStore, manifest: dict[str, Any], exc: BaseException, keys: set[str], reused: int
) -> None:
    """Write the real state into the manifest ("interrupted"/"failed" and why); the exception
    gets a note saying what was kept (the CLI prints it on the same line)."""
    interrupted = isinstance(exc, KeyboardInterrupt | RunInterrupt)
    # count what is on disk: a signal may land between a cell's rename and its bookkeeping
    computed = len(store.done_keys() & keys) - reused
    sig = exc.signum if isinstance(exc, RunInterrupt) else signal.SIGINT
    reason = f"interrupted by {signal.Signals(sig).name}"
    manifest.update(
        status="interrupted" if interrupted else "failed",
        error=reason if interrupted else f"{type(exc).__name__}: {exc}",
        cells_computed=computed,
        finished=_iso(time.time()),
    )
    unrecorded = ""
    try:
        store.check_still_ours()  # never write into a folder that replaced ours
        store.write_manifest(manifest)
    except Exception as again:  # e.g. the disk is still full: say so, keep the cells
        unrecorded = f" (manifest not updated: {again})"
    saved = computed + reused
    exc.add_note(
        f"run {manifest['status']}: {saved} of {manifest['cells_total']} cells saved in "
        f"{store.folder}, rerun the same command to resume{unrecorded}"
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
    close_fds: tuple[int, ...] = (),
) -> Iterator[tuple[str, dict, dict]]:
    if not todo:
        return
    # a forking pool starts its workers before the progress bar starts its refresh thread
    pool = _start_pool(jobs, plugins, close_fds) if engine != "ray" and jobs > 1 else None
    try:
        with _progress(len(todo), show) as advance:
            if engine == "ray":
                source = _run_ray(todo, plugins, jobs, address)
            elif pool is None:
                source = (
                    (k, c, out)
                    for batch in _batches(todo)
                    for (k, c), out in zip(
                        batch, _execute_batch_single_threaded([c for _, c in batch], plugins),
                        strict=True,
                    )
                )  # fmt: skip
            else:
                source = _run_pool(pool, todo, plugins, jobs)
            for item in source:
                yield item
                advance()
    finally:
        if pool is not None:  # after _run_pool's own shutdown this finds nothing left to stop
            _stop_pool(pool)


def _watch_parent(parent: int) -> None:  # pragma: no cover - runs in workers
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)  # the run was killed: do not keep computing orphaned cells


def _worker_init(
    parent: int, plugins: tuple[str, ...], inherited_fds: tuple[int, ...] = ()
) -> None:  # pragma: no cover - runs in workers
    # Ctrl-C reaches the whole process group: the parent saves what finished and stops the
    # workers; a worker must not die printing its own traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # a forked worker inherits the parent's SIGTERM handler (which raises RunInterrupt): the
    # parent's terminate() must end the worker
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    for fd in inherited_fds:  # e.g. the results folder's lock: only the parent holds it
        with contextlib.suppress(OSError):
            os.close(fd)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    from ._cells import import_plugins

    import_plugins(list(plugins))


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


def _execute_batch_single_threaded(cells: list[dict], plugins: tuple[str, ...]) -> list[dict]:
    """:func:`execute_batch` with BLAS limited to one thread (what pool workers use)."""
    with _blas_single_thread():
        return execute_batch(cells, plugins)


def _batches(todo: list[tuple[str, dict]]) -> list[list[tuple[str, dict]]]:
    """The cells to do grouped by :func:`batch_key` (the truths of one repetition), in the
    order of each batch's first cell; a batch runs in one worker (its kind shares work)."""
    out: dict[str, list[tuple[str, dict]]] = {}
    for k, c in todo:
        out.setdefault(batch_key(c), []).append((k, c))
    return list(out.values())


def start_method() -> str:
    """How the local pool starts workers: ``"fork"`` on Linux while this process runs no other
    thread, else ``"spawn"``.

    A forked worker starts in milliseconds with every module the parent imported; a spawned
    one starts a fresh interpreter and imports numpy, scipy and choiceset again (0.3-0.5 s per
    worker, most of the serial part of a short run). Forking a process that runs other threads
    can copy a lock held by one of them, so then (and off Linux) workers are spawned.
    """
    return "fork" if may_fork() else "spawn"


def _start_pool(
    jobs: int, plugins: tuple[str, ...], close_fds: tuple[int, ...] = ()
) -> ProcessPoolExecutor:
    """A pool of ``jobs`` single-threaded workers (started now when forking); a forked worker
    first closes its copies of ``close_fds`` (the results folder's lock stays the parent's)."""
    method = start_method()
    ctx = multiprocessing.get_context(method)
    with _single_threaded_children():
        pool = ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=ctx,
            initializer=_worker_init,
            # only a forked worker holds copies of the parent's descriptors; in a spawned one
            # the same numbers may be its own files
            initargs=(os.getpid(), plugins, close_fds if method == "fork" else ()),
        )
        if method == "fork":  # forks every worker now, while no other thread runs here
            pool.submit(os.getpid).result()
    return pool


def _cost_group(cell: dict) -> tuple[str, str]:
    """Cells of one group (cell kind, task) are assumed to cost about the same."""
    return (str(cell.get("kind", "")), str(cell.get("task", "")))


class _LongestFirst:
    """The order in which the pool starts cells: measured longest first.

    The queue holds batches (:func:`_batches`: the truths of one repetition, else one cell).
    The first batch of every (cell kind, task) group is started first, in the given order (a
    probe of the group's cost); after that the next batch is the one whose cells times its
    group's mean cell time is the largest, so the run ends on short batches instead of leaving
    one worker alone with a long one. Groups still being probed count as the longest known.
    The order changes nothing but the wall time: every cell's numbers depend only on the
    cell.
    """

    def __init__(self, todo: list[list[tuple[str, dict]]]) -> None:
        self.queues: dict[tuple[str, str], list[list[tuple[str, dict]]]] = {}
        for batch in todo:
            self.queues.setdefault(_cost_group(batch[0][1]), []).append(batch)
        self.unprobed = list(self.queues)  # first cells not started yet, in the given order
        self.cost: dict[tuple[str, str], list[float]] = {}

    def __bool__(self) -> bool:
        return any(self.queues.values())

    def done(self, cell: dict, wall_s: float) -> None:
        self.cost.setdefault(_cost_group(cell), []).append(float(wall_s))

    def pop(self) -> list[tuple[str, dict]]:
        while self.unprobed:
            g = self.unprobed.pop(0)
            if self.queues[g]:
                return self.queues[g].pop(0)
        known = {g: sum(v) / len(v) for g, v in self.cost.items()}
        top = max(known.values(), default=0.0)
        left = [g for g, q in self.queues.items() if q]
        # a batch's expected cost: its group's mean cell time x its cells; ties: given order
        g = max(left, key=lambda g: known.get(g, top) * len(self.queues[g][0]))
        return self.queues[g].pop(0)


def _run_pool(
    pool: ProcessPoolExecutor, todo: list[tuple[str, dict]], plugins: tuple[str, ...], jobs: int
) -> Iterator[tuple[str, dict, dict]]:
    queue = _LongestFirst(_batches(todo))
    pending: dict[Any, list[tuple[str, dict]]] = {}
    clean = False
    try:
        while queue or pending:
            # one cell queued beyond the busy workers: the order is decided as late as possible
            while queue and len(pending) < jobs + 1:
                batch = queue.pop()
                cells = [c for _, c in batch]
                pending[pool.submit(_execute_batch_single_threaded, cells, plugins)] = batch
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                batch = pending.pop(fut)
                for (k, c), out in zip(batch, fut.result(), strict=True):
                    queue.done(c, out["wall_s"])
                    yield k, c, out
        clean = True
    except GeneratorExit:
        raise
    except BaseException:
        # Ctrl-C, SIGTERM or a failing cell: hand over the cells that finished meanwhile, so
        # they are saved, then stop
        for fut in [f for f in pending if f.done() and not f.cancelled()]:
            if fut.exception() is None:
                batch = pending.pop(fut)
                for (k, c), out in zip(batch, fut.result(), strict=True):
                    yield k, c, out
        raise
    finally:
        if clean:
            pool.shutdown(wait=True)
        else:
            _stop_pool(pool)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel queued cells and stop the workers now (do not wait for running cells)."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.terminate()
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.join(timeout=2)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise MissingExtraError(
            "the ray engine needs the 'ray' extra: pip install 'choiceset[ray]'"
        ) from None
    return ray


def check_ray_address(address: str | None, timeout: float | None = None) -> None:
    """Refuse a Ray address that does not answer within ``timeout`` seconds (``ray.init`` would
    otherwise retry for minutes). ``None``, ``"auto"`` and ``"local"`` are not checked here."""
    if address is None or address in ("auto", "local"):
        return
    if timeout is None:
        timeout = RAY_CONNECT_TIMEOUT_S
    if not isinstance(address, str) or not address or "\x00" in address:
        raise ConfigError(f"address: not a Ray address: {address!r}")
    rest = address
    default_port = 6379
    if "://" in rest:
        scheme, rest = rest.split("://", 1)
        if scheme != "ray":
            raise ConfigError(f"address: unknown scheme {scheme!r} in {address!r} (use ray://)")
        default_port = 10001
    rest = rest.split("/", 1)[0]
    host, _, port_text = rest.rpartition(":") if ":" in rest else (rest, "", "")
    host = host.strip("[]")
    try:
        port = int(port_text) if port_text else default_port
        if not 0 < port < 65536:
            raise ValueError
    except ValueError:
        raise ConfigError(f"address: bad port in Ray address {address!r}") from None
    if not host:
        raise ConfigError(f"address: no host in Ray address {address!r}")
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except (OSError, UnicodeError) as exc:
        reason = "timed out" if isinstance(exc, TimeoutError) else str(exc) or type(exc).__name__
        raise ConfigError(
            f"address: cannot reach the Ray cluster at {address} within {timeout:g} s ({reason})"
        ) from None


@contextlib.contextmanager
def _ray_session(address: str | None, jobs: int) -> Iterator[None]:
    """Connect to Ray (or start a local Ray) before the results folder is touched; shut it
    down afterwards if this run started it. A remote address is probed first, in a separate
    process killed after :data:`RAY_CONNECT_TIMEOUT_S` (``ray.init`` itself may retry for
    minutes, or end the process, when nothing answers)."""
    ray = _import_ray()
    check_ray_address(address)
    if ray.is_initialized():
        yield
        return
    kwargs: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False}
    if address:
        kwargs["address"] = address
        if address not in ("auto", "local"):
            _probe_ray(address)
    else:
        kwargs["num_cpus"] = jobs
    where = f"the Ray cluster at {address}" if address else "a local Ray"
    try:
        ray.init(**kwargs)
    except Exception as exc:
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise ConfigError(f"address: cannot connect to {where} ({text})") from None
    try:
        yield
    finally:
        with contextlib.suppress(Exception):
            ray.shutdown()


_PROBE = (
    "import sys, ray\n"
    "ray.init(address=sys.argv[1], log_to_driver=False, include_dashboard=False)\n"
    "ray.shutdown()\n"
)


def _probe_ray(address: str) -> None:
    import subprocess

    limit = 3 * RAY_CONNECT_TIMEOUT_S
    try:
        done = subprocess.run(
            [sys.executable, "-c", _PROBE, address],
            capture_output=True,
            text=True,
            timeout=limit,
            env={**os.environ, "RAY_gcs_rpc_server_connect_timeout_s": str(int(limit))},
        )
    except subprocess.TimeoutExpired:
        raise ConfigError(
            f"address: the Ray cluster at {address} did not answer within {limit:g} s"
        ) from None
    if done.returncode != 0:
        lines = [ln.strip() for ln in done.stderr.splitlines() if ln.strip()]
        why = lines[-1] if lines else f"exit status {done.returncode}"
        raise ConfigError(f"address: cannot connect to the Ray cluster at {address} ({why})")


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


#: Seconds between two plain progress lines (``CHOICESET_PROGRESS_INTERVAL`` overrides it).
PROGRESS_INTERVAL_S = 30.0


def _clock_text(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class PlainProgress:
    """Progress as plain lines (no terminal needed): ``cells 3/10, 0:01:00 elapsed, about
    0:02:20 left``, written at the start, whenever ``interval`` seconds have passed since the
    last line (checked on every finished cell and by :meth:`tick`) and at the end.

    ``clock`` (seconds, monotonic) and ``stream`` are injectable for tests."""

    def __init__(
        self,
        total: int,
        stream: Any = None,
        interval: float = PROGRESS_INTERVAL_S,
        clock: Any = time.monotonic,
        unit: str = "cells",
    ) -> None:
        self.total, self.interval, self.clock, self.unit = total, interval, clock, unit
        self.stream = sys.stderr if stream is None else stream
        self.done = 0
        self.t0 = self.last = clock()
        self._lock = threading.Lock()

    def line(self) -> str:
        elapsed = self.clock() - self.t0
        text = f"{self.unit} {self.done}/{self.total}, {_clock_text(elapsed)} elapsed"
        if self.done >= self.total:
            return text + ", done"
        if self.done:
            left = elapsed / self.done * (self.total - self.done)
            return text + f", about {_clock_text(left)} left"
        return text + ", time left unknown until the first is done"

    def write(self) -> None:
        with self._lock:
            self.last = self.clock()
            print(self.line(), file=self.stream, flush=True)

    def advance(self) -> None:
        self.done += 1
        self.tick()

    def tick(self) -> None:
        """Write a line if ``interval`` seconds have passed since the last one."""
        if self.clock() - self.last >= self.interval:
            self.write()


def _progress_interval() -> float:
    text = os.environ.get("CHOICESET_PROGRESS_INTERVAL", "")
    try:
        value = float(text) if text else PROGRESS_INTERVAL_S
    except ValueError:
        value = PROGRESS_INTERVAL_S
    return value if value > 0 else PROGRESS_INTERVAL_S


def _on_terminal() -> bool:
    return all(getattr(s, "isatty", lambda: False)() for s in (sys.stdout, sys.stderr))


class _progress:
    """Progress of a run on stderr: a rich bar (cells done, rate, time left) when stdout and
    stderr are terminals, else plain lines (:class:`PlainProgress`) at the start, at least
    every ``CHOICESET_PROGRESS_INTERVAL`` (30) seconds and at the end; a no-op when hidden."""

    def __init__(self, total: int, show: bool, unit: str = "cells") -> None:
        self.total, self.show, self.unit = total, show, unit
        self._bar: Progress | None = None
        self._plain: PlainProgress | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> Any:
        if not self.show:
            return lambda: None
        if not _on_terminal():
            return self._enter_plain()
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
            TextColumn(self.unit),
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
        task = bar.add_task(self.unit, total=self.total, rate="")
        t0 = time.perf_counter()
        done = [0]

        def advance() -> None:
            done[0] += 1
            rate = done[0] / max(time.perf_counter() - t0, 1e-9)
            bar.update(task, advance=1, rate=f"{rate:.2f} {self.unit}/s")

        return advance

    def _enter_plain(self) -> Any:
        plain = PlainProgress(self.total, interval=_progress_interval(), unit=self.unit)
        self._plain = plain
        plain.write()

        def beat() -> None:  # a line even while no cell finishes
            while not self._stop.wait(min(plain.interval, 1.0)):
                plain.tick()

        self._thread = threading.Thread(target=beat, name="choiceset-progress", daemon=True)
        self._thread.start()
        return plain.advance

    def __exit__(self, *exc: Any) -> None:
        if self._bar is not None:
            self._bar.stop()
        if self._plain is not None:
            self._stop.set()
            if self._thread is not None:
                self._thread.join()
            self._plain.write()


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

    The spec may leave tables (``[generators]``, ``[learner_config]``, task ``params``,
    sampler budgets) empty; each kind of work records the values its defaults resolve to, so
    a report says exactly what ran.
    """
    out: dict[str, Any] = {}
    for kind in kinds():
        out.update(kind.hyperparameters(config, skipped))
    return out


def spec_defaults(spec: ExperimentSpec) -> dict[str, Any]:
    """The defaults in effect that the spec leaves out, as spec keys: every kind's (what
    ``choiceset spec show`` prints as comments)."""
    _, skipped = available_tasks(spec)
    config = spec.to_dict()
    out: dict[str, Any] = {}
    for kind in kinds():
        out.update(kind.defaults(config, {t for t, _ in skipped}))
    return out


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
            "kind": cell.get("kind"),
            "task": cell.get("task"),
            "repetition": cell.get("repetition"),
            "wall_s": m.get("wall_s"),
            "timings": t,
            "computed_by_this_run": key in computed,
        }
    return {"timings": {"total": total, "per_cell": per_cell}}
