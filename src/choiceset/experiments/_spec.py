"""Experiment specs: TOML files, strict validation, shipped paper specs, TOML output (private).

A spec describes a sweep ``tasks x generator settings x repetitions`` with the rationality grid
and the learners inside each cell. Every validation error is a :class:`ConfigError` whose
message is one line of the form ``<source>: <key>: <problem>``.
"""

from __future__ import annotations

import datetime
import importlib.resources
import importlib.util
import math
import numbers
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._errors import ConfigError
from .._validation import MAX_RATIONALITY as _MAX_RATIONALITY

#: Display names of the built-in learners. Specs accept any name in
#: :data:`choiceset.learners.LEARNERS` (learners added with ``register_learner``, e.g. by a
#: plugin module, included); those display under their own name (``METHODS.get(m, m)``).
METHODS: dict[str, str] = {
    "ours": "Ours",
    "noise": "Noise",
    "birl": "BIRL",
    "birl-optima": "BIRL (optima)",
    "ideal": "Ideal",
    "ours-robust": "Ours-robust",
}

SHIPPED_SPECS = ("paper-quick", "paper-full", "generator-ablation")
_MAX_GRID = 10_000

#: Largest rationality (beta) a spec may use: the library's bound on rationality.
MAX_RATIONALITY = _MAX_RATIONALITY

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
#: Largest spec file read (bytes).
MAX_SPEC_BYTES = 1_000_000

_TOP_KEYS = {
    "experiment",
    "tasks",
    "learners",
    "rationalities",
    "n_demos",
    "generators",
    "learner_config",
    "theory",
    "studies",
    "sampler_options",
}
_EXPERIMENT_KEYS = {"name", "seed", "repetitions", "output", "kind", "plugins"}
_TASK_KEYS = {"id", "params", "optional", "repetitions"}
_THEORY_KEYS = {"enabled", "num_worlds", "seed"}


@dataclass(frozen=True)
class TaskEntry:
    """One ``[[tasks]]`` entry: a registered task id, its keyword parameters, whether a
    missing task/extra skips the entry (``optional``) instead of being an error, and its own
    number of ``repetitions`` (``None``: the experiment's), for tasks whose cells cost much
    more than the others'."""

    id: str
    params: dict[str, Any] = field(default_factory=dict)
    optional: bool = False
    repetitions: int | None = None


@dataclass(frozen=True)
class TheoryConfig:
    """``[theory]``: whether ``reproduce`` runs ``run_theory_checks(num_worlds, seed)``."""

    enabled: bool = True
    num_worlds: int = 200
    seed: int = 0


