"""Where async jobs and their results live, shared by every replica that points at the same store.

One small interface, two backends: SQLite (a file in OMNISKEL_DATA_DIR, WAL mode; the embedded default) and
Redis (OMNISKEL_STORE=redis://…, when replicas share work). A job is a `JobRecord`; its result file is kept
apart (`result`), capped in size per job and in total, and expires `ttl_s` after the job finished. An expired or
evicted job leaves a tombstone (`expired_at`) so a poll can tell "gone" (410) from "never was" (404).

Work queue: `enqueue` makes a job durable and claimable; `claim` hands the oldest unclaimed job (or one whose
claim is older than the visibility timeout: its replica died) to one worker; `keep` renews a claim (and records the stage); `finish`
stores the outcome and acknowledges the claim. Execution is at-least-once: generation is seeded, so a re-run
gives the same file.

Registered rigs (issue 22) live next to the jobs, in their own module (rigs.py): the SQLite table `rigs` and the
Redis key prefix `omniskel:rig:`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from ..settings import Settings

UNFINISHED = ("queued", "running")
FINISHED = ("done", "failed", "cancelled")
CANCELLED_ERROR = {"code": "cancelled", "message": "the job was cancelled", "details": []}


class StoreFullError(Exception):
    """The store holds as many unfinished jobs as it may (the caller answers 429)."""


class OwnerQuotaError(StoreFullError):
    """This owner (API key) holds its share of the unfinished jobs (429 quota_exceeded)."""


@dataclass
class JobRecord:
    id: str
    owner: str  # who may see the job: a digest of the API key that made it ("" when auth is off)
    request: dict[str, Any]  # {"body": the validated body as JSON, "format": the negotiated file format}
    created_at: float
    state: str = "queued"  # queued, running, done, failed, cancelled
    stage: str = "queued"
    finished_at: float | None = None
    expired_at: float | None = None  # set when the result was dropped (TTL or the total-size cap)
    cancel_requested: bool = False  # DELETE while unfinished: the replica running it drops the work
    meta: dict[str, Any] | None = None  # the result file's MotionFile fields except data
    error: dict[str, Any] | None = None  # {"code", "message", "details"} (errors.py)
    attempts: int = 0  # claims so far (> 1: a replica died with the job)


class JobStore(Protocol):
    """What the job service needs from a store. Every method is synchronous (run them off the event loop)."""

    def enqueue(self, job: JobRecord, max_unfinished: int, max_per_owner: int) -> None:
        """Store `job` durably and make it claimable; StoreFullError past `max_unfinished` unfinished jobs,
        OwnerQuotaError past `max_per_owner` of the job's owner."""

    def claim(self, worker: str, visibility_s: float) -> JobRecord | None:
        """The next job for `worker`: the oldest queued one, or one claimed more than visibility_s ago."""

    def keep(self, job_id: str, worker: str, stage: str) -> bool:
        """Renew `worker`'s claim on a running job and record its stage; False when the job was cancelled."""

    def finish(self, job: JobRecord, result: bytes | None) -> None:
        """Store the outcome (state, meta, error and the file) and acknowledge the claim."""

    def release(self, job_id: str) -> None:
        """Give a claimed job back to the queue (shutdown): another replica takes it at once."""

    def get(self, job_id: str) -> JobRecord | None: ...

    def result(self, job_id: str) -> bytes | None: ...

    def cancel(self, job_id: str) -> JobRecord | None:
        """Queued: cancelled at once; running: flagged for its replica; finished: deleted (a tombstone stays)."""

    def sweep(self) -> int:
        """Expire results past their TTL and beyond the total-size cap; returns how many were dropped."""

    def counts(self) -> dict[str, int]:
        """Jobs per state (the `omniskel_jobs` gauge)."""

    def listen(self, on_finished: Callable[[str], None]) -> None:
        """Call on_finished(job_id), from a thread of the store's, whenever any replica finishes a job (Redis:
        pub/sub). SQLite announces nothing: a waiting fetch on another process polls."""

    def close(self) -> None: ...


class SharedCancel:
    """`cancel` as every store means it, for the backends to inherit: an unknown or already expired job is
    returned as it is, a finished one's result is dropped now (a tombstone stays), and an unfinished one goes to
    the backend's `_cancel_unfinished` (queued and unclaimed: cancelled at once; else flagged for its replica)."""

    def cancel(self, job_id: str) -> JobRecord | None:
        record = self.get(job_id)
        if record is None or record.expired_at is not None:
            return record
        if record.state in FINISHED:
            self._expire(job_id, time.time())
            return record
        self._cancel_unfinished(job_id)
        return self.get(job_id)

    def get(self, job_id: str) -> JobRecord | None:
        raise NotImplementedError

    def _expire(self, job_id: str, now: float) -> None:
        raise NotImplementedError

    def _cancel_unfinished(self, job_id: str) -> None:
        raise NotImplementedError


@dataclass(frozen=True)
class Limits:
    ttl_s: float  # a finished job's result is kept this long
    max_result_bytes: int  # one result larger than this fails its job
    max_total_result_bytes: int  # past this the oldest results are dropped
    tombstone_s: float  # how long an expired id is still answered with 410

    @classmethod
    def of(cls, settings: Settings) -> Limits:
        return cls(
            settings.job_ttl_s, settings.max_result_bytes, settings.max_total_result_bytes, 10 * settings.job_ttl_s
        )


def open_store(settings: Settings) -> JobStore:
    """The store the settings name: Redis for a redis:// URL, else SQLite in the data directory."""
    limits = Limits.of(settings)
    if settings.store.startswith(("redis://", "rediss://", "unix://")):
        from .redis import RedisStore

        return RedisStore(settings.store, limits)
    from .sqlite import SqliteStore

    return SqliteStore(settings.data_dir / "omniskel.sqlite3", limits)
