"""Registered rigs (issue 22), in the same store as the jobs: the rig file as sent, how it was read (format, joint
map) and its report, under the API key that registered it. The id is the file's content address, so two keys
registering the same file each hold their own copy and neither sees the other's.

SQLite: the table `rigs` in the job store's file (its own connection; WAL lets it share the file). Redis: one
hash per rig, `omniskel:rig:<owner>:<id>`. Rigs have no TTL: they stay until deleted.
"""

from __future__ import annotations

import json
import sqlite3
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import redis

from ..settings import Settings
from .redis import RIG_PREFIX


@dataclass(frozen=True)
class RigRecord:
    id: str
    owner: str  # a digest of the API key that registered it ("" when auth is off)
    format: str  # the rig file's format (model/rig RIG_FORMATS)
    joint_map: dict[str, str] | None  # the override it was registered with
    report: dict[str, Any]  # RigReport.to_json(), as the API answers
    data: bytes  # the rig file
    created_at: float


class RigStore(Protocol):
    """Synchronous, like JobStore (run off the event loop)."""

    def put(self, rig: RigRecord) -> None:
        """Store (or replace) `rig` under its owner."""

    def get(self, owner: str, rig_id: str) -> RigRecord | None: ...

    def delete(self, owner: str, rig_id: str) -> bool:
        """False when `owner` has no such rig."""

    def close(self) -> None: ...


SCHEMA = """
CREATE TABLE IF NOT EXISTS rigs (
    owner TEXT NOT NULL,
    id TEXT NOT NULL,
    format TEXT NOT NULL,
    joint_map TEXT,
    report TEXT NOT NULL,
    data BLOB NOT NULL,
    created_at REAL NOT NULL,
    PRIMARY KEY (owner, id)
);
"""


class SqliteRigs:
    def __init__(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.Lock()
        self._db = sqlite3.connect(path, isolation_level=None, check_same_thread=False, timeout=30)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(SCHEMA)

    def put(self, rig: RigRecord) -> None:
        with self._lock:
            self._db.execute(
                "INSERT OR REPLACE INTO rigs (owner, id, format, joint_map, report, data, created_at)"
                " VALUES (?, ?, ?, ?, ?, ?, ?)",
                (rig.owner, rig.id, rig.format, json.dumps(rig.joint_map), json.dumps(rig.report), rig.data,
                 rig.created_at),
            )  # fmt: skip

    def get(self, owner: str, rig_id: str) -> RigRecord | None:
        with self._lock:
            row = self._db.execute(
                "SELECT format, joint_map, report, data, created_at FROM rigs WHERE owner = ? AND id = ?",
                (owner, rig_id),
            ).fetchone()
        if row is None:
            return None
        fmt, joint_map, report, data, created_at = row
        return RigRecord(rig_id, owner, fmt, json.loads(joint_map), json.loads(report), bytes(data), created_at)

    def delete(self, owner: str, rig_id: str) -> bool:
        with self._lock:
            return self._db.execute("DELETE FROM rigs WHERE owner = ? AND id = ?", (owner, rig_id)).rowcount > 0

    def close(self) -> None:
        with self._lock:
            self._db.close()


class RedisRigs:
    def __init__(self, url: str):
        self.r = redis.Redis.from_url(url, socket_timeout=30)  # bytes in and out: the rig file is binary

    @staticmethod
    def _key(owner: str, rig_id: str) -> str:
        return f"{RIG_PREFIX}{owner}:{rig_id}"

    def put(self, rig: RigRecord) -> None:
        fields = {"format": rig.format, "joint_map": json.dumps(rig.joint_map), "report": json.dumps(rig.report),
                  "data": rig.data, "created_at": repr(rig.created_at)}  # fmt: skip
        self.r.hset(self._key(rig.owner, rig.id), mapping=fields)

    def get(self, owner: str, rig_id: str) -> RigRecord | None:
        fields = self.r.hgetall(self._key(owner, rig_id))
        if not fields:
            return None
        text = {k.decode(): v.decode() for k, v in fields.items() if k != b"data"}
        return RigRecord(rig_id, owner, text["format"], json.loads(text["joint_map"]), json.loads(text["report"]),
                         fields[b"data"], float(text["created_at"]))  # fmt: skip

    def delete(self, owner: str, rig_id: str) -> bool:
        return self.r.delete(self._key(owner, rig_id)) > 0

    def close(self) -> None:
        self.r.close()


def open_rig_store(settings: Settings) -> RigStore:
    """Where the settings keep jobs, the rigs go too (see store/__init__.py's open_store)."""
    if settings.store.startswith(("redis://", "rediss://", "unix://")):
        return RedisRigs(settings.store)
    return SqliteRigs(settings.data_dir / "omniskel.sqlite3")
