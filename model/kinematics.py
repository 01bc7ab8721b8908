"""Rotations and kinematics on the canonical tree, in torch (batched over any leading dims).

Quaternions are (w, x, y, z), unit, acting on column vectors. One implementation serves the dataset build,
the features, MRO and the exporters, so every part of the project agrees on what a rotation means.
"""

from __future__ import annotations

import itertools

import torch

from .skeleton import CHILDREN, DEPTH_LEVELS, NUM_JOINTS, PARENTS

EPS = 1e-8


def _along_joints(joints: list[int]) -> slice | list[int]:
    """Index of `joints` on the joint axis: a slice (a view, no copy) where they are consecutive or all one joint
    (that one then broadcasts), else the list. Canonical joints are numbered level by level, so most are."""
    first = joints[0]
    if joints == [first] * len(joints):
        return slice(first, first + 1)
    if joints == list(range(first, first + len(joints))):
        return slice(first, first + len(joints))
    return joints


# The tree as joint-axis indices for level-at-a-time kinematics. Every joint's parent is on the level above, so
# _LEVELS holds, per depth level below the root, (its joints, their parents' places on the level above).
_LEVELS = tuple(
    (_along_joints(list(level)), _along_joints([above.index(PARENTS[j]) for j in level]))
    for above, level in itertools.pairwise(DEPTH_LEVELS)
)
_KABSCH_JOINTS = [j for j in range(NUM_JOINTS) if len(CHILDREN[j]) > 1]  # pelvis, spine3: 3 children each
_KABSCH_CHILDREN = [_along_joints(list(CHILDREN[j])) for j in _KABSCH_JOINTS]
_KABSCH = tuple(zip(_KABSCH_JOINTS, _KABSCH_CHILDREN, strict=True))
# Single-child joints per depth level: (joints, their children, their parents).
_SWING_LEVELS = tuple(
    (
        _along_joints(joints),
        _along_joints([CHILDREN[j][0] for j in joints]),
        _along_joints([PARENTS[j] for j in joints]),
    )
    for joints in ([j for j in level if len(CHILDREN[j]) == 1] for level in DEPTH_LEVELS)
    if joints
)


def _runs(joints: list[int]) -> list[tuple[slice, slice]]:
    """`joints` and their parents as pairs of slices, one pair per run of consecutive joints with consecutive
    parents (a slice copy costs a fraction of an indexed one)."""
    runs: list[list[int]] = []
    for j in joints:
        if runs and j == runs[-1][-1] + 1 and PARENTS[j] == PARENTS[runs[-1][-1]] + 1:
            runs[-1].append(j)
        else:
            runs.append([j])
    return [(slice(r[0], r[-1] + 1), slice(PARENTS[r[0]], PARENTS[r[-1]] + 1)) for r in runs]


_LEAF_RUNS = _runs([j for j in range(NUM_JOINTS) if not CHILDREN[j]])  # leaves and their parents
_PARENT_OR_SELF = [0, *PARENTS[1:]]


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product a ⊗ b. Each component sums its four products left to right, as the written-out formula
    (aw·bw − ax·bx − ay·by − az·bz, …) rounds them, but in ten tensor ops instead of thirty."""
    bw, bx, by, bz = b.unbind(-1)
    _, nx, ny, nz = (-b).unbind(-1)
    b_terms = torch.stack((bw, nx, ny, nz, bx, bw, bz, ny, by, nz, bw, bx, bz, by, nx, bw), dim=-1)
    terms = a[..., None, :] * b_terms.unflatten(-1, (4, 4))  # (..., 4 components, 4 terms)
    t0, t1, t2, t3 = terms.unbind(-1)
    return t0 + t1 + t2 + t3


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    return q * q.new_tensor([1.0, -1.0, -1.0, -1.0])


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    w, xyz = q[..., :1], q[..., 1:]
    t = 2.0 * torch.cross(xyz, v, dim=-1)
    return v + w * t + torch.cross(xyz, t, dim=-1)


def quat_between(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Minimal rotation taking direction u to direction v (both (..., 3), any length)."""
    u = u / u.norm(dim=-1, keepdim=True).clamp_min(EPS)
    v = v / v.norm(dim=-1, keepdim=True).clamp_min(EPS)
    w = 1.0 + (u * v).sum(-1, keepdim=True)
    axis = torch.cross(u, v, dim=-1)
    # Opposite vectors: rotate by π about any axis orthogonal to u (selected without asking the host whether any are).
    opposite = w < 1e-6  # (..., 1)
    ortho = torch.cross(u, u.new_tensor([1.0, 0.0, 0.0]).expand_as(u), dim=-1)
    ortho = torch.where(
        ortho.norm(dim=-1, keepdim=True) < 1e-6,
        torch.cross(u, u.new_tensor([0.0, 1.0, 0.0]).expand_as(u), dim=-1),
        ortho,
    )
    axis = torch.where(opposite, ortho, axis)
    w = torch.where(opposite, torch.zeros_like(w), w)
    q = torch.cat((w, axis), dim=-1)
    return q / q.norm(dim=-1, keepdim=True).clamp_min(EPS)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        (
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ),
        dim=-1,
    ).reshape(q.shape[:-1] + (3, 3))  # fmt: skip


