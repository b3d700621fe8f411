"""Learning-only tasks: a model to learn with, no simulated person (private).

A :class:`LearningTask` is what learning from recordings needs and nothing more: the robot's
:class:`~choiceset.tasks.TaskModel` and, for recorded trajectories, how to read tables of them.
No simulated human, true reward index or context sampler: only learners that are not told the
person's choice set (Ours, Noise, BIRL, BIRL-optima, Ours-robust) can run on one.

:func:`load_task` reads ``module:factory`` (or ``path/to/file.py:factory``), whose factory
returns a :class:`LearningTask`, a registered-style :class:`~choiceset.tasks.Task` or a bare
:class:`~choiceset.tasks.TaskModel`, or a task file (``.toml``, see :func:`task_from_toml` and
``docs/recordings.md``).
"""

from __future__ import annotations

import importlib
import importlib.util
import itertools
import sys
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from .._errors import ChoiceSetError, ConfigError
from ..tasks._protocol import Demonstration, TaskModel
from . import _features as F
from ._model import TrajectoryModel
from ._trajectory import Trajectory


@dataclass(frozen=True)
class LearningTask:
    """A task to learn from recorded demonstrations.

    Attributes:
        id: a name for outputs (``summary.json``, the console).
        model: the robot's :class:`~choiceset.tasks.TaskModel`.
        table: how CSV/Parquet tables of recordings map to trajectories (keyword arguments of
            :func:`~choiceset.trajectories.read_table`), e.g. ``{"time": "t"}``.
        params: how the task was made (recorded in ``summary.json``).
    """

    id: str
    model: TaskModel
    table: Mapping[str, Any] = field(default_factory=dict)
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise ConfigError(f"a learning task needs a non-empty id, got {self.id!r}")
        if not isinstance(self.model, TaskModel):
            raise ConfigError(
                f"task {self.id!r}: model is a {type(self.model).__name__}, not a TaskModel"
            )
        object.__setattr__(self, "table", MappingProxyType(dict(self.table)))
        object.__setattr__(self, "params", MappingProxyType(dict(self.params)))

    def demonstrations(self, trajectories: Sequence[Trajectory]) -> list[Demonstration]:
        """Recordings as demonstrations of :attr:`model` (a :class:`TrajectoryModel`)."""
        if not isinstance(self.model, TrajectoryModel):
            raise ConfigError(
                f"task {self.id!r}: its model is not a TrajectoryModel, so it cannot take "
                "recorded trajectories; give demonstration files of its own inputs instead"
            )
        return self.model.demonstrations(trajectories)


def as_learning_task(obj: Any, name: str) -> LearningTask:
    """A :class:`LearningTask` from a factory's result (a LearningTask, Task or TaskModel)."""
    from ..tasks._registry import Task

    if isinstance(obj, LearningTask):
        return obj
    if isinstance(obj, Task):
        return LearningTask(obj.id, obj.model, params=dict(obj.params))
    if isinstance(obj, TaskModel):
        return LearningTask(name, obj)
    raise ConfigError(
        f"{name} returned a {type(obj).__name__}; it must return a LearningTask, a Task or a "
        "TaskModel"
    )


def import_object(ref: str) -> Any:
    """``module:attr`` or ``path/to/file.py:attr`` -> the object (a clear error otherwise)."""
    mod_name, sep, attr = str(ref).rpartition(":")
    if not sep or not mod_name or not attr:
        raise ConfigError(f"{ref!r} must look like module:name or path/to/file.py:name")
    try:
        if mod_name.endswith(".py"):
            path = Path(mod_name).resolve()
            if not path.is_file():
                raise ConfigError(f"{ref!r}: no such file {str(path)!r}")
            key = f"choiceset_user_{abs(hash(str(path)))}"
            module = sys.modules.get(key)
            if module is None:
                spec = importlib.util.spec_from_file_location(key, path)
                if spec is None or spec.loader is None:
                    raise ConfigError(f"{ref!r}: cannot import {str(path)!r}")
                module = importlib.util.module_from_spec(spec)
                sys.modules[key] = module
                try:
                    spec.loader.exec_module(module)
                except BaseException:
                    del sys.modules[key]
                    raise
        else:
            module = importlib.import_module(mod_name)
    except ChoiceSetError:
        raise
    except (ImportError, SyntaxError) as exc:
        raise ConfigError(f"{ref!r}: cannot import {mod_name!r} ({exc})") from None
    try:
        return getattr(module, attr)
    except AttributeError:
        raise ConfigError(f"{ref!r}: {mod_name!r} has no attribute {attr!r}") from None


