"""`omniskel bench serve`: a bounded closed-loop load generator against a real server on loopback.

It starts the server in a subprocess (so the load generator does not share its interpreter), then runs C
concurrent clients per level, each sending the next request as soon as the last one returned, and reads batch
sizes from /metrics. The service's overhead is measured per request against the pipeline's own time for that
same request (its Server-Timing), not against a separate run: on a shared CPU box separate runs differ by
more than the overhead. Optionally a soak at the highest level, reporting the server's RSS at start and end,
and `jobs` sequential async-job round trips (submit, poll, fetch), each against its own generation time: the
job store's overhead (run it once per store: OMNISKEL_STORE=redis://… for Redis, SQLite otherwise).

    from omniskel.bench.serve import run_serve_benchmark, format_report
    print(format_report(run_serve_benchmark(levels=(1, 4, 16, 32), seconds_per_level=20)))
"""

from __future__ import annotations

import asyncio
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from prometheus_client.parser import text_string_to_metric_families

from omniskel.service.settings import ENV_PREFIX, Settings

if TYPE_CHECKING:
    import httpx  # a dev dependency: imported where the benchmark runs, so the package imports without it

BENCH_TEXT = "a person walks forward, turns left and waves"
JOB_POLL_S = 0.001  # the --jobs client's poll interval (part of what it measures)


def env_store(server_env: dict[str, str] | None) -> str:
    """The job store the benchmarked server uses (server_env, else this process's environment)."""
    return (server_env or {}).get(f"{ENV_PREFIX}STORE") or os.environ.get(f"{ENV_PREFIX}STORE", "sqlite")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    k = min(len(ordered) - 1, max(0, round(q * (len(ordered) - 1))))
    return ordered[k]


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def _scrape(client: httpx.Client) -> dict[str, float]:
    """The few series the report needs, summed over labels."""
    wanted = {
        "omniskel_batch_size_sum",
        "omniskel_batch_size_count",
        "omniskel_requests_rejected_total",
        "process_resident_memory_bytes",
    }
    out = dict.fromkeys(wanted, 0.0)
    for family in text_string_to_metric_families(client.get("/metrics").text):
        for sample in family.samples:
            if sample.name in wanted:
                out[sample.name] += sample.value
    return out


async def _level(url: str, clients: int, seconds: float, body: dict[str, Any]) -> dict[str, Any]:
    import httpx

    latencies: list[float] = []
    pipeline: list[float] = []  # the pipeline's own time for the same requests, from Server-Timing
    exports: list[float] = []
    statuses: dict[int, int] = {}
    stop_at = time.monotonic() + seconds
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)

    async with httpx.AsyncClient(base_url=url, timeout=300, limits=limits) as client:

        async def one_client(i: int) -> None:
            n = 0
            while time.monotonic() < stop_at:
                t = time.perf_counter()
                r = await client.post("/v1/generate", json={**body, "seed": body["seed"] + 1000 * i + n})
                n += 1
                statuses[r.status_code] = statuses.get(r.status_code, 0) + 1
                if r.status_code == 200:
                    latencies.append(time.perf_counter() - t)
                    timing = dict(part.strip().split(";dur=") for part in r.headers["server-timing"].split(","))
                    pipeline.append(float(timing["pipeline"]) / 1000)
                    exports.append(float(timing["export"]) / 1000)
                elif r.status_code == 429:
                    await asyncio.sleep(float(r.headers.get("retry-after", "1")))

        started = time.monotonic()
        await asyncio.gather(*(one_client(i) for i in range(clients)))
        wall = time.monotonic() - started
    return {
        "clients": clients,
        "ok": len(latencies),
        "wall_s": wall,
        "throughput_rps": len(latencies) / wall,
        "p50_s": _percentile(latencies, 0.50),
        "p95_s": _percentile(latencies, 0.95),
        "p99_s": _percentile(latencies, 0.99),
        "pipeline_p50_s": _percentile(pipeline, 0.50),
        "export_p50_s": _percentile(exports, 0.50),
        # per request: client latency against the pipeline's own time for that same request
        "overhead": _median([lat / p - 1 for lat, p in zip(latencies, pipeline)]),
        "overhead_ms": 1000 * _median([lat - p for lat, p in zip(latencies, pipeline)]),
        "statuses": statuses,
    }


def _server_timing(response: httpx.Response) -> dict[str, float]:
    """Server-Timing as seconds per part."""
    parts = dict(part.strip().split(";dur=") for part in response.headers["server-timing"].split(","))
    return {name: float(ms) / 1000 for name, ms in parts.items()}


