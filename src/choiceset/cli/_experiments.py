"""``choiceset run``, ``report``, ``reproduce`` and ``spec show`` (heavy imports are lazy)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

if TYPE_CHECKING:  # annotations only; the real imports stay lazy
    from rich.console import Console

    from ..experiments import ExperimentSpec, RunResult

spec_app = typer.Typer(help="Inspect experiment specs.", no_args_is_help=True)

_MAX_JOBS = 1024  # the engine's MAX_JOBS (not imported: the engine import is lazy)
_JOBS = typer.Option(
    None,
    "--jobs",
    "-j",
    min=1,
    max=_MAX_JOBS,
    help=f"Worker processes (default: every core; at most {_MAX_JOBS}).",
)
_ENGINE = typer.Option("process", "--engine", help="'process' (local pool) or 'ray'.")
_ADDRESS = typer.Option(None, "--address", help="Ray cluster address (default: a local Ray).")
_FORCE = typer.Option(
    False, "--force-new", help="Move an existing results folder aside and start over."
)
_PROGRESS = typer.Option(
    True,
    "--progress/--no-progress",
    help="Show progress: a bar on a terminal, else a plain line at least every 30 s.",
)
_SPEC = typer.Argument(
    ..., help="A shipped spec (paper-quick, paper-full), a path, or - to read it from stdin."
)
_REPORT = typer.Option(
    True, "--report/--no-report", help="Write the HTML report into <results>/report."
)
_RUN_OUT = typer.Option(None, "--out", "-o", help="Results folder.")
_PRINT = typer.Option(False, "--print-config", help="Print the resolved spec as TOML and exit.")
_FOLDER = typer.Argument(..., help="A results folder, or a report folder.")
_REPORT_OUT = typer.Option(
    None,
    "--out",
    "-o",
    help="Report folder (default: the report folder itself, or <results>/report).",
)
_TASKS = typer.Argument(None, help="Tasks to run (default: every available task of the spec).")
_FULL = typer.Option(False, "--full/--quick", help="paper-full instead of paper-quick.")
_REPRO_OUT = typer.Option(Path("report"), "--out", "-o", help="Report folder.")


def run(
    spec: str = _SPEC,
    jobs: int | None = _JOBS,
    engine: str = _ENGINE,
    address: str | None = _ADDRESS,
    out: Path | None = _RUN_OUT,
    force_new: bool = _FORCE,
    print_config: bool = _PRINT,
    progress: bool = _PROGRESS,
    write_report: bool = _REPORT,
) -> None:
    """Run (or resume) a sweep; finished cells are kept, a rerun computes only missing ones.

    Ends with the per-learner summary table and writes the report to <results>/report."""
    from ..experiments import build_report, run_experiment

    s = _load(spec)
    if out is not None:
        s = s.replace(output=_check_path("--out", str(out)))
    if print_config:
        typer.echo(s.to_toml(), nl=False)
        return
    r = run_experiment(
        s, jobs=jobs, engine=engine, address=address, force_new=force_new, progress=progress
    )
    _say_run(r)
    _print_learner_summary(_console(), r.table)
    if write_report:
        index = build_report(r.folder, r.folder / "report", jobs=_report_jobs(jobs, engine))
        _print_guard(_console(), index)
        typer.echo(f"report: {index}")


def _report_jobs(jobs: int | None, engine: str) -> int | None:
    """Processes that build the report: the run's local workers (Ray's run here: every core)."""
    return jobs if engine == "process" else None


def _print_guard(console: Console, index: Path) -> None:
    """One line on the fixed-answer guard of the report next to ``index`` (its guard.csv),
    and, if a fixed answer passes claims, which."""
    import pandas as pd
    from rich.markup import escape

    from ..experiments._report import guard_summary, guard_untested

    path = index.parent / "tables" / "guard.csv"
    if not path.is_file():
        return
    guard = pd.read_csv(path)
    n, tested, passed, what = guard_summary(guard)
    if not n:
        return
    untested = guard_untested(guard)
    blind = f"; not checkable (underpowered): {', '.join(untested)}" if untested else ""
    if not passed:
        console.print(
            f"fixed-answer guard: [green]no claim about Ours is passed by a fixed answer[/]"
            f" ({n} fixed answers, {tested} claims tested{escape(blind)})"
        )
        return
    console.print(
        f"[red]fixed-answer guard: {passed} claims about Ours are passed by a learner that"
        f" always gives one answer[/] ({n} fixed answers, {tested} claims tested"
        f"{escape(blind)}):"
    )
    for w in what:
        console.print(f"  [red]{escape(w)}[/]", highlight=False)


def _check_path(option: str, value: str) -> str:
    from .._errors import ConfigError

    if "\x00" in value:
        raise ConfigError(f"{option}: a path cannot contain NUL bytes")
    return value


def _load(spec: str) -> ExperimentSpec:
    """A spec from a shipped name, a path, or ``-`` (TOML text on stdin)."""
    import sys

    from ..experiments import load_spec, loads_spec

    if spec == "-":
        from .._errors import ConfigError
        from ..experiments._spec import MAX_SPEC_BYTES

        if sys.stdin is None or getattr(sys.stdin, "closed", False):
            raise ConfigError("spec -: standard input is closed; give a spec file instead")
        stream = getattr(sys.stdin, "buffer", sys.stdin)
        try:  # at most one byte past the limit: endless input (/dev/zero) is never read whole
            data = stream.read(MAX_SPEC_BYTES + 1)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"spec -: cannot read standard input ({exc})") from None
        return loads_spec(data, source="<stdin>")
    return load_spec(_check_path("spec", spec))


def _console() -> Console:
    from rich.console import Console

    console = Console()
    if not console.is_terminal:  # logs and pipes: do not squeeze the tables to 80 columns
        console = Console(width=140)
    return console


def _say_run(r: RunResult) -> None:
    from rich.console import Console

    c = Console(stderr=True)
    if r.moved_to:
        c.print(f"old results folder moved to {r.moved_to}", markup=False, highlight=False)
    for tid, why in r.skipped_tasks:
        c.print(f"[yellow]skipped task {tid}: {why}[/yellow]")
    c.print(
        f"{r.cells_total} cells: {r.cells_computed} computed, {r.cells_reused} reused"
        f" -> {r.folder / 'results.parquet'}"
    )


def report(
    folder: Path = _FOLDER,
    out: Path | None = _REPORT_OUT,
    jobs: int | None = _JOBS,
) -> None:
    """Rebuild the HTML report from saved results, without recomputing anything."""
    from ..experiments import ResultsStore, build_report
    from ..experiments._report import resolve_results_folder

    _check_path("folder", str(folder))
    if out is not None:
        _check_path("--out", str(out))
    results = resolve_results_folder(folder)
    _check_results(ResultsStore(results))
    if out is None:
        out = results.parent if results != folder else results / "report"
    index = build_report(results, out, jobs=jobs)
    from rich.console import Console

    _print_guard(Console(stderr=True), index)  # stdout: the path only (scripts read it)
    typer.echo(str(index))


def _check_results(store: object) -> None:
    """Refuse a corrupt manifest, results.parquet or theory.json with one clear line."""
    import json

    from .._errors import ConfigError
    from ..experiments import ResultsStore

    assert isinstance(store, ResultsStore)
    store.check_readable()
    table = store.read_results()
    if len(table):
        missing = [c for c in ("task", "method", "rationality", "repetition") if c not in table]
        if missing:
            raise ConfigError(
                f"{store.results_path}: not a choiceset results table (no {missing[0]!r} column)"
            )
    theory = store.folder / "theory.json"
    if theory.is_file():
        try:
            data = json.loads(theory.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{theory}: cannot read theory results ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("results", []), list):
            raise ConfigError(f"{theory}: not a theory-results file")


def reproduce(
    tasks: list[str] | None = _TASKS,
    full: bool = _FULL,
    out: Path = _REPRO_OUT,
    jobs: int | None = _JOBS,
    engine: str = _ENGINE,
    address: str | None = _ADDRESS,
    force_new: bool = _FORCE,
    progress: bool = _PROGRESS,
) -> None:
    """Reproduce the paper's simulations and theory checks into a self-contained report."""
    from rich.table import Table

    from ..experiments import reproduce as _reproduce

    _check_path("--out", str(out))
    r = _reproduce(
        tasks or None,
        full=full,
        out=out,
        jobs=jobs,
        engine=engine,
        address=address,
        force_new=force_new,
        progress=progress,
    )
    _say_run(r.run)
    console = _console()
    _print_learner_summary(console, r.run.table)
    table = Table(title="Claims")
    for col in ("task", "claim", "effect ± se", "Wilcoxon p", "β>0 agreeing", "verdict"):
        table.add_column(col)
    colors = {"reproduced": "green", "holds": "green", "not reproduced": "red"}
    task_claims = r.claims[r.claims["task"] != "theory"]
    for _, row in task_claims.iterrows():
        v = str(row["verdict"])
        table.add_row(
            str(row["task"]),
            str(row["claim"]) + (f" ({row['setting']})" if row.get("setting") else ""),
            f"{_num(row['effect'])} ± {_num(row['se'])}",
            _num(row["wilcoxon_p"]),
            str(row["by_beta"]),
            f"[{colors.get(v, 'yellow')}]{v}[/]",
        )
    console.print(table)
    if r.theory.get("status") == "ok":
        verdicts = r.claims.loc[r.claims["task"] == "theory", "verdict"].value_counts()
        counts = ", ".join(f"{n} {v}" for v, n in verdicts.items())
        console.print(f"theory checks: {len(r.theory['results'])} ({counts}); see the report")
    else:
        console.print(f"[yellow]theory checks: {r.theory.get('reason', r.theory['status'])}[/]")
    _print_guard(console, r.index)
    console.print(f"report: {r.index}")


