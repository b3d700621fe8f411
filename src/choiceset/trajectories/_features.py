"""Features of waypoint paths: generic ones and the Panda's end-effector features (private).

A :class:`Feature` is a name and a function of a batch of waypoint paths ``(B, n, d)`` returning
``(B,)`` finite values. Any function works (non-linear, non-smooth, counts, indicators, even a
constant); the ones here are ready to use. Per-waypoint quantities are reduced over the path by
``reduce``: ``"mean"``, ``"min"``, ``"max"``, ``"final"``, ``"initial"``, ``"sum"``, or
``"below:X"`` / ``"above:X"``, the fraction of waypoints whose value is below / above X.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._errors import ConfigError, NumericalError, ShapeError

FeatureFn = Callable[[np.ndarray], np.ndarray]

#: The reductions of a per-waypoint quantity (plus ``below:X`` and ``above:X``).
REDUCTIONS: tuple[str, ...] = ("mean", "min", "max", "final", "initial", "sum")


@dataclass(frozen=True)
class Feature:
    """A named feature Phi_j of waypoint paths.

    Attributes:
        name: the feature's name (a column of the posterior table).
        fn: ``(B, n, d)`` states -> ``(B,)`` values.
    """

    name: str
    fn: FeatureFn

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"a feature needs a non-empty name, got {self.name!r}")
        if not callable(self.fn):
            raise ConfigError(f"feature {self.name!r}: fn is not callable")

    def __call__(self, states: np.ndarray) -> np.ndarray:
        x = np.asarray(states, dtype=np.float64)
        try:
            out = np.asarray(self.fn(x), dtype=np.float64)
        except (TypeError, ValueError, IndexError) as exc:
            raise ConfigError(f"feature {self.name!r} failed on states {x.shape}: {exc}") from None
        if out.shape == ():  # a constant feature
            out = np.full(x.shape[0], float(out))
        if out.shape != (x.shape[0],):
            raise ShapeError(
                f"feature {self.name!r} returned shape {out.shape} for states {x.shape}; "
                f"it must return ({x.shape[0]},)"
            )
        if not np.all(np.isfinite(out)):
            raise NumericalError(f"feature {self.name!r} returned NaN or infinite values")
        return out


def reducer(reduce: str) -> Callable[[np.ndarray], np.ndarray]:
    """``(B, n)`` per-waypoint values -> ``(B,)`` for a reduction name (see module doc)."""
    if not isinstance(reduce, str):
        raise ConfigError(f"reduce must be a string, got {reduce!r}")
    simple: dict[str, Callable[[np.ndarray], np.ndarray]] = {
        "mean": lambda v: v.mean(axis=1),
        "min": lambda v: v.min(axis=1),
        "max": lambda v: v.max(axis=1),
        "final": lambda v: v[:, -1],
        "initial": lambda v: v[:, 0],
        "sum": lambda v: v.sum(axis=1),
    }
    if reduce in simple:
        return simple[reduce]
    kind, sep, value = reduce.partition(":")
    if sep and kind in ("below", "above"):
        try:
            x = float(value)
        except ValueError:
            raise ConfigError(f"reduce {reduce!r}: {value!r} is not a number") from None
        if not np.isfinite(x):
            raise ConfigError(f"reduce {reduce!r}: the threshold must be finite")
        if kind == "below":
            return lambda v: np.mean(v < x, axis=1)
        return lambda v: np.mean(v > x, axis=1)
    raise ConfigError(
        f"unknown reduce {reduce!r}; known: {', '.join(REDUCTIONS)}, below:X, above:X"
    )


def _cols(columns: Sequence[int] | None) -> Any:
    if columns is None:
        return slice(None)
    idx = [int(c) for c in columns]
    if not idx:
        raise ConfigError("columns must not be empty")
    return np.asarray(idx)


def path_length(name: str = "path_length", columns: Sequence[int] | None = None) -> Feature:
    """Total Euclidean length of the path over ``columns`` (default all)."""
    sel = _cols(columns)

    def fn(x: np.ndarray) -> np.ndarray:
        return np.sum(np.linalg.norm(np.diff(x[..., sel], axis=1), axis=-1), axis=1)

    return Feature(name, fn)


def state_value(column: int, reduce: str = "mean", name: str | None = None) -> Feature:
    """One state column, reduced over the path."""
    red = reducer(reduce)
    col = int(column)
    return Feature(name or f"x{col}_{reduce}", lambda x: red(x[..., col]))


def distance_to(
    point: Sequence[float],
    reduce: str = "final",
    columns: Sequence[int] | None = None,
    name: str = "distance",
) -> Feature:
    """Euclidean distance of the states (``columns``) to ``point``, reduced over the path."""
    p = np.asarray(point, dtype=np.float64)
    red, sel = reducer(reduce), _cols(columns)
    return Feature(name, lambda x: red(np.linalg.norm(x[..., sel] - p, axis=-1)))


def roughness(name: str = "roughness") -> Feature:
    """Sum of squared second differences of the waypoints (0 for a straight, even path)."""
    return Feature(name, lambda x: np.sum(np.diff(x, n=2, axis=1) ** 2, axis=(1, 2)))


def constant(value: float = 1.0, name: str = "constant") -> Feature:
    """The same value for every path (a bias feature; it never changes a posterior)."""
    v = float(value)
    return Feature(name, lambda x: np.full(x.shape[0], v))


# -- the Panda's end-effector features (joint-space states, the 7 arm joints first) ----------


_KINEMATICS: contextvars.ContextVar[dict[Any, Any] | None] = contextvars.ContextVar(
    "choiceset_kinematics", default=None
)


@contextlib.contextmanager
def shared_kinematics() -> Iterator[None]:
    """Within this block, Panda features of the same states array share one forward-kinematics
    evaluation (the model's ``features`` uses it: k features cost one FK, not k)."""
    token = _KINEMATICS.set({})
    try:
        yield
    finally:
        _KINEMATICS.reset(token)


def _tool(x: np.ndarray, joints: Any) -> tuple[np.ndarray, np.ndarray]:
    from ..robots.panda import forward_kinematics

    cache = _KINEMATICS.get()
    key = (id(x), repr(joints))
    if cache is not None and key in cache:
        return cache[key][1]
    q = x[..., joints]
    if q.shape[-1] != 7:
        raise ShapeError(f"Panda features need 7 joint columns, got {q.shape[-1]}")
    out = forward_kinematics(q)
    if cache is not None:
        cache[key] = (x, out)  # holding x keeps its id unique while the block runs
    return out


def _joints(joints: Sequence[int] | None) -> Any:
    return slice(0, 7) if joints is None else np.asarray([int(j) for j in joints])


def ee_height(
    reduce: str = "mean", name: str = "height", joints: Sequence[int] | None = None
) -> Feature:
    """Height (m, base frame z) of the Panda's tool point, reduced over the path."""
    red, sel = reducer(reduce), _joints(joints)
    return Feature(name, lambda x: red(_tool(x, sel)[0][..., 2]))


def ee_distance(
    point: Sequence[float],
    reduce: str = "final",
    name: str = "distance",
    joints: Sequence[int] | None = None,
    axes: Sequence[int] | None = None,
) -> Feature:
    """Distance (m) of the Panda's tool point to ``point`` (base frame), reduced over the path;
    ``axes`` picks coordinates (e.g. ``[0, 1]``: horizontal distance only)."""
    red, sel = reducer(reduce), _joints(joints)
    ax = _cols(axes)
    p = np.asarray(point, dtype=np.float64)
    if p.shape != (3,) and axes is None:
        raise ShapeError(f"point must have 3 coordinates, got shape {p.shape}")
    target = p if axes is None or p.shape == (len(list(axes)),) else p[ax]

    def fn(x: np.ndarray) -> np.ndarray:
        pos = _tool(x, sel)[0][..., ax]
        return red(np.linalg.norm(pos - target, axis=-1))

    return Feature(name, fn)


def tool_tilt(
    reduce: str = "max", name: str = "tilt", joints: Sequence[int] | None = None
) -> Feature:
    """Angle (rad) of the Panda's tool axis from straight down, reduced over the path."""
    red, sel = reducer(reduce), _joints(joints)

    def fn(x: np.ndarray) -> np.ndarray:
        rot = _tool(x, sel)[1]
        return red(np.arccos(np.clip(-rot[..., 2, 2], -1.0, 1.0)))

    return Feature(name, fn)


def ee_path_length(name: str = "tool_path", joints: Sequence[int] | None = None) -> Feature:
    """Length (m) of the tool point's path through the waypoints."""
    sel = _joints(joints)

    def fn(x: np.ndarray) -> np.ndarray:
        pos = _tool(x, sel)[0]
        return np.sum(np.linalg.norm(np.diff(pos, axis=1), axis=-1), axis=1)

    return Feature(name, fn)
