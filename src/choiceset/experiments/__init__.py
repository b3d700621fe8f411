"""Experiment engine: TOML sweep specs, local-pool and Ray execution, a resumable results store,
the paper's claims and the HTML report.

Typical use::

    from choiceset.experiments import load_spec, run_experiment, build_report
    result = run_experiment(load_spec("paper-quick"), jobs=2)
    build_report(result.folder, "report")

The engine's core (``_spec``, ``_cells``, ``_engine``, ``_store``, ``_claims``, ``_report``,
``_kinds``) knows kinds of work only through the protocol of ``_kinds``; the built-in kinds
(``kinds.simulation``, ``kinds.study``, ``kinds.theory``) register themselves when this package
is imported, and a plugin registers its own with :func:`register_kind`.

See ``docs/experiments.md`` for the spec format, the store layout, its guarantees and how to
write a kind of work.
"""

from ._cells import (
    SCHEMA_VERSION,
    canonical_json,
    cell_key,
    cell_kinds,
    execute_cell,
    register_cell_kind,
)
from ._claims import compute_claims, paired_stats
from ._engine import (
    ENGINES,
    RunResult,
    available_tasks,
    default_jobs,
    run_experiment,
    spec_cells,
    spec_defaults,
)
from ._guard import GUARD_COLUMNS, compute_guard
from ._kinds import (
    Kind,
    ReportContext,
    SpecContext,
    get_kind,
    register_kind,
    split_rows,
    unregister_kind,
)
from ._kinds import kinds as registered_kinds
from ._report import build_report
from ._reproduce import ReproduceResult, reproduce
from ._spec import (
    METHODS,
    SHIPPED_SPECS,
    ExperimentSpec,
    dumps_toml,
    load_spec,
    loads_spec,
    rationality_grid,
    resolve_task_id,
    shipped_spec_text,
)
from ._store import ResultsStore, StoreError, fingerprint
from .kinds.simulation import (
    CLAIMS,
    TRUTH_CLAIMS,
    Claim,
    TaskEntry,
    expand_cells,
    pool_truths,
    summary_table,
)
from .kinds.study import STUDY_CLAIMS, StudyEntry, study_claims, study_summary
from .kinds.theory import TheoryConfig, run_theory, theory_claims

__all__ = [
    "CLAIMS",
    "ENGINES",
    "GUARD_COLUMNS",
    "METHODS",
    "SCHEMA_VERSION",
    "SHIPPED_SPECS",
    "STUDY_CLAIMS",
    "TRUTH_CLAIMS",
    "Claim",
    "ExperimentSpec",
    "Kind",
    "ReportContext",
    "ReproduceResult",
    "ResultsStore",
    "RunResult",
    "SpecContext",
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
    "compute_guard",
    "default_jobs",
    "dumps_toml",
    "execute_cell",
    "expand_cells",
    "fingerprint",
    "get_kind",
    "load_spec",
    "loads_spec",
    "paired_stats",
    "pool_truths",
    "rationality_grid",
    "register_cell_kind",
    "register_kind",
    "registered_kinds",
    "reproduce",
    "resolve_task_id",
    "run_experiment",
    "run_theory",
    "shipped_spec_text",
    "spec_cells",
    "spec_defaults",
    "split_rows",
    "study_claims",
    "study_summary",
    "summary_table",
    "theory_claims",
    "unregister_kind",
]
