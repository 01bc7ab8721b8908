"""Motion Restoration Optimizer (paper Algorithm 1): exact bone lengths from predicted joint positions.

The decoder's positions (recovered from the RIC features, `features.positions_from_features`) are smooth
but their bone lengths drift; rotation-based restoration fixes the lengths but adds jitter. MRO keeps the
best of both: for every frame it takes the unit direction of each predicted bone (parent → child) and
rebuilds the skeleton from the root outward with the target lengths (Algorithm 1, steps 2–3). The root
trajectory is kept as predicted.

All frames and joints are done at once, as two matrix products on the flattened (22 · 3) pose: bone
vectors = D · positions (D: joint minus parent, `kinematics.bone_vectors`) and positions = A · bones (A: the
ancestor matrix, `kinematics.rebuild_from_directions`). Both get the root position as an extra "bone 0"
(D keeps it, every row of A adds it), so no gather or broadcast add is needed on the common path (target:
batch 32 × 196 frames in ≤ 2 ms on a CPU; `omniskel bench mro` measures it).

A bone whose predicted length is below `eps` (or NaN) has no direction; it takes the last earlier frame's
direction (a forward fill over time), or, when there is none, the canonical T-pose rest direction. The
root positions must be finite.

`restore` is MRO as the service runs it: MRO, with the bones of the torso and the two girdles taking their
directions from the decoded rotations instead (`ROTATION_DIRECTION_BONES`; a deviation from the paper, measured
there), then `foot_contact.keep_floor_contact` (MRO's true leg lengths would otherwise leave the feet
floating). No temporal filter: on an earlier bundle (trained with a velocity term) a σ = 1 frame Gaussian took
the generated jitter to half the real motions' (30.8 against 59.1 m/s³) and lowered R-precision (issue 7 notes).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

from .features import ROOT, ROT, canonical_offsets, recover_root
from .foot_contact import keep_floor_contact, pin_feet
from .kinematics import (
    ANCESTORS,
    bone_vectors,
    forward_kinematics,
    matrix_to_quat,
    quat_conj,
    quat_mul,
    quat_rotate,
    rot6d_to_matrix,
)
from .skeleton import JOINT_NAMES, NUM_JOINTS, PARENTS, REST_DIRECTIONS

DEGENERATE_EPS = 1e-6  # metres: a predicted bone shorter than this has no usable direction
# The served restoration takes these bones' directions from the decoded rotations, the rest from the decoded
# positions (MRO). They are the short bones of the torso and the two girdles: a few centimetres of position error
# turns a 5–16 cm bone by tens of degrees, and MRO carries that down every limb. On train windows of the bundled
# SR-VAE (runs of 2026-12-16) this kept the action on the asymmetric preset 0.25 → 0.93 and on the child 0.51 →
# 0.94 at the same skating; rotation-based limbs instead slide (skating 0.25 → 0.40).
ROTATION_DIRECTION_BONES = ("left_hip", "right_hip", "spine1", "spine2", "spine3", "neck", "head", "left_collar",
                            "right_collar", "left_shoulder", "right_shoulder")  # fmt: skip


def bone_weights(names: tuple[str, ...]) -> torch.Tensor:
    """(22,) rotation weights for `restore`: 1 on the bones (named by their child joint) in `names`, else 0."""
    unknown = sorted(set(names) - set(JOINT_NAMES[1:]))
    if unknown:
        raise ValueError(f"unknown bones: {', '.join(unknown)}")
    return torch.tensor([float(name in names) for name in JOINT_NAMES])


SERVED_ROTATION_WEIGHT = bone_weights(ROTATION_DIRECTION_BONES)


def uses_rotations(rotation_weight: float | torch.Tensor) -> bool:
    """Whether `restore` with this weight needs the rotation-based restoration."""
    return bool((torch.as_tensor(rotation_weight) > 0).any())


@lru_cache(maxsize=8)
def _operators(dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Right-multiplied (66, ·) matrices on flattened poses (…, 22·3): to bone vectors (slot 0 = root
    position), to positions (root + bones on the path), and the per-joint sum over x, y, z."""
    diff = torch.eye(NUM_JOINTS, dtype=torch.float64)
    diff[torch.arange(1, NUM_JOINTS), torch.tensor(PARENTS[1:])] -= 1.0  # bone j = p_j − p_parent(j)
    ancestors = ANCESTORS.to(torch.float64).clone()
    ancestors[:, 0] = 1.0  # every joint starts at the root
    xyz = torch.eye(3, dtype=torch.float64)
    to_bones = torch.kron(diff, xyz).T.contiguous()
    to_positions = torch.kron(ancestors, xyz).T.contiguous()
    sum_xyz = torch.kron(torch.eye(NUM_JOINTS, dtype=torch.float64), torch.ones(3, 1, dtype=torch.float64))
    return tuple(m.to(dtype=dtype, device=device) for m in (to_bones, to_positions, sum_xyz))  # type: ignore[return-value]