def _job_round_trips(client: httpx.Client, count: int, body: dict[str, Any]) -> dict[str, Any]:
    """`count` jobs one after another, each twice: submit then poll every JOB_POLL_S then fetch, and submit then
    one waiting fetch (`/result?wait_s=`). Overhead = the round trip minus the generation's own total (its
    Server-Timing), per job; the same for POST /v1/generate for comparison."""
    job_over, wait_over, sync_over, trips = [], [], [], []
    for n in range(count):
        seeded = {**body, "seed": 50_000 + n}
        started = time.perf_counter()
        status_url = client.post("/v1/jobs", json=seeded).raise_for_status().json()["status_url"]
        while client.get(status_url).json()["status"] in ("queued", "running"):
            time.sleep(JOB_POLL_S)
        result = client.get(status_url + "/result").raise_for_status()
        trips.append(time.perf_counter() - started)
        job_over.append(trips[-1] - _server_timing(result)["total"])
        started = time.perf_counter()
        status_url = client.post("/v1/jobs", json=seeded).raise_for_status().json()["status_url"]
        waited = client.get(status_url + "/result", params={"wait_s": 60}).raise_for_status()
        wait_over.append(time.perf_counter() - started - _server_timing(waited)["total"])
        started = time.perf_counter()
        sync = client.post("/v1/generate", json=seeded).raise_for_status()
        sync_over.append(time.perf_counter() - started - _server_timing(sync)["total"])
    return {
        "count": count,
        "round_trip_p50_s": _percentile(trips, 0.5),
        "job_overhead_p50_ms": 1000 * _percentile(job_over, 0.5),
        "job_overhead_p95_ms": 1000 * _percentile(job_over, 0.95),
        "waiting_job_overhead_p50_ms": 1000 * _percentile(wait_over, 0.5),
        "waiting_job_overhead_p95_ms": 1000 * _percentile(wait_over, 0.95),
        "generate_overhead_p50_ms": 1000 * _percentile(sync_over, 0.5),
    }


def run_serve_benchmark(
    bundle: str | Path | None = None,
    levels: tuple[int, ...] = (1, 4, 16, 32),
    seconds_per_level: float = 20.0,
    clip_s: float = 3.0,
    fmt: str = "bvh",
    soak_s: float = 0.0,
    server_env: dict[str, str] | None = None,
    url: str | None = None,
    jobs: int = 0,
) -> dict[str, Any]:
    """Benchmark the service. bundle: the model (default: the settings' bundle, else a tiny random-init one,
    flagged in the result). url: an already running server instead of starting one. server_env: extra
    OMNISKEL_* variables for the started server. soak_s > 0: a soak at the highest level with the server's RSS
    before and after. jobs > 0: that many async-job round trips (the job store's overhead)."""
    try:
        import httpx
    except ImportError as exc:
        raise ModuleNotFoundError("omniskel bench serve needs httpx, a dev dependency: pip install httpx") from exc
    body = {"text": BENCH_TEXT, "duration_s": clip_s, "seed": 1, "format": fmt}
    result: dict[str, Any] = {"levels": [], "clip_s": clip_s, "format": fmt}
    proc = None
    tmp = None
    try:
        if url is None:
            if bundle is None:
                try:
                    bundle = Settings().resolve_bundle()
                except FileNotFoundError:
                    from omniskel.model.bundle import make_random_bundle

                    tmp = tempfile.TemporaryDirectory()
                    bundle = Path(tmp.name) / "tiny"
                    make_random_bundle(bundle, size="tiny")
                    result["note"] = "no bundled default model found: benchmarked a tiny random-init bundle"
            bundle = Path(bundle)
            result["bundle"] = str(bundle)
            http_port, grpc_port = _free_port(), _free_port()
            if tmp is None:
                tmp = tempfile.TemporaryDirectory()
            env = {
                f"{ENV_PREFIX}DATA_DIR": tmp.name,  # a fresh SQLite job store unless the caller names one
                **os.environ,
                f"{ENV_PREFIX}BUNDLE": str(bundle),
                f"{ENV_PREFIX}HOST": "127.0.0.1",
                f"{ENV_PREFIX}HTTP_PORT": str(http_port),
                f"{ENV_PREFIX}GRPC_PORT": str(grpc_port),
                f"{ENV_PREFIX}LOG_LEVEL": "warning",
                **(server_env or {}),
            }
            proc = subprocess.Popen([sys.executable, "-m", "omniskel.service.server"], env=env)
            url = f"http://127.0.0.1:{http_port}"
            result["server_pid"] = proc.pid
        with httpx.Client(base_url=url, timeout=10) as probe:
            deadline = time.monotonic() + 600
            while True:
                try:
                    if probe.get("/readyz").status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline or (proc is not None and proc.poll() is not None):
                    raise RuntimeError("the server did not become ready")
                time.sleep(0.2)
            result["model_id"] = probe.get("/v1/info").json()["model_id"]
            for clients in levels:
                before = _scrape(probe)
                level = asyncio.run(_level(url, clients, seconds_per_level, body))
                after = _scrape(probe)
                batches = after["omniskel_batch_size_count"] - before["omniskel_batch_size_count"]
                summed = after["omniskel_batch_size_sum"] - before["omniskel_batch_size_sum"]
                level["mean_batch_size"] = summed / batches if batches else float("nan")
                level["rejected"] = (
                    after["omniskel_requests_rejected_total"] - before["omniskel_requests_rejected_total"]
                )
                result["levels"].append(level)
            if soak_s > 0:
                rss_start = _scrape(probe)["process_resident_memory_bytes"]
                soak = asyncio.run(_level(url, max(levels), soak_s, body))
                soak["rss_start_bytes"] = rss_start
                soak["rss_end_bytes"] = _scrape(probe)["process_resident_memory_bytes"]
                result["soak"] = soak
            if jobs > 0:
                result["jobs"] = _job_round_trips(probe, jobs, body)
                result["store"] = "redis" if env_store(server_env).startswith("redis") else "sqlite"
    finally:
        if proc is not None:
            proc.terminate()
            try:
                result["server_exit_code"] = proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
        if tmp is not None:
            tmp.cleanup()
    _judge(result)
    return result


