"""Time normalisation and resampling of recorded trajectories (private).

Every function is explicit about what it does to time: :func:`resample_time` keeps the
recording's clock and samples it uniformly, :func:`resample_arc_length` places waypoints at
equal distances along the path (pauses vanish, the clock follows the path), and
:func:`normalise_time` maps the clock onto ``[0, 1]``. All use linear interpolation of the
states and velocities; channels are held (zero-order hold, for flags and buttons) or
interpolated linearly (``channels="linear"``). Vectorised over waypoints and columns.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._errors import ConfigError, ShapeError
from ._trajectory import Trajectory

#: How channels are resampled.
CHANNEL_METHODS: tuple[str, ...] = ("hold", "linear")


def _check_n(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or int(n) < 2:
        raise ConfigError(f"the number of waypoints must be an integer >= 2, got {n!r}")
    return int(n)


def interpolate(xp: np.ndarray, fp: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Linear interpolation of the rows of ``fp`` ``(n, ...)`` sampled at strictly increasing
    ``xp`` ``(n,)`` to the points ``x`` ``(N,)`` (clamped to the ends), all columns at once."""
    i = np.clip(np.searchsorted(xp, x, side="right"), 1, xp.shape[0] - 1)
    x0, x1 = xp[i - 1], xp[i]
    w = np.clip((x - x0) / (x1 - x0), 0.0, 1.0)
    w = w.reshape(w.shape + (1,) * (fp.ndim - 1))
    return fp[i - 1] * (1.0 - w) + fp[i] * w


def _hold(xp: np.ndarray, fp: np.ndarray, x: np.ndarray) -> np.ndarray:
    i = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, xp.shape[0] - 1)
    return fp[i]


def _at(traj: Trajectory, t_new: np.ndarray, channels: str) -> dict[str, Any]:
    if channels not in CHANNEL_METHODS:
        raise ConfigError(f"channels must be one of {CHANNEL_METHODS}, got {channels!r}")
    how = interpolate if channels == "linear" else _hold
    return {
        "time": t_new,
        "states": interpolate(traj.time, traj.states, t_new),
        "velocities": None
        if traj.velocities is None
        else interpolate(traj.time, traj.velocities, t_new),
        "channels": {k: how(traj.time, v, t_new) for k, v in traj.channels.items()},
    }


def resample_time(traj: Trajectory, n: int, *, channels: str = "hold") -> Trajectory:
    """``n`` waypoints at equal time steps from the first to the last sample (both kept).

    The same motion recorded at 10 Hz and at 100 Hz gives the same waypoints up to the
    interpolation error of the slower recording.
    """
    n = _check_n(n)
    t_new = np.linspace(traj.time[0], traj.time[-1], n)
    info = {**dict(traj.info), "resampled": {"method": "time", "waypoints": n}}
    return traj.replace(**_at(traj, t_new, channels), info=info)


def arc_length(states: Any, weights: Any = None) -> np.ndarray:
    """``(n,)`` cumulative Euclidean path length of ``(n, d)`` states (0 at the start);
    ``weights`` ``(d,)`` scales each column first (e.g. to mix radians and metres)."""
    x = np.asarray(states, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 1:
        raise ShapeError(f"states must be (n, d), got shape {x.shape}")
    if weights is not None:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (x.shape[1],) or np.any(w < 0) or not np.all(np.isfinite(w)):
            raise ShapeError(f"weights must be {x.shape[1]} finite values >= 0")
        x = x * w
    step = np.sqrt(np.sum(np.diff(x, axis=0) ** 2, axis=1))
    return np.concatenate([[0.0], np.cumsum(step)])


def resample_arc_length(
    traj: Trajectory, n: int, *, weights: Any = None, channels: str = "hold"
) -> Trajectory:
    """``n`` waypoints at equal path length along the states (first and last sample kept).

    Invariant to how the motion was timed (a pause, a slower or faster playback, another
    recording rate give the same waypoints); the times of the waypoints follow the path, so
    they stay strictly increasing. A trajectory that does not move is a :class:`ConfigError`.
    """
    n = _check_n(n)
    s = arc_length(traj.states, weights)
    if not s[-1] > 0:
        raise ConfigError("the trajectory does not move: arc-length resampling is undefined")
    keep = np.concatenate([[True], np.diff(s) > 0])  # pauses: keep the first sample of each
    s_k, t_k = s[keep], traj.time[keep]
    t_new = interpolate(s_k, t_k, np.linspace(0.0, s[-1], n))
    t_new[-1] = traj.time[-1]
    bad = np.diff(t_new) <= 0
    if np.any(bad):  # only possible for float round-off on a nearly still path
        raise ConfigError("arc-length waypoints are too close in time; use fewer waypoints")
    info = {**dict(traj.info), "resampled": {"method": "arc_length", "waypoints": n}}
    return traj.replace(**_at(traj, t_new, channels), info=info)


def normalise_time(traj: Trajectory) -> Trajectory:
    """The same samples on the clock ``(t - t0) / (t_end - t0)`` in ``[0, 1]``; velocities are
    rescaled to units per normalised time (multiplied by the duration)."""
    dur = traj.duration
    t = (traj.time - traj.time[0]) / dur
    v = None if traj.velocities is None else traj.velocities * dur
    info = {**dict(traj.info), "time_normalised": {"duration_s": dur}}
    return traj.replace(time=t, velocities=v, info=info)


def split_by_channel(
    traj: Trajectory, channel: str, *, threshold: float = 0.5, min_samples: int = 2
) -> list[Trajectory]:
    """The runs of samples where ``channel`` is above ``threshold`` (a button held, a
    recording flag), each as its own trajectory, in order; runs shorter than ``min_samples``
    are dropped. ``info`` gets ``segment`` (its index) and ``source`` names the run.

    Raises :class:`ConfigError` for an unknown channel or when no run is long enough.
    """
    if channel not in traj.channels:
        known = ", ".join(sorted(traj.channels)) or "none"
        raise ConfigError(f"no channel {channel!r} to split on (channels: {known})")
    if isinstance(min_samples, bool) or not isinstance(min_samples, int) or min_samples < 2:
        raise ConfigError(f"min_samples must be an integer >= 2, got {min_samples!r}")
    on = np.asarray(traj.channels[channel]) > float(threshold)
    edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    keep = (stops - starts) >= min_samples
    starts, stops = starts[keep], stops[keep]
    src = str(traj.info.get("source", "the recording"))
    if starts.size == 0:
        raise ConfigError(
            f"{src}: channel {channel!r} is never above {threshold:g} for {min_samples} "
            "samples in a row; nothing to split"
        )
    out = []
    for i, (a, b) in enumerate(zip(starts, stops, strict=True)):
        sl = slice(int(a), int(b))
        info = {**dict(traj.info), "segment": i, "source": f"{src} [segment {i}]"}
        out.append(
            traj.replace(
                time=traj.time[sl],
                states=traj.states[sl],
                velocities=None if traj.velocities is None else traj.velocities[sl],
                channels={k: v[sl] for k, v in traj.channels.items()},
                info=info,
            )
        )
    return out