def load_task(spec: str | Path) -> LearningTask:
    """The learning task of ``spec``: a task file ``*.toml`` or ``module:factory``."""
    s = str(spec)
    if s.endswith(".toml"):
        return task_from_toml(s)
    factory = import_object(s)
    if not callable(factory):
        raise ConfigError(f"{s!r} is not callable")
    try:
        obj = factory()
    except TypeError as exc:
        raise ConfigError(f"{s!r}: calling it with no arguments failed ({exc})") from None
    return as_learning_task(obj, s)


# -- task files --------------------------------------------------------------------------------

#: Feature kinds of a task file -> the function that makes them.
FEATURE_KINDS: dict[str, Callable[..., F.Feature]] = {
    "ee_height": F.ee_height,
    "ee_distance": F.ee_distance,
    "tool_tilt": F.tool_tilt,
    "ee_path_length": F.ee_path_length,
    "path_length": F.path_length,
    "distance": F.distance_to,
    "state": F.state_value,
    "roughness": F.roughness,
    "constant": F.constant,
}
_ROBOTS = ("panda",)
_TASK_KEYS = {
    "id", "robot", "waypoints", "resample", "origin", "lower", "upper", "state_names",
    "tolerance", "upsample", "plan_population", "plan_iterations", "plan_refine", "seed",
}  # fmt: skip
_TABLE_KEYS = {"time", "states", "velocities", "channels", "demo", "time_unit", "units", "frame",
               "space", "rationality"}  # fmt: skip


def _feature(i: int, entry: Any, base: Path) -> F.Feature:
    where = f"features[{i}]"
    if not isinstance(entry, Mapping):
        raise ConfigError(f"{where} must be a table")
    kw = dict(entry)
    kind = kw.pop("kind", None)
    if kind == "python":
        ref = kw.pop("function", None)
        name = kw.pop("name", None)
        if not isinstance(ref, str) or not isinstance(name, str):
            raise ConfigError(f"{where}: kind python needs function = 'module:fn' and a name")
        mod, _, attr = ref.rpartition(":")
        if mod.endswith(".py") and not Path(mod).is_absolute():
            ref = f"{(base / mod).resolve()}:{attr}"
        fn = import_object(ref)
        if kw:  # keyword arguments of a feature factory
            try:
                fn = fn(**kw)
            except TypeError as exc:
                raise ConfigError(f"{where}: {ref} rejects its arguments ({exc})") from None
        if isinstance(fn, F.Feature):
            return F.Feature(name, fn.fn)
        return F.Feature(name, fn)
    if kind not in FEATURE_KINDS:
        raise ConfigError(
            f"{where}: unknown kind {kind!r}; known: {', '.join([*FEATURE_KINDS, 'python'])}"
        )
    try:
        return FEATURE_KINDS[kind](**kw)
    except TypeError as exc:
        raise ConfigError(f"{where} (kind {kind}): bad keys ({exc})") from None


