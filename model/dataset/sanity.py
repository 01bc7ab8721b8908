"""Checks a clip must pass to enter the dataset; a failing clip is skipped, counted and listed in the card.

Readers run them at the source's own frame rate: resampling positions linearly to 20 fps (BVH) shortens fast
bones by itself (Bandai's runs by 5–10 %), which the build repairs when it re-poses.
"""

from __future__ import annotations

import itertools

import numpy as np

from ..skeleton import JOINT_INDEX, PARENTS

MAX_BONE_DRIFT = 0.05  # (longest − shortest) / median length of any bone within one clip
MIN_BONE_M = 0.01  # shorter rig bones (a joint on top of its parent) are not measured
# A joint moving further in one frame than a leg is long (hip → knee → ankle) is a capture glitch; frames longer
# than 1/20 s count as 1/20 s. Real motion stays below: a backflip's hands travel 0.87 m a frame at 16 fps
# (0.70 m in 1/20 s), a sword combo's 0.56 m a frame at 30 fps; a thigh's length would reject both.
LEG = ("left_hip", "left_knee", "left_ankle")
LONGEST_FRAME_S = 1 / 20


CANONICAL_BONES = [(p, j) for j, p in enumerate(PARENTS) if p >= 0]


def _drift(positions: np.ndarray, bones: list[tuple[int, int]]) -> np.ndarray:
    """Per bone (parent, joint) of a (T, J, 3) clip: (longest − shortest) / median length; bones shorter than
    MIN_BONE_M are left out."""
    a, b = zip(*bones, strict=True) if bones else ((), ())
    bones = np.linalg.norm(positions[:, list(b)] - positions[:, list(a)], axis=-1)  # (T, B)
    median = np.median(bones, axis=0)
    keep = median >= MIN_BONE_M
    return (bones.max(axis=0) - bones.min(axis=0))[keep] / median[keep]


def rig_bones(joints: dict, names, parents) -> list[tuple[int, int]]:
    """The rig's bones between two joints a mapping (canonical joint → name or {"between": …}) uses."""
    used = {names.index(n) for e in joints.values() for n in ([e] if isinstance(e, str) else e["between"])}
    return [(parents[j], j) for j in sorted(used) if parents[j] in used]


def clip_problem(
    positions: np.ndarray, fps: float, rig: tuple[np.ndarray, list[tuple[int, int]]] | None = None
) -> str | None:
    """What is wrong with a (T, 22, 3) canonical clip at `fps`, or None. Bone lengths are measured on `rig`
    where given ((T, J, 3) positions of the source's own joints and its `rig_bones`): a canonical bone spanning
    two of its segments (HDM05's lowerneck + upperneck) bends, which is no glitch; a BVH root joint's "bone" to
    the hips (Bandai) is no bone."""
    if not np.isfinite(positions).all() or (rig is not None and not np.isfinite(rig[0]).all()):
        return "NaN or infinite positions"
    drift = _drift(*rig) if rig is not None else _drift(positions, CANONICAL_BONES)
    if drift.size and drift.max() > MAX_BONE_DRIFT:
        return f"bone lengths drift by {drift.max():.0%} within the clip (limit {MAX_BONE_DRIFT:.0%})"
    leg = sum(
        float(np.median(np.linalg.norm(positions[:, JOINT_INDEX[a]] - positions[:, JOINT_INDEX[b]], axis=-1)))
        for a, b in itertools.pairwise(LEG)
    )
    if len(positions) > 1:
        jump = np.linalg.norm(np.diff(positions, axis=0), axis=-1).max() * min(1.0, fps * LONGEST_FRAME_S)
        if jump > leg:
            return f"a joint moves {jump:.2f} m in one frame, more than a leg is long ({leg:.2f} m)"
    return None
