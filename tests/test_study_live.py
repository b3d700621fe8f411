"""A live ``choiceset study serve``: 20 concurrent participants, and a restart mid-session."""

from __future__ import annotations

import signal
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx

from _study_server import start_server
from choiceset.study._simulate import ParticipantRun, run_participant

STUDY = Path(__file__).parent / "study_quick.toml"


def _stored(url: str, token: str, pid: str) -> dict:
    r = httpx.get(
        f"{url}/api/experimenter/participants/{pid}",
        headers={"Authorization": f"Bearer {token}"},
        timeout=30,
    )
    assert r.status_code == 200, r.text
    return r.json()


def _check(url: str, token: str, run: ParticipantRun) -> None:
    data = _stored(url, token, run.participant)
    demos = {(d["task"], d["idx"]): d["inputs"] for d in data["demonstrations"]}
    assert demos == {k: v for k, v in run.inputs.items()}  # exact float64 round trip
    order = data["participant"]["learner_order"]
    got = {}
    for a in data["answers"]:
        got.setdefault((a["task"], a["position"]), {})[a["scale"]] = a["value"] - 1
    assert got == run.answers
    assert {c["text"] for c in data["comments"]} == {f"participant {run.number}"}
    assert sorted(r["position"] for r in data["learned"]) == list(range(len(order)))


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
            _check(server.url, server.token, r)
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
        }
        run = run_participant(
            client, 5, run=run, stop_after=lambda s: s["phase"] == "rate" and s["position"] == 1
        )
        assert len(run.answers) == 1
    finally:
        server.stop(signal.SIGKILL)
    server = start_server(STUDY, db)
    try:
        client = httpx.Client(base_url=server.url, timeout=60, cookies=client.cookies)
        assert client.get("/api/state").json()["state"]["position"] == 1
        run = run_participant(client, 5, run=run)
        assert run.final_phase == "done"
        _check(server.url, server.token, run)
    finally:
        server.stop()
