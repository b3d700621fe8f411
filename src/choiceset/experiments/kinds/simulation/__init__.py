"""The simulation sweep as a kind of work (the paper's Fig. "simulations"): ``[[tasks]]`` x
generator settings x repetitions, the learners and the beta grid inside each cell; the paper's
claims on belief in the true reward and entropy; the simulation figures and diagnostics.

Modules: ``_section`` (spec keys, cells, the ``"repetition"`` cell kind), ``_claims`` (the
claims), ``_report`` (the report section), ``_compare`` (the "what the learners compared"
pictures).
"""

from __future__ import annotations

from typing import Any, ClassVar

from ..._kinds import Kind, ReportContext, SpecContext, register_kind
from . import _section
from ._claims import AGREEMENT_FLOOR, CLAIMS, TRUTH_CLAIMS, Claim, pool_truths, simulation_claims
from ._compare import compared_section, compared_trajectories
from ._report import CLAIMS_NOTE, simulation_section, summary_table
from ._section import SimulationSection, TaskEntry, expand_cells

__all__ = [
    "AGREEMENT_FLOOR",
    "CLAIMS",
    "TRUTH_CLAIMS",
    "Claim",
    "SimulationKind",
    "SimulationSection",
    "TaskEntry",
    "compared_section",
    "compared_trajectories",
    "expand_cells",
    "pool_truths",
    "simulation_claims",
    "summary_table",
]


class SimulationKind(Kind):
    """The simulation sweep over tasks, generator settings and repetitions."""

    name = "simulation"
    keys = _section.KEYS
    experiment_keys = ("kind",)
    row_kind = None
    entry_label = "task"
    # a task's own repetitions and truths extend the sweep (cells are keyed by content)
    free_keys: ClassVar[dict[str, tuple[str, ...]]] = {"tasks": ("repetitions", "truths")}
    claims_note = CLAIMS_NOTE

    def parse(self, data: dict[str, Any], ctx: SpecContext) -> SimulationSection:
        return _section.parse(data, ctx)

    def to_dict(self, section: SimulationSection) -> dict[str, Any]:
        return _section.to_dict(section)

    def entries(self, section: SimulationSection) -> tuple[TaskEntry, ...]:
        return section.tasks

    def n_cells(self, section: SimulationSection, ctx: SpecContext) -> int:
        return _section.n_cells(section, ctx)

    def cells(self, section: SimulationSection, spec: Any, ids: list[str]) -> list[dict]:
        return expand_cells(spec, ids)

    def claims(self, rows: Any, alpha: float = 0.05) -> Any:
        return simulation_claims(rows, alpha)

    def report(self, ctx: ReportContext) -> str:
        return simulation_section(ctx)

    def hyperparameters(self, config: dict[str, Any], skipped: set[str]) -> dict[str, Any]:
        return _section.hyperparameters(config, skipped)

    def defaults(self, config: dict[str, Any], skipped: set[str]) -> dict[str, Any]:
        hp = _section.hyperparameters(config, skipped)
        if not hp:
            return {}
        return {
            "tasks": [{"id": t["id"], "params": t["params"]} for t in hp["tasks"]],
            "generators": hp["generators"],
            "learner_config": hp["learner_config"],
        }


register_kind(SimulationKind())
