"""The job store on both backends (SQLite file, real redis-server), and jobs across real server processes:
replicas sharing one Redis, a replica killed mid-job, results surviving restarts."""

from __future__ import annotations

import queue
import signal
import time

import pytest

from omniskel.service.store import JobRecord, Limits, StoreFullError
from omniskel.service.store.redis import RedisStore
from omniskel.service.store.sqlite import SqliteStore

BODY = {"text": "a person walks forward", "duration_s": 2.0, "seed": 11, "format": "bvh"}
LIMITS = Limits(ttl_s=60, max_result_bytes=10_000, max_total_result_bytes=250, tombstone_s=600)


@pytest.fixture(params=["sqlite", "redis"])
def store(request, tmp_path):
    if request.param == "sqlite":
        backend = SqliteStore(tmp_path / "jobs.sqlite3", LIMITS)
    else:
        url = request.getfixturevalue("redis_url")
        backend = RedisStore(url, LIMITS)
        backend.r.flushdb()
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
