"""Overload and failure behaviour on a real server: 429 queue full, 504 deadline, disconnect cancellation,
not-ready and draining (503 / UNAVAILABLE), gRPC health transitions, SIGTERM drain in a subprocess."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import grpc
import httpx
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from svc_fakes import FaultyPipeline, SlowPipeline, wait_until

from omniskel.service.grpc_gen import motion_pb2 as pb
from omniskel.service.grpc_gen import motion_pb2_grpc

SERVING = health_pb2.HealthCheckResponse.SERVING
NOT_SERVING = health_pb2.HealthCheckResponse.NOT_SERVING


def body(text: str, **kw) -> dict:
    return {"text": text, "duration_s": 1.0, "seed": 5, "format": "bvh", **kw}


def engine_state(server) -> dict:
    with server.client() as c:
        return c.get("/v1/info").json()["engine"]


def metric(server, name: str, **labels) -> float:
    from prometheus_client.parser import text_string_to_metric_families

    with server.client() as c:
        text = c.get("/metrics").text
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            if sample.name == name and all(sample.labels.get(k) == v for k, v in labels.items()):
                return sample.value
    return 0.0


def health_status(server, service: str = "") -> int:
    stub = health_pb2_grpc.HealthStub(grpc.insecure_channel(server.grpc_target))
    return stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=5).status


@pytest.fixture
def gated(start_server, tiny_pipeline):
    """A ready server whose pipeline blocks at its first stage until gate.set()."""
    gate = threading.Event()
    slow = SlowPipeline(tiny_pipeline, gate=gate)
    server = start_server(pipeline=slow, warmup=False, max_batch_size=1, max_wait_ms=0, max_queue=2)
    yield server, slow, gate
    gate.set()


def test_full_queue_gets_429_with_retry_after_and_resource_exhausted(gated):
    server, slow, gate = gated
    pool = ThreadPoolExecutor(4)
    with server.client() as c:
        running = pool.submit(c.post, "/v1/generate", json=body("running"))
        wait_until(lambda: engine_state(server)["running"] == 1)
        queued = [pool.submit(c.post, "/v1/generate", json=body(f"queued {i}")) for i in range(2)]
        wait_until(lambda: engine_state(server)["queued"] == 2)
        r = c.post("/v1/generate", json=body("too many"))
        assert r.status_code == 429 and r.json()["error"]["code"] == "queue_full"
        assert int(r.headers["retry-after"]) >= 1
        with pytest.raises(grpc.RpcError) as info:
            motion_pb2_grpc.MotionServiceStub(grpc.insecure_channel(server.grpc_target)).Generate(
                pb.GenerateRequest(text="too many"), timeout=5
            )
        assert info.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
        gate.set()
        assert [f.result().status_code for f in [running, *queued]] == [200, 200, 200]
    assert metric(server, "omniskel_requests_rejected_total", reason="queue_full") == 2
    assert "too many" not in {t for b in slow.batches for t in b}


def test_deadline_gives_504_and_drops_the_work(gated):
    server, slow, gate = gated
    with server.client() as c:
        started = time.monotonic()
        r = c.post("/v1/generate", json=body("never finishes"), headers={"X-Omniskel-Deadline-S": "0.3"})
        assert r.status_code == 504 and r.json()["error"]["code"] == "deadline_exceeded"
        assert time.monotonic() - started < 3
        with pytest.raises(grpc.RpcError) as info:
            motion_pb2_grpc.MotionServiceStub(grpc.insecure_channel(server.grpc_target)).Generate(
                pb.GenerateRequest(text="grpc deadline", duration_s=1.0), timeout=0.3
            )
        assert info.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED
        gate.set()
        wait_until(lambda: "never finishes" in slow.cancelled)  # dropped at the next stage boundary
        assert c.post("/v1/generate", json=body("fine")).status_code == 200
    assert "grpc deadline" not in {t for b in slow.batches for t in b}  # dropped while still queued


def test_disconnected_clients_are_dropped_before_and_during_the_batch(gated):
    server, slow, gate = gated
    pool = ThreadPoolExecutor(4)

    def post_and_leave(text: str) -> None:
        with pytest.raises(httpx.ReadTimeout), httpx.Client(base_url=server.http, timeout=0.5) as c:
            c.post("/v1/generate", json=body(text))

    running = pool.submit(post_and_leave, "running then gone")
    wait_until(lambda: engine_state(server)["running"] == 1)
    queued = pool.submit(post_and_leave, "queued then gone")
    running.result()
    queued.result()
    wait_until(lambda: engine_state(server)["queued"] == 0)
    gate.set()
    wait_until(lambda: "running then gone" in slow.cancelled)
    assert "queued then gone" not in {t for b in slow.batches for t in b}
    wait_until(lambda: metric(server, "omniskel_requests_cancelled_total", reason="client_disconnect") == 2)

    gate.clear()
    stub = motion_pb2_grpc.MotionServiceStub(grpc.insecure_channel(server.grpc_target))
    call = stub.Generate.future(pb.GenerateRequest(text="grpc gone", duration_s=1.0), timeout=30)
    wait_until(lambda: engine_state(server)["running"] == 1)
    call.cancel()
    gate.set()
    wait_until(lambda: "grpc gone" in slow.cancelled)


def test_health_follows_warmup_and_drain(start_server, tiny_pipeline):
    gate = threading.Event()
    slow = SlowPipeline(tiny_pipeline, gate=gate)
    server = start_server(pipeline=slow, ready=False, warmup=True, max_wait_ms=0)
    with server.client() as c:
        wait_until(lambda: engine_state(server)["state"] == "warming")
        assert c.get("/livez").status_code == 200
        r = c.get("/readyz")
        assert r.status_code == 503 and r.json()["error"]["code"] == "not_ready"
        assert c.get("/v2/health/ready").status_code == 503
        assert health_status(server) == NOT_SERVING and health_status(server, "liveness") == SERVING
        r = c.post("/v1/generate", json=body("too early"))
        assert r.status_code == 503 and r.json()["error"]["code"] == "not_ready"
        gate.set()
        server.wait_ready()
        assert health_status(server) == SERVING and health_status(server, "readiness") == SERVING

        gate.clear()
        pool = ThreadPoolExecutor(2)
        inflight = pool.submit(c.post, "/v1/generate", json=body("in flight"))
        wait_until(lambda: engine_state(server)["running"] == 1)
        server.server.request_stop()
        wait_until(lambda: c.get("/readyz").status_code == 503)
        assert c.get("/readyz").json()["error"]["code"] == "draining"
        assert health_status(server) == NOT_SERVING
        r = c.post("/v1/generate", json=body("after SIGTERM"))
        assert r.status_code == 503 and r.json()["error"]["code"] == "draining"
        gate.set()
        assert inflight.result().status_code == 200  # admitted work finishes
    server.thread.join(30)
    assert server.exit_code == 0


SLOW_SERVER = """
import sys
from omniskel.model.pipeline import Pipeline
from omniskel.service.server import run
from omniskel.service.settings import Settings
from svc_fakes import FaultyPipeline, SlowPipeline

