"""The protocol of a *kind of work* and its registry (private).

A kind of work (the simulation sweep, the simulated user study, the theory checks, a plugin's
own experiment) owns some top-level keys of a spec and everything that follows from them:

* **parse** its keys into a frozen *section* (defaults filled in; errors name the key path);
* **to_dict** the section back into spec keys (what ``spec show`` prints and the fingerprint
  hashes);
* **entries** and **cells**: the entries that may be skipped when their task is missing, and
  the cells of the entries that can run (each cell a JSON dict; its ``"kind"`` names the
  registered cell function, :func:`~choiceset.experiments.register_cell_kind`, that runs it:
  pure, seeded, returning rows and timings);
* **claims** computed from its rows (rows carry ``cell_kind == row_kind``; ``row_kind = None``
  is the one kind whose rows have no such column), and **report**, the HTML section it draws;
* optional hooks: ``folder_claims`` (claims read from files in the results folder),
  ``on_reproduce`` (work done by ``reproduce`` after the cells), ``hyperparameters`` (defaults
  resolved, for the manifest), ``defaults`` (what ``spec show`` prints as comments) and
  ``guard`` (its claims about Ours recomputed with Ours replaced by fixed answers,
  ``choiceset.experiments._guard``).

The engine, the store, the spec reader and the report core know only this protocol; the
built-in kinds live in ``choiceset.experiments.kinds`` and a plugin registers its own with
:func:`register_kind`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from .._errors import ConfigError


@dataclass(frozen=True)
class SpecContext:
    """What a kind's ``parse`` may read besides its own keys.

    Attributes:
        source: where the spec came from (the prefix of every error message).
        experiment: the ``[experiment]`` table as written (a kind reads its own
            ``experiment_keys`` from it).
        repetitions: the experiment's repetitions.
        n_generators: the number of generator settings (``[generators]`` or
            ``[[generators]]``); every cell is repeated per setting.
        top_keys: every top-level key a spec may have (for the TOML hint on a misplaced key).
    """

    source: str
    experiment: dict[str, Any] = field(default_factory=dict)
    repetitions: int = 10
    n_generators: int = 1
    top_keys: frozenset[str] = frozenset()


@dataclass(frozen=True)
class ReportContext:
    """What a kind's ``report`` gets: its rows, the results folder, the report folder (its
    ``tables/`` and ``figures/`` exist) and the run's manifest."""

    rows: Any
    folder: Path
    out: Path
    manifest: dict[str, Any]


