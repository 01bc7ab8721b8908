"""The served restoration: decoded features → joint positions on exactly the requested skeleton.

What the service does after the SR-VAE decoder, for the pipeline's "restore" stage and Table 1's served row
alike (`restore`), on a batch of clips padded in time, in five steps:

1. MRO with rotation-based directions (`mixed_mro`). MRO (paper Algorithm 1, `mro.motion_restoration`) on the
   positions recovered from the features, except that the bones of the torso and the two girdles
   (`ROTATION_DIRECTION_BONES`) take their directions from the decoded rotations; MRO again makes every length
   exact. A measured departure from the paper (see `ROTATION_DIRECTION_BONES`).
2. Floor contact (`keep_floor_contact`). The decoder's root height and leg lengths err together (the bundled
   SR-VAE on `test` windows decoded to other skeletons: root 4 cm too high, thighs 1–2 cm too long, so the
   predicted feet still touch the floor); once MRO gives the legs their true lengths, the feet float, by 2 cm on
   average with a spread of 12 cm from clip to clip. Each clip is shifted vertically by the median gap between
   its lowest foot joint before and after MRO: one shift per clip adds no jitter and keeps lengths exact.
3. Foot pinning (`pin_feet`, RestorationOptions.foot_pinning): planted feet held still by moving only the legs.
   The SR-VAE decodes a contact label for each foot joint (feature channel 20 on ankles and toes, 1 = planted
   during the step t → t+1). The small bundled decoder's stance feet keep sliding at 0.5–1 m/s (its locomotion
   skates in ~90 % of frames, the real clips' in 11–28 %). In each contact run an ankle or toe is held at the
   run's mean position in the floor plane, easing in and out over `PIN_BLEND_FRAMES` (smoothstep); the held path
   is smoothed (`PIN_SMOOTH_FRAMES`, a Gaussian) and the leg reaches it by two-bone IK from the hip, with the
   knee bent in its old plane and the foot turned to its toe. The root and everything above the hips keep their
   path, so locomotion keeps its travel, and every bone keeps its length. A contact label on a foot higher than
   `MAX_PLANTED_HEIGHT_M` is ignored. An earlier version shifted the whole body instead; it cut skating only to
   0.58 on locomotion and, by stopping the body, turned walks into standing motions for the evaluator.
4. Feet on the floor (`ground_feet`, with foot pinning; issue 23). After steps 2–3 the decoder's own foot heights
   remain: on the bundled model's walks the stance feet floated (stance height p95 6.5 cm) and the toes dipped
   up to 4.3 cm under the floor; its runs never touched it (p95 9.9 cm). The body is lowered once per clip
   (`BODY_QUANTILE` of its stance heights: a leg bends to lift a foot but cannot stretch to lower it), each foot
   in stance by `metrics.floor_contact`'s measure (its lowest joint slower than STANCE_SPEED_M_S) is put on the
   floor by its leg, and every moving or raised foot is kept at its own height, never under the floor (two-bone
   IK from the hip; the toe turned up about the ankle where it would go under). Moving feet keep their paths, so
   skating barely moves. Measured on the bundled model (`omniskel eval feet --seeds 4`, 64 walks and 64 runs on
   the presets and 3 random skeletons, before → after): stance height p95 walk 6.54 → 0.91 cm, run 9.88 → 0.03
   cm; deepest foot joint under the floor (worst clip) walk 4.3 → 0.0, run 2.6 → 0.0 cm; skating walk 0.258 →
   0.274, run 0.015 → 0.024; jitter walk 70 → 100, run 112 → 154 m/s³ (the real walks': 94, runs': 261); action
   accuracy walk 0.86 → 1.00, run 1.00 → 1.00. On 128 Bandai `test` captions at their lengths (as `eval t2m`
   samples them): skating 0.066 → 0.070, jitter 46.5 → 58.7 m/s³, action accuracy 0.969 → 0.992. It left each
   foot of a run planted only 0.082 of the time (0.007 before; the real Bandai runs 0.24): the decoded run's feet
   glide, and this step only moves them vertically (step 5 plants them). Lowering the body by the median instead
   of BODY_QUANTILE left walks at p95 3.1 cm (stance legs cannot stretch); pulling pinned feet down along their
   eased contact runs, or the whole body to the stance median without keeping the moving feet, raised locomotion
   skating to 0.34–0.55.
5. Strides planted (`plant_strides`, with foot pinning; issue 23). The decoder's contact label rarely fires in
   runs, so step 3 holds nothing there: the feet slow down once a stride (to 1–2 m/s, 10–15 cm up) but never
   stop. The stance is taken from the foot's own motion instead: at the slowest frame of its lowest joint within
   ±STRIDE_WINDOW_FRAMES (lower than MAX_PLANTED_HEIGHT_M, and not where the foot already stands planted, so
   walks' pinned stances stay as they are), the foot is held at that pose lowered onto the floor for up to
   STRIDE_HOLD_FRAMES frames either side, as long as its leg reaches it with the knee short of straight
   (MAX_REACH), eased to and from its own path (the vertical ease shorter, so it does not come down moving), by
   two-bone IK from the hip as in step 3. Held feet really stand still: floor_contact measures them. Measured on
   the bundled model (`omniskel eval feet --seeds 4`, before → after): each foot of a run planted 0.082 → 0.307 of
   the time (worst clip 0.00 → 0.18; real runs: Bandai 0.24, HDM05 0.18); stance height p95 walk 0.91 → 0.81,
   run 0.03 → 0.04 cm; nothing under the floor; skating walk 0.274 → 0.290 (real 0.292), run 0.024 → 0.127 (real
   0.103); jitter walk 100 → 104, run 154 → 204 m/s³ (real 94, 261); action accuracy 1.00 → 1.00 both. Over all
   actions (`--captions 128`: Bandai `test` motions from their captions): skating 0.071 → 0.085 (bar 0.090),
   jitter 60.4 → 68.0 m/s³ (bar 1.2 × the same real clips' 61.1 = 73.3; 1.2 × the whole split's 59.4 = 71.3),
   action accuracy 0.938 → 0.938; on step 4's 128 captions: skating 0.070 → 0.085, jitter 58.7 → 65.4, accuracy
   0.992 → 0.992. Other seeds and skeletons (`--seed 1`): runs planted 0.28. Without smoothing the eased offsets
   the jitter rose to 78 (the constants' comment has the variants).

No temporal filter on the whole body: on an earlier bundle (trained with a velocity term) a σ = 1 frame Gaussian
took the generated jitter to half the real motions' (30.8 against 59.1 m/s³) and lowered R-precision (issue 7).

Every step runs on the whole batch at once with fixed shapes: a clip's real frame count is a mask, never a crop,
and nothing reads a device tensor on the host, so the chain runs on any device without syncs (checked on a fake
CUDA device by tests/test_restoration_fake_cuda.py). Each clip restores exactly as it does alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

from .config import dataclass_from_dict
from .features import CONTACT, ROOT, ROT, canonical_offsets, positions_from_features, recover_root
from .kinematics import ANCESTORS, bone_vectors, matrix_to_quat, quat_conj, quat_mul, quat_rotate, rot6d_to_matrix
from .metrics import SKATING_HEIGHT_M, STANCE_SPEED_M_S, lowest_foot_joints
from .mro import motion_restoration
from .skeleton import BONE_NAMES, FOOT_JOINTS, JOINT_INDEX, JOINT_NAMES, NUM_JOINTS, PARENTS

# These bones take their directions from the decoded rotations, the rest from the decoded positions (MRO). They
# are the short bones of the torso and the two girdles: a few centimetres of position error turns a 5–16 cm bone
# by tens of degrees, and MRO carries that down every limb. On train windows of the bundled SR-VAE (runs of
# 2026-12-16) this kept the action on the asymmetric preset 0.25 → 0.93 and on the child 0.51 → 0.94 at the same
# skating; rotation-based limbs instead slide (skating 0.25 → 0.40).
ROTATION_DIRECTION_BONES = ("left_hip", "right_hip", "spine1", "spine2", "spine3", "neck", "head", "left_collar",
                            "right_collar", "left_shoulder", "right_shoulder")  # fmt: skip


@dataclass(frozen=True)
class RestorationOptions:
    """How the served restoration runs. A bundle may name its own (bundle.json "restoration"; absent: these
    defaults), and the service may replace them (Settings.restoration).

    foot_pinning: hold planted feet still, put the feet on the floor and plant gliding ones with leg IK (steps
        3–5 of the module docstring).
    rotation_weight: each bone's share w of the rotation-based direction, (1 − w)·MRO + w·rotation-based:
        {bone name: w} (bones left out: 0), or one number for every bone; each w in [0, 1].
    """

    foot_pinning: bool = True
    rotation_weight: float | dict[str, float] = field(
        default_factory=lambda: dict.fromkeys(ROTATION_DIRECTION_BONES, 1.0)
    )

    def __post_init__(self) -> None:
        if not isinstance(self.foot_pinning, bool):
            raise ValueError("foot_pinning must be true or false")
        per_bone = isinstance(self.rotation_weight, dict)
        named = self.rotation_weight if per_bone else {"every bone": self.rotation_weight}
        unknown = sorted(set(named) - set(BONE_NAMES)) if per_bone else []
        if unknown:
            raise ValueError(f"unknown bones: {', '.join(unknown)}; bones are: {', '.join(BONE_NAMES)}")
        bad = [f"{bone} {w!r}" for bone, w in named.items() if not _is_share(w)]
        if bad:
            raise ValueError(f"rotation_weight must lie in [0, 1]: {', '.join(bad)}")

    def rotated_bones(self) -> list[int]:
        """The bones (child joint indices) with a rotation weight above 0: those `rotation_bone_vectors` needs."""
        weight = self.rotation_weight
        if not isinstance(weight, dict):
            return list(range(1, NUM_JOINTS)) if weight > 0 else []
        return [JOINT_INDEX[name] for name in BONE_NAMES if weight.get(name, 0) > 0]

    def bone_weights(self) -> torch.Tensor:
        """(22,) rotation weight per bone, indexed by the bone's child joint (entry 0, the root: 0)."""
        if not isinstance(self.rotation_weight, dict):
            return torch.full((NUM_JOINTS,), float(self.rotation_weight))
        return torch.tensor([float(self.rotation_weight.get(name, 0.0)) for name in JOINT_NAMES])


