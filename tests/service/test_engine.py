"""The batcher on its own (no HTTP): batching rules, admission, deadlines, cancellation, failure isolation."""

from __future__ import annotations

import asyncio
import threading

import pytest
from svc_fakes import FakePipeline

from omniskel.model.pipeline import GenerationRequest
from omniskel.model.skeleton import presets
from omniskel.service import errors
from omniskel.service.engine import Engine
from omniskel.service.errors import ServiceError
from omniskel.service.metrics import Metrics
from omniskel.service.settings import Settings

SKELETON = presets()["default"]


def req(text: str, duration_s: float | None = 2.0, seed: int | None = 1) -> GenerationRequest:
    return GenerationRequest(text, SKELETON, duration_s=duration_s, seed=seed)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 30))


async def started(pipeline, **knobs) -> Engine:
    knobs.setdefault("warmup", False)
    engine = Engine(Settings(**knobs), Metrics(), pipeline)
    await engine.start()
    return engine


async def gather(engine: Engine, requests, **kw):
    return await asyncio.gather(*(engine.generate(r, **kw) for r in requests), return_exceptions=True)


def test_concurrent_requests_share_a_batch_up_to_max_batch_size():
    async def main():
        fake = FakePipeline()
        engine = await started(fake, max_batch_size=4, max_wait_ms=200)
        results = await gather(engine, [req(f"r{i}", seed=i) for i in range(6)])
        await engine.close()
        return fake, results

    fake, results = run(main())
    assert [r.seed for r in results] == list(range(6))  # every request gets its own result, in order
    assert [len(b) for b in fake.batches] == [4, 2]


def test_frame_budget_and_length_buckets_split_batches():
    async def main():
        fake = FakePipeline()
        # budget 100 frames: two 2 s (40-frame) clips fit, a third does not; 8 s clips go to another bucket
        engine = await started(fake, max_batch_size=8, max_frames_per_batch=100, max_wait_ms=200)
        reqs = [req("s1"), req("long1", 8.0), req("s2"), req("s3"), req("long2", 8.0)]
        await gather(engine, reqs)
        await engine.close()
        return fake

    fake = run(main())
    assert sorted(map(sorted, fake.batches)) == [["long1"], ["long2"], ["s1", "s2"], ["s3"]]
    assert all(not ({"s1", "s2", "s3"} & set(b) and {"long1", "long2"} & set(b)) for b in fake.batches)


def test_max_wait_applies_only_when_a_batch_mate_may_come():
    async def main():
        engine = await started(FakePipeline(), max_batch_size=8, max_wait_ms=500)
        loop = asyncio.get_running_loop()
        t = loop.time()
        await engine.generate(req("alone on an idle service"))
        alone = loop.time() - t
        with engine.exporting():  # another client is busy exporting: it may come back, so wait for it
            t = loop.time()
            await engine.generate(req("someone may join"))
            waited = loop.time() - t
        await engine.close()
        return alone, waited

    alone, waited = run(main())
    assert alone < 0.4 and 0.45 <= waited < 2.0


def test_full_queue_rejects_at_once_with_retry_after():
    async def main():
        gate = threading.Event()
        engine = await started(FakePipeline(gate=gate), max_batch_size=1, max_queue=2, max_wait_ms=0)
        running = asyncio.ensure_future(engine.generate(req("running")))
        await asyncio.sleep(0.1)  # now inside the pipeline, blocked on the gate
        queued = [asyncio.ensure_future(engine.generate(req(f"q{i}"))) for i in range(2)]
        await asyncio.sleep(0.05)
        with pytest.raises(ServiceError) as info:
            await engine.generate(req("one too many"))
        gate.set()
        await asyncio.gather(running, *queued)
        await engine.close()
        return info.value, engine.metrics.rejected.labels("queue_full")._value.get()

    error, rejected = run(main())
    assert error.kind is errors.QUEUE_FULL and error.retry_after_s >= 1
    assert rejected == 1


def test_deadline_drops_queued_work_and_can_only_shorten():
    async def main():
        gate = threading.Event()
        fake = FakePipeline(gate=gate)
        engine = await started(fake, max_batch_size=1, max_wait_ms=0, default_deadline_s=0.3)
        blocker = asyncio.ensure_future(engine.generate(req("blocker"), deadline_s=100))  # capped at 0.3 s
        await asyncio.sleep(0.05)
        with pytest.raises(ServiceError) as info:
            await engine.generate(req("late"), deadline_s=0.1)
        with pytest.raises(ServiceError) as capped:
            await blocker
        gate.set()
        await asyncio.sleep(0.1)
        await engine.close()
        return fake, info.value, capped.value

    fake, error, capped = run(main())
    assert error.kind is errors.DEADLINE_EXCEEDED and capped.kind is errors.DEADLINE_EXCEEDED
    assert ["late"] not in fake.batches  # dropped before any batch ran it
    assert "blocker" in fake.cancelled  # the running one was dropped between stages


