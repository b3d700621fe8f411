"""The simulation sweep as a kind of work (the paper's Fig. "simulations"): ``[[tasks]]`` x
generator settings x repetitions, the learners and the beta grid inside each cell; the paper's
claims on belief in the true reward and entropy; the simulation figures and diagnostics.

Modules: ``_section`` (spec keys, cells, the ``"repetition"`` cell kind), ``_claims`` (the
claims), ``_report`` (the report section), ``_compare`` (the "what the learners compared"
pictures).
"""

from __future__ import annotations

import re
from typing import Any, ClassVar

from ..._kinds import Kind, ReportContext, SpecContext, register_kind
from . import _section
from ._claims import (
    AGREEMENT_FLOOR,
    CLAIMS,
    TRUTH_CLAIMS,
    Claim,
    pool_truths,
    simulation_claims,
    simulation_guard,
)
from ._compare import compared_section, compared_trajectories
from ._report import CLAIMS_NOTE, draw_group, simulation_section, summary_table
from ._section import SimulationSection, TaskEntry, expand_cells

__all__ = [
    "AGREEMENT_FLOOR",
    "CLAIMS",
    "CLAIM_GROUPS",
    "TRUTH_CLAIMS",
    "Claim",
    "SimulationKind",
    "SimulationSection",
    "TaskEntry",
    "compared_section",
    "compared_trajectories",
    "draw_group",
    "expand_cells",
    "pool_truths",
    "simulation_claims",
    "simulation_guard",
    "summary_table",
    "task_column",
]


#: The paper's simulation claims as it states them: ``(heading, docs anchor, claims)``.
CLAIM_GROUPS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    (
        "Belief in the true reward (Fig. 3, left)",
        "not-reproduced-belief-in-the-true-reward",
        tuple(c.text for c in CLAIMS if c.metric == "belief_true"),
    ),
    (
        "Risk: entropy of the belief (Fig. 3, right)",
        "not-reproduced-entropy-and-risk",
        tuple(c.text for c in CLAIMS if c.metric == "entropy"),
    ),
    (
        "Proper scores, truth permuted (this library's additions)",
        "not-reproduced-proper-scores",
        tuple(c.text for c in TRUTH_CLAIMS),
    ),
)
_GROUP_OF = {text: (head, anchor) for head, anchor, texts in CLAIM_GROUPS for text in texts}


def task_column(task: str, setting: str) -> tuple[str, str]:
    """``(task, person)`` of a task id: ``lavaworld-intended-v0`` -> ``("lavaworld", "paper's
    person")``, ``lavaworld-v0`` -> ``("lavaworld", "our person")``; the setting, less its
    truth permutation, is added to the person."""
    base, n = re.subn(r"-intended(?=-v\d+$)", "", task)
    family = re.sub(r"-v\d+$", "", base)
    person = "paper's person" if n else "our person"
    extra = "; ".join(
        x for x in setting.split("; ") if x and not x.startswith("truth permuted over")
    )
    return family, f"{person}; {extra}" if extra else person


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

    def guard(self, rows: Any, alpha: float = 0.05) -> Any:
        return simulation_guard(rows, alpha)

    def report(self, ctx: ReportContext) -> str:
        return simulation_section(ctx)

    def matrix_cell(self, row: Any) -> tuple[str, str, str, str]:
        head = _GROUP_OF.get(str(row["claim"]), (self.claims_label, ""))[0]
        return (head, str(row["claim"]), *task_column(str(row["task"]), str(row["setting"])))

    def explanation(self, row: Any) -> tuple[str, str] | None:
        anchor = _GROUP_OF.get(str(row["claim"]), ("", "why-a-claim-is-not-reproduced"))[1]
        return ("reproduction.md", anchor)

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
