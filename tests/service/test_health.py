"""Health that tells the truth: a hung worker fails liveness (/livez and gRPC "liveness") within worker_stall_s
and recovers with it; readiness is off while the job store (a real redis-server, stopped and restarted) does not
answer; an unrecoverable engine state (repeated out-of-memory) makes the server exit non-zero."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc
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


def grpc_serving(server, service: str) -> bool:
    with grpc.insecure_channel(server.grpc_target) as channel:
        reply = health_pb2_grpc.HealthStub(channel).Check(health_pb2.HealthCheckRequest(service=service), timeout=5)
    return reply.status == health_pb2.HealthCheckResponse.SERVING


def test_a_hung_worker_fails_liveness_within_the_stall_time(start_server, tiny_pipeline):
    hang = threading.Event()  # the injected hang: the first stage blocks until set
    server = start_server(pipeline=SlowPipeline(tiny_pipeline, gate=hang), warmup=False, worker_stall_s=0.5)
    pool = ThreadPoolExecutor(1)
    with server.client() as c:
        assert c.get("/livez").status_code == 200 and grpc_serving(server, "liveness")
        stuck = pool.submit(c.post, "/v1/generate", json=BODY)
        took = wait_for(lambda: c.get("/livez").status_code == 503, timeout=5)
        assert 0.4 < took < 2.0
        assert "no progress" in c.get("/livez").json()["error"]["message"]
        wait_for(lambda: not grpc_serving(server, "liveness"), timeout=2)
        assert grpc_serving(server, "")  # stuck, not unready: a restart is what helps
        hang.set()
        assert stuck.result().status_code == 200
        assert c.get("/livez").status_code == 200
        wait_for(lambda: grpc_serving(server, "liveness"), timeout=2)


def test_readiness_is_off_while_the_redis_store_is_down(start_server, tiny_pipeline, redis_server):
    server = start_server(pipeline=tiny_pipeline, warmup=False, store=redis_server.url)
    with server.client() as c:
        assert c.get("/readyz").status_code == 200 and grpc_serving(server, "")
        redis_server.stop()
        wait_for(lambda: c.get("/readyz").status_code == 503, timeout=10)
        assert "job store is unreachable" in c.get("/readyz").json()["error"]["message"]
        wait_for(lambda: not grpc_serving(server, ""), timeout=2)
        assert c.get("/livez").status_code == 200 and grpc_serving(server, "liveness")  # a restart would not help
        assert c.post("/v1/generate", json=BODY).status_code == 200  # the synchronous path needs no store
        assert c.post("/v1/jobs", json=BODY).status_code == 429
        redis_server.start()
        wait_for(lambda: c.get("/readyz").status_code == 200, timeout=10)
        wait_for(lambda: grpc_serving(server, ""), timeout=2)
        url = c.post("/v1/jobs", json=BODY).raise_for_status().json()["status_url"]
        assert c.get(url + "/result", params={"wait_s": 30}).status_code == 200


def test_repeated_out_of_memory_exits_the_process_non_zero(start_server, tiny_pipeline):
    server = start_server(pipeline=FaultyPipeline(tiny_pipeline), warmup=False, oom_unready_after=2, max_wait_ms=0)
    with server.client() as c:
        for _ in range(2):
            assert c.post("/v1/generate", json={**BODY, "text": "oom"}).status_code == 503
    server.thread.join(30)
    assert not server.thread.is_alive() and server.exit_code == 1
