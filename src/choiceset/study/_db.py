"""The study's store: one SQLite file per study, WAL journal, versioned migrations (private).

Every finished demonstration, learned behaviour and answer is committed in its own transaction
before the request that sent it is answered (``synchronous=FULL``), so killing the server loses
nothing that a participant saw acknowledged. ``PRAGMA user_version`` holds the schema version;
:data:`MIGRATIONS` are applied in order on open and a file written by a newer version is
refused. The database is tied to its study by the study's fingerprint (``meta``), so two
different study files never mix their data in one file.

Arrays are stored as JSON lists (Python's float repr round-trips float64 exactly).
"""

from __future__ import annotations

import json
import os
import sqlite3
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .._errors import ConfigError

__all__ = ["MIGRATIONS", "SCHEMA_VERSION", "StudyDB"]

#: Schema migrations; entry i brings a database from version i to i + 1.
MIGRATIONS: tuple[str, ...] = (
    """
    CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
    CREATE TABLE participants (
        id TEXT PRIMARY KEY,
        seq INTEGER NOT NULL UNIQUE,
        token_hash TEXT NOT NULL UNIQUE,
        learner_order TEXT NOT NULL,
        created REAL NOT NULL,
        finished REAL,
        user_agent TEXT NOT NULL DEFAULT ''
    );
    CREATE TABLE demonstrations (
        participant TEXT NOT NULL REFERENCES participants(id),
        task INTEGER NOT NULL,
        idx INTEGER NOT NULL,
        context TEXT NOT NULL,
        inputs TEXT NOT NULL,
        states TEXT NOT NULL,
        device TEXT NOT NULL,
        created REAL NOT NULL,
        PRIMARY KEY (participant, task, idx)
    );
    CREATE TABLE learned (
        participant TEXT NOT NULL REFERENCES participants(id),
        task INTEGER NOT NULL,
        learner TEXT NOT NULL,
        position INTEGER NOT NULL,
        probs TEXT NOT NULL,
        weights TEXT NOT NULL,
        replays TEXT NOT NULL,
        seconds REAL NOT NULL,
        created REAL NOT NULL,
        PRIMARY KEY (participant, task, learner)
    );
    CREATE TABLE answers (
        participant TEXT NOT NULL REFERENCES participants(id),
        task INTEGER NOT NULL,
        learner TEXT NOT NULL,
        position INTEGER NOT NULL,
        scale TEXT NOT NULL,
        value INTEGER NOT NULL,
        created REAL NOT NULL,
        PRIMARY KEY (participant, task, learner, scale)
    );
    CREATE TABLE comments (
        participant TEXT NOT NULL REFERENCES participants(id),
        task INTEGER NOT NULL,
        learner TEXT NOT NULL,
        text TEXT NOT NULL,
        created REAL NOT NULL,
        PRIMARY KEY (participant, task, learner)
    );
    """,
    # 2: how each replay was planned, the check of a participant's robots, every attempt at a
    # demonstration (redo) and which attempt was kept.
    """
    ALTER TABLE learned ADD COLUMN plan TEXT NOT NULL DEFAULT '{"source": "mean"}';
    ALTER TABLE demonstrations ADD COLUMN attempt INTEGER NOT NULL DEFAULT 0;
    CREATE TABLE checks (
        participant TEXT NOT NULL REFERENCES participants(id),
        task INTEGER NOT NULL,
        check_json TEXT NOT NULL,
        indistinguishable INTEGER NOT NULL,
        excluded INTEGER NOT NULL,
        created REAL NOT NULL,
        PRIMARY KEY (participant, task)
    );
    CREATE TABLE attempts (
        participant TEXT NOT NULL REFERENCES participants(id),
        task INTEGER NOT NULL,
        idx INTEGER NOT NULL,
        attempt INTEGER NOT NULL,
        context TEXT NOT NULL,
        inputs TEXT NOT NULL,
        states TEXT NOT NULL,
        device TEXT NOT NULL,
        created REAL NOT NULL,
        PRIMARY KEY (participant, task, idx, attempt)
    );
    """,
)
SCHEMA_VERSION = len(MIGRATIONS)


