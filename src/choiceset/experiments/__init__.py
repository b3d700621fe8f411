"""Experiment engine: TOML sweep specs, local-pool and Ray execution, a resumable results store,
the paper's claims and the HTML report.

Typical use::

    from choiceset.experiments import load_spec, run_experiment, build_report
    result = run_experiment(load_spec("paper-quick"), jobs=2)
    build_report(result.folder, "report")

See ``docs/experiments.md`` for the spec format, the store layout and its guarantees.
"""

from ._cells import (
    SCHEMA_VERSION,
    canonical_json,
    cell_key,
    cell_kinds,
    execute_cell,
    expand_cells,
    register_cell_kind,
)
from ._claims import CLAIMS, Claim, compute_claims, paired_stats, theory_claims
from ._engine import ENGINES, RunResult, available_tasks, default_jobs, run_experiment
from ._report import build_report, summary_table
from ._reproduce import ReproduceResult, reproduce, run_theory
from ._spec import (
    METHODS,
    SHIPPED_SPECS,
    ExperimentSpec,
    TaskEntry,
    TheoryConfig,
    dumps_toml,
    load_spec,
    loads_spec,
    rationality_grid,
    resolve_task_id,
    shipped_spec_text,
)
from ._store import ResultsStore, StoreError, fingerprint
from ._study import STUDY_CLAIMS, StudyEntry, study_claims, study_summary

__all__ = [
    "CLAIMS",
    "ENGINES",
    "METHODS",
    "SCHEMA_VERSION",
    "SHIPPED_SPECS",
    "STUDY_CLAIMS",
    "Claim",
    "ExperimentSpec",
    "ReproduceResult",
    "ResultsStore",
    "RunResult",
    "StoreError",
    "StudyEntry",
    "TaskEntry",
    "TheoryConfig",
    "available_tasks",
    "build_report",
    "canonical_json",
    "cell_key",
    "cell_kinds",
    "compute_claims",
    "default_jobs",
    "dumps_toml",
    "execute_cell",
    "expand_cells",
    "fingerprint",
    "load_spec",
    "loads_spec",
    "paired_stats",
    "rationality_grid",
    "register_cell_kind",
    "reproduce",
    "resolve_task_id",
    "run_experiment",
    "run_theory",
    "shipped_spec_text",
    "study_claims",
    "study_summary",
    "summary_table",
    "theory_claims",
]
