"""The clips of one repeat: which motion, on which skeleton, from which frame, with which caption.

Every row of one repeat is scored on the same clips, so the rows of a table are comparable. Lengths follow
MoMask: rounded down to a multiple of 4, one time in three 4 frames shorter, cropped at a random start."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..dataset.loader import SkeleMotion
from .protocol import Protocol


@dataclass
class Clip:
    motion: int
    sequence: int  # the reference (target) sequence: whose skeleton the motion is judged on
    source: int  # the input sequence of the SR-VAE rows (another skeleton of the motion; unused by generation)
    start: int
    frames: int  # position frames of the reference clip
    caption: str


def sample_clips(ds: SkeleMotion, protocol: Protocol, rng: np.random.Generator, skeletons: str, extra: int = 0,
                 max_frames: int | None = None) -> list[list[Clip]]:  # fmt: skip
    """The batches of one repeat. skeletons: "canonical" (the corpus rig, each motion's first sequence) or
    "random" (one of the motion's sequences on the split's random skeletons). The source sequence is a random
    sequence other than the reference one where the motion has more than one. `extra` frames more than
    `frames` are guaranteed after the start (the SR-VAE needs T + 1 positions for T feature frames)."""
    order = rng.permutation(len(ds))
    batches = []
    for b in range(protocol.max_batches or 0):
        batch = []
        for m in order[b * protocol.batch_size : (b + 1) * protocol.batch_size]:
            total = ds.motion_frames(int(m))
            frames = (total - extra) // 4 * 4
            if rng.random() < 1 / 3 and frames > 8:
                frames -= 4
            if max_frames is not None:
                frames = min(frames, max_frames // 4 * 4)
            start = int(rng.integers(0, total - frames - extra + 1))
            seqs = [int(s) for s in ds.sequences_of[int(m)]]
            reference = seqs[0] if skeletons == "canonical" else int(rng.choice(seqs))
            others = [s for s in seqs if s != reference] or seqs
            source = int(rng.choice(others))
            captions = ds.motions[int(m)]["captions"]
            caption = captions[int(rng.integers(len(captions)))]
            batch.append(Clip(int(m), reference, source, start, frames, caption))
        batches.append(batch)
    return batches


def crop(ds: SkeleMotion, sequence: int, start: int, frames: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(positions (frames, 22, 3), bone lengths (22,)) of a sequence from `start`."""
    positions, lengths = ds.sequence(sequence)
    return torch.from_numpy(positions[start : start + frames]).float(), torch.from_numpy(lengths).float()
