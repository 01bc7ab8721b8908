"""BVH writer: the studio convention (Y up, centimetres, ZXY channels, root-only translation).

The rest pose sits in the OFFSETs (root OFFSET = the standing rest position), so all-zero channels show
the skeleton's rest T-pose. Position channels are absolute (as bvhio, Blender and MotionBuilder read them).
Leaves get an End Site half their bone's length further along the bone, so every bone has a visible tail.
"""

from __future__ import annotations

import numpy as np

from .fixed import format_fixed
from .rig import ExportError, Rig, quat_to_matrix_np

UNITS = {"cm": 100.0, "m": 1.0}


def euler_zxy_degrees(rotations: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions → (..., 3) angles (z, x, y) in degrees with R = Rz(z) · Rx(x) · Ry(y), unwrapped
    along the first axis so no channel jumps by 360° between frames."""
    m = quat_to_matrix_np(rotations)
    x = np.arcsin(np.clip(m[..., 2, 1], -1.0, 1.0))
    gimbal = np.abs(m[..., 2, 1]) > 1 - 1e-9  # cos x ≈ 0: only z ± y is defined; put it all in z
    z = np.where(gimbal, np.arctan2(m[..., 1, 0], m[..., 0, 0]), np.arctan2(-m[..., 0, 1], m[..., 1, 1]))
    y = np.where(gimbal, 0.0, np.arctan2(-m[..., 2, 0], m[..., 2, 2]))
    angles = np.stack((np.unwrap(z, axis=0), x, np.unwrap(y, axis=0)), axis=-1)
    return np.degrees(angles)


def write_bvh(rig: Rig, units: str = "cm") -> bytes:
    if units not in UNITS:
        raise ExportError([{"loc": ["options", "units"], "msg": f"must be one of {', '.join(UNITS)}, got {units!r}"}])
    scale = UNITS[units]
    children: list[list[int]] = [[] for _ in rig.joint_names]
    for j, p in enumerate(rig.parents):
        if p >= 0:
            children[p].append(j)
    lines = ["HIERARCHY"]

    def vec(v: np.ndarray) -> str:
        return " ".join(f"{c * scale:.6f}" for c in v)

    def joint(j: int, depth: int) -> None:
        pad = "\t" * depth
        if j == 0:
            lines.append(f"ROOT {rig.joint_names[j]}")
            offset = rig.rest_root
            channels = "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"
        else:
            lines.append(f"{pad}JOINT {rig.joint_names[j]}")
            offset = rig.offsets[j]
            channels = "CHANNELS 3 Zrotation Xrotation Yrotation"
        lines.extend([f"{pad}{{", f"{pad}\tOFFSET {vec(offset)}", f"{pad}\t{channels}"])
        for c in children[j]:
            joint(c, depth + 1)
        if not children[j]:
            lines.extend(
                [f"{pad}\tEnd Site", f"{pad}\t{{", f"{pad}\t\tOFFSET {vec(0.5 * rig.offsets[j])}", f"{pad}\t}}"]
            )
        lines.append(f"{pad}}}")

    joint(0, 0)
    # Channel columns follow the hierarchy's depth-first order, which is not the canonical joint order.
    order: list[int] = []
    stack = [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    angles = euler_zxy_degrees(rig.rotations)[:, order]  # (F, 22, 3)
    values = np.concatenate((rig.root_translation * scale, angles.reshape(rig.frames, -1)), axis=1)
    lines += ["MOTION", f"Frames: {rig.frames}", f"Frame Time: {1.0 / rig.fps:.8f}"]
    after = np.full(values.shape, b" ")
    after[:, -1] = b"\n"
    return ("\n".join(lines) + "\n").encode() + format_fixed(values, 6, after)
