"""Feet and floor after MRO: keeping the decoder's floor contact, and pinning planted feet with leg IK.

Floor contact. MRO rebuilds every frame from the predicted root with the requested bone lengths. The decoder's
root height and leg lengths err together (the bundled SR-VAE on `test` windows decoded to other skeletons:
root 4 cm too high, thighs 1–2 cm too long, so the predicted feet still touch the floor); once MRO gives the
legs their true lengths, the feet float, by 2 cm on average with a spread of 12 cm from clip to clip.
`keep_floor_contact` shifts each clip vertically by the median gap between its lowest foot joint before and
after MRO, so the feet meet the floor where the decoder had them.
One shift per clip adds no jitter and keeps bone lengths exact.

Foot pinning (on in the service): hold each planted foot still on the floor by moving only the legs.

The SR-VAE decodes the root's path and, separately, the joints relative to it, plus a contact label for each
foot joint (feature channel 20 on ankles and toes, 1 = the joint is planted during the step t → t+1). The
small bundled decoder's stance feet keep sliding at 0.5–1 m/s (its locomotion skates in ~90 % of frames, the
real clips' in 11–28 %). `pin_feet` trusts the contact label: in each contact run an ankle or toe is held at
the run's mean position in the floor plane, easing in and out over `PIN_BLEND_FRAMES` (smoothstep); the
held path is smoothed (`PIN_SMOOTH_FRAMES`, a Gaussian) and the leg reaches it by two-bone IK from the hip,
with the knee bent in its old plane and the foot turned to its toe. The root and everything above the hips
keep their path, so locomotion keeps its travel, and every bone keeps its length (MRO's guarantee).

A contact label on a foot higher than `max_height` is ignored: a planted foot is on the floor. An earlier
version shifted the whole body instead; it cut skating only to 0.58 on locomotion and, by stopping the body,
turned walks into standing motions for the evaluator.
"""

from __future__ import annotations

import torch

from .features import CONTACT
from .skeleton import FOOT_JOINTS, JOINT_INDEX

CONTACT_PROBABILITY = 0.5  # the decoded contact channel estimates P(planted): its loss is a squared error
MAX_PLANTED_HEIGHT_M = 0.15  # a foot joint above this height is never treated as planted


def smooth_in_time(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """x (..., T, C) filtered along T by a Gaussian of `sigma` frames; sigma 0: unchanged. The ends are
    extended by point reflection (2·x_end − mirrored x), which keeps a steady drift going: a foot held to
    the clip's end stays held."""
    radius = min(int(3 * sigma + 0.5), x.shape[-2] - 1)
    if sigma <= 0 or radius < 1:
        return x
    head = 2 * x[..., :1, :] - x[..., 1 : radius + 1, :].flip(-2)
    tail = 2 * x[..., -1:, :] - x[..., -radius - 1 : -1, :].flip(-2)
    extended = torch.cat((head, x, tail), dim=-2)  # (..., T + 2r, C)
    taps = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-0.5 * (taps / sigma) ** 2)
    kernel = (kernel / kernel.sum()).repeat(x.shape[-1], 1, 1)  # (C, 1, 2r + 1), one filter per channel
    flat = extended.reshape(-1, *extended.shape[-2:]).transpose(1, 2)  # (N, C, T + 2r)
    out = torch.nn.functional.conv1d(flat, kernel, groups=x.shape[-1])  # (N, C, T)
    return out.transpose(1, 2).reshape(x.shape)


def keep_floor_contact(restored: torch.Tensor, predicted: torch.Tensor) -> torch.Tensor:
    """restored (..., T, 22, 3) after MRO, predicted (..., T, 22, 3) the decoder's positions before it →
    restored shifted vertically, one offset per clip: the median over frames of (lowest predicted foot joint −
    lowest restored foot joint). All T frames must be real (crop padding first)."""
    feet = list(FOOT_JOINTS)
    gap = predicted[..., feet, 1].amin(dim=-1) - restored[..., feet, 1].amin(dim=-1)  # (..., T)
    lift = gap.median(dim=-1).values  # (...,)
    shift = torch.zeros(restored.shape[:-3] + (1, 1, 3), dtype=restored.dtype, device=restored.device)
    shift[..., 1] = lift[..., None, None]
    return restored + shift


# ---- foot pinning: planted feet held by two-bone leg IK (the root keeps its path) ----

LEGS = tuple(tuple(JOINT_INDEX[f"{side}_{j}"] for j in ("hip", "knee", "ankle", "foot")) for side in ("left", "right"))
# Chosen on 96 generated `train` clips of the bundled model (runs of 2026-12-16; skating / jitter m/s³ / action
# accuracy): no pinning 0.249 / 44.5 / 0.812; blend 3 σ 1: 0.058 / 55.7 / 0.802; blend 5 σ 2: 0.039 / 53.3 /
# 0.844; blend 5 σ 3: 0.044 / 51.3 / 0.823 (runs held the median; the mean, as now, gave 0.039 / 53.4 / 0.823).
# A longer blend holds the feet longer, a wider σ adds less jerk.
PIN_BLEND_FRAMES = 5  # frames over which a pin eases in before a contact and out after it
PIN_SMOOTH_FRAMES = 2.0  # σ of the Gaussian on the held paths


