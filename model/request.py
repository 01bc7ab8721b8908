"""The generation request, defined once: its fields, limits, defaults, format names, frame rates and stages.

Every entry point derives from this module: the pipeline's validation (`validate_request` below), the REST body
and the gRPC adapter (service/request_to_file.py, service/grpc_server.py), the flags of `omniskel generate`
(model/generate_command.py); the proto's comments and the README's limits are checked against it by
tests/service/test_request_contract.py, which also walks every limit at its edge on every entry point.

A new field of the request is a `RequestField` in REQUEST_FIELDS (plus a `GenerationRequest` field when the
pipeline reads it, and its use in model/pipeline.py) and a field of GenerateRequest in
proto/omniskel/v1/motion.proto; the REST body, the gRPC mapping, the CLI flag and the validation follow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from .config import dataclass_from_dict
from .errors import InvalidInputError
from .export import OUTPUT_FPS, formats
from .export.rig import NATIVE_FPS
from .skeleton import NUM_JOINTS, Skeleton

# The batched pipeline's stages in the order they run (the keys of GenerationResult.timings besides "total").
PIPELINE_STAGES = ("text", "length", "mask", "residual", "decode", "restore")

FORMATS: tuple[str, ...] = tuple(formats())  # the export registry's names
DEFAULT_FORMAT = "glb"
DEFAULT_FPS = NATIVE_FPS  # the model's own frame rate: no resampling


@dataclass(frozen=True)
class Bounds:
    """A numeric range, closed unless an end is marked open; `integer` also asks for an int."""

    low: float
    high: float
    integer: bool = False
    low_open: bool = False
    high_open: bool = False

    def __contains__(self, value: object) -> bool:
        if isinstance(value, bool) or not isinstance(value, int if self.integer else (int, float)):
            return False
        if not math.isfinite(value):
            return False
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below

    def __str__(self) -> str:
        return (
            f"{'(' if self.low_open else '['}{_number(self.low)}, {_number(self.high)}{')' if self.high_open else ']'}"
        )


def _number(value: float) -> str:
    """2147483647 and 9.8, not 2.14748e+09 and 9.800000."""
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


# 2³¹ − 1: the largest seed that every entry point carries exactly — a signed 32-bit integer in every client
# language (the proto field is uint32), a JSON number in JavaScript, numpy's and torch's seeds — and the range
# the pipeline already draws unseeded requests' seeds from.
SEED_RANGE = Bounds(0, 2**31 - 1, integer=True)
# 9.8 s = 196 frames at 20 fps: the longest clip the transformers were trained on (49 tokens).
DURATION_RANGE_S = Bounds(0.5, 9.8)
TEXT_LENGTH = Bounds(1, 1000, integer=True)


@dataclass(frozen=True)
class RequestField:
    """One scalar field of a request: its type and what it may hold (`bounds`, or `choices`; for text the
    bounds count characters). `nullable`: None means "omitted" (the help says what that picks);
    `default` is what the field holds when omitted otherwise. `flag`: its `omniskel generate` flag."""

    name: str
    type: type
    help: str
    bounds: Bounds | None = None
    choices: tuple[Any, ...] = ()
    nullable: bool = False
    default: Any = None
    flag: str | None = None

    def limits(self) -> str:
        """What the field may hold, as the docs and the CLI help say it: "[0.5, 9.8]", "one of 20, 24, …"."""
        if self.choices:
            return "one of " + ", ".join(map(str, self.choices))
        assert self.bounds is not None, self.name
        if self.type is str:
            return f"{_number(self.bounds.low)}–{_number(self.bounds.high)} characters"
        return str(self.bounds)

    def problem(self, value: Any) -> str | None:
        """Why `value` cannot be this field's value, or None when it can."""
        if value is None and self.nullable:
            return None
        if self.choices:
            ok = not isinstance(value, bool) and value in self.choices
            return None if ok else f"must be {self.limits()}"
        assert self.bounds is not None, self.name
        if self.type is str:
            ok = isinstance(value, str) and bool(value.strip()) and len(value) in self.bounds
            return None if ok else f"must be text of {self.limits()}, not only whitespace"
        if value not in self.bounds:
            return f"must be {'an integer' if self.type is int else 'a number'} in {self.limits()}"
        return None


TEXT_FIELD = RequestField("text", str, "what the character does (English)", bounds=TEXT_LENGTH, flag="--text")
DURATION_FIELD = RequestField("duration_s", float, "clip length in seconds; omitted: estimated from the text",
                              bounds=DURATION_RANGE_S, nullable=True, flag="--duration")  # fmt: skip
SEED_FIELD = RequestField("seed", int, "same seed + request = same motion; omitted: drawn and reported",
                          bounds=SEED_RANGE, nullable=True, flag="--seed")  # fmt: skip
FPS_FIELD = RequestField("fps", int, "frame rate of the file (the model runs at 20)", choices=OUTPUT_FPS,
                         default=DEFAULT_FPS, flag="--fps")  # fmt: skip
FORMAT_FIELD = RequestField("format", str, f"file format; omitted: from the Accept header, else {DEFAULT_FORMAT}",
                            choices=FORMATS, nullable=True)  # fmt: skip
