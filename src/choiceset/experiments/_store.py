"""The results store: one atomically written Parquet file per finished cell (private).

Layout of a results folder::

    manifest.json          spec, resolved config, fingerprint, versions, machine, timings
    spec.toml              the resolved config as TOML (copy, edit, rerun)
    cells/<ab>/<key>.parquet   rows of one finished cell; its metadata holds cell + timings
    results.parquet        every cell's rows, sorted canonically (rebuilt by each run)
    theory.json            theory-check results (written by ``reproduce``)

Guarantees: a cell file is written to a temporary file in the same folder, fsynced and
renamed over its final name, so it is either complete or absent, even after SIGKILL. A run
reads the keys already present and computes only the missing cells. A folder written by an
incompatible spec or results schema is refused with a :class:`ConfigError`. Nothing saved is
ever deleted: ``force_new`` moves an old folder aside.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .._errors import ConfigError
from ._cells import SCHEMA_VERSION, SORT_COLUMNS, canonical_json

_META_KEY = b"choiceset.cell"
# config keys that may change without making a results folder incompatible
_FREE_KEYS = (("experiment", "output"), ("experiment", "repetitions"), ("experiment", "plugins"))


def fingerprint(config: dict[str, Any]) -> str:
    """sha256 of the resolved config minus output folder, repetitions and plugin paths.

    Changing the number of repetitions extends (or shrinks) the same sweep: cells are keyed by
    content, so the folder stays valid.
    """
    import hashlib

    return hashlib.sha256(canonical_json(_comparable(config)).encode()).hexdigest()


def _comparable(config: dict[str, Any]) -> dict[str, Any]:
    c = json.loads(json.dumps(config))
    for table, key in _FREE_KEYS:
        c.get(table, {}).pop(key, None)
    return c


def _diff(a: Any, b: Any, path: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += _diff(a.get(k), b.get(k), f"{path}.{k}" if path else k)
        return out
    return [] if a == b else [f"{path} ({json.dumps(a)} there, {json.dumps(b)} now)"]


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: temp file in the same folder, fsync, rename."""
    path = Path(path)
    tmp = path.with_name(f".tmp-{path.name}-{os.getpid()}-{time.monotonic_ns()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _table_bytes(table: Any) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return sink.getvalue().to_pybytes()


def sort_table(table: Any) -> Any:
    """Sort rows canonically: by :data:`SORT_COLUMNS` present, then by every other column."""
    cols = [c for c in SORT_COLUMNS if c in table.column_names]
    cols += sorted(c for c in table.column_names if c not in cols)
    import pyarrow as pa

    sortable = [
        c
        for c in cols
        if pa.types.is_integer(table[c].type)
        or pa.types.is_floating(table[c].type)
        or pa.types.is_string(table[c].type)
        or pa.types.is_boolean(table[c].type)
    ]
    table = table.select(sorted(table.column_names))
    return table.sort_by([(c, "ascending") for c in sortable]) if sortable else table


class ResultsStore:
    """A results folder (see the module docstring for layout and guarantees)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.cells_dir = self.folder / "cells"
        self.manifest_path = self.folder / "manifest.json"
        self.results_path = self.folder / "results.parquet"
        self._lock_fh: Any = None

    # ---- opening -------------------------------------------------------------------------
    @contextlib.contextmanager
    def open_for(self, config: dict[str, Any], *, force_new: bool = False) -> Iterator[str | None]:
        """Lock the folder for writing ``config``'s sweep; yields where an old folder was moved.

        Raises:
            ConfigError: the folder holds results of another spec or schema version, is not a
                results folder, or another run is writing to it.
        """
        moved = None
        if force_new and not self._is_empty():
            moved = self._move_aside()
        self.check_compatible(config)
        self.cells_dir.mkdir(parents=True, exist_ok=True)
        self._lock()
        try:
            self._clean_temps()
            yield moved
        finally:
            self._unlock()

    def check_compatible(self, config: dict[str, Any]) -> None:
        """Refuse a folder whose results came from an incompatible spec, schema or version."""
        if self._is_empty():
            return
        if not self.manifest_path.is_file():
            raise ConfigError(
                f"{self.folder}: exists, is not empty and has no manifest.json: not a choiceset "
                "results folder (choose another output folder)"
            )
        old = self.read_manifest()
        if old.get("schema_version") != SCHEMA_VERSION:
            raise ConfigError(
                f"{self.folder}: results schema version {old.get('schema_version')} there, this"
                f" version writes {SCHEMA_VERSION}; use --force-new or another output folder"
            )
        from .. import __version__

        there = old.get("versions", {}).get("choiceset")
        if there is not None and there != __version__:
            raise ConfigError(
                f"{self.folder}: results were computed by choiceset {there}, this is "
                f"{__version__}; cells of two versions are never mixed: use --force-new (the old "
                "folder is kept, renamed) or another output folder"
            )
        if old.get("fingerprint") != fingerprint(config):
            diffs = _diff(_comparable(old.get("config", {})), _comparable(config))
            shown = "; ".join(diffs[:3]) + (
                f"; and {len(diffs) - 3} more" if len(diffs) > 3 else ""
            )
            raise ConfigError(
                f"{self.folder}: holds results of an incompatible spec: {shown or 'fingerprint'}"
                "; use --force-new (the old folder is kept, renamed) or another output folder"
            )

    def _is_empty(self) -> bool:
        """No folder, or only what a run creates before its first manifest (lock, cells/)."""
        if not self.folder.exists():
            return True
        for p in self.folder.iterdir():
            if p.name == ".lock":
                continue
            if p == self.cells_dir and p.is_dir() and not any(p.rglob("*.parquet")):
                continue
            return False
        return True

    def _move_aside(self) -> str:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        target = self.folder.with_name(f"{self.folder.name}.old-{stamp}")
        i = 1
        while target.exists():
            target = self.folder.with_name(f"{self.folder.name}.old-{stamp}-{i}")
            i += 1
        os.replace(self.folder, target)
        return str(target)

    def _lock(self) -> None:
        import fcntl

        fh = open(self.folder / ".lock", "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise ConfigError(f"{self.folder}: another run is writing to this folder") from None
        self._lock_fh = fh

    def _unlock(self) -> None:
        if self._lock_fh is not None:
            self._lock_fh.close()
            self._lock_fh = None

    def _clean_temps(self) -> None:
        # partial files of a killed run (never a finished cell); safe: we hold the lock
        for tmp in self.cells_dir.glob("*/.tmp-*"):
            with contextlib.suppress(OSError):
                tmp.unlink()

    # ---- cells ---------------------------------------------------------------------------
    def cell_path(self, key: str) -> Path:
        return self.cells_dir / key[:2] / f"{key}.parquet"

    def done_keys(self) -> set[str]:
        """Keys of the cells already saved."""
        if not self.cells_dir.is_dir():
            return set()
        return {p.stem for p in self.cells_dir.glob("*/*.parquet") if not p.name.startswith(".")}

    def write_cell(self, cell: dict[str, Any], result: dict[str, Any]) -> None:
        """Save one finished cell atomically (rows + cell + timings in the file metadata)."""
        import pyarrow as pa

        key = result["key"]
        table = pa.Table.from_pylist(result["rows"])
        meta = {
            "cell": cell,
            "timings": result["timings"],
            "wall_s": result["wall_s"],
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        table = table.replace_schema_metadata({_META_KEY: json.dumps(meta).encode()})
        path = self.cell_path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, _table_bytes(table))

    def read_cell(self, key: str) -> tuple[Any, dict[str, Any]]:
        """``(table without metadata, metadata dict)`` of a saved cell."""
        import pyarrow.parquet as pq

        table = pq.read_table(self.cell_path(key))
        meta = json.loads((table.schema.metadata or {}).get(_META_KEY, b"{}"))
        return table.replace_schema_metadata(None), meta

    def consolidate(self, keys: list[str]) -> tuple[Any, dict[str, dict[str, Any]]]:
        """Merge the given cells into ``results.parquet`` (sorted); returns (table, metas)."""
        import pyarrow as pa

        tables, metas = [], {}
        for key in sorted(keys):
            t, m = self.read_cell(key)
            tables.append(t)
            metas[key] = m
        if tables:
            table = pa.concat_tables(tables, promote_options="default")
        else:
            table = pa.table({})
        table = sort_table(table)
        atomic_write_bytes(self.results_path, _table_bytes(table))
        return table, metas

    # ---- manifest ------------------------------------------------------------------------
    def read_manifest(self) -> dict[str, Any]:
        try:
            return json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{self.manifest_path}: cannot read manifest ({exc})") from None

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        text = json.dumps(manifest, indent=2, sort_keys=False, default=str)
        atomic_write_bytes(self.manifest_path, text.encode("utf-8"))

    def read_results(self) -> Any:
        """``results.parquet`` as a pandas DataFrame."""
        import pandas as pd

        if not self.results_path.is_file():
            raise ConfigError(f"{self.folder}: no results.parquet (run the experiment first)")
        return pd.read_parquet(self.results_path)
