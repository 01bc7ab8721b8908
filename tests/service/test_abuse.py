"""Bounded abuse: trickled request heads are cut off, idle sockets do not delay a real request, one body of
unknown bone names gets a bounded error, and gRPC calls beyond the cap are refused."""

from __future__ import annotations

import socket
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import grpc
from svc_fakes import SlowPipeline

from omniskel.service.errors import MAX_DETAILS, MAX_MESSAGE_CHARS
from omniskel.service.grpc_gen import motion_pb2 as pb
from omniskel.service.grpc_gen import motion_pb2_grpc

BODY = {"text": "a person walks", "duration_s": 2.0, "seed": 5, "format": "json"}


def test_a_trickled_request_head_is_cut_off(start_server, tiny_pipeline):
    server = start_server(pipeline=tiny_pipeline, warmup=False, request_head_timeout_s=0.5)
    with socket.create_connection(("127.0.0.1", server.server.http_port)) as sock:
        sock.settimeout(0.1)
        started, closed = time.monotonic(), False
        for byte in b"GET /livez HTTP/1.1\r\nHost: x\r\nX-Slow: " + b"a" * 100:
            try:
                sock.send(bytes([byte]))
                if sock.recv(1024) == b"":
                    closed = True
                    break
            except TimeoutError:
                continue
            except OSError:
                closed = True
                break
            time.sleep(0.05)
        took = time.monotonic() - started
    assert closed and 0.4 < took < 3.0


def test_two_hundred_idle_sockets_do_not_delay_a_real_request(start_server, tiny_pipeline):
    server = start_server(pipeline=tiny_pipeline, warmup=False)
    idle = [socket.create_connection(("127.0.0.1", server.server.http_port)) for _ in range(200)]
    try:
        with server.client() as c:
            c.get("/livez")  # connection warm
            started = time.monotonic()
            r = c.post("/v1/generate", json=BODY)
            with_idle = time.monotonic() - started
        assert r.status_code == 200 and with_idle < 5.0
    finally:
        for sock in idle:
            sock.close()


def test_one_body_of_unknown_bones_gets_a_bounded_error(start_server, tiny_pipeline):
    server = start_server(pipeline=tiny_pipeline, warmup=False)
    bones = {f"no_such_bone_{i:05d}_" + "x" * 20: 0.3 for i in range(1200)}  # ~50 KiB, under the 64 KiB cap
    with server.client() as c:
        r = c.post("/v1/generate", json={**BODY, "skeleton": {"preset": "default", "bone_lengths": bones}})
    error = r.json()["error"]
    assert r.status_code == 422 and len(error["details"]) == MAX_DETAILS
    assert "more problems" in error["details"][-1]["msg"]
    assert len(error["message"]) <= MAX_MESSAGE_CHARS and len(r.content) < 16 * 1024


def test_grpc_calls_beyond_the_stream_cap_are_refused(start_server, tiny_pipeline):
    gate = threading.Event()
    server = start_server(pipeline=SlowPipeline(tiny_pipeline, gate=gate), warmup=False, max_grpc_streams=2)
    request = pb.GenerateRequest(text="a person walks", duration_s=2.0, seed=1)
    with grpc.insecure_channel(server.grpc_target) as channel, ThreadPoolExecutor(3) as pool:
        stub = motion_pb2_grpc.MotionServiceStub(channel)
        held = [pool.submit(stub.Generate, request, timeout=30) for _ in range(2)]
        time.sleep(0.5)
        try:
            stub.Generate(request, timeout=10)
            refused = None
        except grpc.RpcError as exc:
            refused = exc.code()
        gate.set()
        assert refused == grpc.StatusCode.RESOURCE_EXHAUSTED
        assert all(f.result().data for f in held)
