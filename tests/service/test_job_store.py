"""The job store on both backends (SQLite file, real redis-server), and jobs across real server processes:
replicas sharing one Redis, a replica killed mid-job, results surviving restarts."""

from __future__ import annotations

import os
import queue
import signal
import time

import pytest

from omniskel.service.store import JobRecord, Limits, OwnerQuotaError, StoreFullError
from omniskel.service.store.redis import RedisStore
from omniskel.service.store.sqlite import SqliteStore

BODY = {"text": "a person walks forward", "duration_s": 2.0, "seed": 11, "format": "bvh"}
LIMITS = Limits(ttl_s=60, max_result_bytes=10_000, max_total_result_bytes=250, tombstone_s=600)
RESULT_SIZE = 200_000  # a long clip's file
CAPPED = Limits(ttl_s=3600, max_result_bytes=RESULT_SIZE, max_total_result_bytes=50 * RESULT_SIZE, tombstone_s=3600)
RSS_GROWTH_BOUND = 16 * 2**20  # after the first few hundred jobs: allocator noise, not a result kept


def open_backend(request, tmp_path, limits: Limits):
    """The store `request.param` names, empty."""
    if request.param == "sqlite":
        return SqliteStore(tmp_path / "jobs.sqlite3", limits)
    backend = RedisStore(request.getfixturevalue("redis_url"), limits)
    backend.r.flushdb()
    return backend


@pytest.fixture(params=["sqlite", "redis"])
def store(request, tmp_path):
    backend = open_backend(request, tmp_path, LIMITS)
    yield backend
    backend.close()


@pytest.fixture(params=["sqlite", "redis"])
def capped_store(request, tmp_path):
    backend = open_backend(request, tmp_path, CAPPED)
    yield backend
    backend.close()


def job(job_id: str, created_at: float = 0.0) -> JobRecord:
    return JobRecord(
        id=job_id, owner="k", request={"body": BODY, "format": "bvh"}, created_at=created_at or time.time()
    )


def finish(store, record: JobRecord, data: bytes) -> None:
    record.state, record.finished_at, record.meta = "done", time.time(), {"format": "bvh"}
    store.finish(record, data)


def test_a_job_is_claimed_once_and_again_after_its_claim_lapses(store):
    store.enqueue(job("a"), 2, 2)
    store.enqueue(job("b"), 2, 2)
    with pytest.raises(StoreFullError):
        store.enqueue(job("c"), 2, 2)
    with pytest.raises(OwnerQuotaError):
        store.enqueue(job("c"), 10, 2)
    first = store.claim("w1", visibility_s=0.3)
    assert first.id == "a" and first.attempts == 1 and first.request["body"] == BODY
    assert store.keep("a", "w1", "mask") and store.get("a").stage == "mask"
    second = store.claim("w2", visibility_s=0.3)
    assert second.id == "b" and store.claim("w2", visibility_s=0.3) is None  # a is still w1's
    time.sleep(0.5)  # w1 died: no keep within the visibility timeout
    again = store.claim("w2", visibility_s=0.3)
    assert again is not None and again.attempts == 2
    finish(store, again, b"x" * 100)
    assert store.get(again.id).state == "done" and store.result(again.id) == b"x" * 100
    assert store.claim("w3", visibility_s=0.0) is not None  # b (lapsed as well); a is finished and acknowledged


def test_results_beyond_the_total_cap_expire_oldest_first(store):
    for name in ("a", "b", "c"):
        store.enqueue(job(name), 10, 10)
        finish(store, store.claim("w", 30), name.encode() * 100)
        time.sleep(0.01)
    assert store.sweep() == 1  # 300 bytes stored, 250 allowed
    assert store.get("a").expired_at is not None and store.result("a") is None
    assert store.result("b") == b"b" * 100 and store.result("c") == b"c" * 100


def test_cancel_queued_running_and_finished_jobs(store):
    for name in ("finished", "running", "queued"):  # claimed in queue order
        store.enqueue(job(name), 10, 10)
    finish(store, store.claim("w", 30), b"file")
    assert store.claim("w", 30).id == "running"
    assert store.cancel("finished").state == "done" and store.get("finished").expired_at is not None
    assert store.cancel("running").cancel_requested and not store.keep("running", "w", "mask")
    assert store.cancel("queued").state == "cancelled"  # nobody had claimed it: cancelled at once
    assert store.claim("w", 30) is None
    assert store.cancel("nope") is None


def stored_results(store) -> tuple[int, int]:
    """How many results the store really holds and their bytes (the data, not the store's own counter)."""
    if isinstance(store, SqliteStore):
        with store._lock:
            count, total = store._db.execute(
                "SELECT count(*), coalesce(sum(length(result)), 0) FROM jobs WHERE result IS NOT NULL"
            ).fetchone()
        return count, total
    keys = list(store.r.scan_iter(match="omniskel:result:*", count=1000))
    return len(keys), sum(store.r.strlen(key) for key in keys)


