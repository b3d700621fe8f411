"""The study server's learning schedule: the first robot is shown while the others learn, the
queue takes every participant's first robot first, the learned behaviours' long poll, and the
warm-up; none of it changes a learned number (bit for bit)."""

from __future__ import annotations

import threading
import warnings
from pathlib import Path

import pytest

from choiceset.study import load_study, loads_study
from choiceset.study._app import StudyServer, create_app
from choiceset.study._runtime import StudyRuntime
from choiceset.study._simulate import act_as_page, expected_inputs, run_participant

with warnings.catch_warnings():  # starlette's note on its httpx-based test client
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

STUDY = Path(__file__).parent / "study_quick.toml"
WAIT = 30.0  # a bound that only a broken server reaches; nothing here is timed


def _page(app):
    return act_as_page(TestClient(app, base_url="http://127.0.0.1:8000"))


def _demos(rt: StudyRuntime, number: int) -> list[dict]:
    out = []
    for k in range(rt.config.tasks[0].demonstrations):
        ctx = rt.tasks[0].contexts[k]
        u = rt.check_inputs(0, expected_inputs(number, 0, k, rt.scene(0, ctx)))
        out.append({"context": ctx.tolist(), "inputs": u.tolist(), "states": rt.rollout(0, u, ctx)})
    return out


def _same(rows_a: list[dict], rows_b: list[dict]) -> None:
    """Equal learned rows, bit for bit (the measured seconds aside)."""
    assert len(rows_a) == len(rows_b)
    for a, b in zip(rows_a, rows_b, strict=True):
        for k in ("learner", "position", "probs", "weights", "replays", "plan"):
            assert a[k] == b[k], k


def _gate(server: StudyServer, held: set[int]):
    """Make the server's learners at the positions in ``held`` wait for the returned event;
    the calls are recorded as (participant seq, position)."""
    release = threading.Event()
    calls: list[tuple[int, int]] = []
    real = server.runtime.learn_one

    def learn_one(task, seq, position, j, demos, memo=None):
        calls.append((seq, position))
        if position in held:
            assert release.wait(WAIT)
        return real(task, seq, position, j, demos, memo)

    server.runtime.learn_one = learn_one  # type: ignore[method-assign]
    return release, calls


def test_warm_up_leaves_the_learned_numbers_unchanged():
    cfg = load_study(STUDY)
    fresh, warmed = StudyRuntime(cfg), StudyRuntime(cfg)
    warmed.warm(0)
    for number in (0, 1):
        demos = _demos(fresh, number)
        a, check_a = fresh.learn(0, number, [2, 0, 1], demos)
        b, check_b = warmed.learn(0, number, [2, 0, 1], demos)
        _same(a, b)
        assert check_a == check_b


def test_the_served_rows_are_the_runtime_rows(tmp_path):
    """Learned one learner at a time by the server's queue (warmed up), the stored rows and
    checks are those of ``StudyRuntime.learn`` in a fresh interpreter state, bit for bit."""
    cfg = load_study(STUDY)
    server = StudyServer(cfg, tmp_path / "s.sqlite", "token", warm=True)
    try:
        app = create_app(server)
        runs = []
        for n in range(3):
            with _page(app) as c:
                runs.append(run_participant(c, n, poll_s=0.01))
        rt = StudyRuntime(cfg)
        for r in runs:
            assert r.final_phase == "done"
            p = server.db.participant(r.participant)
            rows, check = rt.learn(
                0, p["seq"], p["learner_order"], server.db.demonstrations(p["id"], 0)
            )
            _same(rows, server.db.learned(p["id"], 0))
            stored = server.db.checks(p["id"], 0)[0]
            assert {k: stored[k] for k in check} == check
    finally:
        server.close()


