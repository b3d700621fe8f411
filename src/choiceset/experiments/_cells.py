"""Cells: the unit of work of a sweep, their content keys, the cell-function registry and
plugin import (private).

A cell is a JSON-serialisable dict made by a kind of work (``_kinds``): at least its cell
kind (``"kind"``), the results-schema version (``"schema"``), a ``"task"`` and a
``"repetition"``; the simulation's cells also hold the task params, generator setting, learner
config, learners, rationality grid, number of demos and seed. Its key is the sha256 of its
canonical JSON, so the same cell has the same key on every machine, and a cell's rows are a
pure function of the cell.

A *cell kind* maps a cell to ``(rows, timings)``. The built-in ones (``"repetition"``, which
calls :func:`choiceset.learners.run_repetition`, and ``"study"``) are registered by their kinds
of work; others (synthetic ones in tests, new experiment types) with :func:`register_cell_kind`,
typically from a plugin module named in the spec (``[experiment] plugins``) or in
``$CHOICESET_PLUGINS``.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .._errors import ConfigError, NumericalError, UnknownNameError

#: Version of the results schema (row columns and cell layout). Part of every cell key; a
#: results folder written with another version is refused.
SCHEMA_VERSION = 2

#: Canonical row order of every results table (columns that exist are used, in this order).
SORT_COLUMNS = ("task", "task_params", "generators", "method", "rationality", "repetition")

CellFn = Callable[[dict[str, Any]], tuple[list[dict[str, Any]], dict[str, float]]]
_KINDS: dict[str, CellFn] = {}
_BATCH: dict[str, Callable[[], Any]] = {}
PLUGINS_ENV = "CHOICESET_PLUGINS"


def register_cell_kind(name: str, fn: CellFn) -> None:
    """Register ``fn(cell) -> (rows, timings)`` under ``name`` (re-registering replaces it)."""
    if not isinstance(name, str) or not name:
        raise ConfigError(f"cell kind name must be a non-empty string, got {name!r}")
    if not callable(fn):
        raise ConfigError(f"cell kind {name!r}: the function is not callable")
    _KINDS[name] = fn


def register_cell_batch(name: str, block: Callable[[], Any]) -> None:
    """Cells of kind ``name`` that differ only in ``task_params["truth"]`` run one after the
    other in one worker inside ``with block():`` (see :func:`execute_batch`): a block in which
    the kind may share work between them that does not depend on the truth. Every cell's rows
    must stay exactly those it gives alone."""
    if not callable(block):
        raise ConfigError(f"cell kind {name!r}: the batch block is not callable")
    _BATCH[name] = block


def batch_key(cell: dict[str, Any]) -> str:
    """The cells of one batch share this key: the cell without ``task_params["truth"]``; a cell
    of a kind without a batch block is a batch of its own."""
    if cell.get("kind") not in _BATCH or not isinstance(cell.get("task_params"), dict):
        return cell_key(cell)
    params = {k: v for k, v in cell["task_params"].items() if k != "truth"}
    return canonical_json({**cell, "task_params": params})


def execute_batch(cells: list[dict[str, Any]], plugins: tuple[str, ...] = ()) -> list[dict]:
    """:func:`execute_cell` of every cell of one batch (one :func:`batch_key`), in order,
    inside the kind's batch block."""
    import contextlib

    import_plugins(list(plugins))
    block = _BATCH.get(cells[0]["kind"]) if cells else None
    with block() if block is not None and len(cells) > 1 else contextlib.nullcontext():
        return [execute_cell(c, plugins) for c in cells]


def cell_kinds() -> dict[str, CellFn]:
    """All registered cell kinds (after importing ``$CHOICESET_PLUGINS``)."""
    env = os.environ.get(PLUGINS_ENV, "")
    if env:
        import_plugins([p for p in env.split(os.pathsep) if p])
    return dict(_KINDS)


