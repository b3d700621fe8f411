"""``choiceset study serve``: run a study's server with uvicorn (private)."""

from __future__ import annotations

import ipaddress
import secrets
import socket
from pathlib import Path
from typing import Any

__all__ = ["default_db_path", "make_server", "serve", "served_hosts"]

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _machine_addresses() -> list[str]:
    """This machine's names and addresses (for a server bound to every interface)."""
    found: list[str] = []
    name = socket.gethostname()
    candidates = [name, socket.getfqdn()]
    try:
        candidates += [str(a[4][0]) for a in socket.getaddrinfo(name, None)]
    except OSError:
        pass
    for family, probe in ((socket.AF_INET, "192.0.2.1"), (socket.AF_INET6, "2001:db8::1")):
        try:  # the address of the default route (a UDP "connect" sends nothing)
            with socket.socket(family, socket.SOCK_DGRAM) as s:
                s.connect((probe, 9))
                candidates.append(str(s.getsockname()[0]))
        except OSError:
            pass
    for c in candidates:
        c = c.split("%")[0]
        if c and c not in found and not _is_loopback(c):
            found.append(c)
    return found


def served_hosts(host: str) -> tuple[list[str], list[str]]:
    """The ``Host`` names a server bound to ``host`` answers, and the URLs' hosts to print
    (the real addresses of a server bound to every interface)."""
    if host in ("0.0.0.0", "::", ""):
        real = _machine_addresses()
        return [*LOOPBACK, *real], [*real, "127.0.0.1"]
    return [*LOOPBACK, host], [host]


def default_db_path(study_path: str | Path) -> Path:
    """``./<study file stem>.sqlite`` in the working directory: one database file per study
    (never inside an installed package, where the shipped example lives)."""
    return Path.cwd() / (Path(study_path).stem + ".sqlite")


def make_server(
    study_path: str | Path,
    db: str | Path | None = None,
    token: str | None = None,
    **options: Any,
):
    """The :class:`StudyServer` of a study file (validated) over its database; ``options`` go
    to :class:`StudyServer` (hosts, enrolment limits)."""
    from ._app import StudyServer
    from ._config import load_study

    cfg = load_study(study_path)
    return StudyServer(
        cfg, db or default_db_path(study_path), token or secrets.token_urlsafe(32), **options
    )


def serve(
    study_path: str | Path,
    *,
    host: str = "127.0.0.1",
    port: int = 8000,
    db: str | Path | None = None,
    echo: Any = print,
    enrol_per_client: int = 20,
    enrol_global: int = 200,
    allow_hosts: tuple[str, ...] = (),
    learn_processes: int = 0,
) -> None:
    """Validate the study, build the browser files if missing, print the URLs and serve.

    Learning runs in a thread of the server's interpreter, or with ``learn_processes`` > 0 in
    that many processes of its own (spawned once at the start, each with the study's runtime):
    learning then shares no interpreter with the requests, which helps where cores are free.
    Before the first participant's job, learning is warmed up once per task and process
    (:meth:`StudyRuntime.warm`, off the request thread; the server answers meanwhile)."""
    import uvicorn

    from ._app import create_app
    from ._assets import build_web

    build_web()
    hosts, shown = served_hosts(host)
    hosts += [h.strip().lower() for h in allow_hosts if h.strip()]  # e.g. behind a proxy
    server = make_server(
        study_path,
        db,
        hosts=tuple(hosts),
        enrol_per_client=enrol_per_client,
        enrol_global=enrol_global,
        learn_processes=learn_processes,
        warm=True,
    )
    server.resume_learning()
    app = create_app(server)

    def url(h: str) -> str:
        return f"http://{'[' + h + ']' if ':' in h else h}:{port}"

    base = url(shown[0])
    if not _is_loopback(host):
        echo(
            f"warning:      listening on {host}, beyond this machine's loopback: anyone who can "
            "reach it can open the pages, over plain HTTP (put an HTTPS proxy in front)"
        )
    echo(f"study:        {server.config.title} ({server.config.source})")
    echo(f"database:     {server.db.path}")
    echo(f"participants: {'  '.join(url(h) + '/' for h in shown)}")
    echo(f"experimenter: {base}/experimenter/login?code={server.new_login_code()}  (works once)")
    echo(f"API token:    Authorization: Bearer {server.token}")
    echo(
        f"enrolment:    at most {enrol_per_client} new participants per address and "
        f"{enrol_global} in all per minute"
    )
    try:
        uvicorn.run(app, host=host, port=port, log_level="warning", access_log=False)
    finally:
        server.close()