def _hypotheses(h: Any, k: int) -> np.ndarray:
    if not isinstance(h, Mapping):
        raise ConfigError("[hypotheses] must be a table with weights = [[...], ...] or grid")
    unknown = set(h) - {"weights", "grid"}
    if unknown:
        raise ConfigError(f"unknown key(s) hypotheses.{', hypotheses.'.join(sorted(unknown))}")
    if ("weights" in h) == ("grid" in h):
        raise ConfigError("[hypotheses] needs exactly one of weights or grid")
    if "weights" in h:
        try:
            w = np.asarray(h["weights"], dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError("hypotheses.weights must be a list of equal-length lists") from None
        if w.ndim != 2 or w.shape[1] != k or w.shape[0] == 0:
            raise ConfigError(
                f"hypotheses.weights must be a non-empty list of {k}-number lists (one weight "
                f"per feature), got shape {w.shape}"
            )
        return w
    levels = h["grid"]
    if not isinstance(levels, list) or not levels:
        raise ConfigError("hypotheses.grid must be a non-empty list of weight levels")
    rows = [r for r in itertools.product([float(v) for v in levels], repeat=k) if any(r)]
    if not rows:
        raise ConfigError("hypotheses.grid gives no non-zero weight vector")
    return np.asarray(rows, dtype=np.float64)


def task_from_toml(path: str | Path) -> LearningTask:
    """Read a task file: ``[task]`` (robot or bounds, waypoints, ...), ``[[features]]``,
    ``[hypotheses]`` and optionally ``[table]`` (see ``docs/recordings.md``)."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such task file") from None
    except (OSError, UnicodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{p}: not a TOML task file ({exc})") from None
    try:
        return _task_from_doc(doc, p)
    except ChoiceSetError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def _task_from_doc(doc: Mapping[str, Any], p: Path) -> LearningTask:
    unknown = set(doc) - {"task", "features", "hypotheses", "table"}
    if unknown:
        raise ConfigError(f"unknown section(s) {', '.join(sorted(unknown))}")
    t = dict(doc.get("task", {}))
    bad = set(t) - _TASK_KEYS
    if bad:
        raise ConfigError(f"unknown key(s) task.{', task.'.join(sorted(bad))}")
    feats_doc = doc.get("features")
    if not isinstance(feats_doc, list) or not feats_doc:
        raise ConfigError("needs at least one [[features]] table")
    feats = tuple(_feature(i, e, p.parent) for i, e in enumerate(feats_doc))
    hyps = _hypotheses(doc.get("hypotheses"), len(feats))
    robot = t.pop("robot", None)
    table = dict(doc.get("table", {}))
    bad = set(table) - _TABLE_KEYS
    if bad:
        raise ConfigError(f"unknown key(s) table.{', table.'.join(sorted(bad))}")
    origin = t.pop("origin", None)
    if robot is not None:
        if robot not in _ROBOTS:
            raise ConfigError(f"task.robot must be one of {_ROBOTS}, got {robot!r}")
        from ..robots import panda

        lo, hi = panda.joint_limits()
        t.setdefault("lower", lo.tolist())
        t.setdefault("upper", hi.tolist())
        t.setdefault("state_names", list(panda.JOINT_NAMES))
        table.setdefault("states", list(panda.JOINT_NAMES))
        table.setdefault("frame", "panda")
        if origin == "home":
            origin = panda.HOME.tolist()
    if "lower" not in t or "upper" not in t:
        raise ConfigError("task needs robot = 'panda' or lower = [...] and upper = [...]")
    if isinstance(origin, str) and origin != "middle":
        raise ConfigError("task.origin must be a list, 'middle' or (for a robot) 'home'")
    tid = t.pop("id", p.stem)
    model = TrajectoryModel(
        waypoints=t.pop("waypoints", 21),
        feature_set=feats,
        hypotheses=hyps,
        lower=t.pop("lower"),
        upper=t.pop("upper"),
        origin=None if origin in (None, "middle") else origin,
        state_names=tuple(t.pop("state_names", ())),
        **t,
    )
    if model.state_names:
        table.setdefault("states", list(model.state_names))
    return LearningTask(str(tid), model, table, {"task_file": str(p)})