class StudyDB:
    """Thread-safe access to one study's SQLite file: writes go through one connection,
    serialised by a lock; reads use one connection per thread (WAL readers never wait for
    a writer)."""

    def __init__(self, path: str | Path, fingerprint: str, title: str = "") -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise ConfigError(f"database {str(self.path)!r}: is a folder, not a file")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:  # a new file is private (0600): participants' data; SQLite's -wal/-shm follow it
            os.close(os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        except FileExistsError:
            pass
        except OSError as exc:
            raise ConfigError(f"database {str(self.path)!r}: cannot create it ({exc})") from None
        try:
            conn = sqlite3.connect(
                self.path, check_same_thread=False, isolation_level=None, timeout=30.0
            )
            version = conn.execute("PRAGMA user_version").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            raise ConfigError(
                f"database {str(self.path)!r}: not a study database ({exc})"
            ) from None
        if version > SCHEMA_VERSION:
            conn.close()
            raise ConfigError(
                f"database {str(self.path)!r}: schema version {version} is newer than this "
                f"choiceset's ({SCHEMA_VERSION}); upgrade choiceset"
            )
        self._conn = conn
        self._lock = threading.Lock()
        self._local = threading.local()
        self._readers: list[sqlite3.Connection] = []
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("PRAGMA synchronous=FULL")
        conn.execute("PRAGMA foreign_keys=ON")
        for v in range(version, SCHEMA_VERSION):  # each migration is one transaction
            conn.executescript(f"BEGIN; {MIGRATIONS[v]} PRAGMA user_version={v + 1}; COMMIT;")
        with self.transaction() as cur:
            row = cur.execute("SELECT value FROM meta WHERE key='fingerprint'").fetchone()
            if row is None:
                cur.execute("INSERT INTO meta VALUES ('fingerprint', ?)", (fingerprint,))
                cur.execute("INSERT INTO meta VALUES ('title', ?)", (title,))
                cur.execute("INSERT INTO meta VALUES ('created', ?)", (repr(time.time()),))
            elif row[0] != fingerprint:
                raise ConfigError(
                    f"database {str(self.path)!r} holds another study's data (its study file "
                    "differs from this one); give this study its own --db file"
                )

    def close(self) -> None:
        with self._lock:
            for r in self._readers:
                r.close()
            self._readers.clear()
            self._conn.close()

    def _reader(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(
                self.path, check_same_thread=False, isolation_level=None, timeout=30.0
            )
            conn.execute("PRAGMA query_only=ON")
            self._local.conn = conn
            with self._lock:
                self._readers.append(conn)
        return conn

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Cursor]:
        """A write transaction (``BEGIN IMMEDIATE`` ... ``COMMIT``), rolled back on error."""
        with self._lock:
            cur = self._conn.cursor()
            if not self._conn.in_transaction:
                cur.execute("BEGIN IMMEDIATE")
            try:
                yield cur
            except BaseException:
                if self._conn.in_transaction:
                    cur.execute("ROLLBACK")
                raise
            else:
                if self._conn.in_transaction:
                    cur.execute("COMMIT")
            finally:
                cur.close()

    def query(self, sql: str, params: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        """Rows of a read-only statement (this thread's reader connection)."""
        return list(self._reader().execute(sql, params).fetchall())

    # ---------------------------------------------------------------- participants
    def add_participant(
        self, pid: str, token_hash: str, order_of: Any, user_agent: str
    ) -> tuple[int, list[int]]:
        """Enrol a participant; ``order_of(seq)`` gives the learner order of number ``seq``."""
        with self.transaction() as cur:
            seq = cur.execute("SELECT COALESCE(MAX(seq) + 1, 0) FROM participants").fetchone()[0]
            order = [int(i) for i in order_of(seq)]
            cur.execute(
                "INSERT INTO participants (id, seq, token_hash, learner_order, created, "
                "user_agent) VALUES (?, ?, ?, ?, ?, ?)",
                (pid, seq, token_hash, json.dumps(order), time.time(), user_agent[:300]),
            )
        return seq, order

    def participant_by_token(self, token_hash: str) -> dict[str, Any] | None:
        rows = self.query(
            "SELECT id, seq, learner_order, created, finished FROM participants "
            "WHERE token_hash = ?",
            (token_hash,),
        )
        return _participant(rows[0]) if rows else None

    def participant(self, pid: str) -> dict[str, Any] | None:
        rows = self.query(
            "SELECT id, seq, learner_order, created, finished FROM participants WHERE id = ?",
            (pid,),
        )
        return _participant(rows[0]) if rows else None

    def participants(self) -> list[dict[str, Any]]:
        rows = self.query(
            "SELECT id, seq, learner_order, created, finished FROM participants ORDER BY seq"
        )
        return [_participant(r) for r in rows]

    def withdraw(self, pid: str) -> int:
        """Delete every row of a participant (all tables, one transaction); rows deleted."""
        n = 0
        with self.transaction() as cur:
            for table in (
                "comments",
                "answers",
                "checks",
                "learned",
                "attempts",
                "demonstrations",
            ):
                n += cur.execute(f"DELETE FROM {table} WHERE participant = ?", (pid,)).rowcount
            n += cur.execute("DELETE FROM participants WHERE id = ?", (pid,)).rowcount
        return n

    def set_finished(self, pid: str) -> None:
        with self.transaction() as cur:
            cur.execute(
                "UPDATE participants SET finished = ? WHERE id = ? AND finished IS NULL",
                (time.time(), pid),
            )

    # ---------------------------------------------------------------- demonstrations
    def add_demonstration(
        self,
        pid: str,
        task: int,
        idx: int,
        context: list[float],
        inputs: list[list[float]],
        states: list[list[float]],
        device: str,
        attempt: int | None = None,
    ) -> bool:
        """Store one demonstration; ``False`` (nothing written) when it already exists.
        ``attempt``: the stored attempt it is (:meth:`add_attempt`); ``None`` stores the run as
        a new attempt too (a demonstration recorded without a redo)."""
        with self.transaction() as cur:
            if attempt is None:
                attempt = int(
                    cur.execute(
                        "SELECT COUNT(*) FROM attempts WHERE participant = ? AND task = ? "
                        "AND idx = ?",
                        (pid, task, idx),
                    ).fetchone()[0]
                )
                blob = (json.dumps(context), json.dumps(inputs), json.dumps(states))
                cur.execute(
                    "INSERT OR IGNORE INTO attempts VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (pid, task, idx, attempt, *blob, device, time.time()),
                )
            try:
                cur.execute(
                    "INSERT INTO demonstrations VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        pid,
                        task,
                        idx,
                        json.dumps(context),
                        json.dumps(inputs),
                        json.dumps(states),
                        device,
                        time.time(),
                        attempt,
                    ),
                )
            except sqlite3.IntegrityError:
                return False
        return True

    def add_attempt(
        self,
        pid: str,
        task: int,
        idx: int,
        context: list[float],
        inputs: list[list[float]],
        states: list[list[float]],
        device: str,
    ) -> int:
        """Store one attempt at demonstration ``idx``; returns its number (0, 1, ...)."""
        with self.transaction() as cur:
            n = int(
                cur.execute(
                    "SELECT COUNT(*) FROM attempts WHERE participant = ? AND task = ? AND idx = ?",
                    (pid, task, idx),
                ).fetchone()[0]
            )
            cur.execute(
                "INSERT INTO attempts VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    pid,
                    task,
                    idx,
                    n,
                    json.dumps(context),
                    json.dumps(inputs),
                    json.dumps(states),
                    device,
                    time.time(),
                ),
            )
        return n

    def count_attempts(self, pid: str, task: int, idx: int) -> int:
        return int(
            self.query(
                "SELECT COUNT(*) FROM attempts WHERE participant = ? AND task = ? AND idx = ?",
                (pid, task, idx),
            )[0][0]
        )

    def attempts(
        self, pid: str | None = None, task: int | None = None, idx: int | None = None
    ) -> list[dict[str, Any]]:
        """Every stored attempt, with ``used`` true for the one kept as the demonstration."""
        where, params = _where(participant=pid, task=task, idx=idx)
        rows = self.query(
            "SELECT participant, task, idx, attempt, context, inputs, states, device, created "
            "FROM attempts" + where + " ORDER BY participant, task, idx, attempt",
            params,
        )
        used = {
            (r[0], r[1], r[2]): r[3]
            for r in self.query(
                "SELECT participant, task, idx, attempt FROM demonstrations" + where, params
            )
        }
        keys = ("participant", "task", "idx", "attempt", "context", "inputs", "states")
        out = []
        for r in rows:
            d = dict(zip(keys, r[:7], strict=True))
            for k in ("context", "inputs", "states"):
                d[k] = json.loads(d[k])
            d["device"], d["created"] = r[7], r[8]
            d["used"] = used.get((r[0], r[1], r[2])) == r[3]
            out.append(d)
        return out

    def demonstrations(self, pid: str | None = None, task: int | None = None) -> list[dict]:
        sql = (
            "SELECT participant, task, idx, context, inputs, states, device, created, attempt "
            "FROM demonstrations"
        )
        where, params = _where(participant=pid, task=task)
        rows = self.query(sql + where + " ORDER BY participant, task, idx", params)
        keys = (
            "participant",
            "task",
            "idx",
            "context",
            "inputs",
            "states",
            "device",
            "created",
            "attempt",
        )
        out = []
        for r in rows:
            d = dict(zip(keys, r, strict=True))
            for k in ("context", "inputs", "states"):
                d[k] = json.loads(d[k])
            out.append(d)
        return out

    def count_demonstrations(self, pid: str, task: int) -> int:
        return int(
            self.query(
                "SELECT COUNT(*) FROM demonstrations WHERE participant = ? AND task = ?",
                (pid, task),
            )[0][0]
        )

    # ---------------------------------------------------------------- learned behaviours
    def add_learned(
        self,
        pid: str,
        task: int,
        rows: list[dict[str, Any]],
        check: dict[str, Any] | None = None,
    ) -> None:
        """Store every learner's result of one (participant, task) and the check of their
        replays in one transaction."""
        with self.transaction() as cur:
            if check is not None:
                cur.execute(
                    "INSERT OR REPLACE INTO checks VALUES (?, ?, ?, ?, ?, ?)",
                    (
                        pid,
                        task,
                        json.dumps(check),
                        int(bool(check["indistinguishable"])),
                        int(bool(check["excluded"])),
                        time.time(),
                    ),
                )
            for r in rows:
                cur.execute(
                    "INSERT OR REPLACE INTO learned (participant, task, learner, position, "
                    "probs, weights, replays, seconds, created, plan) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (
                        pid,
                        task,
                        r["learner"],
                        r["position"],
                        json.dumps(r["probs"]),
                        json.dumps(r["weights"]),
                        json.dumps(r["replays"]),
                        r["seconds"],
                        time.time(),
                        json.dumps(r.get("plan", {"source": "mean"})),
                    ),
                )

    def checks(self, pid: str | None = None, task: int | None = None) -> list[dict[str, Any]]:
        """The stored checks of the robots' replays (one per participant and task)."""
        where, params = _where(participant=pid, task=task)
        rows = self.query(
            "SELECT participant, task, check_json FROM checks"
            + where
            + " ORDER BY participant, task",
            params,
        )
        return [{"participant": r[0], "task": r[1], **json.loads(r[2])} for r in rows]

    def count_learned(self, pid: str, task: int) -> int:
        return int(
            self.query(
                "SELECT COUNT(*) FROM learned WHERE participant = ? AND task = ?", (pid, task)
            )[0][0]
        )

    def learned(self, pid: str | None = None, task: int | None = None) -> list[dict[str, Any]]:
        where, params = _where(participant=pid, task=task)
        rows = self.query(
            "SELECT participant, task, learner, position, probs, weights, replays, seconds, plan "
            "FROM learned" + where + " ORDER BY participant, task, position",
            params,
        )
        keys = ("participant", "task", "learner", "position", "probs", "weights", "replays")
        out = []
        for r in rows:
            d = dict(zip(keys, r[:7], strict=True))
            for k in ("probs", "weights", "replays"):
                d[k] = json.loads(d[k])
            d["seconds"] = r[7]
            d["plan"] = json.loads(r[8])
            out.append(d)
        return out

    # ---------------------------------------------------------------- answers
    def add_answers(
        self,
        pid: str,
        task: int,
        learner: str,
        position: int,
        values: dict[str, int],
        comment: str | None,
    ) -> bool:
        """Store one questionnaire (all scales and the comment) at once; ``False`` when the
        participant already answered it (the first answers stand)."""
        now = time.time()
        with self.transaction() as cur:
            done = cur.execute(
                "SELECT COUNT(*) FROM answers WHERE participant = ? AND task = ? AND learner = ?",
                (pid, task, learner),
            ).fetchone()[0]
            if done:
                return False
            for scale, value in values.items():
                cur.execute(
                    "INSERT INTO answers VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (pid, task, learner, position, scale, int(value), now),
                )
            if comment is not None:
                cur.execute(
                    "INSERT INTO comments VALUES (?, ?, ?, ?, ?)",
                    (pid, task, learner, comment, now),
                )
        return True

    def answered(self, pid: str, task: int) -> set[str]:
        rows = self.query(
            "SELECT DISTINCT learner FROM answers WHERE participant = ? AND task = ?", (pid, task)
        )
        return {r[0] for r in rows}

    def answers(self, pid: str | None = None) -> list[dict[str, Any]]:
        where, params = _where(participant=pid)
        rows = self.query(
            "SELECT participant, task, learner, position, scale, value, created FROM answers"
            + where
            + " ORDER BY participant, task, position, scale",
            params,
        )
        keys = ("participant", "task", "learner", "position", "scale", "value", "created")
        return [dict(zip(keys, r, strict=True)) for r in rows]

    def comments(self, pid: str | None = None) -> list[dict[str, Any]]:
        where, params = _where(participant=pid)
        rows = self.query(
            "SELECT participant, task, learner, text, created FROM comments"
            + where
            + " ORDER BY participant, task, learner",
            params,
        )
        keys = ("participant", "task", "learner", "text", "created")
        return [dict(zip(keys, r, strict=True)) for r in rows]


def _participant(row: tuple[Any, ...]) -> dict[str, Any]:
    return {
        "id": row[0],
        "seq": row[1],
        "learner_order": json.loads(row[2]),
        "created": row[3],
        "finished": row[4],
    }


def _where(**cols: Any) -> tuple[str, tuple[Any, ...]]:
    parts = [(k, v) for k, v in cols.items() if v is not None]
    if not parts:
        return "", ()
    return " WHERE " + " AND ".join(f"{k} = ?" for k, _ in parts), tuple(v for _, v in parts)