def _is_share(w: Any) -> bool:
    return isinstance(w, (int, float)) and not isinstance(w, bool) and 0 <= w <= 1


def restoration_from_dict(given: dict[str, Any]) -> RestorationOptions:
    """RestorationOptions from any subset of its fields (a bundle's or the settings' JSON; the rest: defaults);
    ValueError naming what is wrong."""
    try:
        return dataclass_from_dict(RestorationOptions, given, "restoration")
    except TypeError as exc:  # not a mapping of fields
        raise ValueError(f"restoration options must be a JSON object of fields: {exc}") from exc


def restore(features: torch.Tensor, lengths: torch.Tensor, frames: list[int],
            options: RestorationOptions = RestorationOptions()) -> torch.Tensor:  # fmt: skip
    """The served restoration of a batch: denormalised decoder features (B, T, 22, 21), each clip padded in time
    (with its last frame), bone lengths (B, 22), each clip's real frame count → positions (B, T, 22, 3) with
    every bone exactly its length. Frames past a clip's real count are padding: crop them."""
    predicted = positions_from_features(features)  # (B, T, 22, 3)
    bones = options.rotated_bones()
    if bones:
        rotation_bones = rotation_bone_vectors(features, lengths, bones)
        positions = mixed_mro(predicted, lengths, rotation_bones, options.bone_weights())
    else:
        positions = mixed_mro(predicted, lengths)
    positions = keep_floor_contact(positions, predicted, frames)
    if options.foot_pinning:
        positions = pin_feet(positions, features, lengths, frames)
        positions = ground_feet(positions, lengths, frames)
        positions = plant_strides(positions, lengths, frames)
    return positions