def import_plugins(plugins: list[str] | tuple[str, ...]) -> None:
    """Import plugin modules (dotted names) or ``.py`` files; importing twice is a no-op."""
    for p in plugins:
        if p.endswith(".py"):
            path = Path(p).resolve()
            name = "choiceset_plugin_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
            if name in sys.modules:
                continue
            from .._safeio import regular_file  # a FIFO or device would block the import

            regular_file(path, "plugin .py file", ConfigError)
            spec = importlib.util.spec_from_file_location(name, path)
            if spec is None or spec.loader is None:
                raise ConfigError(f"cannot import plugin file {str(path)!r}")
            module = importlib.util.module_from_spec(spec)
            sys.modules[name] = module
            try:
                spec.loader.exec_module(module)
            except (Exception, SystemExit) as exc:
                del sys.modules[name]
                raise ConfigError(f"plugin file {str(path)!r} failed: {_describe(exc)}") from None
        else:
            try:
                importlib.import_module(p)
            except ImportError as exc:
                raise ConfigError(f"cannot import plugin module {p!r} ({exc})") from None
            except (Exception, SystemExit) as exc:
                raise ConfigError(f"plugin module {p!r} failed: {_describe(exc)}") from None


def _describe(exc: BaseException) -> str:
    """One line for an exception raised by a plugin: type, message, and where for syntax."""
    if isinstance(exc, SyntaxError):
        return f"SyntaxError at line {exc.lineno}: {exc.msg}"
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def canonical_json(value: Any) -> str:
    """Canonical JSON (sorted keys, no spaces, shortest float repr): the basis of cell keys."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


def cell_key(cell: dict[str, Any]) -> str:
    """sha256 hex digest of the canonical JSON of ``cell`` (which includes the schema)."""
    return hashlib.sha256(canonical_json(cell).encode("utf-8")).hexdigest()


def _check_rows(rows: Any, cell: dict[str, Any], key: str) -> list[dict[str, Any]]:
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise ConfigError(f"cell {key[:12]} ({cell['kind']}): rows must be a list of dicts")
    out = []
    extra = {
        "cell_key": key,
        "task_params": canonical_json(cell.get("task_params", {})),
        "generators": canonical_json(cell.get("generators", {})),
    }
    for row in rows:
        row = dict(row)
        for col, v in row.items():
            if hasattr(v, "item") and not isinstance(v, str | bytes):
                v = v.item()  # numpy scalar -> Python scalar
                row[col] = v
            if isinstance(v, float) and not math.isfinite(v):
                raise NumericalError(
                    f"cell {key[:12]} (task {cell.get('task')}, repetition"
                    f" {cell.get('repetition')}):"
                    f" column {col!r} is {v}"
                )
            if not (v is None or isinstance(v, str | int | float | bool)):
                raise ConfigError(
                    f"cell {key[:12]}: column {col!r} holds a {type(v).__name__}; "
                    "rows hold scalars only"
                )
        row.update(extra)
        out.append(row)
    return out


def execute_cell(cell: dict[str, Any], plugins: tuple[str, ...] = ()) -> dict[str, Any]:
    """Run one cell (in any process): ``{"key", "rows", "timings", "wall_s"}``; the timings
    are the kind's plus ``"cpu_cell"``, the CPU seconds of the thread that ran the cell.

    Imports ``plugins`` first so that spawned workers and Ray workers know every cell kind.
    """
    import_plugins(list(plugins))
    kinds = cell_kinds()
    if cell["kind"] not in kinds:
        raise UnknownNameError(
            f"unknown cell kind {cell['kind']!r} (registered: {', '.join(sorted(kinds))})"
        )
    key = cell_key(cell)
    t0, c0 = time.perf_counter(), time.thread_time()
    rows, timings = kinds[cell["kind"]](dict(cell))
    wall = time.perf_counter() - t0
    timings = {str(k): float(v) for k, v in dict(timings).items()}
    timings.setdefault("cpu_cell", time.thread_time() - c0)  # the cell's thread, in CPU-s
    return {"key": key, "rows": _check_rows(rows, cell, key), "timings": timings, "wall_s": wall}
