"""Mocap rigs with a fixed joint map file (joint_maps/*.json) → the canonical 22 joints (Bandai's rig).

A map entry is either the source joint's name or {"between": [a, b], "t": t}: a point on the segment a → b
(Bandai has one joint fewer in the spine than the canonical topology), the entries of model/rig's mapping.
Rigs without a map file are mapped by names (model/rig/mapping.py, readers/clip.py).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from ..bvh import BvhMotion, read_bvh
from ..rig import canonical_positions
from ..skeleton import JOINT_NAMES

JOINT_MAP_DIR = Path(__file__).with_name("joint_maps")
UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}


@dataclass(frozen=True)
class JointMap:
    rig: str
    units: str
    entries: dict[str, str | dict]

    def canonical_positions(self, motion: BvhMotion) -> np.ndarray:
        """(T, 22, 3) canonical joint positions in metres from a BVH motion of this rig."""
        return canonical_positions(self.entries, motion.names, motion.world_positions(UNIT_SCALE[self.units]))


@cache
def load_joint_map(rig: str) -> JointMap:
    raw = json.loads((JOINT_MAP_DIR / f"{rig}.json").read_text())
    missing = set(JOINT_NAMES) - set(raw["joints"])
    if missing:
        raise ValueError(f"joint map {rig!r} lacks canonical joints: {sorted(missing)}")
    return JointMap(rig=raw["rig"], units=raw["units"], entries=raw["joints"])


def read_canonical(path: str | Path, rig: str) -> tuple[np.ndarray, float]:
    """Read a BVH file of a known rig: (T, 22, 3) positions in metres and its frame rate."""
    motion = read_bvh(path)
    return load_joint_map(rig).canonical_positions(motion), motion.fps