def test_the_first_robot_is_rated_while_the_others_learn(tmp_path):
    server = StudyServer(load_study(STUDY), tmp_path / "s.sqlite", "token")
    release, _ = _gate(server, held={1, 2})
    try:
        with _page(create_app(server)) as c:
            run = run_participant(c, 0, stop_after=lambda st: st["phase"] != "demo")
            got = c.get("/api/tasks/0/learned", params={"wait": WAIT}).json()
            assert got["status"] == "running"
            assert [b["position"] for b in got["behaviours"]] == [0]
            assert got["behaviours"][0]["replays"][0]["states"]
            st = c.get("/api/state").json()["state"]
            assert (st["phase"], st["position"]) == ("rate", 0)
            answer = {"position": 0, "responses": {s.name: 3 for s in server.config.scales}}
            assert c.post("/api/tasks/0/answers", json=answer).status_code == 200
            st = c.get("/api/state").json()["state"]
            assert (st["phase"], st["position"]) == ("learning", 1)
            early = {**answer, "position": 1}
            assert c.post("/api/tasks/0/answers", json=early).status_code == 409
            assert server.db.count_learned(run.participant, 0) == 0  # stored all together
            release.set()
            got = c.get("/api/tasks/0/learned", params={"wait": WAIT}).json()
            assert {b["position"] for b in got["behaviours"]} >= {0, 1}  # the next one, at least
            server._jobs[(run.participant, 0)].over.result(WAIT)
            got = c.get("/api/tasks/0/learned").json()
            assert got["status"] == "done" and len(got["behaviours"]) == 3
            assert server.db.count_learned(run.participant, 0) == 3
            assert c.get("/api/state").json()["state"]["position"] == 1
    finally:
        release.set()
        server.close()


def test_every_participants_first_robot_is_learned_first(tmp_path):
    server = StudyServer(load_study(STUDY), tmp_path / "s.sqlite", "token")
    release, calls = _gate(server, held={0})
    try:
        app = create_app(server)
        clients = [_page(app) for _ in range(3)]
        for n, c in enumerate(clients):  # the first holds the worker; the others queue
            run_participant(c, n, stop_after=lambda st: st["phase"] != "demo")
        seqs = [p["seq"] for p in server.db.participants()]
        release.set()
        for p in server.db.participants():
            server._jobs[(p["id"], 0)].over.result(WAIT)
        for c in clients:
            assert c.get("/api/tasks/0/learned").json()["status"] == "done"
            c.close()
        first, rest = calls[0], calls[1:]
        assert first[1] == 0
        assert [pos for _, pos in rest] == [0, 0, 1, 1, 1, 2, 2, 2]
        assert sorted(s for s, _ in calls) == sorted(seqs * 3)
    finally:
        release.set()
        server.close()


def test_with_redraws_the_robots_are_shown_once_all_are_learned(tmp_path):
    text = STUDY.read_text() + '\n[replay]\non_indistinguishable = "redraw"\n'
    server = StudyServer(loads_study(text), tmp_path / "s.sqlite", "token")
    assert not server.early_rows  # a redraw may re-plan any robot after the check
    release, _ = _gate(server, held={1})
    try:
        with _page(create_app(server)) as c:
            run_participant(c, 0, stop_after=lambda st: st["phase"] != "demo")
            got = c.get("/api/tasks/0/learned", params={"wait": 0.2}).json()
            assert got == {"status": "running"}
            assert c.get("/api/state").json()["state"]["phase"] == "learning"
            release.set()
            got = c.get("/api/tasks/0/learned", params={"wait": WAIT}).json()
            assert got["status"] == "done" and len(got["behaviours"]) == 3
    finally:
        release.set()
        server.close()


@pytest.mark.parametrize("wait", [-1, 31, "x"])
def test_bad_long_poll_waits_are_clear_422(tmp_path, wait):
    server = StudyServer(load_study(STUDY), tmp_path / "s.sqlite", "token")
    try:
        with _page(create_app(server)) as c:
            run_participant(c, 0, stop_after=lambda st: st["phase"] != "demo")
            r = c.get("/api/tasks/0/learned", params={"wait": wait})
            assert r.status_code == 422 and "wait" in r.text
    finally:
        server.close()