# ---- 1. MRO with rotation-based directions ----


def rotation_bone_vectors(features: torch.Tensor, lengths: torch.Tensor, bones: list[int]) -> torch.Tensor:
    """The bone vectors of `mro.rotation_restoration` (parent → child, (..., T, 22, 3)) on `bones` (child joint
    indices, RestorationOptions.rotated_bones), zero on the rest. A bone is its parent's world rotation applied
    to its rest offset, so forward kinematics runs over those parents' ancestors only: for the served weights,
    7 of the 22 rotations and no positions."""
    chain = {0}
    for j in bones:
        k = PARENTS[j]
        while k > 0:
            chain.add(k)
            k = PARENTS[k]
    chain = sorted(chain)  # a parent's index is below its child's (skeleton.PARENTS)
    facing, _ = recover_root(features[..., 0, ROOT])  # (..., T, 4)
    local = matrix_to_quat(rot6d_to_matrix(features[..., chain, ROT]))  # (..., T, C, 4)
    world = {0: quat_mul(quat_conj(facing), local[..., 0, :])}  # the root's, stored relative to its facing
    for i, j in enumerate(chain[1:], start=1):
        world[j] = quat_mul(world[PARENTS[j]], local[..., i, :])
    offsets = canonical_offsets(lengths.to(features))[..., None, :, :]  # (..., 1, 22, 3)
    out = features.new_zeros(features.shape[:-1] + (3,))  # (..., T, 22, 3)
    for j in bones:
        out[..., j, :] = quat_rotate(world[PARENTS[j]], offsets[..., j, :].expand(out[..., j, :].shape))
    return out


def mixed_mro(predicted: torch.Tensor, lengths: torch.Tensor, rotation_bones: torch.Tensor | None = None,
              rotation_weight: float | torch.Tensor | None = None) -> torch.Tensor:  # fmt: skip
    """MRO of predicted positions (B, T, 22, 3) with `lengths` (B, 22); with rotation_bones (B, T, 22, 3), the
    rotation-based restoration's bone vectors of the same clips (`rotation_bone_vectors`), and rotation_weight w
    (a number, or (22,) per bone), the bone directions are mixed with them: every bone takes the direction of
    (1 − w)·MRO + w·rotation-based (both have the target lengths, so their bone vectors mix as unit directions),
    then MRO again makes the lengths exact."""
    positions = motion_restoration(predicted, lengths)
    if rotation_weight is None:
        return positions
    if rotation_bones is None:
        raise ValueError("rotation_weight needs the rotation-based bone vectors of the same clips")
    w = torch.as_tensor(rotation_weight, dtype=positions.dtype).to(positions.device)
    w = w[:, None] if w.dim() == 1 else w  # (22, 1) per bone, or a number
    bones = (1 - w) * bone_vectors(positions) + w * rotation_bones  # (B, T, 22, 3)
    return motion_restoration(positions[..., :1, :] + ANCESTORS.to(bones) @ bones, lengths)


# ---- 2. floor contact ----


