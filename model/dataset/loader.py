"""Reading a built SkeleMotion split: memory-mapped positions, sequences grouped by motion, paired sampling.

The SR-VAE trains asymmetrically: each sample is the same motion window on two different skeletons
(`sample_pairs`). Features are computed from positions per batch (model/features.py), so the dataset on disk
holds positions only and stays independent of the feature layout.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class PairBatch:
    positions_in: np.ndarray  # (B, W+1, 22, 3) metres, 20 fps
    lengths_in: np.ndarray  # (B, 22) bone lengths of the input skeleton
    positions_tgt: np.ndarray  # (B, W+1, 22, 3): the same motion and frames on the target skeleton
    lengths_tgt: np.ndarray  # (B, 22)
    motion_id: np.ndarray  # (B,) motion index within the split


class SkeleMotion:
    """One split of a built dataset (see model/dataset/build.py for the files)."""

    def __init__(self, data_dir: str | Path, split: str):
        folder = Path(data_dir) / split
        if not (folder / "positions.npy").exists():
            raise FileNotFoundError(f"no built split at {folder}; run `omniskel data build` first")
        self.split = split
        self.positions = np.load(folder / "positions.npy", mmap_mode="r")
        seq = np.load(folder / "sequences.npz")
        self.start, self.length, self.motion, self.skeleton = (
            seq[k] for k in ("start", "length", "motion", "skeleton")
        )
        self.skeletons = np.load(folder / "skeletons.npy")
        self.motions: list[dict[str, Any]] = json.loads((folder / "motions.json").read_text())
        order = np.argsort(self.motion, kind="stable")
        bounds = np.searchsorted(self.motion[order], np.arange(len(self.motions) + 1))
        self.sequences_of = [order[bounds[m] : bounds[m + 1]] for m in range(len(self.motions))]

    def __len__(self) -> int:
        return len(self.motions)

    def motion_frames(self, motion: int) -> int:
        return int(self.length[self.sequences_of[motion][0]])

    def sequence(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (T, 22, 3) and bone lengths (22,) of one sequence."""
        s, n = int(self.start[index]), int(self.length[index])
        return np.array(self.positions[s : s + n]), self.skeletons[self.skeleton[index]]

    def _windows(self, batch_size: int, frames: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Motions long enough for `frames`, drawn ∝ their number of windows × their source's weight (corpus
        config), and a start frame for each."""
        lengths = np.array([self.motion_frames(m) for m in range(len(self))])
        weight = np.clip(lengths - frames + 1, 0, None) * np.array([m.get("weight", 1.0) for m in self.motions])
        if weight.sum() == 0:
            raise ValueError(f"no motion in split {self.split!r} has {frames} frames")
        motions = rng.choice(len(self), size=batch_size, p=weight / weight.sum())
        starts = (rng.random(batch_size) * (lengths[motions] - frames + 1)).astype(int)
        return motions, starts

    def _window(self, seq: int, start: int, frames: int) -> np.ndarray:
        s = int(self.start[seq]) + start
        return np.array(self.positions[s : s + frames])

    def sample_pairs(
        self, batch_size: int, window: int, rng: np.random.Generator, symmetric: bool = False
    ) -> PairBatch:
        """Windows of `window` + 1 frames (features are differences) of one motion on two skeletons:
        always two different sequences of the motion, or the same one when `symmetric` (the ablation)."""
        motions, starts = self._windows(batch_size, window + 1, rng)
        seq_in, seq_tgt = [], []
        for m in motions:
            options = self.sequences_of[m]
            a, b = rng.choice(len(options), size=2, replace=len(options) < 2)
            seq_in.append(options[a])
            seq_tgt.append(options[a] if symmetric else options[b])
        stack = lambda seqs: np.stack([self._window(s, st, window + 1) for s, st in zip(seqs, starts)])  # noqa: E731
        return PairBatch(
            positions_in=stack(seq_in),
            lengths_in=self.skeletons[self.skeleton[seq_in]],
            positions_tgt=stack(seq_tgt),
            lengths_tgt=self.skeletons[self.skeleton[seq_tgt]],
            motion_id=motions,
        )

    def normalizer_sample(self, n_windows: int, window: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Random windows (n, window + 1, 22, 3) over all sequences, with their bone lengths (n, 22)."""
        batch = self.sample_pairs(n_windows, window, rng)
        return batch.positions_in, batch.lengths_in
