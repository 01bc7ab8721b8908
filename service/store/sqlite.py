"""The embedded job store: one SQLite file in WAL mode (readers never wait for the writer), safe for several
processes on one host. A claim is a `claimed_at`/`claimed_by` pair written under BEGIN IMMEDIATE."""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Callable
from pathlib import Path

from . import CANCELLED_ERROR, JobRecord, Limits, OwnerQuotaError, SharedCancel, StoreFullError

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    owner TEXT NOT NULL,
    request TEXT NOT NULL,
    created_at REAL NOT NULL,
    state TEXT NOT NULL,
    stage TEXT NOT NULL,
    finished_at REAL,
    expired_at REAL,
    cancel_requested INTEGER NOT NULL DEFAULT 0,
    meta TEXT,
    error TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    claimed_by TEXT,
    claimed_at REAL,
    result BLOB,
    result_bytes INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS jobs_queue ON jobs (state, created_at);
CREATE INDEX IF NOT EXISTS jobs_finished ON jobs (finished_at) WHERE result IS NOT NULL;
-- registered rigs (issue 22): the table `rigs`, made by store/rigs.py
"""
RECORD_COLUMNS = (
    "id, owner, request, created_at, state, stage, finished_at, expired_at, cancel_requested, meta, error, attempts"
)


def _record(row: tuple) -> JobRecord:
    (job_id, owner, request, created, state, stage, finished, expired, cancel, meta, error, attempts) = row
    return JobRecord(
        id=job_id,
        owner=owner,
        request=json.loads(request),
        created_at=created,
        state=state,
        stage=stage,
        finished_at=finished,
        expired_at=expired,
        cancel_requested=bool(cancel),
        meta=json.loads(meta) if meta else None,
        error=json.loads(error) if error else None,
        attempts=attempts,
    )


class SqliteStore(SharedCancel):
    def __init__(self, path: Path, limits: Limits):
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.limits = limits
        self._lock = threading.Lock()  # one connection, used from the default thread pool
        self._db = sqlite3.connect(path, isolation_level=None, check_same_thread=False, timeout=30)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: durable across a process crash
        self._db.executescript(SCHEMA)

    def _write(self, sql: str, args: tuple = ()) -> None:
        with self._lock:
            self._db.execute(sql, args)

    def enqueue(self, job: JobRecord, max_unfinished: int, max_per_owner: int) -> None:
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                (unfinished,) = self._db.execute(
                    "SELECT count(*) FROM jobs WHERE state IN ('queued', 'running')"
                ).fetchone()
                if unfinished >= max_unfinished:
                    raise StoreFullError(f"{unfinished} jobs are unfinished")
                (owned,) = self._db.execute(
                    "SELECT count(*) FROM jobs WHERE state IN ('queued', 'running') AND owner = ?", (job.owner,)
                ).fetchone()
                if owned >= max_per_owner:
                    raise OwnerQuotaError(f"this key has {owned} unfinished jobs")
                self._db.execute(
                    "INSERT INTO jobs (id, owner, request, created_at, state, stage) VALUES (?, ?, ?, ?, ?, ?)",
                    (job.id, job.owner, json.dumps(job.request), job.created_at, job.state, job.stage),
                )
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise

    def claim(self, worker: str, visibility_s: float) -> JobRecord | None:
        now = time.time()
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                self._db.execute(  # cancelled while its replica died with it
                    "UPDATE jobs SET state = 'cancelled', finished_at = ?, error = ? WHERE cancel_requested = 1"
                    " AND state IN ('queued', 'running') AND claimed_at < ?",
                    (now, json.dumps(CANCELLED_ERROR), now - visibility_s),
                )
                row = self._db.execute(
                    "SELECT id FROM jobs WHERE cancel_requested = 0 AND (state = 'queued' AND claimed_at IS NULL"
                    " OR state IN ('queued', 'running') AND claimed_at < ?) ORDER BY created_at LIMIT 1",
                    (now - visibility_s,),
                ).fetchone()
                if row is None:
                    self._db.execute("COMMIT")
                    return None
                self._db.execute(
                    "UPDATE jobs SET claimed_by = ?, claimed_at = ?, attempts = attempts + 1 WHERE id = ?",
                    (worker, now, row[0]),
                )
                record = self._db.execute(f"SELECT {RECORD_COLUMNS} FROM jobs WHERE id = ?", row).fetchone()
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
        return _record(record)

    def keep(self, job_id: str, worker: str, stage: str) -> bool:
        with self._lock:
            self._db.execute(
                "UPDATE jobs SET claimed_at = ?, state = 'running', stage = ? WHERE id = ? AND claimed_by = ?",
                (time.time(), stage, job_id, worker),
            )
            row = self._db.execute("SELECT cancel_requested FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return row is not None and not row[0]

    def finish(self, job: JobRecord, result: bytes | None) -> None:
        self._write(
            "UPDATE jobs SET state = ?, stage = ?, finished_at = ?, meta = ?, error = ?, result = ?, result_bytes = ?,"
            " claimed_by = NULL, claimed_at = NULL WHERE id = ?",
            (
                job.state,
                job.stage,
                job.finished_at,
                json.dumps(job.meta) if job.meta is not None else None,
                json.dumps(job.error) if job.error is not None else None,
                result,
                len(result or b""),
                job.id,
            ),
        )

    def release(self, job_id: str) -> None:
        self._write("UPDATE jobs SET claimed_by = NULL, claimed_at = NULL WHERE id = ?", (job_id,))

    def get(self, job_id: str) -> JobRecord | None:
        with self._lock:
            row = self._db.execute(f"SELECT {RECORD_COLUMNS} FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return _record(row) if row is not None else None

    def result(self, job_id: str) -> bytes | None:
        with self._lock:
            row = self._db.execute("SELECT result FROM jobs WHERE id = ?", (job_id,)).fetchone()
        return row[0] if row is not None else None

    def _cancel_unfinished(self, job_id: str) -> None:
        with self._lock:
            self._db.execute(
                "UPDATE jobs SET state = 'cancelled', finished_at = ?, error = ? WHERE id = ? AND state = 'queued'"
                " AND claimed_at IS NULL",
                (time.time(), json.dumps(CANCELLED_ERROR), job_id),
            )
            self._db.execute(
                "UPDATE jobs SET cancel_requested = 1 WHERE id = ? AND state IN ('queued', 'running')", (job_id,)
            )

    def _expire(self, job_id: str, now: float) -> None:
        self._write(
            "UPDATE jobs SET result = NULL, result_bytes = 0, expired_at = ? WHERE id = ? AND expired_at IS NULL",
            (now, job_id),
        )

    def sweep(self) -> int:
        now, limits = time.time(), self.limits
        with self._lock:
            expired = self._db.execute(
                "UPDATE jobs SET result = NULL, result_bytes = 0, expired_at = ?"
                " WHERE expired_at IS NULL AND finished_at < ?",
                (now, now - limits.ttl_s),
            ).rowcount
            (total,) = self._db.execute("SELECT coalesce(sum(result_bytes), 0) FROM jobs").fetchone()
            while total > limits.max_total_result_bytes:
                row = self._db.execute(
                    "SELECT id, result_bytes FROM jobs WHERE result_bytes > 0 ORDER BY finished_at LIMIT 1"
                ).fetchone()
                self._db.execute(
                    "UPDATE jobs SET result = NULL, result_bytes = 0, expired_at = ? WHERE id = ?", (now, row[0])
                )
                total -= row[1]
                expired += 1
            self._db.execute("DELETE FROM jobs WHERE expired_at < ?", (now - limits.tombstone_s,))
        return expired

    def counts(self) -> dict[str, int]:
        with self._lock:
            rows = self._db.execute(
                "SELECT state, count(*) FROM jobs WHERE expired_at IS NULL GROUP BY state"
            ).fetchall()
        return dict(rows)

    def listen(self, on_finished: Callable[[str], None]) -> None:
        """Nothing to announce across processes; this process's own finishes wake its waiters directly."""

    def close(self) -> None:
        with self._lock:
            self._db.close()