def test_cancelled_caller_is_dropped_before_the_batch_and_between_stages():
    async def main():
        gate = threading.Event()
        fake = FakePipeline(stage_s=0.05, gate=gate)
        engine = await started(fake, max_batch_size=1, max_wait_ms=0)
        running = asyncio.ensure_future(engine.generate(req("running")))
        await asyncio.sleep(0.05)
        waiting = asyncio.ensure_future(engine.generate(req("waiting")))
        await asyncio.sleep(0.05)
        waiting.cancel()
        running.cancel()
        gate.set()
        await asyncio.sleep(0.5)
        await engine.close()
        return fake, engine.metrics.cancelled.labels("client_disconnect")._value.get()

    fake, cancelled = run(main())
    assert fake.batches == [["running"]]  # "waiting" never reached the pipeline
    assert fake.cancelled == ["running"]  # "running" stopped at the next stage boundary
    assert cancelled == 2


def test_a_failing_batch_is_split_and_only_the_offender_fails():
    async def main():
        gate = threading.Event()
        fake = FakePipeline(gate=gate)
        engine = await started(fake, max_batch_size=8, max_wait_ms=0)
        first = asyncio.ensure_future(engine.generate(req("first")))
        await asyncio.sleep(0.05)
        texts = ["a", "b", "poison", "c", "bad", "oom"]
        pending = [asyncio.ensure_future(engine.generate(req(t))) for t in texts]
        await asyncio.sleep(0.05)
        gate.set()
        results = await asyncio.gather(first, *pending, return_exceptions=True)
        ok_after = await engine.generate(req("after"))
        await engine.close()
        return fake, dict(zip(["first", *texts], results)), ok_after, engine

    fake, results, ok_after, engine = run(main())
    assert results["poison"].kind is errors.INTERNAL
    assert results["oom"].kind is errors.OUT_OF_MEMORY
    assert results["bad"].kind is errors.INVALID_REQUEST and results["bad"].details[0]["loc"] == ["text"]
    assert all(results[t].seed == 1 for t in ("first", "a", "b", "c"))
    assert ["poison"] in fake.batches and ["oom"] in fake.batches  # retried down to batches of one
    assert ok_after.seed == 1  # the engine keeps serving
    assert engine.metrics.oom._value.get() >= 1


def test_repeated_out_of_memory_turns_readiness_off():
    async def main():
        engine = await started(FakePipeline(), max_wait_ms=0, oom_unready_after=2)
        for _ in range(2):
            with pytest.raises(ServiceError):
                await engine.generate(req("oom"))
        state = engine.state
        with pytest.raises(ServiceError) as info:
            await engine.generate(req("fine"))
        await engine.close()
        return state, info.value

    state, error = run(main())
    assert state == "failed" and error.kind is errors.NOT_READY


def test_drain_finishes_admitted_work_and_refuses_new():
    async def main():
        fake = FakePipeline(stage_s=0.05)
        engine = await started(fake, max_batch_size=1, max_wait_ms=0)
        admitted = [asyncio.ensure_future(engine.generate(req(f"a{i}"))) for i in range(3)]
        await asyncio.sleep(0.01)
        engine.begin_drain()
        with pytest.raises(ServiceError) as refused:
            await engine.generate(req("late"))
        idle = await engine.wait_idle(10)
        results = await asyncio.gather(*admitted)
        await engine.close()
        return refused.value, idle, results

    refused, idle, results = run(main())
    assert refused.kind is errors.DRAINING and idle
    assert len(results) == 3


def test_warmup_runs_one_generation_per_bucket_before_ready():
    async def main():
        fake = FakePipeline()
        engine = Engine(Settings(length_buckets_s=[2.0, 4.0, 9.8]), Metrics(), fake)
        states = []
        engine.on_state_change(states.append)
        await engine.start()
        await engine.close()
        return fake, states

    fake, states = run(main())
    assert len(fake.batches) == 3
    assert states[:2] == ["warming", "ready"]


class DeviceErrorPipeline(FakePipeline):
    """Every batch holding a "cuda" text fails as a sticky CUDA error does."""

    def generate(self, requests, on_stage=None, should_cancel=None):
        if any("cuda" in r.text for r in requests):
            raise RuntimeError("CUDA error: an illegal memory access was encountered")
        return super().generate(requests, on_stage, should_cancel)


def test_repeated_device_errors_fail_the_engine_and_other_errors_do_not():
    async def main():
        engine = await started(DeviceErrorPipeline(), max_wait_ms=0, device_errors_fatal_after=2)
        with pytest.raises(ServiceError):
            await engine.generate(req("poison"))  # an ordinary bug: not a device error
        with pytest.raises(ServiceError):
            await engine.generate(req("cuda"))
        after_one = engine.state
        with pytest.raises(ServiceError) as info:
            await engine.generate(req("cuda"))
        state = engine.state
        await engine.close()
        return after_one, state, info.value

    after_one, state, error = run(main())
    assert after_one == "ready" and state == "failed" and error.kind is errors.INTERNAL
