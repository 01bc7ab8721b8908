"""Async jobs: POST returns an unguessable id at once, the generation runs on the engine in the background, the
result is kept for `job_ttl_s` and then expires (410 while we still remember the id, 404 after that)."""

from __future__ import annotations

import asyncio
import contextlib
import secrets
import time
from collections import OrderedDict
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import Any

from omniskel.model.motion_file import MotionFile
from omniskel.model.request import PIPELINE_STAGES

from . import errors
from .errors import ServiceError
from .metrics import Metrics

# Progress order of a generation (jobs and gRPC streams): the pipeline's stages between queueing and export.
PROGRESS_STAGES = ("queued", *PIPELINE_STAGES, "export")
JOB_STATES = ("queued", "running", "done", "failed", "cancelled")


def progress_of(stage: str) -> float:
    """The share of PROGRESS_STAGES before `stage` (0 for a name it does not know)."""
    return PROGRESS_STAGES.index(stage) / len(PROGRESS_STAGES) if stage in PROGRESS_STAGES else 0.0


@dataclass(eq=False)
class Job:
    id: str
    created_at: float = field(default_factory=time.time)
    state: str = "queued"
    stage: str = "queued"
    finished_at: float | None = None
    result: MotionFile | None = None
    error: ServiceError | None = None
    task: asyncio.Task | None = None

    def set_stage(self, stage: str) -> None:
        if self.state in ("queued", "running"):
            self.state, self.stage = "running", stage

    @property
    def progress(self) -> float:
        if self.state == "done":
            return 1.0
        return progress_of(self.stage)

    def status(self, status_url: str) -> dict[str, Any]:
        body: dict[str, Any] = {
            "id": self.id,
            "status": self.state,
            "stage": self.stage,
            "progress": round(self.progress, 3),
            "created_at": self.created_at,
            "finished_at": self.finished_at,
            "status_url": status_url,
            "result_url": f"{status_url}/result" if self.state == "done" else None,
            "error": self.error.body(None)["error"] if self.error is not None else None,
        }
        if self.result is not None:
            body.update(
                seed=self.result.seed,
                frames=self.result.frames,
                fps=self.result.fps,
                format=self.result.format,
                model_id=self.result.model_id,
            )
        return body


class JobStore:
    """Bounded in-memory store. Finished jobs live for ttl_s; past max_jobs the oldest finished ones go first,
    and when every slot holds unfinished work new jobs are refused (429)."""

    def __init__(self, ttl_s: float, max_jobs: int, metrics: Metrics):
        self.ttl_s = ttl_s
        self.max_jobs = max_jobs
        self.metrics = metrics
        self._jobs: OrderedDict[str, Job] = OrderedDict()
        self._expired: OrderedDict[str, float] = OrderedDict()  # ids of evicted jobs → when (for 410)

    def submit(self, run: Callable[[Callable[[str], None]], Awaitable[MotionFile]]) -> Job:
        """Start run(on_stage) as a job; its ServiceError (or success) is recorded on the job."""
        self.sweep(room=1)
        if len(self._jobs) >= self.max_jobs:
            raise ServiceError(errors.QUEUE_FULL, f"{self.max_jobs} jobs are unfinished; retry later", retry_after_s=5)
        job = Job(id=secrets.token_urlsafe(24))  # 192 random bits
        self._jobs[job.id] = job
        job.task = asyncio.create_task(self._run(job, run), name=f"job-{job.id[:8]}")
        self._update_gauges()
        return job

    async def _run(self, job: Job, run: Callable[[Callable[[str], None]], Awaitable[MotionFile]]) -> None:
        try:
            job.result = await run(job.set_stage)
            job.state = "done"
        except ServiceError as exc:
            job.error = exc
            job.state = "cancelled" if exc.kind is errors.CANCELLED else "failed"
        except asyncio.CancelledError:
            job.state = "cancelled"
            job.error = ServiceError(errors.CANCELLED, "the job was cancelled")
        finally:
            job.finished_at = time.time()
            job.task = None
            self._update_gauges()

    def get(self, job_id: str) -> Job:
        self.sweep()
        job = self._jobs.get(job_id)
        if job is not None:
            return job
        if job_id in self._expired:
            raise ServiceError(errors.GONE, f"job {job_id} expired (results are kept {self.ttl_s:g} s)")
        raise ServiceError(errors.NOT_FOUND, "no such job", [{"loc": ["path", "job_id"], "msg": "unknown job id"}])

    def cancel(self, job_id: str) -> Job:
        """Cancel a queued or running job (its work is dropped from the engine); finished jobs are deleted."""
        job = self.get(job_id)
        if job.task is not None:
            job.task.cancel("user")
        else:
            self._evict(job.id)
        return job

    def sweep(self, room: int = 0) -> None:
        """Evict expired results, then the oldest finished jobs until `room` slots are free."""
        now = time.time()
        for job in [j for j in self._jobs.values() if j.finished_at is not None and now - j.finished_at > self.ttl_s]:
            self._evict(job.id)
        finished = [j for j in self._jobs.values() if j.finished_at is not None]
        while len(self._jobs) > self.max_jobs - room and finished:
            self._evict(finished.pop(0).id)
        while len(self._expired) > 10 * self.max_jobs:
            self._expired.popitem(last=False)

    def _evict(self, job_id: str) -> None:
        if self._jobs.pop(job_id, None) is not None:
            self._expired[job_id] = time.time()
            self.metrics.jobs_evicted.inc()
            self._update_gauges()

    def _update_gauges(self) -> None:
        counts = dict.fromkeys(JOB_STATES, 0)
        for job in self._jobs.values():
            counts[job.state] += 1
        for state, count in counts.items():
            self.metrics.jobs.labels(state).set(count)

    async def close(self) -> None:
        """Cancel unfinished jobs (shutdown: the store is in memory, results do not survive a restart)."""
        tasks = [j.task for j in self._jobs.values() if j.task is not None]
        for task in tasks:
            task.cancel("shutdown")
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
