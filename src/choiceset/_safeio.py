"""Bounded, non-blocking reads of user files, and quiet imports of chatty C extensions (private).

Every file the library reads on a user's behalf goes through :func:`regular_file` first: a FIFO,
a device or a socket would block a read forever (or return endless bytes), so only regular
files are opened. ``.npz`` archives are checked by :func:`check_npz` *before* any array is
loaded: each member's ``.npy`` header is read on its own (a few hundred bytes) and the arrays'
sizes, as the headers declare them and as the zip directory declares their uncompressed
bytes, must stay within a budget (``MAX_LOAD_BYTES``, overridable with
``$CHOICESET_MAX_LOAD_BYTES``), so a 1 KB file that claims terabytes or a small archive that
decompresses to gigabytes is refused with a clear error instead of exhausting memory.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import sys
import tempfile
import zipfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import ConfigError

#: Default budget for the arrays of one loaded file (bytes, uncompressed): 1 GiB.
MAX_LOAD_BYTES = 1 << 30
#: Environment variable that overrides :data:`MAX_LOAD_BYTES` (an integer number of bytes).
MAX_LOAD_ENV = "CHOICESET_MAX_LOAD_BYTES"


def max_load_bytes() -> int:
    """The budget in force: ``$CHOICESET_MAX_LOAD_BYTES`` when set, else 1 GiB."""
    raw = os.environ.get(MAX_LOAD_ENV)
    if raw is None or raw == "":
        return MAX_LOAD_BYTES
    try:
        value = int(raw)
    except ValueError:
        raise ConfigError(
            f"${MAX_LOAD_ENV} must be an integer number of bytes, got {raw!r}"
        ) from None
    if value < 1:
        raise ConfigError(f"${MAX_LOAD_ENV} must be >= 1, got {value}")
    return value


def regular_file(path: str | os.PathLike[str], what: str, error: type[Exception]) -> Path:
    """``path`` when it names a regular file; a FIFO, device, socket or folder raises ``error``.

    The check uses ``os.stat`` (which follows symbolic links) and never opens the file, so it
    cannot block on a FIFO.
    """
    p = Path(path)
    if "\x00" in str(p):
        raise error(f"{what} {str(p)!r}: a path cannot contain NUL bytes")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise error(f"{p}: no such file") from None
    except OSError as exc:
        raise error(f"{p}: cannot read it ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise error(f"{p}: is a folder, not a {what}")
    if not stat.S_ISREG(st.st_mode):
        kind = (
            "a FIFO (named pipe)"
            if stat.S_ISFIFO(st.st_mode)
            else "a device"
            if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
            else "a socket"
            if stat.S_ISSOCK(st.st_mode)
            else "not a regular file"
        )
        raise error(f"{p}: is {kind}, not a {what} (only regular files are read)")
    return p


def check_npz(
    path: Path, error: type[Exception], budget: int | None = None, what: str = ".npz archive"
) -> None:
    """Refuse an ``.npz`` whose arrays would exceed ``budget`` bytes once loaded.

    Reads the zip directory and each member's ``.npy`` header only. Raises ``error`` naming the
    file and the member for a header that cannot be read, an object (pickled) array, or sizes
    beyond the budget.
    """
    limit = max_load_bytes() if budget is None else int(budget)
    total_declared = 0
    total_zip = 0
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                total_zip += int(info.file_size)
                if not info.filename.endswith(".npy"):
                    continue
                with zf.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    if version == (1, 0):
                        shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
                    else:
                        shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
                if dtype.hasobject:
                    raise error(
                        f"{path}: member {info.filename!r} holds Python objects (a pickle), "
                        "which are never loaded"
                    )
                total_declared += int(np.prod(shape, dtype=np.float64)) * dtype.itemsize
    except error:
        raise
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise error(f"{path}: not a {what} ({exc})") from None
    worst = max(total_declared, total_zip)
    if worst > limit:
        raise error(
            f"{path}: its arrays would take {worst / 2**20:.1f} MiB once loaded, above the "
            f"limit of {limit / 2**20:.1f} MiB (set ${MAX_LOAD_ENV} to raise it)"
        )


@contextlib.contextmanager
def quiet_c_output() -> Iterator[None]:
    """Silence what C code writes straight to file descriptors 1 and 2 (banners of compiled
    extensions such as PyBullet's "build time" line), restoring both afterwards.

    Python-level writes inside the block are flushed first and go to the same sink, so use it
    around imports and calls that print nothing the user needs.
    """
    try:
        fds = (sys.stdout.fileno(), sys.stderr.fileno())
    except (AttributeError, OSError, ValueError):  # pytest capture, closed or foreign streams
        yield
        return
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    saved = [os.dup(fd) for fd in fds]
    try:
        with tempfile.TemporaryFile() as sink:
            for fd in fds:
                os.dup2(sink.fileno(), fd)
            try:
                yield
            finally:
                for stream in (sys.stdout, sys.stderr):
                    with contextlib.suppress(OSError, ValueError):
                        stream.flush()
                for fd, old in zip(fds, saved, strict=True):
                    os.dup2(old, fd)
    finally:
        for old in saved:
            os.close(old)


def import_quietly(module: str) -> object:
    """``importlib.import_module(module)`` with its C-level banner silenced."""
    import importlib

    if module in sys.modules:
        return sys.modules[module]
    with quiet_c_output():
        return importlib.import_module(module)


def npz_target(path: str | os.PathLike[str], overwrite: bool, error: type[Exception]) -> Path:
    """Where an ``.npz`` file for ``path`` goes (``.npz`` appended if missing); an existing
    file without ``overwrite`` raises ``error`` (nothing already saved is replaced)."""
    target = Path(path)
    if target.suffix != ".npz":
        target = target.with_name(target.name + ".npz")
    if target.exists() and not overwrite:
        raise error(f"{target}: exists (pass overwrite=True to replace it)")
    return target


def atomic_write(target: Path, data: bytes, error: type[Exception] | None = None) -> None:
    """Write ``data`` to ``target``: a temporary file in the same folder, fsynced, renamed.

    An ``OSError`` is raised as ``error`` naming the file (when given); the temporary file is
    removed on every failure, so a half-written file never replaces a saved one.
    """
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        if error is None:
            raise
        raise error(f"{target}: cannot write ({exc.strerror or exc})") from None


def load_npz(
    path: str | os.PathLike[str],
    required: Sequence[str],
    error: type[Exception],
    what: str,
) -> tuple[Path, dict[str, np.ndarray]]:
    """Every array of an ``.npz`` file, read safely: a regular file (:func:`regular_file`),
    within the load budget (:func:`check_npz`), never unpickled, with ``required`` keys.

    Returns ``(path, arrays)``; any problem raises ``error`` with one line naming the file.
    """
    p = regular_file(path, what, error)
    check_npz(p, error, what=what)
    try:
        with np.load(p, allow_pickle=False) as z:
            missing = [k for k in required if k not in z.files]
            if missing:
                raise error(f"{p}: missing key(s) {', '.join(missing)}")
            arrays = {k: z[k] for k in z.files}
    except error:
        raise
    except FileNotFoundError:
        raise error(f"{p}: no such file") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise error(f"{p}: not a {what} ({exc})") from None
    return p, arrays


def format_meta(
    p: Path, raw: np.ndarray, fmt: str, version: int, error: type[Exception]
) -> dict[str, Any]:
    """The JSON object in an archive's ``meta`` array, checked to be format ``fmt`` at
    ``version``; anything else raises ``error`` naming the file."""
    try:
        meta = json.loads(str(raw[()]))
    except (ValueError, TypeError, IndexError) as exc:
        raise error(f"{p}: meta is not JSON ({exc})") from None
    except RecursionError:
        raise error(f"{p}: meta is JSON nested too deeply to read") from None
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        raise error(f"{p}: meta.format is not {fmt!r}")
    if meta.get("format_version") != version:
        raise error(
            f"{p}: format_version {meta.get('format_version')!r} is not supported "
            f"(this version reads {version})"
        )
    return meta
