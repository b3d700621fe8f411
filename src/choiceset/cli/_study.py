"""``choiceset study``: run a browser study (serve), check it with simulated participants,
write a new study file, build its web files, export its data, analyse any ratings table."""

from __future__ import annotations

from pathlib import Path

import typer

study_app = typer.Typer(
    help="Browser user studies with real participants (needs the 'study' extra).",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode=None,
)


def _need_extra() -> None:
    from .._errors import ConfigError

    missing = []
    for mod in ("fastapi", "uvicorn", "pingouin"):
        try:
            __import__(mod)
        except ImportError:
            missing.append(mod)
    if missing:
        raise ConfigError(
            f"the study kit needs {', '.join(missing)}: pip install 'choiceset[study]'"
        )


_STUDY = typer.Argument(
    ..., help="The study TOML file, or a shipped study's short name (lavaworld, arm)."
)
_DB = typer.Option(None, help="SQLite file (default: ./<STUDY stem>.sqlite).")
_HOST = typer.Option("127.0.0.1", help="Address to listen on.")
_PORT = typer.Option(8000, min=1, max=65535, help="Port to listen on.")
_ENROL = typer.Option(
    20, min=1, help="New participants one address may enrol per minute (more: 429)."
)
_ENROL_ALL = typer.Option(200, min=1, help="New participants per minute in all (more: 429).")
_ALLOW = typer.Option(
    None,
    "--allow-host",
    help="Another Host name to answer (repeatable), e.g. the public name behind an HTTPS proxy.",
)
_LEARN_PROCESSES = typer.Option(
    0,
    "--learn-processes",
    min=0,
    max=64,
    help="Processes that learn from the participants' demonstrations (default 0: a thread of "
    "the server; more where cores are free).",
)
_FORCE = typer.Option(False, help="Reinstall even if present.")
_OUT = typer.Option(..., help="Folder to write the exports into.")


@study_app.command("serve")
def serve(
    study: Path = _STUDY,
    host: str = _HOST,
    port: int = _PORT,
    db: Path | None = _DB,
    enrol_per_minute: int = _ENROL,
    enrol_total_per_minute: int = _ENROL_ALL,
    allow_host: list[str] | None = _ALLOW,
    learn_processes: int = _LEARN_PROCESSES,
) -> None:
    """Serve a study: prints the participant URL and the experimenter's one-time login URL."""
    _need_extra()
    from ..study import resolve_study
    from ..study._serve import serve as run

    run(
        resolve_study(study),
        host=host,
        port=port,
        db=db,
        echo=typer.echo,
        enrol_per_client=enrol_per_minute,
        enrol_global=enrol_total_per_minute,
        allow_hosts=tuple(allow_host or ()),
        learn_processes=learn_processes,
    )


_PARTICIPANTS = typer.Option(
    20, min=0, help="Simulated participants (0: only validate the study file)."
)
_SEED = typer.Option(0, min=0, help="Seed of the simulated participants' demonstrations.")
_JSON = typer.Option(None, "--json", help="Also write the report as JSON to this file.")


def _json_target(path: Path | None, participants: int | None = None) -> None:
    """Refuse a ``--json`` file that cannot be written (a folder, a missing folder) or that the
    command would never write (``--participants 0``), before any work is done."""
    from .._errors import ConfigError

    if path is None:
        return
    if participants == 0:
        raise ConfigError("--json needs --participants >= 1 (0 only validates the study)")
    if path.is_dir():
        raise ConfigError(f"--json {str(path)!r} is a folder, not a file to write")
    if not path.parent.is_dir():
        raise ConfigError(f"--json {str(path)!r}: its folder {str(path.parent)!r} does not exist")


