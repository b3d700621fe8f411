"""A live ``choiceset study serve``: 20 concurrent participants, and a restart mid-session."""

from __future__ import annotations

import signal
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

from _study_server import start_server
from choiceset.study import load_study
from choiceset.study._app import StudyServer, create_app
from choiceset.study._simulate import ParticipantRun, act_as_page, run_participant

STUDY = Path(__file__).parent / "study_quick.toml"


def _check(get, run: ParticipantRun) -> None:
    """``get(path)``: an experimenter GET returning the JSON body."""
    data = get(f"/api/experimenter/participants/{run.participant}")
    demos = {(d["task"], d["idx"]): d["inputs"] for d in data["demonstrations"]}
    assert demos == dict(run.inputs)  # exact float64 round trip
    order = data["participant"]["learner_order"]
    got: dict = {}
    for a in data["answers"]:
        got.setdefault((a["task"], a["position"]), {})[a["scale"]] = a["value"] - 1
    assert got == run.answers
    assert {c["text"] for c in data["comments"]} == {f"participant {run.number}"}
    assert sorted(r["position"] for r in data["learned"]) == list(range(len(order)))


def _http_get(server):
    def get(path: str) -> dict:
        r = httpx.get(server.url + path, headers={"Authorization": f"Bearer {server.token}"})
        assert r.status_code == 200, r.text
        return r.json()

    return get


def test_twenty_concurrent_participants(tmp_path):
    server = start_server(STUDY, tmp_path / "study.sqlite")
    try:

        def one(n: int) -> ParticipantRun:
            with httpx.Client(base_url=server.url, timeout=60) as c:
                return run_participant(c, n)

        with ThreadPoolExecutor(20) as pool:
            runs = list(pool.map(one, range(20)))
        assert all(r.final_phase == "done" for r in runs)
        assert len({r.participant for r in runs}) == 20
        for r in runs:
            _check(_http_get(server), r)
        prog = httpx.get(
            f"{server.url}/api/experimenter/progress",
            headers={"Authorization": f"Bearer {server.token}"},
        ).json()
        rows = prog["participants"]
        assert len(rows) == 20 and all(p["phase"] == "done" for p in rows)
        # counterbalancing: participants 0..17 cover the 6 orders 3 times each
        orders = [tuple(p["order"]) for p in sorted(rows, key=lambda p: p["seq"])[:18]]
        assert all(orders.count(o) == 3 for o in set(orders)) and len(set(orders)) == 6
    finally:
        server.stop()


def test_restart_mid_session_loses_nothing(tmp_path):
    db = tmp_path / "study.sqlite"
    server = start_server(STUDY, db)
    client = httpx.Client(base_url=server.url, timeout=60)
    try:
        run = run_participant(
            client, 5, stop_after=lambda s: s["phase"] == "demo" and s["demo"] == 2
        )
        assert len(run.inputs) == 2
    finally:
        server.stop(signal.SIGKILL)  # no clean shutdown
    server = start_server(STUDY, db)
    try:
        client = httpx.Client(base_url=server.url, timeout=60, cookies=client.cookies)
        state = client.get("/api/state").json()["state"]
        assert state == {
            "phase": "demo",
            "task": 0,
            "tasks": 1,
            "title": "Lavaworld",
            "demo": 2,
            "demonstrations": 3,
            "attempts": 0,  # no attempt at demonstration 3 yet, and the study has no redos
            "redos": 0,
            "redos_left": 0,
        }
        run = run_participant(
            client, 5, run=run, stop_after=lambda s: s["phase"] == "rate" and s["position"] == 1
        )
        assert len(run.answers) == 1
    finally:
        server.stop(signal.SIGKILL)
    # the third start in-process (same database, same session cookie): faster, same code path
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from fastapi.testclient import TestClient

    srv = StudyServer(load_study(STUDY), db, "token")
    try:
        srv.resume_learning()
        c = act_as_page(
            TestClient(
                create_app(srv), base_url="http://127.0.0.1:8000", cookies=dict(client.cookies)
            )
        )
        assert c.get("/api/state").json()["state"]["position"] == 1
        run = run_participant(c, 5, run=run)
        assert run.final_phase == "done"
        _check(lambda path: c.get(path, headers={"Authorization": "Bearer token"}).json(), run)
    finally:
        srv.close()


def test_learning_processes_give_the_rows_of_the_server_thread():
    """``study serve --learn-processes N``: a spawned learning process learns exactly what the
    server's own interpreter learns from the same demonstrations (``StudyRuntime.learn`` is
    pure); only the measured seconds differ."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from choiceset.study._app import (
        _learn_init,
        _learn_one_remote,
        _learn_remote,
        _prefetch_remote,
    )
    from choiceset.study._config import load_study
    from choiceset.study._runtime import StudyRuntime
    from choiceset.study._simulate import expected_inputs

    cfg = load_study(Path(__file__).parent / "study_quick.toml")
    rt = StudyRuntime(cfg)
    demos = []
    for k in range(cfg.tasks[0].demonstrations):
        ctx = rt.tasks[0].contexts[k]
        u = rt.check_inputs(0, expected_inputs(3, 0, k, rt.scene(0, ctx)))
        x = rt.rollout(0, u, ctx)
        demos.append({"context": ctx.tolist(), "inputs": u.tolist(), "states": x.tolist()})
    here = rt.learn(0, 3, [2, 0, 1], demos)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=ctx, initializer=_learn_init, initargs=(cfg,)) as pool:
        there = pool.submit(_learn_remote, 0, 3, [2, 0, 1], demos).result()
        # the prefetch of the first demonstrations in the process, its memo sent back and
        # handed to the last learning (what the server does with learning processes)
        memo = pool.submit(_prefetch_remote, 0, 3, 1, demos[:-1], {}).result()
        assert len(memo) == len(demos) - 1
        kept = pool.submit(_learn_one_remote, 0, 3, 2, 1, demos, memo).result()
    for a, b in zip(here[0], there[0], strict=True):
        a.pop("seconds"), b.pop("seconds")
        assert a == b
    assert here[1] == there[1]
    kept.pop("seconds"), kept.pop("_j")
    assert kept == here[0][2]  # learner 1 at position 2: the same row
