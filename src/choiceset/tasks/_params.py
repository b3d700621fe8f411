"""What the built-in tasks' parameter dataclasses share (private)."""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import numpy as np

from .._errors import ConfigError


class TaskParams:
    """Mixin for a task's frozen parameter dataclass: strict ``from_dict`` and a plain
    ``to_dict``. Subclasses set ``_task`` (the name used in error messages)."""

    _task: ClassVar[str] = "task"
    #: the field that holds the person's true hypothesis (the legacy alias of ``truth``).
    _truth_field: ClassVar[str] = "true_index"

    def truth_value(self, index: int) -> Any:
        """The value of ``_truth_field`` that makes hypothesis ``index`` the truth."""
        return int(index)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Any:
        """Build from a mapping (e.g. parsed TOML/JSON); unknown keys raise ConfigError."""
        if not isinstance(data, dict):
            raise ConfigError(f"{cls._task} params must be a mapping, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        for key in data:
            if key not in known:
                raise ConfigError(
                    f"unknown {cls._task} parameter {key!r}; known: {', '.join(sorted(known))}"
                )
        return cls(**data)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON/TOML-friendly dict (tuples become lists)."""
        return {
            k: list(v) if isinstance(v, tuple) else v
            for k, v in dataclasses.asdict(self).items()  # type: ignore[call-overload]
        }


def readonly(a: Any) -> np.ndarray:
    """A read-only float64 copy."""
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


def build_task(
    task_id: str, params_cls: Any, model_cls: Any, human_cls: Any, params: dict[str, Any]
) -> Any:
    """The :class:`~choiceset.tasks.Task` of a built-in task: validated params, the robot's
    model, and the person holding the true hypothesis' weights (``params.true_index``).

    ``params`` may hold ``truth`` (a hypothesis index or name, :func:`apply_truth`); it is then
    recorded in ``Task.params``, which is otherwise ``p.to_dict()`` unchanged."""
    from ._registry import Task
    from ._truth import apply_truth

    p, model, truth = apply_truth(params_cls, model_cls, params)
    true = int(p.true_index)
    human = human_cls(model, readonly(model.hypotheses[true]))
    return Task(
        id=task_id,
        model=model,
        human=human,
        true_index=true,
        sample_contexts=model.sample_contexts,
        params=p.to_dict() if truth is None else {**p.to_dict(), "truth": truth},
    )
