"""SQLite storage of sessions and their traces (one file, WAL mode).

A session row holds what the service must remember between observations (the
backend, the fixed ring order, the retry state); each answered observation
appends one trace row, in the same transaction that updates the session, so a
crash never leaves a trace without its session state. Nothing is written for
an observation that was rejected.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

_SCHEMA = """
CREATE TABLE IF NOT EXISTS sessions (
    id TEXT PRIMARY KEY,
    backend TEXT NOT NULL,
    task TEXT NOT NULL DEFAULT 'peg_and_ring',
    sequence TEXT,
    ring_order TEXT,
    retry TEXT NOT NULL,
    last_decision TEXT,
    observation_count INTEGER NOT NULL DEFAULT 0,
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS trace (
    session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    position INTEGER NOT NULL,
    observation TEXT NOT NULL,
    decision TEXT NOT NULL,
    action TEXT NOT NULL,
    rule TEXT,
    elapsed_ms REAL NOT NULL,
    recorded_at TEXT NOT NULL,
    request_key TEXT,
    PRIMARY KEY (session_id, position)
);
CREATE UNIQUE INDEX IF NOT EXISTS trace_request_key ON trace (session_id, request_key)
    WHERE request_key IS NOT NULL;
"""

#: Columns added since the first release, with their definitions: a database written by
#: an earlier version gains them when it is opened (its sessions keep their data).
_ADDED_COLUMNS = {"sessions": {"task": "TEXT NOT NULL DEFAULT 'peg_and_ring'"}}

_LOCK_STRIPES = 64


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _dumps(value: object) -> str | None:
    return None if value is None else json.dumps(value, separators=(",", ":"))


def _loads(text: str | None) -> object:
    return None if text is None else json.loads(text)


@dataclass(frozen=True)
class SessionRecord:
    """A stored session. JSON-valued fields are already decoded."""

    id: str
    backend: str
    task: str
    sequence: list[str] | None
    ring_order: list[str] | None
    retry: dict
    last_decision: dict | None
    observation_count: int
    created_at: str
    updated_at: str


@dataclass(frozen=True)
class TraceEntry:
    """One answered observation of a session's trace."""

    position: int
    observation: dict
    decision: dict
    rule: str | None
    elapsed_ms: float
    recorded_at: str


class Store:
    """Sessions and traces in one SQLite file.

    Parameters
    ----------
    path : Path
        The database file; its folder is created when missing.

    One connection, guarded by a lock, serves every thread; the WAL journal and
    ``synchronous=FULL`` make each committed observation durable.
    ``session_lock(id)`` serialises the read-decide-write cycle of one session.
    The connection opens on first use and again after ``close``.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self._lock = threading.RLock()
        self._session_locks = tuple(threading.Lock() for _ in range(_LOCK_STRIPES))
        self._connection: sqlite3.Connection | None = None

    @property
    def _db(self) -> sqlite3.Connection:
        with self._lock:
            if self._connection is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
                db.row_factory = sqlite3.Row
                db.execute("PRAGMA journal_mode=WAL")
                db.execute("PRAGMA synchronous=FULL")
                db.execute("PRAGMA foreign_keys=ON")
                db.execute("PRAGMA busy_timeout=5000")
                db.executescript(_SCHEMA)
                for table, columns in _ADDED_COLUMNS.items():
                    present = {row["name"] for row in db.execute(f"PRAGMA table_info({table})")}
                    for name, definition in columns.items():
                        if name not in present:
                            db.execute(f"ALTER TABLE {table} ADD COLUMN {name} {definition}")
                self._connection = db
            return self._connection

    def close(self) -> None:
        """Close the connection (the next use opens it again)."""
        with self._lock:
            if self._connection is not None:
                self._connection.close()
                self._connection = None

    @property
    def journal_mode(self) -> str:
        """SQLite's journal mode of the file (``wal``)."""
        with self._lock:
            return self._db.execute("PRAGMA journal_mode").fetchone()[0]

    @contextmanager
    def session_lock(self, session_id: str) -> Iterator[None]:
        """Hold while reading, deciding for and writing one session."""
        lock = self._session_locks[hash(session_id) % _LOCK_STRIPES]
        with lock:
            yield

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            db = self._db
            db.execute("BEGIN IMMEDIATE")
            try:
                yield db
            except BaseException:
                db.execute("ROLLBACK")
                raise
            db.execute("COMMIT")

    def create_session(
        self, backend: str, task: str, sequence: list[str] | None, retry: dict
    ) -> SessionRecord:
        """Store a new session and return it."""
        now = _now()
        session_id = uuid.uuid4().hex
        order = list(sequence) if sequence is not None else None
        with self._transaction() as db:
            db.execute(
                "INSERT INTO sessions (id, backend, task, sequence, ring_order, retry, created_at,"
                " updated_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    session_id,
                    backend,
                    task,
                    _dumps(sequence),
                    _dumps(order),
                    _dumps(retry),
                    now,
                    now,
                ),
            )
        return SessionRecord(session_id, backend, task, sequence, order, retry, None, 0, now, now)

    def get_session(self, session_id: str) -> SessionRecord | None:
        """The session, or None when there is none with this id."""
        with self._lock:
            row = self._db.execute("SELECT * FROM sessions WHERE id = ?", (session_id,)).fetchone()
        if row is None:
            return None
        return SessionRecord(
            id=row["id"],
            backend=row["backend"],
            task=row["task"],
            sequence=_loads(row["sequence"]),
            ring_order=_loads(row["ring_order"]),
            retry=_loads(row["retry"]),
            last_decision=_loads(row["last_decision"]),
            observation_count=row["observation_count"],
            created_at=row["created_at"],
            updated_at=row["updated_at"],
        )

    def delete_session(self, session_id: str) -> bool:
        """Delete the session and its trace; False when there was none."""
        with self._transaction() as db:
            cursor = db.execute("DELETE FROM sessions WHERE id = ?", (session_id,))
        return cursor.rowcount > 0

    def record(
        self,
        session: SessionRecord,
        observation: dict,
        decision: dict,
        ring_order: list[str] | None,
        retry: dict,
        key: str | None = None,
    ) -> int:
        """Append one answered observation and the session's new state, atomically.

        ``key`` is the request's Idempotency-Key (see ``find_by_key``).
        Returns the entry's position in the trace. Raises ``KeyError`` when the session was deleted meanwhile.
        """
        now = _now()
        position = session.observation_count
        with self._transaction() as db:
            updated = db.execute(
                "UPDATE sessions SET ring_order = ?, retry = ?, last_decision = ?,"
                " observation_count = observation_count + 1, updated_at = ?"
                " WHERE id = ? AND observation_count = ?",
                (_dumps(ring_order), _dumps(retry), _dumps(decision), now, session.id, position),
            )
            if updated.rowcount != 1:
                raise KeyError(session.id)
            db.execute(
                "INSERT INTO trace (session_id, position, observation, decision, action, rule,"
                " elapsed_ms, recorded_at, request_key) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    session.id,
                    position,
                    _dumps(observation),
                    _dumps(decision),
                    decision["action"],
                    decision.get("rule"),
                    float(decision.get("elapsed_ms", 0.0)),
                    now,
                    key,
                ),
            )
        return position

    def action_counts(self, session_id: str) -> dict[str, int]:
        """How many decisions of each action the session's trace holds."""
        with self._lock:
            rows = self._db.execute(
                "SELECT action, COUNT(*) FROM trace WHERE session_id = ? GROUP BY action"
                " ORDER BY action",
                (session_id,),
            ).fetchall()
        return {action: count for action, count in rows}

    def find_by_key(self, session_id: str, key: str) -> TraceEntry | None:
        """The trace entry recorded for the request with Idempotency-Key ``key``."""
        rows = self._trace_rows("AND request_key = ?", (session_id, key, 1, 0))
        return rows[0] if rows else None

    def trace(self, session_id: str, offset: int = 0, limit: int | None = None) -> list[TraceEntry]:
        """The session's trace entries in order, from ``offset``, at most ``limit``."""
        return self._trace_rows("", (session_id, -1 if limit is None else limit, offset))

    def _trace_rows(self, condition: str, parameters: tuple) -> list[TraceEntry]:
        with self._lock:
            rows = self._db.execute(
                "SELECT position, observation, decision, rule, elapsed_ms, recorded_at FROM trace"
                f" WHERE session_id = ? {condition} ORDER BY position LIMIT ? OFFSET ?",
                parameters,
            ).fetchall()
        return [
            TraceEntry(
                position=row["position"],
                observation=json.loads(row["observation"]),
                decision=json.loads(row["decision"]),
                rule=row["rule"],
                elapsed_ms=row["elapsed_ms"],
                recorded_at=row["recorded_at"],
            )
            for row in rows
        ]
