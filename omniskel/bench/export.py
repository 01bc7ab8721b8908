"""Export benchmark: time to write a 196-frame motion (9.8 s at 20 fps, the longest clip) in every format.

`omniskel bench export` calls `run_export_benchmark()`. Without a motion it times a procedural one (the
writers' cost depends on the frame count, not on the motion); pass generated positions to also see
their fit error. Times are medians over `repeats` runs, in milliseconds; the goal is ≤ 50 ms per format
including the rotation solve.

torch_threads: the solve is a few hundred tiny tensor ops; torch's intra-op pool only adds hand-off cost
there, and on a busy 2-core machine that cost dominates (solve 8–20 ms with 1 thread, 40–200 ms with 2 at
load 4–6). The benchmark therefore runs with 1 intra-op thread by default, which is how an export worker
should run; pass None to measure with the process's current setting.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np
import torch

from omniskel.model.export.registry import formats, write_rig
from omniskel.model.export.rig import NATIVE_FPS, MotionClip, build_rig
from omniskel.model.kinematics import forward_kinematics, yaw_quat
from omniskel.model.skeleton import NUM_JOINTS, Skeleton, presets

BENCH_FRAMES = 196
GOAL_MS = 50.0


def procedural_motion(skeleton: Skeleton, frames: int = BENCH_FRAMES) -> np.ndarray:
    """(frames, 22, 3) positions of a smooth made-up motion: every joint swings about its own axis while
    the body turns and moves forward."""
    t = torch.arange(frames, dtype=torch.float64)[:, None] / NATIVE_FPS  # (T, 1)
    phase = torch.arange(NUM_JOINTS, dtype=torch.float64)[None]  # (1, 22)
    angle = 0.4 * torch.sin(2 * torch.pi * 0.8 * t + phase)  # (T, 22)
    axis = torch.nn.functional.normalize(torch.stack((torch.cos(phase), torch.sin(phase), 0.5 + 0 * phase), -1), dim=-1)
    quats = torch.cat((torch.cos(angle / 2)[..., None], torch.sin(angle / 2)[..., None] * axis), -1)  # (T, 22, 4)
    quats[:, 0] = yaw_quat(0.3 * t[:, 0])
    root = torch.stack((0 * t[:, 0], 0.9 + 0.02 * torch.sin(4 * t[:, 0]), 1.2 * t[:, 0]), -1)
    offsets = torch.as_tensor(skeleton.offsets)
    return forward_kinematics(quats, offsets, root).numpy().astype(np.float32)


def run_export_benchmark(
    positions: np.ndarray | None = None,
    skeleton: Skeleton | None = None,
    fps: int = NATIVE_FPS,
    repeats: int = 5,
    torch_threads: int | None = 1,
) -> dict[str, Any]:
    """Per-format write times (ms) for one motion; returns and prints a summary dict."""
    previous = torch.get_num_threads()
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)
    try:
        return _run(positions, skeleton, fps, repeats)
    finally:
        torch.set_num_threads(previous)


def _run(positions: np.ndarray | None, skeleton: Skeleton | None, fps: int, repeats: int) -> dict[str, Any]:
    skeleton = skeleton or presets()["default"]
    if positions is None:
        positions = procedural_motion(skeleton)
    clip = MotionClip(positions=positions, skeleton=skeleton, seed=0, model="benchmark")
    solve_ms = []
    for _ in range(repeats):
        start = time.perf_counter()
        rig = build_rig(clip, fps)
        solve_ms.append((time.perf_counter() - start) * 1000)
    solve = statistics.median(solve_ms)
    results: dict[str, Any] = {}
    for name in formats():
        times, size = [], 0
        for _ in range(repeats):
            start = time.perf_counter()
            size = len(write_rig(rig, name))
            times.append((time.perf_counter() - start) * 1000)
        write = statistics.median(times)
        results[name] = {"write_ms": round(write, 2), "total_ms": round(write + solve, 2), "bytes": size}
    summary = {
        "frames": rig.frames,
        "fps": rig.fps,
        "torch_threads": torch.get_num_threads(),
        "solve_ms": round(solve, 2),
        "fit_error_mm": {"max": rig.fit_error_mm[0], "mean": rig.fit_error_mm[1]},
        "goal_ms": GOAL_MS,
        "formats": results,
    }
    print(
        f"export benchmark: {rig.frames} frames at {rig.fps} fps, rotation solve {solve:.1f} ms (median of {repeats})"
    )
    for name, r in results.items():
        verdict = "ok" if r["total_ms"] <= GOAL_MS else "SLOW"
        print(
            f"  {name:5s} write {r['write_ms']:6.1f} ms  solve+write {r['total_ms']:6.1f} ms  {r['bytes']:>8d} B  {verdict}"
        )
    return summary
