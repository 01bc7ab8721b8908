"""Real servers on loopback ports for the service tests: OmniskelServer in a background thread with its own
event loop (uvicorn + grpc.aio), talked to with real clients."""

from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path

import httpx
import pytest

from omniskel.model.bundle import make_random_bundle
from omniskel.model.pipeline import Pipeline
from omniskel.service.server import OmniskelServer
from omniskel.service.settings import Settings


class RunningServer:
    def __init__(self, settings: Settings, pipeline=None, bundle_path: Path | None = None):
        self.server = OmniskelServer(settings, pipeline=pipeline, bundle_path=bundle_path)
        self.exit_code: int | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()
        if not self.server.started.wait(30):
            raise RuntimeError("server did not bind its ports")
        self.http = f"http://127.0.0.1:{self.server.http_port}"
        self.grpc_target = f"127.0.0.1:{self.server.grpc_port}"

    def _run(self) -> None:
        self.exit_code = asyncio.run(self.server.serve())

    def client(self, **kw) -> httpx.Client:
        return httpx.Client(base_url=self.http, timeout=30, **kw)

    def wait_ready(self, timeout: float = 60) -> None:
        end = time.monotonic() + timeout
        with self.client() as c:
            while time.monotonic() < end:
                if c.get("/readyz").status_code == 200:
                    return
                time.sleep(0.05)
        raise RuntimeError("server never became ready")

    def stop(self) -> int | None:
        self.server.request_stop()
        self.thread.join(60)
        return self.exit_code


@pytest.fixture(scope="session")
def tiny_bundle(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bundle") / "tiny"
    make_random_bundle(path, size="tiny")
    return path


@pytest.fixture(scope="session")
def tiny_pipeline(tiny_bundle) -> Pipeline:
    return Pipeline.from_bundle(tiny_bundle, device="cpu")


@pytest.fixture
def start_server(tmp_path):
    """start_server(pipeline=None, bundle_path=None, **settings) → a ready RunningServer (stopped afterwards)."""
    running: list[RunningServer] = []

    def start(pipeline=None, bundle_path=None, ready=True, **knobs) -> RunningServer:
        knobs = {
            "host": "127.0.0.1",
            "http_port": 0,
            "grpc_port": 0,
            "log_level": "warning",
            "data_dir": tmp_path,
            **knobs,
        }
        server = RunningServer(Settings(**knobs), pipeline=pipeline, bundle_path=bundle_path)
        running.append(server)
        if ready:
            server.wait_ready()
        return server

    yield start
    for server in running:
        server.stop()


@pytest.fixture(scope="module")
def tiny_server(tiny_bundle, tiny_pipeline, tmp_path_factory):
    """One shared server on the tiny random bundle, default knobs (warm-up on), its job store in a fresh dir."""
    data_dir = tmp_path_factory.mktemp("data")
    server = RunningServer(
        Settings(
            host="127.0.0.1", http_port=0, grpc_port=0, log_level="warning", bundle=tiny_bundle, data_dir=data_dir
        ),
        pipeline=tiny_pipeline,
        bundle_path=tiny_bundle,
    )
    server.wait_ready()
    yield server
    server.stop()
