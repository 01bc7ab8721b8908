"""BVH rig reader: the hierarchy and rest OFFSETs of model/bvh.py's reader (any motion in the file is ignored).

BVH says nothing about units or up axis, so both are inferred from the rest pose: the up axis is whichever of
Y and Z the skeleton spans most (a standing character is taller than it is deep, whatever its arm pose), the
unit is the first of m, cm, mm, in that makes it 0.3–3 m tall. Both inferences are reported as warnings.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..bvh import BvhError, parse_bvh
from ..skeleton import HEIGHT_RANGE_M
from .rig import UNITS_M, UserRig, check_finite, check_joints, fail


def infer_up_axis(points: np.ndarray) -> str:
    extent = points.max(axis=0) - points.min(axis=0)  # (3,)
    return "Z" if extent[2] > extent[1] else "Y"


def infer_units(height: float) -> str | None:
    """The first unit that makes `height` (file units) a plausible standing height; None if none does."""
    for unit in ("m", "cm", "mm", "in"):
        if HEIGHT_RANGE_M[0] <= height * UNITS_M[unit] <= HEIGHT_RANGE_M[1]:
            return unit
    return None


def read_bvh_rig(data: bytes) -> UserRig:
    try:
        motion = parse_bvh(data.decode("utf-8", errors="replace"))
    except (BvhError, ValueError) as exc:  # ValueError: a number that does not parse
        raise fail(["hierarchy"], str(exc)) from None
    names = [j.name for j in motion.joints]
    parents = [j.parent for j in motion.joints]
    check_joints(names, parents, ["hierarchy"])
    offsets = np.array([j.offset for j in motion.joints], dtype=np.float64)  # (J, 3)
    check_finite(offsets, names, "OFFSET", ["hierarchy"])
    count = len(names)
    rig = UserRig(format="bvh", names=tuple(names), parents=tuple(parents), offsets=offsets,
              rotations=np.tile([1.0, 0.0, 0.0, 0.0], (count, 1)), scales=np.ones((count, 3)),
              metres_per_unit=1.0, up_axis="Y")  # fmt: skip
    points = rig.rest_matrices()[:, :3, 3]
    up = infer_up_axis(points)
    height = float(np.ptp(points[:, 2 if up == "Z" else 1]))
    units = infer_units(height)
    if units is None:
        raise fail(["hierarchy"], f"rest pose is {height:.4g} units tall: no unit (m, cm, mm, in) makes it a person")
    warnings = (f"BVH carries no units or up axis: inferred {units}, {up} up from the rest pose",)
    return replace(rig, metres_per_unit=UNITS_M[units], up_axis=up, warnings=warnings)
