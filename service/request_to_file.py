"""The request both adapters accept and the file both return: body validation, skeleton resolution, the engine
call and the export, in one place so REST and gRPC give byte-identical files for the same request. The body's
fields and limits are model/request.py's REQUEST_FIELDS."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from dataclasses import fields, replace
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, ConfigDict, Field, ValidationError, create_model

from omniskel.model.errors import InvalidInputError
from omniskel.model.export import registry
from omniskel.model.motion_file import MotionFile, motion_file
from omniskel.model.request import DEFAULT_FORMAT, REQUEST_FIELDS, GenerationRequest, RequestField
from omniskel.model.rig import RigReport
from omniskel.model.rig.write import check_output
from omniskel.model.skeleton import SkeletonSpec, resolve_skeleton, spec_errors

from . import errors
from .engine import Engine
from .errors import ServiceError, invalid_request


def _not_blank(value: str) -> str:
    if not value.strip():
        raise ValueError("must contain non-whitespace characters")
    return value


def _body_field(spec: RequestField) -> tuple[Any, Any]:
    """(annotation, pydantic Field) of one request field, its limits as JSON Schema keywords."""
    limits: dict[str, Any] = {}
    if spec.choices:
        annotation: Any = Literal[spec.choices]
    elif spec.type is str:
        annotation = Annotated[str, AfterValidator(_not_blank)]
        limits = {"min_length": spec.bounds.low, "max_length": spec.bounds.high}
    else:
        annotation, bounds = spec.type, spec.bounds
        limits = {"gt" if bounds.low_open else "ge": bounds.low, "lt" if bounds.high_open else "le": bounds.high}
    if spec.nullable:
        annotation = annotation | None
    default = ... if not spec.nullable and spec.default is None else spec.default
    return annotation, Field(default, description=spec.help, **limits)


GenerateBody = create_model(
    "GenerateBody",
    __doc__="What to generate. The same fields as the gRPC GenerateRequest.",
    # strict: JSON types as the schema says (no "4" for 4, no false for 0), also inside the skeleton
    __config__=ConfigDict(
        extra="forbid",
        strict=True,
        json_schema_extra={
            "examples": [
                {
                    "text": "a tired person walks forward",  # an action and a style the bundled model was trained on
                    "skeleton": {"preset": "default", "scale": 1.1},
                    "duration_s": 4.0,
                    "fps": 30,
                    "seed": 7,
                    "format": "glb",
                }
            ]
        },
    ),
    text=_body_field(REQUEST_FIELDS[0]),
    skeleton=(
        SkeletonSpec | None,
        Field(None, description="Target skeleton (GET /v1/skeletons/schema); omitted = the 'default' preset."),
    ),
    **{spec.name: _body_field(spec) for spec in REQUEST_FIELDS[1:]},
)


def parse_body(data: Any) -> Any:
    """Validate a decoded body (the gRPC path; FastAPI validates REST bodies with the same model)."""
    try:
        return GenerateBody.model_validate(data)
    except ValidationError as exc:
        raise invalid_request(spec_errors(exc)) from None


def _media_ranges(accept: str) -> list[tuple[str, float]]:
    ranges = []
    for part in accept.split(","):
        media, *params = (p.strip() for p in part.split(";"))
        q = 1.0
        for param in params:
            key, _, value = param.partition("=")
            if key.strip() == "q":
                try:
                    q = float(value)
                except ValueError:
                    q = 0.0
        if media:
            ranges.append((media.lower(), q))
    return ranges


def _accepts(media_type: str, ranges: list[tuple[str, float]]) -> bool:
    kind = media_type.split("/")[0]
    return any(q > 0 and r in (media_type, f"{kind}/*", "*/*") for r, q in ranges)


def negotiate_format(requested: str | None, accept: str | None) -> str:
    """The body's format, else the best explicit Accept match, else glb (for */* or model/*). 406 when the
    Accept header rules out what was asked or matches nothing we write."""
    formats = registry.formats()
    ranges = _media_ranges(accept) if accept and accept.strip() else [("*/*", 1.0)]
    if requested is not None:
        if not _accepts(formats[requested].media_type, ranges):
            raise ServiceError(
                errors.NOT_ACCEPTABLE,
                f"format {requested!r} is {formats[requested].media_type}, which the Accept header rules out",
                [{"loc": ["header", "accept"], "msg": f"does not accept {formats[requested].media_type}"}],
            )
        return requested
    explicit = sorted((r for r in ranges if not r[0].endswith("/*") and r[1] > 0), key=lambda r: -r[1])
    for media, _ in explicit:
        match = next((f.name for f in formats.values() if f.media_type == media), None)
        if match is not None:
            return match
    if _accepts(formats[DEFAULT_FORMAT].media_type, ranges):
        return DEFAULT_FORMAT
    supported = ", ".join(sorted({f.media_type for f in formats.values()}))
    raise ServiceError(
        errors.NOT_ACCEPTABLE,
        f"no supported format matches the Accept header; supported media types: {supported}",
        [{"loc": ["header", "accept"], "msg": f"supported: {supported}"}],
    )


async def generate_file(
    engine: Engine,
    body: Any,
    fmt: str,
    deadline_s: float | None = None,
    on_stage: Callable[[str], None] | None = None,
    rig: tuple[RigReport, bytes] | None = None,
) -> MotionFile:
    """Resolve the skeleton, queue the generation, export the file (its timings: queue, the pipeline's stages,
    "pipeline" for their total, export, total). `rig`: the registered rig the body names (rigs.py's for_body),
    generated on its measured skeleton and written on its joints. Raises ServiceError only."""
    started = time.monotonic()
    try:
        if rig is not None:
            check_output(rig[0].rig, fmt)  # before generating: a format this rig cannot be written in
            skeleton = rig[0].skeleton
        else:
            skeleton = resolve_skeleton(body.skeleton)
    except InvalidInputError as exc:
        raise invalid_request(exc.details) from None
    carried = [
        f.name for f in fields(GenerationRequest) if f.name in GenerateBody.model_fields and f.name != "skeleton"
    ]
    request = GenerationRequest(skeleton=skeleton, **{name: getattr(body, name) for name in carried})
    result = await engine.generate(request, deadline_s=deadline_s, on_stage=on_stage)
    if on_stage is not None:
        on_stage("export")
    export_started = time.monotonic()
    try:
        with engine.exporting():
            motion = await asyncio.to_thread(motion_file, result, skeleton, fmt, body.fps, rig)
    except InvalidInputError as exc:
        raise invalid_request(exc.details) from None
    done = time.monotonic()
    engine.metrics.stage_duration.labels("export").observe(done - export_started)
    timings = {k if k != "total" else "pipeline": v for k, v in motion.timings.items()}
    timings.update(export=done - export_started, total=done - started)
    return replace(motion, timings=timings)