def _fill_degenerate(directions: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Replace invalid directions (..., T, 22, 3) by the last valid one earlier in time, else by the rest
    direction. valid: (..., T, 22)."""
    frames = valid.shape[-2]
    time = torch.arange(frames, device=valid.device)[:, None].expand(valid.shape)  # (..., T, 22)
    last = torch.where(valid, time, -1).cummax(dim=-2).values  # (..., T, 22) last valid frame ≤ t, or −1
    filled = torch.gather(directions, -3, last.clamp_min(0)[..., None].expand(directions.shape))
    rest = torch.as_tensor(REST_DIRECTIONS, dtype=directions.dtype, device=directions.device)  # (22, 3)
    return torch.where((last >= 0)[..., None], filled, rest)


def motion_restoration(
    positions: torch.Tensor, lengths: torch.Tensor | np.ndarray, eps: float = DEGENERATE_EPS
) -> torch.Tensor:
    """Positions (..., T, 22, 3) with every bone exactly `lengths` long and the root trajectory unchanged.

    positions: (..., T, 22, 3) predicted world positions (metres); lengths: (..., 22) target bone lengths per
    sequence (entry 0, the root, is ignored), broadcast over frames. Keeps the dtype of `positions`.
    """
    shape = positions.shape
    to_bones, to_positions, sum_xyz = _operators(positions.dtype, positions.device)
    flat = positions.reshape(shape[:-2] + (NUM_JOINTS * 3,))  # (..., T, 66)
    vec = flat @ to_bones  # (..., T, 66) bone vectors parent → child; slot 0 holds the root position
    sq = (vec * vec) @ sum_xyz  # (..., T, 22) squared bone lengths
    target = torch.as_tensor(lengths, dtype=positions.dtype, device=positions.device)[..., None, :].clone()
    # Slot 0 (the root position) gets scale 1 and never counts as degenerate.
    sq[..., 0] = 1.0
    target[..., 0] = 1.0  # (..., 1, 22)
    if bool(sq.amin() >= eps * eps):
        bones = vec.view(shape) * (target * sq.rsqrt())[..., None]  # direction × target length
    else:  # degenerate or NaN bones; gathered bone vectors keep a NaN joint from spoiling its whole frame
        vec = bone_vectors(positions)
        vec[..., 0, :] = positions[..., 0, :]
        sq = vec.square().sum(dim=-1)
        sq[..., 0] = 1.0
        directions = _fill_degenerate(vec / sq.sqrt().clamp_min(eps)[..., None], sq >= eps * eps)
        bones = directions * target[..., None]
    return (bones.reshape(bones.shape[:-2] + (NUM_JOINTS * 3,)) @ to_positions).view(bones.shape)


def rotation_restoration(features: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """Rotation-based restoration (Table 1's baseline): forward kinematics of the decoded 6D local rotations
    on the target rig (the canonical T-pose of `lengths`, which the rotation features refer to) from the
    decoded root trajectory. Bone lengths are exact by construction; errors of the rotations accumulate
    down each chain, which is where its jitter comes from.

    features: (..., T, 22, 21) denormalised decoder output; lengths (..., 22) → positions (..., T, 22, 3)."""
    facing, root = recover_root(features[..., 0, ROOT])  # (..., T, 4), (..., T, 3)
    local = matrix_to_quat(rot6d_to_matrix(features[..., ROT]))  # (..., T, 22, 4)
    # the root's rotation is stored relative to its facing frame (features.motion_features)
    local = torch.cat((quat_mul(quat_conj(facing), local[..., 0, :])[..., None, :], local[..., 1:, :]), dim=-2)
    return forward_kinematics(local, canonical_offsets(lengths.to(features))[..., None, :, :], root)


def rotation_bone_vectors(features: torch.Tensor, lengths: torch.Tensor,
                          rotation_weight: float | torch.Tensor) -> torch.Tensor:  # fmt: skip
    """The bone vectors of `rotation_restoration` (parent → child, (..., T, 22, 3)) on the bones `restore` mixes
    in (rotation_weight > 0), zero on the rest. A bone is its parent's world rotation applied to its rest
    offset, so forward kinematics runs over those parents' ancestors only: for the served weight, 7 of the 22
    rotations and no positions."""
    weight = torch.as_tensor(rotation_weight).expand(NUM_JOINTS)
    bones = [j for j in range(1, NUM_JOINTS) if weight[j] > 0]
    chain = sorted({a for j in bones for a in range(NUM_JOINTS) if ANCESTORS[PARENTS[j], a] or a == 0})
    facing, _ = recover_root(features[..., 0, ROOT])  # (..., T, 4)
    local = matrix_to_quat(rot6d_to_matrix(features[..., chain, ROT]))  # (..., T, C, 4)
    world = {0: quat_mul(quat_conj(facing), local[..., 0, :])}  # the root's, stored relative to its facing
    for i, j in enumerate(chain[1:], start=1):  # a parent's index is below its child's (skeleton.PARENTS)
        world[j] = quat_mul(world[PARENTS[j]], local[..., i, :])
    offsets = canonical_offsets(lengths.to(features))[..., None, :, :]  # (..., 1, 22, 3)
    out = features.new_zeros(features.shape[:-1] + (3,))  # (..., T, 22, 3)
    for j in bones:
        out[..., j, :] = quat_rotate(world[PARENTS[j]], offsets[..., j, :].expand(out[..., j, :].shape))
    return out


def restore(
    predicted: torch.Tensor,
    lengths: torch.Tensor | np.ndarray,
    frames: list[int] | None = None,
    rotation_bones: torch.Tensor | None = None,
    rotation_weight: float | torch.Tensor = 0.0,
) -> torch.Tensor:
    """The served restoration: predicted positions (B, T, 22, 3) → MRO with `lengths` (B, 22) → feet back on
    the floor. `frames`: each clip's real frame count when the batch is padded in time (the floor offset sees
    only real frames; padded frames get plain MRO).

    rotation_bones (B, T, 22, 3), the rotation-based restoration's bone vectors of the same clips
    (`rotation_bone_vectors`), with rotation_weight w (a number, or one per bone, (22,):
    `SERVED_ROTATION_WEIGHT`): every bone takes the direction of (1 − w)·MRO + w·rotation-based (both have the
    target lengths, so their bone vectors mix as unit directions), then MRO again makes the lengths exact."""
    frames = frames if frames is not None else [predicted.shape[1]] * predicted.shape[0]
    positions = motion_restoration(predicted, lengths)
    if uses_rotations(rotation_weight):
        if rotation_bones is None:
            raise ValueError("rotation_weight > 0 needs the rotation-based bone vectors of the same clips")
        w = torch.as_tensor(rotation_weight, dtype=positions.dtype, device=positions.device)
        w = w[:, None] if w.dim() == 1 else w  # (22, 1) per bone, or a number
        bones = (1 - w) * bone_vectors(positions) + w * rotation_bones  # (B, T, 22, 3)
        positions = motion_restoration(positions[..., :1, :] + ANCESTORS.to(bones) @ bones, lengths)
    for k, f in enumerate(frames):
        positions[k, :f] = keep_floor_contact(positions[k, :f], predicted[k, :f])
    return positions


def served_restoration(predicted: torch.Tensor, features: torch.Tensor, lengths: torch.Tensor, frames: list[int],
                       rotation_weight: float | torch.Tensor = SERVED_ROTATION_WEIGHT,
                       foot_pinning: bool = True) -> list[torch.Tensor]:  # fmt: skip
    """What the service does after decoding, for the pipeline and Table 1's served row alike: `restore` with the
    rotation-based directions `rotation_weight` asks for, then (foot_pinning) `foot_contact.pin_feet`.

    predicted (B, T, 22, 3) positions recovered from features (B, T, 22, 21), each clip padded in time with its
    last frame; lengths (B, 22); frames: each clip's real frame count → one (frames_k, 22, 3) tensor per clip.
    Pinning runs clip by clip, so its contact runs and smoothing see real frames only."""
    rotation_bones = (
        rotation_bone_vectors(features, lengths, rotation_weight) if uses_rotations(rotation_weight) else None
    )
    positions = restore(predicted, lengths, frames, rotation_bones, rotation_weight)
    clips = [positions[k, :f] for k, f in enumerate(frames)]
    if foot_pinning:
        clips = [pin_feet(p, features[k, : len(p)], lengths[k]) for k, p in enumerate(clips)]
    return clips
