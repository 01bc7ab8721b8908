"""Feet and floor after MRO: keeping the decoder's floor contact (on by default) and foot locking (optional).

Floor contact. MRO rebuilds every frame from the predicted root with the requested bone lengths. The decoder's
root height and leg lengths err together (the bundled SR-VAE on `test` windows decoded to other skeletons:
root 4 cm too high, thighs 1–2 cm too long, so the predicted feet still touch the floor); once MRO gives the
legs their true lengths, the feet float, by 2 cm on average with a spread of 12 cm from clip to clip.
`keep_floor_contact` shifts each clip vertically by the median gap between its lowest foot joint before and
after MRO, so the feet meet the floor where the decoder had them.
One shift per clip adds no jitter and keeps bone lengths exact.

Foot locking: remove the horizontal foot sliding that the decoder's root trajectory leaves, after MRO.

The SR-VAE predicts the root velocity and, separately, a contact label for each foot joint (feature channel
20 on ankles and toes, 1 = the joint is planted during the step t → t+1). Where the two disagree, a planted
foot slides. Foot locking trusts the contact label: in every step where a foot is planted, the whole body
is shifted horizontally by the opposite of that foot's horizontal displacement, so the foot stays put; the
shifts accumulate along the clip. If several feet are planted, the one that moved least is held (the others
follow as well as the pose allows); in flight steps nothing changes. The accumulated shift is then smoothed in
time (`LOCK_SMOOTH_FRAMES`): unsmoothed, it jumps where a lock starts or ends, which shows as jerk.

Only a per-frame translation in the floor plane is added, so pose, bone lengths (MRO's guarantee) and height
are untouched. A contact label on a foot higher than `max_height` is ignored: a planted foot is on the floor.
"""

from __future__ import annotations

import torch

from .features import CONTACT
from .skeleton import FOOT_JOINTS

CONTACT_PROBABILITY = 0.5  # the decoded contact channel estimates P(planted): its loss is a squared error
MAX_PLANTED_HEIGHT_M = 0.15  # a foot joint above this height is never treated as planted
# σ (frames) of the Gaussian on the locking shift. On 64 generated `test` clips of the bundled model: no locking
# skating 0.157 / jitter 40.9 m/s³; raw locking 0.087 / 62.2; σ 1: 0.093 / 44.8; σ 2: 0.098 / 41.7; σ 3: 0.102 / 41.1
LOCK_SMOOTH_FRAMES = 2.0


def smooth_in_time(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """x (..., T, C) filtered along T by a Gaussian of `sigma` frames; sigma 0: unchanged. The ends are
    extended by point reflection (2·x_end − mirrored x), which keeps a steady drift going: a lock held to the
    clip's end stays held."""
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


def lock_feet(
    positions: torch.Tensor,
    features: torch.Tensor,
    max_height: float = MAX_PLANTED_HEIGHT_M,
    smooth: float = LOCK_SMOOTH_FRAMES,
) -> torch.Tensor:
    """positions (..., T, 22, 3) metres (y up, floor at 0), features (..., T, 22, 21) denormalised decoder
    features of the same frames → positions with the planted feet held in place (same shape). smooth: σ in
    frames of a Gaussian on the body's shift (0: none); the raw shift jumps where locks start and end."""
    feet = positions[..., list(FOOT_JOINTS), :]  # (..., T, F, 3)
    contact = features[..., list(FOOT_JOINTS), CONTACT.start] > CONTACT_PROBABILITY  # (..., T, F)
    low = feet[..., 1] < max_height
    planted = contact[..., :-1, :] & low[..., :-1, :] & low[..., 1:, :]  # (..., T−1, F): during step t → t+1
    step = feet[..., 1:, :, :] - feet[..., :-1, :, :]  # (..., T−1, F, 3)
    slide = step[..., [0, 2]]  # (..., T−1, F, 2) horizontal
    speed = slide.norm(dim=-1).masked_fill(~planted, float("inf"))
    held = speed.argmin(dim=-1, keepdim=True)  # (..., T−1, 1): the planted foot that moved least
    correction = torch.gather(slide, -2, held[..., None].expand(*held.shape, 2)).squeeze(-2)  # (..., T−1, 2)
    correction = correction * planted.any(dim=-1, keepdim=True).to(correction)
    offset = -torch.cumsum(correction, dim=-2)  # (..., T−1, 2): shift of frames 1..T−1
    shift = torch.zeros_like(positions[..., :, 0, :])  # (..., T, 3)
    shift[..., 1:, 0], shift[..., 1:, 2] = offset[..., 0], offset[..., 1]
    return positions + smooth_in_time(shift, smooth)[..., None, :]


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
