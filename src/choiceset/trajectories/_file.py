"""Trajectory files: one ``.npz`` per set of recorded demonstrations (private).

Format ``"choiceset.trajectories"``, version 1: a plain NumPy ``.npz`` archive that loads with
``numpy.load(path, allow_pickle=False)``. Trajectories of different lengths are stored one after
another; ``offsets`` says where each one starts.

=====================  ==================  ==============================================
key                    dtype, shape        meaning
=====================  ==================  ==============================================
``offsets``            int64 ``(N + 1,)``  rows of trajectory i: ``offsets[i]:offsets[i+1]``
``time``               float64 ``(R,)``    seconds (strictly increasing per trajectory)
``states``             float64 ``(R, d)``  joint or task-space states
``velocities``         float64 ``(R, d)``  optional
``channel/NAME``       float64 ``(R,)``    optional extra channels (gripper, buttons, ...)
``meta``               unicode ``()``      a JSON object, below
=====================  ==================  ==============================================

``meta``: ``format``, ``format_version``, ``state_names`` (d strings), ``space`` (``"joint"``
or ``"task"``), ``units``, ``frame``, ``channels`` (the channel names), ``rationality``
(a list of N betas or nulls), ``info`` (N JSON objects: provenance per trajectory) and
``file_info`` (a JSON object for the whole file). All trajectories of a file share the state
columns, space, units, frame, channels and whether velocities were recorded.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import ChoiceSetError, ConfigError, EmptyError, ShapeError
from .._safeio import atomic_write, format_meta, load_npz, npz_target
from ._trajectory import Trajectory

FORMAT = "choiceset.trajectories"
FORMAT_VERSION = 1


class TrajectoryFileError(ChoiceSetError):
    """A trajectory file cannot be read or is malformed; the message names file and reason."""


def _same(trajs: Sequence[Trajectory]) -> None:
    first = trajs[0]
    for i, t in enumerate(trajs[1:], start=1):
        for key in ("state_names", "space", "units", "frame"):
            if getattr(t, key) != getattr(first, key):
                raise ShapeError(
                    f"trajectory {i} has {key} {getattr(t, key)!r}, trajectory 0 has "
                    f"{getattr(first, key)!r} (one file holds one kind of recording)"
                )
        if set(t.channels) != set(first.channels):
            raise ShapeError(
                f"trajectory {i} has channels {sorted(t.channels)}, trajectory 0 has "
                f"{sorted(first.channels)}"
            )
        if (t.velocities is None) != (first.velocities is None):
            raise ShapeError(f"trajectory {i} and trajectory 0 differ in recording velocities")


def save_trajectories(
    path: str | os.PathLike[str],
    trajectories: Sequence[Trajectory],
    *,
    info: Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write ``trajectories`` to ``path`` (``.npz`` appended when missing), atomically.

    Raises :class:`~choiceset.EmptyError` for none, :class:`~choiceset.ShapeError` when they
    are not one kind of recording, :class:`TrajectoryFileError` when the file exists (without
    ``overwrite``) or cannot be written.
    """
    trajs = tuple(trajectories)
    if not trajs:
        raise EmptyError("no trajectories to save")
    for i, t in enumerate(trajs):
        if not isinstance(t, Trajectory):
            raise ShapeError(f"trajectories[{i}] is a {type(t).__name__}, not a Trajectory")
    _same(trajs)
    first = trajs[0]
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "state_names": list(first.state_names),
        "space": first.space,
        "units": first.units,
        "frame": first.frame,
        "channels": sorted(first.channels),
        "rationality": [t.rationality for t in trajs],
        "info": [dict(t.info) for t in trajs],
        "file_info": dict(info or {}),
    }
    try:
        meta_json = json.dumps(meta, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"info must be JSON-serialisable (finite numbers): {exc}") from None
    arrays: dict[str, Any] = {
        "offsets": np.concatenate([[0], np.cumsum([len(t) for t in trajs])]).astype(np.int64),
        "time": np.concatenate([t.time for t in trajs]),
        "states": np.concatenate([t.states for t in trajs]),
        "meta": np.array(meta_json),
    }
    if first.velocities is not None:
        arrays["velocities"] = np.concatenate(
            [t.velocities for t in trajs if t.velocities is not None]
        )
    for name in first.channels:
        arrays[f"channel/{name}"] = np.concatenate([t.channels[name] for t in trajs])
    target = npz_target(path, overwrite, TrajectoryFileError)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write(target, buf.getvalue(), TrajectoryFileError)
    return target


def is_trajectory_file(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is an ``.npz`` archive in this format (by its ``meta.format``)."""
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            if "meta" not in z.files:
                return False
            meta = json.loads(str(z["meta"][()]))
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, TypeError):
        return False
    return isinstance(meta, dict) and meta.get("format") == FORMAT


def load_trajectories(path: str | os.PathLike[str]) -> list[Trajectory]:
    """Read a file written by :func:`save_trajectories`, checking every key, dtype and shape."""
    p, arrays = load_npz(
        path, ("offsets", "time", "states", "meta"), TrajectoryFileError, "trajectory .npz file"
    )
    meta = format_meta(p, arrays["meta"], FORMAT, FORMAT_VERSION, TrajectoryFileError)
    off, t, x = arrays["offsets"], arrays["time"], arrays["states"]
    if off.dtype.kind not in "iu" or off.ndim != 1 or off.size < 2:
        raise TrajectoryFileError(f"{p}: offsets must be a 1-D integer array of N + 1 >= 2 rows")
    if t.ndim != 1 or x.ndim != 2 or t.shape[0] != x.shape[0]:
        raise TrajectoryFileError(
            f"{p}: time (R,) and states (R, d) disagree: shapes {t.shape} and {x.shape}"
        )
    if off[0] != 0 or off[-1] != t.shape[0] or np.any(np.diff(off) < 2):
        raise TrajectoryFileError(
            f"{p}: offsets must start at 0, end at {t.shape[0]} and give every trajectory at "
            "least 2 rows"
        )
    names = list(meta.get("channels", []))
    chans = {}
    for name in names:
        key = f"channel/{name}"
        if key not in arrays:
            raise TrajectoryFileError(f"{p}: meta names channel {name!r} but {key} is missing")
        chans[name] = arrays[key]
    vel = arrays.get("velocities")
    n = off.size - 1
    betas = meta.get("rationality", [None] * n)
    infos = meta.get("info", [{}] * n)
    if not isinstance(betas, list) or len(betas) != n:
        raise TrajectoryFileError(f"{p}: meta.rationality must list {n} values")
    if (
        not isinstance(infos, list)
        or len(infos) != n
        or not all(isinstance(i, dict) for i in infos)
    ):
        raise TrajectoryFileError(f"{p}: meta.info must list {n} JSON objects")
    out = []
    for i in range(n):
        a, b = int(off[i]), int(off[i + 1])
        try:
            out.append(
                Trajectory(
                    t[a:b],
                    x[a:b],
                    None if vel is None else vel[a:b],
                    {k: v[a:b] for k, v in chans.items()},
                    tuple(meta.get("state_names", ())),
                    meta.get("space", "joint"),
                    meta.get("units", ""),
                    meta.get("frame", ""),
                    betas[i],
                    infos[i],
                )
            )
        except ChoiceSetError as exc:
            raise TrajectoryFileError(f"{p}: trajectory {i}: {exc}") from None
    return out
