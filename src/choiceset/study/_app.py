"""The study server: a FastAPI app over one study and its SQLite store (private).

Participants are identified by an HttpOnly, SameSite=Strict cookie holding a random session
token (only its sha256 is stored); participant URLs carry no identifier, and every participant
endpoint reads and writes the session's own rows only. The experimenter authenticates with a
token generated at start-up, sent as ``Authorization: Bearer <token>``; a one-time login link
(``/experimenter/login?code=...``; the code works once) or ``POST /api/experimenter/session``
with the Bearer token opens a browser session: a separate random token in an HttpOnly,
SameSite=Strict cookie that expires (:data:`SESSION_SECONDS`) and that
``POST /api/experimenter/logout`` revokes. The Bearer token is never put in a cookie.
:mod:`._guard` checks every request's host, size, origin, CSRF token and JSON first.

The participant's position in the study is derived from the database alone (demonstrations
recorded, learned behaviours, questionnaires answered), so a restarted server resumes every
session where it was. Learning runs in a worker thread (or learning processes), one learner
at a time, every waiting participant's first robot first; the page long-polls
(``GET /api/tasks/{task}/learned?wait=S``) and shows the first robot while the others learn
(those learned robots are the one thing held in memory only until the job is stored; after a
restart the job is learned again, with the same numbers).
"""

# No `from __future__ import annotations`: FastAPI reads the endpoints' annotations, which
# name classes local to create_app.

import asyncio
import collections
import hashlib
import heapq
import io
import itertools
import json
import multiprocessing
import secrets
import tempfile
import threading
import time
import uuid
import zipfile
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import Depends, FastAPI, HTTPException, Query, Request
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field

from .._errors import ChoiceSetError
from ._assign import assigned_order
from ._config import MAX_HORIZON, StudyConfig
from ._db import StudyDB
from ._guard import CSRF_HEADER, MAX_BODY_BYTES, Guard, csrf_token, log
from ._runtime import StudyRuntime

__all__ = ["LOOPBACK_HOSTS", "MAX_BODY_BYTES", "SESSION_SECONDS", "StudyServer", "create_app"]

#: The hosts a server answers by default (its ``Host`` header must name one).
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
#: An experimenter browser session's lifetime.
SESSION_SECONDS = 8 * 3600
#: The longest ``GET /api/tasks/{task}/learned?wait=S`` holds its answer for a running job.
MAX_LEARNED_WAIT_S = 30.0
WEB = Path(__file__).parent / "web"
STATIC = WEB / "static"
PARTICIPANT_COOKIE = "cs_participant"
EXPERIMENTER_COOKIE = "cs_experimenter"
_LETTERS = "ABCDEFGH"


def _hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


#: The study's runtime in a learning process (``StudyServer(learn_processes=N)``).
_RUNTIME: StudyRuntime | None = None


#: A learning process's warm-up (``StudyServer(warm=True)``): set per task once warmed.
_WARMED: dict[int, threading.Event] = {}


def _warm_task(runtime: StudyRuntime, task: int) -> None:
    """:meth:`StudyRuntime.warm`; a failure is logged, never fatal (the participants' jobs
    then pay the first learning's costs themselves)."""
    try:
        seconds = runtime.warm(task)
        log.info("learning warmed up for task %d in %.2f s", task, seconds)
    except Exception as exc:  # pragma: no cover - defensive
        log.warning("warming up the learning of task %d failed: %s", task, exc)


def _warm_all(runtime: StudyRuntime) -> None:
    for i in range(len(runtime.config.tasks)):
        _warm_task(runtime, i)
        _WARMED[i].set()


def _await_warm(task: int) -> None:
    """Never learn a task beside its own warm-up: a job behind it waits, as in a thread."""
    event = _WARMED.get(task)
    if event is not None:
        event.wait()


def _learn_init(config: StudyConfig, warm: bool = False) -> None:
    global _RUNTIME
    _RUNTIME = StudyRuntime(config)
    if warm:  # in the background: the server's start does not wait for it
        _WARMED.update({i: threading.Event() for i in range(len(config.tasks))})
        threading.Thread(target=_warm_all, args=(_RUNTIME,), daemon=True).start()


def _learn_ready() -> bool:
    return _RUNTIME is not None


