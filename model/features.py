"""Motion and skeleton features (paper Eq. 1 and 2) and their HumanML3D 263-d equivalent.

Per-joint motion features, M ∈ R^{T × 22 × 21} (this is the one place the layout is defined):

    dims     name      content
    [0:4]    topo      depth/8, children/3, side (+1 left, −1 right, 0 centre), is_root
    [4:8]    root      joint 0 only: yaw velocity (half the yaw change, rad/frame), xz velocity in the facing
                       frame of t+1, root height y; zero on other joints
    [8:11]   ric       position relative to the root's xz, rotated into the root facing frame (y absolute)
    [11:17]  rot       6D local rotation (first two matrix columns) relative to the canonical T-pose rest
    [17:20]  vel       p_{t+1} − p_t in the facing frame of t
    [20]     contact   foot joints only (ankles, feet): 1 when the joint moves < sqrt(0.002) m per frame

Skeleton features, S ∈ R^{22 × 11}: [0:4] topo (as above), [4:7] rest offset along the canonical T-pose
direction × bone length, [7] bone length, [8:11] rest position relative to the pelvis. S holds lengths only
(not the user's rest directions), because the motion's positions depend only on lengths.

A clip of T position frames gives T − 1 feature frames (velocities are differences), as in HumanML3D.
The facing direction, root and RIC parts, velocities and contacts are computed exactly as HumanML3D does,
so `to_humanml3d` and `recover_from_ric` reproduce its 263-d vector and joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from .kinematics import (
    ANCESTORS,
    matrix_to_rot6d,
    quat_between,
    quat_conj,
    quat_mul,
    quat_rotate,
    quat_to_matrix,
    solve_rotations,
)
from .skeleton import CHILDREN, DEPTHS, FACING_JOINTS, FOOT_JOINTS, JOINT_NAMES, NUM_JOINTS, PARENTS, REST_DIRECTIONS

TOPO, ROOT, RIC, ROT, VEL, CONTACT = slice(0, 4), slice(4, 8), slice(8, 11), slice(11, 17), slice(17, 20), slice(20, 21)
MOTION_DIM = 21
SKELETON_DIM = 11
SKELETON_LENGTH = 7  # the bone-length entry of the skeleton features
FEATURE_GROUPS = {"topo": TOPO, "root": ROOT, "ric": RIC, "rot": ROT, "vel": VEL, "contact": CONTACT}
CONTACT_THRESHOLD = 0.002  # squared displacement per frame (m²), HumanML3D's value
FACING_SMOOTH_SIGMA = 20.0  # frames; HumanML3D smooths the facing direction with this Gaussian


def topology_features() -> torch.Tensor:
    """(22, 4) per-joint topology features shared by M and S."""
    side = [1.0 if n.startswith("left_") else -1.0 if n.startswith("right_") else 0.0 for n in JOINT_NAMES]
    return torch.tensor([[DEPTHS[j] / 8.0, len(CHILDREN[j]) / 3.0, side[j], float(j == 0)] for j in range(NUM_JOINTS)])


def skeleton_features(lengths: torch.Tensor) -> torch.Tensor:
    """(..., 22, 11) skeleton features from bone lengths (..., 22) in metres (entry 0 ignored)."""
    offsets = canonical_offsets(lengths)
    rest_pos = ANCESTORS.to(offsets) @ offsets
    topo = topology_features().to(lengths).expand(offsets.shape[:-1] + (4,))
    is_bone = (torch.arange(NUM_JOINTS, device=lengths.device) > 0).to(lengths)  # (22,) 0 on the root
    return torch.cat((topo, offsets, lengths[..., None] * is_bone[:, None], rest_pos), -1)


def canonical_offsets(lengths: torch.Tensor) -> torch.Tensor:
    """(..., 22, 3) T-pose rest offsets for bone lengths (..., 22): the rig the rotation features refer to."""
    offsets = torch.as_tensor(REST_DIRECTIONS, dtype=lengths.dtype, device=lengths.device) * lengths[..., None]
    offsets[..., 0, :] = 0.0
    return offsets


def _gaussian_smooth(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian filter along dim −2 of (..., T, C), edges repeated (scipy's mode='nearest', truncate=4)."""
    radius = int(4.0 * sigma + 0.5)
    t = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-0.5 * (t / sigma) ** 2)
    kernel = kernel / kernel.sum()
    lead, (T, C) = x.shape[:-2], x.shape[-2:]
    flat = x.reshape(-1, T, C).transpose(1, 2).reshape(-1, 1, T)  # (N·C, 1, T)
    # repeat edges: pad with index clamping (works for any T, unlike F.pad for very short clips)
    idx = torch.arange(-radius, T + radius, device=x.device).clamp(0, T - 1)
    out = F.conv1d(flat[..., idx], kernel.view(1, 1, -1))
    return out.reshape(-1, C, T).transpose(1, 2).reshape(*lead, T, C)


