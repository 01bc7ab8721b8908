"""The SR-VAE's validation metrics on a fixed sample of paired windows: the training job logs them every
`val_every` steps, and `omniskel eval vae` reports them beside Table 1."""

from __future__ import annotations

import math

import numpy as np
import torch

from ..dataset.loader import SkeleMotion
from ..dataset.pairs import pair_tensors, retarget_batch
from ..features import ROOT, Normalizer, bone_lengths_of, positions_from_features
from ..metrics import foot_skating_ratio
from ..mro import motion_restoration
from ..sr_vae import SRVAE

EVAL_SEED = 20250101  # the fixed validation sample


def extra_turn(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
    """(B,) 1.0 where the decoded heading turns more than half a turn further than the target's over the
    window (a spin the target does not have), from denormalised features (B, T, J, 21)."""
    turned = lambda f: 2 * f[..., 0, ROOT.start].abs().sum(-1)  # noqa: E731  the channel holds half the yaw change
    return (turned(pred) - turned(true) > math.pi).float()


@torch.no_grad()
def vae_validation(model: SRVAE, normalizer: Normalizer, ds: SkeleMotion, n_batches: int, batch_size: int, window: int,
             device: torch.device, seed: int = EVAL_SEED, target_lengths: np.ndarray | None = None) -> dict[str, float]:  # fmt: skip
    """Cross-skeleton reconstruction metrics on a fixed sample of `ds`: encode on S_in, decode to S_tgt (the
    motion's other dataset skeleton, or the skeleton of `target_lengths` for every sample)."""
    was_training = model.training
    model.eval()
    rng = np.random.default_rng(seed)
    sums: dict[str, float] = {}
    used = [torch.zeros(model.config.num_codes, dtype=torch.bool, device=device) for _ in model.quantizer.layers]
    same_hits = same_total = diff_hits = diff_total = 0.0
    for _ in range(n_batches):
        batch = ds.sample_pairs(batch_size, window, rng)
        if target_lengths is not None:
            batch = retarget_batch(batch, target_lengths)
        x = pair_tensors(batch, normalizer, device)
        idx_in = model.encode(x.motion_in, x.skel_in)  # (B, N, Q)
        pred = model.decode(idx_in, x.skel_tgt)
        true_pos = positions_from_features(normalizer.denormalize(x.target))  # (B, W, 22, 3)
        pred_pos = positions_from_features(normalizer.denormalize(pred))
        mro_pos = motion_restoration(pred_pos, x.lengths_tgt)
        lengths = x.lengths_tgt[:, None, 1:]
        root = lambda p: p - p[..., :1, :]  # noqa: E731
        metrics = {
            "feature_l1": (pred - x.target).abs().mean(),
            "mpjpe_raw_mm": 1000 * (pred_pos - true_pos).norm(dim=-1).mean(),
            "mpjpe_mm": 1000 * (mro_pos - true_pos).norm(dim=-1).mean(),
            "mpjpe_root_mm": 1000 * (root(mro_pos) - root(true_pos)).norm(dim=-1).mean(),
            "bone_error_raw_mm": 1000 * (bone_lengths_of(pred_pos)[..., 1:] - lengths).abs().mean(),
            "bone_error_mm": 1000 * (bone_lengths_of(mro_pos)[..., 1:] - lengths).abs().mean(),
            "skating_raw": foot_skating_ratio(pred_pos).mean(),
            "skating_target": foot_skating_ratio(true_pos).mean(),
            "extra_turn_windows": extra_turn(normalizer.denormalize(pred), normalizer.denormalize(x.target)).mean(),
        }
        for key, value in metrics.items():
            sums[key] = sums.get(key, 0.0) + float(value) / n_batches
        for v, layer_used in enumerate(used):
            layer_used[idx_in[..., v].flatten()] = True
        # base-layer tokens of the same motion on the other skeleton, and of another motion (rolled batch)
        base_in, base_tgt = idx_in[..., 0], model.encode(x.target, x.skel_tgt)[..., 0]
        same_hits += float((base_in == base_tgt).sum())
        same_total += base_in.numel()
        motion = torch.from_numpy(batch.motion_id).to(device)
        other = (motion != motion.roll(1))[:, None].expand_as(base_in)
        diff_hits += float(((base_in == base_tgt.roll(1, dims=0)) & other).sum())
        diff_total += float(other.sum())
    for v, layer_used in enumerate(used):
        sums[f"codebook_usage_{v}"] = float(layer_used.float().mean())
    sums["token_agreement_same_motion"] = same_hits / max(same_total, 1.0)
    sums["token_agreement_other_motion"] = diff_hits / max(diff_total, 1.0)
    model.train(was_training)
    return sums
