"""The study kit's replay check (indistinguishable robots), short names, the study template and
``choiceset study analyse`` on any ratings table."""

from __future__ import annotations

import json
import os
import sqlite3
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from choiceset import ConfigError
from choiceset.study import example_study, load_study, loads_study, resolve_study
from choiceset.study._app import StudyServer, create_app
from choiceset.study._check import check_study, simulated_demonstrations
from choiceset.study._db import MIGRATIONS, SCHEMA_VERSION, StudyDB
from choiceset.study._export import export_study
from choiceset.study._runtime import StudyRuntime
from choiceset.study._simulate import act_as_page, run_participant
from choiceset.study._stats import analyse, analyse_file, format_statistics

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient


def page(app, **kw):
    """A client as the study's pages are: same origin (a served host), the CSRF token sent."""
    return act_as_page(TestClient(app, base_url="http://127.0.0.1:8000", **kw))


STUDY = Path(__file__).parent / "study_quick.toml"
TOKEN = "t"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _study(replay: str) -> str:
    return STUDY.read_text() + f"\n[replay]\n{replay}\n"


# ------------------------------------------------------------------------- separation
def test_separation_is_the_largest_step_distance_over_the_view():
    rt = StudyRuntime(load_study(STUDY))
    model = rt.model(0)
    x = np.asarray(model.rollout(np.zeros((1, model.horizon, 2)), rt.tasks[0].replay_contexts[0]))
    a = [{"states": x[0].tolist()}]
    shifted = x[0].copy()
    shifted[5, :2] += [0.03, 0.04]  # one step 0.05 away
    b = [{"states": shifted.tolist()}]
    extent = rt.extent(0, 0)
    assert extent == pytest.approx(1.5)  # Lavaworld's view is 1.5 wide
    assert rt.separation(0, a, a) == 0.0
    assert rt.separation(0, a, b) == pytest.approx(0.05 / extent)


def test_learn_reports_the_check_and_is_pure():
    cfg = load_study(STUDY)
    rt = StudyRuntime(cfg)
    demos = simulated_demonstrations(rt, 0, 1, seed=0)
    rows, check = rt.learn(0, 1, [2, 0, 1], demos)
    rows2, check2 = rt.learn(0, 1, [2, 0, 1], demos)
    assert rows2[0]["replays"] == rows[0]["replays"] and check2 == check
    assert [r["learner"] for r in rows] == ["ours", "birl", "noise"]
    assert len(check["pairs"]) == 3 and check["threshold"] == 0.02
    for q in check["pairs"]:
        a, b = (rows[p] for p in q["positions"])
        assert q["distance"] == pytest.approx(rt.separation(0, a["replays"], b["replays"]))
        assert q["indistinguishable"] == (q["distance"] < 0.02)
    assert all(r["plan"] == {"source": "mean", "weights": r["weights"]} for r in rows)
    assert check["action"] == "show" and check["redraws"] == 0 and not check["excluded"]


def test_redraw_replans_from_posterior_draws_and_records_them():
    # threshold 1: every pair is indistinguishable, so every redraw is spent and recorded
    cfg = loads_study(_study('on_indistinguishable = "redraw"\nthreshold = 1.0\nredraws = 3'))
    rt = StudyRuntime(cfg)
    demos = simulated_demonstrations(rt, 0, 0, seed=0)
    rows, check = rt.learn(0, 0, [0, 1, 2], demos)
    assert check["redraws"] == 3 and check["indistinguishable"] and not check["excluded"]
    hyp = np.asarray(rt.model(0).hypotheses)
    for r in rows:
        assert r["plan"]["source"] == "draw" and r["plan"]["draw"] == 3
        assert r["plan"]["weights"] == hyp[r["plan"]["hypothesis"]].tolist()
        assert r["probs"][r["plan"]["hypothesis"]] > 0  # a draw from the posterior


