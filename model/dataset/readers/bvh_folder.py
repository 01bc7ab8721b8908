"""A folder of BVH files of any rig, with its captions in `captions.jsonl` or `captions.csv`.

    captions.jsonl  {"file": "walk_01.bvh", "captions": ["a person walks"], "start_s": 0.0, "end_s": 3.5}
    captions.csv    file,captions,start_s,end_s   (captions separated by "|"; start_s/end_s may be empty)

Units and up axis are inferred as for a user's rig (model/rig/bvh.py), but from the first frame's pose: mocap
BVH often has joints with position channels, whose OFFSETs need not be a pose (Bandai's are 46 cm tall). The
joints are mapped by name (map_rig) on that pose. A captioned span is a clip of its own; a file without captions is one clip labelled by its
folder (when below the source folder) or its name without a trailing take number (walk_01 → walk).
"""

from __future__ import annotations

import csv
import json
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ...bvh import BvhError, parse_bvh
from ...rig import canonical_positions
from ...rig.bvh import infer_units, infer_up_axis
from ...rig.rig import UNITS_M
from ..sanity import clip_problem, rig_bones
from ..standardize import resample
from .clip import FPS, Z_UP_TO_Y_UP, Clip, SourceError, mapping_of

Span = tuple[tuple[str, ...], float | None, float | None]  # captions, start_s, end_s


def _optional(value) -> float | None:
    return None if value in (None, "") else float(value)


def read_captions(root: Path) -> dict[str, list[Span]]:
    """file (relative to `root`) → its captioned spans, from captions.jsonl or captions.csv (none: {})."""
    out: dict[str, list[Span]] = {}
    jsonl, table = root / "captions.jsonl", root / "captions.csv"
    if jsonl.exists():
        for number, line in enumerate(jsonl.read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                span = (tuple(row["captions"]), _optional(row.get("start_s")), _optional(row.get("end_s")))
                out.setdefault(row["file"], []).append(span)
            except (ValueError, KeyError, TypeError) as e:
                raise SourceError(jsonl, f"line {number}: {type(e).__name__}: {e}") from None
    elif table.exists():
        with table.open(newline="", encoding="utf-8") as f:
            for number, row in enumerate(csv.DictReader(f), 2):
                try:
                    captions = tuple(c.strip() for c in row["captions"].split("|") if c.strip())
                    span = (captions, _optional(row.get("start_s")), _optional(row.get("end_s")))
                    out.setdefault(row["file"], []).append(span)
                except (ValueError, KeyError, AttributeError) as e:
                    raise SourceError(table, f"line {number}: {type(e).__name__}: {e}") from None
    return out


def label_of(relative: Path) -> str:
    if len(relative.parts) > 1:
        return relative.parent.name
    return re.sub(r"[_\-\s]*\d+$", "", relative.stem) or relative.stem


def read_bvh_folder(root: Path) -> Iterator[Clip]:
    captions = read_captions(root)
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() == ".bvh")
    listed = {p.relative_to(root).as_posix() for p in files}
    unknown = sorted(set(captions) - listed)
    if unknown:
        raise SourceError(root / ("captions.jsonl" if (root / "captions.jsonl").exists() else "captions.csv"),
                          f"names files that are not in the folder: {', '.join(unknown[:3])}")  # fmt: skip
    for path in files:
        relative = path.relative_to(root).as_posix()
        try:
            motion = parse_bvh(path.read_bytes().decode("utf-8", errors="replace"))
        except (BvhError, ValueError) as e:
            raise SourceError(path, f"not a readable BVH file: {e}") from None
        world = motion.world_positions()  # (T, J, 3) file units and axes
        up = infer_up_axis(world[0])
        units = infer_units(float(np.ptp(world[0, :, 2 if up == "Z" else 1])))
        if units is None:
            raise SourceError(path, "its first frame is no person's height in m, cm, mm or in")
        world = world * UNITS_M[units] @ (Z_UP_TO_Y_UP.T if up == "Z" else np.eye(3))
        parents = [j.parent for j in motion.joints]
        joints = mapping_of(motion.names, parents, world[0])
        native = canonical_positions(joints, motion.names, world)
        bones = rig_bones(joints, motion.names, parents)
        positions, problem = resample(native, motion.fps, FPS), clip_problem(native, motion.fps, (world, bones))
        for texts, start_s, end_s in captions.get(relative, [((), None, None)]):
            start = round((start_s or 0.0) * FPS)
            end = len(positions) if end_s is None else round(end_s * FPS)
            spanned = start_s is not None or end_s is not None
            yield Clip(
                name=f"{relative}#{start}-{end}" if spanned else relative,
                positions=positions[start:end],
                label="" if texts else label_of(Path(relative)),
                captions=texts,
                problem=problem,
            )
