"""One motion to one file: what `omniskel generate` runs (the CLI only parses arguments and prints)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from .bundle import DEFAULT_BUNDLE, BundleError
from .export import MotionClip, formats, write
from .pipeline import GenerationRequest, GenerationResult, Pipeline, SamplingOptions
from .skeleton import SkeletonError, resolve_skeleton
from .text_encoder import TextEncoderError

EXTRA_EXTENSIONS = {".npy": "npy"}  # positions only, (T, 22, 3) float32


def output_format(out: str | Path) -> str:
    """Format name from the file extension (.bvh .glb .gltf .usdc .usda .json .npy)."""
    ext = Path(out).suffix.lower()
    by_ext = {f.extension: name for name, f in formats().items()} | EXTRA_EXTENSIONS
    if ext not in by_ext:
        raise ValueError(f"--out: unknown extension {ext!r}; use one of {', '.join(sorted(by_ext))}")
    return by_ext[ext]


def load_skeleton_arg(skeleton: str | Path | None, preset: str | None, scale: float | None):
    """A Skeleton from a JSON file (the skeleton contract), or from --preset/--scale (default preset)."""
    if skeleton is not None:
        try:
            spec: Any = json.loads(Path(skeleton).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SkeletonError([{"loc": ["skeleton"], "msg": f"cannot read {skeleton}: {exc}"}]) from exc
        return resolve_skeleton(spec)
    spec = {"preset": preset or "default"}
    if scale is not None:
        spec["scale"] = scale
    return resolve_skeleton(spec)


def generate_to_file(
    text: str,
    out: str | Path,
    *,
    skeleton: str | Path | None = None,
    preset: str | None = None,
    scale: float | None = None,
    duration_s: float | None = None,
    seed: int | None = None,
    bundle: str | Path = DEFAULT_BUNDLE,
    sampling: SamplingOptions | None = None,
    pipeline: Pipeline | None = None,
) -> dict[str, Any]:
    """Generate and write one motion (sampling None: the bundle's defaults). Returns {"out", "format", "seed",
    "frames", "duration_s", "model_id", "seconds", "timings"}. Raises SkeletonError / RequestError / ValueError
    with the offending field."""
    start = time.perf_counter()
    fmt = output_format(out)
    skel = load_skeleton_arg(skeleton, preset, scale)
    pipe = pipeline or Pipeline.from_bundle(bundle)
    result = pipe.generate([GenerationRequest(text, skel, duration_s, seed, sampling)])[0]
    if not isinstance(result, GenerationResult):
        raise result
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "npy":
        np.save(out, result.positions)
    else:
        out.write_bytes(write(MotionClip(result.positions, skel, seed=result.seed, model=result.model_id), fmt))
    return {
        "out": str(out),
        "format": fmt,
        "seed": result.seed,
        "frames": result.frames,
        "duration_s": result.duration_s,
        "model_id": result.model_id,
        "seconds": time.perf_counter() - start,
        "timings": result.timings,
    }


# ---- command line (wired into omniskel/cli.py as `generate`) ----


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--text", required=True, help="what the character does")
    parser.add_argument("--out", required=True, help="output file; format from the extension: " + ", ".join(
        sorted({f.extension for f in formats().values()} | set(EXTRA_EXTENSIONS))))  # fmt: skip
    parser.add_argument("--skeleton", default=None, help="skeleton JSON file (GET /v1/skeletons/schema)")
    parser.add_argument("--preset", default=None, help="named skeleton instead of a file (default: default)")
    parser.add_argument("--scale", type=float, default=None, help="uniform scale of the preset")
    parser.add_argument("--duration", type=float, default=None, help="seconds, 0.5–9.8 (default: estimated)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default: drawn and printed)")
    parser.add_argument("--bundle", default=str(DEFAULT_BUNDLE), help="model bundle directory")
    sampling = parser.add_argument_group("sampling (default: the bundle's own, from its bundle.json)")
    sampling.add_argument("--steps", type=int, default=None, help="masked-decoding steps")
    sampling.add_argument("--guidance-mask", type=float, default=None, help="CFG scale, masked transformer")
    sampling.add_argument("--guidance-res", type=float, default=None, help="CFG scale, residual transformer")
    sampling.add_argument("--temperature", type=float, default=None)
    sampling.add_argument("--top-k", type=float, default=None, help="share of codes filtered out")


def run(args: argparse.Namespace) -> int:
    """Prints where the file went, the seed and the time taken; bad input → a one-line error, exit 2."""
    given = {f.name: getattr(args, f.name) for f in fields(SamplingOptions) if getattr(args, f.name) is not None}
    try:
        pipe = Pipeline.from_bundle(args.bundle)
        info = generate_to_file(args.text, args.out, skeleton=args.skeleton, preset=args.preset, scale=args.scale,
                                duration_s=args.duration, seed=args.seed, pipeline=pipe,
                                sampling=replace(pipe.sampling, **given))  # fmt: skip
    except (ValueError, BundleError, TextEncoderError) as exc:  # SkeletonError and RequestError are ValueErrors
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {info['out']} ({info['frames']} frames, {info['duration_s']:.2f} s) seed {info['seed']} "
          f"in {info['seconds']:.2f} s [{info['model_id']}]")  # fmt: skip
    return 0
