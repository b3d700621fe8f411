"""Validation primitives for spec sections (private): one-line ``ConfigError`` messages of the
form ``<source>: <key path>: <problem>``, the documented upper bounds, and task-id checks.

The spec reader (``_spec``) and every kind of work (``kinds/``) validate their keys with these,
so that every spec error reads the same way whichever section it is in.
"""

from __future__ import annotations

import datetime
import importlib
import importlib.util
import json
import math
import numbers
from typing import Any

from .._errors import ConfigError
from .._validation import MAX_RATIONALITY as _MAX_RATIONALITY

#: Largest rationality (beta) a spec may use: the library's bound on rationality.
MAX_RATIONALITY = _MAX_RATIONALITY

#: Most values of one rationality grid.
MAX_GRID = 10_000

#: Upper bounds checked when a spec is read, so that a typo cannot exhaust memory or time
#: (documented in docs/experiments.md). Keys are the spec keys they bound.
LIMITS: dict[str, int] = {
    "experiment.repetitions": 100_000,
    "n_demos": 10_000,
    "cells": 1_000_000,  # tasks x generator settings x repetitions
    "theory.num_worlds": 1_000_000,
    "tasks.params.draws_per_hypothesis": 10_000,
    "tasks.params.horizon": 10_000,
    "tasks.params": 1_000_000,  # any other integer task parameter
    "generators.noisy.samples": 10_000,
    "generators": 1_000_000,  # any other integer generator setting
    "learner_config.birl_size": 100_000,
    "learner_config.birl_fallback_size": 100_000,
    "learner_config.noise_size": 100_000,
    "learner_config": 1_000_000,  # any other integer learner setting
}


def err(src: str, key: str, msg: str) -> ConfigError:
    """``ConfigError("<src>: <key>: <msg>")``."""
    return ConfigError(f"{src}: {key}: {msg}")


def check_keys(
    src: str,
    where: str,
    data: dict[str, Any],
    known: set[str],
    top_keys: frozenset[str] = frozenset(),
) -> None:
    """Refuse the first key of ``data`` not in ``known``, naming its path (``where.key``);
    ``top_keys`` (the spec's top-level keys) add the TOML hint for a key put after a table."""
    unknown = sorted(set(data) - known)
    if unknown:
        prefix = f"{where}." if where else ""
        hint = ""
        if where and set(unknown) & set(top_keys):
            hint = " (top-level keys must come before the first [table] in TOML)"
        raise err(
            src,
            f"{prefix}{unknown[0]}",
            f"unknown key{hint}; known keys: {', '.join(sorted(known))}",
        )


def integer(src: str, key: str, value: Any, minimum: int, maximum: int | None = None) -> int:
    """An integer in ``[minimum, maximum]`` (booleans refused)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise err(src, key, f"must be an integer >= {minimum}, got {value!r}")
    if int(value) < minimum:
        raise err(src, key, f"must be >= {minimum}, got {value}")
    if maximum is not None and int(value) > maximum:
        raise err(src, key, f"must be <= {maximum} (documented upper bound), got {value}")
    return int(value)


def string(src: str, key: str, value: Any) -> str:
    """A non-empty string."""
    if not isinstance(value, str) or not value:
        raise err(src, key, f"must be a non-empty string, got {value!r}")
    return value


def path_string(src: str, key: str, value: Any) -> str:
    """A non-empty string without NUL bytes (a path)."""
    value = string(src, key, value)
    if "\x00" in value:
        raise err(src, key, "a path cannot contain NUL bytes")
    return value


def boolean(src: str, key: str, value: Any) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, bool):
        raise err(src, key, f"must be true or false, got {value!r}")
    return value


def table(src: str, key: str, value: Any) -> dict[str, Any]:
    """A TOML table."""
    if not isinstance(value, dict):
        raise err(src, key, f"must be a table, got {type(value).__name__}")
    return value


def beta(src: str, key: str, value: Any) -> float:
    """A rationality: a finite number in ``[0, MAX_RATIONALITY]``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise err(src, key, f"must be a number >= 0, got {value!r}")
    try:
        v = float(value)
    except OverflowError:
        v = math.inf
    if not math.isfinite(v) or v < 0:
        raise err(src, key, f"must be a finite number >= 0, got {value!r}")
    if v > MAX_RATIONALITY:
        raise err(src, key, f"must be <= {MAX_RATIONALITY:g}, got {value!r}")
    return v


