"""The world benchmark as a kind of work: ``[worlds]``, one ``"worlds"`` cell per generated
world (:func:`choiceset.worlds.world_rows`), four claims per person at the top beta and the
report's world-benchmark section (the :func:`~choiceset.worlds.summarize` table and the
:func:`~choiceset.worlds.plot_benchmark` figure). See ``_worlds`` for the cell and the claims'
tests."""

from __future__ import annotations

from typing import Any

from ..._cells import register_cell_kind
from ..._kinds import Kind, ReportContext, SpecContext, register_kind
from ._worlds import (
    WORLDS_CLAIMS,
    WORLDS_ROW_KIND,
    WorldEntry,
    WorldsConfig,
    WorldsSection,
    expand_world_cells,
    parse_worlds,
    world_cell,
    worlds_claims,
    worlds_guard,
    worlds_section,
    worlds_to_dict,
)

__all__ = [
    "WORLDS_CLAIMS",
    "WorldEntry",
    "WorldsConfig",
    "WorldsKind",
    "WorldsSection",
    "expand_world_cells",
    "world_cell",
    "worlds_claims",
]


class WorldsKind(Kind):
    """The benchmark of procedurally generated worlds (``choiceset.worlds``)."""

    name = "worlds"
    keys = ("worlds",)
    row_kind = WORLDS_ROW_KIND
    entry_label = "world task"
    claims_label = "World benchmark claims"
    claims_task = "worlds"
    claims_note = (
        "<p><b>World-benchmark claims</b> (task <i>worlds</i>): per person at the top beta, one"
        " unit per generated world. The shares (beats Noise / BIRL in at least 75 % of worlds,"
        " confidently wrong in at most 10 %) are tested with an exact one-sided binomial test"
        " of the share against its threshold (ties dropped); <i>underpowered</i> when even the"
        " most favourable count over that many worlds could not reach p < alpha. Above the"
        " prior: two-sided Wilcoxon signed-rank test over worlds (underpowered below 6).</p>"
    )

    def parse(self, data: dict[str, Any], ctx: SpecContext) -> WorldsSection:
        return parse_worlds(data.get("worlds"), ctx.source)

    def to_dict(self, section: WorldsSection) -> dict[str, Any]:
        # only when present, so the fingerprints of specs without [worlds] do not change
        return worlds_to_dict(section)

    def entries(self, section: WorldsSection) -> tuple[WorldEntry, ...]:
        return section.entries()

    def n_cells(self, section: WorldsSection, ctx: SpecContext) -> int:
        w = section.worlds
        return ctx.n_generators * w.n if w is not None and w.enabled else 0

    def cells(self, section: WorldsSection, spec: Any, ids: list[str]) -> list[dict[str, Any]]:
        return expand_world_cells(section, spec, ids)

    def claims(self, rows: Any, alpha: float = 0.05) -> Any:
        return worlds_claims(rows, alpha)

    def guard(self, rows: Any, alpha: float = 0.05) -> Any:
        return worlds_guard(rows, alpha)

    def report(self, ctx: ReportContext) -> str:
        return worlds_section(ctx.rows, ctx.out)


register_cell_kind("worlds", world_cell)
register_kind(WorldsKind())
