"""Scripted participants over HTTP, for load and restart tests and the load benchmark (private).

A simulated participant is an ``httpx.Client`` (its own cookie jar, i.e. its own session) that
consents, records each demonstration with inputs unique to it (so a crossed write would show),
waits for learning, and answers every questionnaire; every request's latency is recorded.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "LiveServer",
    "ParticipantRun",
    "act_as_page",
    "expected_inputs",
    "free_port",
    "run_participant",
    "start_server",
]


@dataclass
class ParticipantRun:
    """What one simulated participant sent and saw."""

    number: int
    participant: str = ""
    inputs: dict[tuple[int, int], list[list[float]]] = field(default_factory=dict)
    answers: dict[tuple[int, int], dict[str, int]] = field(default_factory=dict)
    latencies: list[float] = field(default_factory=list)
    final_phase: str = ""
    #: per task: seconds from the answer to the last demonstration to the first answer that
    #: holds the replays of the first robot shown (what the participant waits for)
    replay_wait_s: dict[int, float] = field(default_factory=dict)


def expected_inputs(number: int, task: int, demo: int, scene: dict[str, Any]) -> list[list[float]]:
    """Deterministic inputs unique to (participant, task, demo), inside the input bounds."""
    rng = np.random.default_rng([number, task, demo])
    lo, hi = np.asarray(scene["input_low"]), np.asarray(scene["input_high"])
    u = rng.uniform(lo, hi, size=(scene["horizon"], scene["input_dim"]))
    return [[float(v) for v in row] for row in u]


def act_as_page(client: Any) -> Any:
    """Make an httpx client (or a TestClient) send what the study's pages send: its own origin
    and the CSRF token of the last answer with every state-changing request. Idempotent."""
    if getattr(client, "_choiceset_page", False):
        return client
    origin = str(client.base_url).rstrip("/")
    csrf = {"participant": "", "experimenter": ""}  # the two pages' sessions

    def page_of(url: Any) -> str:
        path = url.path
        return (
            "experimenter"
            if path.startswith(("/api/experimenter", "/experimenter"))
            else ("participant")
        )

    def on_request(request: Any) -> None:
        if request.method not in ("GET", "HEAD", "OPTIONS"):
            request.headers.setdefault("Origin", origin)
            token = csrf[page_of(request.url)]
            if token:
                request.headers.setdefault("X-CSRF-Token", token)

    def on_response(response: Any) -> None:
        token = response.headers.get("x-csrf-token")
        if token:
            csrf[page_of(response.request.url)] = token

    client.event_hooks["request"].append(on_request)
    client.event_hooks["response"].append(on_response)
    client._choiceset_page = True
    client.get("/api/state")  # the page's first request: the token before consent
    return client


def run_participant(
    client: Any,
    number: int,
    *,
    stop_after: Callable[[dict[str, Any]], bool] | None = None,
    run: ParticipantRun | None = None,
    poll_s: float = 0.05,
    wait_s: float = 10.0,
    timeout_s: float = 120.0,
    demo_s: float = 0.0,
) -> ParticipantRun:
    """Drive one participant through the study (or resume one: pass its ``run`` and a client
    holding its cookie); ``stop_after(state)`` returning true stops early (e.g. mid-session).
    While learning runs it asks for the learned behaviours as the page does, a long poll
    (``?wait=wait_s``; ``wait_s=0``: an immediate answer every ``poll_s``). ``demo_s``: the
    seconds the participant takes to record each demonstration (a wait before posting it;
    0: at once)."""
    run = run or ParticipantRun(number)
    act_as_page(client)

    def call(method: str, url: str, **kw: Any) -> dict[str, Any]:
        t0 = time.perf_counter()
        r = client.request(method, url, **kw)
        run.latencies.append(time.perf_counter() - t0)
        if r.status_code >= 400:
            raise RuntimeError(f"{method} {url}: {r.status_code} {r.text[:300]}")
        return r.json()

    study = call("GET", "/api/study")
    scales = [s["name"] for s in study["scales"]]
    points = len(study["labels"])
    if not run.participant:
        res = call("POST", "/api/consent", json={"agree": True})
        run.participant = res["participant"]
    state = call("GET", "/api/state")["state"]
    deadline = time.monotonic() + timeout_s
    demos_done: dict[int, float] = {}  # task -> when its last demonstration was answered
    while state["phase"] != "done":
        if time.monotonic() > deadline:
            raise TimeoutError(f"participant {number} stuck in {state}")
        if stop_after is not None and stop_after(state):
            break
        i = state["task"]
        if state["phase"] == "demo":
            k = state["demo"]
            scene = call("GET", f"/api/tasks/{i}/scene", params={"demo": k})
            u = expected_inputs(number, i, k, scene)
            run.inputs[(i, k)] = u
            if demo_s > 0:
                time.sleep(demo_s)
            state = call(
                "POST",
                f"/api/tasks/{i}/demonstrations",
                json={"index": k, "inputs": u, "device": "script"},
            )["state"]
            if state["phase"] != "demo" or state["task"] != i:
                demos_done[i] = time.perf_counter()
        elif state["phase"] == "learning":
            # the page's long poll: answered once the robot to rate next may be shown, or
            # learning is over (or after wait_s)
            got = call("GET", f"/api/tasks/{i}/learned", params={"wait": wait_s})
            if got["status"] == "error":
                raise RuntimeError(f"learning failed for participant {number}")
            shown = {b["position"] for b in got.get("behaviours", [])}
            ready = got["status"] == "done" or state.get("position") in shown
            if ready and i in demos_done:
                run.replay_wait_s.setdefault(i, time.perf_counter() - demos_done[i])
            if not ready:
                time.sleep(poll_s)
            state = call("GET", "/api/state")["state"]
        elif state["phase"] == "rate":
            if i in demos_done and i not in run.replay_wait_s:  # the page fetches the replays
                call("GET", f"/api/tasks/{i}/learned")
                run.replay_wait_s[i] = time.perf_counter() - demos_done[i]
            pos = state["position"]
            rng = np.random.default_rng([number, i, pos, 7])
            resp = {s: int(rng.integers(0, points)) for s in scales}
            run.answers[(i, pos)] = resp
            state = call(
                "POST",
                f"/api/tasks/{i}/answers",
                json={"position": pos, "responses": resp, "comment": f"participant {number}"},
            )["state"]
        else:  # pragma: no cover - defensive
            raise RuntimeError(f"unknown phase {state}")
    run.final_phase = state["phase"]
    return run


# ------------------------------------------------------------------ a live server

SRC = Path(__file__).resolve().parents[2]  # the folder holding the choiceset package


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LiveServer:
    proc: subprocess.Popen[str]
    url: str
    login_url: str
    token: str

    def stop(self, sig: int = signal.SIGTERM) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)


def start_server(
    study: Path, db: Path, timeout: float = 30.0, args: tuple[str, ...] = ()
) -> LiveServer:
    """Run ``python -m choiceset study serve`` (with ``args``, e.g. ``--learn-processes 0``) on
    a free port; returns once it answers."""
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "choiceset",
            "study",
            "serve",
            str(study),
            "--port",
            str(port),
            "--db",
            str(db),
            *args,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    lines: list[str] = []
    assert proc.stdout is not None
    while not any(line.startswith("API token:") for line in lines):
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"server exited: {''.join(lines)}")
        lines.append(line)
    text = "".join(lines)
    login = re.search(r"experimenter: (\S+)", text)
    token = re.search(r"Bearer (\S+)", text)
    assert login and token, text
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout
    import httpx

    while True:
        try:
            if httpx.get(url + "/api/health", timeout=1.0).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"server did not start: {text}")
        time.sleep(0.05)
    return LiveServer(proc, url, login.group(1), token.group(1))