def matrix_to_quat(m: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) → unit quaternions with w ≥ 0."""
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    candidates = torch.stack(
        (
            torch.stack(
                (
                    1 + m00 + m11 + m22,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ),
                -1,
            ),
            torch.stack(
                (
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m00 - m11 - m22,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ),
                -1,
            ),
            torch.stack(
                (
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m00 + m11 - m22,
                    m[..., 1, 2] + m[..., 2, 1],
                ),
                -1,
            ),
            torch.stack(
                (
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m00 - m11 + m22,
                ),
                -1,
            ),
        ),
        dim=-2,
    )  # (..., 4, 4): row k is 4·q·q_k, accurate when q_k is the largest component
    best = torch.stack((1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22), -1).argmax(
        -1
    )
    q = torch.gather(candidates, -2, best[..., None, None].expand(best.shape + (1, 4))).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(EPS)
    return torch.where(q[..., :1] < 0, -q, q)


def matrix_to_rot6d(m: torch.Tensor) -> torch.Tensor:
    """Continuous 6D rotation: the first two columns of the matrix, [R[:, 0], R[:, 1]]."""
    return torch.cat((m[..., :, 0], m[..., :, 1]), dim=-1)


def rot6d_to_matrix(r: torch.Tensor) -> torch.Tensor:
    """Gram–Schmidt back to a rotation matrix (..., 3, 3)."""
    a = r[..., :3] / r[..., :3].norm(dim=-1, keepdim=True).clamp_min(EPS)
    b = r[..., 3:] - (a * r[..., 3:]).sum(-1, keepdim=True) * a
    b = b / b.norm(dim=-1, keepdim=True).clamp_min(EPS)
    return torch.stack((a, b, torch.cross(a, b, dim=-1)), dim=-1)


def quat_slerp(a: torch.Tensor, b: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Spherical interpolation along the short arc; t broadcasts against (..., 1)."""
    dot = (a * b).sum(-1, keepdim=True)
    b = torch.where(dot < 0, -b, b)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin = torch.sin(theta)
    linear = sin < 1e-6
    wa = torch.where(linear, 1 - t, torch.sin((1 - t) * theta) / sin.clamp_min(1e-12))
    wb = torch.where(linear, t, torch.sin(t * theta) / sin.clamp_min(1e-12))
    q = wa * a + wb * b
    return q / q.norm(dim=-1, keepdim=True).clamp_min(EPS)


def yaw_quat(angle: torch.Tensor) -> torch.Tensor:
    """Rotation by `angle` (radians) about +Y."""
    half = angle / 2
    zeros = torch.zeros_like(half)
    return torch.stack((torch.cos(half), zeros, torch.sin(half), zeros), dim=-1)


def forward_kinematics(local_quats: torch.Tensor, offsets: torch.Tensor, root_position: torch.Tensor) -> torch.Tensor:
    """World joint positions (..., 22, 3) from local rotations (..., 22, 4), rest offsets (..., 22, 3)
    (broadcast) and the root position (..., 3). Joint 0's local rotation is its world rotation. One step per
    depth level: the joints of a level only need their parents' world rotation and position."""
    offsets = offsets.expand(local_quats.shape[:-2] + offsets.shape[-2:])
    rot, pos = local_quats[..., :1, :], root_position[..., None, :]  # world rotations, positions of one level
    level_positions = [pos]
    for joints, parents in _LEVELS:
        parent_rot = rot[..., parents, :]
        pos = pos[..., parents, :] + quat_rotate(parent_rot, offsets[..., joints, :])
        rot = quat_mul(parent_rot, local_quats[..., joints, :])
        level_positions.append(pos)
    return torch.cat(level_positions, dim=-2)  # canonical joints are numbered level by level


