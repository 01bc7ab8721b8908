"""The shared job store: Redis. Each job is a hash (`omniskel:job:<id>`, one field per record field so replicas
update fields without read-modify-write); the work queue is a stream with a consumer group: a claim is a
delivery, `keep` re-claims the entry to reset its idle time, `finish` acknowledges and deletes it, and an entry
idle longer than the visibility timeout (its replica died) is taken over with XAUTOCLAIM. Results are strings
(`omniskel:result:<id>`) indexed by finish time in a sorted set, with their total size in a counter. A finished
job's id is published on `omniskel:finished`, so a waiting fetch on any replica wakes at once. Writes that belong
together go out as one pipeline: a round trip to Redis costs about as much as the command itself."""

from __future__ import annotations

import itertools
import json
import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

import redis

from . import CANCELLED_ERROR, FINISHED, JobRecord, Limits, OwnerQuotaError, SharedCancel, StoreFullError

T = TypeVar("T")
PREFIX = "omniskel:"
QUEUE = PREFIX + "queue"  # stream of {"id": job id}; its length is the number of unfinished jobs
GROUP = "workers"
RESULTS = PREFIX + "results"  # sorted set: job id → finished_at, for jobs whose result is stored
RESULT_BYTES = PREFIX + "result_bytes"
FINISHED_CHANNEL = PREFIX + "finished"  # pub/sub: the id of every job that finished
LISTEN_RETRY_S = 1.0  # the listener's pause before it subscribes again after Redis went away
LISTEN_POLL_S = 0.2  # how often the listener looks up from its subscription to see whether the store closed
TAKEOVER_EVERY_S = 1.0  # at most this often (or a quarter of the visibility timeout) a claim looks for stale jobs
RIG_PREFIX = PREFIX + "rig:"  # registered rigs (issue 22)
JSON_FIELDS = ("request", "finished_at", "expired_at", "meta", "error")
# KEYS: QUEUE, the owner's set, the job hash; ARGV: max unfinished, max per owner, job id, the hash's fields and
# values. Refuses past a limit ("full", "owner"), else stores the job and queues it ("queued").
ENQUEUE = """
if redis.call('XLEN', KEYS[1]) >= tonumber(ARGV[1]) then return 'full' end
if redis.call('SCARD', KEYS[2]) >= tonumber(ARGV[2]) then return 'owner' end
redis.call('HSET', KEYS[3], unpack(ARGV, 4))
redis.call('SADD', KEYS[2], ARGV[3])
redis.call('HSET', KEYS[3], 'entry', redis.call('XADD', KEYS[1], '*', 'id', ARGV[3]))
return 'queued'
"""
# KEYS: RESULTS, RESULT_BYTES; ARGV: finished_at, job id, size. Indexes a stored result and counts its size once,
# also when a job ran twice (a replica died after storing it).
INDEX_RESULT = """
if redis.call('ZADD', KEYS[1], ARGV[1], ARGV[2]) == 1 then redis.call('INCRBY', KEYS[2], ARGV[3]) end
"""


def _job_key(job_id: str) -> str:
    return f"{PREFIX}job:{job_id}"


def _owner_key(owner: str) -> str:
    """Set of an owner's unfinished job ids (its queue share)."""
    return f"{PREFIX}owner:{owner}"


def _result_key(job_id: str) -> str:
    return f"{PREFIX}result:{job_id}"


def _record(job_id: str, fields: dict[str, str]) -> JobRecord:
    return JobRecord(
        id=job_id,
        owner=fields["owner"],
        created_at=float(fields["created_at"]),
        state=fields["state"],
        stage=fields["stage"],
        cancel_requested=fields.get("cancel_requested") == "1",
        attempts=int(fields.get("attempts", 0)),
        **{name: json.loads(fields[name]) for name in JSON_FIELDS if name in fields},
    )


