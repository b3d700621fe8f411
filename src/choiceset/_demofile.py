"""Demonstrations on disk: one ``.npz`` file per set of demonstrations of one task (private).

Format (``FORMAT`` = ``"choiceset.demonstrations"``, ``FORMAT_VERSION`` = 1), a plain NumPy
``.npz`` archive (no pickle: it loads with ``numpy.load(path, allow_pickle=False)``):

=================  ==================  ==================================================
key                dtype, shape        meaning
=================  ==================  ==================================================
``contexts``       float64 ``(N, c)``  what the robot observed about each episode
``inputs``         float64 ``(N, T, m)``  the person's inputs U (in the task's interface)
``states``         float64 ``(N, T+1, d)``  the resulting trajectory xi = g(U; context)
``meta``           unicode ``()``      a JSON object, see below
=================  ==================  ==================================================

``meta`` holds ``format``, ``format_version``, ``task_id`` (a registered id such as
``"lavaworld-v0"``, or a learning task: ``"module:factory"`` or a task file ``"*.toml"``, see
:func:`choiceset.trajectories.load_task`), ``task_params`` (the keyword arguments the task
was made with, a JSON object) and ``info`` (free JSON: participant id, recording tool, input
device, timestamps, ...). All demonstrations of one file share the task and its horizon T.

Writes are atomic (a temporary file in the same folder, fsynced, renamed over the target), so a
file is either complete or absent; an existing file is never overwritten unless
``overwrite=True``.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import ChoiceSetError, ConfigError, EmptyError, ShapeError, UnknownNameError
from ._safeio import atomic_write, format_meta, load_npz, npz_target
from .tasks._protocol import Demonstration

FORMAT = "choiceset.demonstrations"
FORMAT_VERSION = 1
_KEYS = ("contexts", "inputs", "states", "meta")


class DemonstrationFileError(ChoiceSetError):
    """A demonstration file cannot be read or is malformed; the message names file and reason."""


@dataclass(frozen=True)
class DemonstrationFile:
    """The content of a demonstration file.

    Attributes:
        task_id: the registered task id the demonstrations belong to.
        demos: the demonstrations, in recording order.
        task_params: keyword arguments the task was made with (``choiceset.tasks.make(task_id,
            **task_params)`` rebuilds the robot's model).
        info: free-form JSON metadata (participant, device, timestamps, ...).
    """

    task_id: str
    demos: tuple[Demonstration, ...]
    task_params: Mapping[str, Any] = field(default_factory=dict)
    info: Mapping[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.demos)


def _json(obj: Any, what: str) -> str:
    try:
        return json.dumps(obj, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{what} must be JSON-serialisable (finite numbers): {exc}") from None


def _check_task_id(task_id: str) -> None:
    """A registered task id, or a learning task's ``module:factory`` or ``*.toml`` file."""
    if ":" in task_id or task_id.endswith(".toml"):
        return
    from .tasks import registered

    known = registered()
    if task_id not in known:
        raise UnknownNameError(
            f"unknown task {task_id!r}: save demonstrations of a registered task (one of "
            f"{', '.join(sorted(known))}) or of a learning task given as module:factory or a "
            "task file (.toml)"
        )


def save_demonstrations(
    path: str | os.PathLike[str],
    demos: Sequence[Demonstration],
    *,
    task_id: str,
    task_params: Mapping[str, Any] | None = None,
    info: Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> Path:
    """Write ``demos`` of task ``task_id`` to ``path`` (``.npz``), atomically; returns the path.

    Raises :class:`~choiceset.EmptyError` for no demonstrations, :class:`ShapeError` when they
    differ in horizon, input, state or context size, and :class:`DemonstrationFileError` when
    the file exists (and ``overwrite`` is false) or cannot be written.
    """
    demos = tuple(demos)
    if not demos:
        raise EmptyError("no demonstrations to save")
    for i, d in enumerate(demos):
        if not isinstance(d, Demonstration):
            raise ShapeError(f"demos[{i}] is a {type(d).__name__}, not a Demonstration")
    if not isinstance(task_id, str) or not task_id:
        raise ConfigError(f"task_id must be a non-empty string, got {task_id!r}")
    _check_task_id(task_id)
    first = demos[0]
    for i, d in enumerate(demos[1:], start=1):
        for name in ("context", "inputs", "states"):
            if getattr(d, name).shape != getattr(first, name).shape:
                raise ShapeError(
                    f"demos[{i}].{name} has shape {getattr(d, name).shape}, demos[0] has "
                    f"{getattr(first, name).shape} (one file holds one task's horizon)"
                )
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "task_id": task_id,
        "task_params": dict(task_params or {}),
        "info": dict(info or {}),
    }
    meta_json = _json(meta, "task_params and info")
    target = npz_target(path, overwrite, DemonstrationFileError)
    buf = io.BytesIO()
    np.savez(
        buf,
        contexts=np.stack([d.context for d in demos]),
        inputs=np.stack([d.inputs for d in demos]),
        states=np.stack([d.states for d in demos]),
        meta=np.array(meta_json),
    )
    atomic_write(target, buf.getvalue(), DemonstrationFileError)
    return target


def load_demonstrations(path: str | os.PathLike[str]) -> DemonstrationFile:
    """Read a file written by :func:`save_demonstrations` (or by any tool that follows the
    format in this module's documentation), checking every key, dtype and shape."""
    p, arrays = load_npz(path, _KEYS, DemonstrationFileError, "demonstration .npz file")
    meta = format_meta(p, arrays["meta"], FORMAT, FORMAT_VERSION, DemonstrationFileError)
    task_id = meta.get("task_id")
    if not isinstance(task_id, str) or not task_id:
        raise DemonstrationFileError(f"{p}: meta.task_id must be a non-empty string")
    for key in ("task_params", "info"):
        if not isinstance(meta.get(key, {}), dict):
            raise DemonstrationFileError(f"{p}: meta.{key} must be a JSON object")
    ctx, u, x = arrays["contexts"], arrays["inputs"], arrays["states"]
    for name, a, nd in (("contexts", ctx, 2), ("inputs", u, 3), ("states", x, 3)):
        if a.dtype.kind not in "fiu" or a.ndim != nd:
            raise DemonstrationFileError(
                f"{p}: {name} must be a real {nd}-D array, got {a.dtype} with shape {a.shape}"
            )
    n = ctx.shape[0]
    if n == 0:
        raise DemonstrationFileError(f"{p}: holds no demonstrations")
    if u.shape[0] != n or x.shape[0] != n:
        raise DemonstrationFileError(
            f"{p}: contexts, inputs and states disagree on N ({n}, {u.shape[0]}, {x.shape[0]})"
        )
    if x.shape[1] != u.shape[1] + 1:
        raise DemonstrationFileError(
            f"{p}: states must have T+1={u.shape[1] + 1} time steps, got {x.shape[1]}"
        )
    try:
        demos = tuple(Demonstration(ctx[i], u[i], x[i]) for i in range(n))
    except ChoiceSetError as exc:  # NaN or inf
        raise DemonstrationFileError(f"{p}: {exc}") from None
    return DemonstrationFile(
        task_id, demos, dict(meta.get("task_params", {})), meta.get("info", {})
    )
