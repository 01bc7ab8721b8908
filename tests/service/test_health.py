"""Health that tells the truth: a hung worker fails liveness within worker_stall_s (and recovers with it), and
an unrecoverable engine state (repeated out-of-memory) makes the server exit non-zero."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

from svc_fakes import FaultyPipeline, SlowPipeline

BODY = {"text": "a person walks", "duration_s": 2.0, "seed": 1, "format": "json"}


def wait_for(predicate, timeout: float) -> float:
    """Seconds until predicate() held (AssertionError after timeout)."""
    started = time.monotonic()
    while time.monotonic() - started < timeout:
        if predicate():
            return time.monotonic() - started
        time.sleep(0.02)
    raise AssertionError("condition not reached")


def test_a_hung_worker_fails_liveness_within_the_stall_time(start_server, tiny_pipeline):
    hang = threading.Event()  # the injected hang: the first stage blocks until set
    server = start_server(pipeline=SlowPipeline(tiny_pipeline, gate=hang), warmup=False, worker_stall_s=0.5)
    pool = ThreadPoolExecutor(1)
    with server.client() as c:
        assert c.get("/livez").status_code == 200
        stuck = pool.submit(c.post, "/v1/generate", json=BODY)
        took = wait_for(lambda: c.get("/livez").status_code == 503, timeout=5)
        assert 0.4 < took < 2.0
        assert "no progress" in c.get("/livez").json()["error"]["message"]
        hang.set()
        assert stuck.result().status_code == 200
        assert c.get("/livez").status_code == 200


def test_repeated_out_of_memory_exits_the_process_non_zero(start_server, tiny_pipeline):
    server = start_server(pipeline=FaultyPipeline(tiny_pipeline), warmup=False, oom_unready_after=2, max_wait_ms=0)
    with server.client() as c:
        for _ in range(2):
            assert c.post("/v1/generate", json={**BODY, "text": "oom"}).status_code == 503
    server.thread.join(30)
    assert not server.thread.is_alive() and server.exit_code == 1
