"""The image's entrypoint (`omniskel serve`) started as a container would start it, with the settings of the
rendered CPU Deployment, then probed exactly as its startup, readiness and liveness probes, the Docker
HEALTHCHECK and Prometheus would probe it, and stopped with SIGTERM inside the grace period."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import grpc
import httpx
import pytest
from deploy_helpers import SERVE_DOCKERFILE, by_kind, one, render, stage
from grpc_health.v1 import health_pb2, health_pb2_grpc

from omniskel.model.bundle import make_random_bundle
from omniskel.service.settings import ENV_PREFIX

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def deployment() -> dict:
    docs = render("serving/cpu")
    (dep,) = by_kind(docs, "Deployment")
    (configmap,) = by_kind(docs, "ConfigMap")
    return {"deployment": dep, "config": configmap["data"]}


@pytest.fixture(scope="module")
def server(deployment, tmp_path_factory):
    """`omniskel serve` with the pod's env: the ConfigMap, an empty API-key Secret, ports moved to free ones,
    the bind address to loopback (a pod binds its own IP; this test stays on 127.0.0.1) and the job store to the
    default SQLite file: the ConfigMap names the in-cluster Redis, which is not here, and readiness follows the
    store (tests/service/test_job_store.py and test_health.py run the Redis store on a real redis-server)."""
    bundle = tmp_path_factory.mktemp("bundle") / "tiny"
    make_random_bundle(bundle, size="tiny")
    ports = {"http": free_port(), "grpc": free_port()}
    env = {k: v for k, v in os.environ.items() if not k.startswith(ENV_PREFIX)}
    env |= deployment["config"]
    env |= {
        f"{ENV_PREFIX}API_KEYS": "",
        f"{ENV_PREFIX}BUNDLE": str(bundle),
        f"{ENV_PREFIX}HOST": "127.0.0.1",
        f"{ENV_PREFIX}HTTP_PORT": str(ports["http"]),
        f"{ENV_PREFIX}GRPC_PORT": str(ports["grpc"]),
        f"{ENV_PREFIX}STORE": "sqlite",
        f"{ENV_PREFIX}DATA_DIR": str(bundle.parent / "data"),
    }
    (entry, *args) = one(stage(SERVE_DOCKERFILE, "serve"), "ENTRYPOINT").value
    log = bundle.parent / "server.log"
    with log.open("w") as sink:
        proc = subprocess.Popen([str(BIN / entry), *args], env=env, stdout=sink, stderr=subprocess.STDOUT)
    yield {"proc": proc, "ports": ports, "env": env, "log": log}
    if proc.poll() is None:
        proc.kill()
        proc.wait(30)


def _container(deployment: dict) -> dict:
    (c,) = deployment["deployment"]["spec"]["template"]["spec"]["containers"]
    return c


def _grpc_status(port: int, service: str) -> int:
    with grpc.insecure_channel(f"127.0.0.1:{port}") as channel:
        stub = health_pb2_grpc.HealthStub(channel)
        return stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=3).status


def test_probes_healthcheck_metrics_and_drain(server, deployment):
    c = _container(deployment)
    pod = deployment["deployment"]["spec"]["template"]
    http, grpc_port = server["ports"]["http"], server["ports"]["grpc"]
    startup = c["startupProbe"]
    budget = startup["periodSeconds"] * startup["failureThreshold"]
    # startupProbe: gRPC health of its service turns SERVING within the budget
    deadline = time.monotonic() + min(budget, 180)
    status = None
    while time.monotonic() < deadline:
        assert server["proc"].poll() is None, server["log"].read_text()
        try:
            status = _grpc_status(grpc_port, startup["grpc"]["service"])
        except grpc.RpcError:
            status = None
        if status == health_pb2.HealthCheckResponse.SERVING:
            break
        time.sleep(0.5)
    assert status == health_pb2.HealthCheckResponse.SERVING
    with httpx.Client(base_url=f"http://127.0.0.1:{http}", timeout=10) as client:
        for probe in ("readinessProbe", "livenessProbe"):
            response = client.get(c[probe]["httpGet"]["path"])
            assert response.status_code == 200, (probe, response.text)
        annotations = pod["metadata"]["annotations"]
        metrics = client.get(annotations["prometheus.io/path"])
        assert metrics.status_code == 200
    hpa = by_kind(render("serving/cpu"), "HorizontalPodAutoscaler")[0]
    assert f"\n{hpa['spec']['metrics'][0]['pods']['metric']['name']} " in metrics.text
    # the Docker HEALTHCHECK command, with the container's env
    health = one(stage(SERVE_DOCKERFILE, "serve"), "HEALTHCHECK").value[1:]
    check = subprocess.run([str(BIN / health[0]), *health[1:]], env=server["env"], capture_output=True, timeout=60)
    assert check.returncode == 0, check.stdout
    # SIGTERM (the image's STOPSIGNAL): drain and exit 0 inside the grace period left after preStop
    grace = pod["spec"]["terminationGracePeriodSeconds"] - float(c["lifecycle"]["preStop"]["exec"]["command"][1])
    started = time.monotonic()
    server["proc"].send_signal(signal.Signals[one(stage(SERVE_DOCKERFILE, "serve"), "STOPSIGNAL").value[0]])
    assert server["proc"].wait(grace) == 0
    assert time.monotonic() - started < grace


def test_the_gpu_deployment_without_a_gpu_stops_with_the_reason(tmp_path):
    """The GPU overlay's settings (device=cuda) on this CPU-only machine: the entrypoint exits 1 and says why,
    instead of serving on the CPU at a fraction of the speed the deployment was sized for."""
    (configmap,) = by_kind(render("serving/gpu"), "ConfigMap")
    bundle = tmp_path / "tiny"
    make_random_bundle(bundle, size="tiny")
    env = {k: v for k, v in os.environ.items() if not k.startswith(ENV_PREFIX)}
    env |= configmap["data"] | {
        f"{ENV_PREFIX}BUNDLE": str(bundle),
        f"{ENV_PREFIX}HOST": "127.0.0.1",
        f"{ENV_PREFIX}HTTP_PORT": str(free_port()),
        f"{ENV_PREFIX}GRPC_PORT": str(free_port()),
    }
    assert env[f"{ENV_PREFIX}DEVICE"] == "cuda"
    (entry, *args) = one(stage(SERVE_DOCKERFILE, "serve"), "ENTRYPOINT").value
    proc = subprocess.run([str(BIN / entry), *args], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "model failed to load: device cuda was asked for" in proc.stderr and "no usable CUDA GPU" in proc.stderr