@dataclass(frozen=True)
class ExperimentSpec:
    """A validated experiment spec (see ``docs/experiments.md`` for the file format).

    Attributes:
        name: experiment name (recorded in the manifest).
        seed: experiment seed; every cell gets ``seed`` and its ``repetition`` index.
        repetitions: repetitions per (task, generator setting); >= 1.
        output: results folder (relative paths are relative to the working directory).
        kind: registered cell kind that computes one cell (default ``"repetition"``).
        plugins: modules or ``.py`` files imported before running (they may register tasks
            and cell kinds); files are resolved relative to the spec file.
        tasks: the task entries, in order.
        learners: learner names registered in :data:`choiceset.learners.LEARNERS`.
        rationalities: the beta grid, ascending, each >= 0, shape (R,).
        n_demos: demonstrations per repetition.
        generators: one or more generator settings (dicts for ``GeneratorConfig.from_dict``).
        learner_config: dict for ``LearnerConfig.from_dict``.
        theory: the theory-check settings used by ``reproduce``.
        source: where the spec came from (used in error messages).
        studies: ``[[studies]]`` entries (:class:`StudyEntry`): simulated user studies with
            continuous rewards, one ``"study"`` cell per participant.
        sampler_options: ``[sampler_options.<sampler>]``: the samplers' budgets, shared by
            every study.
    """

    name: str
    seed: int
    repetitions: int
    output: str
    kind: str
    plugins: tuple[str, ...]
    tasks: tuple[TaskEntry, ...]
    learners: tuple[str, ...]
    rationalities: tuple[float, ...]
    n_demos: int
    generators: tuple[dict[str, Any], ...]
    learner_config: dict[str, Any]
    theory: TheoryConfig
    source: str = "<spec>"
    studies: tuple[Any, ...] = ()
    sampler_options: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.tasks and not self.studies:
            raise ConfigError(f"{self.source}: tasks: at least one task or study is required")
        if not self.learners:
            raise ConfigError(f"{self.source}: learners: at least one learner is required")
        if not self.rationalities:
            raise ConfigError(f"{self.source}: rationalities: the grid is empty")
        if not self.generators:
            raise ConfigError(f"{self.source}: generators: at least one setting is required")

    def to_dict(self) -> dict[str, Any]:
        """The resolved config (all defaults filled in), TOML/JSON-serialisable."""
        return {
            "experiment": {
                "name": self.name,
                "seed": self.seed,
                "repetitions": self.repetitions,
                "output": self.output,
                "kind": self.kind,
                "plugins": list(self.plugins),
            },
            "learners": list(self.learners),
            "rationalities": list(self.rationalities),
            "n_demos": self.n_demos,
            "tasks": [
                {
                    "id": t.id,
                    "params": dict(t.params),
                    "optional": t.optional,
                    **({"repetitions": t.repetitions} if t.repetitions is not None else {}),
                }
                for t in self.tasks
            ],
            "generators": [dict(g) for g in self.generators],
            "learner_config": dict(self.learner_config),
            "theory": {
                "enabled": self.theory.enabled,
                "num_worlds": self.theory.num_worlds,
                "seed": self.theory.seed,
            },
            # only when present, so the fingerprints of specs without studies do not change
            **({"studies": [s.to_dict() for s in self.studies]} if self.studies else {}),
            **(
                {"sampler_options": {k: dict(v) for k, v in self.sampler_options.items()}}
                if self.sampler_options
                else {}
            ),
        }

    def to_toml(self) -> str:
        """The resolved config as TOML text that :func:`load_spec` reads back unchanged."""
        return dumps_toml(self.to_dict())

    def replace(self, **changes: Any) -> ExperimentSpec:
        """A copy with fields replaced (re-validated)."""
        import dataclasses

        return dataclasses.replace(self, **changes)


# --------------------------------------------------------------------------------------------
# loading


def load_spec(spec: str | Path | dict[str, Any], *, source: str | None = None) -> ExperimentSpec:
    """Load and validate a spec: a shipped name (``"paper-quick"``), a TOML path, or a dict.

    Raises:
        ConfigError: naming the file and the key, e.g.
            ``spec.toml: tasks[0].id: unknown task 'lavaworl-v0' (registered: lavaworld-v0)``.
    """
    base_dir = Path.cwd()
    if isinstance(spec, dict):
        data, src = spec, source or "<spec>"
    else:
        text, src, base = _read_spec_text(spec)
        base_dir = base or base_dir
        data = _parse_toml(text, src)
        src = source or src
    return _validate(data, src, base_dir)


def loads_spec(
    text: str | bytes, *, source: str = "<stdin>", base_dir: str | Path | None = None
) -> ExperimentSpec:
    """Load and validate a spec from TOML text (``choiceset run -`` reads it from stdin);
    relative plugin files are resolved against ``base_dir`` (default: the working directory).

    Raises:
        ConfigError: not UTF-8 text, not TOML, or an invalid spec (naming the key).
    """
    if isinstance(text, bytes):
        text = _decode(text, source)
    return _validate(_parse_toml(text, source), source, Path(base_dir or Path.cwd()))


def _parse_toml(text: str, src: str) -> dict[str, Any]:
    if "\x00" in text:
        raise ConfigError(f"{src}: not a TOML text file (it contains NUL bytes)")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{src}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ConfigError(f"{src}: not valid TOML (nested too deeply)") from None


