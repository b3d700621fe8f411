"""The simulated user study as a kind of work: ``[[studies]]`` entries and the samplers'
``[sampler_options]``, one ``"study"`` cell per (entry, generator setting, participant),
Error and Regret claims paired by participant, and the report's user-study section (see
``_study`` for the cell, the metrics and the seeding)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

from ..._cells import register_cell_kind
from ..._kinds import Kind, ReportContext, SpecContext, register_kind
from ._study import (
    STUDY_CLAIMS,
    STUDY_ROW_KIND,
    StudyEntry,
    accepts_participant,
    available_studies,
    expand_study_cells,
    parse_sampler_options,
    parse_studies,
    participant_session,
    planned_features,
    plot_study,
    resolved_sampler_options,
    studies_hyperparameters,
    study_cell,
    study_claims,
    study_guard,
    study_section,
    study_summary,
    study_truth_table,
)

__all__ = [
    "STUDY_CLAIMS",
    "StudyEntry",
    "StudyKind",
    "StudySection",
    "accepts_participant",
    "available_studies",
    "expand_study_cells",
    "participant_session",
    "planned_features",
    "plot_study",
    "study_cell",
    "study_claims",
    "study_summary",
    "study_truth_table",
]


@dataclass(frozen=True)
class StudySection:
    """The study's part of a spec: ``spec.studies`` and ``spec.sampler_options`` (the
    samplers' budgets, shared by every study)."""

    studies: tuple[StudyEntry, ...] = ()
    sampler_options: dict[str, dict[str, Any]] = field(default_factory=dict)


class StudyKind(Kind):
    """Simulated user studies with continuous rewards (the paper's Fig. 4)."""

    name = "study"
    keys = ("studies", "sampler_options")
    row_kind = STUDY_ROW_KIND
    entry_label = "study task"
    claims_note = (
        "<p><b>User-study claims</b> (setting <i>study</i>): Ours lower than B on Error and"
        " Regret, paired by participant; two-sided Wilcoxon signed-rank p (verdict) with the"
        " paired t-test p beside it; <i>underpowered</i> below 6 participants. Where the"
        " entry sweeps the truth (setting <i>truth permuted over H truths</i>) the pairs are"
        " (truth, participant) units, one test pooled over the truths, and an Error claim also"
        " needs Ours' Error to be below the best fixed answer's (one swept truth's direction"
        " for every participant), by the same test.</p>"
    )

    claims_label = "User study in simulation (Fig. 4/5: Error and Regret)"

    def matrix_cell(self, row: Any) -> tuple[str, str, str, str]:
        setting = re.sub(r"^study[,;]?\s*", "", str(row["setting"]))  # every column is one
        return (self.claims_label, str(row["claim"]), f"study: {row['task']}", setting)

    def explanation(self, row: Any) -> tuple[str, str] | None:
        return ("reproduction.md", "not-reproduced-user-study")

    def parse(self, data: dict[str, Any], ctx: SpecContext) -> StudySection:
        return StudySection(
            parse_studies(data.get("studies"), ctx.source),
            parse_sampler_options(data.get("sampler_options"), ctx.source),
        )

    def to_dict(self, section: StudySection) -> dict[str, Any]:
        # only when present, so the fingerprints of specs without studies do not change
        out: dict[str, Any] = {}
        if section.studies:
            out["studies"] = [s.to_dict() for s in section.studies]
        if section.sampler_options:
            out["sampler_options"] = {k: dict(v) for k, v in section.sampler_options.items()}
        return out

    def entries(self, section: StudySection) -> tuple[StudyEntry, ...]:
        return section.studies

    def n_cells(self, section: StudySection, ctx: SpecContext) -> int:
        return ctx.n_generators * sum(s.participants * s.n_truths() for s in section.studies)

    def cells(self, section: StudySection, spec: Any, ids: list[str]) -> list[dict[str, Any]]:
        return expand_study_cells(spec, ids)

    def claims(self, rows: Any, alpha: float = 0.05) -> Any:
        return study_claims(rows, alpha)

    def guard(self, rows: Any, alpha: float = 0.05) -> Any:
        return study_guard(rows, alpha)

    def report(self, ctx: ReportContext) -> str:
        return study_section(ctx.rows, ctx.out)

    def hyperparameters(self, config: dict[str, Any], skipped: set[str]) -> dict[str, Any]:
        return studies_hyperparameters(config) if config.get("studies") else {}

    def defaults(self, config: dict[str, Any], skipped: set[str]) -> dict[str, Any]:
        names = sorted({s for st in config.get("studies", []) for s in st.get("samplers", [])})
        given = config.get("sampler_options", {})
        return {"sampler_options": {n: resolved_sampler_options(n, given.get(n)) for n in names}}


register_cell_kind("study", study_cell)
register_kind(StudyKind())
