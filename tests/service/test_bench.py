"""The serve benchmark runs end to end against a live server and reports what the issue asks for."""

from omniskel.bench.serve import format_report, run_serve_benchmark


def test_serve_benchmark_against_a_running_server(tiny_server):
    result = run_serve_benchmark(levels=(1, 3), seconds_per_level=1.0, clip_s=1.0, url=tiny_server.http)
    one, three = result["levels"]
    assert one["ok"] > 0 and three["ok"] > 0 and one["statuses"] == {200: one["ok"]}
    assert one["p50_s"] <= one["p95_s"] <= one["p99_s"]
    assert one["pipeline_p50_s"] > 0 and one["overhead_ms"] > 0  # latency includes the pipeline's own time
    assert three["mean_batch_size"] >= 1.0
    report = format_report(result)
    assert "throughput_16_over_1" not in report and "service_overhead_at_1" in report