def check_finite(src: str, key: str, value: Any) -> None:
    """Every number in a spec is finite (NaN and infinity are TOML values, never parameters),
    and no value is a TOML date or time (results and cell keys are JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise err(src, key, f"must be a finite number, got {value!r}")
    if isinstance(value, datetime.date | datetime.time):
        raise err(src, key, f"a TOML date or time is not a parameter value, got {value}")
    if isinstance(value, dict):
        for k, v in value.items():
            check_finite(src, f"{key}.{k}" if key else str(k), v)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            check_finite(src, f"{key}[{i}]", v)


def check_int_bounds(src: str, key: str, value: Any, limit_key: str) -> None:
    """Integers nested in a pass-through table stay below their documented upper bound."""
    if isinstance(value, dict):
        for k, v in value.items():
            check_int_bounds(src, f"{key}.{k}", v, f"{limit_key}.{k}")
        return
    if isinstance(value, list):
        for i, v in enumerate(value):
            check_int_bounds(src, f"{key}[{i}]", v, limit_key)
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        return
    table_key = limit_key.split(".")[0] if not limit_key.startswith("tasks.") else "tasks.params"
    limit = LIMITS.get(limit_key, LIMITS.get(table_key))
    if limit is not None and abs(int(value)) > limit:
        raise err(src, key, f"must be <= {limit} (documented upper bound), got {value}")


def check_with(src: str, key: str, value: dict, module: str, cls: str) -> None:
    """Validate a pass-through table with the owner's strict ``from_dict`` when available."""
    try:
        factory = getattr(importlib.import_module(module), cls).from_dict
    except (ImportError, AttributeError):
        return
    try:
        factory(dict(value))
    except (ValueError, TypeError, OverflowError) as exc:
        raise err(src, key, str(exc)) from None


def canon(value: Any) -> str:
    """Canonical JSON of a spec value (for duplicate checks)."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def rationality_grid(value: Any, src: str = "<spec>", key: str = "rationalities") -> tuple:
    """A list of betas, or ``{start, stop, step}`` (stop inclusive), as a sorted float tuple."""
    if isinstance(value, dict):
        check_keys(src, key, value, {"start", "stop", "step"})
        for k in ("start", "stop", "step"):
            if k not in value:
                raise err(src, f"{key}.{k}", "missing (need start, stop and step)")
        start = beta(src, f"{key}.start", value["start"])
        stop = beta(src, f"{key}.stop", value["stop"])
        step = beta(src, f"{key}.step", value["step"])
        if step <= 0:
            raise err(src, f"{key}.step", f"must be > 0, got {value['step']!r}")
        if stop < start:
            raise err(src, f"{key}.stop", f"must be >= start ({start}), got {stop}")
        steps = (stop - start) / step  # inf for a subnormal step: compared before any int()
        if not math.isfinite(steps) or steps + 1 > MAX_GRID:
            raise err(
                src,
                key,
                f"grid from {start:g} to {stop:g} by {step:g} has more than {MAX_GRID} values",
            )
        n = math.floor(steps + 1e-9) + 1
        betas = [round(start + i * step, 12) for i in range(n)]
        if len(set(betas)) != len(betas):
            raise err(src, f"{key}.step", f"{step:g} is below the grid's resolution of 1e-12")
    elif isinstance(value, list):
        betas = [beta(src, f"{key}[{i}]", v) for i, v in enumerate(value)]
        if len(set(betas)) != len(betas):
            raise err(src, key, "contains duplicate values")
    else:
        raise err(src, key, f"must be a list of numbers or {{start, stop, step}}, got {value!r}")
    if not betas:
        raise err(src, key, "the grid is empty")
    return tuple(sorted(float(b) for b in betas))


# -- task ids --------------------------------------------------------------------------------


def find_task_id(task_id: str) -> str | None:
    """Registered id for ``task_id``; a name without version resolves to its newest version."""
    from ..tasks import registered

    reg = registered()
    if task_id in reg:
        return task_id
    versions = [k for k in reg if k.rsplit("-v", 1)[0] == task_id]
    if versions:
        return max(versions, key=lambda k: int(k.rsplit("-v", 1)[1]))
    return None


def resolve_task_id(task_id: str) -> str:
    """Public form of the task-name resolution; unknown names raise ``UnknownNameError``."""
    from .._errors import UnknownNameError
    from ..tasks import registered

    resolved = find_task_id(task_id)
    if resolved is None:
        known = ", ".join(sorted(registered())) or "none"
        raise UnknownNameError(f"unknown task {task_id!r} (registered: {known})")
    return resolved


def unknown_task(src: str, key: str, task_id: str) -> ConfigError:
    """The error for an unregistered task id at ``key``."""
    from ..tasks import registered

    known = ", ".join(sorted(registered())) or "none"
    return err(src, key, f"unknown task {task_id!r} (registered: {known})")


def task_unavailable(task_id: str) -> str | None:
    """Why a registered task cannot run here (its extra is missing), or ``None``."""
    from ..tasks import spec as task_spec

    s = task_spec(task_id)
    for mod in s.requires:
        try:
            found = importlib.util.find_spec(mod) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            return f"needs {mod!r}: install it with  pip install 'choiceset[{s.extra}]'"
    return None


def check_task_params(src: str, where: str, task_id: str, params: dict[str, Any]) -> None:
    """Make the task once with ``params`` so a bad parameter is reported when the spec is read
    (a task whose extra is missing is checked where it runs)."""
    from .._errors import ChoiceSetError
    from ..tasks import MissingExtraError, make

    if task_unavailable(task_id) is not None:
        return
    try:
        make(task_id, **params)
    except MissingExtraError:
        return
    except TypeError as exc:  # an unknown keyword argument
        raise err(src, f"{where}.params", str(exc)) from None
    except (ChoiceSetError, ValueError, OverflowError, MemoryError) as exc:
        raise err(src, f"{where}.params", str(exc) or type(exc).__name__) from None


def split_available(
    entries: Any, source: str, what: str
) -> tuple[list[str], list[tuple[str, str]]]:
    """Split spec entries (each with ``id`` and ``optional``) into the ids that can run here and
    ``(id, reason)`` of the optional ones that cannot; a non-optional one that cannot raises
    :class:`~choiceset.tasks.MissingExtraError` naming ``what`` ("task", "study task")."""
    from ..tasks import MissingExtraError, registered

    reg = registered()
    ok, skipped = [], []
    for entry in entries:
        if entry.id not in reg:
            skipped.append((entry.id, "not registered in this version of choiceset"))
            continue
        why = task_unavailable(entry.id)
        if why is None:
            ok.append(entry.id)
        elif entry.optional:
            skipped.append((entry.id, why))
        else:
            raise MissingExtraError(f"{source}: {what} {entry.id!r} {why}")
    return ok, skipped


# -- the truth swept over a task's hypotheses (shared by the kinds that sweep it) -------------

#: ``truths = "all"``: every hypothesis of the task.
ALL_TRUTHS = "all"

_N_HYPOTHESES: dict[tuple[str, str], int] = {}


def parse_truths(src: str, where: str, raw: Any, params: dict[str, Any]) -> str | tuple[int, ...]:
    """``"all"`` or a tuple of distinct non-negative hypothesis indices (one-line errors that
    name ``<where>.truths``); a ``truth`` in the entry's params conflicts with it."""
    key = f"{where}.truths"
    if "truth" in params:
        raise err(src, key, f"conflicts with {where}.params.truth; give one of them")
    if raw == ALL_TRUTHS:
        return ALL_TRUTHS
    if not isinstance(raw, list) or not raw:
        raise err(src, key, f'must be "all" or a non-empty list of hypothesis indices, got {raw!r}')
    out = tuple(integer(src, f"{key}[{i}]", v, 0) for i, v in enumerate(raw))
    if len(set(out)) != len(out):
        raise err(src, key, "contains duplicate indices")
    return out


