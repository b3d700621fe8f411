"""Versioned task registry with lazily imported entry points (Gymnasium-style)."""

from __future__ import annotations

import importlib
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._errors import ChoiceSetError, UnknownNameError
from ._protocol import SimulatedHuman, TaskModel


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
    id: str
    entry_point: str
    extra: str | None = None
    requires: tuple[str, ...] = ()
    description: str = ""
    kwargs: dict[str, Any] = field(default_factory=dict)


_ID = re.compile(r"^[a-z][a-z0-9_]*(-[a-z0-9_]+)*-v\d+$")
_REGISTRY: dict[str, TaskSpec] = {}


def register(
    id: str,
    entry_point: str,
    *,
    extra: str | None = None,
    requires: tuple[str, ...] = (),
    description: str = "",
    **kwargs: Any,
) -> None:
    """Register a task factory ``"module:callable"`` under a versioned id like ``name-v0``.

    ``requires`` lists modules the entry point imports; when one is missing, :func:`make`
    raises :class:`MissingExtraError` naming ``extra``.
    """
    if not _ID.match(id):
        raise ChoiceSetError(f"task id {id!r} must look like 'name-v0'")
    _REGISTRY[id] = TaskSpec(id, entry_point, extra, tuple(requires), description, dict(kwargs))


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
    """Instantiate a registered task; keyword arguments override the registered defaults."""
    s = spec(id)
    for mod in s.requires:
        try:
            importlib.import_module(mod)
        except ImportError:
            raise MissingExtraError(
                f"task {id!r} needs {mod!r}: install it with  pip install 'choiceset[{s.extra}]'"
            ) from None
    module, _, attr = s.entry_point.partition(":")
    factory = getattr(importlib.import_module(module), attr)
    params = {**s.kwargs, **kwargs}
    task = factory(**params)
    if not isinstance(task, Task):  # pragma: no cover - programming error in a factory
        raise ChoiceSetError(f"entry point of {id!r} did not return a Task")
    return task
