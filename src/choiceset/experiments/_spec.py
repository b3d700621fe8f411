"""Experiment specs (private): reading TOML files, the engine's own keys, dispatching every
other key to the kind of work that owns it, the shipped paper specs, and TOML output.

A spec is ``[experiment]`` (name, seed, repetitions, output, plugins, and keys the kinds own),
the settings every kind shares (``[generators]``, ``[learner_config]``) and one section per
registered kind of work (``_kinds``), e.g. ``[[tasks]]`` and the beta grid for the simulation,
``[[studies]]`` for the simulated user study, ``[theory]`` for the theory checks. Unknown keys
are refused; every validation error is a :class:`ConfigError` whose message is one line of the
form ``<source>: <key>: <problem>``.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import numbers
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._errors import ConfigError
from ._checks import (
    LIMITS,
    MAX_RATIONALITY,
    check_finite,
    check_int_bounds,
    check_keys,
    check_with,
    err,
    integer,
    path_string,
    rationality_grid,
    resolve_task_id,
    string,
    table,
    task_unavailable,
)
from ._kinds import CORE_EXPERIMENT_KEYS, CORE_KEYS, Kind, SpecContext, kinds

__all__ = [
    "LIMITS",
    "MAX_RATIONALITY",
    "MAX_SPEC_BYTES",
    "METHODS",
    "SHIPPED_SPECS",
    "ExperimentSpec",
    "dumps_toml",
    "load_spec",
    "loads_spec",
    "rationality_grid",
    "resolve_task_id",
    "shipped_spec_text",
    "task_unavailable",
]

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

#: Largest spec file read (bytes).
MAX_SPEC_BYTES = 1_000_000


@dataclass(frozen=True)
class ExperimentSpec:
    """A validated experiment spec (see ``docs/experiments.md`` for the file format).

    Attributes:
        name: experiment name (recorded in the manifest).
        seed: experiment seed; every cell gets ``seed`` and its ``repetition`` index.
        repetitions: repetitions per (task, generator setting); >= 1.
        output: results folder (relative paths are relative to the working directory).
        plugins: modules or ``.py`` files imported before running (they may register tasks,
            learners, cell kinds and kinds of work); files are resolved relative to the spec.
        generators: one or more generator settings (dicts for ``GeneratorConfig.from_dict``),
            shared by every kind of work.
        learner_config: dict for ``LearnerConfig.from_dict``, shared by every kind of work.
        source: where the spec came from (used in error messages).
        sections: ``{kind name: section}`` for every registered kind of work, in
            registration order.

    The fields of the sections read as attributes of the spec: ``spec.tasks``,
    ``spec.learners``, ``spec.rationalities``, ``spec.n_demos`` and ``spec.kind`` (the
    simulation's), ``spec.studies`` and ``spec.sampler_options`` (the study's),
    ``spec.theory`` (the theory checks'), and those of a plugin's kind.
    """

    name: str
    seed: int
    repetitions: int
    output: str
    plugins: tuple[str, ...]
    generators: tuple[dict[str, Any], ...]
    learner_config: dict[str, Any]
    source: str = "<spec>"
    sections: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.generators:
            raise ConfigError(f"{self.source}: generators: at least one setting is required")

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name == "sections":
            raise AttributeError(name)
        for section in self.__dict__.get("sections", {}).values():
            if dataclasses.is_dataclass(section) and name in _field_names(section):
                return getattr(section, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def section(self, kind: str) -> Any:
        """The section of kind of work ``kind`` (``None`` when it is not registered)."""
        return self.sections.get(kind)

    def to_dict(self) -> dict[str, Any]:
        """The resolved config (all defaults filled in), TOML/JSON-serialisable."""
        experiment: dict[str, Any] = {
            "name": self.name,
            "seed": self.seed,
            "repetitions": self.repetitions,
            "output": self.output,
        }
        parts = []
        for kind in kinds():
            if kind.name in self.sections:
                part = dict(kind.to_dict(self.sections[kind.name]))
                experiment.update(part.pop("experiment", {}))
                parts.append(part)
        experiment["plugins"] = list(self.plugins)
        out: dict[str, Any] = {
            "experiment": experiment,
            "generators": [dict(g) for g in self.generators],
            "learner_config": dict(self.learner_config),
        }
        for part in parts:
            out.update(part)
        return out

    def to_toml(self) -> str:
        """The resolved config as TOML text that :func:`load_spec` reads back unchanged."""
        return dumps_toml(self.to_dict())

    def replace(self, **changes: Any) -> ExperimentSpec:
        """A copy with fields replaced: the spec's own, or any section's (``tasks=...``,
        ``studies=...``, ``kind=...``)."""
        own = {f.name for f in dataclasses.fields(self)}
        sections = dict(self.sections)
        mine = {k: v for k, v in changes.items() if k in own}
        for key, value in changes.items():
            if key in own:
                continue
            names = [n for n, s in sections.items() if key in _field_names(s)]
            if not names:
                raise TypeError(f"ExperimentSpec.replace: no field {key!r}")
            sections[names[0]] = dataclasses.replace(sections[names[0]], **{key: value})
        if "sections" not in mine:
            mine["sections"] = sections
        return dataclasses.replace(self, **mine)


def _field_names(section: Any) -> set[str]:
    return (
        {f.name for f in dataclasses.fields(section)}
        if dataclasses.is_dataclass(section)
        else set()
    )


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
        data = parse_toml(text, src)
        src = source or src
    return validate(data, src, base_dir)


def loads_spec(
    text: str | bytes, *, source: str = "<stdin>", base_dir: str | Path | None = None
) -> ExperimentSpec:
    """Load and validate a spec from TOML text (``choiceset run -`` reads it from stdin);
    relative plugin files are resolved against ``base_dir`` (default: the working directory).

    Raises:
        ConfigError: not UTF-8 text, not TOML, or an invalid spec (naming the key).
    """
    if isinstance(text, bytes):
        text = decode(text, source)
    return validate(parse_toml(text, source), source, Path(base_dir or Path.cwd()))


def parse_toml(text: str, src: str) -> dict[str, Any]:
    """TOML text as a dict; not TOML (or NUL bytes) is a one-line ``ConfigError``."""
    if "\x00" in text:
        raise ConfigError(f"{src}: not a TOML text file (it contains NUL bytes)")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{src}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ConfigError(f"{src}: not valid TOML (nested too deeply)") from None


def decode(data: bytes, src: str) -> str:
    """A spec file's bytes as text (UTF-8, a byte-order mark allowed, size bounded)."""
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


# names used by other packages of choiceset (the study server reads its config the same way)
_decode = decode
_parse_toml = parse_toml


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
    return decode(data, s), s, path.resolve().parent


# --------------------------------------------------------------------------------------------
# validation: the engine's keys, then every kind's section


def validate(data: dict[str, Any], src: str, base_dir: Path) -> ExperimentSpec:
    """A spec's TOML table validated into an :class:`ExperimentSpec` (errors name the key)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{src}: a spec is a TOML table, got {type(data).__name__}")
    exp = table(src, "experiment", data.get("experiment", {}))
    plugins = _plugins(src, exp, base_dir)  # first: plugins may register kinds of work
    registered = kinds()
    top = set(CORE_KEYS) | {k for kind in registered for k in kind.keys}
    check_keys(src, "", data, top)
    check_finite(src, "", data)
    known_exp = set(CORE_EXPERIMENT_KEYS) | {k for kind in registered for k in kind.experiment_keys}
    check_keys(src, "experiment", exp, known_exp)
    default_name = "experiment" if src.startswith("<") else Path(src).stem or "experiment"
    name = string(src, "experiment.name", exp.get("name", default_name))
    seed = integer(src, "experiment.seed", exp.get("seed", 0), 0, 2**63 - 1)
    reps = integer(
        src,
        "experiment.repetitions",
        exp.get("repetitions", 10),
        1,
        LIMITS["experiment.repetitions"],
    )
    output = path_string(src, "experiment.output", exp.get("output", f"results/{name}"))
    gens = _generators(src, data.get("generators", {}))
    lc = table(src, "learner_config", data.get("learner_config", {}))
    check_int_bounds(src, "learner_config", lc, "learner_config")
    check_with(src, "learner_config", lc, "choiceset.learners", "LearnerConfig")
    ctx = SpecContext(src, dict(exp), reps, len(gens), frozenset(top))
    sections = {kind.name: kind.parse(data, ctx) for kind in registered}
    _check_sizes(src, registered, sections, ctx, data)
    return ExperimentSpec(
        name=name,
        seed=seed,
        repetitions=reps,
        output=output,
        plugins=tuple(plugins),
        generators=tuple(gens),
        learner_config=dict(lc),
        source=src,
        sections=sections,
    )


def _plugins(src: str, exp: dict[str, Any], base_dir: Path) -> list[str]:
    """``experiment.plugins`` resolved (files relative to the spec) and imported."""
    from ._cells import import_plugins

    raw = exp.get("plugins", [])
    if not isinstance(raw, list):
        raise err(src, "experiment.plugins", f"must be a list of strings, got {raw!r}")
    plugins = []
    for i, p in enumerate(raw):
        p = path_string(src, f"experiment.plugins[{i}]", p)
        if p.endswith(".py"):
            path = Path(p) if Path(p).is_absolute() else base_dir / p
            if not path.is_file():
                raise err(src, f"experiment.plugins[{i}]", f"no such file {str(path)!r}")
            p = str(path.resolve())
        plugins.append(p)
    try:
        import_plugins(plugins)
    except ConfigError as exc:
        raise err(src, "experiment.plugins", str(exc)) from None
    return plugins


def _generators(src: str, raw: Any) -> list[dict[str, Any]]:
    """``[generators]`` (one setting) or ``[[generators]]`` (a sweep over settings)."""
    items = raw if isinstance(raw, list) else [raw]
    gens = []
    for i, g in enumerate(items):
        key = f"generators[{i}]" if isinstance(raw, list) else "generators"
        g = table(src, key, g)
        check_int_bounds(src, key, g, "generators")
        check_with(src, key, g, "choiceset.generators", "GeneratorConfig")
        gens.append(dict(g))
    if not gens:
        raise err(src, "generators", "an empty array; omit it for the defaults")
    return gens


def _check_sizes(
    src: str,
    registered: tuple[Kind, ...],
    sections: dict[str, Any],
    ctx: SpecContext,
    data: dict[str, Any],
) -> None:
    """At least one cell to run, and no more cells than the documented bound."""
    n_cells = sum(kind.n_cells(sections[kind.name], ctx) for kind in registered)
    if n_cells == 0:
        lists = [key for kind in registered if kind.entry_label for key in kind.keys[:1]]
        first = lists[0] if lists else "tasks"
        if first in data:
            raise err(src, first, f"must be a non-empty array of tables ([[{first}]])")
        raise err(src, first, f"missing: add at least one [[{first}]] entry with an id")
    if n_cells > LIMITS["cells"]:
        raise err(
            src,
            "experiment.repetitions",
            f"{ctx.n_generators} generator settings x {ctx.repetitions} repetitions: "
            f"{n_cells} cells, more than the documented upper bound {LIMITS['cells']}",
        )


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
