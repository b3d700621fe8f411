"""The results store: one atomically written Parquet file per finished cell (private).

Layout of a results folder::

    manifest.json          spec, resolved config, fingerprint, versions, machine, timings
    spec.toml              the resolved config as TOML (copy, edit, rerun)
    cells/<ab>/<key>.parquet   rows of one finished cell; its metadata holds cell, timings and
                               the rows' sha256 checksum (verified on every read)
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
import errno
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .._errors import ChoiceSetError, ConfigError
from ._cells import SCHEMA_VERSION, SORT_COLUMNS, canonical_json

_META_KEY = b"choiceset.cell"
QUARANTINE = "quarantine"


class StoreError(ChoiceSetError):
    """A results folder cannot be read or written (full disk, read-only folder, corrupt file);
    the message names the file and the reason."""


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
    from ._kinds import free_keys

    for key, fields in free_keys().items():  # e.g. a task's own repetitions extend the sweep
        entries = c.get(key, [])
        for t in entries if isinstance(entries, list) else []:
            if isinstance(t, dict):
                for f in fields:
                    t.pop(f, None)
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
    try:
        with open(tmp, "wb") as fh:
            _write_all(fh, data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise StoreError(f"{path}: cannot write ({_os_reason(exc)})") from None
        raise
    _fsync_dir(path.parent)


def _write_all(fh: Any, data: bytes) -> None:
    """``fh.write(data)`` (a separate function so tests can simulate a full disk)."""
    fh.write(data)


def _os_reason(exc: OSError) -> str:
    """The OS error without the path (which may be a temporary file the user never named)."""
    if exc.errno is not None:
        return f"{os.strerror(exc.errno)} [errno {errno.errorcode.get(exc.errno, exc.errno)}]"
    return str(exc)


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
        self.quarantine_dir = self.cells_dir / QUARANTINE
        self.manifest_path = self.folder / "manifest.json"
        self.results_path = self.folder / "results.parquet"
        self._lock_fh: Any = None

    # ---- opening -------------------------------------------------------------------------
    @contextlib.contextmanager
    def open_for(self, config: dict[str, Any], *, force_new: bool = False) -> Iterator[str | None]:
        """Lock the folder for writing ``config``'s sweep; yields where an old folder was moved.

        The single-writer lock is always taken first: ``force_new`` moves an old folder aside
        only while holding its lock, so it never moves a folder out from under a running run.

        Raises:
            ConfigError: the folder holds results of another spec or schema version, is not a
                results folder, or another run is writing to it.
            StoreError: the folder cannot be created or locked (read-only, full disk).
        """
        moved = None
        self._mkdir(self.folder)
        self._lock()
        try:
            if force_new and not self._is_empty():
                moved = self._move_aside_locked()
            self.check_compatible(config)
            self._mkdir(self.cells_dir)
            self._clean_temps()
            yield moved
        finally:
            self._unlock()

    def _mkdir(self, folder: Path) -> None:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise StoreError(f"{folder}: exists and is not a folder") from None
        except OSError as exc:
            raise StoreError(f"{folder}: cannot create the folder ({_os_reason(exc)})") from None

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
            old_config = old.get("config", {})
            diffs = _diff(
                _comparable(old_config if isinstance(old_config, dict) else {}), _comparable(config)
            )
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

    def _move_aside_locked(self) -> str:
        """Rename the locked folder to ``<folder>.old-<time>`` and lock a fresh folder.

        The old lock is held until the new folder is locked, so no other run can slip in.
        """
        stamp = time.strftime("%Y%m%d-%H%M%S")
        target = self.folder.with_name(f"{self.folder.name}.old-{stamp}")
        i = 1
        while target.exists():
            target = self.folder.with_name(f"{self.folder.name}.old-{stamp}-{i}")
            i += 1
        old_lock = self._lock_fh
        try:
            os.replace(self.folder, target)
        except OSError as exc:
            raise StoreError(
                f"{self.folder}: cannot move it aside to {target} ({_os_reason(exc)})"
            ) from None
        self._lock_fh = None
        try:
            self._mkdir(self.folder)
            self._lock()
        finally:
            old_lock.close()
        return str(target)

    def _lock(self) -> None:
        import fcntl

        try:
            fh = open(self.folder / ".lock", "a+")
        except OSError as exc:
            raise StoreError(
                f"{self.folder}: cannot create the lock file ({_os_reason(exc)})"
            ) from None
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise ConfigError(f"{self.folder}: another run is writing to this folder") from None
        self._lock_fh = fh

    def lock_fds(self) -> tuple[int, ...]:
        """File descriptors of the held lock (a forked worker closes its copies)."""
        return () if self._lock_fh is None else (self._lock_fh.fileno(),)

    def _unlock(self) -> None:
        if self._lock_fh is not None:
            self._lock_fh.close()
            self._lock_fh = None

    def check_still_ours(self) -> None:
        """Raise if the locked folder was moved or replaced since it was locked (then nothing
        more is written into whatever folder now has its name)."""
        if self._lock_fh is None:
            return
        try:
            here = os.stat(self.folder / ".lock")
        except OSError:
            here = None
        mine = os.fstat(self._lock_fh.fileno())
        if here is None or (here.st_dev, here.st_ino) != (mine.st_dev, mine.st_ino):
            raise StoreError(
                f"{self.folder}: the results folder was moved or replaced while this run was "
                "writing to it; stopped (cells saved so far are in the moved folder)"
            )

    def _clean_temps(self) -> None:
        # partial files of a killed run (never a finished cell); safe: we hold the lock
        for tmp in [*self.cells_dir.glob("*/.tmp-*"), *self.folder.glob(".tmp-*")]:
            with contextlib.suppress(OSError):
                tmp.unlink()

    # ---- cells ---------------------------------------------------------------------------
    def cell_path(self, key: str) -> Path:
        return self.cells_dir / key[:2] / f"{key}.parquet"

    def done_keys(self) -> set[str]:
        """Keys of the cell files present (not verified: see :meth:`verified_keys`)."""
        if not self.cells_dir.is_dir():
            return set()
        return {
            p.stem
            for p in self.cells_dir.glob("*/*.parquet")
            if not p.name.startswith(".") and p.parent.name != QUARANTINE
        }

    def verified_keys(
        self, cells: dict[str, dict[str, Any]]
    ) -> tuple[set[str], list[tuple[Path, str, Path]]]:
        """Keys of ``cells`` (key -> cell) whose saved file is the cell it claims to be.

        A file that is unreadable, truncated, holds other rows or the metadata of another cell
        (of this or another experiment) is moved to ``cells/quarantine/`` (never deleted) and
        its cell counts as missing. Returns ``(good keys, [(file, reason, moved to)])``.
        """
        present = self.done_keys() & set(cells)
        good: set[str] = set()
        bad: list[tuple[Path, str, Path]] = []
        for key in sorted(present):
            why = self.verify_cell(key, cells[key])
            if why is None:
                good.add(key)
            else:
                path = self.cell_path(key)
                bad.append((path, why, self.quarantine(path)))
        return good, bad

    def verify_cell(self, key: str, cell: dict[str, Any] | None = None) -> str | None:
        """Why the saved file of ``key`` is not that cell's complete result, or ``None``."""
        path = self.cell_path(key)
        try:
            table, meta = self._read_cell_file(path)
        except StoreError as exc:
            return str(exc).removeprefix(f"{path}: ")
        return _cell_problem(key, cell, table, meta)

    def quarantine(self, path: Path) -> Path:
        """Move a bad cell file into ``cells/quarantine/`` (never deleted); returns where."""
        self._mkdir(self.quarantine_dir)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        target = self.quarantine_dir / f"{path.stem}.{stamp}{path.suffix}"
        i = 1
        while target.exists():
            target = self.quarantine_dir / f"{path.stem}.{stamp}-{i}{path.suffix}"
            i += 1
        try:
            os.replace(path, target)
        except OSError as exc:
            raise StoreError(
                f"{path}: corrupt cell file cannot be moved to {self.quarantine_dir} "
                f"({_os_reason(exc)})"
            ) from None
        return target

    def write_cell(self, cell: dict[str, Any], result: dict[str, Any]) -> None:
        """Save one finished cell atomically (rows + cell + timings in the file metadata)."""
        import pyarrow as pa

        key = result["key"]
        table = pa.Table.from_pylist(result["rows"])
        meta = {
            "key": key,
            "cell": cell,
            "n_rows": table.num_rows,
            "columns": sorted(table.column_names),
            "rows_sha256": rows_digest(table),
            "timings": result["timings"],
            "wall_s": result["wall_s"],
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        table = table.replace_schema_metadata({_META_KEY: json.dumps(meta).encode()})
        path = self.cell_path(key)
        self.check_still_ours()
        self._mkdir(path.parent)
        atomic_write_bytes(path, _table_bytes(table))

    def _read_cell_file(self, path: Path) -> tuple[Any, dict[str, Any]]:
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowException) as exc:
            if isinstance(exc, pa.ArrowException):
                reason = "not a readable Parquet file (truncated or not a cell file)"
            else:
                reason = _os_reason(exc)
            raise StoreError(f"{path}: {reason}") from None
        try:
            meta = json.loads((table.schema.metadata or {}).get(_META_KEY, b"{}"))
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise StoreError(f"{path}: its cell metadata is not valid JSON") from None
        if not isinstance(meta, dict):
            raise StoreError(f"{path}: its cell metadata is not a JSON object")
        return table.replace_schema_metadata(None), meta

    def read_cell(self, key: str) -> tuple[Any, dict[str, Any]]:
        """``(table without metadata, metadata dict)`` of a saved cell, verified.

        Raises:
            StoreError: the file is unreadable or is not the complete result of cell ``key``.
        """
        path = self.cell_path(key)
        table, meta = self._read_cell_file(path)
        why = _cell_problem(key, None, table, meta)
        if why is not None:
            raise StoreError(f"{path}: {why}")
        return table, meta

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
        """The manifest as a dict.

        Raises:
            ConfigError: missing, unreadable, not JSON, or not a JSON object.
        """
        try:
            data = json.loads(self.manifest_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            why = _os_reason(exc) if isinstance(exc, OSError) else f"not valid JSON: {exc}"
            raise ConfigError(f"{self.manifest_path}: cannot read manifest ({why})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{self.manifest_path}: the manifest is not a JSON object")
        return data

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        text = json.dumps(manifest, indent=2, sort_keys=False, default=str)
        atomic_write_bytes(self.manifest_path, text.encode("utf-8"))

    def read_results(self) -> Any:
        """``results.parquet`` as a pandas DataFrame.

        Raises:
            ConfigError: missing; StoreError: not a readable Parquet file.
        """
        import pandas as pd
        import pyarrow as pa

        if not self.results_path.is_file():
            raise ConfigError(f"{self.folder}: no results.parquet (run the experiment first)")
        try:
            return pd.read_parquet(self.results_path)
        except (OSError, pa.ArrowException, ValueError) as exc:
            raise StoreError(
                f"{self.results_path}: not a readable Parquet file ({type(exc).__name__}); "
                "rerun the experiment to rebuild it from the saved cells"
            ) from None

    def check_readable(self) -> None:
        """Refuse a folder whose manifest or ``results.parquet`` is corrupt (one clear line)."""
        m = self.read_manifest()
        for key, kind in (("config", dict), ("name", str)):
            if key in m and not isinstance(m[key], kind):
                raise ConfigError(f"{self.manifest_path}: {key!r} has the wrong type")
        self.read_results()


def rows_digest(table: Any) -> str:
    """sha256 of a cell table's rows as canonical JSON (columns sorted, shortest float repr):
    the checksum a cell file carries in its metadata and is verified against on every read."""
    import hashlib

    rows = table.select(sorted(table.column_names)).to_pylist()
    return hashlib.sha256(canonical_json(rows).encode("utf-8")).hexdigest()


def _cell_problem(
    key: str, cell: dict[str, Any] | None, table: Any, meta: dict[str, Any]
) -> str | None:
    """Why ``(table, meta)`` is not the complete result of cell ``key``, or ``None``."""
    from ._cells import cell_key

    saved_cell = meta.get("cell")
    if not isinstance(saved_cell, dict):
        return "has no cell metadata (not a cell file of choiceset)"
    if meta.get("key", key) != key:
        return f"holds cell {str(meta.get('key'))[:12]}, not {key[:12]} (its name)"
    try:
        actual = cell_key(saved_cell)
    except (TypeError, ValueError):
        return "its cell metadata is not a valid cell"
    if actual != key:
        return f"holds the result of another cell ({actual[:12]}), not {key[:12]} (its name)"
    if cell is not None and cell_key(cell) != key:  # pragma: no cover - caller's mistake
        return "the expected cell does not match its key"
    if "cell_key" not in table.column_names:
        return "has no cell_key column"
    keys = set(table.column("cell_key").to_pylist())
    if keys and keys != {key}:
        return "holds rows of another cell"
    n_rows = meta.get("n_rows")
    if n_rows is not None and n_rows != table.num_rows:
        return f"holds {table.num_rows} rows, its metadata says {n_rows} (truncated or altered)"
    columns = meta.get("columns")
    if columns is not None and sorted(table.column_names) != sorted(columns):
        return "its columns differ from those it was written with"
    if "repetition" in table.column_names:
        reps = set(table.column("repetition").to_pylist())
        if reps and reps != {saved_cell.get("repetition")}:
            return "holds rows of another repetition"
    digest = meta.get("rows_sha256")  # cell files written before checksums have none
    if digest is not None:
        try:
            actual_digest = rows_digest(table)
        except (TypeError, ValueError):
            return "its rows cannot be checksummed (altered values)"
        if actual_digest != digest:
            return "its rows differ from the checksum they were written with (altered)"
    return None