def _kabsch(rest: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) that best map rest directions (..., C, 3) onto target directions."""
    h = rest.transpose(-1, -2) @ target  # (..., 3, 3) = Σ r dᵀ
    u, _, vt = torch.linalg.svd(h)
    d = torch.det(vt.transpose(-1, -2) @ u.transpose(-1, -2))
    fix = torch.ones(d.shape + (3,), dtype=h.dtype, device=h.device)
    fix[..., 2] = torch.sign(d) + (d == 0)
    return vt.transpose(-1, -2) @ torch.diag_embed(fix) @ u.transpose(-1, -2)


def solve_rotations(positions: torch.Tensor, offsets: torch.Tensor) -> torch.Tensor:
    """Local joint rotations (..., 22, 4) whose forward kinematics with `offsets` reproduce `positions`
    (..., 22, 3) as closely as a rigid rig can.

    Single-child joints: the minimal swing from the rest bone direction to the frame's bone direction,
    applied on top of the parent's rotation, so twist is inherited and continuous over time. Joints with
    several children (pelvis, spine3): the best-fitting rotation of all child directions (Kabsch), which needs
    no parent, so both are solved first in one batch. Leaves keep their parent's orientation (identity local
    rotation). The single-child joints are then solved one depth level at a time.
    """
    offsets = offsets.to(positions).expand(positions.shape[:-2] + (NUM_JOINTS, 3))
    rest_dir = offsets / offsets.norm(dim=-1, keepdim=True).clamp_min(EPS)
    world = positions.new_empty(positions.shape[:-2] + (NUM_JOINTS, 4))
    rest = torch.stack([rest_dir[..., c, :] for c in _KABSCH_CHILDREN], dim=-3)  # (..., 2, 3, 3)
    target = torch.stack([positions[..., c, :] - positions[..., j : j + 1, :] for j, c in _KABSCH], dim=-3)
    target = target / target.norm(dim=-1, keepdim=True).clamp_min(EPS)
    for j, q in zip(_KABSCH_JOINTS, matrix_to_quat(_kabsch(rest, target)).unbind(-2), strict=True):
        world[..., j, :] = q
    for joints, children, parents in _SWING_LEVELS:
        parent_rot = world[..., parents, :].clone()  # a copy: autograd keeps it while `world` is written on
        bone = positions[..., children, :] - positions[..., joints, :]
        swing = quat_between(quat_rotate(parent_rot, rest_dir[..., children, :]), bone)
        world[..., joints, :] = quat_mul(swing, parent_rot)
    for leaves, parents in _LEAF_RUNS:
        world[..., leaves, :] = world[..., parents, :]
    local = quat_mul(quat_conj(world[..., _PARENT_OR_SELF, :]), world)
    local[..., 0, :] = world[..., 0, :]
    return local / local.norm(dim=-1, keepdim=True)


def bone_vectors(positions: torch.Tensor) -> torch.Tensor:
    """(..., 22, 3) vector parent → joint for every joint (zero for the root)."""
    vec = positions - positions[..., [0] + list(PARENTS[1:]), :]
    return vec


def _ancestor_matrix() -> torch.Tensor:
    """(22, 22) A[j, k] = 1 when bone k lies on the path root → j, so positions = root + A @ bones."""
    a = torch.zeros(NUM_JOINTS, NUM_JOINTS)
    for j in range(1, NUM_JOINTS):
        k = j
        while k > 0:
            a[j, k] = 1.0
            k = PARENTS[k]
    return a


ANCESTORS = _ancestor_matrix()


def rebuild_from_directions(
    directions: torch.Tensor, lengths: torch.Tensor, root_position: torch.Tensor
) -> torch.Tensor:
    """Positions (..., 22, 3) from unit bone directions (..., 22, 3), bone lengths (..., 22) and the root
    position (..., 3): every joint is the root plus the bones on its path, one matrix product for all
    joints (the core of MRO and of re-posing a motion on another skeleton)."""
    bones = directions * lengths[..., None]
    return root_position[..., None, :] + ANCESTORS.to(bones) @ bones


def leg_length(lengths: torch.Tensor) -> torch.Tensor:
    """(...,) hip-to-ankle chain length averaged over both legs, from bone lengths (..., 22)."""
    return (lengths[..., 4] + lengths[..., 7] + lengths[..., 5] + lengths[..., 8]) / 2


def repose(positions: torch.Tensor, source_lengths: torch.Tensor, target_lengths: torch.Tensor) -> torch.Tensor:
    """The motion (..., T, 22, 3) on another skeleton (bone lengths (..., 22)): every bone keeps its
    direction per frame and takes its new length, rebuilt from the root; the root trajectory scales by the
    leg-length ratio; the floor is re-set to the lowest joint of the clip."""
    ratio = (leg_length(target_lengths) / leg_length(source_lengths))[..., None, None]
    bones = bone_vectors(positions)
    directions = bones / bones.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    out = rebuild_from_directions(directions, target_lengths[..., None, :].to(positions), positions[..., 0, :] * ratio)
    floor = out[..., 1].amin(dim=(-1, -2), keepdim=True)
    return out - torch.cat((torch.zeros_like(floor), floor, torch.zeros_like(floor)), -1)[..., None, :]