def _decode(data: bytes, src: str) -> str:
    if len(data) > MAX_SPEC_BYTES:
        raise ConfigError(f"{src}: {len(data)} bytes, a spec is at most {MAX_SPEC_BYTES} bytes")
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ConfigError(f"{src}: UTF-16 text; save the spec as UTF-8 (TOML files are UTF-8)")
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]  # a UTF-8 byte-order mark
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{src}: not UTF-8 text (byte {exc.start} is {data[exc.start : exc.start + 1]!r});"
            " a spec is a UTF-8 TOML file"
        ) from None


def shipped_spec_text(name: str) -> str:
    """The TOML text of a spec shipped in the package (``paper-quick`` or ``paper-full``)."""
    if name not in SHIPPED_SPECS:
        raise ConfigError(f"unknown shipped spec {name!r} (shipped: {', '.join(SHIPPED_SPECS)})")
    res = importlib.resources.files("choiceset.experiments").joinpath(f"specs/{name}.toml")
    return res.read_text(encoding="utf-8")


def _read_spec_text(spec: str | Path) -> tuple[str, str, Path | None]:
    s = str(spec)
    if s in SHIPPED_SPECS:
        return shipped_spec_text(s), s, None
    if "\x00" in s:
        raise ConfigError(f"spec {s!r}: a path cannot contain NUL bytes")
    path = Path(s)
    if path.is_dir():
        raise ConfigError(f"spec {s!r}: is a folder, not a spec file (give a .toml file)")
    if not path.is_file():
        if path.exists():
            raise ConfigError(f"spec {s!r}: not a regular file")
        raise ConfigError(
            f"spec {s!r}: no such file and not a shipped spec (shipped: {', '.join(SHIPPED_SPECS)})"
        )
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_SPEC_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"spec {s!r}: cannot read it ({exc.strerror or exc})") from None
    return _decode(data, s), s, path.resolve().parent


def _err(src: str, key: str, msg: str) -> ConfigError:
    return ConfigError(f"{src}: {key}: {msg}")


def _check_keys(src: str, where: str, data: dict[str, Any], known: set[str]) -> None:
    unknown = sorted(set(data) - known)
    if unknown:
        prefix = f"{where}." if where else ""
        hint = ""
        if where.startswith("tasks[") and set(unknown) & _TOP_KEYS:
            hint = " (top-level keys must come before the first [table] in TOML)"
        raise _err(
            src,
            f"{prefix}{unknown[0]}",
            f"unknown key{hint}; known keys: {', '.join(sorted(known))}",
        )


