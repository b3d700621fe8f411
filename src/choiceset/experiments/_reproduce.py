"""``reproduce`` (private): a spec's cells for every available task, then each kind of work's
``on_reproduce`` step (the theory checks), then the report, in one call."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._errors import ConfigError
from ._engine import RunResult, run_experiment
from ._kinds import Kind, kinds
from ._report import report_and_claims
from ._spec import ExperimentSpec, load_spec, resolve_task_id


@dataclass(frozen=True)
class ReproduceResult:
    """Outcome of :func:`reproduce`: the report's ``index.html``, the run, the claims table
    (pandas DataFrame, the rows' claims then those read from the folder, e.g. the theory
    checks), the theory-check status and every kind's ``on_reproduce`` status by kind name."""

    index: Path
    run: RunResult
    claims: Any
    theory: dict[str, Any]
    steps: dict[str, Any] = field(default_factory=dict)


def select_tasks(spec: ExperimentSpec, names: list[str] | None) -> list[str] | None:
    """Task ids of ``spec`` for the given names (``lavaworld`` resolves to ``lavaworld-v0``)."""
    if not names:
        return None
    entries: list[str] = []
    for kind in kinds():
        section = spec.section(kind.name)
        if section is not None:
            entries += [e.id for e in kind.entries(section) if e.id not in entries]
    out = []
    for name in names:
        tid = resolve_task_id(name)
        if tid not in entries:
            raise ConfigError(
                f"task {name!r}: no entry in spec {spec.source} (entries: {', '.join(entries)})"
            )
        out.append(tid)
    return out


def reproduce(
    tasks: list[str] | None = None,
    *,
    full: bool = False,
    out: str | Path = "report",
    jobs: int | None = None,
    engine: str = "process",
    address: str | None = None,
    force_new: bool = False,
    progress: bool = True,
    spec: ExperimentSpec | str | Path | None = None,
) -> ReproduceResult:
    """Run ``paper-quick`` (or ``paper-full``) for the given or every available task, run the
    theory checks and write the report folder ``out`` (results in ``out/results``).

    ``spec`` replaces the shipped spec (any spec with the same layout, e.g. a copy with fewer
    repetitions); tasks of the spec that are not registered or lack their extra are skipped and
    listed in the report."""
    import pandas as pd

    if spec is None:
        spec = "paper-full" if full else "paper-quick"
    if not isinstance(spec, ExperimentSpec):
        spec = load_spec(spec)
    selected = select_tasks(spec, tasks)
    out = Path(out)
    run = run_experiment(
        spec,
        jobs=jobs,
        engine=engine,
        address=address,
        output=out / "results",
        force_new=force_new,
        tasks=selected,
        progress=progress,
    )
    steps = {}
    for kind in kinds():
        section = spec.section(kind.name)
        if section is not None:
            busy = progress and type(kind).on_reproduce is not Kind.on_reproduce
            t0 = time.monotonic()
            if busy:
                _say(f"{kind.name}: running")
            step = kind.on_reproduce(section, spec, run.folder)
            if step is not None:
                steps[kind.name] = step
            if busy:
                status = step.get("status", "done") if step else "done"
                _say(f"{kind.name}: {status} in {time.monotonic() - t0:.1f} s")
    t0 = time.monotonic()
    # the claims computed once; the report's parts built by the run's local workers
    index, claims, extra = report_and_claims(
        run.folder, out, jobs=jobs if engine == "process" else None
    )
    if progress:
        _say(f"report: {index} in {time.monotonic() - t0:.1f} s")
    if not len(run.table):
        claims = pd.DataFrame()
    if extra is not None and len(extra):
        claims = pd.concat([claims, extra], ignore_index=True)
    theory = steps.get("theory", {"status": "unavailable", "reason": "no theory kind"})
    return ReproduceResult(index=index, run=run, claims=claims, theory=theory, steps=steps)


def _say(text: str) -> None:
    """A plain progress line of ``reproduce``'s steps after the cells (stderr, flushed)."""
    print(f"choiceset reproduce: {text}", file=sys.stderr, flush=True)