def test_draw_posterior_plans_for_a_seeded_posterior_draw():
    cfg = loads_study(_study('posterior = "draw"'))
    rt = StudyRuntime(cfg)
    demos = simulated_demonstrations(rt, 0, 0, seed=0)
    rows, _ = rt.learn(0, 0, [0, 1, 2], demos)
    again, _ = rt.learn(0, 0, [0, 1, 2], demos)
    assert [r["plan"] for r in rows] == [r["plan"] for r in again]
    assert all(r["plan"]["source"] == "draw" and r["plan"]["draw"] == 0 for r in rows)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('posterior = "median"', r"replay\.posterior: must be one of"),
        ('on_indistinguishable = "hide"', r"replay\.on_indistinguishable"),
        ("threshold = -1", r"replay\.threshold"),
        ("redraws = 0", r"replay\.redraws"),
        ("colour = 1", r"replay\.colour: unknown key"),
    ],
)
def test_bad_replay_keys_name_the_key(text, match):
    with pytest.raises(ConfigError, match=match):
        loads_study(_study(text), source="s.toml")


def test_hypothesis_separations_are_the_replay_check_of_their_optima():
    from choiceset.study._check import hypothesis_separations

    rt = StudyRuntime(load_study(STUDY))
    h = hypothesis_separations(rt, 0)
    hyp = np.asarray(rt.model(0).hypotheses)
    assert len(h["pairs"]) == len(hyp) * (len(hyp) - 1) // 2
    q = h["pairs"][0]
    a, b = (rt._plan(0, hyp[k]) for k in q["hypotheses"])
    assert q["distance"] == rt.separation(0, a, b) and h["min"] <= q["distance"] <= h["max"]


def test_check_study_reports_shares_over_simulated_participants():
    cfg = load_study(STUDY)
    lines: list[str] = []
    rep = check_study(cfg, 4, seed=1, echo=lines.append)
    assert rep["participants"] == 4 and len(rep["tasks"]) == 1 and len(lines) == 1
    assert rep["tasks"][0]["hypotheses"]["max"] > 0
    t = rep["tasks"][0]
    assert 0.0 <= t["distinguishable_share"] <= 1.0
    assert [p["learners"] for p in t["pairs"]] == [
        ["birl", "noise"],
        ["birl", "ours"],
        ["noise", "ours"],
    ]
    again = check_study(cfg, 4, seed=1)  # seeded: the same report
    assert [p["median_distance"] for p in again["tasks"][0]["pairs"]] == [
        p["median_distance"] for p in t["pairs"]
    ]
    with pytest.raises(ConfigError, match="participants must be"):
        check_study(cfg, 0)


def test_exclude_flags_live_leaves_the_participant_out_and_exports_it(tmp_path):
    cfg = loads_study(_study('on_indistinguishable = "exclude"\nthreshold = 1.0'))
    server = StudyServer(cfg, tmp_path / "s.sqlite", TOKEN)
    try:
        app = create_app(server)
        clients = [page(app) for _ in range(3)]
        for n, c in enumerate(clients):
            run_participant(c, n)
        prog = clients[0].get("/api/experimenter/progress", headers=AUTH).json()
        assert prog["replay"]["on_indistinguishable"] == "exclude"
        for row in prog["participants"]:
            assert row["excluded"] and len(row["indistinguishable"]) == 3
            assert {frozenset(q["labels"]) for q in row["indistinguishable"]} == {
                frozenset(("BIRL", "Noise")),
                frozenset(("BIRL", "Ours")),
                frozenset(("Noise", "Ours")),
            }
        st = clients[0].get("/api/experimenter/stats", headers=AUTH).json()
        assert len(st["excluded"]) == 3 and st["scales"]["Learned"]["n"] == 0
        files = export_study(server.db, cfg, tmp_path / "out")
        names = {Path(f).name for f in files}
        assert {"checks.csv", "attempts.csv", "participants.csv"} <= names
        parts = pd.read_csv(tmp_path / "out" / "participants.csv")
        assert parts["excluded"].all() and parts["indistinguishable"].all()
        checks = pd.read_csv(tmp_path / "out" / "checks.csv")
        assert len(checks) == 9 and (checks["action"] == "exclude").all()
        att = pd.read_csv(tmp_path / "out" / "attempts.csv")
        assert len(att) == 9 and att["used"].all()
    finally:
        server.close()


def test_show_keeps_everyone_in_the_statistics(tmp_path):
    cfg = loads_study(_study("threshold = 1.0"))
    server = StudyServer(cfg, tmp_path / "s.sqlite", TOKEN)
    try:
        app = create_app(server)
        for n in range(3):
            run_participant(page(app), n)
        c = page(app)
        rows = c.get("/api/experimenter/progress", headers=AUTH).json()["participants"]
        assert all(r["indistinguishable"] and not r["excluded"] for r in rows)
        st = c.get("/api/experimenter/stats", headers=AUTH).json()
        assert st["excluded"] == [] and st["scales"]["Learned"]["n"] == 3
        pid = rows[0]["participant"]
        d = c.get(f"/api/experimenter/participants/{pid}", headers=AUTH).json()
        assert len(d["checks"]) == 1 and d["checks"][0]["action"] == "show"
    finally:
        server.close()


