"""``choiceset run``, ``report``, ``reproduce`` and ``spec show`` (heavy imports are lazy)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

if TYPE_CHECKING:  # annotations only; the real imports stay lazy
    from rich.console import Console

    from ..experiments import RunResult

spec_app = typer.Typer(help="Inspect experiment specs.", no_args_is_help=True)

_JOBS = typer.Option(None, "--jobs", "-j", help="Worker processes (default: every core).")
_ENGINE = typer.Option("process", "--engine", help="'process' (local pool) or 'ray'.")
_ADDRESS = typer.Option(None, "--address", help="Ray cluster address (default: a local Ray).")
_FORCE = typer.Option(
    False, "--force-new", help="Move an existing results folder aside and start over."
)
_PROGRESS = typer.Option(True, "--progress/--no-progress", help="Show a progress bar.")
_SPEC = typer.Argument(..., help="A shipped spec (paper-quick, paper-full) or a path.")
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
) -> None:
    """Run (or resume) a sweep; finished cells are kept, a rerun computes only missing ones."""
    from ..experiments import load_spec, run_experiment

    s = load_spec(spec)
    if out is not None:
        s = s.replace(output=str(out))
    if print_config:
        typer.echo(s.to_toml(), nl=False)
        return
    r = run_experiment(
        s, jobs=jobs, engine=engine, address=address, force_new=force_new, progress=progress
    )
    _say_run(r)


def _say_run(r: RunResult) -> None:
    from rich.console import Console

    c = Console(stderr=True)
    if r.moved_to:
        c.print(f"old results folder moved to {r.moved_to}")
    for tid, why in r.skipped_tasks:
        c.print(f"[yellow]skipped task {tid}: {why}[/yellow]")
    c.print(
        f"{r.cells_total} cells: {r.cells_computed} computed, {r.cells_reused} reused"
        f" -> {r.folder / 'results.parquet'}"
    )


def report(
    folder: Path = _FOLDER,
    out: Path | None = _REPORT_OUT,
) -> None:
    """Rebuild the HTML report from saved results, without recomputing anything."""
    from ..experiments import build_report
    from ..experiments._report import resolve_results_folder

    results = resolve_results_folder(folder)
    if out is None:
        out = results.parent if results != folder else results / "report"
    index = build_report(results, out)
    typer.echo(str(index))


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
    from rich.console import Console
    from rich.table import Table

    from ..experiments import reproduce as _reproduce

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
    console = Console()
    if not console.is_terminal:  # logs and pipes: do not squeeze the tables to 80 columns
        console = Console(width=140)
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
            str(row["claim"]),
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
    console.print(f"report: {r.index}")


def _print_learner_summary(console: Console, table: object) -> None:
    """Per task and learner: mean belief in the true reward, entropy and |Xi_R| over beta > 0."""
    import pandas as pd
    from rich.table import Table

    from ..experiments import METHODS

    if not isinstance(table, pd.DataFrame) or table.empty or "belief_true" not in table:
        return
    sub = table[table["rationality"] > 0]
    cols = [c for c in ("belief_true", "entropy", "choice_set_size") if c in sub.columns]
    means = sub.groupby(["task", "method"], sort=True)[cols].mean()
    order = {m: i for i, m in enumerate(METHODS)}
    means = means.sort_index(key=lambda ix: ix.map(order) if ix.name == "method" else ix)
    out = Table(title="Learners (means over repetitions and β > 0)")
    for col in ("task", "learner", "belief in true reward", "entropy", "mean |Xi_R| per demo"):
        out.add_column(col)
    for (task, method), row in means.iterrows():
        out.add_row(
            str(task),
            METHODS.get(str(method), str(method)),
            *(_num(float(row[c])) if c in row else "–" for c in cols),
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
    """Print the resolved spec (all defaults filled in) as TOML, ready to copy and edit."""
    from ..experiments import load_spec

    typer.echo(load_spec(spec).to_toml(), nl=False)
