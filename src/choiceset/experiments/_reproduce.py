"""``reproduce``: the paper's simulation sweep for every available task, the theory checks and
the report, in one call (private)."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .._errors import ConfigError
from ._engine import RunResult, run_experiment
from ._report import build_report
from ._spec import ExperimentSpec, load_spec, resolve_task_id
from ._store import StoreError, atomic_write_bytes


@dataclass(frozen=True)
class ReproduceResult:
    """Outcome of :func:`reproduce`: the report's ``index.html``, the run, the claims table
    (pandas DataFrame, task claims then theory rows) and the theory-check status."""

    index: Path
    run: RunResult
    claims: Any
    theory: dict[str, Any]


def select_tasks(spec: ExperimentSpec, names: list[str] | None) -> list[str] | None:
    """Task ids of ``spec`` for the given names (``lavaworld`` resolves to ``lavaworld-v0``)."""
    if not names:
        return None
    entries = [t.id for t in spec.tasks]
    entries += [s.id for s in spec.studies if s.id not in entries]
    out = []
    for name in names:
        tid = resolve_task_id(name)
        if tid not in entries:
            raise ConfigError(
                f"task {name!r}: no entry in spec {spec.source} (entries: {', '.join(entries)})"
            )
        out.append(tid)
    return out


def run_theory(spec: ExperimentSpec, folder: Path) -> dict[str, Any]:
    """Run (or reuse, if the saved config matches) the theory checks; saves ``theory.json``."""
    cfg = {"num_worlds": spec.theory.num_worlds, "seed": spec.theory.seed}
    path = folder / "theory.json"
    if not spec.theory.enabled:
        data: dict[str, Any] = {
            "status": "disabled",
            "reason": "[theory] enabled = false",
            "config": cfg,
        }
    else:
        if path.is_file():
            old = _read_theory(path)
            if old.get("status") == "ok" and old.get("config") == cfg:
                return old
        try:
            from .. import run_theory_checks
        except (ImportError, AttributeError) as exc:
            data = {"status": "unavailable", "reason": f"theory checks not importable ({exc})"}
        else:
            results = run_theory_checks(num_worlds=cfg["num_worlds"], seed=cfg["seed"])
            data = {"status": "ok", "config": cfg, "results": [r.to_dict() for r in results]}
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, json.dumps(data, indent=2, default=str).encode("utf-8"))
    return data


def _read_theory(path: Path) -> dict[str, Any]:
    """A saved ``theory.json``; an unreadable one is moved aside (kept) and recomputed."""
    import os
    import time

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(data, dict):
            return data
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        pass
    target = path.with_name(f"{path.name}.corrupt-{time.strftime('%Y%m%d-%H%M%S')}")
    try:
        os.replace(path, target)
    except OSError as exc:
        raise StoreError(f"{path}: unreadable and cannot be moved aside ({exc})") from None
    print(
        f"choiceset: unreadable {path.name} moved to {target}; recomputing the theory checks",
        file=sys.stderr,
    )
    return {}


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

    from ._claims import compute_claims, theory_claims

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
    theory = run_theory(spec, run.folder)
    index = build_report(run.folder, out)
    claims = compute_claims(run.table) if len(run.table) else pd.DataFrame()
    if theory.get("status") == "ok":
        claims = pd.concat([claims, theory_claims(theory["results"])], ignore_index=True)
    return ReproduceResult(index=index, run=run, claims=claims, theory=theory)
