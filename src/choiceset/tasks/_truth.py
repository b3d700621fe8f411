"""The person's true reward as a task parameter: ``tasks.make(id, truth=h)``.

``truth`` is a row of ``model.hypotheses`` given by its index (an ``int``) or, where the model
exposes the optional ``hypothesis_names`` (one distinct string per hypothesis), by its name.
The built-in tasks resolve it in their factories (:func:`apply_truth`); a user task supports it
by accepting a ``truth`` keyword, resolving it with :func:`resolve_truth` and recording it in
``Task.params`` (see docs/tasks.md).
"""

from __future__ import annotations

import dataclasses
import numbers
from typing import Any

import numpy as np

from .._errors import ConfigError


def hypothesis_names(model: Any) -> tuple[str, ...] | None:
    """The model's ``hypothesis_names`` (checked: one distinct string per hypothesis), or
    ``None`` when the model exposes none (the attribute is optional)."""
    names = getattr(model, "hypothesis_names", None)
    if names is None:
        return None
    n_h = int(np.shape(model.hypotheses)[0])
    if isinstance(names, str) or not all(isinstance(s, str) for s in names):
        raise ConfigError(f"hypothesis_names must be a sequence of strings, got {names!r}")
    out = tuple(names)
    if len(out) != n_h or len(set(out)) != n_h:
        raise ConfigError(f"hypothesis_names must be {n_h} distinct strings, got {out!r}")
    return out


def resolve_truth(model: Any, truth: Any) -> int:
    """Index of ``truth`` (a hypothesis index or name) in ``model.hypotheses``.

    Raises:
        ConfigError: ``truth`` is not an in-range integer or one of the model's
            ``hypothesis_names`` (the message lists them).
    """
    n_h = int(np.shape(model.hypotheses)[0])
    names = hypothesis_names(model)
    if isinstance(truth, str):
        if names is None:
            raise ConfigError(
                f"truth={truth!r} is a name, but this task's model exposes no hypothesis_names; "
                f"give the hypothesis index (0..{n_h - 1})"
            )
        if truth not in names:
            known = ", ".join(names)
            raise ConfigError(f"truth={truth!r} is not a hypothesis name; known: {known}")
        return names.index(truth)
    if isinstance(truth, bool) or not isinstance(truth, numbers.Integral):
        raise ConfigError(f"truth must be a hypothesis index (int) or name (str), got {truth!r}")
    if not 0 <= int(truth) < n_h:
        raise ConfigError(f"truth={int(truth)} is out of range for {n_h} hypotheses (0..{n_h - 1})")
    return int(truth)


def recorded_truth(truth: Any) -> int | str:
    """``truth`` as recorded in ``Task.params``: a plain ``int`` or ``str`` (JSON)."""
    return truth if isinstance(truth, str) else int(truth)


def apply_truth(
    params_cls: Any, model_cls: Any, params: dict[str, Any]
) -> tuple[Any, Any, int | str | None]:
    """Validated parameters and the model of a built-in task with ``truth`` applied.

    ``params`` may hold ``truth`` beside the task's own fields. The task's legacy field
    (``params_cls._truth_field``: ``true_index``, ``true_hypothesis`` or ``true_lava_weight``)
    stays an alias: given alone it works as before; given with a ``truth`` naming another
    hypothesis it is a :class:`ConfigError`. Returns ``(params, model, truth or None)``.
    """
    rest = dict(params)
    truth = rest.pop("truth", None)
    p = params_cls.from_dict(rest)
    model = model_cls(p)
    if truth is None:
        return p, model, None
    h = resolve_truth(model, truth)
    field = params_cls._truth_field
    if field in rest and rest[field] is not None and int(p.true_index) != h:
        raise ConfigError(
            f"truth={truth!r} (hypothesis {h}) conflicts with {field}={rest[field]!r} "
            f"(hypothesis {p.true_index}); give one of them"
        )
    q = dataclasses.replace(p, **{field: p.truth_value(h)})
    if q != p:
        model = model_cls(q)
    return q, model, recorded_truth(truth)
