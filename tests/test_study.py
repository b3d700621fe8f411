"""The study kit in-process: study files, counterbalancing, store, API validation and
isolation, statistics against known answers, exports."""

from __future__ import annotations

import io
import itertools
import json
import sqlite3
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from choiceset import ConfigError, load_demonstrations
from choiceset.study import (
    analyse,
    assigned_order,
    example_study,
    load_study,
    loads_study,
    permutation_table,
)
from choiceset.study._app import MAX_BODY_BYTES, StudyServer, create_app
from choiceset.study._db import SCHEMA_VERSION, StudyDB
from choiceset.study._runtime import StudyRuntime
from choiceset.study._simulate import act_as_page, run_participant

with warnings.catch_warnings():  # starlette's note on its httpx-based test client
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


def page(app, **kw):
    """A client as the study's pages are: same origin (a served host), the CSRF token sent."""
    return act_as_page(TestClient(app, base_url="http://127.0.0.1:8000", **kw))


STUDY = Path(__file__).parent / "study_quick.toml"
TOKEN = "experimenter-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
def server(tmp_path):
    s = StudyServer(load_study(STUDY), tmp_path / "s.sqlite", TOKEN)
    yield s
    s.close()


@pytest.fixture
def app(server):
    return create_app(server)


# ------------------------------------------------------------------------- study files
def test_public_names_resolve():
    import choiceset.study as study

    assert all(hasattr(study, n) for n in study.__all__)


def test_example_study_is_valid():
    cfg = load_study(example_study())
    assert [e.name for e in cfg.learners] == ["birl", "noise", "ours"]
    assert [s.name for s in cfg.scales] == [
        "Learned",
        "Intuitive",
        "Extrapolated",
        "Deploy",
        "Prefer",
    ]
    assert cfg.points == 7 and cfg.tasks[0].demonstrations == 3


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[study]\ntitel = 'x'\n[[tasks]]\nid='lavaworld-v0'", r"study\.titel: unknown key"),
        ("", r"tasks: a study needs at least one"),
        ("[[tasks]]\nid = 'lavaworl-v0'", r"tasks\[0\]\.id: unknown task 'lavaworl-v0'"),
        ("[[tasks]]\nid='lavaworld-v0'\ndemonstrations = 0", r"tasks\[0\]\.demonstrations"),
        ("[[tasks]]\nid='lavaworld-v0'\nparams = {horizon = 1}", r"tasks\[0\]\.params: horizon"),
        ("[[tasks]]\nid='cartpole-v0'", r"tasks\[0\]\.id: .*discrete"),
        ("[[tasks]]\nid='lavaworld-v0'\ndemonstrations=2\ncontexts=[[0.5, 0.5]]", r"contexts"),
        ("[[tasks]]\nid='lavaworld-v0'\n[learners]\nnames=['ours','ideal']", r"simulated person"),
        ("[[tasks]]\nid='lavaworld-v0'\n[learners]\nnames=['ours','ours']", r"distinct"),
        ("[[tasks]]\nid='lavaworld-v0'\n[questionnaire]\ncomments='yes'", r"comments"),
        ("[study]\nrationality = -1\n[[tasks]]\nid='lavaworld-v0'", r"study\.rationality"),
    ],
)
def test_bad_study_files_name_the_key(text, match):
    with pytest.raises(ConfigError, match=match):
        loads_study(text, source="s.toml")


def test_cli_check_and_bad_file(tmp_path, capsys):
    from choiceset.cli import main

    with pytest.raises(SystemExit) as ok:
        main(["study", "check", str(STUDY), "--participants", "0"])  # simulation: test_study_check
    assert ok.value.code == 0
    assert "ok: 1 task(s)" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text("[[tasks]]\nid = 'nope'\n")
    with pytest.raises(SystemExit) as exc:
        main(["study", "check", str(bad)])
    assert exc.value.code == 2
    assert "unknown task 'nope'" in capsys.readouterr().err