def _int(src: str, key: str, value: Any, minimum: int, maximum: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise _err(src, key, f"must be an integer >= {minimum}, got {value!r}")
    if int(value) < minimum:
        raise _err(src, key, f"must be >= {minimum}, got {value}")
    if maximum is not None and int(value) > maximum:
        raise _err(src, key, f"must be <= {maximum} (documented upper bound), got {value}")
    return int(value)


def _path_str(src: str, key: str, value: Any) -> str:
    value = _str(src, key, value)
    if "\x00" in value:
        raise _err(src, key, "a path cannot contain NUL bytes")
    return value


def _check_finite(src: str, key: str, value: Any) -> None:
    """Every number in a spec is finite (NaN and infinity are TOML values, never parameters),
    and no value is a TOML date or time (results and cell keys are JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise _err(src, key, f"must be a finite number, got {value!r}")
    if isinstance(value, datetime.date | datetime.time):
        raise _err(src, key, f"a TOML date or time is not a parameter value, got {value}")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite(src, f"{key}.{k}" if key else str(k), v)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_finite(src, f"{key}[{i}]", v)


def _check_int_bounds(src: str, key: str, value: Any, limit_key: str) -> None:
    """Integers nested in a pass-through table stay below their documented upper bound."""
    if isinstance(value, dict):
        for k, v in value.items():
            _check_int_bounds(src, f"{key}.{k}", v, f"{limit_key}.{k}")
        return
    if isinstance(value, list):
        for i, v in enumerate(value):
            _check_int_bounds(src, f"{key}[{i}]", v, limit_key)
        return
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        return
    table = limit_key.split(".")[0] if not limit_key.startswith("tasks.") else "tasks.params"
    limit = LIMITS.get(limit_key, LIMITS.get(table))
    if limit is not None and abs(int(value)) > limit:
        raise _err(src, key, f"must be <= {limit} (documented upper bound), got {value}")


def _str(src: str, key: str, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise _err(src, key, f"must be a non-empty string, got {value!r}")
    return value


def _bool(src: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise _err(src, key, f"must be true or false, got {value!r}")
    return value


def _table(src: str, key: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _err(src, key, f"must be a table, got {type(value).__name__}")
    return value


def _beta(src: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise _err(src, key, f"must be a number >= 0, got {value!r}")
    try:
        v = float(value)
    except OverflowError:
        v = math.inf
    if not math.isfinite(v) or v < 0:
        raise _err(src, key, f"must be a finite number >= 0, got {value!r}")
    if v > MAX_RATIONALITY:
        raise _err(src, key, f"must be <= {MAX_RATIONALITY:g}, got {value!r}")
    return v


def rationality_grid(value: Any, src: str = "<spec>", key: str = "rationalities") -> tuple:
    """A list of betas, or ``{start, stop, step}`` (stop inclusive), as a sorted float tuple."""
    if isinstance(value, dict):
        _check_keys(src, key, value, {"start", "stop", "step"})
        for k in ("start", "stop", "step"):
            if k not in value:
                raise _err(src, f"{key}.{k}", "missing (need start, stop and step)")
        start = _beta(src, f"{key}.start", value["start"])
        stop = _beta(src, f"{key}.stop", value["stop"])
        step = _beta(src, f"{key}.step", value["step"])
        if step <= 0:
            raise _err(src, f"{key}.step", f"must be > 0, got {value['step']!r}")
        if stop < start:
            raise _err(src, f"{key}.stop", f"must be >= start ({start}), got {stop}")
        n = math.floor((stop - start) / step + 1e-9) + 1
        if n > _MAX_GRID:
            raise _err(src, key, f"grid has {n} values, more than {_MAX_GRID}")
        betas = [round(start + i * step, 12) for i in range(n)]
    elif isinstance(value, list):
        betas = [_beta(src, f"{key}[{i}]", v) for i, v in enumerate(value)]
        if len(set(betas)) != len(betas):
            raise _err(src, key, "contains duplicate values")
    else:
        raise _err(src, key, f"must be a list of numbers or {{start, stop, step}}, got {value!r}")
    if not betas:
        raise _err(src, key, "the grid is empty")
    return tuple(sorted(float(b) for b in betas))


def _resolve_task_id(task_id: str) -> str | None:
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

    resolved = _resolve_task_id(task_id)
    if resolved is None:
        known = ", ".join(sorted(registered())) or "none"
        raise UnknownNameError(f"unknown task {task_id!r} (registered: {known})")
    return resolved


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


def _validate(data: dict[str, Any], src: str, base_dir: Path) -> ExperimentSpec:
    from ._cells import cell_kinds, import_plugins

    if not isinstance(data, dict):
        raise ConfigError(f"{src}: a spec is a TOML table, got {type(data).__name__}")
    _check_keys(src, "", data, _TOP_KEYS)
    _check_finite(src, "", data)
    exp = _table(src, "experiment", data.get("experiment", {}))
    _check_keys(src, "experiment", exp, _EXPERIMENT_KEYS)
    default_name = "experiment" if src.startswith("<") else Path(src).stem or "experiment"
    name = _str(src, "experiment.name", exp.get("name", default_name))
    seed = _int(src, "experiment.seed", exp.get("seed", 0), 0, 2**63 - 1)
    reps = _int(
        src,
        "experiment.repetitions",
        exp.get("repetitions", 10),
        1,
        LIMITS["experiment.repetitions"],
    )
    output = _path_str(src, "experiment.output", exp.get("output", f"results/{name}"))
    kind = _str(src, "experiment.kind", exp.get("kind", "repetition"))
    plugins_raw = exp.get("plugins", [])
    if not isinstance(plugins_raw, list):
        raise _err(src, "experiment.plugins", f"must be a list of strings, got {plugins_raw!r}")
    plugins = []
    for i, p in enumerate(plugins_raw):
        p = _path_str(src, f"experiment.plugins[{i}]", p)
        if p.endswith(".py"):
            path = Path(p) if Path(p).is_absolute() else base_dir / p
            if not path.is_file():
                raise _err(src, f"experiment.plugins[{i}]", f"no such file {str(path)!r}")
            p = str(path.resolve())
        plugins.append(p)
    try:
        import_plugins(plugins)
    except ConfigError as exc:
        raise _err(src, "experiment.plugins", str(exc)) from None
    if kind not in cell_kinds():
        raise _err(
            src,
            "experiment.kind",
            f"unknown cell kind {kind!r} (registered: {', '.join(sorted(cell_kinds()))})",
        )

    from ._study import parse_sampler_options, parse_studies

    studies = parse_studies(data.get("studies"), src)
    sampler_options = parse_sampler_options(data.get("sampler_options"), src)
    tasks_raw = data.get("tasks")
    if tasks_raw is None and studies:
        tasks_raw = []
    elif tasks_raw is None:
        raise _err(src, "tasks", "missing: add at least one [[tasks]] entry with an id")
    elif not isinstance(tasks_raw, list) or (not tasks_raw and not studies):
        raise _err(src, "tasks", "must be a non-empty array of tables ([[tasks]])")
    from ..tasks import registered

    tasks = []
    for i, t in enumerate(tasks_raw):
        where = f"tasks[{i}]"
        t = _table(src, where, t)
        _check_keys(src, where, t, _TASK_KEYS)
        if "id" not in t:
            raise _err(src, f"{where}.id", "missing")
        tid = _str(src, f"{where}.id", t["id"])
        params = _table(src, f"{where}.params", t.get("params", {}))
        _check_int_bounds(src, f"{where}.params", params, "tasks.params")
        optional = _bool(src, f"{where}.optional", t.get("optional", False))
        task_reps = (
            None
            if "repetitions" not in t
            else _int(
                src, f"{where}.repetitions", t["repetitions"], 1, LIMITS["experiment.repetitions"]
            )
        )
        resolved = _resolve_task_id(tid)
        if resolved is None and not optional:
            known = ", ".join(sorted(registered())) or "none"
            raise _err(src, f"{where}.id", f"unknown task {tid!r} (registered: {known})")
        if resolved is not None and kind == "repetition":
            _check_task_params(src, where, resolved, params)
        tasks.append(TaskEntry(resolved or tid, dict(params), optional, task_reps))
    ids = [(t.id, _canon(t.params)) for t in tasks]
    if len(set(ids)) != len(ids):
        raise _err(src, "tasks", "the same task id with the same params appears twice")

    learners_raw = data.get("learners", ["ours", "noise", "birl", "ideal"])
    if not isinstance(learners_raw, list) or not learners_raw:
        raise _err(src, "learners", f"must be a non-empty list of names, got {learners_raw!r}")
    from ..learners import LEARNERS  # the registry: built-ins and register_learner(...) ones

    learners = []
    for i, m in enumerate(learners_raw):
        if not isinstance(m, str) or m not in LEARNERS:
            raise _err(
                src, f"learners[{i}]", f"unknown learner {m!r} (known: {', '.join(LEARNERS)})"
            )
        if m in learners:
            raise _err(src, f"learners[{i}]", f"duplicate learner {m!r}")
        learners.append(m)

    rats = rationality_grid(
        data.get("rationalities", {"start": 0.0, "stop": 1.0, "step": 0.1}), src
    )
    n_demos = _int(src, "n_demos", data.get("n_demos", 10), 1, LIMITS["n_demos"])

    gens_raw = data.get("generators", {})
    gens_list = gens_raw if isinstance(gens_raw, list) else [gens_raw]
    gens = []
    for i, g in enumerate(gens_list):
        key = f"generators[{i}]" if isinstance(gens_raw, list) else "generators"
        g = _table(src, key, g)
        _check_int_bounds(src, key, g, "generators")
        _check_with(src, key, g, "choiceset.generators", "GeneratorConfig")
        gens.append(dict(g))
    if not gens:
        raise _err(src, "generators", "an empty array; omit it for the defaults")
    lc = _table(src, "learner_config", data.get("learner_config", {}))
    _check_int_bounds(src, "learner_config", lc, "learner_config")
    _check_with(src, "learner_config", lc, "choiceset.learners", "LearnerConfig")

    th = _table(src, "theory", data.get("theory", {}))
    _check_keys(src, "theory", th, _THEORY_KEYS)
    theory = TheoryConfig(
        enabled=_bool(src, "theory.enabled", th.get("enabled", True)),
        num_worlds=_int(
            src, "theory.num_worlds", th.get("num_worlds", 200), 1, LIMITS["theory.num_worlds"]
        ),
        seed=_int(src, "theory.seed", th.get("seed", 0), 0, 2**63 - 1),
    )
    n_cells = len(gens) * (
        sum(t.repetitions or reps for t in tasks) + sum(st.participants for st in studies)
    )
    if n_cells > LIMITS["cells"]:
        raise _err(
            src,
            "experiment.repetitions",
            f"{len(tasks)} tasks x {len(gens)} generator settings x {reps} repetitions = "
            f"{n_cells} cells, more than the documented upper bound {LIMITS['cells']}",
        )
    return ExperimentSpec(
        name=name,
        seed=seed,
        repetitions=reps,
        output=output,
        kind=kind,
        plugins=tuple(plugins),
        tasks=tuple(tasks),
        learners=tuple(learners),
        rationalities=rats,
        n_demos=n_demos,
        generators=tuple(gens),
        learner_config=dict(lc),
        theory=theory,
        source=src,
        studies=studies,
        sampler_options=sampler_options,
    )


def _check_task_params(src: str, where: str, task_id: str, params: dict[str, Any]) -> None:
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
        raise _err(src, f"{where}.params", str(exc)) from None
    except (ChoiceSetError, ValueError, OverflowError, MemoryError) as exc:
        raise _err(src, f"{where}.params", str(exc) or type(exc).__name__) from None


def _check_with(src: str, key: str, value: dict, module: str, cls: str) -> None:
    """Validate a pass-through table with the owner's strict ``from_dict`` when available."""
    try:
        factory = getattr(importlib.import_module(module), cls).from_dict
    except (ImportError, AttributeError):
        return
    try:
        factory(dict(value))
    except (ValueError, TypeError, OverflowError) as exc:
        raise _err(src, key, str(exc)) from None


def _canon(value: Any) -> str:
    import json

    return json.dumps(value, sort_keys=True, separators=(",", ":"))


# --------------------------------------------------------------------------------------------
# TOML output (the standard library reads TOML but does not write it)


def _toml_value(v: Any) -> str:
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, numbers.Integral):
        return str(int(v))
    if isinstance(v, numbers.Real):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if math.isinf(f):
            return "inf" if f > 0 else "-inf"
        r = repr(f)
        return r if ("." in r or "e" in r) else r + ".0"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        inner = ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items())
        return "{" + (f" {inner} " if inner else "") + "}"
    if v is None:
        raise ConfigError("TOML has no null value; remove the key instead")
    raise ConfigError(f"cannot write {type(v).__name__} as TOML")


def _toml_key(k: str) -> str:
    import json
    import re

    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def dumps_toml(data: dict[str, Any]) -> str:
    """Serialise a dict to TOML: top-level scalars first, then ``[tables]`` and
    ``[[arrays of tables]]``; anything nested deeper is written inline."""
    lines: list[str] = []
    for k, v in data.items():
        if not isinstance(v, dict) and not _is_table_array(v):
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in data.items():
        items = [v] if isinstance(v, dict) else v if _is_table_array(v) else []
        header = f"[{_toml_key(k)}]" if isinstance(v, dict) else f"[[{_toml_key(k)}]]"
        for item in items:
            lines += ["", header]
            lines += [f"{_toml_key(a)} = {_toml_value(b)}" for a, b in item.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)
