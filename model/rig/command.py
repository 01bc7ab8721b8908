"""`omniskel rig inspect FILE`: how a rig file is understood (the report POST /v1/rigs will answer with)."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from ..errors import InvalidInputError
from .read import read_rig_file
from .report import understand_rig

TIMED_RUNS = 9


def parse_joint_map(text: str | None) -> dict[str, str] | None:
    """--joint-map: a JSON object {canonical_joint: your_joint}, inline or in a file."""
    if text is None:
        return None
    source = Path(text).read_text() if not text.lstrip().startswith("{") and Path(text).is_file() else text
    try:
        value: Any = json.loads(source)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"--joint-map is not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError("--joint-map must be a JSON object {canonical_joint: your_joint}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", help="rig file: .bvh, .gltf, .glb, .vrm, .usda, .usdc, .usd or .usdz")
    parser.add_argument("--joint-map", type=parse_joint_map, default=None,
                        help='JSON object (inline or a file) overriding the automatic mapping, e.g. '
                             '\'{"spine3": "Chest"}\'; omitted: names and tree shape decide')  # fmt: skip
    parser.add_argument("--time", action="store_true",
                        help=f"also print the reading and mapping time (median of {TIMED_RUNS} runs, ms)")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    """Prints the report as JSON; an unreadable or unmappable rig → its error code and message, exit 2."""
    try:
        rig, data = read_rig_file(args.file)
        report = understand_rig(rig, data, args.joint_map)
        result = report.to_json()
        if args.time:
            read_ms, total_ms = [], []
            for _ in range(TIMED_RUNS):
                start = time.perf_counter()
                rig, data = read_rig_file(args.file)
                read_ms.append((time.perf_counter() - start) * 1000)
                understand_rig(rig, data, args.joint_map)
                total_ms.append((time.perf_counter() - start) * 1000)
            result["timing_ms"] = {
                "read": round(statistics.median(read_ms), 2),
                "read_and_map": round(statistics.median(total_ms), 2),
                "runs": TIMED_RUNS,
            }
    except InvalidInputError as exc:
        print(f"error: {getattr(exc, 'code', 'invalid_input')}: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(result, indent=2))
    return 0