class Kind:
    """Base class of a kind of work: subclass it, set the class attributes, implement
    ``parse``, ``to_dict`` and ``cells``, and register an instance with :func:`register_kind`.

    Class attributes:
        name: the kind's name (``"simulation"``, ``"study"``, ``"theory"``).
        keys: the top-level spec keys it owns (no two kinds own a key).
        experiment_keys: keys of ``[experiment]`` it owns.
        row_kind: the ``cell_kind`` value of its rows (``None``: rows without the column).
        entry_label: what its entries are called in messages (``"task"``, ``"study task"``;
            ``""`` for a kind without entries).
        free_keys: ``{key: (field, ...)}``: fields of the entries of list ``key`` that may
            change without making a results folder incompatible (e.g. a task's repetitions).
        claims_label: the heading its claims are counted under in the report's summary.
        claims_note: HTML shown above the claims table: what its claims mean.
        claims_task: the ``task`` value of its claims rows when they are not about a task
            (e.g. ``"theory"``), so the report files them under its ``claims_label``.
    """

    name: ClassVar[str] = ""
    keys: ClassVar[tuple[str, ...]] = ()
    experiment_keys: ClassVar[tuple[str, ...]] = ()
    row_kind: ClassVar[str | None] = None
    entry_label: ClassVar[str] = ""
    free_keys: ClassVar[dict[str, tuple[str, ...]]] = {}
    claims_label: ClassVar[str] = "Simulation claims"
    claims_note: ClassVar[str] = ""
    claims_task: ClassVar[str | None] = None

    def parse(self, data: dict[str, Any], ctx: SpecContext) -> Any:
        """The kind's section (a frozen dataclass) from the spec's top-level table ``data``;
        called for every spec, so a kind whose keys are absent returns its empty section."""
        raise NotImplementedError

    def to_dict(self, section: Any) -> dict[str, Any]:
        """The section as spec keys; an ``"experiment"`` item holds its experiment keys."""
        raise NotImplementedError

    def entries(self, section: Any) -> tuple[Any, ...]:
        """Entries with ``id`` (a task id) and ``optional``: skipped, and listed, when their
        task is not registered or lacks its extra (``optional``), else an error."""
        return ()

    def n_cells(self, section: Any, ctx: SpecContext) -> int:
        """How many cells the section expands into (checked against the documented bound)."""
        return 0

    def cells(self, section: Any, spec: Any, ids: list[str]) -> list[dict[str, Any]]:
        """The cells of the entries whose ids are in ``ids``, in a fixed order."""
        raise NotImplementedError

    def claims(self, rows: Any, alpha: float = 0.05) -> Any:
        """Claims rows (:data:`~choiceset.experiments._claims.CLAIM_COLUMNS`) of its rows, or
        ``None``."""
        return None

    def guard(self, rows: Any, alpha: float = 0.05) -> Any:
        """The fixed-answer guard of its rows (a DataFrame with
        :data:`~choiceset.experiments._guard.GUARD_COLUMNS`: per setting and fixed answer, the
        claims about Ours it tests and those the fixed answer passes), or ``None`` for a kind
        whose claims are not about a learner's answer."""
        return None

    def folder_claims(self, folder: Path) -> Any:
        """Claims read from files of a results folder (not from rows), or ``None``."""
        return None

    def report(self, ctx: ReportContext) -> str:
        """The HTML of its report section ('' for none); may write tables and figures."""
        return ""

    def matrix_cell(self, row: Any) -> tuple[str, str, str, str]:
        """Where one of its claims rows goes in the report's claims matrix:
        ``(group of rows, row label, column, sub-column)``; by default the group is
        ``claims_label``, the row the claim, the column the task and the sub-column the
        setting."""
        return (self.claims_label, str(row["claim"]), str(row["task"]), str(row["setting"]))

    def explanation(self, row: Any) -> tuple[str, str] | None:
        """``(document, anchor)`` in ``docs/`` that explains a claims row that does not hold
        (e.g. ``("reproduction.md", "why-a-claim-is-not-reproduced")``), or ``None``."""
        return ("reproduction.md", "why-a-claim-is-not-reproduced")

    def on_reproduce(self, section: Any, spec: Any, folder: Path) -> dict[str, Any] | None:
        """Work ``reproduce`` does for this kind after the cells ran (its status), or ``None``."""
        return None

    def hyperparameters(self, config: dict[str, Any], skipped: set[str]) -> dict[str, Any]:
        """The settings its cells use with the defaults resolved (for the manifest)."""
        return {}

    def defaults(self, config: dict[str, Any], skipped: set[str]) -> dict[str, Any]:
        """Defaults in effect that the spec leaves out, as spec keys (``spec show``)."""
        return {}


_KINDS: dict[str, Kind] = {}

#: Spec keys that belong to no kind: ``[experiment]`` and the settings every kind shares.
CORE_KEYS = ("experiment", "generators", "learner_config")
CORE_EXPERIMENT_KEYS = ("name", "seed", "repetitions", "output", "plugins")