# ------------------------------------------------------------------------- counterbalancing
def test_permutation_table_balances_positions():
    table = permutation_table(3)
    assert len(table) == 6 and len(set(table)) == 6
    orders = [assigned_order(n, 3) for n in range(12)]
    for pos, learner in itertools.product(range(3), range(3)):
        assert sum(o[pos] == learner for o in orders) == 4
    with pytest.raises(ConfigError):
        assigned_order(-1, 3)


# ------------------------------------------------------------------------- store
def test_db_migrates_and_refuses_other_studies(tmp_path):
    path = tmp_path / "db.sqlite"
    StudyDB(path, "a" * 64).close()
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()
    StudyDB(path, "a" * 64).close()  # reopening the same study is fine
    with pytest.raises(ConfigError, match="another study"):
        StudyDB(path, "b" * 64)
    conn = sqlite3.connect(path)
    conn.execute(f"PRAGMA user_version={SCHEMA_VERSION + 1}")
    conn.close()
    with pytest.raises(ConfigError, match="newer"):
        StudyDB(path, "a" * 64)
    (tmp_path / "junk.sqlite").write_bytes(b"not a database at all" * 100)
    with pytest.raises(ConfigError, match="not a study database"):
        StudyDB(tmp_path / "junk.sqlite", "a" * 64)


# ------------------------------------------------------------------------- API
def _consent(client):
    r = client.post("/api/consent", json={"agree": True})
    assert r.status_code == 200, r.text
    return r.json()


def _inputs(value=0.05, t=20):
    return [[value, -value]] * t