def facing_rotation(positions: torch.Tensor, smooth: bool = True, humanml3d: bool = False) -> torch.Tensor:
    """(..., T, 4) quaternion turning each frame's facing direction onto +Z.

    forward = up × across, across = (r_hip − l_hip) + (r_shoulder − l_shoulder), Gaussian-smoothed over
    time. `humanml3d=True` reproduces HumanML3D's r_rot, whose IK unpacks the hip indices swapped, so its
    across vector is (l_hip − r_hip) + (r_shoulder − l_shoulder); the project's own features use the
    correct vector."""
    r_hip, l_hip, r_sh, l_sh = FACING_JOINTS
    hips = positions[..., r_hip, :] - positions[..., l_hip, :]
    across = (-hips if humanml3d else hips) + (positions[..., r_sh, :] - positions[..., l_sh, :])
    across = across / across.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    up = torch.zeros_like(across)
    up[..., 1] = 1.0
    forward = torch.cross(up, across, dim=-1)
    if smooth:
        forward = _gaussian_smooth(forward, FACING_SMOOTH_SIGMA)
    forward = forward / forward.norm(dim=-1, keepdim=True).clamp_min(1e-8)
    target = torch.zeros_like(forward)
    target[..., 2] = 1.0
    return quat_between(forward, target)


@dataclass
class MotionParts:
    """The HumanML3D-compatible parts of a clip's features (T − 1 frames)."""

    root: torch.Tensor  # (..., T-1, 4) yaw velocity, vx, vz, height
    ric: torch.Tensor  # (..., T-1, 22, 3) root-relative positions in the facing frame (joint 0 = [0, y, 0])
    vel: torch.Tensor  # (..., T-1, 22, 3) local velocities
    contact: torch.Tensor  # (..., T-1, 4) contacts of FOOT_JOINTS


def motion_parts(positions: torch.Tensor, humanml3d: bool = False) -> MotionParts:
    """Root, RIC, velocity and contact features from world positions (..., T, 22, 3), as HumanML3D."""
    r_rot = facing_rotation(positions, humanml3d=humanml3d)  # (..., T, 4)
    r_vel = quat_mul(r_rot[..., 1:, :], quat_conj(r_rot[..., :-1, :]))
    yaw_vel = torch.asin(r_vel[..., 2].clamp(-1.0, 1.0))
    root_vel = quat_rotate(r_rot[..., 1:, :], positions[..., 1:, 0, :] - positions[..., :-1, 0, :])
    root = torch.stack((yaw_vel, root_vel[..., 0], root_vel[..., 2], positions[..., :-1, 0, 1]), dim=-1)

    centred = positions.clone()
    centred[..., 0] -= positions[..., 0:1, 0]
    centred[..., 2] -= positions[..., 0:1, 2]
    ric = quat_rotate(r_rot[..., None, :].expand(centred.shape[:-1] + (4,)), centred)[..., :-1, :, :]

    step = positions[..., 1:, :, :] - positions[..., :-1, :, :]
    vel = quat_rotate(r_rot[..., :-1, None, :].expand(step.shape[:-1] + (4,)), step)
    contact = ((step[..., list(FOOT_JOINTS), :] ** 2).sum(-1) < CONTACT_THRESHOLD).to(positions.dtype)
    return MotionParts(root=root, ric=ric, vel=vel, contact=contact)