def _learn_remote(
    task: int, seq: int, order: list[int], demos: list[dict[str, Any]]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """:meth:`StudyRuntime.learn` in a learning process (pure: the same rows as in the
    server's own interpreter)."""
    assert _RUNTIME is not None
    _await_warm(task)
    return _RUNTIME.learn(task, seq, order, demos)


def _learn_one_remote(
    task: int,
    seq: int,
    position: int,
    j: int,
    demos: list[dict[str, Any]],
    memo: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """:meth:`StudyRuntime.learn_one` in a learning process."""
    assert _RUNTIME is not None
    _await_warm(task)
    return _RUNTIME.learn_one(task, seq, position, j, demos, memo)


def _prefetch_remote(
    task: int, seq: int, j: int, demos: list[dict[str, Any]], memo: dict[str, Any]
) -> dict[str, Any]:
    """:meth:`StudyRuntime.prefetch` in a learning process (the memo comes back)."""
    assert _RUNTIME is not None
    _await_warm(task)
    return _RUNTIME.prefetch(task, seq, j, demos, memo)


def _finish_remote(
    task: int, seq: int, rows: list[dict[str, Any]]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """:meth:`StudyRuntime.finish` in a learning process (its redraws plan robots)."""
    assert _RUNTIME is not None
    return _RUNTIME.finish(task, seq, rows)


#: The queue rank of a warm-up: after every participant's work (a warm-up at the start runs
#: while the queue is empty and delays a job that comes meanwhile by its rest only).
_WARM_RANK = 1 << 30


#: The queue rank of a prefetch (one learner's alternatives of the demonstrations a
#: participant has recorded so far): after every learning job, before the warm-ups.
_PREFETCH_RANK = 1 << 29

#: The most (participant, task, learner) memos of prefetched alternatives kept at once (the
#: oldest go first; a job without its memo computes the alternatives itself, the same rows).
_MAX_MEMOS = 4096


@dataclass(eq=False)
class _Prefetch:
    """Learner ``j``'s alternatives of participant ``p``'s demonstrations of ``task`` so far."""

    p: dict[str, Any]
    task: int
    j: int


@dataclass(eq=False)
class _Job:
    """One participant's learning of one task: its learners' rows as they are learned (by
    position), until all are stored together with their check."""

    p: dict[str, Any]
    task: int
    over: Future[None] = field(default_factory=Future)  # stored, or failed
    rows: dict[int, dict[str, Any]] = field(default_factory=dict)
    demos: list[dict[str, Any]] | None = None
    wakers: list[Callable[[], None]] = field(default_factory=list)


class StudyServer:
    """The study's state shared by the app's endpoints: config, runtime, store and learning."""

    def __init__(
        self,
        config: StudyConfig,
        db_path: str | Path,
        experimenter_token: str,
        *,
        learn_workers: int = 1,
        learn_processes: int = 0,
        warm: bool = False,
        hosts: tuple[str, ...] = LOOPBACK_HOSTS,
        enrol_per_client: int = 20,
        enrol_global: int = 200,
        enrol_window_s: float = 60.0,
    ) -> None:
        self.config = config
        self.runtime = StudyRuntime(config)
        self.db = StudyDB(db_path, config.fingerprint, config.title)
        self.token = experimenter_token
        self.hosts = tuple(hosts)
        self.login_codes: set[str] = set()
        self.sessions: dict[str, float] = {}  # sha256 of an experimenter session -> expiry
        self.anonymous_csrf = csrf_token("anonymous\0" + secrets.token_urlsafe(32))
        self.enrol_limits = (enrol_per_client, enrol_global, enrol_window_s)
        self._enrolled: collections.deque[tuple[float, str]] = collections.deque()
        self._jobs: dict[tuple[str, int], _Job] = {}
        # the learners' work, smallest first: (position, job number, position, job) or a warm-up
        self._queue: list[tuple[int, int, int, Any]] = []
        self._ticket = itertools.count()
        self._wake = threading.Condition(threading.Lock())
        self._closing = False
        self._warming: set[threading.Thread] = set()  # the workers warming up now
        #: a learner's row is final when learned unless the check may redraw it; then the first
        #: robot is shown while the others are learned
        self.early_rows = config.replay.on_indistinguishable != "redraw"
        self._errors: dict[tuple[str, int], str] = {}
        # (participant, task, learner) -> the alternatives prefetched between demonstrations
        self._memos: dict[tuple[str, int, int], dict[str, Any]] = {}
        self._lock = threading.Lock()
        self._procs: ProcessPoolExecutor | None = None
        if learn_processes > 0:  # learning beside the interpreter of the requests
            self._procs = ProcessPoolExecutor(
                max_workers=learn_processes,
                mp_context=multiprocessing.get_context("spawn"),  # never fork a threaded server
                initializer=_learn_init,
                initargs=(config, warm),
            )
            for f in [self._procs.submit(_learn_ready) for _ in range(learn_processes)]:
                f.result()  # started now, each with its runtime, not at the first learning
        if warm and self._procs is None:  # behind any participant's work, one item per task
            for i in range(len(config.tasks)):  # (close() drops those not begun)
                self._put(_WARM_RANK, i, 0, i)
        workers = max(learn_workers, learn_processes)
        self._workers = [
            threading.Thread(target=self._work, name=f"learn-{k}", daemon=True)
            for k in range(workers)
        ]
        for t in self._workers:
            t.start()

    def new_login_code(self) -> str:
        code = secrets.token_urlsafe(24)
        self.login_codes.add(code)
        return code

    # ------------------------------------------------------------------ sessions and limits
    def new_session(self) -> str:
        """A new experimenter browser session (its token; only the hash is kept)."""
        token = secrets.token_urlsafe(32)
        with self._lock:
            now = time.time()
            self.sessions = {h: t for h, t in self.sessions.items() if t > now}
            self.sessions[_hash(token)] = now + SESSION_SECONDS
        return token

    def session_valid(self, token: str | None) -> bool:
        if not token or len(token) > 200:
            return False
        expiry = self.sessions.get(_hash(token))
        return expiry is not None and expiry > time.time()

    def revoke_session(self, token: str | None) -> bool:
        with self._lock:
            return bool(token) and self.sessions.pop(_hash(token or ""), None) is not None

    def bearer_ok(self, header: str) -> bool:
        token = header[7:] if header[:7].lower() == "bearer " else ""
        return bool(token) and secrets.compare_digest(token.encode(), self.token.encode())

    def enrolment_refused(self, client: str) -> str:
        """Why a new enrolment from ``client`` is refused now ('' if it is not); counts it."""
        per_client, overall, window = self.enrol_limits
        with self._lock:
            now = time.monotonic()
            while self._enrolled and self._enrolled[0][0] <= now - window:
                self._enrolled.popleft()
            if len(self._enrolled) >= overall:
                return f"too many enrolments (at most {overall} per {window:g} s); try again soon"
            if sum(c == client for _, c in self._enrolled) >= per_client:
                return (
                    f"too many enrolments from this address (at most {per_client} per "
                    f"{window:g} s); try again soon"
                )
            self._enrolled.append((now, client))
        return ""

    def close(self) -> None:
        with self._wake:
            self._closing = True
            self._queue.clear()  # learning not begun is dropped (a restart resumes it)
            self._wake.notify_all()
        for t in self._workers:
            if t not in self._warming:  # a warm-up stores nothing: it is not waited for
                t.join()
        if self._procs is not None:
            self._procs.shutdown(wait=True, cancel_futures=True)
        self.db.close()

    # ------------------------------------------------------------------ learning jobs
    # A job is one item of work per learner, queued by the robot's position: every waiting
    # participant's first robot is learned before anyone's second, so the first replay comes
    # after the first learners of the participants ahead, not after all their learners; the
    # rest is learned while the first robot is shown and rated. The rows are stored together,
    # with their check, once all are learned (a restart learns a job again, the same rows).
    def ensure_learning(self, p: dict[str, Any], task: int) -> str:
        """``"running"`` (queued or learning), ``"done"`` or ``"error"``; starts the job."""
        key = (p["id"], task)
        with self._lock:
            if key in self._errors:
                return "error"
            if self.db.count_learned(p["id"], task) == len(self.config.learners):
                return "done"
            job = self._jobs.get(key)
            if job is None or job.over.done():
                job = self._jobs[key] = _Job(p, task)
                number = next(self._ticket)
                for pos in range(len(self.config.learners)):
                    self._put(pos if self.early_rows else 0, number, pos, job)
            return "running"

    def prefetch(self, p: dict[str, Any], task: int) -> None:
        """Queue every learner's alternatives of the demonstrations ``p`` has recorded of
        ``task`` so far (behind every learning job): what the job learns after the last
        demonstration is then mostly computed while the participant demonstrates, and the
        job computes only what is missing, with the same rows (:meth:`StudyRuntime.prefetch`).
        """
        number = next(self._ticket)
        for j in range(len(self.config.learners)):
            self._put(_PREFETCH_RANK, number, j, _Prefetch(p, task, j))

    def _prefetch(self, item: _Prefetch) -> None:
        pid, task, j = item.p["id"], item.task, item.j
        job = self._jobs.get((pid, task))
        if job is not None or self.db.count_learned(pid, task) > 0:
            return  # learning has begun: it computes what is missing itself
        try:
            demos = self.db.demonstrations(pid, task)
            with self._lock:
                memo = dict(self._memos.get((pid, task, j), {}))
            args = (task, item.p["seq"], j, demos, memo)
            if self._procs is not None:
                memo = self._procs.submit(_prefetch_remote, *args).result()
            else:
                memo = self.runtime.prefetch(*args)
        except Exception as exc:  # only an optimisation: the job computes the sets itself
            log.warning("prefetching the alternatives of task %d failed: %s", task, exc)
            return
        if self.db.participant(pid) is None:
            return  # withdrawn meanwhile: nothing derived from their data is kept
        with self._lock:
            if (pid, task) in self._jobs:
                return  # the job has its memo already
            self._memos.pop((pid, task, j), None)
            self._memos[(pid, task, j)] = memo
            while len(self._memos) > _MAX_MEMOS:
                self._memos.pop(next(iter(self._memos)))

    def _put(self, rank: int, number: int, pos: int, item: Any) -> None:
        with self._wake:
            heapq.heappush(self._queue, (rank, number, pos, item))
            self._wake.notify()

    def ready_rows(self, pid: str, task: int) -> dict[int, dict[str, Any]]:
        """The rows (by position) of a running job that may be shown before it is stored."""
        job = self._jobs.get((pid, task))
        if not self.early_rows or job is None or job.over.done():
            return {}
        with self._lock:
            return dict(job.rows)

    def _notify(self, job: _Job) -> None:
        with self._lock:
            wakers, job.wakers = job.wakers, []
        for w in wakers:
            w()

    async def wait_learning(self, pid: str, task: int, timeout: float, position: int) -> None:
        """Return once participant ``pid``'s learning of ``task`` is over (stored or failed),
        the row at ``position`` may be shown (:meth:`ready_rows`), or after ``timeout``
        seconds, holding no thread while it waits."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while True:
            job = self._jobs.get((pid, task))
            if job is None:
                return
            event = asyncio.Event()

            def wake(event: asyncio.Event = event) -> None:
                try:
                    loop.call_soon_threadsafe(event.set)
                except RuntimeError:  # the event loop closed first (the server stopped)
                    pass

            with self._lock:
                job.wakers.append(wake)
            if job.over.done() or position in self.ready_rows(pid, task):
                return
            left = deadline - loop.time()
            if left <= 0:
                return
            try:
                await asyncio.wait_for(event.wait(), left)
            except TimeoutError:
                return

    def _work(self) -> None:
        """A learning worker: the queue's items, smallest first, until :meth:`close`."""
        while True:
            with self._wake:
                while not self._queue and not self._closing:
                    self._wake.wait()
                if self._closing:
                    return
                rank, _, pos, item = heapq.heappop(self._queue)
            if rank == _WARM_RANK:
                self._warming.add(threading.current_thread())
                try:
                    _warm_task(self.runtime, item)
                finally:
                    self._warming.discard(threading.current_thread())
            elif rank == _PREFETCH_RANK:
                self._prefetch(item)
            else:
                self._learn(item, pos)

    def _learn(self, job: _Job, pos: int) -> None:
        p, task = job.p, job.task
        key = (p["id"], task)
        if job.over.done():  # failed meanwhile
            return
        try:
            if job.demos is None:
                job.demos = self.db.demonstrations(p["id"], task)
            j = p["learner_order"][pos]
            with self._lock:  # the alternatives prefetched between the demonstrations
                memo = self._memos.pop((p["id"], task, j), None)
            args = (task, p["seq"], pos, j, job.demos, memo)
            if self._procs is not None:
                row = self._procs.submit(_learn_one_remote, *args).result()
            else:
                row = self.runtime.learn_one(*args)
            with self._lock:
                job.rows[pos] = row
                complete = len(job.rows) == len(self.config.learners)
            if complete:
                rows = [job.rows[k] for k in range(len(job.rows))]
                if self._procs is not None:
                    rows, check = self._procs.submit(_finish_remote, task, p["seq"], rows).result()
                else:
                    rows, check = self.runtime.finish(task, p["seq"], rows)
                self.db.add_learned(p["id"], task, rows, check)
                job.over.set_result(None)
                job.rows.clear()  # stored: the job keeps only its state
                job.demos = None
        except Exception as exc:  # recorded and shown to the experimenter; never silent
            self._errors[key] = f"{type(exc).__name__}: {exc}"
            if not job.over.done():
                job.over.set_result(None)
        self._notify(job)

    def resume_learning(self) -> None:
        """Queue learning for every participant whose demonstrations of a task are complete
        but whose learned behaviours are missing (after a restart)."""
        for p in self.db.participants():
            for i, t in enumerate(self.config.tasks):
                if self.db.count_demonstrations(p["id"], i) == t.demonstrations:
                    self.ensure_learning(p, i)

    def next_position(self, p: dict[str, Any], answered: set[str]) -> int:
        """The position of the first robot of the task not yet rated (``len`` if none)."""
        for pos, j in enumerate(p["learner_order"]):
            if self.config.learners[j].name not in answered:
                return pos
        return len(p["learner_order"])

    # ------------------------------------------------------------------ participant state
    def state(self, p: dict[str, Any]) -> dict[str, Any]:
        """Where participant ``p`` is, from the database alone, but for the robots of a running
        job that may be rated before the job is stored (:meth:`ready_rows`; a restart learns
        them again)."""
        cfg = self.config
        for i, t in enumerate(cfg.tasks):
            base = {"task": i, "tasks": len(cfg.tasks), "title": t.title}
            n = self.db.count_demonstrations(p["id"], i)
            if n < t.demonstrations:
                tried = self.db.count_attempts(p["id"], i, n)
                return {
                    "phase": "demo",
                    **base,
                    "demo": n,
                    "demonstrations": t.demonstrations,
                    "attempts": tried,
                    "redos": t.redos,
                    "redos_left": max(0, t.redos + 1 - tried) if tried else t.redos,
                }
            status = self.ensure_learning(p, i)
            answered = self.db.answered(p["id"], i)
            if status != "done":
                pos = self.next_position(p, answered)
                if pos not in self.ready_rows(p["id"], i):
                    status = self.ensure_learning(p, i)  # it may have been stored meanwhile
                    if status != "done":
                        return {"phase": "learning", **base, "status": status, "position": pos}
            for pos, j in enumerate(p["learner_order"]):
                if cfg.learners[j].name not in answered:
                    return {
                        "phase": "rate",
                        **base,
                        "position": pos,
                        "label": f"Robot {_LETTERS[pos]}",
                        "behaviours": len(cfg.learners),
                    }
        if p["finished"] is None:
            self.db.set_finished(p["id"])
        return {"phase": "done", "tasks": len(cfg.tasks)}


def create_app(server: StudyServer) -> FastAPI:
    """The FastAPI app of ``server`` (see the module doc for the security model)."""
    cfg, db, rt = server.config, server.db, server.runtime
    app = FastAPI(title=f"choiceset study: {cfg.title}", docs_url=None, redoc_url=None)
    vendor = STATIC / "vendor"
    app.mount("/static", StaticFiles(directory=STATIC, check_dir=True), name="static")

    @app.exception_handler(ChoiceSetError)
    async def _bad_input(request: Request, exc: ChoiceSetError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=422)

    # ------------------------------------------------------------------ auth
    def participant(request: Request) -> dict[str, Any]:
        token = request.cookies.get(PARTICIPANT_COOKIE) or request.headers.get(
            "x-participant-token"
        )
        p = db.participant_by_token(_hash(token)) if token and len(token) < 200 else None
        if p is None:
            raise HTTPException(401, "no participant session: start the study at /")
        return p

    def experimenter(request: Request) -> None:
        if server.bearer_ok(request.headers.get("authorization", "")):
            return
        if not server.session_valid(request.cookies.get(EXPERIMENTER_COOKIE)):
            raise HTTPException(
                401, "experimenter token missing or wrong (or the session expired: log in again)"
            )

    def _expected_csrf(path: str, cookies: dict[str, str]) -> set[str]:
        if path.startswith(("/api/experimenter", "/experimenter")):
            session = cookies.get(EXPERIMENTER_COOKIE)
            return {csrf_token(session)} if session and server.session_valid(session) else set()
        mine = cookies.get(PARTICIPANT_COOKIE)
        tokens = {csrf_token(mine)} if mine and len(mine) < 200 else set()
        if path == "/api/consent":
            tokens.add(server.anonymous_csrf)
        return tokens

    def _issued_csrf(path: str, cookies: dict[str, str]) -> str:
        if path.startswith(("/api/experimenter", "/experimenter")):
            session = cookies.get(EXPERIMENTER_COOKIE)
            return csrf_token(session) if session and server.session_valid(session) else ""
        mine = cookies.get(PARTICIPANT_COOKIE)
        return csrf_token(mine) if mine and len(mine) < 200 else server.anonymous_csrf

    app.add_middleware(
        Guard,
        hosts=server.hosts,
        expected_csrf=_expected_csrf,
        issued_csrf=_issued_csrf,
        bearer_ok=server.bearer_ok,
    )

    def _session_cookie(resp: Response, session: str) -> None:
        resp.set_cookie(
            EXPERIMENTER_COOKIE,
            session,
            httponly=True,
            samesite="strict",
            max_age=SESSION_SECONDS,
            path="/",
        )
        resp.headers[CSRF_HEADER] = csrf_token(session)

    Participant = Annotated[dict[str, Any], Depends(participant)]

    def task_index(task: int) -> int:
        if not 0 <= task < len(cfg.tasks):
            raise HTTPException(404, f"no task {task} (the study has {len(cfg.tasks)})")
        return task

    # ------------------------------------------------------------------ pages
    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html")

    @app.get("/experimenter", include_in_schema=False)
    def experimenter_page(request: Request) -> Response:
        try:
            experimenter(request)
        except HTTPException:
            return Response(
                "Experimenter login required: open the login link that "
                "'choiceset study serve' printed.",
                status_code=401,
                media_type="text/plain",
            )
        return FileResponse(STATIC / "experimenter.html")

    @app.get("/experimenter/login", include_in_schema=False)
    def login(code: Annotated[str, Query(max_length=100)]) -> Response:
        if code not in server.login_codes:
            return Response(
                "This login link is not valid (it works once); restart the server for a new one.",
                status_code=403,
                media_type="text/plain",
            )
        server.login_codes.discard(code)
        resp = RedirectResponse("/experimenter", status_code=303)
        _session_cookie(resp, server.new_session())
        return resp

    @app.post("/api/experimenter/session")
    def open_session(request: Request) -> JSONResponse:
        """Log in with ``Authorization: Bearer <token>``: a browser session cookie."""
        if not server.bearer_ok(request.headers.get("authorization", "")):
            raise HTTPException(401, "log in with Authorization: Bearer <experimenter token>")
        session = server.new_session()
        resp = JSONResponse({"expires_in": SESSION_SECONDS, "csrf": csrf_token(session)})
        _session_cookie(resp, session)
        return resp

    @app.post("/api/experimenter/logout")
    def logout(request: Request) -> JSONResponse:
        """End the browser session (revoked on the server, the cookie cleared)."""
        revoked = server.revoke_session(request.cookies.get(EXPERIMENTER_COOKIE))
        resp = JSONResponse({"logged_out": revoked})
        resp.delete_cookie(EXPERIMENTER_COOKIE, path="/", httponly=True, samesite="strict")
        return resp

    @app.get("/api/health")
    def health() -> dict[str, Any]:
        return {"ok": True, "vendor": vendor.is_dir()}

    # ------------------------------------------------------------------ participant API
    class Strict(BaseModel):
        model_config = ConfigDict(extra="forbid")

    class ConsentIn(Strict):
        agree: Literal[True]

    Row = Annotated[list[float], Field(min_length=1, max_length=16)]

    class DemoIn(Strict):
        index: int = Field(ge=0, le=100)
        inputs: list[Row] | None = Field(None, max_length=MAX_HORIZON)
        attempt: int | None = Field(None, ge=0, le=100)
        device: Literal["gamepad", "keyboard", "script"] = "keyboard"

    class AttemptIn(Strict):
        index: int = Field(ge=0, le=100)
        inputs: list[Row] = Field(max_length=MAX_HORIZON)
        device: Literal["gamepad", "keyboard", "script"] = "keyboard"

    class PreviewIn(Strict):
        inputs: list[Row] = Field(max_length=MAX_HORIZON)

    class AnswersIn(Strict):
        position: int = Field(ge=0, le=10)
        responses: dict[Annotated[str, Field(max_length=40)], int] = Field(max_length=20)
        comment: str = Field("", max_length=5000)

    @app.get("/api/study")
    def study() -> dict[str, Any]:
        return {
            "title": cfg.title,
            "consent": cfg.consent,
            "tasks": [
                {
                    "title": t.title,
                    "instructions": t.instructions,
                    "demonstrations": t.demonstrations,
                    "redos": t.redos,
                    "practice": t.practice,
                    "view": t.view,
                    "seconds_per_run": int(rt.model(i).horizon) * t.step_ms / 1000.0,
                }
                for i, t in enumerate(cfg.tasks)
            ],
            "minutes": rt.minutes(),
            # the progress indicator's steps: every demonstration and every robot rated
            "steps": sum(t.demonstrations + len(cfg.learners) for t in cfg.tasks),
            "behaviours": len(cfg.learners),
            "scales": [{"name": s.name, "prompt": s.prompt} for s in cfg.scales],
            "labels": list(cfg.labels),
            "comments": cfg.comments,
            "renderers": [f"/plugins/renderer{i}.js" for i in range(len(cfg.renderers))],
        }

    robot_root: list[Path] = []  # found on first use (the bullet extra's pybullet_data)

    @app.get("/robot/franka_panda/{path:path}", include_in_schema=False)
    def robot_file(path: str) -> FileResponse:
        """PyBullet's bundled Panda URDF and meshes, for the arm's 3-D view."""
        if not robot_root:
            try:
                from ..tasks.arm._panda import urdf_path

                robot_root.append(urdf_path().parent.resolve())
            except (ImportError, ChoiceSetError) as exc:
                raise HTTPException(404, f"the robot's files need pybullet_data ({exc})") from None
        root = robot_root[0]
        target = (root / path).resolve()
        if (
            len(path) > 300
            or not target.is_relative_to(root)
            or target.suffix not in (".urdf", ".obj", ".mtl", ".png")
            or not target.is_file()
        ):
            raise HTTPException(404, f"no robot file {path!r}")
        media = {".urdf": "application/xml", ".png": "image/png"}.get(target.suffix, "text/plain")
        return FileResponse(target, media_type=media)

    @app.get("/plugins/renderer{index}.js", include_in_schema=False)
    def renderer_file(index: int) -> FileResponse:
        if not 0 <= index < len(cfg.renderers):
            raise HTTPException(404, f"no renderer {index}")
        return FileResponse(cfg.renderers[index], media_type="text/javascript")

    @app.post("/api/consent")
    def consent(body: ConsentIn, request: Request) -> JSONResponse:
        token = request.cookies.get(PARTICIPANT_COOKIE)
        p = db.participant_by_token(_hash(token)) if token and len(token) < 200 else None
        if p is None:
            client = request.client.host if request.client else ""
            why = server.enrolment_refused(client)
            if why:
                log.warning("refused 429 POST /api/consent: %s", why)
                raise HTTPException(429, why)
            token = secrets.token_urlsafe(32)
            pid = "P" + uuid.uuid4().hex[:10]
            n = len(cfg.learners)
            db.add_participant(
                pid,
                _hash(token),
                lambda seq: assigned_order(seq, n),
                request.headers.get("user-agent", ""),
            )
            p = db.participant(pid)
            assert p is not None
        assert token is not None
        resp = JSONResponse(
            {"participant": p["id"], "state": server.state(p), "csrf": csrf_token(token)},
            headers={CSRF_HEADER: csrf_token(token)},
        )
        resp.set_cookie(
            PARTICIPANT_COOKIE,
            token,
            httponly=True,
            samesite="strict",
            max_age=30 * 24 * 3600,
            path="/",
        )
        return resp

    @app.get("/api/state")
    def state(request: Request) -> dict[str, Any]:
        """The session's state; ``null`` (not an error) before consent."""
        try:
            p = participant(request)
        except HTTPException:
            return {"participant": None, "state": None}
        return {"participant": p["id"], "state": server.state(p)}

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> Response:
        return Response(status_code=204)

    @app.get("/api/tasks/{task}/scene")
    def scene(
        p: Participant,
        task: int,
        demo: Annotated[int | None, Query(ge=0, le=100)] = None,
        replay: Annotated[int | None, Query(ge=0, le=100)] = None,
        practice: bool = False,
    ) -> dict[str, Any]:
        i = task_index(task)
        if practice and demo is None and replay is None:
            return rt.scene(i, rt.tasks[i].practice_context)
        if (demo is None) == (replay is None) or practice:
            raise HTTPException(
                422, "give exactly one of demo=<index>, replay=<index> or practice=true"
            )
        ctxs = rt.tasks[i].contexts if demo is not None else rt.tasks[i].replay_contexts
        k = demo if demo is not None else replay
        assert k is not None
        if k >= len(ctxs):
            raise HTTPException(404, f"task {i} has {len(ctxs)} such contexts, not {k + 1}")
        return rt.scene(i, ctxs[k])

    @app.post("/api/tasks/{task}/preview")
    def preview(
        p: Participant, task: int, body: PreviewIn, demo: int = 0, practice: bool = False
    ) -> dict[str, Any]:
        i = task_index(task)
        ctxs = rt.tasks[i].contexts
        if not 0 <= demo < len(ctxs):
            raise HTTPException(404, f"task {i} has {len(ctxs)} demonstration contexts")
        u = rt.check_inputs(i, body.inputs, prefix=True)
        x = rt.rollout(i, u, rt.tasks[i].practice_context if practice else ctxs[demo])
        return {"states": x.tolist(), **rt.trace(i, x)}

    def expect_demo(p: dict[str, Any], i: int, index: int) -> dict[str, Any]:
        st = server.state(p)
        if st["phase"] != "demo" or st["task"] != i or st["demo"] != index:
            raise HTTPException(409, f"not expecting demonstration {index} of task {i} now")
        return st

    @app.post("/api/tasks/{task}/attempts")
    def attempt(p: Participant, task: int, body: AttemptIn) -> dict[str, Any]:
        """Record one attempt at a demonstration (not yet kept): with redos, every run is an
        attempt and the participant keeps one (``POST demonstrations`` with ``attempt``)."""
        i = task_index(task)
        t = cfg.tasks[i]
        if body.index >= t.demonstrations:
            raise HTTPException(422, f"task {i} has {t.demonstrations} demonstrations")
        u = rt.check_inputs(i, body.inputs)
        st = expect_demo(p, i, body.index)
        if st["attempts"] >= t.redos + 1:
            raise HTTPException(
                409, f"demonstration {body.index} of task {i} has no redos left ({t.redos})"
            )
        ctx = rt.tasks[i].contexts[body.index]
        x = rt.rollout(i, u, ctx)
        k = db.add_attempt(
            p["id"], i, body.index, ctx.tolist(), u.tolist(), x.tolist(), body.device
        )
        return {
            "attempt": k,
            "states": x.tolist(),
            **rt.trace(i, x),
            "redos_left": t.redos - k,
            "state": server.state(p),
        }

    @app.post("/api/tasks/{task}/demonstrations")
    def demonstration(p: Participant, task: int, body: DemoIn) -> dict[str, Any]:
        i = task_index(task)
        t = cfg.tasks[i]
        if body.index >= t.demonstrations:
            raise HTTPException(422, f"task {i} has {t.demonstrations} demonstrations")
        if (body.inputs is None) == (body.attempt is None):
            raise HTTPException(
                422, "give exactly one of inputs (record and keep) or attempt (keep it)"
            )
        chosen = None
        if body.attempt is not None:
            tried = {a["attempt"]: a for a in db.attempts(p["id"], i, body.index)}
            if body.attempt not in tried:
                raise HTTPException(
                    404, f"demonstration {body.index} of task {i} has no attempt {body.attempt}"
                )
            chosen = tried[body.attempt]
            u = np.asarray(chosen["inputs"], dtype=np.float64)
        else:
            u = rt.check_inputs(i, body.inputs)
        ctx = rt.tasks[i].contexts[body.index]
        stored = {d["idx"]: d for d in db.demonstrations(p["id"], i)}
        if body.index in stored:  # a retry of a stored demonstration is answered, not redone
            same = np.array_equal(np.asarray(stored[body.index]["inputs"]), u)
            if same and body.attempt in (None, stored[body.index]["attempt"]):
                x = stored[body.index]["states"]
                return {"states": x, **rt.trace(i, x), "state": server.state(p)}
            raise HTTPException(409, f"demonstration {body.index} of task {i} is already recorded")
        st = expect_demo(p, i, body.index)
        if chosen is None and st["attempts"] >= t.redos + 1:
            raise HTTPException(
                409,
                f"demonstration {body.index} of task {i} has no redos left; keep an attempt",
            )
        if chosen is not None:
            x = np.asarray(chosen["states"], dtype=np.float64)
            device = chosen["device"]
        else:
            x = rt.rollout(i, u, ctx)
            device = body.device
        db.add_demonstration(
            p["id"], i, body.index, ctx.tolist(), u.tolist(), x.tolist(), device, body.attempt
        )
        if body.index + 1 < t.demonstrations:  # after the last one the job itself learns
            server.prefetch(p, i)
        return {"states": x.tolist(), **rt.trace(i, x), "state": server.state(p)}

    def learned_status(p: dict[str, Any], i: int) -> str:
        if db.count_demonstrations(p["id"], i) < cfg.tasks[i].demonstrations:
            raise HTTPException(409, f"task {i}'s demonstrations are not all recorded yet")
        return server.ensure_learning(p, i)

    @app.get("/api/tasks/{task}/learned")
    async def learned(
        p: Participant,
        task: int,
        wait: Annotated[float, Query(ge=0, le=MAX_LEARNED_WAIT_S)] = 0.0,
    ) -> dict[str, Any]:
        """The learned behaviours (``status: "done"``), or the job's status with the robots
        that may be shown already; with ``wait=S`` a running job's answer is held until the
        robot to rate next may be shown, the job is over, or S seconds have passed (a long
        poll: the replays are sent the moment they are learned)."""
        i = task_index(task)
        status = await run_in_threadpool(learned_status, p, i)
        if status == "running" and wait > 0:
            answered = await run_in_threadpool(db.answered, p["id"], i)
            await server.wait_learning(p["id"], i, wait, server.next_position(p, answered))
            status = await run_in_threadpool(learned_status, p, i)
        if status == "done":
            rows = await run_in_threadpool(db.learned, p["id"], i)
            return await run_in_threadpool(learned_behaviours, i, rows, "done")
        ready = server.ready_rows(p["id"], i) if status == "running" else {}
        if ready:  # the robots that may be shown already (the first one first)
            return await run_in_threadpool(learned_behaviours, i, list(ready.values()), status)
        return {"status": status}

    def learned_behaviours(i: int, rows: list[dict[str, Any]], status: str) -> dict[str, Any]:
        out = []
        for r in rows:
            out.append(
                {
                    "position": r["position"],
                    "label": f"Robot {_LETTERS[r['position']]}",
                    "replays": [
                        {
                            "scene": rt.scene(i, np.asarray(rp["context"])),
                            "states": rp["states"],
                            **rt.trace(i, rp["states"]),
                        }
                        for rp in r["replays"]
                    ],
                }
            )
        return {"status": status, "behaviours": sorted(out, key=lambda b: b["position"])}

    @app.post("/api/tasks/{task}/answers")
    def answers(p: Participant, task: int, body: AnswersIn) -> dict[str, Any]:
        i = task_index(task)
        names = [s.name for s in cfg.scales]
        if sorted(body.responses) != sorted(names):
            raise HTTPException(422, f"responses must rate exactly the scales {names}")
        bad = {k: v for k, v in body.responses.items() if not 0 <= v < cfg.points}
        if bad:
            raise HTTPException(422, f"answers are 0-based points in [0, {cfg.points - 1}]: {bad}")
        if body.position >= len(cfg.learners):
            raise HTTPException(422, f"position must be < {len(cfg.learners)}")
        learner = cfg.learners[p["learner_order"][body.position]].name
        st = server.state(p)
        values = {k: v + 1 for k, v in body.responses.items()}  # stored 1..points
        if learner in db.answered(p["id"], i):
            mine = {
                a["scale"]: a["value"]
                for a in db.answers(p["id"])
                if a["task"] == i and a["learner"] == learner
            }
            if mine == values:
                return {"state": st}
            raise HTTPException(409, f"Robot {_LETTERS[body.position]} is already rated")
        if st["phase"] != "rate" or st["task"] != i or st["position"] != body.position:
            raise HTTPException(409, f"not expecting answers for position {body.position} now")
        comment = body.comment.strip() if cfg.comments else ""
        db.add_answers(p["id"], i, learner, body.position, values, comment or None)
        return {"state": server.state(p)}

    # ------------------------------------------------------------------ experimenter API
    Exp = Depends(experimenter)

    @app.get("/api/experimenter/progress", dependencies=[Exp])
    def progress() -> dict[str, Any]:
        names = [e.name for e in cfg.learners]
        labels = {e.name: e.label for e in cfg.learners}
        checks: dict[str, list[dict[str, Any]]] = {}
        for c in db.checks():
            checks.setdefault(c["participant"], []).append(c)
        rows = []
        for p in db.participants():
            st = server.state(p)
            mine = checks.get(p["id"], [])
            same = [
                {
                    "task": c["task"],
                    "labels": [labels.get(n, n) for n in q["learners"]],
                    "distance": q["distance"],
                }
                for c in mine
                for q in c["pairs"]
                if q["indistinguishable"]
            ]
            rows.append(
                {
                    "participant": p["id"],
                    "seq": p["seq"],
                    "order": [names[j] for j in p["learner_order"]],
                    "phase": st["phase"],
                    "task": st.get("task"),
                    "demonstrations": sum(
                        db.count_demonstrations(p["id"], i) for i in range(len(cfg.tasks))
                    ),
                    "rated": sum(len(db.answered(p["id"], i)) for i in range(len(cfg.tasks))),
                    "created": p["created"],
                    "finished": p["finished"],
                    "errors": [e for (pid, _), e in server._errors.items() if pid == p["id"]],
                    "indistinguishable": same,
                    "redrawn": sum(c["redraws"] for c in mine),
                    "excluded": any(c["excluded"] for c in mine),
                }
            )
        return {
            "title": cfg.title,
            "participants": rows,
            "learners": [{"name": e.name, "label": e.label} for e in cfg.learners],
            "scales": [s.name for s in cfg.scales],
            "demonstrations_per_participant": sum(t.demonstrations for t in cfg.tasks),
            "ratings_per_participant": len(cfg.tasks) * len(cfg.learners),
            "replay": {
                "posterior": cfg.replay.posterior,
                "threshold": cfg.replay.threshold,
                "on_indistinguishable": cfg.replay.on_indistinguishable,
                "redraws": cfg.replay.redraws,
            },
        }

    @app.get("/api/experimenter/participants/{pid}", dependencies=[Exp])
    def participant_data(pid: Annotated[str, PathParam(max_length=40)]) -> dict[str, Any]:
        p = db.participant(pid)
        if p is None:
            raise HTTPException(404, f"no participant {pid!r}")
        return {
            "participant": p,
            "state": server.state(p),
            "demonstrations": db.demonstrations(pid),
            "learned": db.learned(pid),
            "checks": db.checks(pid),
            "attempts": db.attempts(pid),
            "answers": db.answers(pid),
            "comments": db.comments(pid),
        }

    @app.post("/api/experimenter/participants/{pid}/withdraw", dependencies=[Exp])
    def withdraw(pid: Annotated[str, PathParam(max_length=40)]) -> dict[str, Any]:
        """Delete a participant's data (they withdrew); their session ends with it."""
        if db.participant(pid) is None:
            raise HTTPException(404, f"no participant {pid!r}")
        with server._lock:
            server._errors = {k: v for k, v in server._errors.items() if k[0] != pid}
            server._memos = {k: v for k, v in server._memos.items() if k[0] != pid}
        return {"participant": pid, "deleted_rows": db.withdraw(pid)}

    @app.get("/api/experimenter/stats", dependencies=[Exp])
    def stats() -> dict[str, Any]:
        from ._export import statistics

        return statistics(db, cfg)

    @app.get("/api/experimenter/figure.{ext}", dependencies=[Exp])
    def figure(ext: Literal["png", "svg"]) -> Response:
        from ._export import ratings_figure

        buf = io.BytesIO()
        ratings_figure(db, cfg).savefig(buf, format=ext)
        media = "image/png" if ext == "png" else "image/svg+xml"
        return Response(buf.getvalue(), media_type=media)

    @app.get("/api/experimenter/export/{name}", dependencies=[Exp])
    def export(name: str) -> Response:
        from ._export import csv_text, export_study, tables

        if name == "study.zip":
            with tempfile.TemporaryDirectory() as tmp:
                files = export_study(db, cfg, tmp)
                buf = io.BytesIO()
                with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
                    for f in files:
                        zf.write(f, Path(f).relative_to(tmp).as_posix())
                return Response(
                    buf.getvalue(),
                    media_type="application/zip",
                    headers={"Content-Disposition": 'attachment; filename="study.zip"'},
                )
        stem, _, ext = name.partition(".")
        frames = tables(db, cfg)
        if stem not in frames or ext not in ("csv", "parquet"):
            raise HTTPException(
                404, f"no export {name!r}: study.zip or {{{', '.join(frames)}}}.{{csv,parquet}}"
            )
        if ext == "csv":
            data = csv_text(frames[stem]).encode()
            media = "text/csv"
        else:
            buf = io.BytesIO()
            frames[stem].to_parquet(buf, index=False)
            data, media = buf.getvalue(), "application/vnd.apache.parquet"
        return Response(
            data,
            media_type=media,
            headers={"Content-Disposition": f'attachment; filename="{name}"'},
        )

    @app.get("/api/experimenter/study", dependencies=[Exp])
    def study_file() -> Response:
        return Response(json.dumps(cfg.raw, default=str), media_type="application/json")

    return app
