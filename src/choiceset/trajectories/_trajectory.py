"""Recorded trajectories: timestamps, states, velocities, named channels, metadata (private).

A :class:`Trajectory` is one demonstration as a robot records it: variable length, sampled at
whatever rate the recorder ran, with no input sequence. States are joint positions (``space =
"joint"``) or task-space coordinates (``space = "task"``); ``units`` and ``frame`` say what the
numbers mean, ``rationality`` (beta) and ``info`` (participant, source file, device, ...) record
where it came from.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from .._errors import ConfigError, NonFiniteError, ShapeError

#: What ``Trajectory.space`` may be.
SPACES: tuple[str, ...] = ("joint", "task")

_CHANNEL = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def _real(x: Any, what: str, ndim: int) -> np.ndarray:
    try:
        raw = np.asarray(x)
        if raw.dtype.kind not in "fiub":
            raise TypeError(f"dtype {raw.dtype}")
        a = raw.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{what} must be a real numeric array ({exc})") from None
    if a.ndim != ndim:
        raise ShapeError(f"{what} must be {ndim}-D, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = int(a.size - np.count_nonzero(np.isfinite(a)))
        raise NonFiniteError(f"{what} contains {bad} NaN or infinite value(s)")
    return a


@dataclass(frozen=True, eq=False)
class Trajectory:
    """One recorded demonstration.

    Attributes:
        time: ``(n,)`` seconds, strictly increasing, ``n >= 2``.
        states: ``(n, d)`` joint positions or task-space coordinates at those times.
        velocities: ``(n, d)`` or ``None`` when not recorded.
        channels: name -> ``(n,)`` extra signals (gripper width or flag, buttons, ...).
        state_names: ``d`` names of the state columns (default ``x0 .. x{d-1}``).
        space: ``"joint"`` or ``"task"``.
        units: units of the states (e.g. ``"rad"``, ``"m"``).
        frame: the frame task-space states are expressed in, or the robot's name for joints.
        rationality: beta of the person (Eq. 3) when known, else ``None``.
        info: provenance, a JSON object (participant, source file, recorder, rate, ...).
    """

    time: np.ndarray
    states: np.ndarray
    velocities: np.ndarray | None = None
    channels: Mapping[str, np.ndarray] = field(default_factory=dict)
    state_names: tuple[str, ...] = ()
    space: str = "joint"
    units: str = "rad"
    frame: str = ""
    rationality: float | None = None
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = _real(self.time, "time", 1)
        x = _real(self.states, "states", 2)
        n, d = x.shape
        if t.shape[0] != n:
            raise ShapeError(f"time has {t.shape[0]} rows, states have {n}")
        if n < 2:
            raise ShapeError(f"a trajectory needs at least 2 samples, got {n}")
        if d < 1:
            raise ShapeError("states need at least one column")
        dt = np.diff(t)
        if np.any(dt <= 0):
            i = int(np.flatnonzero(dt <= 0)[0])
            raise ShapeError(
                f"time must be strictly increasing; sample {i + 1} ({t[i + 1]!r} s) does not "
                f"follow sample {i} ({t[i]!r} s)"
            )
        v = None
        if self.velocities is not None:
            v = _real(self.velocities, "velocities", 2)
            if v.shape != x.shape:
                raise ShapeError(f"velocities have shape {v.shape}, states {x.shape}")
        chans: dict[str, np.ndarray] = {}
        for name, c in dict(self.channels).items():
            if not isinstance(name, str) or not _CHANNEL.match(name):
                raise ConfigError(f"channel name {name!r} must be a plain identifier")
            arr = _real(c, f"channel {name!r}", 1)
            if arr.shape[0] != n:
                raise ShapeError(f"channel {name!r} has {arr.shape[0]} rows, states have {n}")
            chans[name] = _ro(arr)
        names = tuple(self.state_names) or tuple(f"x{i}" for i in range(d))
        if len(names) != d or not all(isinstance(s, str) and s for s in names):
            raise ShapeError(f"state_names must be {d} non-empty strings, got {names!r}")
        if len(set(names)) != d:
            raise ConfigError(f"state_names must be distinct, got {names!r}")
        if self.space not in SPACES:
            raise ConfigError(f"space must be one of {SPACES}, got {self.space!r}")
        for key in ("units", "frame"):
            if not isinstance(getattr(self, key), str):
                raise ConfigError(f"{key} must be a string, got {getattr(self, key)!r}")
        beta = self.rationality
        if beta is not None:
            from .._validation import check_rationality

            beta = check_rationality(beta)
        if not isinstance(self.info, Mapping):
            raise ConfigError(f"info must be a mapping, got {type(self.info).__name__}")
        object.__setattr__(self, "time", _ro(t))
        object.__setattr__(self, "states", _ro(x))
        object.__setattr__(self, "velocities", None if v is None else _ro(v))
        object.__setattr__(self, "channels", MappingProxyType(chans))
        object.__setattr__(self, "state_names", names)
        object.__setattr__(self, "rationality", beta)
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @property
    def state_dim(self) -> int:
        return int(self.states.shape[1])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.time[-1] - self.time[0])

    @property
    def rate(self) -> float:
        """Mean sampling rate in Hz."""
        return float((len(self) - 1) / self.duration)

    def replace(self, **changes: Any) -> Trajectory:
        """A copy with some fields changed (validated again)."""
        kw: dict[str, Any] = {
            "time": self.time,
            "states": self.states,
            "velocities": self.velocities,
            "channels": dict(self.channels),
            "state_names": self.state_names,
            "space": self.space,
            "units": self.units,
            "frame": self.frame,
            "rationality": self.rationality,
            "info": dict(self.info),
        }
        unknown = set(changes) - set(kw)
        if unknown:
            raise ConfigError(f"unknown Trajectory field(s): {', '.join(sorted(unknown))}")
        kw.update(changes)
        return Trajectory(**kw)