def register_kind(kind: Kind) -> None:
    """Register a kind of work (re-registering a name replaces it).

    Raises:
        ConfigError: not a :class:`Kind`, no name, or a key another kind (or the core) owns.
    """
    if not isinstance(kind, Kind):
        raise ConfigError(f"a kind of work must be a Kind instance, got {type(kind).__name__}")
    if not isinstance(kind.name, str) or not kind.name:
        raise ConfigError("a kind of work needs a non-empty name")
    if kind.row_kind is not None and (not isinstance(kind.row_kind, str) or not kind.row_kind):
        raise ConfigError(f"kind {kind.name!r}: row_kind must be a non-empty string or None")
    for other in _KINDS.values():
        if other.name == kind.name:
            continue
        for attr in ("keys", "experiment_keys"):
            clash = set(getattr(other, attr)) & set(getattr(kind, attr))
            if clash:
                raise ConfigError(
                    f"kind {kind.name!r}: key {sorted(clash)[0]!r} belongs to kind {other.name!r}"
                )
        if kind.row_kind == other.row_kind:
            raise ConfigError(
                f"kind {kind.name!r}: row kind {kind.row_kind!r} is kind {other.name!r}'s (set"
                " row_kind: the cell_kind value its rows carry)"
            )
    clash = set(kind.keys) & set(CORE_KEYS) or set(kind.experiment_keys) & set(CORE_EXPERIMENT_KEYS)
    if clash:
        raise ConfigError(f"kind {kind.name!r}: key {sorted(clash)[0]!r} is the engine's own")
    _KINDS[kind.name] = kind


def unregister_kind(name: str) -> None:
    """Remove a registered kind of work (tests and plugins that register one temporarily)."""
    _KINDS.pop(name, None)


def kinds() -> tuple[Kind, ...]:
    """Every registered kind, in registration order (after importing ``$CHOICESET_PLUGINS``)."""
    from ._cells import PLUGINS_ENV, import_plugins

    env = os.environ.get(PLUGINS_ENV, "")
    if env:
        import_plugins([p for p in env.split(os.pathsep) if p])
    return tuple(_KINDS.values())


def get_kind(name: str) -> Kind:
    """The registered kind ``name``."""
    for k in kinds():
        if k.name == name:
            return k
    raise ConfigError(f"unknown kind of work {name!r} (registered: {', '.join(_KINDS)})")


def free_keys() -> dict[str, tuple[str, ...]]:
    """Every kind's ``free_keys`` merged (the store's fingerprint ignores them)."""
    out: dict[str, tuple[str, ...]] = {}
    for k in _KINDS.values():
        for key, fields in k.free_keys.items():
            out[key] = tuple(dict.fromkeys((*out.get(key, ()), *fields)))
    return out


def split_rows(table: Any) -> dict[str, Any]:
    """A results table (pandas) split by kind: ``{kind name: its rows}`` for the kinds that
    have rows. Rows belong to the kind whose ``row_kind`` is their ``cell_kind`` (the kind with
    ``row_kind = None`` has the rows without one); each part keeps the columns it fills and
    the columns no other part fills. The part of the ``None`` kind drops ``cell_kind``."""
    by_row = {k.row_kind: k.name for k in kinds()}
    if "cell_kind" not in table.columns:
        name = by_row.get(None)
        return {name: table} if name is not None and len(table) else {}
    tags = table["cell_kind"].astype(object).where(table["cell_kind"].notna(), None)
    present = list(dict.fromkeys(tags.tolist()))
    unknown = [r for r in present if r not in by_row]
    if unknown:
        raise ConfigError(f"results rows of an unregistered kind of work: cell_kind {unknown[0]!r}")
    if len(present) == 1:
        name = by_row[present[0]]
        part = table.drop(columns="cell_kind") if present[0] is None else table
        return {name: part}
    masks = {
        r: (tags == r).to_numpy(bool) if r is not None else tags.isna().to_numpy(bool)
        for r in present
    }
    filled = {r: table[m].notna().any(axis=0) for r, m in masks.items()}
    out = {}
    for k in kinds():
        r = k.row_kind
        if r not in masks:
            continue
        others = [filled[q] for q in masks if q != r]
        cols = [
            c
            for c in table.columns
            if not (r is None and c == "cell_kind")
            and (filled[r][c] or not any(o[c] for o in others))
        ]
        out[k.name] = table[masks[r]][cols].reset_index(drop=True)
    return out


def kind_frames(parts: dict[str, Any], hook: str, alpha: float = 0.05) -> list[Any]:
    """The non-empty tables every kind's ``hook`` (``"claims"``, ``"guard"``) gives for its
    own part of :func:`split_rows`, in registration order."""
    frames = []
    for kind in kinds():
        if kind.name in parts:
            got = getattr(kind, hook)(parts[kind.name], alpha)
            if got is not None and len(got):
                frames.append(got)
    return frames
