"""The study server under attack, in-process: cross-origin and tokenless state changes (403),
non-finite JSON numbers (422, one log line), experimenter sessions (a random cookie, expiry,
logout), the Host allow-list, security headers on every answer, the enrolment rate limit,
spreadsheet-safe CSV exports and the database file's mode."""

from __future__ import annotations

import io
import logging
import stat
import warnings
from pathlib import Path

import pytest

from choiceset.study import load_study
from choiceset.study._app import SESSION_SECONDS, StudyServer, create_app
from choiceset.study._guard import SECURITY_HEADERS
from choiceset.study._simulate import act_as_page, run_participant

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

STUDY = Path(__file__).parent / "study_quick.toml"
TOKEN = "experimenter-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
BASE = "http://127.0.0.1:8000"


@pytest.fixture
def server(tmp_path):
    s = StudyServer(load_study(STUDY), tmp_path / "s.sqlite", TOKEN, enrol_per_client=3)
    yield s
    s.close()


def _page(app, **kw):
    return act_as_page(TestClient(app, base_url=BASE, **kw))


def _logged_in(app, server):
    c = _page(app)
    r = c.get(f"/experimenter/login?code={server.new_login_code()}")
    assert r.status_code == 200 and r.headers["x-csrf-token"]
    return c


def test_state_changes_need_the_own_origin_and_the_session_token(server, caplog):
    app = create_app(server)
    pid = _page(app).post("/api/consent", json={"agree": True}).json()["participant"]
    c = _logged_in(app, server)
    token = c.get("/api/experimenter/progress").headers["x-csrf-token"]
    url = f"/api/experimenter/participants/{pid}/withdraw"
    raw = TestClient(app, base_url=BASE, cookies=dict(c.cookies))  # the cookie, no page
    forged = {
        "another origin": {"Origin": "http://127.0.0.1:9999", "X-CSRF-Token": token},
        "another host's referer": {"Referer": "http://evil.test/x", "X-CSRF-Token": token},
        "origin null": {"Origin": "null", "X-CSRF-Token": token},
        "neither origin nor referer": {"X-CSRF-Token": token},
        "no token": {"Origin": BASE},
        "a wrong token": {"Origin": BASE, "X-CSRF-Token": "0" * 64},
        "a participant's token": {
            "Origin": BASE,
            "X-CSRF-Token": _page(app).get("/api/state").headers["x-csrf-token"],
        },
    }
    with caplog.at_level(logging.WARNING, logger="choiceset.study"):
        for name, headers in forged.items():
            r = raw.post(url, headers=headers)
            assert r.status_code == 403, (name, r.status_code, r.text)
        # a form post (text/plain, another origin): refused before its body is read
        r = raw.post(url, content=b'{"a":"="}', headers={"Content-Type": "text/plain"})
        assert r.status_code == 403
    assert len([m for m in caplog.messages if "refused 403" in m]) == len(forged) + 1
    assert all("\n" not in m for m in caplog.messages)
    assert server.db.participant(pid) is not None  # nothing was deleted
    # participants' routes too: a token of another session, or none, is refused
    p = _page(app)
    p.post("/api/consent", json={"agree": True})
    other = _page(app)
    other.post("/api/consent", json={"agree": True})
    stolen = other.get("/api/state").headers["x-csrf-token"]
    body = {"index": 0, "inputs": [[0.05, -0.05]] * 20}
    r = p.post("/api/tasks/0/demonstrations", json=body, headers={"X-CSRF-Token": stolen})
    assert r.status_code == 403
    # the same origin with the session's token (the Referer where no Origin is sent) works
    assert p.post("/api/tasks/0/demonstrations", json=body).status_code == 200
    r = raw.post(url, headers={"Referer": BASE + "/experimenter", "X-CSRF-Token": token})
    assert r.status_code == 200 and server.db.participant(pid) is None
    # a Bearer request is no forgery (a browser never adds the header cross-origin)
    assert TestClient(app, base_url=BASE).post(url, headers=AUTH).status_code == 404


