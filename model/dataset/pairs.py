"""Model inputs of paired windows (one motion on two skeletons): what the SR-VAE trains on and is validated
and evaluated on. Features are computed on the model's device: only positions and bone lengths are copied."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from ..features import Normalizer, motion_features, skeleton_features
from ..kinematics import repose
from .loader import PairBatch


@dataclass
class PairTensors:
    motion_in: torch.Tensor  # (B, W, 22, 21) normalised
    skel_in: torch.Tensor  # (B, 22, 11)
    target: torch.Tensor  # (B, W, 22, 21) normalised
    skel_tgt: torch.Tensor  # (B, 22, 11)
    lengths_tgt: torch.Tensor  # (B, 22) metres


def pair_tensors(batch: PairBatch, normalizer: Normalizer, device: torch.device) -> PairTensors:
    """Model inputs of a paired batch: features of both sides, normalised, computed on `device` (on a GPU the
    CPU would otherwise make every step wait for it: only the positions and bone lengths are copied)."""
    pos_in, pos_tgt, len_in, len_tgt = (
        torch.from_numpy(a).to(device, torch.float32)
        for a in (batch.positions_in, batch.positions_tgt, batch.lengths_in, batch.lengths_tgt)
    )
    return PairTensors(
        motion_in=normalizer.normalize(motion_features(pos_in, len_in)),
        skel_in=skeleton_features(len_in),
        target=normalizer.normalize(motion_features(pos_tgt, len_tgt)),
        skel_tgt=skeleton_features(len_tgt),
        lengths_tgt=len_tgt,
    )


def retarget_batch(batch: PairBatch, lengths: np.ndarray) -> PairBatch:
    """The batch with every target replaced by the input motion re-posed on one skeleton (22,) — the
    dataset's own re-posing (`kinematics.repose`, here per window), for Table 1's protocol of decoding
    random input skeletons to one standard skeleton."""
    target = np.broadcast_to(np.asarray(lengths, dtype=np.float32), batch.lengths_in.shape).copy()
    positions = repose(torch.from_numpy(batch.positions_in).double(), torch.from_numpy(batch.lengths_in).double(),
                       torch.from_numpy(target).double())  # fmt: skip
    return replace(batch, positions_tgt=positions.float().numpy(), lengths_tgt=target)