def keep_floor_contact(
    restored: torch.Tensor, predicted: torch.Tensor, frames: list[int] | None = None
) -> torch.Tensor:
    """restored (..., T, 22, 3) after MRO, predicted (..., T, 22, 3) the decoder's positions before it → restored
    shifted vertically, one offset per clip: the median over its real frames of (lowest predicted foot joint −
    lowest restored foot joint). frames: each clip's real frame count when the batch (B, T, 22, 3) is padded in
    time (None: all T frames are real)."""
    feet = list(FOOT_JOINTS)
    gap = predicted[..., feet, 1].amin(dim=-1) - restored[..., feet, 1].amin(dim=-1)  # (..., T)
    count = torch.full(gap.shape[:-1], gap.shape[-1], device=gap.device)  # (...,) real frames per clip
    if frames is not None:
        count = torch.tensor(frames, device=gap.device)
        padding = torch.arange(gap.shape[-1], device=gap.device) >= count[:, None]  # (B, T)
        gap = gap.masked_fill(padding, torch.inf)  # sorted after every real frame
    # torch.median's lower median, over the real frames only: the ((count − 1) // 2)-th smallest
    lift = gap.sort(dim=-1).values.gather(-1, ((count - 1) // 2)[..., None])[..., 0]  # (...,)
    shift = torch.zeros(restored.shape[:-3] + (1, 1, 3), dtype=restored.dtype, device=restored.device)
    shift[..., 1] = lift[..., None, None]
    return restored + shift


# ---- 3. foot pinning: planted feet held by two-bone leg IK (the root keeps its path) ----

CONTACT_PROBABILITY = 0.5  # the decoded contact channel estimates P(planted): its loss is a squared error
MAX_PLANTED_HEIGHT_M = 0.15  # a foot joint above this height is never treated as planted
LEGS = tuple(tuple(JOINT_INDEX[f"{side}_{j}"] for j in ("hip", "knee", "ankle", "foot")) for side in ("left", "right"))
# Chosen on 96 generated `train` clips of the bundled model (runs of 2026-12-16; skating / jitter m/s³ / action
# accuracy): no pinning 0.249 / 44.5 / 0.812; blend 3 σ 1: 0.058 / 55.7 / 0.802; blend 5 σ 2: 0.039 / 53.3 /
# 0.844; blend 5 σ 3: 0.044 / 51.3 / 0.823 (runs held the median; the mean, as now, gave 0.039 / 53.4 / 0.823).
# A longer blend holds the feet longer, a wider σ adds less jerk.
PIN_BLEND_FRAMES = 5  # frames over which a pin eases in before a contact and out after it
PIN_SMOOTH_FRAMES = 2.0  # σ of the Gaussian on the held paths


def pin_feet(positions: torch.Tensor, features: torch.Tensor, lengths: torch.Tensor, frames: list[int] | None = None,
             max_height: float = MAX_PLANTED_HEIGHT_M, blend: int = PIN_BLEND_FRAMES,
             smooth: float = PIN_SMOOTH_FRAMES) -> torch.Tensor:  # fmt: skip
    """positions (B, T, 22, 3) after MRO, features (B, T, 22, 21) the denormalised decoder features, lengths
    (B, 22), frames: each clip's real frame count (None: all T) → positions with each planted ankle and toe held
    in place in the floor plane, by moving only the legs: two-bone IK from the hip to the ankle, then the foot
    turned to its toe. The root and everything above the hips keep their path; every bone keeps its length.

    A joint is planted in a real frame where the decoder's contact label says so (> CONTACT_PROBABILITY) and it
    is below `max_height`; it is held at the mean of each contact run, easing in and out over `blend` frames, and
    the held path is smoothed by a Gaussian of σ = `smooth` frames."""
    batch, length = positions.shape[:2]
    frames = frames if frames is not None else [length] * batch
    real = torch.arange(length, device=positions.device) < torch.tensor(frames, device=positions.device)[:, None]
    planted = (features[..., CONTACT.start] > CONTACT_PROBABILITY) & (positions[..., 1] < max_height)
    planted = planted & real[..., None]  # (B, T, 22)
    lengths = lengths.to(positions)[:, None, :, None]  # (B, 1, 22, 1)
    hip, knee, ankle, toe = (list(j) for j in zip(*LEGS))  # joint lists, one entry per leg
    ankle_target = _pinned_paths(positions[:, :, ankle], planted[:, :, ankle], blend)  # (B, T, 2, 3)
    ankle_target = smooth_in_time(ankle_target.reshape(batch, length, -1), smooth, frames).view(ankle_target.shape)
    new_knee, new_ankle = _two_bone_ik(positions[:, :, hip], positions[:, :, knee], positions[:, :, ankle],
                                       ankle_target, lengths[:, :, knee], lengths[:, :, ankle])  # fmt: skip
    toe_target = _pinned_paths(positions[:, :, toe] + new_ankle - positions[:, :, ankle], planted[:, :, toe], blend)
    foot = toe_target - new_ankle
    new_toe = new_ankle + lengths[:, :, toe] * foot / foot.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    # a leg with nothing to hold in its clip stays exactly as it is
    held = (planted[:, :, ankle] | planted[:, :, toe]).any(dim=1)  # (B, 2)
    moved = knee + ankle + toe  # (6,) knees, ankles, toes; leg l is every second entry from l
    out = positions.clone()
    out[:, :, moved] = torch.where(held.repeat(1, 3)[:, None, :, None], torch.cat((new_knee, new_ankle, new_toe), 2),
                                   positions[:, :, moved])  # fmt: skip
    return out


def _pinned_paths(joints: torch.Tensor, planted: torch.Tensor, blend: int) -> torch.Tensor:
    """joints (B, T, J, 3), planted (B, T, J) bool → the same paths, each held in the floor plane at the mean of
    its contact run inside a run and eased (smoothstep) to its own path over `blend` frames outside; heights kept.
    Padded frames must not be planted."""
    batch, frames, num = planted.shape
    t = torch.arange(frames, device=planted.device)[:, None].expand(planted.shape)  # (B, T, J)
    last, following = _last_and_next(planted)
    nearest = torch.where(t - last <= following - t, last, following).clamp(0, frames - 1)  # (B, T, J)
    weight = _ease(torch.minimum(t - last, following - t), blend).to(joints)[..., None]  # (B, T, J, 1)
    starts = planted & ~torch.cat((torch.zeros_like(planted[:, :1]), planted[:, :-1]), dim=1)  # a run's first frame
    run = torch.cumsum(starts, dim=1) - 1  # (B, T, J) index of the run so far, per joint; −1 before the first
    runs = (frames + 1) // 2  # the most runs T frames can hold (each run but the last ends before a free frame)
    first_slot = runs * torch.arange(batch * num, device=planted.device).view(batch, 1, num)  # slots of (b, j)
    slot = (run.clamp_min(0) + first_slot).reshape(-1)  # (B·T·J,) every frame's slot; unplanted ones add 0
    mass = planted.to(joints.dtype)  # (B, T, J) 1 where planted: a multiplier instead of a boolean compaction
    sums = joints.new_zeros(batch * num * runs, 2).index_add_(
        0, slot, (joints[..., [0, 2]] * mass[..., None]).view(-1, 2)
    )
    counts = joints.new_zeros(batch * num * runs).index_add_(0, slot, mass.view(-1))
    anchors = sums / counts.clamp_min(1)[:, None]  # (slots, 2) mean xz of each run
    source = run.gather(1, nearest).clamp_min(0) + first_slot  # (B, T, J) slot of the nearest run
    out = joints.clone()
    out[..., [0, 2]] = weight * anchors[source] + (1 - weight) * joints[..., [0, 2]]
    return out


def _last_and_next(marked: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """marked (B, T, ...) bool → for every frame t, the last marked frame ≤ t (−T if none) and the first marked
    frame ≥ t (2T if none), each (B, T, ...)."""
    frames = marked.shape[1]
    t = torch.arange(frames, device=marked.device).view(1, frames, *[1] * (marked.dim() - 2)).expand(marked.shape)
    last = torch.where(marked, t, -frames).cummax(dim=1).values
    following = torch.where(marked, t, 2 * frames).flip(1).cummin(dim=1).values.flip(1)
    return last, following


def _ease(distance: torch.Tensor, blend: int) -> torch.Tensor:
    """Weight 1 at `distance` 0 frames from a hold, easing (smoothstep: no velocity jump) to 0 at blend + 1."""
    ramp = torch.clamp(1 - distance / (blend + 1), min=0)
    return ramp * ramp * (3 - 2 * ramp)


def smooth_in_time(x: torch.Tensor, sigma: float, frames: list[int] | None = None) -> torch.Tensor:
    """x (B, T, C) filtered along T by a Gaussian of `sigma` frames; sigma 0: unchanged. frames: each clip's real
    frame count (None: all T); a clip's ends are extended by point reflection (2·x_end − mirrored x) at its own
    last real frame, which keeps a steady drift going: a foot held to the clip's end stays held. The radius
    (3σ) is capped by the shortest clip."""
    batch, length = x.shape[:2]
    frames = frames if frames is not None else [length] * batch
    radius = min(int(3 * sigma + 0.5), min(frames) - 1)
    if sigma <= 0 or radius < 1:
        return x
    # frame read by each of the T + 2r extended positions s: s itself inside the clip, mirrored outside it
    s = torch.arange(-radius, length + radius, device=x.device)  # (T + 2r,)
    last = torch.tensor(frames, device=x.device)[:, None] - 1  # (B, 1)
    head, tail = s < 0, s > last  # (T + 2r,), (B, T + 2r)
    mirror = torch.where(head, -s, torch.where(tail, 2 * last - s, s)).clamp(0, length - 1)  # (B, T + 2r)
    end = torch.where(head, 0, last).expand(mirror.shape)  # the clip end a position reflects at
    inside = x.gather(1, mirror[..., None].expand(-1, -1, x.shape[-1]))  # (B, T + 2r, C)
    ends = x.gather(1, end[..., None].expand(-1, -1, x.shape[-1]))
    extended = torch.where((head | tail)[..., None], 2 * ends - inside, inside)  # (B, T + 2r, C)
    taps = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    kernel = torch.exp(-0.5 * (taps / sigma) ** 2)
    kernel = (kernel / kernel.sum()).repeat(x.shape[-1], 1, 1)  # (C, 1, 2r + 1), one filter per channel
    out = torch.nn.functional.conv1d(extended.transpose(1, 2), kernel, groups=x.shape[-1])  # (B, C, T)
    return out.transpose(1, 2)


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
    forward = hip.new_tensor([0.0, 0.0, 1.0]).expand_as(bend)
    forward = forward - (forward * u).sum(-1, keepdim=True) * u
    bend = torch.where(bend.norm(dim=-1, keepdim=True) > 1e-6, bend, forward)
    bend = bend / bend.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    along = (thigh**2 - shin**2 + d**2) / (2 * d)
    out = (thigh**2 - along**2).clamp_min(0).sqrt()
    return hip + u * along + bend * out, hip + u * d


# ---- 4. feet on the floor: the body lowered, still feet put on the floor and moving ones kept (leg IK) ----

# A foot's lowest joint goes onto the floor below the first speed (a foot in stance, by floor_contact's measure) and
# keeps its height above the second, linearly between.
STILL_SPEED_M_S = (STANCE_SPEED_M_S, STANCE_SPEED_M_S + 0.1)
GROUNDED_HEIGHT_M = (0.10, MAX_PLANTED_HEIGHT_M)  # ... and only below the first height, never above the second
BODY_QUANTILE = 0.9  # the body is lowered by this quantile of the clip's stance heights (see `ground_feet`)


def ground_feet(positions: torch.Tensor, lengths: torch.Tensor, frames: list[int] | None = None) -> torch.Tensor:
    """positions (B, T, 22, 3) after pinning, lengths (B, 22), frames: each clip's real frame count (None: all T)
    → the body lowered by one offset per clip, then each foot standing still (its lowest joint slower than
    STILL_SPEED_M_S[0], lower than GROUNDED_HEIGHT_M[0] above the lowered floor) put on the floor by its leg, and
    every other foot (moving, or held up) kept at its own height (never under the floor), by two-bone IK from the
    hip; the foot keeps its direction (turned up only where its toe would go under the floor). Every bone keeps
    its length.

    A leg bends easily to lift its foot but can hardly stretch to lower it, so the offset is the BODY_QUANTILE
    quantile of the heights of the clip's stance steps lower than GROUNDED_HEIGHT_M[1]
    (metrics.lowest_foot_joints; a clip that never stands still: of all its steps): the body goes down until most
    stance feet reach the floor, and the legs bend to keep the others and every swinging foot where they were."""
    batch, length = positions.shape[:2]
    count = torch.tensor(frames if frames is not None else [length] * batch, device=positions.device)
    real = torch.arange(length - 1, device=positions.device) < (count - 1)[:, None]  # (B, T−1) real steps
    step_height, step_speed = lowest_foot_joints(positions)  # (B, T−1, 2) per step t → t+1
    stance = (step_speed < STANCE_SPEED_M_S) & (step_height < GROUNDED_HEIGHT_M[1]) & real[..., None]
    counted = torch.where(stance.flatten(1).any(1)[:, None, None], stance, real[..., None].expand_as(stance))
    n = counted.flatten(1).sum(1)  # (B,) steps the offset is taken over
    ordered = step_height.masked_fill(~counted, torch.inf).flatten(1).sort(dim=-1).values  # counted steps first
    offset = ordered.gather(-1, (BODY_QUANTILE * (n - 1)).long().clamp_min(0)[:, None])  # (B, 1)
    offset = torch.where(n[:, None] > 0, offset, torch.zeros_like(offset))[:, :, None]  # (B, 1, 1)
    hip, knee, ankle, toe = (list(j) for j in zip(*LEGS))  # joint lists, one entry per leg
    height = torch.minimum(positions[:, :, ankle, 1], positions[:, :, toe, 1])  # (B, T, 2) the lowest joint's
    # each frame's speed: its own step, the last real frame its step in (padding never counts)
    t = torch.arange(length, device=positions.device)
    into = torch.minimum(t[None, :], (count - 2).clamp_min(0)[:, None]).clamp_max(max(length - 2, 0))  # (B, T)
    speed = step_speed.gather(1, into[..., None].expand(-1, -1, 2)) if length > 1 else torch.zeros_like(height)
    still = ((STILL_SPEED_M_S[1] - speed) / (STILL_SPEED_M_S[1] - STILL_SPEED_M_S[0])).clamp(0, 1)
    low = ((GROUNDED_HEIGHT_M[1] - (height - offset)) / (GROUNDED_HEIGHT_M[1] - GROUNDED_HEIGHT_M[0])).clamp(0, 1)
    grounded = still * low  # (B, T, 2): 1 puts the lowest joint on the floor, 0 keeps it where it was
    rise = (1 - grounded) * height.clamp_min(0) - (height - offset)  # the lowest joint's move after the offset
    lowered = positions - offset[..., None] * positions.new_tensor([0.0, 1.0, 0.0])
    lengths = lengths.to(positions)[:, None, :, None]  # (B, 1, 22, 1)
    target = lowered[:, :, ankle] + rise[..., None] * positions.new_tensor([0.0, 1.0, 0.0])
    new_knee, new_ankle = _two_bone_ik(lowered[:, :, hip], lowered[:, :, knee], lowered[:, :, ankle], target,
                                       lengths[:, :, knee], lengths[:, :, ankle])  # fmt: skip
    foot = _foot_above_floor(lowered[:, :, toe] - lowered[:, :, ankle], new_ankle[..., 1:2], lengths[:, :, toe])
    lowered[:, :, knee + ankle + toe] = torch.cat((new_knee, new_ankle, new_ankle + foot), 2)
    return lowered


def _foot_above_floor(foot: torch.Tensor, ankle_height: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
    """The ankle → toe bone (..., 3) of `length` (..., 1) pointing along `foot`, except where its toe would go
    under the floor (ankle_height (..., 1): the ankle's y): there it is turned up about the ankle, its heading
    kept, until the toe is on the floor (or the bone points straight up, for an ankle more than a foot under)."""
    bone = length * foot / foot.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    rise = torch.minimum(-ankle_height, length)  # the toe's height over the ankle that puts it on the floor
    flat = bone * bone.new_tensor([1.0, 0.0, 1.0])
    level = flat / flat.norm(dim=-1, keepdim=True).clamp_min(1e-9) * (length**2 - rise**2).clamp_min(0).sqrt()
    return torch.where(bone[..., 1:2] < rise, level + rise * bone.new_tensor([0.0, 1.0, 0.0]), bone)


# ---- 5. strides planted: a gliding foot held on the floor at its slowest, by leg IK ----

# Chosen on the bundled model (runs of 2026-12-18; generated runs' planted share on `omniskel eval feet --seeds 4`,
# skating and jitter m/s³ on 128 Bandai `test` captions; the real ones' jitter: 59): with centres within ±3 frames,
# holds of ±2 frames gave a planted share of 0.28, ±3 0.33 (jitter 69), and centres within ±4 0.32 (jitter 67). A
# 3-frame horizontal ease skated more (0.087 against 0.084), a 2-frame vertical one much more (0.104: the foot comes
# down while it still moves). Unsmoothed, the holds took the jitter to 78 (the quintic ease: 81); σ = 1 frame on
# the eased offsets cut it to 69, σ = 1.5 to 74 only (the held frames, kept exact, then differ more from their
# smoothed neighbours). These figures, and MAX_REACH's, are from before two holds of a foot were kept apart
# (`plant_strides`): that took the planted share 0.32 → 0.31, jitter 67.1 → 65.4, skating 0.083 → 0.085.
STRIDE_WINDOW_FRAMES = 4  # a stance centre: the foot's slowest frame within ± this many frames
STRIDE_HOLD_FRAMES = 3  # held on the floor at most this many frames either side of its centre
STRIDE_EASE_FRAMES = (2, 1)  # frames over which a hold eases in and out: horizontally, vertically
STRIDE_SMOOTH_FRAMES = 1.0  # σ of the Gaussian on the eased paths' offsets from the foot's own path
# how far the knee may straighten: a held ankle is at most this share of thigh + shin from the hip, the knee still
# bent by about 23° (equal thigh and shin). With the constants above, 0.95 planted runs 0.28 of the time (jitter
# 65), 0.98 0.32 (67), 1.0 (a straight knee, as the IK clamps) 0.34 (68.5); a running stance keeps its knee bent.
MAX_REACH = 0.98


def plant_strides(positions: torch.Tensor, lengths: torch.Tensor, frames: list[int] | None = None) -> torch.Tensor:
    """positions (B, T, 22, 3) after `ground_feet`, lengths (B, 22), frames: each clip's real frame count (None:
    all T) → each gliding foot held still on the floor around its slowest moments, by two-bone leg IK from the
    hip; the root, everything above the hips and every bone length unchanged.

    Where the decoder's contact label misses a stance (runs: the foot slows down, never stops and never touches
    the floor), the stance is taken from the foot's own motion: a centre is a frame where its lowest joint
    (metrics.lowest_foot_joints) is slowest within ±STRIDE_WINDOW_FRAMES and lower than MAX_PLANTED_HEIGHT_M,
    and the foot is not already planted on every step within ±STRIDE_HOLD_FRAMES (floor_contact's measure; walks'
    long stances stay as pinned). The foot is held at its centre pose lowered onto the floor for up to
    STRIDE_HOLD_FRAMES frames either side, wherever its ankle stays within MAX_REACH of the leg's length from the
    hip, and eased to and from its own path over STRIDE_EASE_FRAMES (the vertical ease shorter: the foot comes
    down and lifts off nearly still, so it does not skate); the eased offsets from its path are smoothed. Two
    holds of a foot leave at least STRIDE_EASE_FRAMES[0] frames between them, so that it never jumps from one
    held point to the next."""
    batch, length = positions.shape[:2]
    count = torch.tensor(frames if frames is not None else [length] * batch, device=positions.device)
    t = torch.arange(length, device=positions.device)
    real = (t < count[:, None])[..., None]  # (B, T, 1)
    height, speed = lowest_foot_joints(positions)  # (B, T−1, 2) per step t → t+1
    # (B, T, 2) frame t's step; a clip's last real frame and its padding have none: never slowest
    speed = torch.cat((speed, speed.new_zeros(batch, 1, 2)), 1).masked_fill(~(t < count[:, None] - 1)[..., None],
                                                                            torch.inf)  # fmt: skip
    height = torch.cat((height, height.new_zeros(batch, 1, 2)), 1)
    planted = ((speed < STANCE_SPEED_M_S) & (height < SKATING_HEIGHT_M)).to(positions)  # floor_contact's measure
    slowest = -torch.nn.functional.max_pool1d(-speed.transpose(1, 2), 2 * STRIDE_WINDOW_FRAMES + 1, 1,
                                              STRIDE_WINDOW_FRAMES).transpose(1, 2)  # fmt: skip
    standing = -torch.nn.functional.max_pool1d(-planted.transpose(1, 2), 2 * STRIDE_HOLD_FRAMES + 1, 1,
                                               STRIDE_HOLD_FRAMES).transpose(1, 2)  # fmt: skip
    centre = (speed <= slowest) & speed.isfinite() & (height < MAX_PLANTED_HEIGHT_M) & (standing < 0.5)  # (B, T, 2)

    hip, knee, ankle, toe = (list(j) for j in zip(*LEGS))  # joint lists, one entry per leg
    foot = torch.stack((positions[:, :, ankle], positions[:, :, toe]), 3)  # (B, T, 2 legs, 2 joints, 3)
    up = positions.new_tensor([0.0, 1.0, 0.0])
    on_floor = foot - foot[..., 1].amin(-1)[..., None, None] * up  # each frame's foot, lowest joint on the floor

    def at(poses: torch.Tensor, frame: torch.Tensor) -> torch.Tensor:  # poses (B, T, 2, 2, 3) at frames (B, T, 2)
        return poses.gather(1, frame.clamp(0, length - 1)[..., None, None].expand(-1, -1, -1, 2, 3))

    last, following = _last_and_next(centre)
    nearest = torch.where(t[:, None] - last <= following - t[:, None], last, following)  # (B, T, 2)
    anchor = at(on_floor, nearest)  # (B, T, 2, 2, 3) the pose of each frame's nearest centre
    legs = lengths.to(positions)[:, None, :, None]  # (B, 1, 22, 1)
    reach = (anchor[..., 0, :] - positions[:, :, hip]).norm(dim=-1) / (legs[:, :, knee] + legs[:, :, ankle])[..., 0]
    found = (nearest >= 0) & (nearest < length)  # a centre exists on that side (not _last_and_next's far mark)
    near = (t[:, None] - nearest).abs()
    other = torch.where(nearest == last, following - t[:, None], t[:, None] - last)  # the other side's centre
    apart = centre | (other - near > STRIDE_EASE_FRAMES[0])  # ≥ STRIDE_EASE_FRAMES[0] free frames between holds
    held = found & (near <= STRIDE_HOLD_FRAMES) & apart & (reach <= MAX_REACH) & real  # (B, T, 2)

    # eased in and out of the holds on either side: first towards the previous hold's pose, then the next one's
    last, following = _last_and_next(held)
    axes = torch.tensor([STRIDE_EASE_FRAMES[0], STRIDE_EASE_FRAMES[1], STRIDE_EASE_FRAMES[0]], device=t.device)
    after = _ease((t[:, None] - last)[..., None, None], axes) * (last >= 0)[..., None, None]  # (B, T, 2, 1, 3)
    before = _ease((following - t[:, None])[..., None, None], axes) * (following < length)[..., None, None]
    after, before = after.to(positions), before.to(positions)
    target = foot + after * (at(anchor, last) - foot)
    target = target + before * (at(anchor, following) - target)
    offset = smooth_in_time((target - foot).flatten(2), STRIDE_SMOOTH_FRAMES, frames).view(foot.shape)
    target = torch.where(held[..., None, None], anchor, foot + offset)
    target = torch.cat((target[..., :1], target[..., 1:2].clamp_min(0), target[..., 2:]), -1)  # never under

    new_knee, new_ankle = _two_bone_ik(positions[:, :, hip], positions[:, :, knee], positions[:, :, ankle],
                                       target[..., 0, :], legs[:, :, knee], legs[:, :, ankle])  # fmt: skip
    new_foot = _foot_above_floor(target[..., 1, :] - new_ankle, new_ankle[..., 1:2], legs[:, :, toe])
    moved = knee + ankle + toe  # (6,) knees, ankles, toes; leg l is every second entry from l
    out = positions.clone()
    out[:, :, moved] = torch.where(
        held.any(1).repeat(1, 3)[:, None, :, None],
        torch.cat((new_knee, new_ankle, new_ankle + new_foot), 2),
        positions[:, :, moved],
    )
    return out
