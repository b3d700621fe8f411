"""``choiceset study serve``: run a study's server with uvicorn (private)."""

from __future__ import annotations

import secrets
from pathlib import Path
from typing import Any

__all__ = ["default_db_path", "make_server", "serve"]


def default_db_path(study_path: str | Path) -> Path:
    """``./<study file stem>.sqlite`` in the working directory: one database file per study
    (never inside an installed package, where the shipped example lives)."""
    return Path.cwd() / (Path(study_path).stem + ".sqlite")


def make_server(study_path: str | Path, db: str | Path | None = None, token: str | None = None):
    """The :class:`StudyServer` of a study file (validated) over its database."""
    from ._app import StudyServer
    from ._config import load_study

    cfg = load_study(study_path)
    server = StudyServer(cfg, db or default_db_path(study_path), token or secrets.token_urlsafe(32))
    return server


def serve(
    study_path: str | Path,
    *,
    host: str = "127.0.0.1",
    port: int = 8000,
    db: str | Path | None = None,
    echo: Any = print,
) -> None:
    """Validate the study, build the browser files if missing, print the URLs and serve."""
    import uvicorn

    from ._app import create_app
    from ._assets import build_web

    build_web()
    server = make_server(study_path, db)
    server.resume_learning()
    app = create_app(server)
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    base = f"http://{shown}:{port}"
    echo(f"study:        {server.config.title} ({server.config.source})")
    echo(f"database:     {server.db.path}")
    echo(f"participants: {base}/")
    echo(f"experimenter: {base}/experimenter/login?code={server.new_login_code()}  (works once)")
    echo(f"API token:    Authorization: Bearer {server.token}")
    try:
        uvicorn.run(app, host=host, port=port, log_level="warning", access_log=False)
    finally:
        server.close()