def _print_learner_summary(console: Console, table: object) -> None:
    """Per task and learner: mean belief in the true reward, entropy and |Xi_R| over beta > 0."""
    import pandas as pd
    from rich.table import Table

    from ..experiments import METHODS, split_rows

    if not isinstance(table, pd.DataFrame) or table.empty:
        return
    parts = split_rows(table)
    if "study" in parts:
        _print_study_summary(console, parts["study"])
    sim = parts.get("simulation", table.iloc[0:0])
    if sim.empty or "belief_true" not in sim:
        return
    sub = sim[sim["rationality"] > 0]
    cols = [c for c in ("belief_true", "entropy", "choice_set_size") if c in sub.columns]
    scores = [c for c in ("log_belief", "map_hit") if c in sub.columns]
    means = sub.groupby(["task", "method"], sort=True)[cols + scores].mean()
    order = {m: i for i, m in enumerate(METHODS)}
    means = means.sort_index(key=lambda ix: ix.map(order) if ix.name == "method" else ix)
    out = Table(title="Learners (means over repetitions, truths and β > 0)")
    heads = ("task", "learner", "belief in true reward", "entropy", "mean |Xi_R| per demo")
    for col in heads + tuple({"log_belief": "log belief", "map_hit": "MAP hit"}[c] for c in scores):
        out.add_column(col)
    for (task, method), row in means.iterrows():
        out.add_row(
            str(task),
            METHODS.get(str(method), str(method)),
            *(_num(float(row[c])) if c in row else "–" for c in cols + scores),
        )
    console.print(out)


