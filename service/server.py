"""One process, one event loop, both ports: uvicorn (REST) and grpc.aio (gRPC) over one Engine.

Lifecycle: bind both ports at once (liveness answers immediately), load and warm the model in the worker
thread (readiness 503 / NOT_SERVING until then), serve. On SIGTERM or SIGINT: readiness goes 503 and gRPC
health NOT_SERVING, new generations get 503/UNAVAILABLE, admitted work finishes within drain_timeout_s,
then both servers stop and the process exits 0.

    from omniskel.service.server import run
    run(Settings(http_port=8000))          # what `omniskel serve` calls; returns the exit code
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

import h11
import uvicorn
from uvicorn.protocols.http.h11_impl import H11Protocol

from omniskel import __version__

from .engine import Engine, PipelineLike
from .grpc_server import create_server
from .logs import configure_logging
from .metrics import Metrics
from .rest import create_app
from .runtime import LOOPBACK_HOSTS, Runtime
from .settings import BundleNotFoundError, Settings

log = logging.getLogger("omniskel.server")


def bind_host(settings: Settings) -> str:
    """Fail closed: without API keys the server listens on loopback only, unless OMNISKEL_ALLOW_UNAUTHENTICATED."""
    if settings.auth_enabled or settings.allow_unauthenticated or settings.host in LOOPBACK_HOSTS:
        return settings.host
    log.warning(
        "no API keys (OMNISKEL_API_KEYS / OMNISKEL_API_KEYS_FILE): listening on 127.0.0.1 only, not %s; set keys, or "
        "OMNISKEL_ALLOW_UNAUTHENTICATED=true to serve an open API on that address",
        settings.host,
    )
    return "127.0.0.1"


class HeadDeadlineProtocol(H11Protocol):
    """uvicorn's h11 protocol with a deadline on reading each request head, armed when the connection opens and
    after every response: uvicorn's keep-alive timer restarts on every byte, so a client trickling header bytes
    (or an idle socket that never sends one) would otherwise hold its connection forever."""

    head_timeout_s = 10.0  # set per server (OmniskelServer.serve)
    _head_deadline: asyncio.TimerHandle | None = None

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._arm()

    def data_received(self, data: bytes) -> None:
        super().data_received(data)
        if self.conn.their_state is not h11.IDLE and self._head_deadline is not None:  # the head is in
            self._head_deadline.cancel()
            self._head_deadline = None

    def on_response_complete(self) -> None:
        super().on_response_complete()
        self._arm()

    def connection_lost(self, exc: Exception | None) -> None:
        if self._head_deadline is not None:
            self._head_deadline.cancel()
        super().connection_lost(exc)

    def _arm(self) -> None:
        if self._head_deadline is not None:
            self._head_deadline.cancel()
        self._head_deadline = self.loop.call_later(self.head_timeout_s, self.transport.close)


class _Uvicorn(uvicorn.Server):
    """uvicorn without its own signal handling: the drain sequence below owns SIGTERM/SIGINT."""

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        yield


class OmniskelServer:
    """Both adapters and the engine. `pipeline` injects an already built pipeline (otherwise the settings'
    bundle is loaded); `bundle_path` names its bundle for GET /v1/models."""

    def __init__(self, settings: Settings, pipeline: PipelineLike | None = None, bundle_path: Path | None = None):
        self.settings = settings
        self.bundle_path = bundle_path if pipeline is not None else settings.resolve_bundle()
        self.metrics = Metrics()
        self.engine = Engine(settings, self.metrics, pipeline)
        self.runtime = Runtime.create(settings, self.engine, self.metrics, self.bundle_path)
        self.host: str | None = None  # the address both ports listen on (bind_host)
        self.http_port: int | None = None
        self.grpc_port: int | None = None
        self.started = threading.Event()  # both ports bound (set from the loop; usable from other threads)
        self._stop: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    def request_stop(self) -> None:
        """Begin the graceful drain; safe to call from any thread or a signal handler."""
        if self._loop is not None and self._stop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self._stop.set)

    async def serve(self) -> int:
        """Run until stopped. 0 after a clean drain, 1 when the model failed to load, the engine failed (repeated
        out-of-memory or device errors) or a server died."""
        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        s = self.settings
        self.metrics.build.info({"version": __version__, "device": s.device})
        host = self.host = bind_host(s)
        config = uvicorn.Config(
            create_app(self.runtime),
            host=host,
            port=s.http_port,
            lifespan="off",
            http=type("Protocol", (HeadDeadlineProtocol,), {"head_timeout_s": s.request_head_timeout_s}),
            limit_concurrency=s.max_connections,
            log_level=s.log_level,
            log_config=None,  # uvicorn logs through our handlers (JSON lines)
            access_log=False,  # each request's line comes from rest.py, with its request id
            timeout_graceful_shutdown=max(1, int(s.drain_timeout_s)),
        )
        http = _Uvicorn(config)
        grpc_server, self.grpc_port = await create_server(self.runtime, host)
        http_task = asyncio.create_task(http.serve(), name="uvicorn")
        while not http.started and not http_task.done():
            await asyncio.sleep(0.01)
        if http_task.done():  # could not bind
            await grpc_server.stop(None)
            await self.engine.close()
            http_task.result()
            return 1
        self.http_port = http.servers[0].sockets[0].getsockname()[1]
        log.info("omniskel serving REST on %s:%d and gRPC on %s:%d", host, self.http_port, host, self.grpc_port)
        self.started.set()

        self.engine.on_state_change(lambda state: self._stop.set() if state == "failed" else None)
        start_task = asyncio.create_task(self.engine.start(), name="engine-start")
        self.runtime.jobs.start()
        stop_task = asyncio.create_task(self._stop.wait())
        exit_code = 0
        await asyncio.wait({start_task, stop_task, http_task}, return_when=asyncio.FIRST_COMPLETED)
        if start_task.done() and start_task.exception() is not None:
            log.error("model failed to load: %s", start_task.exception())
            exit_code = 1
        elif not stop_task.done():
            await asyncio.wait({stop_task, http_task}, return_when=asyncio.FIRST_COMPLETED)
        if exit_code == 0 and self.engine.state == "failed":  # repeated OOM, a sticky device error: a new process
            log.error("engine failed: %s; exiting so the process is restarted", self.engine.state_reason)
            exit_code = 1
        if http_task.done():
            exit_code = 1

        # drain: readiness off, no admission, finish what was admitted
        self.engine.begin_drain()
        if not start_task.done():
            start_task.cancel()
        drain_started = asyncio.get_running_loop().time()
        idle = await self.engine.wait_idle(s.drain_timeout_s)
        log.info("drain %s", "complete" if idle else f"timed out after {s.drain_timeout_s:g} s; failing the rest")
        # running jobs may store their results in the time left; the rest go back to the store's queue
        await self.runtime.jobs.close(max(0.0, s.drain_timeout_s - (asyncio.get_running_loop().time() - drain_started)))
        self.runtime.rigs.close()
        await self.engine.close()
        http.should_exit = True
        await grpc_server.stop(grace=1.0)
        with contextlib.suppress(Exception):
            await http_task
        stop_task.cancel()
        return exit_code


def run(settings: Settings | None = None, pipeline: PipelineLike | None = None) -> int:
    """Serve until SIGTERM/SIGINT, then drain; returns the process exit code (`omniskel serve` calls this).
    `pipeline` serves an already built pipeline instead of loading the settings' bundle (embedding, tests)."""
    settings = settings or Settings()
    configure_logging(settings.log_level, settings.log_format)
    try:
        server = OmniskelServer(settings, pipeline=pipeline, bundle_path=settings.bundle if pipeline else None)
    except BundleNotFoundError as exc:
        log.error("%s", exc)
        return 2

    async def main() -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT):
            loop.add_signal_handler(sig, server.request_stop)
        return await server.serve()

    return asyncio.run(main())


if __name__ == "__main__":
    raise SystemExit(run())