class RedisStore(SharedCancel):
    def __init__(self, url: str, limits: Limits):
        self.limits = limits
        self.r = redis.Redis.from_url(url, decode_responses=True, socket_timeout=10, health_check_interval=30)
        self.raw = redis.Redis.from_url(url, socket_timeout=30)  # result files are bytes
        self._group_ready = False  # created on first use: the server starts while Redis is still coming up
        self._closed = threading.Event()
        self._listener: threading.Thread | None = None
        self._index_result = self.raw.register_script(INDEX_RESULT)
        self._enqueue = self.r.register_script(ENQUEUE)
        self._entries: dict[str, str] = {}  # job id → its stream entry, for the jobs this store claimed
        self._takeover_at = 0.0  # monotonic time of the next look for stale jobs

    def _ensure_group(self) -> None:
        if self._group_ready:
            return
        try:
            self.r.xgroup_create(QUEUE, GROUP, id="0", mkstream=True)
        except redis.ResponseError as exc:
            if "BUSYGROUP" not in str(exc):
                raise
        self._group_ready = True

    def _in_group(self, call: Callable[..., T], *args: Any) -> T:
        """call(*args) with the consumer group there: created again when Redis lost it (restarted without
        persistence, or flushed), so the replicas recover without a restart of their own."""
        self._ensure_group()
        try:
            return call(*args)
        except redis.ResponseError as exc:
            if "NOGROUP" not in str(exc):
                raise
        self._group_ready = False
        self._ensure_group()
        return call(*args)

    def enqueue(self, job: JobRecord, max_unfinished: int, max_per_owner: int) -> None:
        """One round trip: ENQUEUE checks both limits and stores the job with its queue entry atomically."""
        self._ensure_group()
        fields = {
            "owner": job.owner,
            "request": json.dumps(job.request),
            "created_at": repr(job.created_at),
            "state": job.state,
            "stage": job.stage,
        }
        keys = [QUEUE, _owner_key(job.owner), _job_key(job.id)]
        verdict = self._enqueue(
            keys=keys, args=[max_unfinished, max_per_owner, job.id, *itertools.chain(*fields.items())]
        )
        if verdict == "full":
            raise StoreFullError(f"{max_unfinished} jobs are unfinished")
        if verdict == "owner":
            raise OwnerQuotaError(f"this key has {max_per_owner} unfinished jobs")

    def claim(self, worker: str, visibility_s: float) -> JobRecord | None:
        return self._in_group(self._claim, worker, visibility_s)

    def _claim(self, worker: str, visibility_s: float) -> JobRecord | None:
        while True:
            entries = self._stale(worker, visibility_s) or [
                e for _, batch in self.r.xreadgroup(GROUP, worker, {QUEUE: ">"}, count=1) for e in batch
            ]
            if not entries:
                return None
            entry, data = entries[0]
            key = _job_key(data["id"])
            fields = self.r.hgetall(key)
            if not fields or fields["state"] in FINISHED:  # finished or cancelled while queued
                self._ack(entry, data["id"])
                continue
            if fields.get("cancel_requested") == "1":  # cancelled while its replica died with it
                self._settle_cancelled(data["id"], entry)
                continue
            pipe = self.r.pipeline(transaction=False)  # one round trip
            pipe.hset(key, mapping={"entry": entry, "claimed_by": worker})
            pipe.hincrby(key, "attempts", 1)
            pipe.hgetall(key)
            self._entries[data["id"]] = entry
            return _record(data["id"], pipe.execute()[-1])

    def _stale(self, worker: str, visibility_s: float) -> list:
        """One entry claimed more than visibility_s ago (its replica died), taken over for `worker`; looked for
        on every claim while there are some, else at most every TAKEOVER_EVERY_S (a round trip saved per claim)."""
        if time.monotonic() < self._takeover_at:
            return []
        _, stale, _ = self.r.xautoclaim(QUEUE, GROUP, worker, int(visibility_s * 1000), "0-0", count=1)
        if not stale:
            self._takeover_at = time.monotonic() + min(TAKEOVER_EVERY_S, visibility_s / 4)
        return stale

    def _ack(self, entry: str, job_id: str, owner: str | None = None) -> None:
        """The job is finished: off the queue and out of its owner's share, and announced."""
        if owner is None:
            owner = self.r.hget(_job_key(job_id), "owner")
        pipe = self.r.pipeline()
        self._queue_ack(pipe, entry, job_id, owner)
        pipe.execute()

    @staticmethod
    def _queue_ack(pipe: redis.client.Pipeline, entry: str, job_id: str, owner: str | None) -> None:
        pipe.xack(QUEUE, GROUP, entry)
        pipe.xdel(QUEUE, entry)
        if owner is not None:
            pipe.srem(_owner_key(owner), job_id)
        pipe.publish(FINISHED_CHANNEL, job_id)

    def _settle_cancelled(self, job_id: str, entry: str) -> None:
        fields = {"state": "cancelled", "finished_at": json.dumps(time.time()), "error": json.dumps(CANCELLED_ERROR)}
        pipe = self.r.pipeline()
        pipe.hset(_job_key(job_id), mapping=fields)
        pipe.expire(_job_key(job_id), int(self.limits.ttl_s + self.limits.tombstone_s))
        pipe.execute()
        self._ack(entry, job_id)

    def keep(self, job_id: str, worker: str, stage: str) -> bool:
        key = _job_key(job_id)
        entry, cancel = self.r.hmget(key, "entry", "cancel_requested")
        if entry is None:
            return False
        self.r.xclaim(QUEUE, GROUP, worker, 0, [entry], justid=True)  # resets the entry's idle time
        self.r.hset(key, mapping={"state": "running", "stage": stage})
        return cancel != "1"

    def finish(self, job: JobRecord, result: bytes | None) -> None:
        """One round trip (a MULTI on the bytes connection): the outcome, its file and its index entry, the ack
        (the entry this store claimed; looked up when another instance did) and the announcement."""
        key = _job_key(job.id)
        entry = self._entries.pop(job.id, None) or self.r.hget(key, "entry")
        fields = {"state": job.state, "stage": job.stage, "finished_at": json.dumps(job.finished_at)}
        fields.update({name: json.dumps(getattr(job, name)) for name in ("meta", "error")})
        pipe = self.raw.pipeline()
        if result is not None:
            fields["result_bytes"] = str(len(result))
            pipe.set(_result_key(job.id), result, ex=int(self.limits.ttl_s) + 60)  # the sweep drops it first
            self._index_result(keys=[RESULTS, RESULT_BYTES], args=[job.finished_at, job.id, len(result)], client=pipe)
        pipe.hset(key, mapping=fields)
        pipe.hdel(key, "claimed_by")
        pipe.expire(key, int(self.limits.ttl_s + self.limits.tombstone_s))
        if entry is not None:
            self._queue_ack(pipe, entry, job.id, job.owner)
        else:
            pipe.publish(FINISHED_CHANNEL, job.id)
        pipe.execute()

    def release(self, job_id: str) -> None:
        key = _job_key(job_id)
        self._entries.pop(job_id, None)
        entry = self.r.hget(key, "entry")
        new_entry = self.r.xadd(QUEUE, {"id": job_id})
        self.r.hset(key, "entry", new_entry)
        self.r.hdel(key, "claimed_by")
        if entry is not None:  # off the queue (the new entry replaces it); still in the owner's share
            pipe = self.r.pipeline()
            pipe.xack(QUEUE, GROUP, entry)
            pipe.xdel(QUEUE, entry)
            pipe.execute()

    def get(self, job_id: str) -> JobRecord | None:
        fields = self.r.hgetall(_job_key(job_id))
        return _record(job_id, fields) if fields else None

    def result(self, job_id: str) -> bytes | None:
        return self.raw.get(_result_key(job_id))

    def _cancel_unfinished(self, job_id: str) -> None:
        state, claimed_by, entry = self.r.hmget(_job_key(job_id), "state", "claimed_by", "entry")
        if state == "queued" and claimed_by is None:
            self._settle_cancelled(job_id, entry)
        else:
            self.r.hset(_job_key(job_id), "cancel_requested", "1")

    def _expire(self, job_id: str, now: float) -> None:
        """Drop one result (its size leaves the counter exactly once, whichever replica gets here first)."""
        key = _job_key(job_id)
        if self.r.zrem(RESULTS, job_id):
            self.r.decrby(RESULT_BYTES, int(self.r.hget(key, "result_bytes") or 0))
            self.raw.delete(_result_key(job_id))
        if self.r.exists(key):
            self.r.hset(key, "expired_at", json.dumps(now))

    def sweep(self) -> int:
        now = time.time()
        old = self.r.zrangebyscore(RESULTS, "-inf", now - self.limits.ttl_s)
        for job_id in old:
            self._expire(job_id, now)
        dropped = len(old)
        while int(self.r.get(RESULT_BYTES) or 0) > self.limits.max_total_result_bytes:
            oldest = self.r.zrange(RESULTS, 0, 0)
            if not oldest:
                break
            self._expire(oldest[0], now)
            dropped += 1
        return dropped

    def counts(self) -> dict[str, int]:
        return self._in_group(self._counts)

    def _counts(self) -> dict[str, int]:
        unfinished = self.r.xlen(QUEUE)
        running = self.r.xpending(QUEUE, GROUP)["pending"]
        return {"queued": unfinished - running, "running": running, "done": self.r.zcard(RESULTS)}

    def listen(self, on_finished: Callable[[str], None]) -> None:
        """A daemon thread subscribed to FINISHED_CHANNEL (again after Redis went away) until close()."""

        def run() -> None:
            while not self._closed.is_set():
                try:
                    with self.r.pubsub(ignore_subscribe_messages=True) as pubsub:
                        pubsub.subscribe(FINISHED_CHANNEL)
                        while not self._closed.is_set():
                            message = pubsub.get_message(timeout=LISTEN_POLL_S)
                            if message is not None:
                                on_finished(message["data"])
                except redis.RedisError:
                    self._closed.wait(LISTEN_RETRY_S)

        self._listener = threading.Thread(target=run, name="job-store-listener", daemon=True)
        self._listener.start()

    def close(self) -> None:
        self._closed.set()
        if self._listener is not None:  # its connection comes from the pool closed below
            self._listener.join(LISTEN_RETRY_S + LISTEN_POLL_S)
        self.r.close()
        self.raw.close()
