"""Registered rigs: a user's rig file in (POST /v1/rigs, gRPC RegisterRig), its report out, and the rig a
generation request names (`"skeleton": {"rig_id": …}`) found again for its owner. Shared by REST and gRPC, like
request_to_file.py; the rigs live in the job store (store/rigs.py) and survive a restart.

A rig's id is model/rig's content address of the file; with a `joint_map` the map is part of the address, so the
same file mapped two ways is two rigs. The understood rig (`RigReport`, what the writers need) is rebuilt from the
stored file on first use after a restart and kept for the last REPORT_CACHE rigs used.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections import OrderedDict
from dataclasses import replace
from typing import Any

from omniskel.model.errors import InvalidInputError, describe
from omniskel.model.rig import RIG_FORMATS, RigFileError, RigReport, UnmappableRigError, inspect_rig, rig_id

from . import errors
from .errors import ServiceError, invalid_request
from .settings import Settings
from .store.rigs import RigRecord, RigStore, open_rig_store

REPORT_CACHE = 16
# Content type → rig format; application/octet-stream (or any other type) needs ?format=.
MEDIA_FORMATS = {"model/gltf-binary": "glb", "model/gltf+json": "gltf", "model/vnd.usdz+zip": "usdz",
                 "application/x-bvh": "bvh"}  # fmt: skip


def rig_format(media_type: str | None, format_param: str | None, loc: tuple[str, ...] = ("query", "format")) -> str:
    """The rig format: `?format=` (gRPC: the `format` field, at `loc`) when given, else the content type's. 422
    for an unknown format, 415 when neither says."""
    if format_param is not None:
        if format_param not in RIG_FORMATS:
            msg = f"must be one of {', '.join(RIG_FORMATS)}"
            raise invalid_request([{"loc": list(loc), "msg": msg}])
        return format_param
    media = (media_type or "").split(";")[0].strip().lower()
    if media not in MEDIA_FORMATS:
        supported = ", ".join(MEDIA_FORMATS)
        raise ServiceError(
            errors.UNSUPPORTED_MEDIA_TYPE,
            f"a rig file is sent as {supported}, or with ?format={'|'.join(RIG_FORMATS)} (not {media or 'missing'})",
            [{"loc": ["header", "content-type"], "msg": f"expected {supported}, or a ?format= parameter"}],
        )
    return MEDIA_FORMATS[media]


def parse_joint_map(text: str | None) -> dict[str, str] | None:
    """`?joint_map=`: a JSON object {canonical_joint: your_joint} (URL-decoded by the framework)."""
    if text is None:
        return None
    try:
        value: Any = json.loads(text)
    except json.JSONDecodeError as exc:
        raise invalid_request([{"loc": ["query", "joint_map"], "msg": f"is not JSON: {exc}"}]) from None
    if not isinstance(value, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
        msg = "must be a JSON object {canonical_joint: your_joint} of strings"
        raise invalid_request([{"loc": ["query", "joint_map"], "msg": msg}])
    return value


def _rig_error(exc: InvalidInputError) -> ServiceError:
    """422 invalid_rig_file / unmappable_rig with the reader's details (the message: the first one)."""
    kind = errors.UNMAPPABLE_RIG if isinstance(exc, UnmappableRigError) else errors.INVALID_RIG_FILE
    more = f" (and {len(exc.details) - 1} more)" if len(exc.details) > 1 else ""
    return ServiceError(kind, f"{exc.summary}: {describe(exc.details[0])}{more}", exc.details)


def _understood(data: bytes, fmt: str, joint_map: dict[str, str] | None) -> RigReport:
    """The rig's report under its service id (the file's address, and the joint map's when one is given)."""
    try:
        report = inspect_rig(data, fmt, joint_map)
    except (RigFileError, UnmappableRigError) as exc:
        raise _rig_error(exc) from None
    if joint_map is None:
        return report
    return replace(report, rig_id=rig_id(data + b"\0" + json.dumps(joint_map, sort_keys=True).encode()))


class RigService:
    def __init__(self, settings: Settings, store: RigStore | None = None):
        self.store = store if store is not None else open_rig_store(settings)
        self._reports: OrderedDict[str, RigReport] = OrderedDict()  # rig id → report, most recently used last

    def _remember(self, report: RigReport) -> RigReport:
        self._reports[report.rig_id] = report
        self._reports.move_to_end(report.rig_id)
        while len(self._reports) > REPORT_CACHE:
            self._reports.popitem(last=False)
        return report

    async def register(self, owner: str, data: bytes, fmt: str, joint_map: dict[str, str] | None) -> dict[str, Any]:
        """Read, map and store a rig file; its report (the API's answer). 422 for a file that cannot be used."""
        report = self._remember(await asyncio.to_thread(_understood, data, fmt, joint_map))
        record = RigRecord(report.rig_id, owner, fmt, joint_map, report.to_json(), data, time.time())
        await asyncio.to_thread(self.store.put, record)
        return record.report

    async def get(self, owner: str, rig: str) -> RigRecord:
        """`owner`'s rig, or 404 unknown_rig (also for another key's rig)."""
        record = await asyncio.to_thread(self.store.get, owner, rig)
        if record is None:
            raise ServiceError(errors.UNKNOWN_RIG, f"no rig {rig!r} is registered with this key (POST /v1/rigs)",
                               [{"loc": ["rig_id"], "msg": "unknown rig"}])  # fmt: skip
        return record

    async def delete(self, owner: str, rig: str) -> None:
        if not await asyncio.to_thread(self.store.delete, owner, rig):
            await self.get(owner, rig)  # raises unknown_rig

    async def for_body(self, owner: str, body: Any) -> tuple[RigReport, bytes] | None:
        """The rig a generation body names (its report and file, for motion_file's `rig=`), None without one."""
        spec = body.skeleton
        if spec is None or spec.rig_id is None:
            return None
        others = sorted(spec.model_fields_set - {"rig_id"})
        if others:
            msg = "a rig's skeleton is measured on the rig: give rig_id alone"
            raise invalid_request([{"loc": ["skeleton", name], "msg": msg} for name in others])
        try:
            record = await self.get(owner, spec.rig_id)
        except ServiceError as exc:  # the field that named it
            raise ServiceError(exc.kind, exc.message, [{"loc": ["skeleton", "rig_id"], "msg": "unknown rig"}]) from None
        report = self._reports.get(record.id)
        if report is None:
            report = await asyncio.to_thread(_understood, record.data, record.format, record.joint_map)
        return self._remember(report), record.data

    def close(self) -> None:
        self.store.close()
