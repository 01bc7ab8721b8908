"""The judge of every table: the project evaluator (model/evaluator.py) with its own text encoder.

It embeds motions on any skeleton (the evaluator re-poses them onto the canonical rig first), embeds captions
and names a motion's action with the content head. Its numbers carry `LABEL`: they compare within this
project, not with HumanML3D papers."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from ..evaluator import MotionSet, embed_motions, evaluator_features, load_evaluator
from ..text_encoder import CachedTextEncoder, build_text_encoder

LABEL = "project evaluator"


class Judge:
    def __init__(self, directory: str | Path):
        self.directory = Path(directory)
        self.model, vocab = load_evaluator(directory)
        self.contents: list[str] = vocab["contents"]
        self.encoder = CachedTextEncoder(build_text_encoder(vocab["text_encoder"]))
        report = self.directory / "report.json"
        self.report = json.loads(report.read_text()) if report.is_file() else {}

    def features(self, motions: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> list[torch.Tensor]:
        """Evaluator features of each motion; motions of equal length go through in one batch."""
        out: list[torch.Tensor] = [torch.empty(0)] * len(motions)
        for frames in {len(p) for p, _ in motions}:
            group = [i for i, (p, _) in enumerate(motions) if len(p) == frames]
            positions = torch.stack([motions[i][0] for i in group]).float()
            lengths = torch.stack([motions[i][1] for i in group]).float()
            for i, f in zip(group, evaluator_features(positions, lengths)):
                out[i] = f
        return out

    @torch.no_grad()
    def embed(self, motions: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
        """(N, D) embeddings of motions given as (positions (T, 22, 3), bone lengths (22,)) pairs."""
        return embed_motions(self.model, self.features(motions))

    def embed_split(self, data_dir: str | Path, split: str) -> torch.Tensor:
        """(N, D) embeddings of a split's whole motions on the corpus rig: the FID reference of the real rows."""
        return embed_motions(self.model, MotionSet.load(data_dir, split).features)

    @torch.no_grad()
    def embed_texts(self, texts: list[str]) -> torch.Tensor:
        return self.model.text(self.encoder.encode(texts))

    @torch.no_grad()
    def labels(self, motion_emb: torch.Tensor) -> list[str]:
        """The content head's action of each motion embedding (N, D)."""
        return [self.contents[int(i)] for i in self.model.content_head(motion_emb).argmax(-1)]

    def classify(self, motions: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> list[str]:
        return self.labels(self.embed(motions))

    def describe(self) -> dict[str, Any]:
        return {"label": LABEL, "directory": str(self.directory), "own_quality": self.report}
