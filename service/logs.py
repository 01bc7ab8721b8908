"""Logs an operator can use: one JSON object per line (time, level, logger, message, and for a request its
request id, route or method, status, duration and model id). The request id rides a context variable, so every
line logged while serving a request (also from asyncio.to_thread) carries it. Prompts are never logged at info.

    configure_logging("info", "json")      # what server.run() calls
    with request_context(rid): ...         # the adapters, around one request
"""

from __future__ import annotations

import contextlib
import json
import logging
import sys
import time
from collections.abc import Iterator
from contextvars import ContextVar

REQUEST_ID: ContextVar[str | None] = ContextVar("omniskel_request_id", default=None)
# `extra=` keys a request's summary line may carry (REST: route, method; gRPC: method)
REQUEST_FIELDS = ("route", "method", "status", "duration_ms", "model_id", "format")


@contextlib.contextmanager
def request_context(request_id: str) -> Iterator[None]:
    token = REQUEST_ID.set(request_id)
    try:
        yield
    finally:
        REQUEST_ID.reset(token)


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        line = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        rid = getattr(record, "request_id", None) or REQUEST_ID.get()
        if rid is not None:
            line["request_id"] = rid
        line.update({key: getattr(record, key) for key in REQUEST_FIELDS if hasattr(record, key)})
        if record.exc_info:
            line["exception"] = self.formatException(record.exc_info)
        return json.dumps(line, default=str)


def configure_logging(level: str, fmt: str) -> None:
    """Root logging for the server process: JSON lines (or plain text) on stderr; uvicorn's loggers join in."""
    handler = logging.StreamHandler(sys.stderr)
    if fmt == "json":
        handler.setFormatter(JsonFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())
