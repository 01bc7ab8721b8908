"""Prometheus metrics of one server process (prefix omniskel_, base units, `_total` counters).

Each server owns its registry, so several servers in one test process do not collide.
"""

from __future__ import annotations

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    Info,
    PlatformCollector,
    ProcessCollector,
    generate_latest,
)
from prometheus_client.exposition import CONTENT_TYPE_LATEST

LATENCY_BUCKETS = (0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 20, 40, 80)
BATCH_SIZE_BUCKETS = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 64)
FRAME_BUCKETS = (20, 50, 100, 200, 400, 800, 1600, 3200, 6400)


class Metrics:
    """All series the service exports. Labels stay low-cardinality: protocol, route, status, format, stage, reason."""

    content_type = CONTENT_TYPE_LATEST

    def __init__(self) -> None:
        r = self.registry = CollectorRegistry()
        ProcessCollector(registry=r)  # process_resident_memory_bytes etc.: the soak test's RSS
        PlatformCollector(registry=r)
        self.requests = Counter(
            "omniskel_requests", "Finished requests.", ["protocol", "route", "status", "format"], registry=r
        )
        self.request_duration = Histogram(
            "omniskel_request_duration_seconds",
            "Wall time from admission to response.",
            ["protocol", "route", "status", "format"],
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.rejected = Counter(
            "omniskel_requests_rejected", "Requests refused before generation.", ["reason"], registry=r
        )
        self.cancelled = Counter(
            "omniskel_requests_cancelled", "Requests dropped after admission.", ["reason"], registry=r
        )
        self.queue_size = Gauge("omniskel_queue_size", "Requests waiting for a batch.", registry=r)
        self.queue_frames = Gauge("omniskel_queue_frames", "Frames requested by the waiting requests.", registry=r)
        self.inflight = Gauge("omniskel_inflight_requests", "Requests inside the running batch.", registry=r)
        self.queue_duration = Histogram(
            "omniskel_queue_duration_seconds",
            "Time from admission to batch start.",
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.batch_size = Histogram(
            "omniskel_batch_size", "Requests per pipeline call.", buckets=BATCH_SIZE_BUCKETS, registry=r
        )
        self.batch_frames = Histogram(
            "omniskel_batch_frames", "Frames per pipeline call.", buckets=FRAME_BUCKETS, registry=r
        )
        self.stage_duration = Histogram(
            "omniskel_stage_duration_seconds",
            "Per-stage time of a batch (text, mask, residual, decode, restore) and of one export.",
            ["stage"],
            buckets=LATENCY_BUCKETS,
            registry=r,
        )
        self.batch_failures = Counter(
            "omniskel_batch_failures",
            "Pipeline calls that raised (the batch is split and retried).",
            ["kind"],
            registry=r,
        )
        self.oom = Counter("omniskel_oom", "Out-of-memory errors in the pipeline.", registry=r)
        self.generated_frames = Counter("omniskel_generated_frames", "Frames of motion generated.", registry=r)
        self.ready = Gauge("omniskel_ready", "1 when the model is loaded, warmed up and not draining.", registry=r)
        self.jobs = Gauge("omniskel_jobs", "Async jobs in the store by state.", ["state"], registry=r)
        self.jobs_evicted = Counter("omniskel_job_results_evicted", "Job results dropped after their TTL.", registry=r)
        self.build = Info("omniskel_build", "Server version, model id and device.", registry=r)

    def render(self) -> bytes:
        return generate_latest(self.registry)
