"""Factories of the registered arm tasks (private): ``arm-{constraint,precision,coupling}-v0``
and their ``-intended-v0`` variants with the paper's demonstrator."""

from __future__ import annotations

from typing import Any

from .._registry import Task
from ._model import make_arm


def _make(task: str, intended: bool, params: dict[str, Any]) -> Task:
    if "task" in params and params["task"] != task:
        from ..._errors import ConfigError

        raise ConfigError(f"arm-{task} tasks have task={task!r}, got {params['task']!r}")
    base: dict[str, Any] = {"task": task}
    if intended:
        base["demonstrator"] = "intended"
    suffix = "-intended-v0" if intended else "-v0"
    return make_arm(f"arm-{task}{suffix}", **{**base, **params})


def make_constraint(**params: Any) -> Task:
    """Constraint: trash into a bin behind a post; the joystick moves position only."""
    return _make("constraint", False, params)


def make_constraint_intended(**params: Any) -> Task:
    """Constraint with the paper's demonstrator (aims at the true reward whatever beta)."""
    return _make("constraint", True, params)


def make_precision(**params: Any) -> Task:
    """Precision: stack a marker while noise is injected into the robot's motion."""
    return _make("precision", False, params)


def make_precision_intended(**params: Any) -> Task:
    """Precision with the paper's demonstrator."""
    return _make("precision", True, params)


def make_coupling(**params: Any) -> Task:
    """Coupling: carry a cup upright; moving across the table also tilts it."""
    return _make("coupling", False, params)


def make_coupling_intended(**params: Any) -> Task:
    """Coupling with the paper's demonstrator."""
    return _make("coupling", True, params)