def _pinned_paths(joints: torch.Tensor, planted: torch.Tensor, blend: int) -> torch.Tensor:
    """joints (T, J, 3), planted (T, J) bool → the same paths, each held in the floor plane at the mean of its
    contact run inside a run and eased (smoothstep) to its own path over `blend` frames outside; heights kept."""
    frames = joints.shape[0]
    t = torch.arange(frames)[:, None].expand(planted.shape)  # (T, J)
    last = torch.where(planted, t, -frames).cummax(dim=0).values  # last planted frame ≤ t (far away if none)
    following = torch.where(planted, t, 2 * frames).flip(0).cummin(dim=0).values.flip(0)  # first planted ≥ t
    nearest = torch.where(t - last <= following - t, last, following).clamp(0, frames - 1)  # (T, J)
    distance = torch.minimum(t - last, following - t)
    ramp = torch.clamp(1 - distance / (blend + 1), min=0)
    weight = (ramp * ramp * (3 - 2 * ramp)).to(joints)[..., None]  # (T, J, 1); smoothstep: no velocity jump
    starts = planted & ~torch.cat((torch.zeros_like(planted[:1]), planted[:-1]))  # first frame of each run
    run = torch.cumsum(starts, dim=0) - 1  # (T, J) index of the run so far, per joint
    runs = int(run.max()) + 1 if planted.any() else 1
    first_slot = runs * torch.arange(planted.shape[1])  # (J,) slots of joint j: first_slot[j] + run
    slot = (run + first_slot)[planted]  # (P,) one slot per (joint, run)
    sums = torch.zeros(runs * planted.shape[1], 2, dtype=joints.dtype).index_add_(0, slot, joints[..., [0, 2]][planted])
    counts = torch.zeros(runs * planted.shape[1], dtype=joints.dtype).index_add_(
        0, slot, torch.ones_like(slot, dtype=joints.dtype)
    )
    anchors = sums / counts.clamp_min(1)[:, None]
    source = run.gather(0, nearest) + first_slot  # (T, J) slot of the nearest run
    out = joints.clone()
    out[..., [0, 2]] = weight * anchors[source] + (1 - weight) * joints[..., [0, 2]]
    return out


def _two_bone_ik(hip: torch.Tensor, knee: torch.Tensor, ankle: torch.Tensor, target: torch.Tensor,
                 thigh: torch.Tensor, shin: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """New (knee, ankle), each (..., 3), with the hip fixed, the ankle as close to `target` as the leg reaches,
    both bone lengths exact and the knee bent in the plane of its old bend. thigh, shin: (..., 1) lengths."""
    reach = target - hip
    u = reach / reach.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    d = torch.maximum(
        torch.minimum(reach.norm(dim=-1, keepdim=True), (thigh + shin) * (1 - 1e-6)), (thigh - shin).abs() + 1e-6
    )
    old = knee - hip
    old_axis = (ankle - hip) / (ankle - hip).norm(dim=-1, keepdim=True).clamp_min(1e-9)
    bend = old - (old * old_axis).sum(-1, keepdim=True) * old_axis  # the knee's offset from the old hip–ankle line
    bend = bend - (bend * u).sum(-1, keepdim=True) * u
    forward = torch.tensor([0.0, 0.0, 1.0], dtype=hip.dtype).expand_as(bend)
    forward = forward - (forward * u).sum(-1, keepdim=True) * u
    bend = torch.where(bend.norm(dim=-1, keepdim=True) > 1e-6, bend, forward)
    bend = bend / bend.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    along = (thigh**2 - shin**2 + d**2) / (2 * d)
    out = (thigh**2 - along**2).clamp_min(0).sqrt()
    return hip + u * along + bend * out, hip + u * d


def pin_feet(positions: torch.Tensor, features: torch.Tensor, lengths: torch.Tensor,
             max_height: float = MAX_PLANTED_HEIGHT_M, blend: int = PIN_BLEND_FRAMES,
             smooth: float = PIN_SMOOTH_FRAMES) -> torch.Tensor:  # fmt: skip
    """positions (T, 22, 3) of one clip after MRO, features (T, 22, 21) its denormalised decoder features,
    lengths (22,) → positions with each planted ankle and toe held in place in the floor plane, by moving only
    the legs: two-bone IK from the hip to the ankle, then the foot turned to its toe. The root and everything
    above the hips keep their path, and every bone keeps its length.

    A joint is planted where the decoder's contact label says so (> CONTACT_PROBABILITY) and it is below
    `max_height`; it is held at the mean of each contact run, easing in and out over `blend` frames, and
    the held path is smoothed by a Gaussian of σ = `smooth` frames."""
    contact = features[:, :, CONTACT.start] > CONTACT_PROBABILITY
    low = positions[:, :, 1] < max_height
    lengths = torch.as_tensor(lengths, dtype=positions.dtype)
    hip, knee, ankle, toe = (list(j) for j in zip(*LEGS))  # joint lists, one entry per leg
    planted = contact & low
    ankle_target = _pinned_paths(positions[:, ankle], planted[:, ankle], blend)  # (T, 2, 3)
    ankle_target = smooth_in_time(ankle_target.reshape(len(positions), -1), smooth).view(ankle_target.shape)
    new_knee, new_ankle = _two_bone_ik(positions[:, hip], positions[:, knee], positions[:, ankle], ankle_target,
                                       lengths[knee][:, None], lengths[ankle][:, None])  # fmt: skip
    toe_target = _pinned_paths(positions[:, toe] + new_ankle - positions[:, ankle], planted[:, toe], blend)
    foot = toe_target - new_ankle
    new_toe = new_ankle + lengths[toe][:, None] * foot / foot.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    held = (planted[:, ankle] | planted[:, toe]).any(dim=0)  # (2,) legs with anything to hold
    out = positions.clone()
    for leg in held.nonzero()[:, 0].tolist():  # a leg with nothing to hold stays exactly as it is
        out[:, knee[leg]], out[:, ankle[leg]], out[:, toe[leg]] = new_knee[:, leg], new_ankle[:, leg], new_toe[:, leg]
    return out