def _judge(result: dict[str, Any]) -> None:
    """The issue's goals, computed from this one run."""
    by_clients = {level["clients"]: level for level in result["levels"]}
    goals: dict[str, Any] = {}
    if 1 in by_clients and 16 in by_clients and by_clients[1]["throughput_rps"] > 0:
        ratio = by_clients[16]["throughput_rps"] / by_clients[1]["throughput_rps"]
        goals["throughput_16_over_1"] = {"value": ratio, "goal": ">= 4", "met": ratio >= 4}
    if 1 in by_clients:
        # per request: client latency / the pipeline's own time for that request (Server-Timing), median
        overhead = by_clients[1]["overhead"]
        goals["service_overhead_at_1"] = {"value": overhead, "goal": "<= 0.10", "met": overhead <= 0.10}
        goals["service_overhead_at_1_ms"] = {"value": by_clients[1]["overhead_ms"]}
        goals["export_p50_at_1_ms"] = {"value": 1000 * by_clients[1]["export_p50_s"]}
    if "soak" in result:
        growth = result["soak"]["rss_end_bytes"] / result["soak"]["rss_start_bytes"] - 1
        goals["soak_rss_growth"] = {"value": growth}
    result["goals"] = goals


def format_report(result: dict[str, Any]) -> str:
    lines = [f"model {result.get('model_id')}  clip {result['clip_s']} s  format {result['format']}"]
    if "note" in result:
        lines.append(f"NOTE: {result['note']}")
    lines.append(
        f"{'clients':>7} {'req/s':>8} {'p50 ms':>8} {'p95 ms':>8} {'p99 ms':>8} {'batch':>6} {'ok':>6} {'rejects':>7}"
    )
    for lv in result["levels"]:
        lines.append(
            f"{lv['clients']:>7} {lv['throughput_rps']:>8.2f} {lv['p50_s'] * 1000:>8.1f} {lv['p95_s'] * 1000:>8.1f} "
            f"{lv['p99_s'] * 1000:>8.1f} {lv['pipeline_p50_s'] * 1000:>8.1f} {lv['mean_batch_size']:>6.2f} {lv['ok']:>6} "
            f"{lv['rejected']:>7.0f}"
        )
    if "soak" in result:
        s = result["soak"]
        lines.append(
            f"soak {s['wall_s']:.0f} s at {s['clients']} clients: {s['throughput_rps']:.2f} req/s, RSS "
            f"{s['rss_start_bytes'] / 2**20:.1f} MiB -> {s['rss_end_bytes'] / 2**20:.1f} MiB"
        )
    if "jobs" in result:
        j = result["jobs"]
        lines.append(
            f"jobs ({result['store']} store) x{j['count']}: round trip p50 {j['round_trip_p50_s'] * 1000:.1f} ms, "
            f"overhead over the generation p50 {j['job_overhead_p50_ms']:.1f} ms (p95 {j['job_overhead_p95_ms']:.1f}) "
            f"polling every {JOB_POLL_S * 1000:g} ms, {j['waiting_job_overhead_p50_ms']:.1f} ms "
            f"(p95 {j['waiting_job_overhead_p95_ms']:.1f}) with /result?wait_s; "
            f"POST /v1/generate's own overhead p50 {j['generate_overhead_p50_ms']:.1f} ms"
        )
    for name, goal in result.get("goals", {}).items():
        verdict = "" if "met" not in goal else ("  met" if goal["met"] else "  NOT met")
        lines.append(f"{name}: {goal['value']:.3f}{'  (goal ' + goal['goal'] + ')' if 'goal' in goal else ''}{verdict}")
    return "\n".join(lines)
