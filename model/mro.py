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

The served restoration (MRO with rotation-based torso directions, floor contact, foot pinning) is
`restoration.restore`; this module is the plain optimizer and Table 1's rotation-based baseline.

Device-clean: every constant is made on the input's device and dtype, and on a device other than the CPU the
degenerate-bone check is never read on the host (both paths run and the device picks one), so MRO needs no sync.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

from .features import ROOT, ROT, canonical_offsets, recover_root
from .kinematics import (
    ANCESTORS,
    bone_vectors,
    forward_kinematics,
    matrix_to_quat,
    quat_conj,
    quat_mul,
    rot6d_to_matrix,
)
from .skeleton import NUM_JOINTS, PARENTS, REST_DIRECTIONS

DEGENERATE_EPS = 1e-6  # metres: a predicted bone shorter than this has no usable direction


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
    enough = sq.amin() >= eps * eps  # 0-dim: every bone has a direction (the common case)
    bones = vec.view(shape) * (target * sq.rsqrt())[..., None]  # direction × target length
    on_cpu = positions.device.type == "cpu"  # where reading `enough` on the host costs no sync
    if not (on_cpu and bool(enough)):  # degenerate or NaN bones, or (another device) perhaps
        # gathered bone vectors keep a NaN joint from spoiling its whole frame
        vec = bone_vectors(positions)
        vec[..., 0, :] = positions[..., 0, :]
        sq = vec.square().sum(dim=-1)
        sq[..., 0] = 1.0
        directions = _fill_degenerate(vec / sq.sqrt().clamp_min(eps)[..., None], sq >= eps * eps)
        filled = directions * target[..., None]
        bones = filled if on_cpu else torch.where(enough, bones, filled)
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