def motion_features(positions: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """Per-joint features (..., T−1, 22, 21) of a motion (..., T, 22, 3) on a skeleton with bone lengths
    (..., 22). Rotations are solved against the canonical T-pose of those lengths."""
    parts = motion_parts(positions)
    lead = parts.ric.shape[:-2]
    out = positions.new_zeros(lead + (NUM_JOINTS, MOTION_DIM))
    out[..., TOPO] = topology_features().to(positions)
    out[..., 0, ROOT] = parts.root
    out[..., RIC] = parts.ric
    offsets = canonical_offsets(lengths)[..., None, :, :]  # broadcast over time
    local = solve_rotations(positions[..., :-1, :, :], offsets)
    # The root's rotation is stored relative to its facing frame, so the features don't depend on heading.
    r_rot = facing_rotation(positions)[..., :-1, :]
    local[..., 0, :] = quat_mul(r_rot, local[..., 0, :])
    out[..., ROT] = matrix_to_rot6d(quat_to_matrix(local))
    out[..., VEL] = parts.vel
    out[..., list(FOOT_JOINTS), CONTACT.start] = parts.contact
    return out


def recover_root(root: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Root facing quaternions (..., T, 4) and root positions (..., T, 3) from root features (..., T, 4)."""
    yaw = torch.zeros_like(root[..., 0])
    yaw[..., 1:] = torch.cumsum(root[..., :-1, 0], dim=-1)
    zeros = torch.zeros_like(yaw)
    r_rot = torch.stack((torch.cos(yaw), zeros, torch.sin(yaw), zeros), dim=-1)
    step = torch.zeros(root.shape[:-1] + (3,), dtype=root.dtype, device=root.device)
    step[..., 1:, 0] = root[..., :-1, 1]
    step[..., 1:, 2] = root[..., :-1, 2]
    position = torch.cumsum(quat_rotate(quat_conj(r_rot), step), dim=-2)
    position[..., 1] = root[..., 3]
    return r_rot, position


def recover_from_ric(root: torch.Tensor, ric: torch.Tensor) -> torch.Tensor:
    """World positions (..., T, 22, 3) from root features (..., T, 4) and RIC positions (..., T, J', 3) of
    joints 1..21 (J' = 21) or of all 22 joints (joint 0's entry is then ignored). Differentiable."""
    return place_body(*recover_root(root), ric)


def place_body(r_rot: torch.Tensor, root_pos: torch.Tensor, ric: torch.Tensor) -> torch.Tensor:
    """World positions (..., T, 22, 3): the RIC body (..., T, J', 3) turned by the facing quaternions r_rot
    (..., T, 4) and set on the root path root_pos (..., T, 3). `recover_from_ric` takes both from one clip's
    root features; the SR-VAE loss mixes two clips' (sr_vae._loss_positions)."""
    if ric.shape[-2] == NUM_JOINTS:
        ric = ric[..., 1:, :]
    joints = quat_rotate(quat_conj(r_rot)[..., None, :].expand(ric.shape[:-1] + (4,)), ric)
    joints = (
        joints + torch.stack((root_pos[..., 0], torch.zeros_like(root_pos[..., 0]), root_pos[..., 2]), -1)[..., None, :]
    )
    return torch.cat((root_pos[..., None, :], joints), dim=-2)


def positions_from_features(features: torch.Tensor) -> torch.Tensor:
    """World positions (..., T, 22, 3) from per-joint features (..., T, 22, 21) (raw, not normalised)."""
    return recover_from_ric(features[..., 0, ROOT], features[..., 1:, RIC])


# ---- HumanML3D's flat 263-d vector (for compatibility with HumanML3D-derived data and tools) ----


def to_humanml3d(positions: torch.Tensor) -> torch.Tensor:
    """(..., T−1, 263) HumanML3D vector of world positions (..., T, 22, 3). The rotation block [67:193] uses
    this project's rig solve, not HumanML3D's IK (whose hip vector is knowingly flipped), so it differs."""
    parts = motion_parts(positions, humanml3d=True)
    lengths = bone_lengths_of(positions[..., 0, :, :])
    local = solve_rotations(positions[..., :-1, :, :], canonical_offsets(lengths)[..., None, :, :])
    rot = matrix_to_rot6d(quat_to_matrix(local[..., 1:, :]))
    lead = parts.root.shape[:-1]
    return torch.cat(
        (parts.root, parts.ric[..., 1:, :].reshape(lead + (63,)), rot.reshape(lead + (126,)),
         parts.vel.reshape(lead + (66,)), parts.contact), dim=-1,
    )  # fmt: skip


def humanml3d_to_positions(vec: torch.Tensor) -> torch.Tensor:
    """World positions (..., T, 22, 3) from HumanML3D vectors (..., T, 263): HumanML3D's recover_from_ric."""
    return recover_from_ric(vec[..., :4], vec[..., 4:67].reshape(vec.shape[:-1] + (21, 3)))


def bone_lengths_of(pose: torch.Tensor) -> torch.Tensor:
    """(..., 22) bone lengths of a pose (..., 22, 3); entry 0 is zero."""
    return (pose - pose[..., [0, *PARENTS[1:]], :]).norm(dim=-1)


# ---- normalisation ----


@dataclass
class Normalizer:
    """Feature statistics from the training split, saved with every model: mean per (joint, dim); std one
    value per feature group (averaged within the group, as HumanML3D does), 1 where a feature is constant."""

    mean: torch.Tensor  # (22, 21)
    std: torch.Tensor  # (22, 21)

    def normalize(self, features: torch.Tensor) -> torch.Tensor:
        return (features - self.mean.to(features)) / self.std.to(features)

    def denormalize(self, features: torch.Tensor) -> torch.Tensor:
        return features * self.std.to(features) + self.mean.to(features)

    @staticmethod
    def fit(features: torch.Tensor) -> Normalizer:
        """From features (N, 22, 21) sampled over the training split."""
        mean = features.mean(0)
        std = torch.ones(NUM_JOINTS, MOTION_DIM, dtype=features.dtype)
        mask = applicable_mask()
        for name, group in FEATURE_GROUPS.items():
            if name == "topo":
                mean[:, group] = 0.0
                continue
            m = mask[:, group]
            values = features[:, :, group].std(0)[m]
            std[:, group] = torch.where(m, values.mean().clamp_min(1e-6), torch.ones_like(std[:, group]))
        mean = torch.where(mask, mean, torch.zeros_like(mean))
        return Normalizer(mean=mean, std=std)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"mean": self.mean.float().contiguous(), "std": self.std.float().contiguous()}


def applicable_mask() -> torch.Tensor:
    """(22, 21) bool: which feature entries exist for which joint (root dims on joint 0, contacts on feet)."""
    mask = torch.ones(NUM_JOINTS, MOTION_DIM, dtype=torch.bool)
    mask[1:, ROOT] = False
    mask[:, CONTACT] = False
    mask[list(FOOT_JOINTS), CONTACT] = True
    return mask