# What the service request holds besides the skeleton, in the order of the REST body and the proto.
REQUEST_FIELDS = (TEXT_FIELD, DURATION_FIELD, FPS_FIELD, SEED_FIELD, FORMAT_FIELD)


@dataclass
class SamplingOptions:
    """Decoding knobs (defaults: the paper's / MoMask's evaluation settings). A bundle may name its own
    (bundle.json "sampling", chosen on its training captions); a request without options gets the bundle's.
    Their limits and help texts are SAMPLING_FIELDS."""

    steps: int = 10
    guidance_mask: float = 4.0
    guidance_res: float = 5.0
    temperature: float = 1.0
    filtered_out_fraction: float = 0.9


SAMPLING_FIELDS = {
    spec.name: spec
    for spec in (
        RequestField("steps", int, "iterative masked-decoding steps of the masked transformer",
                     bounds=Bounds(1, 50, integer=True), flag="--steps"),
        RequestField("guidance_mask", float, "classifier-free guidance scale s in u + s·(c − u) of the masked "
                     "transformer (1 = no guidance)", bounds=Bounds(0, 50), flag="--guidance-mask"),
        RequestField("guidance_res", float, "classifier-free guidance scale of the residual transformer",
                     bounds=Bounds(0, 50), flag="--guidance-res"),
        RequestField("temperature", float, "softmax temperature of token sampling",
                     bounds=Bounds(0, 10, low_open=True), flag="--temperature"),
        RequestField("filtered_out_fraction", float, "fraction of the codebook filtered out before sampling "
                     "(MoMask's topkr): 0.9 keeps the ceil(0.1 × 512) = 52 most likely codes, 0 keeps all",
                     bounds=Bounds(0, 1, high_open=True), flag="--filtered-out-fraction"),
    )
}  # fmt: skip
# Bundles written before the rename name filtered_out_fraction "top_k"; reading one maps the key (its model id,
# stored in its bundle.json, stays what it was).
LEGACY_SAMPLING_KEYS = {"top_k": "filtered_out_fraction"}


@dataclass
class GenerationRequest:
    """One motion to generate. duration_s None: the length estimator picks it; seed None: a random seed is
    drawn and reported back in the result."""

    text: str
    skeleton: Skeleton
    duration_s: float | None = None
    seed: int | None = None
    sampling: SamplingOptions | None = None  # None: the bundle's defaults (Pipeline.sampling)


class RequestError(InvalidInputError):
    """A request that cannot be generated; `details` names every problem."""

    summary = "invalid request"


def validate_request(request: Any, max_frames: int, fps: int = DEFAULT_FPS) -> list[dict[str, Any]]:
    """Every problem of one request as {"loc", "msg"} (empty when it can be generated). A bundle trained on
    fewer than DURATION_RANGE_S.high seconds (`max_frames` at `fps`) narrows the duration to what it can make."""
    if not isinstance(request, GenerationRequest):
        return [{"loc": ["request"], "msg": f"must be a GenerationRequest, got {type(request).__name__}"}]
    duration = DURATION_FIELD
    if max_frames / fps < DURATION_RANGE_S.high:
        duration = replace(DURATION_FIELD, bounds=Bounds(DURATION_RANGE_S.low, max_frames / fps))
    carried = {f.name for f in fields(GenerationRequest)}
    checked = [duration if spec is DURATION_FIELD else spec for spec in REQUEST_FIELDS if spec.name in carried]
    errors = [
        {"loc": [spec.name], "msg": problem}
        for spec in checked
        if (problem := spec.problem(getattr(request, spec.name))) is not None
    ]
    skel = request.skeleton
    if not isinstance(skel, Skeleton):
        errors.append({"loc": ["skeleton"], "msg": "must be a resolved Skeleton (see skeleton.resolve_skeleton)"})
    elif np.shape(skel.offsets) != (NUM_JOINTS, 3) or not np.isfinite(skel.offsets).all():
        errors.append({"loc": ["skeleton"], "msg": f"offsets must be a finite ({NUM_JOINTS}, 3) array"})
    if request.sampling is not None and not isinstance(request.sampling, SamplingOptions):
        errors.append({"loc": ["sampling"], "msg": "must be SamplingOptions or None"})
    elif request.sampling is not None:
        errors += sampling_errors(request.sampling)
    return errors


def sampling_errors(opts: SamplingOptions) -> list[dict[str, Any]]:
    """Every out-of-range field of `opts` as {"loc", "msg"} (a request's or a bundle's defaults)."""
    return [
        {"loc": ["sampling", f.name], "msg": problem}
        for f in fields(SamplingOptions)
        if (problem := SAMPLING_FIELDS[f.name].problem(getattr(opts, f.name))) is not None
    ]


def sampling_from_dict(given: dict[str, Any]) -> SamplingOptions:
    """SamplingOptions from any subset of its fields (the rest: the paper's; old key names are mapped);
    ValueError naming what is wrong."""
    renamed = {LEGACY_SAMPLING_KEYS.get(key, key): value for key, value in given.items()}
    opts = dataclass_from_dict(SamplingOptions, renamed, "sampling")
    errors = sampling_errors(opts)
    if errors:
        raise ValueError("; ".join(f"{'.'.join(e['loc'])} {e['msg']}" for e in errors))
    return opts
