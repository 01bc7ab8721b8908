"""The HumanML3D layout: `new_joints/<id>.npy` (T, 22, 3) at 20 fps, `texts/<id>.txt`, `train|val|test.txt`.

A texts line is `caption#tokens#start#end`, start and end in seconds: 0 and 0 (or NaN) mean the whole clip;
otherwise the caption describes frames [int(start·20), int(end·20)) only, which HumanML3D treats as a clip
of its own (named `<id>#<start frame>-<end frame>`, in the split of its id). Ids in no split file get None.
HumanML3D's mirrored copies (`M<id>` beside `<id>`) are not read: the build mirrors every clip itself.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..sanity import clip_problem
from .clip import FPS, Clip, SourceError

SPLIT_FILES = ("train", "val", "test")


def _captions(path: Path) -> dict[tuple[int, int] | None, list[str]]:
    """Captions by segment (None: the whole clip) from one texts file."""
    out: dict[tuple[int, int] | None, list[str]] = {}
    if not path.exists():
        return out
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        if not line.strip():
            continue
        parts = line.split("#")
        try:
            caption, start, end = parts[0].strip(), float(parts[2]), float(parts[3])
        except (IndexError, ValueError):
            raise SourceError(path, f"line {number} is not caption#tokens#start#end: {line[:60]!r}") from None
        start, end = (0.0 if math.isnan(x) else x for x in (start, end))
        segment = None if start == 0.0 and end == 0.0 else (int(start * FPS), int(end * FPS))
        out.setdefault(segment, []).append(caption)
    return out


def read_humanml3d(root: Path) -> Iterator[Clip]:
    split_of = {}
    for split in SPLIT_FILES:
        if (root / f"{split}.txt").exists():
            split_of.update({line.strip(): split for line in (root / f"{split}.txt").read_text().split() if line})
    for path in sorted((root / "new_joints").glob("*.npy")):
        if path.stem.startswith("M") and path.with_name(path.name[1:]).exists():
            continue
        positions = np.load(path, allow_pickle=False)
        if positions.ndim != 3 or positions.shape[1:] != (22, 3):
            raise SourceError(path, f"joints of shape {positions.shape}; HumanML3D's are (T, 22, 3)")
        clip_id = path.stem
        for segment, captions in (_captions(root / "texts" / f"{clip_id}.txt") or {None: []}).items():
            start, end = segment or (0, len(positions))
            yield Clip(
                name=clip_id if segment is None else f"{clip_id}#{start}-{end}",
                positions=positions[start:end].astype(np.float64),
                label="",
                captions=tuple(captions),
                split=split_of.get(clip_id),
                problem=clip_problem(positions[start:end], FPS),
            )