bundle, http_port, grpc_port = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
slow = SlowPipeline(Pipeline.from_bundle(bundle, device="cpu"), stage_s=0.25)
settings = Settings(host="127.0.0.1", http_port=http_port, grpc_port=grpc_port, warmup=False, drain_timeout_s=20,
                    max_wait_ms=0, log_level="warning")
raise SystemExit(run(settings, pipeline=slow))
"""


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_sigterm_drains_in_flight_work_then_exits_0(tiny_bundle, tmp_path):
    script = tmp_path / "slow_server.py"
    script.write_text(SLOW_SERVER)
    http_port, grpc_port = free_port(), free_port()
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent)}
    proc = subprocess.Popen([sys.executable, str(script), str(tiny_bundle), str(http_port), str(grpc_port)], env=env)
    try:
        base = f"http://127.0.0.1:{http_port}"

        def ready() -> bool:
            try:
                return httpx.get(base + "/readyz", timeout=1).status_code == 200
            except httpx.HTTPError:
                return False

        wait_until(ready, timeout=60)
        pool = ThreadPoolExecutor(3)
        # ~6 stages x 0.25 s each = about 1.5 s per request, one batch: still running when SIGTERM lands
        inflight = [
            pool.submit(httpx.post, base + "/v1/generate", json=body(f"drain {i}"), timeout=30) for i in range(2)
        ]
        time.sleep(0.4)
        proc.send_signal(signal.SIGTERM)
        wait_until(lambda: httpx.get(base + "/readyz", timeout=2).status_code == 503, timeout=5)
        late = httpx.post(base + "/v1/generate", json=body("late"), timeout=5)
        assert late.status_code == 503 and late.json()["error"]["code"] == "draining"
        assert [f.result().status_code for f in inflight] == [200, 200]
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_failing_request_fails_alone_without_a_stack_trace(start_server, tiny_pipeline):
    gate = threading.Event()
    faulty = FaultyPipeline(tiny_pipeline, gate=gate)
    server = start_server(pipeline=faulty, warmup=False, max_batch_size=8, max_wait_ms=0)
    pool = ThreadPoolExecutor(5)
    with server.client() as c:
        first = pool.submit(c.post, "/v1/generate", json=body("first"))
        wait_until(lambda: engine_state(server)["running"] == 1)
        texts = ["fine a", "poison", "fine b", "oom"]
        futures = [pool.submit(c.post, "/v1/generate", json=body(t)) for t in texts]
        wait_until(lambda: engine_state(server)["queued"] == 4)
        gate.set()  # the four run as one batch, which fails and is split
        responses = dict(zip(texts, (f.result() for f in futures)))
        assert first.result().status_code == 200
        assert responses["fine a"].status_code == responses["fine b"].status_code == 200
        poison, oom = responses["poison"], responses["oom"]
        assert poison.status_code == 500 and poison.json()["error"]["code"] == "internal"
        assert "Traceback" not in poison.text and "poisoned batch" not in poison.text
        assert oom.status_code == 503 and oom.json()["error"]["code"] == "out_of_memory"
        assert c.get("/readyz").status_code == 200  # one out-of-memory does not take readiness away
        assert c.post("/v1/generate", json=body("after")).status_code == 200
    assert metric(server, "omniskel_oom_total") >= 1


def test_deleting_a_running_job_drops_its_work(gated):
    server, slow, gate = gated
    with server.client() as c:
        url = c.post("/v1/jobs", json=body("job to cancel")).json()["status_url"]
        wait_until(lambda: c.get(url).json()["status"] == "running")
        assert c.get(url + "/result").status_code == 409
        cancelled = c.delete(url).json()
        wait_until(lambda: c.get(url).json()["status"] == "cancelled")
        gate.set()
        wait_until(lambda: "job to cancel" in slow.cancelled)
        assert cancelled["id"] in url
    assert metric(server, "omniskel_requests_cancelled_total", reason="user") == 1