def _print_study_summary(console: Console, study: object) -> None:
    """Per study task, sampler and learner: mean Error and Regret over participants."""
    from rich.table import Table

    from ..experiments import METHODS, study_summary

    summary = study_summary(study)
    if not len(summary):
        return
    out = Table(title="User study (means ± se over participants)")
    for col in ("task", "sampler", "learner", "Error", "Regret", "max R-hat", "min ESS"):
        out.add_column(col)
    for _, row in summary.iterrows():
        out.add_row(
            str(row["task"]),
            str(row["sampler"]),
            METHODS.get(str(row["method"]), str(row["method"])),
            f"{_num(row['error_mean'])} ± {_num(row['error_se'])}",
            f"{_num(row['regret_mean'])} ± {_num(row['regret_se'])}",
            _num(row["rhat_max"]),
            _num(row["ess_min"]),
        )
    console.print(out)


def _num(v: object) -> str:
    import math

    if isinstance(v, float):
        return "–" if math.isnan(v) else f"{v:.3g}"
    return str(v)


@spec_app.command("show")
def spec_show(
    spec: str = _SPEC,
) -> None:
    """Print the resolved spec as TOML, ready to copy and edit, followed by the defaults in
    effect for every task parameter, generator and learner setting it leaves out."""
    s = _load(spec)
    typer.echo(s.to_toml(), nl=False)
    typer.echo(_defaults_comment(s), nl=False)


def _defaults_comment(spec: object) -> str:
    """The resolved hyperparameters as TOML comments (what the empty tables resolve to)."""
    from ..experiments import ExperimentSpec, dumps_toml, spec_defaults

    assert isinstance(spec, ExperimentSpec)
    body: dict[str, Any] = _drop_none(spec_defaults(spec))
    body = {k: v for k, v in body.items() if v not in ({}, [])}
    if not body:
        return ""
    lines = [
        "",
        "# Defaults in effect (every value the cells use; None-valued settings are omitted:",
        "# they are computed per task, see docs/learners.md). Copy a key into its table above",
        "# to change it.",
    ]
    text = dumps_toml(body)
    lines += [f"# {line}".rstrip() for line in text.splitlines()]
    return "\n".join(lines) + "\n"


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list):
        return [_drop_none(v) for v in value]
    return value