def n_hypotheses(task_id: str, params: dict[str, Any]) -> int:
    """Number of hypotheses of ``make(task_id, **params)`` (cached per process)."""
    key = (task_id, canon(params))
    if key not in _N_HYPOTHESES:
        import numpy as np

        from ..tasks import make

        _N_HYPOTHESES[key] = int(np.shape(make(task_id, **params).model.hypotheses)[0])
    return _N_HYPOTHESES[key]


def check_truths(
    src: str, where: str, task_id: str, params: dict[str, Any], truths: str | tuple[int, ...]
) -> None:
    """Every swept truth is a hypothesis of the task, which accepts ``truth=`` (nothing to
    check while the task cannot be made here, e.g. its extra is missing)."""
    if task_unavailable(task_id) is not None:
        return
    n_h = n_hypotheses(task_id, params)
    indices: tuple[int, ...] = tuple(range(n_h)) if isinstance(truths, str) else truths
    for i, h in enumerate(indices):
        if h >= n_h:
            raise err(src, f"{where}.truths[{i}]", f"{h} is out of range for {n_h} hypotheses")
    check_task_params(src, where, task_id, {**params, "truth": indices[0]})


def names(src: str, key: str, raw: Any, known: Any, what: str) -> tuple[str, ...]:
    """A non-empty list of distinct names, each one of ``known`` (one-line errors naming the
    element's key path, e.g. ``worlds.learners[1]``)."""
    if not isinstance(raw, list) or not raw:
        raise err(src, key, f"must be a non-empty list of {what} names, got {raw!r}")
    out: list[str] = []
    for i, m in enumerate(raw):
        if not isinstance(m, str) or m not in known:
            raise err(src, f"{key}[{i}]", f"unknown {what} {m!r} (known: {', '.join(known)})")
        if m in out:
            raise err(src, f"{key}[{i}]", f"duplicate {what} {m!r}")
        out.append(m)
    return tuple(out)
