"""GPU benchmark (`omniskel bench gpu --out FILE.json`, `make bench-gpu`): every figure issue 21 asks of a GPU,
in one JSON file, from the existing benchmarks.

    pipeline   `bench pipeline` (omniskel/bench/pipeline.py) on the bundled `small` model and a random-weight
               `paper` bundle, at batch 1, 4, 16, 32, 64, in fp32 and bf16: seconds per stage (each stage ends
               with torch.cuda.synchronize on CUDA), peak memory per batch size, and the share of requests
               whose tokens are the same alone as in the batch
    profile    aten ops (a lower bound of kernel launches) and host syncs per stage and per decoding step,
               from `bench pipeline --profile`
    serve      `bench serve` (omniskel/bench/serve.py) at 1, 4, 16, 64 clients, the server given a GPU frame budget
    train_vae  samples per second of `train vae` (a short run of configs/vae/small.yaml)

`--quick --device cpu` runs the same JSON shape today, with a tiny random bundle, short levels and the tiny
SR-VAE config: it checks the command, not the figures.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import platform
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from omniskel.bench.pipeline import benchmark_requests, profile_pipeline, run_pipeline_benchmark
from omniskel.model.bundle import make_random_bundle
from omniskel.model.paths import CONFIG_DIR, DEFAULT_BUNDLE
from omniskel.model.pipeline import GenerationResult, Pipeline, pick_device
from omniskel.model.request import PIPELINE_STAGES
from omniskel.model.train.vae import train_vae

PRECISIONS = ("fp32", "bf16")
AGREEMENT_REQUESTS = 8  # requests of each batch that are also generated alone, for token agreement
MAX_CLIP_FRAMES = 196  # 9.8 s at 20 fps


@dataclass(frozen=True)
class Plan:
    """What one run measures; `FULL` on a GPU, `QUICK` to check the command on a CPU."""

    models: dict[str, str]  # name → bundle directory, or "random:<config size>"
    batch_sizes: tuple[int, ...]
    repeats: int
    duration_s: float
    serve_levels: tuple[int, ...]
    serve_seconds: float
    serve_clip_s: float
    serve_bundle: str
    vae_config: Path
    vae_steps: int


FULL = Plan(
    models={"small": str(DEFAULT_BUNDLE), "paper": "random:paper"},
    batch_sizes=(1, 4, 16, 32, 64),
    repeats=3,
    duration_s=9.8,
    serve_levels=(1, 4, 16, 64),
    serve_seconds=20.0,
    serve_clip_s=9.8,
    serve_bundle=str(DEFAULT_BUNDLE),
    vae_config=CONFIG_DIR / "vae" / "small.yaml",
    vae_steps=50,
)
QUICK = Plan(
    models={"tiny": "random:tiny"},
    batch_sizes=(1, 2),
    repeats=1,
    duration_s=1.0,
    serve_levels=(1, 2),
    serve_seconds=2.0,
    serve_clip_s=1.0,
    serve_bundle="random:tiny",
    vae_config=CONFIG_DIR / "vae" / "tiny.yaml",
    vae_steps=2,
)


@contextlib.contextmanager
def _bundle_dir(source: str) -> Iterator[Path]:
    """A bundle directory: `source` itself, or a random-weight bundle of the size after "random:"."""
    if not source.startswith("random:"):
        yield Path(source)
        return
    with tempfile.TemporaryDirectory() as tmp:
        make_random_bundle(tmp, source.removeprefix("random:"))
        yield Path(tmp)


@contextlib.contextmanager
def _synchronised_stages(pipe: Pipeline) -> Iterator[None]:
    """Each pipeline stage waits for its GPU work before its time is taken (kernels run asynchronously, so
    without this a stage's time would land in whichever later stage first reads a value)."""
    if pipe.device.type != "cuda":
        yield
        return
    names = [f"_{stage}_stage" for stage in PIPELINE_STAGES]

    def synced(fn: Callable[..., Any]) -> Callable[..., Any]:
        def run(*args: Any, **kwargs: Any) -> Any:
            out = fn(*args, **kwargs)
            torch.cuda.synchronize(pipe.device)
            return out

        return run

    for name in names:
        setattr(pipe, name, synced(getattr(pipe, name)))
    try:
        yield
    finally:
        for name in names:
            delattr(pipe, name)  # back to the class method


def token_agreement(pipe: Pipeline, batch: int, duration_s: float) -> float:
    """Share of the first AGREEMENT_REQUESTS requests of a batch whose tokens are identical when each runs alone."""
    requests = benchmark_requests(batch, duration_s)
    batched = pipe.generate(requests)
    compared = range(min(batch, AGREEMENT_REQUESTS))
    same = 0
    for i in compared:
        (alone,) = pipe.generate([requests[i]])
        if not isinstance(alone, GenerationResult) or not isinstance(batched[i], GenerationResult):
            raise RuntimeError(f"benchmark request {i} failed: {alone!r} / {batched[i]!r}")
        same += bool(np.array_equal(alone.tokens, batched[i].tokens))
    return same / len(compared)


def _peak_memory_mb(device: torch.device) -> float | None:
    """CUDA memory allocated at the peak since the last reset; None on the CPU, whose process RSS high-water mark
    (in `bench pipeline`'s own figure) never goes down and so cannot be told apart per batch size."""
    return torch.cuda.max_memory_allocated(device) / 2**20 if device.type == "cuda" else None


def bench_pipeline(pipe: Pipeline, plan: Plan) -> dict[str, Any]:
    """Per precision and batch size: `bench pipeline`'s row, the peak memory of that batch size, token agreement
    and the profile counts."""
    native_bf16 = pipe.device.type == "cuda" and torch.cuda.is_bf16_supported(including_emulation=False)
    out: dict[str, Any] = {"model_id": pipe.model_id, "parameters": pipe.bundle.num_parameters(),
                           "native_bf16": native_bf16, "precisions": {}}  # fmt: skip
    served = pipe.autocast  # the pipeline's own choice (bf16 transformers where the GPU has it)
    try:
        for precision in PRECISIONS:
            pipe.autocast = precision == "bf16"  # the transformers' autocast; decoder and MRO stay float32
            rows = {}
            for size in plan.batch_sizes:
                if pipe.device.type == "cuda":
                    torch.cuda.reset_peak_memory_stats(pipe.device)
                with _synchronised_stages(pipe):
                    report = run_pipeline_benchmark(pipe, (size,), plan.duration_s, plan.repeats, log=None)
                rows[size] = {
                    **report["batches"][size],
                    "peak_memory_mb": _peak_memory_mb(pipe.device),
                    "token_agreement_alone_vs_batched": token_agreement(pipe, size, plan.duration_s),
                    "profile": profile_pipeline(pipe, batch_size=size, log=None),
                }
            out["precisions"][precision] = rows
    finally:
        pipe.autocast = served
    return out


def bench_serve(plan: Plan, device: str, max_batch: int) -> dict[str, Any]:
    """`bench serve` with the server on `device`, allowed `max_batch` full-length clips per batch."""
    from omniskel.bench.serve import run_serve_benchmark

    server_env = {
        "OMNISKEL_DEVICE": device,
        "OMNISKEL_MAX_BATCH_SIZE": str(max_batch),
        "OMNISKEL_MAX_FRAMES_PER_BATCH": str(max_batch * MAX_CLIP_FRAMES),
        "OMNISKEL_MAX_QUEUE": str(2 * max(plan.serve_levels)),
    }
    with _bundle_dir(plan.serve_bundle) as bundle:
        result = run_serve_benchmark(bundle, plan.serve_levels, plan.serve_seconds, plan.serve_clip_s,
                                     server_env=server_env)  # fmt: skip
    return {"server_env": server_env, **{k: v for k, v in result.items() if k != "server_pid"}}


def bench_train_vae(plan: Plan, data: Path) -> dict[str, Any]:
    """Samples per second of a short `train vae` run, as its own log reports them (metrics.jsonl)."""
    with tempfile.TemporaryDirectory() as out:
        train_vae(plan.vae_config, data, out, max_steps=plan.vae_steps)
        rows = [json.loads(line) for line in (Path(out) / "metrics.jsonl").read_text().splitlines()]
    last = [r for r in rows if r["split"] == "train"][-1]
    return {
        "config": str(plan.vae_config.relative_to(CONFIG_DIR.parent)),
        "device": "cuda" if torch.cuda.is_available() else "cpu",  # what the training harness picks
        "steps": last["step"],
        "samples_per_s": last["samples_per_s"],
    }


def run_gpu_benchmark(plan: Plan, device: str | None, data: Path, max_batch: int) -> dict[str, Any]:
    chosen = pick_device(device)
    report: dict[str, Any] = {
        "device": str(chosen),
        "gpu": torch.cuda.get_device_name(chosen) if chosen.type == "cuda" else None,
        "torch": torch.__version__,
        "torch_cuda": torch.version.cuda,
        "python": platform.python_version(),
        "plan": {
            "quick": plan is QUICK,
            "batch_sizes": list(plan.batch_sizes),
            "repeats": plan.repeats,
            "duration_s": plan.duration_s,
            "serve_levels": list(plan.serve_levels),
        },
        "pipeline": {},
    }
    for name, source in plan.models.items():
        with _bundle_dir(source) as bundle:
            print(f"bench gpu: pipeline {name} on {chosen}", flush=True)
            report["pipeline"][name] = bench_pipeline(Pipeline.from_bundle(bundle, device=str(chosen)), plan)
    if chosen.type == "cuda":
        torch.cuda.empty_cache()  # hand the cached blocks back: the server of `bench serve` is another process
    print(f"bench gpu: serve at {', '.join(map(str, plan.serve_levels))} clients", flush=True)
    report["serve"] = bench_serve(plan, chosen.type, max_batch)
    print("bench gpu: train vae", flush=True)
    report["train_vae"] = bench_train_vae(plan, data)
    return report


# ---- command line (wired into omniskel/cli.py as `bench gpu`) ----


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="JSON file to write (its folder is created)")
    parser.add_argument("--device", default=None, help="cuda, cpu, …; default: CUDA when available")
    parser.add_argument("--quick", action="store_true",
                        help="tiny random bundle, short levels, tiny SR-VAE: checks the command, not the figures")  # fmt: skip
    parser.add_argument("--data", type=Path, default=Path("data/skelemotion"),
                        help="built dataset for the `train vae` figure (omniskel data build)")  # fmt: skip
    parser.add_argument("--serve-max-batch", type=int, default=64,
                        help="the server's batch size under `bench serve`; its frame budget is that many 9.8 s clips")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    if not (args.data / "train").is_dir():
        raise SystemExit(f"bench gpu: no built dataset at {args.data} (run `omniskel data build`, or pass --data)")
    report = run_gpu_benchmark(QUICK if args.quick else FULL, args.device, args.data, args.serve_max_batch)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"bench gpu: wrote {out}")
    return 0
