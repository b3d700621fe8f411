"""``choiceset study``: run a browser study (serve), build its web files, export its data."""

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


_STUDY = typer.Argument(..., help="The study TOML file.")
_DB = typer.Option(None, help="SQLite file (default: ./<STUDY stem>.sqlite).")
_HOST = typer.Option("127.0.0.1", help="Address to listen on.")
_PORT = typer.Option(8000, min=1, max=65535, help="Port to listen on.")
_FORCE = typer.Option(False, help="Reinstall even if present.")
_OUT = typer.Option(..., help="Folder to write the exports into.")


@study_app.command("serve")
def serve(
    study: Path = _STUDY,
    host: str = _HOST,
    port: int = _PORT,
    db: Path | None = _DB,
) -> None:
    """Serve a study: prints the participant URL and the experimenter's one-time login URL."""
    _need_extra()
    from ..study._serve import serve as run

    run(study, host=host, port=port, db=db, echo=typer.echo)


@study_app.command("check")
def check(study: Path = _STUDY) -> None:
    """Validate a study file and print a summary."""
    from ..study import load_study

    cfg = load_study(study)
    typer.echo(
        f"{cfg.source}: ok: {len(cfg.tasks)} task(s) "
        f"({', '.join(f'{t.id} x{t.demonstrations}' for t in cfg.tasks)}), learners "
        f"{', '.join(e.name for e in cfg.learners)}, scales {', '.join(s.name for s in cfg.scales)}"
    )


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
    from ..study._export import export_study
    from ..study._serve import default_db_path, make_server

    path = db or default_db_path(study)
    if not Path(path).is_file():
        raise ConfigError(f"database {str(path)!r}: no such file")
    server = make_server(study, path)
    try:
        files = export_study(server.db, server.config, out)
    finally:
        server.close()
    typer.echo(f"wrote {len(files)} files to {out}")