def test_bad_input_is_a_clear_4xx(app):
    c = page(app)
    assert c.get("/api/state").json() == {"participant": None, "state": None}
    assert c.post("/api/consent", json={"agree": False}).status_code == 422
    _consent(c)
    post = lambda body: c.post("/api/tasks/0/demonstrations", json=body)  # noqa: E731
    cases = {
        "short": ({"index": 0, "inputs": _inputs(t=5)}, 422, "shape (20, 2)"),
        "3-D": ({"index": 0, "inputs": [[0.0, 0.0, 0.0]] * 20}, 422, "shape"),
        "out of bounds": ({"index": 0, "inputs": _inputs(0.5)}, 422, "bounds"),
        "extra key": ({"index": 0, "inputs": _inputs(), "who": "P1"}, 422, "extra"),
        "wrong index": ({"index": 1, "inputs": _inputs()}, 409, "not expecting"),
        "index too big": ({"index": 3, "inputs": _inputs()}, 422, "3 demonstrations"),
        "strings": ({"index": 0, "inputs": [["a", "b"]] * 20}, 422, "float"),
    }
    for name, (body, code, text) in cases.items():
        r = post(body)
        assert r.status_code == code and text in r.text, (name, r.status_code, r.text)
    r = c.post(
        "/api/tasks/0/demonstrations",
        content=b'{"index": 0, "inputs": [[NaN, 0]' + b", [0, 0]" * 19 + b"]}",
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 422
    assert (
        c.post("/api/tasks/7/demonstrations", json={"index": 0, "inputs": _inputs()}).status_code
        == 404
    )
    big = b'{"index": 0, "inputs": [' + b"[0.0, 0.0]," * (MAX_BODY_BYTES // 10) + b"[0, 0]]}"
    r = c.post(
        "/api/tasks/0/demonstrations", content=big, headers={"Content-Type": "application/json"}
    )
    assert r.status_code == 413
    assert c.get("/api/tasks/0/scene", params={"demo": 9}).status_code == 404
    assert c.get("/api/tasks/0/scene").status_code == 422
    assert c.get("/api/tasks/0/learned").status_code == 409  # demonstrations not recorded yet
    r = c.post("/api/tasks/0/answers", json={"position": 0, "responses": {"Learned": 3}})
    assert r.status_code == 422 and "exactly the scales" in r.text
    state = c.get("/api/state").json()["state"]
    assert state["phase"] == "demo" and state["demo"] == 0  # nothing was stored


def test_participants_are_isolated_and_experimenter_is_protected(app, server):
    a, b = page(app), page(app)
    pa, pb = _consent(a)["participant"], _consent(b)["participant"]
    assert pa != pb
    ra = a.post("/api/tasks/0/demonstrations", json={"index": 0, "inputs": _inputs(0.05)})
    assert ra.status_code == 200
    assert b.get("/api/state").json()["state"]["demo"] == 0  # b's session is untouched
    rb = b.post("/api/tasks/0/demonstrations", json={"index": 0, "inputs": _inputs(-0.05)})
    assert rb.status_code == 200
    assert server.db.demonstrations(pa)[0]["inputs"] == _inputs(0.05)
    assert server.db.demonstrations(pb)[0]["inputs"] == _inputs(-0.05)
    # a retry of the same demonstration is answered, a different one refused
    again = a.post("/api/tasks/0/demonstrations", json={"index": 0, "inputs": _inputs(0.05)})
    assert again.status_code == 200
    other = a.post("/api/tasks/0/demonstrations", json={"index": 0, "inputs": _inputs(0.01)})
    assert other.status_code == 409
    # consenting again keeps the session
    assert _consent(a)["participant"] == pa
    # a forged cookie is no session; participants cannot reach experimenter endpoints
    forged = page(app, cookies={"cs_participant": "x" * 40})
    assert forged.get("/api/state").json()["state"] is None
    assert forged.get("/api/tasks/0/learned").status_code == 401
    for url in (
        "/api/experimenter/progress",
        f"/api/experimenter/participants/{pa}",
        "/api/experimenter/stats",
        "/api/experimenter/export/answers.csv",
    ):
        assert a.get(url).status_code == 401
        assert a.get(url, headers={"Authorization": "Bearer wrong"}).status_code == 401
        assert a.get(url, headers=AUTH).status_code == 200
    assert a.get("/experimenter").status_code == 401


def test_login_link_works_once(app, server):
    code = server.new_login_code()
    c = page(app)
    r = c.get(f"/experimenter/login?code={code}", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == "/experimenter"
    assert code not in r.headers["location"]
    assert c.get("/api/experimenter/progress").status_code == 200  # the cookie
    assert page(app).get(f"/experimenter/login?code={code}").status_code == 403


def test_full_session_export_and_statistics(app, server, tmp_path):
    runs = []
    for n in range(3):
        with page(app) as c:
            runs.append(run_participant(c, n, poll_s=0.01))
    c = page(app)
    zipped = c.get("/api/experimenter/export/study.zip", headers=AUTH)
    assert zipped.status_code == 200
    with zipfile.ZipFile(io.BytesIO(zipped.content)) as zf:
        names = set(zf.namelist())
        zf.extractall(tmp_path / "export")
    assert {"answers.csv", "answers.parquet", "statistics.json", "ratings.png"} <= names
    for r in runs:
        f = load_demonstrations(
            tmp_path / "export" / "demonstrations" / f"{r.participant}_task0.npz"
        )
        assert f.task_id == "lavaworld-v0" and f.info["participant"] == r.participant
        np.testing.assert_array_equal(
            np.stack([d.inputs for d in f.demos]), np.asarray([r.inputs[(0, k)] for k in range(3)])
        )
        # the stored states are the task model's rollout of the inputs
        from choiceset.tasks import make

        m = make("lavaworld-v0").model
        for d in f.demos:
            np.testing.assert_allclose(d.states, m.rollout(d.inputs[None], d.context)[0])
    answers = pd.read_parquet(tmp_path / "export" / "answers.parquet")
    assert len(answers) == 3 * 3 * 5 and answers["value"].between(1, 7).all()
    st = c.get("/api/experimenter/stats", headers=AUTH).json()
    assert st["scales"]["Prefer"]["n"] == 3 and len(st["scales"]["Prefer"]["pairwise"]) == 3
    assert c.get("/api/experimenter/figure.svg", headers=AUTH).text.lstrip().startswith("<?xml")


# ------------------------------------------------------------------------- statistics
def _long(table: np.ndarray, learners, ids) -> pd.DataFrame:
    rows = [
        {"participant": ids[i], "learner": learners[j], "scale": "Prefer", "value": table[i, j]}
        for i in range(table.shape[0])
        for j in range(table.shape[1])
    ]
    return pd.DataFrame(rows)


def test_statistics_against_known_answers():
    rng = np.random.default_rng(0)
    n, learners = 10, ["BIRL", "Noise", "Ours"]
    y = np.clip(np.round(rng.normal([3.0, 3.5, 5.5], 1.2, size=(n, 3))), 1, 7)
    ids = [f"P{i:02d}" for i in range(n)]
    out = analyse(_long(y, learners, ids), learners, ["Prefer"])["scales"]["Prefer"]
    # repeated-measures ANOVA by hand
    grand = y.mean()
    ss_cond = n * np.sum((y.mean(0) - grand) ** 2)
    ss_subj = 3 * np.sum((y.mean(1) - grand) ** 2)
    ss_err = np.sum((y - grand) ** 2) - ss_cond - ss_subj
    f = (ss_cond / 2) / (ss_err / (2 * (n - 1)))
    assert out["rm_anova"]["F"] == pytest.approx(f, rel=1e-10)
    assert out["rm_anova"]["p_unc"] == pytest.approx(stats.f.sf(f, 2, 2 * (n - 1)), rel=1e-8)
    from choiceset.study._stats import _rm_anova_uncorrected  # the fallback agrees

    by_hand = _rm_anova_uncorrected(y)
    for key in ("F", "p_unc", "ng2"):
        assert by_hand[key] == pytest.approx(out["rm_anova"][key], rel=1e-8)
    assert out["friedman"]["p_unc"] == pytest.approx(stats.friedmanchisquare(*y.T).pvalue, rel=1e-8)
    # post hoc: paired t-tests and Holm by hand
    pairs = list(itertools.combinations(range(3), 2))
    p = np.array([stats.ttest_rel(y[:, a], y[:, b]).pvalue for a, b in pairs])
    order = np.argsort(p)
    holm = np.maximum.accumulate(np.minimum(1, (3 - np.arange(3)) * p[order]))
    want = np.empty(3)
    want[order] = holm
    got = [r["p_t_holm"] for r in out["pairwise"]]
    np.testing.assert_allclose(got, want, rtol=1e-10)
    d = y[:, 0] - y[:, 2]
    assert out["pairwise"][1]["d_z"] == pytest.approx(d.mean() / d.std(ddof=1))
    assert out["descriptives"]["Ours"]["se"] == pytest.approx(y[:, 2].std(ddof=1) / np.sqrt(n))


def test_statistics_pair_by_participant_id_not_row_order():
    rng = np.random.default_rng(1)
    y = np.clip(np.round(rng.normal([3.0, 5.0], 1.0, size=(8, 2)) + rng.normal(0, 2, (8, 1))), 1, 7)
    ids = [f"P{i}" for i in range(8)]
    df = _long(y, ["A", "B"], ids)
    shuffled = df.sample(frac=1.0, random_state=0).reset_index(drop=True)
    a = analyse(df, ["A", "B"], ["Prefer"])["scales"]["Prefer"]["pairwise"][0]
    b = analyse(shuffled, ["A", "B"], ["Prefer"])["scales"]["Prefer"]["pairwise"][0]
    assert a["p_t"] == pytest.approx(stats.ttest_rel(y[:, 0], y[:, 1]).pvalue, rel=1e-10)
    assert b["p_t"] == pytest.approx(a["p_t"], rel=1e-12)
    assert a["p_t"] != pytest.approx(stats.ttest_ind(y[:, 0], y[:, 1]).pvalue, rel=1e-3)


def test_statistics_incomplete_and_constant_data_give_no_nan():
    df = pd.DataFrame(
        {
            "participant": ["a", "a", "b", "b", "c"],
            "learner": ["X", "Y", "X", "Y", "X"],
            "scale": "Prefer",
            "value": [4, 4, 4, 4, 2],
        }
    )
    out = analyse(df, ["X", "Y"], ["Prefer"])["scales"]["Prefer"]
    assert out["n"] == 2  # c rated only X
    flat = str(out)
    assert "nan" not in flat.lower()


def test_scene_dynamics_and_preview_match_the_model(app):
    from choiceset.tasks import make

    c = page(app)
    _consent(c)
    scene = c.get("/api/tasks/0/scene", params={"demo": 1}).json()
    assert scene["renderer"] == "lavaworld" and scene["horizon"] == 20
    model = make("lavaworld-v0").model
    u = np.random.default_rng(0).uniform(-0.2, 0.2, size=(20, 2))
    ctx = np.asarray(scene["context"])
    want = model.rollout(u[None], ctx)[0]
    g, c0 = np.asarray(scene["dynamics"]["G"]), np.asarray(scene["dynamics"]["c0"])
    np.testing.assert_allclose((g @ u.reshape(-1) + c0).reshape(21, 2), want, atol=1e-12)
    # the server preview of a prefix: the first t + 1 states (causal dynamics)
    r = c.post("/api/tasks/0/preview", params={"demo": 1}, json={"inputs": u[:7].tolist()})
    np.testing.assert_allclose(np.asarray(r.json()["states"]), want[:8], atol=1e-12)
    too_long = c.post("/api/tasks/0/preview", json={"inputs": [[0.0, 0.0]] * 21})
    assert too_long.status_code == 422 and "at most 20" in too_long.text


PLUGIN_STUDY = Path(__file__).parent / "study_plugin" / "study.toml"


def test_plugin_task_renderer_and_server_preview(tmp_path):
    cfg = load_study(PLUGIN_STUDY)
    assert [t.id for t in cfg.tasks] == ["lavaworld-v0", "toy-tanh-v0"]
    server = StudyServer(cfg, tmp_path / "p.sqlite", TOKEN)
    try:
        c = page(create_app(server))
        assert c.get("/api/study").json()["renderers"] == ["/plugins/renderer0.js"]
        js = c.get("/plugins/renderer0.js")
        assert js.status_code == 200 and 'Renderers.register("toy-"' in js.text
        assert c.get("/plugins/renderer1.js").status_code == 404
        _consent(c)
        scene = c.get("/api/tasks/1/scene", params={"demo": 0}).json()
        assert scene["renderer"] == "generic" and scene["dynamics"] == {"kind": "server"}
        (x0, x1), (y0, y1) = scene["bounds"]
        assert x1 - x0 > 6 * np.tanh(1.0) and y1 - y0 > 6 * np.tanh(1.0)  # the corners' reach
        empty = c.post("/api/tasks/1/preview", json={"inputs": []})
        assert empty.json()["states"] == [scene["context"]]
        two = c.post("/api/tasks/1/preview", json={"inputs": [[1.0, -1.0], [0.5, 0.0]]}).json()
        steps = np.diff(np.asarray(two["states"]), axis=0)
        np.testing.assert_allclose(steps, np.tanh([[1.0, -1.0], [0.5, 0.0]]), atol=1e-12)
        # two scripted participants: pooled statistics (mean over tasks) and per task
        for n in range(2):
            with page(create_app(server)) as pc:
                assert run_participant(pc, n, poll_s=0.01).final_phase == "done"
        st = c.get("/api/experimenter/stats", headers=AUTH).json()
        assert [b["task_id"] for b in st["by_task"]] == ["lavaworld-v0", "toy-tanh-v0"]
        a = pd.DataFrame(server.db.answers())
        a = a[a["scale"] == "Deploy"]
        mean = a.groupby(["participant", "learner"])["value"].mean().groupby("learner").mean()
        assert st["scales"]["Deploy"]["descriptives"]["Ours"]["mean"] == pytest.approx(mean["ours"])
        t1 = a[a["task"] == 1].groupby("learner")["value"].mean()
        by1 = st["by_task"][1]["scales"]["Deploy"]["descriptives"]
        assert by1["Noise"]["mean"] == pytest.approx(t1["noise"])
    finally:
        server.close()


@pytest.mark.parametrize(
    ("study", "match"),
    [
        ("[study]\nplugins = ['missing.py']", r"study\.plugins\[0\]: no such file"),
        ("[study]\nplugins = ['no_such_module_xyz']", r"study\.plugins: cannot import"),
        ("[study]\nrenderers = ['toy.css']", r"study\.renderers\[0\]: must be a \.js file"),
        ("[study]\nrenderers = ['nope.js']", r"study\.renderers\[0\]: no such file"),
    ],
)
def test_bad_plugins_name_the_key(study, match):
    text = study + "\n[[tasks]]\nid = 'lavaworld-v0'\n"
    with pytest.raises(ConfigError, match=match):
        loads_study(text, source="s.toml", base_dir=PLUGIN_STUDY.parent)


def test_withdraw_deletes_a_participant_and_enrolment_continues(app, server):
    a, b = page(app), page(app)
    pa = _consent(a)["participant"]
    pb = _consent(b)["participant"]
    a.post("/api/tasks/0/demonstrations", json={"index": 0, "inputs": _inputs()})
    _drained(server, len(server.config.learners), 1)  # its alternatives, prefetched
    # a participant has no experimenter session, so no CSRF token for it: refused first
    assert a.post(f"/api/experimenter/participants/{pa}/withdraw").status_code == 403
    r = a.post(f"/api/experimenter/participants/{pa}/withdraw", headers=AUTH)
    assert r.status_code == 200 and r.json()["deleted_rows"] == 3  # participant, demo, attempt
    assert not server._memos  # nothing derived from their demonstrations is kept
    assert server.db.participant(pa) is None and server.db.demonstrations(pa) == []
    assert a.get("/api/state").json()["state"] is None  # the session ended
    assert server.db.participant(pb) is not None
    c = page(app)
    _consent(c)
    assert sorted(p["seq"] for p in server.db.participants()) == [1, 2]  # numbers never reused
    assert a.post("/api/experimenter/participants/nobody/withdraw", headers=AUTH).status_code == 404


def _drained(server, memos: int, per_memo: int, timeout: float = 60.0) -> None:
    """Wait until the server's queue is empty and its prefetch memos are as expected."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with server._lock:
            sizes = [len(m) for m in server._memos.values()]
        if not server._queue and len(sizes) == memos and all(s == per_memo for s in sizes):
            return
        time.sleep(0.02)
    raise AssertionError(f"prefetch did not finish: {server._memos.keys()}")


def test_alternatives_prefetched_between_demonstrations_give_the_same_rows(
    app, server, monkeypatch
):
    """Each recorded demonstration but the last queues every learner's alternatives; the job
    after the last one computes only that one's and stores the rows a fresh learning of the
    same demonstrations gives (bit for bit)."""
    given: list[int] = []
    learn_one = server.runtime.learn_one

    def spy(task, seq, position, j, demos, memo=None):
        given.append(-1 if memo is None else len(memo))
        return learn_one(task, seq, position, j, demos, memo)

    monkeypatch.setattr(server.runtime, "learn_one", spy)
    n_learners = len(server.config.learners)
    with page(app) as c:
        run = None
        for k in (1, 2):  # stop before demonstration k, once the prefetch of the others is in
            run = run_participant(
                c, 0, run=run, stop_after=lambda st, k=k: st["phase"] == "demo" and st["demo"] == k
            )
            _drained(server, n_learners, k)
        run = run_participant(c, 0, run=run, poll_s=0.01)
    assert run.final_phase == "done"
    assert given == [2] * n_learners  # two of the three demonstrations' alternatives kept
    assert not server._memos  # handed to the job, then dropped
    pid = run.participant
    p = server.db.participant(pid)
    stored = server.db.learned(pid, 0)
    demos = server.db.demonstrations(pid, 0)
    fresh, _ = StudyRuntime(server.config).learn(0, p["seq"], p["learner_order"], demos)
    assert [r["probs"] for r in stored] == [r["probs"] for r in fresh]
    assert [r["replays"] for r in stored] == [json.loads(json.dumps(r["replays"])) for r in fresh]