def rss_bytes() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def test_a_thousand_large_results_stay_within_the_cap_and_the_memory_bound(capped_store):
    """1,000 finished jobs of 200 KB through a store capped at 50 results (10 MB), swept after each job as the
    consumer does every second: what is stored never passes the cap for longer than one job, and neither this
    process's RSS (the store client; for SQLite the whole store) nor Redis's own memory keeps growing."""
    store, cap = capped_store, CAPPED.max_total_result_bytes
    filler = os.urandom(RESULT_SIZE - 8)
    rss_after_warmup = 0
    for n in range(1000):
        record = job(f"j{n:04d}")
        store.enqueue(record, 10, 10)
        finish(store, store.claim("w", 30), n.to_bytes(8, "big") + filler)
        store.sweep()
        if n == 300:
            rss_after_warmup = rss_bytes()
        if n % 100 == 99:
            count, total = stored_results(store)
            assert total <= cap and count == cap // RESULT_SIZE
    assert rss_bytes() - rss_after_warmup < RSS_GROWTH_BOUND
    assert store.result("j0999")[:8] == (999).to_bytes(8, "big") and store.get("j0000").expired_at is not None
    if isinstance(store, RedisStore):
        assert store.r.info("memory")["used_memory"] < cap + 16 * 2**20


def test_redis_announces_every_finished_job_to_every_replica(redis_url):
    """A waiting fetch on any replica wakes on the announcement instead of polling the store."""
    runner, other = RedisStore(redis_url, LIMITS), RedisStore(redis_url, LIMITS)
    runner.r.flushdb()
    heard: queue.Queue[str] = queue.Queue()
    other.listen(heard.put)
    try:
        time.sleep(0.3)  # the listener thread subscribes
        for name in ("done", "cancelled"):
            runner.enqueue(job(name), 10, 10)
        finish(runner, runner.claim("w", 30), b"file")
        runner.cancel("cancelled")
        assert [heard.get(timeout=5), heard.get(timeout=5)] == ["done", "cancelled"]
    finally:
        runner.close()
        other.close()


# ---- real server processes ----------------------------------------------------------------------------------


def poll(client, url: str, until=("done", "failed", "cancelled"), timeout: float = 60) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        status = client.get(url).json()
        if status.get("status") in until:
            return status
        time.sleep(0.05)
    raise AssertionError(f"{url} did not reach {until}: {status}")


def test_replicas_share_jobs_survive_a_sigkill_and_restarts(start_replica, redis_url):
    knobs = {"STORE": redis_url, "JOB_VISIBILITY_S": "2"}
    a, b = start_replica(**knobs), start_replica(**knobs)
    a.wait_ready(), b.wait_ready()
    with a.client() as ca, b.client() as cb:
        reference = cb.post("/v1/generate", json=BODY)
        assert reference.status_code == 200
        created = ca.post("/v1/jobs", json=BODY)
        assert created.status_code == 202
        url = created.json()["status_url"]
        assert poll(cb, url)["status"] == "done"  # made on A, polled on B
        assert cb.get(url + "/result").content == reference.content
        assert cb.delete(url).status_code == 200 and ca.get(url).status_code == 410
    assert b.stop() == 0

    # only A consumes, slowly: SIGKILL it mid-job; a fresh replica takes the job over after the visibility timeout
    assert a.stop() == 0
    slow = start_replica(stage_s=1.0, **knobs).wait_ready()
    with slow.client() as c:
        url = c.post("/v1/jobs", json=BODY).json()["status_url"]
        assert poll(c, url, until=("running",))["status"] == "running"
    slow.stop(signal.SIGKILL)
    c_replica = start_replica(**knobs).wait_ready()
    with c_replica.client() as c:
        status = poll(c, url)
        assert status["status"] == "done"
        assert c.get(url + "/result").content == reference.content  # seeded: the re-run gives the same file
    assert c_replica.stop() == 0

    # restart both: the finished result is still there
    a, b = start_replica(**knobs), start_replica(**knobs)
    a.wait_ready(), b.wait_ready()
    with a.client() as ca, b.client() as cb:
        assert ca.get(url).json()["status"] == "done"
        assert cb.get(url + "/result").content == reference.content


def test_a_finished_job_survives_a_restart_on_sqlite(start_replica, tmp_path):
    knobs = {"DATA_DIR": str(tmp_path / "data")}
    first = start_replica(**knobs).wait_ready()
    with first.client() as c:
        url = c.post("/v1/jobs", json=BODY).json()["status_url"]
        assert poll(c, url)["status"] == "done"
        before = c.get(url + "/result").content
    assert first.stop() == 0
    second = start_replica(**knobs).wait_ready()
    with second.client() as c:
        assert c.get(url).json()["status"] == "done" and c.get(url + "/result").content == before