def test_a_version_1_database_migrates(tmp_path):
    path = tmp_path / "old.sqlite"
    conn = sqlite3.connect(path)
    conn.executescript(f"BEGIN; {MIGRATIONS[0]} PRAGMA user_version=1; COMMIT;")
    conn.execute("INSERT INTO meta VALUES ('fingerprint', 'f')")
    conn.execute("INSERT INTO participants VALUES ('P1', 0, 'h', '[0, 1]', 0, NULL, '')")
    conn.execute("INSERT INTO demonstrations VALUES ('P1', 0, 0, '[]', '[]', '[]', 'gamepad', 1)")
    conn.execute("INSERT INTO learned VALUES ('P1', 0, 'ours', 0, '[1]', '[1]', '[]', 0.1, 1)")
    conn.commit()
    conn.close()
    db = StudyDB(path, "f")
    try:
        assert db.query("PRAGMA user_version")[0][0] == SCHEMA_VERSION == 2
        assert db.learned()[0]["plan"] == {"source": "mean"}
        assert db.demonstrations()[0]["attempt"] == 0 and db.checks() == []
    finally:
        db.close()


# ------------------------------------------------------------------------- short names
def test_short_names_resolve_to_the_shipped_studies(tmp_path, monkeypatch):
    assert resolve_study("lavaworld") == example_study("lavaworld")
    assert resolve_study("arm") == example_study("arm")
    monkeypatch.chdir(tmp_path)  # as the docs wrote it, from anywhere
    assert resolve_study("examples/lavaworld.toml") == example_study("lavaworld")
    mine = tmp_path / "lavaworld"
    mine.write_text("x")  # an existing file wins
    assert resolve_study("lavaworld") == "lavaworld"
    with pytest.raises(ConfigError, match=r"'lava': no such file .*shipped: arm, lavaworld"):
        resolve_study("lava")


