"""The simulation's spec section and cells (private): ``[[tasks]]``, the learners, the beta
grid, the number of demonstrations and ``experiment.kind`` (the cell kind of its cells), one
cell per (task entry, truth, generator setting, repetition), and the built-in cell kind
``"repetition"`` (:func:`choiceset.learners.run_repetition`).

A task entry with ``truths = "all"`` (or a list of hypothesis indices) sweeps the person's true
reward: its cells set ``task_params["truth"]`` to each index in turn, with the entry's
repetitions per truth. An entry without ``truths`` keeps its cells (and their keys) unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ...._errors import ConfigError
from ..._cells import SCHEMA_VERSION, cell_kinds, register_cell_batch, register_cell_kind
from ..._checks import (
    ALL_TRUTHS,
    LIMITS,
    boolean,
    canon,
    check_int_bounds,
    check_keys,
    check_task_params,
    check_truths,
    err,
    find_task_id,
    integer,
    n_hypotheses,
    parse_truths,
    rationality_grid,
    string,
    table,
    unknown_task,
)
from ..._kinds import SpecContext

KEYS = ("tasks", "learners", "rationalities", "n_demos")
_TASK_KEYS = {"id", "params", "optional", "repetitions", "truths"}
DEFAULT_LEARNERS = ["ours", "noise", "birl", "ideal"]
DEFAULT_GRID = {"start": 0.0, "stop": 1.0, "step": 0.1}


@dataclass(frozen=True)
class TaskEntry:
    """One ``[[tasks]]`` entry: a registered task id, its keyword parameters, whether a
    missing task/extra skips the entry (``optional``) instead of being an error, and its own
    number of ``repetitions`` (``None``: the experiment's), for tasks whose cells cost much
    more than the others', and the ``truths`` it sweeps (``"all"``, a tuple of hypothesis
    indices, or ``None``: the task's own truth); repetitions are per truth."""

    id: str
    params: dict[str, Any] = field(default_factory=dict)
    optional: bool = False
    repetitions: int | None = None
    truths: str | tuple[int, ...] | None = None


@dataclass(frozen=True)
class SimulationSection:
    """The simulation's part of a spec.

    Attributes:
        kind: registered cell kind that computes one cell (default ``"repetition"``).
        tasks: the task entries, in order (may be empty when another kind has entries).
        learners: learner names registered in :data:`choiceset.learners.LEARNERS`.
        rationalities: the beta grid, ascending, each >= 0, shape (R,).
        n_demos: demonstrations per repetition.
    """

    kind: str = "repetition"
    tasks: tuple[TaskEntry, ...] = ()
    learners: tuple[str, ...] = tuple(DEFAULT_LEARNERS)
    rationalities: tuple[float, ...] = tuple(round(0.1 * i, 12) for i in range(11))
    n_demos: int = 10

    def __post_init__(self) -> None:
        if not self.learners:
            raise ConfigError("learners: at least one learner is required")
        if not self.rationalities:
            raise ConfigError("rationalities: the grid is empty")


def parse(data: dict[str, Any], ctx: SpecContext) -> SimulationSection:
    """The simulation section of a spec's table (errors name the key path)."""
    src = ctx.source
    kind = string(src, "experiment.kind", ctx.experiment.get("kind", "repetition"))
    if kind not in cell_kinds():
        raise err(
            src,
            "experiment.kind",
            f"unknown cell kind {kind!r} (registered: {', '.join(sorted(cell_kinds()))})",
        )
    raw = data.get("tasks", [])
    if not isinstance(raw, list):
        raise err(src, "tasks", "must be a non-empty array of tables ([[tasks]])")
    tasks = tuple(_task(src, i, t, kind, ctx) for i, t in enumerate(raw))
    ids = [(t.id, canon(t.params)) for t in tasks]
    if len(set(ids)) != len(ids):
        raise err(src, "tasks", "the same task id with the same params appears twice")
    return SimulationSection(
        kind=kind,
        tasks=tasks,
        learners=_learners(src, data.get("learners", DEFAULT_LEARNERS)),
        rationalities=rationality_grid(data.get("rationalities", DEFAULT_GRID), src),
        n_demos=integer(src, "n_demos", data.get("n_demos", 10), 1, LIMITS["n_demos"]),
    )


def _task(src: str, i: int, t: Any, kind: str, ctx: SpecContext) -> TaskEntry:
    where = f"tasks[{i}]"
    t = table(src, where, t)
    check_keys(src, where, t, _TASK_KEYS, ctx.top_keys)
    if "id" not in t:
        raise err(src, f"{where}.id", "missing")
    tid = string(src, f"{where}.id", t["id"])
    params = table(src, f"{where}.params", t.get("params", {}))
    check_int_bounds(src, f"{where}.params", params, "tasks.params")
    optional = boolean(src, f"{where}.optional", t.get("optional", False))
    reps = None
    if "repetitions" in t:
        reps = integer(
            src, f"{where}.repetitions", t["repetitions"], 1, LIMITS["experiment.repetitions"]
        )
    resolved = find_task_id(tid)
    if resolved is None and not optional:
        raise unknown_task(src, f"{where}.id", tid)
    truths = None if "truths" not in t else parse_truths(src, where, t["truths"], params)
    if resolved is not None and kind == "repetition":
        check_task_params(src, where, resolved, params)
        if truths is not None:
            check_truths(src, where, resolved, params, truths)
    return TaskEntry(resolved or tid, dict(params), optional, reps, truths)


def entry_truths(entry: TaskEntry) -> tuple[int | None, ...]:
    """The truths an entry's cells use: ``(None,)`` for the task's own truth."""
    if entry.truths is None:
        return (None,)
    if isinstance(entry.truths, str):  # "all"
        return tuple(range(n_hypotheses(entry.id, entry.params)))
    return tuple(entry.truths)


def _learners(src: str, raw: Any) -> tuple[str, ...]:
    if not isinstance(raw, list) or not raw:
        raise err(src, "learners", f"must be a non-empty list of names, got {raw!r}")
    from ....learners import LEARNERS  # the registry: built-ins and register_learner(...) ones

    out: list[str] = []
    for i, m in enumerate(raw):
        if not isinstance(m, str) or m not in LEARNERS:
            raise err(
                src, f"learners[{i}]", f"unknown learner {m!r} (known: {', '.join(LEARNERS)})"
            )
        if m in out:
            raise err(src, f"learners[{i}]", f"duplicate learner {m!r}")
        out.append(m)
    return tuple(out)


def to_dict(section: SimulationSection) -> dict[str, Any]:
    """The section as spec keys."""
    return {
        "experiment": {"kind": section.kind},
        "learners": list(section.learners),
        "rationalities": list(section.rationalities),
        "n_demos": section.n_demos,
        "tasks": [
            {
                "id": t.id,
                "params": dict(t.params),
                "optional": t.optional,
                **({"repetitions": t.repetitions} if t.repetitions is not None else {}),
                **({"truths": _truths_value(t.truths)} if t.truths is not None else {}),
            }
            for t in section.tasks
        ],
    }


def _truths_value(truths: str | tuple[int, ...]) -> str | list[int]:
    return truths if isinstance(truths, str) else list(truths)


def n_cells(section: SimulationSection, ctx: SpecContext) -> int:
    return ctx.n_generators * sum(
        (t.repetitions or ctx.repetitions) * _n_truths(t) for t in section.tasks
    )


def _n_truths(entry: TaskEntry) -> int:
    if entry.truths is None:
        return 1
    if entry.truths != ALL_TRUTHS:
        return len(entry.truths)
    try:
        return len(entry_truths(entry))
    except Exception:  # a task that cannot be made here (its extra): counted once
        return 1


def expand_cells(spec: Any, tasks: list[str] | None = None) -> list[dict[str, Any]]:
    """All simulation cells of a spec: tasks x generator settings x repetitions, in a fixed
    order.

    Args:
        spec: an :class:`~choiceset.experiments.ExperimentSpec`.
        tasks: only these task ids (default: every task entry of the spec).

    Every cell uses the experiment seed and its repetition index; cells of different
    generator settings (and of different truths of an entry with ``truths``) share seeds
    (common random numbers for paired comparisons).
    """
    section = spec.section("simulation")
    cells = []
    for entry in section.tasks:
        if tasks is not None and entry.id not in tasks:
            continue
        reps = entry.repetitions or spec.repetitions
        for truth, gen, rep in [
            (h, g, r) for h in entry_truths(entry) for g in spec.generators for r in range(reps)
        ]:
            params = dict(entry.params) if truth is None else {**entry.params, "truth": truth}
            cells.append(
                {
                    "schema": SCHEMA_VERSION,
                    "kind": section.kind,
                    "task": entry.id,
                    "task_params": params,
                    "generators": dict(gen),
                    "learner_config": dict(spec.learner_config),
                    "learners": list(section.learners),
                    "rationalities": list(section.rationalities),
                    "n_demos": section.n_demos,
                    "seed": spec.seed,
                    "repetition": rep,
                }
            )
    return cells


def hyperparameters(config: dict[str, Any], skipped: set[str]) -> dict[str, Any]:
    """The tasks' parameters, generator settings and learner config with the defaults
    resolved; only for the default cell kind (other cell kinds define their own configs)."""
    if config.get("experiment", {}).get("kind", "repetition") != "repetition":
        return {}
    from ....generators import GeneratorConfig
    from ....learners import LearnerConfig
    from ....tasks import make

    tasks: list[dict[str, Any]] = []
    for t in config.get("tasks", []):
        if t["id"] in skipped:
            continue
        tasks.append({"id": t["id"], "params": make(t["id"], **t.get("params", {})).params})
    gens = config.get("generators", [{}])
    return {
        "tasks": tasks,
        "generators": [GeneratorConfig.from_dict(dict(g)).to_dict() for g in gens],
        "learner_config": LearnerConfig.from_dict(dict(config.get("learner_config", {}))).to_dict(),
    }


def repetition_cell(cell: dict[str, Any]) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """Built-in cell kind: one repetition of the simulation experiment."""
    from ....learners import run_repetition

    result = run_repetition(
        cell["task"],
        task_params=cell["task_params"] or None,
        learners=tuple(cell["learners"]),
        rationalities=tuple(cell["rationalities"]),
        n_demos=cell["n_demos"],
        repetition=cell["repetition"],
        seed=cell["seed"],
        generators=cell["generators"] or None,
        learner_config=cell["learner_config"] or None,
    )
    return list(result.rows), dict(result.timings)


def _shared_across_truths() -> Any:
    from ....learners._repetition import shared_across_truths

    return shared_across_truths()


register_cell_kind("repetition", repetition_cell)
register_cell_batch("repetition", _shared_across_truths)
