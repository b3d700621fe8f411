"""Versioned task registry with lazily imported entry points (Gymnasium-style)."""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._errors import ChoiceSetError, ConfigError, UnknownNameError
from .._safeio import import_quietly
from ._protocol import SimulatedHuman, TaskModel
from ._truth import resolve_truth


class MissingExtraError(ChoiceSetError):
    """An optional simulator is not installed; the message names the extra to install."""


@dataclass(frozen=True)
class Task:
    """A task instance: the robot's model, the hidden teacher, and how contexts are drawn.

    Attributes:
        id: registered id, e.g. ``"lavaworld-v0"``.
        model: what the robot knows (:class:`TaskModel`); all a generator ever sees.
        human: the simulated, limited teacher (:class:`SimulatedHuman`); hidden from learners.
        true_index: index of the human's true reward in ``model.hypotheses``.
        sample_contexts: ``(n, rng) -> (n, c)`` contexts (e.g. lava positions).
        params: the keyword arguments the task was made with (recorded in results).
    """

    id: str
    model: TaskModel
    human: SimulatedHuman
    true_index: int
    sample_contexts: Callable[[int, np.random.Generator], np.ndarray]
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def true_weights(self) -> np.ndarray:
        return np.asarray(self.model.hypotheses[self.true_index])


@dataclass(frozen=True)
class TaskSpec:
    """A registered task: its id, entry point (``"module:callable"``, or the name of the
    factory object it was registered with), extra, required modules and default kwargs."""

    id: str
    entry_point: str
    extra: str | None = None
    requires: tuple[str, ...] = ()
    description: str = ""
    kwargs: dict[str, Any] = field(default_factory=dict)
    factory: Callable[..., Task] | None = field(default=None, compare=False, repr=False)


_ID = re.compile(r"^[a-z][a-z0-9_]*(-[a-z0-9_]+)*-v\d+$")
_REGISTRY: dict[str, TaskSpec] = {}


def register(
    id: str,
    entry_point: str | Callable[..., Task],
    *,
    extra: str | None = None,
    requires: tuple[str, ...] = (),
    description: str = "",
    **kwargs: Any,
) -> None:
    """Register a task factory under a versioned id like ``name-v0``.

    ``entry_point`` is the factory itself (any callable returning a :class:`Task`) or its
    import path ``"module:callable"`` (imported only when the task is made). Registering the
    same id again with the same entry point is a no-op refresh (a plugin imported twice, e.g.
    by every worker process); another entry point under a registered id is an error (call
    :func:`unregister` first).

    ``requires`` lists modules the entry point imports; when one is missing, :func:`make`
    raises :class:`MissingExtraError` naming ``extra``.
    """
    if not isinstance(id, str) or not _ID.match(id):
        raise ChoiceSetError(f"task id {id!r} must look like 'name-v0'")
    factory: Callable[..., Task] | None = None
    if isinstance(entry_point, str):
        module, sep, attr = entry_point.partition(":")
        if not (module and sep and attr):
            raise ChoiceSetError(
                f"task {id!r}: entry point {entry_point!r} must be 'module:callable' or a callable"
            )
        name = entry_point
    elif callable(entry_point):
        factory = entry_point
        name = _callable_name(entry_point)
    else:
        raise ChoiceSetError(
            f"task {id!r}: entry point must be a callable or 'module:callable', "
            f"got {type(entry_point).__name__}"
        )
    new = TaskSpec(id, name, extra, tuple(requires), description, dict(kwargs), factory)
    old = _REGISTRY.get(id)
    if old is not None and not _same_entry(old, new):
        raise ChoiceSetError(
            f"task {id!r} is already registered with entry point {old.entry_point!r}, not "
            f"{new.entry_point!r} (unregister it first, or choose another id)"
        )
    _REGISTRY[id] = new


def _callable_name(f: Callable[..., Any]) -> str:
    module = getattr(f, "__module__", None) or "?"
    qual = getattr(f, "__qualname__", None) or type(f).__qualname__
    return f"{module}:{qual}"


def _origin(s: TaskSpec) -> tuple[str, str] | None:
    """(source file, qualified name) of a factory object: the same function of the same file
    imported twice under two module names (a plugin file and ``__main__``) is the same."""
    code = getattr(s.factory, "__code__", None)
    if code is None:
        return None
    return code.co_filename, getattr(s.factory, "__qualname__", "")


def _same_entry(a: TaskSpec, b: TaskSpec) -> bool:
    if a.entry_point == b.entry_point:
        return True
    return _origin(a) is not None and _origin(a) == _origin(b)


def unregister(id: str) -> None:
    """Remove a registered task (for tests and plugins that register temporary tasks)."""
    spec(id)
    del _REGISTRY[id]


def registered() -> dict[str, TaskSpec]:
    """All registered task specs by id."""
    return dict(_REGISTRY)


def spec(id: str) -> TaskSpec:
    if id not in _REGISTRY:
        known = ", ".join(sorted(_REGISTRY)) or "none"
        raise UnknownNameError(f"unknown task {id!r}; registered tasks: {known}")
    return _REGISTRY[id]


def make(id: str, **kwargs: Any) -> Task:
    """Instantiate a registered task; keyword arguments override the registered defaults.

    ``truth`` (every built-in task; optional for user tasks) picks the person's true reward:
    a row index of ``model.hypotheses`` or one of the model's ``hypothesis_names``. It is
    recorded in ``task.params["truth"]``; ``truth=None`` (or no ``truth``) keeps the task's
    default truth and its ``params`` unchanged. The task is checked to hold the truth asked for.
    """
    s = spec(id)
    for mod in s.requires:
        try:
            import_quietly(mod)  # PyBullet prints a banner from C on import
        except ImportError:
            raise MissingExtraError(
                f"task {id!r} needs {mod!r}: install it with  pip install 'choiceset[{s.extra}]'"
            ) from None
    factory = s.factory
    if factory is None:
        module, _, attr = s.entry_point.partition(":")
        try:
            factory = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ChoiceSetError(
                f"task {id!r}: cannot import its entry point {s.entry_point!r} ({exc})"
            ) from None
    params = {**s.kwargs, **kwargs}
    truth = params.get("truth")
    if truth is None:
        params.pop("truth", None)
    elif isinstance(truth, np.integer):
        params["truth"] = truth = int(truth)  # recorded in task.params: plain JSON
    try:
        task = factory(**params)
    except TypeError as exc:
        if truth is not None and "truth" in str(exc):
            raise ConfigError(
                f"task {id!r} does not take truth= (its factory {s.entry_point!r} has no "
                "'truth' keyword; see docs/tasks.md, 'The truth as a parameter')"
            ) from None
        raise
    if not isinstance(task, Task):  # pragma: no cover - programming error in a factory
        raise ChoiceSetError(f"entry point of {id!r} did not return a Task")
    if truth is not None:
        want = resolve_truth(task.model, truth)
        if int(task.true_index) != want:
            raise ChoiceSetError(
                f"task {id!r} was made with truth={truth!r} (hypothesis {want}) but its "
                f"true_index is {task.true_index}: its factory ignores truth="
            )
    return task