def test_cli_check_by_short_name_and_errors(capsys):
    from choiceset.cli import main

    with pytest.raises(SystemExit) as e:
        main(["study", "check", "lavaworld", "--participants", "0"])
    out = capsys.readouterr().out
    assert e.value.code in (0, None) and "ok: 1 task(s)" in out
    assert "optima of its 6 hypotheses in the replay contexts are 0.040 to 0.223" in out
    with pytest.raises(SystemExit) as e:
        main(["study", "check", "nope"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "no shipped study of that name" in err
    assert len(err.strip().splitlines()) == 1


def test_cli_check_simulates_and_writes_json(tmp_path, capsys):
    from choiceset.cli import main

    out = tmp_path / "check.json"
    with pytest.raises(SystemExit) as e:
        main(["study", "check", str(STUDY), "--participants", "2", "--json", str(out)])
    text = capsys.readouterr().out
    assert e.value.code in (0, None) and "2 simulated participants" in text
    rep = json.loads(out.read_text())
    assert rep["participants"] == 2 and "distinguishable_share" in rep


# ------------------------------------------------------------------------- template
def test_study_new_writes_a_commented_valid_study(tmp_path, capsys):
    from choiceset.cli import main

    path = tmp_path / "mine.toml"
    with pytest.raises(SystemExit) as e:
        main(["study", "new", str(path)])
    assert e.value.code in (0, None) and path.is_file()
    text = path.read_text()
    assert text.count("#") > 20 and "on_indistinguishable" in text and "redos" in text
    cfg = load_study(path)
    assert cfg.tasks[0].id == "lavaworld-v0" and cfg.tasks[0].redos == 1
    assert cfg.tasks[0].practice
    with pytest.raises(SystemExit) as e:
        main(["study", "new", str(path)])
    assert e.value.code == 2 and "exists" in capsys.readouterr().err
    arm = tmp_path / "arm.toml"
    main_args = ["study", "new", str(arm), "--task", "arm-coupling-v0"]
    with pytest.raises(SystemExit):
        main(main_args)
    assert load_study(arm).tasks[0].step_ms == 100
    with pytest.raises(SystemExit) as e:
        main(["study", "new", str(tmp_path / "x.toml"), "--task", "nope"])
    assert e.value.code == 2


# ------------------------------------------------------------------------- analyse
def _ratings(n: int = 6, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(n):
        for j, cond in enumerate(["A", "B", "C"]):
            for scale in ("Learned", "Prefer"):
                score = int(np.clip(round(3 + j + rng.normal(0, 1)), 1, 7))
                rows.append(
                    {"participant": f"p{p}", "condition": cond, "scale": scale, "score": score}
                )
    return pd.DataFrame(rows)


def test_analyse_file_equals_analyse_on_the_table(tmp_path):
    df = _ratings()
    path = tmp_path / "r.csv"
    df.sample(frac=1.0, random_state=0).to_csv(path, index=False)  # row order never matters
    stats, text, fig = analyse_file(path, figure_out=tmp_path / "f.png")
    want = analyse(
        df.rename(columns={"condition": "learner", "score": "value"}),
        ["A", "B", "C"],
        ["Learned", "Prefer"],
    )
    assert stats["scales"] == want["scales"]
    assert fig is not None and fig.stat().st_size > 1000
    assert "RM-ANOVA F(2, 10)" in text and "Friedman Q(2)" in text and "Kendall's W" in text
    assert "Mauchly W" in text and "A-B" in text


def test_small_samples_still_show_every_statistic_that_ran():
    df = _ratings(n=2).rename(columns={"condition": "learner", "score": "value"})
    st = analyse(df, ["A", "B", "C"], ["Learned"])
    sc = st["scales"]["Learned"]
    assert sc["pairwise"] and sc["friedman"]["Q"] is not None
    text = format_statistics(st)
    assert "Friedman" in text and "pair" in text and "RM-ANOVA" in text


def test_cli_analyse_and_its_errors(tmp_path, capsys):
    from choiceset.cli import main

    path = tmp_path / "r.csv"
    _ratings().to_csv(path, index=False)
    out = tmp_path / "s.json"
    with pytest.raises(SystemExit) as e:
        main(["study", "analyse", str(path), "--json", str(out), "--conditions", "C,B,A"])
    assert e.value.code in (0, None) and "conditions: C, B, A" in capsys.readouterr().out
    assert json.loads(out.read_text())["learners"] == ["C", "B", "A"]
    bad = tmp_path / "bad.csv"
    bad.write_text("participant,condition,score\np1,A,3\n")
    for args, msg in [
        ([str(bad)], "no column 'scale'"),
        ([str(tmp_path / "none.csv")], "no such file"),
        ([str(path), "--conditions", "A,Z"], "no condition 'Z'"),
    ]:
        with pytest.raises(SystemExit) as e:
            main(["study", "analyse", *args])
        err = capsys.readouterr().err
        assert e.value.code == 2 and msg in err and len(err.strip().splitlines()) == 1
    nan = tmp_path / "nan.csv"
    nan.write_text("participant,condition,scale,score\np1,A,L,3\np1,B,L,x\n")
    with pytest.raises(SystemExit) as e:
        main(["study", "analyse", str(nan)])
    assert (
        e.value.code == 2 and "row 3: score 'x' is not a finite number" in capsys.readouterr().err
    )


# ------------------------------------------------------------------------- redo and practice
def _redo_server(tmp_path):
    text = STUDY.read_text().replace("step_ms = 10", "step_ms = 10\nredos = 2\npractice = true")
    return StudyServer(loads_study(text), tmp_path / "r.sqlite", TOKEN)


def _u(v: float) -> list[list[float]]:
    return [[v, -v]] * 20


def test_redo_stores_every_attempt_and_marks_the_kept_one(tmp_path):
    server = _redo_server(tmp_path)
    try:
        c = page(create_app(server))
        st = c.post("/api/consent", json={"agree": True}).json()["state"]
        assert (st["attempts"], st["redos"], st["redos_left"]) == (0, 2, 2)
        r0 = c.post("/api/tasks/0/attempts", json={"index": 0, "inputs": _u(0.1)}).json()
        assert r0["attempt"] == 0 and r0["redos_left"] == 2 and r0["state"]["demo"] == 0
        r1 = c.post("/api/tasks/0/attempts", json={"index": 0, "inputs": _u(0.05)}).json()
        assert r1["attempt"] == 1 and r1["state"]["redos_left"] == 1
        c.post("/api/tasks/0/attempts", json={"index": 0, "inputs": _u(0.0)})
        extra = c.post("/api/tasks/0/attempts", json={"index": 0, "inputs": _u(0.0)})
        assert extra.status_code == 409 and "no redos left" in extra.json()["detail"]
        new = c.post("/api/tasks/0/demonstrations", json={"index": 0, "inputs": _u(0.2)})
        assert new.status_code == 409 and "keep an attempt" in new.json()["detail"]
        both = c.post("/api/tasks/0/demonstrations", json={"index": 0})
        assert both.status_code == 422
        missing = c.post("/api/tasks/0/demonstrations", json={"index": 0, "attempt": 7})
        assert missing.status_code == 404
        kept = c.post("/api/tasks/0/demonstrations", json={"index": 0, "attempt": 1}).json()
        assert kept["state"]["demo"] == 1
        again = c.post("/api/tasks/0/demonstrations", json={"index": 0, "attempt": 1})
        assert again.status_code == 200  # an idempotent retry
        pid = c.get("/api/state").json()["participant"]
        demo = server.db.demonstrations(pid, 0)[0]
        assert demo["inputs"] == _u(0.05) and demo["attempt"] == 1
        att = server.db.attempts(pid, 0, 0)
        assert [a["used"] for a in att] == [False, True, False] and len(att) == 3
        # without a redo the run is kept at once (and stored as attempt 0 too)
        c.post("/api/tasks/0/demonstrations", json={"index": 1, "inputs": _u(0.1)})
        assert [a["used"] for a in server.db.attempts(pid, 0, 1)] == [True]
    finally:
        server.close()


def test_practice_is_never_recorded_and_the_study_says_its_length(tmp_path):
    server = _redo_server(tmp_path)
    try:
        c = page(create_app(server))
        info = c.get("/api/study").json()
        assert info["tasks"][0]["practice"] and info["tasks"][0]["redos"] == 2
        assert info["steps"] == 3 + 3 and info["minutes"] == server.runtime.minutes() >= 1
        c.post("/api/consent", json={"agree": True})
        sc = c.get("/api/tasks/0/scene", params={"practice": "true"}).json()
        ctx = server.runtime.tasks[0].practice_context
        assert sc["context"] == ctx.tolist()
        assert not any(np.array_equal(ctx, x) for x in server.runtime.tasks[0].contexts)
        pv = c.post("/api/tasks/0/preview?practice=true", json={"inputs": _u(0.1)[:5]}).json()
        want = server.runtime.rollout(0, np.asarray(_u(0.1)[:5]), ctx)
        np.testing.assert_array_equal(np.asarray(pv["states"]), want)
        bad = c.get("/api/tasks/0/scene", params={"practice": "true", "demo": 0})
        assert bad.status_code == 422
        assert server.db.attempts() == [] and server.db.demonstrations() == []
    finally:
        server.close()


def test_minutes_estimate_and_override():
    cfg = load_study(example_study("lavaworld"))
    est = StudyRuntime(cfg).minutes()
    assert 3 <= est <= 30 and est == int(est)
    fixed = loads_study(STUDY.read_text().replace("seed = 3", "seed = 3\nminutes = 12"))
    assert StudyRuntime(fixed).minutes() == 12.0


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (("seed = 3", "seed = 3\nrationality = 1e13"), "study.rationality"),
        (
            ("step_ms = 10", "step_ms = 10\ncontexts = [[1e308, 0.5], [0.5, 0.5], [0.4, 0.6]]"),
            "a simulated participant fails in task 0 (lavaworld-v0)",
        ),
        (("step_ms = 10", "step_ms = 10\nparams = { horizon = 100000000 }"), "params.horizon"),
    ],
    ids=["rationality", "contexts", "horizon"],
)
def test_check_fails_a_study_that_fails_its_participants(tmp_path, edit, message):
    """Out of process: one line and exit 2, before any simulated batch (and before allocating
    a 1e8-step horizon)."""
    import subprocess
    import sys

    study = tmp_path / "bad.toml"
    study.write_text(STUDY.read_text().replace(*edit, 1))
    src = str(Path(__file__).parents[1] / "src")
    r = subprocess.run(
        [sys.executable, "-m", "choiceset", "study", "check", str(study), "--participants", "0"],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": src},
    )
    out = (r.stdout + r.stderr).strip()
    assert r.returncode == 2, out
    assert len(out.splitlines()) == 1 and message in out, out