@pytest.mark.parametrize(
    "body",
    [
        b'{"agree": NaN}',
        b'{"agree": Infinity}',
        b'{"agree": -Infinity}',
        b'{"agree": 1e400}',
        b'{"agree": 1' + b"0" * 400 + b"}",
        b'{"agree": ' + b"[" * 50_000 + b"]" * 50_000 + b"}",
        b'{"agree": tru',
        b'{"agree": "\xff"}',
    ],
    ids=["nan", "inf", "-inf", "1e400", "10**400", "deep", "truncated", "not-utf8"],
)
def test_non_finite_or_invalid_json_is_a_422_with_one_log_line(server, caplog, body):
    app = create_app(server)
    c = _page(app)
    with caplog.at_level(logging.WARNING):
        r = c.post("/api/consent", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    assert "request body" in r.json()["detail"]
    assert len(caplog.records) == 1 and caplog.records[0].exc_info is None
    assert "\n" not in caplog.messages[0]
    assert server.db.participants() == []
    assert c.post("/api/consent", json={"agree": True}).status_code == 200
    r = c.post(
        "/api/tasks/0/demonstrations",
        content=b'{"index": 0, "inputs": [[1e400, 0]]}',
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 422 and "float64 range" in r.text
    pid = server.db.participants()[0]["id"]
    assert server.db.demonstrations(pid) == []


def test_experimenter_session_cookie_expiry_and_logout(server):
    app = create_app(server)
    c = _page(app)
    assert c.get("/api/experimenter/progress").status_code == 401
    # logging in with the Bearer token opens a session: a random cookie, never the token
    r = c.post("/api/experimenter/session", headers=AUTH)
    assert r.status_code == 200
    cookie = r.headers["set-cookie"]
    assert TOKEN not in cookie and "HttpOnly" in cookie and "SameSite=strict" in cookie
    assert f"Max-Age={SESSION_SECONDS}" in cookie
    assert c.get("/api/experimenter/progress").status_code == 200
    assert c.post("/api/experimenter/session").status_code == 401  # no Bearer: no session
    # the one-time link's cookie is a session too
    linked = _logged_in(app, server)
    assert TOKEN not in linked.cookies["cs_experimenter"]
    # logout revokes the session on the server: the old cookie no longer works
    old = c.cookies["cs_experimenter"]
    r = c.post("/api/experimenter/logout")
    assert r.status_code == 200 and r.json() == {"logged_out": True}
    again = TestClient(app, base_url=BASE, cookies={"cs_experimenter": old})
    assert again.get("/api/experimenter/progress").status_code == 401
    assert linked.get("/api/experimenter/progress").status_code == 200  # other sessions live
    # an expired session is refused
    for h in server.sessions:
        server.sessions[h] = 0.0
    assert linked.get("/api/experimenter/progress").status_code == 401


def test_only_the_served_hosts_and_every_answer_has_the_security_headers(server):
    app = create_app(server)
    evil = TestClient(app, base_url="http://rebound.example:8000")
    r = evil.get("/api/study")
    assert r.status_code == 400 and "not served here" in r.text
    ok = TestClient(app, base_url="http://localhost:8000")
    big = b"[" + b"0," * 200_000 + b"0]"
    answers = {
        "400 host": r,
        "200": ok.get("/api/study"),
        "200 static": ok.get("/static/style.css"),
        "404": ok.get("/nowhere"),
        "413": ok.post("/api/consent", content=big),
        "411": ok.post("/api/consent", content=iter([b"{}"])),
        "401": ok.get("/api/experimenter/progress"),
        "403": ok.post("/api/consent", json={"agree": True}),
    }
    for name, resp in answers.items():
        assert name.split()[0] == str(resp.status_code), (name, resp.status_code, resp.text)
        for k, v in SECURITY_HEADERS.items():
            assert resp.headers.get(k) == v, (name, k)
    assert "frame-ancestors 'none'" in SECURITY_HEADERS["Content-Security-Policy"]
    extra = StudyServer(server.config, server.db.path, TOKEN, hosts=("study.lab",))
    try:
        assert (
            TestClient(create_app(extra), base_url="http://study.lab").get("/").status_code == 200
        )
    finally:
        extra.close()


def test_enrolment_is_rate_limited(server):
    app = create_app(server)
    for _ in range(3):
        assert _page(app).post("/api/consent", json={"agree": True}).status_code == 200
    r = _page(app).post("/api/consent", json={"agree": True})
    assert r.status_code == 429 and "too many enrolments" in r.text
    assert len(server.db.participants()) == 3
    server.enrol_limits = (100, 3, 60.0)  # the global limit
    assert _page(app).post("/api/consent", json={"agree": True}).status_code == 429


def test_database_file_is_private(server):
    mode = stat.S_IMODE(Path(server.db.path).stat().st_mode)
    assert mode == 0o600, oct(mode)


def test_csv_exports_are_spreadsheet_safe(server, tmp_path):
    import pandas as pd

    from choiceset.study._export import export_study, spreadsheet_safe

    app = create_app(server)
    run_participant(_page(app), 0, poll_s=0.01)
    hostile = ['=HYPERLINK("http://x.test","y")', "+1", "-2+3", "@SUM(A1)", "\tx", "\rx"]
    assert [spreadsheet_safe(h) for h in hostile] == ["'" + h for h in hostile]
    assert spreadsheet_safe("ok =1") == "ok =1" and spreadsheet_safe(-2.5) == -2.5
    with server.db.transaction() as cur:
        rows = cur.execute("SELECT rowid FROM comments ORDER BY rowid").fetchall()
        assert len(rows) >= 2
        texts = [hostile[0], "-2+3"] + ["fine"] * (len(rows) - 2)
        for (rowid,), text in zip(rows, texts, strict=True):
            cur.execute("UPDATE comments SET text = ? WHERE rowid = ?", (text, rowid))
    hostile = texts
    r = TestClient(app, base_url=BASE).get("/api/experimenter/export/comments.csv", headers=AUTH)
    assert r.status_code == 200
    export_study(server.db, server.config, tmp_path / "out")
    for text in (r.text, (tmp_path / "out" / "comments.csv").read_text()):
        got = pd.read_csv(io.StringIO(text), keep_default_na=False)["text"].tolist()
        assert sorted(got) == sorted(spreadsheet_safe(h) for h in hostile)
        assert "'=HYPERLINK" in text and "\n=HYPERLINK" not in text
    # numbers are numbers still (a negative value is not a formula)
    answers = pd.read_csv(tmp_path / "out" / "answers.csv")
    assert answers["value"].dtype.kind == "i"


def test_binding_beyond_loopback_warns_and_prints_the_real_urls(tmp_path, monkeypatch):
    import uvicorn

    from choiceset.study import _app, _assets
    from choiceset.study._serve import serve, served_hosts

    ran: dict[str, object] = {}
    monkeypatch.setattr(uvicorn, "run", lambda app, **kw: ran.update(kw))
    monkeypatch.setattr(_assets, "build_web", lambda: None)
    lines: list[str] = []
    serve(STUDY, host="0.0.0.0", port=8123, db=tmp_path / "a.sqlite", echo=lines.append)
    text = "\n".join(lines)
    assert ran["host"] == "0.0.0.0"
    assert lines[0].startswith("warning:") and "0.0.0.0" in lines[0]
    hosts, shown = served_hosts("0.0.0.0")
    assert shown[-1] == "127.0.0.1" and "127.0.0.1" in hosts and "localhost" in hosts
    for h in shown:
        assert ":8123/" in text and (h in text)
    lines.clear()
    made = []
    real_create = _app.create_app
    monkeypatch.setattr(_app, "create_app", lambda s: made.append(s) or real_create(s))
    serve(
        STUDY,
        host="127.0.0.1",
        port=8124,
        db=tmp_path / "b.sqlite",
        echo=lines.append,
        allow_hosts=("Study.Example.org",),
    )
    assert not any(line.startswith("warning") for line in lines)
    assert made[0].hosts == ("127.0.0.1", "localhost", "::1", "127.0.0.1", "study.example.org")
    assert served_hosts("study.lab") == (
        ["127.0.0.1", "localhost", "::1", "study.lab"],
        ["study.lab"],
    )
