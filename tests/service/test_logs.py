"""Logs an operator can use: JSON lines with the request id on every line of a request, no prompt text at info;
an unexpected error on gRPC leaves as INTERNAL with the request id and is counted as an error."""

from __future__ import annotations

import json

import grpc
import pytest
from grpc_status import rpc_status

from omniskel.service import grpc_server
from omniskel.service.grpc_gen import motion_pb2 as pb
from omniskel.service.grpc_gen import motion_pb2_grpc

PROMPT = "a secret-prompt person walks"
BODY = {"text": PROMPT, "duration_s": 2.0, "seed": 5, "format": "json"}


def test_json_lines_with_request_ids_and_no_prompt(start_replica, tmp_path):
    log = tmp_path / "server.log"
    replica = start_replica(log=log, LOG_LEVEL="info").wait_ready()
    with replica.client() as c:
        assert c.post("/v1/generate", json=BODY, headers={"X-Request-Id": "rid-42"}).status_code == 200
        assert c.post("/v1/generate", json={**BODY, "fps": 7}, headers={"X-Request-Id": "rid-43"}).status_code == 422
    assert replica.stop() == 0
    lines = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]  # every line is JSON
    assert all({"time", "level", "logger", "message"} <= line.keys() for line in lines)
    (done,) = [line for line in lines if line.get("request_id") == "rid-42"]
    assert done["route"] == "/v1/generate" and done["method"] == "POST" and done["status"] == 200
    assert done["duration_ms"] > 0 and done["model_id"] and done["format"] == "json"
    assert [line["status"] for line in lines if line.get("request_id") == "rid-43"] == [422]
    assert PROMPT not in log.read_text()


def test_an_unexpected_grpc_error_is_internal_with_the_request_id(start_server, tiny_pipeline, monkeypatch):
    server = start_server(pipeline=tiny_pipeline, warmup=False)

    def broken(motion, rid):
        raise RuntimeError("a bug with a private detail")

    monkeypatch.setattr(grpc_server, "to_response", broken)
    with grpc.insecure_channel(server.grpc_target) as channel:
        stub = motion_pb2_grpc.MotionServiceStub(channel)
        with pytest.raises(grpc.RpcError) as caught:
            stub.Generate(pb.GenerateRequest(text="a person walks", seed=1), metadata=[("x-request-id", "rid-g")])
    assert caught.value.code() == grpc.StatusCode.INTERNAL
    assert "rid-g" in caught.value.details() and "private detail" not in caught.value.details()
    assert rpc_status.from_call(caught.value) is not None
    with server.client() as c:
        metrics = c.get("/metrics").text
    assert 'omniskel_requests_total{format="glb",protocol="grpc",route="Generate",status="INTERNAL"} 1.0' in metrics
