"""MRO timing: batch × frames poses through `motion_restoration`, median wall time (goal: 32 × 196 ≤ 2 ms).

Run: `python -m omniskel.bench.mro [--batch 32 --frames 196 --repeats 50 --threads 2]`.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch

from omniskel.model.mro import motion_restoration
from omniskel.model.skeleton import presets


def run_mro_benchmark(
    batch: int = 32, frames: int = 196, repeats: int = 50, threads: int | None = None, seed: int = 0
) -> dict[str, float | int | str]:
    """Time MRO on noisy float32 poses of the default skeleton: wall milliseconds (median, min, max) over
    `repeats` calls after a warm-up, with the CPU time and the machine's load for context."""
    if threads is not None:
        torch.set_num_threads(threads)
    generator = torch.Generator().manual_seed(seed)
    skeleton = presets()["default"]
    rest = torch.tensor(skeleton.rest_positions(), dtype=torch.float32)  # (22, 3)
    positions = rest + 0.02 * torch.randn(batch, frames, 22, 3, generator=generator)  # (B, T, 22, 3)
    lengths = torch.tensor(skeleton.bone_lengths, dtype=torch.float32).expand(batch, 22).contiguous()
    with torch.inference_mode():
        for _ in range(5):  # warm-up: allocator, caches
            motion_restoration(positions, lengths)
        times, cpu = [], []
        for _ in range(repeats):
            start, start_cpu = time.perf_counter(), time.process_time()
            motion_restoration(positions, lengths)
            times.append((time.perf_counter() - start) * 1e3)
            cpu.append((time.process_time() - start_cpu) * 1e3)
    return {
        "batch": batch,
        "frames": frames,
        "repeats": repeats,
        "threads": torch.get_num_threads(),
        "dtype": "float32",
        "median_ms": statistics.median(times),
        "min_ms": min(times),
        "max_ms": max(times),
        "median_cpu_ms": statistics.median(cpu),  # CPU time of all threads: shows when others load the machine
        "load_average_1min": os.getloadavg()[0],
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--batch", type=int, default=32)
    parser.add_argument("--frames", type=int, default=196)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args(argv)
    print(json.dumps(run_mro_benchmark(args.batch, args.frames, args.repeats, args.threads), indent=2))


if __name__ == "__main__":
    main()
