"""Style accuracy of a row of motions.

R-precision barely sees style (a batch of 32 seldom holds two captions of one action in different styles), and
the evaluator has no style head, so a motion's style is that of the nearest (content, style) label by cosine
similarity to the label's prototype: the mean unit text embedding of up to `per_label` of its captions in the
split. Real clips score 1.0 on the Bandai `train` split. A split with fewer than two styles (a
HumanML3D-derived set) has no style to read: `score` then returns nothing."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from ..dataset.loader import SkeleMotion
from .clips import Clip
from .judge import Judge


class StyleReader:
    def __init__(self, judge: Judge, ds: SkeleMotion, per_label: int = 40):
        captions: dict[tuple[str, str], list[str]] = {}
        for motion in ds.motions:
            if motion.get("style") is not None:
                captions.setdefault((motion["content"], motion["style"]), []).extend(motion["captions"])
        self.labels = sorted(captions)
        self.styles = [motion.get("style") for motion in ds.motions]
        self.active = len({style for _, style in self.labels}) >= 2
        if self.active:
            means = [
                F.normalize(judge.embed_texts(captions[label][:per_label]), dim=-1).mean(0) for label in self.labels
            ]
            self.prototypes = F.normalize(torch.stack(means), dim=-1)  # (labels, D)

    def score(self, motion_emb: torch.Tensor, clips: Sequence[Clip]) -> dict[str, float]:
        """{"style_accuracy": share of motions whose nearest label has their clip's style}, or {}."""
        if not self.active:
            return {}
        nearest = (F.normalize(motion_emb, dim=-1) @ self.prototypes.T).argmax(-1).tolist()
        hits = [self.labels[i][1] == self.styles[c.motion] for i, c in zip(nearest, clips)]
        return {"style_accuracy": float(np.mean(hits))}