@study_app.command("check")
def check(
    study: Path = _STUDY,
    participants: int = _PARTICIPANTS,
    seed: int = _SEED,
    json_out: Path | None = _JSON,
) -> None:
    """Validate a study file and run one simulated participant end to end (exit 2 if it fails),
    then run simulated participants through its learning and report how often two robots'
    replays are indistinguishable."""
    import json

    _json_target(json_out, participants)
    from ..study import resolve_study
    from ..study._check import check_study, format_check, smoke_participant
    from ..study._config import load_study

    cfg = load_study(resolve_study(study))
    seconds = smoke_participant(cfg, seed=seed)  # a study that fails a participant stops here
    typer.echo(
        f"{cfg.source}: ok: {len(cfg.tasks)} task(s) "
        f"({', '.join(f'{t.id} x{t.demonstrations}' for t in cfg.tasks)}), learners "
        f"{', '.join(e.name for e in cfg.learners)}, scales {', '.join(s.name for s in cfg.scales)}"
        f"; one simulated participant ran end to end in {seconds:.1f} s"
    )
    from ..study._check import hypothesis_line
    from ..study._runtime import StudyRuntime

    rt = StudyRuntime(cfg)
    for i in range(len(cfg.tasks)):
        typer.echo(hypothesis_line(rt, i))
    if participants == 0:
        return
    typer.echo(
        f"simulating {participants} participants (the tasks' simulated person, seed {seed}) ..."
    )
    report = check_study(cfg, participants, seed=seed, echo=typer.echo)
    typer.echo(format_check(report))
    if json_out is not None:
        json_out.write_text(json.dumps(report, indent=2))


_NEW = typer.Argument(..., help="Where to write the new study file (.toml).")
_FROM = typer.Option("lavaworld", "--task", help="Task id of the study's one task.")


@study_app.command("new")
def new(path: Path = _NEW, task: str = _FROM) -> None:
    """Write a commented study file to edit (one task, every key explained)."""
    from ..study._template import write_template

    write_template(path, task)
    typer.echo(f"wrote {path}; edit it, then: choiceset study check {path}")


_RATINGS = typer.Argument(
    ..., help="CSV (or Parquet) with the columns participant, condition, scale, score."
)
_FIG = typer.Option(None, "--figure", help="Also write the Fig.-5-like plot (.png or .svg).")
_CONDITIONS = typer.Option(
    None, "--conditions", help="Comma-separated conditions in the order to report them."
)


@study_app.command("analyse")
def analyse(
    ratings: Path = _RATINGS,
    json_out: Path | None = _JSON,
    figure: Path | None = _FIG,
    conditions: str | None = _CONDITIONS,
) -> None:
    """The study's statistics on any ratings table (RM-ANOVA with sphericity, Friedman,
    paired post-hoc tests with Holm)."""
    _need_extra()
    import json

    _json_target(json_out)
    from ..study._stats import analyse_file

    stats, text, fig = analyse_file(
        ratings,
        conditions=None if conditions is None else conditions.split(","),
        figure_out=figure,
    )
    typer.echo(text)
    if json_out is not None:
        json_out.write_text(json.dumps(stats, indent=2))
    if fig is not None:
        typer.echo(f"figure: {fig}")


@study_app.command("build-web")
def build_web(force: bool = _FORCE) -> None:
    """Install jsPsych from npm (npm ci) into the package's static vendor folder."""
    from ..study._assets import build_web as build

    typer.echo(f"web files in {build(force=force)}")


@study_app.command("export")
def export(
    study: Path = _STUDY,
    out: Path = _OUT,
    db: Path | None = _DB,
) -> None:
    """Export answers, demonstrations (project format), learned behaviours and statistics."""
    _need_extra()
    from .._errors import ConfigError
    from ..study import resolve_study
    from ..study._export import export_study
    from ..study._serve import default_db_path, make_server

    study = Path(resolve_study(study))
    path = db or default_db_path(study)
    if not Path(path).is_file():
        raise ConfigError(f"database {str(path)!r}: no such file")
    server = make_server(study, path)
    try:
        files = export_study(server.db, server.config, out)
    finally:
        server.close()
    typer.echo(f"wrote {len(files)} files to {out}")
