"""Checks a clip must pass to enter the dataset; a failing clip is skipped, counted and listed in the card."""

from __future__ import annotations

import numpy as np

from ..skeleton import JOINT_INDEX, PARENTS

MAX_BONE_DRIFT = 0.05  # (longest − shortest) / median length of any bone within one clip
# A joint moving further in one frame than a leg is long (hip → knee → ankle) is a capture glitch: the
# hands of a real backflip travel 0.71 m a frame at 20 fps, a thigh's length would reject it.
LEG = ("left_hip", "left_knee", "left_ankle")


def clip_problem(positions: np.ndarray) -> str | None:
    """What is wrong with a (T, 22, 3) clip at 20 fps, or None."""
    if not np.isfinite(positions).all():
        return "NaN or infinite positions"
    bones = np.linalg.norm(positions[:, 1:] - positions[:, list(PARENTS[1:])], axis=-1)  # (T, 21)
    median = np.median(bones, axis=0)
    drift = (bones.max(axis=0) - bones.min(axis=0)) / np.maximum(median, 1e-6)
    if drift.max() > MAX_BONE_DRIFT:
        return f"bone lengths drift by {drift.max():.0%} within the clip (limit {MAX_BONE_DRIFT:.0%})"
    leg = sum(float(median[JOINT_INDEX[j] - 1]) for j in LEG[1:])  # bone i − 1 ends at joint i
    if len(positions) > 1:
        jump = np.linalg.norm(np.diff(positions, axis=0), axis=-1).max()
        if jump > leg:
            return f"a joint moves {jump:.2f} m in one frame, more than a leg is long ({leg:.2f} m)"
    return None
