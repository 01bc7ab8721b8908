"""Paper §4.1 / Fig. 4: the SR-VAE's base-layer tokens should name the motion, not the skeleton.

The same motions are re-posed onto several skeletons and encoded; the agreement rate of their tokens between
skeletons is set against the rate between different motions and against chance (1 / codes)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from ..dataset.loader import SkeleMotion
from ..features import motion_features, skeleton_features
from ..kinematics import repose
from ..skeleton import Skeleton
from ..sr_vae import SRVAE


@torch.no_grad()
def token_invariance(model: SRVAE, normalizer, ds: SkeleMotion, skeletons: dict[str, Skeleton], motions: int,
                     device: torch.device, seed: int = 0) -> dict[str, Any]:  # fmt: skip
    """Agreement of base-layer tokens between skeletons for the same motion, against the rate between
    different motions (each motion's tokens against the next motion's, over their common length)."""
    rng = np.random.default_rng(seed)
    chosen = rng.choice(len(ds), size=motions, replace=False)
    tokens: list[torch.Tensor] = []  # per motion (S, N) base-layer codes
    for m in chosen:
        positions, lengths = ds.sequence(int(ds.sequences_of[int(m)][0]))
        frames = (len(positions) - 1) // 4 * 4
        positions = torch.from_numpy(positions[: frames + 1]).float()
        source = torch.from_numpy(lengths).float()
        codes = []
        for skel in skeletons.values():
            target = torch.as_tensor(skel.bone_lengths, dtype=torch.float32)
            reposed = repose(positions, source, target)
            feats = normalizer.normalize(motion_features(reposed, target))
            codes.append(model.encode(feats[None].to(device), skeleton_features(target)[None].to(device))[0, :, 0])
        tokens.append(torch.stack(codes).cpu())
    names = list(skeletons)
    pairs = {
        f"{names[a]}~{names[b]}": float(np.mean([float((t[a] == t[b]).float().mean()) for t in tokens]))
        for a in range(len(names))
        for b in range(a + 1, len(names))
    }
    other = []
    for i, t in enumerate(tokens):
        u = tokens[(i + 1) % len(tokens)]
        n = min(t.shape[1], u.shape[1])
        other.append(float((t[0, :n] == u[1 % len(names), :n]).float().mean()))
    return {
        "skeletons": names,
        "motions": int(motions),
        "same_motion_agreement": float(np.mean(list(pairs.values()))),
        "same_motion_agreement_by_pair": pairs,
        "other_motion_agreement": float(np.mean(other)),
        "chance": 1.0 / model.config.num_codes,
    }
