"""From generated joint positions to the one rig every file format carries.

A generated motion is joint positions (after MRO, on the request's skeleton). Studio formats want a rig:
local joint rotations relative to the skeleton's rest pose plus a root translation. `build_rig` solves
that rig once (model/kinematics.py `solve_rotations`), resamples it to the output frame rate and runs it
back through forward kinematics; those FK positions are what every writer's file reproduces, so all
formats agree with each other exactly. Where the rigid rig cannot follow the positions (sibling bones
whose directions disagree with the rest pose), the deviation is reported as `fit_error_mm`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..errors import InvalidInputError
from ..kinematics import forward_kinematics, quat_slerp, solve_rotations
from ..skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, Skeleton

NATIVE_FPS = 20
OUTPUT_FPS: tuple[int, ...] = (20, 24, 25, 30, 50, 60)


class ExportError(InvalidInputError):
    """An export that cannot be written. `details` lists {"loc": [...], "msg": ...} like SkeletonError."""

    summary = "invalid export"


@dataclass(frozen=True)
class MotionClip:
    """A generated motion as the pipeline hands it over.

    positions: (T, 22, 3) world joint positions in metres at 20 fps, after MRO on `skeleton`.
    skeleton: the request's skeleton; its offsets are the rest pose every format uses.
    joint_names: names written into the files (default: the canonical names; a skeleton file may bring its own).
    """

    positions: np.ndarray
    skeleton: Skeleton
    seed: int | None = None
    model: str = ""
    joint_names: tuple[str, ...] = JOINT_NAMES


@dataclass(frozen=True)
class Rig:
    """The motion as a rig, at the output frame rate. Quaternions are (w, x, y, z), local to the parent,
    sign-continuous over time (no hemisphere flips between frames, so component-wise interpolation in
    client tools stays on the short arc)."""

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray  # (22, 3) float64 rest offsets parent → joint; row 0 is zero
    rest_root: np.ndarray  # (3,) rest position of the root: the rest pose standing on y = 0
    fps: int
    rotations: np.ndarray  # (F, 22, 4) float64 local rotations
    root_translation: np.ndarray  # (F, 3) float64 world root position
    positions: np.ndarray  # (F, 22, 3) float64 world joint positions = FK(rotations, offsets, root)
    fit_error_mm: tuple[float, float]  # (max, mean) of |FK(rig) − input positions| at the native rate
    seed: int | None
    model: str

    @property
    def frames(self) -> int:
        return self.rotations.shape[0]

    @property
    def bone_lengths(self) -> np.ndarray:
        return np.linalg.norm(self.offsets, axis=1)

    def rest_world(self) -> np.ndarray:
        """(22, 3) joint positions of the rest pose (root at `rest_root`)."""
        pos = np.zeros((NUM_JOINTS, 3))
        pos[0] = self.rest_root
        for j in range(1, NUM_JOINTS):
            pos[j] = pos[self.parents[j]] + self.offsets[j]
        return pos


def frame_count(native_frames: int, fps: int) -> int:
    """Frames of a motion of duration native_frames / 20 s at `fps`: round(duration_s × fps), halves
    rounded up and computed in integers, so every caller (files, response metadata) gets the same count
    (float round() would give 61 or 62 for 2.05 s at 30 fps depending on how duration_s was computed)."""
    return (2 * native_frames * fps + NATIVE_FPS) // (2 * NATIVE_FPS)


def _continuous_signs(quats: np.ndarray) -> np.ndarray:
    """Flip q → −q (same rotation) along time so consecutive quaternions of each joint have dot ≥ 0."""
    dots = np.einsum("tjk,tjk->tj", quats[1:], quats[:-1])
    flips = np.concatenate([np.zeros((1, quats.shape[1]), dtype=bool), dots < 0])
    sign = np.where(np.logical_xor.accumulate(flips, axis=0), -1.0, 1.0)
    return quats * sign[..., None]


def _validate(clip: MotionClip, fps: Any) -> list[dict[str, Any]]:
    errors: list[dict[str, Any]] = []
    if isinstance(fps, bool) or fps not in OUTPUT_FPS:
        errors.append({"loc": ["fps"], "msg": f"unsupported frame rate {fps!r}; supported: {OUTPUT_FPS}"})
    positions = np.asarray(clip.positions)
    if positions.ndim != 3 or positions.shape[1:] != (NUM_JOINTS, 3) or positions.shape[0] < 1:
        errors.append({"loc": ["positions"], "msg": f"must have shape (T ≥ 1, {NUM_JOINTS}, 3), got {positions.shape}"})
    elif not np.isfinite(positions).all():
        errors.append({"loc": ["positions"], "msg": "contains NaN or infinite values"})
    if clip.seed is not None and (isinstance(clip.seed, bool) or not isinstance(clip.seed, (int, np.integer))):
        errors.append({"loc": ["seed"], "msg": f"must be an integer or null, got {clip.seed!r}"})
    if not isinstance(clip.model, str):
        errors.append({"loc": ["model"], "msg": "must be a string"})
    names = clip.joint_names
    if len(names) != NUM_JOINTS or len(set(names)) != NUM_JOINTS:
        errors.append({"loc": ["joint_names"], "msg": f"must be {NUM_JOINTS} distinct names"})
    elif not all(isinstance(n, str) and n and n.replace("_", "").isalnum() and not n[0].isdigit() for n in names):
        errors.append({"loc": ["joint_names"], "msg": "names must be identifiers (letters, digits, '_')"})
    return errors


def build_rig(clip: MotionClip, fps: int = NATIVE_FPS) -> Rig:
    """Solve local rotations + root translation for `clip`, resample to `fps` (slerp / linear) and FK it."""
    errors = _validate(clip, fps)
    if errors:
        raise ExportError(errors)
    fps = int(fps)  # 30.0 is accepted as 30
    positions = torch.as_tensor(np.asarray(clip.positions, dtype=np.float64))  # (T, 22, 3)
    offsets = torch.as_tensor(clip.skeleton.offsets, dtype=torch.float64)  # (22, 3)
    native_rot = solve_rotations(positions, offsets)  # (T, 22, 4)
    native_root = positions[:, 0]  # (T, 3)
    fitted = forward_kinematics(native_rot, offsets, native_root)
    error_mm = (fitted - positions).norm(dim=-1) * 1000.0

    rotations = torch.as_tensor(_continuous_signs(native_rot.numpy()))
    root = native_root
    T = positions.shape[0]
    if fps != NATIVE_FPS:
        # Output frame i sits at time i / fps, i.e. at fractional native frame i × 20 / fps (held at the end).
        source = (torch.arange(frame_count(T, fps), dtype=torch.float64) * NATIVE_FPS / fps).clamp(max=T - 1)
        i0 = source.floor().long()
        i1 = (i0 + 1).clamp(max=T - 1)
        w = (source - i0)[:, None]  # (F, 1)
        rotations = quat_slerp(rotations[i0], rotations[i1], w[:, None])
        root = root[i0] * (1 - w) + root[i1] * w
    world = forward_kinematics(rotations, offsets, root)

    rest_y = clip.skeleton.rest_positions()[:, 1]
    return Rig(
        joint_names=tuple(clip.joint_names),
        parents=PARENTS,
        offsets=clip.skeleton.offsets.astype(np.float64),
        rest_root=np.array([0.0, -rest_y.min(), 0.0]),
        fps=int(fps),
        rotations=_continuous_signs(rotations.numpy()),
        root_translation=root.numpy(),
        positions=world.numpy(),
        fit_error_mm=(float(error_mm.max()), float(error_mm.mean())),
        seed=None if clip.seed is None else int(clip.seed),
        model=clip.model,
    )


def quat_to_matrix_np(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit (w, x, y, z) → (..., 3, 3) rotation matrices, numpy (the writers' hot path)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.stack(
        (
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ),
        axis=-1,
    )  # fmt: skip
    return m.reshape(q.shape[:-1] + (3, 3))


def proxy_mesh(rig: Rig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A flat-shaded octahedron ("bone shape") per bone, in the rest pose, each rigidly bound to the
    bone's parent joint, so a viewer shows the skeleton moving without a character mesh.

    Returns points (V, 3), normals (V, 3), triangle indices (N, 3) and the joint of each point (V,).
    """
    rest = rig.rest_world()
    points, joints = [], []
    for j in range(1, NUM_JOINTS):
        p = rig.parents[j]
        a, b = rest[p], rest[j]
        d = b - a
        length = float(np.linalg.norm(d))
        axis = d / length
        helper = np.eye(3)[np.argmin(np.abs(axis))]
        u = np.cross(axis, helper)
        u /= np.linalg.norm(u)
        v = np.cross(axis, u)
        mid, r = a + 0.2 * d, 0.1 * length
        ring = [mid + r * u, mid + r * v, mid - r * u, mid - r * v]  # counter-clockwise seen from b
        for k in range(4):
            points += [a, ring[(k + 1) % 4], ring[k], b, ring[k], ring[(k + 1) % 4]]
        joints += [p] * 24
    pts = np.array(points)  # (V, 3), three points per triangle
    tri = np.arange(len(pts)).reshape(-1, 3)
    normals = np.cross(pts[tri[:, 1]] - pts[tri[:, 0]], pts[tri[:, 2]] - pts[tri[:, 0]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return pts, np.repeat(normals, 3, axis=0), tri, np.array(joints)
