"""One metric row: how a set of motions scores against its repeat's captions, a reference and, in Table 1,
the ground truth. Every row of every table is built by `metric_row`, so the tables measure the same way.

A row's keys, in order (each where it applies): fid, top1, top2, top3, matching, style_accuracy, diversity,
multimodality, mpjpe_mm, skeleton_error_mm, jitter_error or jitter, skating_ratio."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from ..metrics import (
    diversity,
    fid,
    floor_contact,
    foot_skating_ratio,
    jitter,
    jitter_error,
    matching_score,
    mpjpe,
    multimodality,
    r_precision,
    skeleton_error_mm,
)
from .clips import Clip
from .protocol import Protocol
from .style import StyleReader

Motions = Sequence[tuple[torch.Tensor, torch.Tensor]]  # (positions (T, 22, 3), bone lengths (22,)) per clip

# Table 1's restorations, one row each; the bars check exact bones on the rows whose key ends in AFTER_MRO.
RESTORATIONS = (
    "position-based (no MRO)",
    "rotation-based restoration",
    "MRO",
    "served: restoration.restore + foot pinning",
)
AFTER_MRO = tuple(f", {name}" for name in RESTORATIONS[2:])  # row-key endings of the restorations that run MRO


@dataclass
class Repeat:
    """What every row of one repeat is scored against: its clips and their captions' embeddings."""

    clips: list[Clip]
    texts: torch.Tensor  # (N, D) caption embeddings, one per clip
    protocol: Protocol
    styles: StyleReader


def physical(motions: Motions) -> dict[str, float]:
    """Mean skeleton error (mm), jitter (m/s³) and skating ratio over clips of any lengths."""
    return {
        "skeleton_error_mm": float(np.mean([float(skeleton_error_mm(p, lengths)) for p, lengths in motions])),
        "jitter": float(np.mean([float(jitter(p)) for p, _ in motions])),
        "skating_ratio": float(np.mean([float(foot_skating_ratio(p)) for p, _ in motions])),
    }


def floor_figures(motions: Motions) -> dict[str, float | None]:
    """metrics.floor_contact's figures, each a mean over the clips that have it (None: none has, e.g. no stance)."""
    per_clip = [floor_contact(p) for p, _ in motions]
    out = {}
    for key in per_clip[0]:
        values = np.array([float(c[key]) for c in per_clip])
        out[key] = float(np.nanmean(values)) if np.isfinite(values).any() else None
    return out


def metric_row(repeat: Repeat, motions: Motions, emb: torch.Tensor, reference_emb: torch.Tensor,
               truth: Motions | None = None, pair_seed: int | None = None, mm_emb: torch.Tensor | None = None,
               with_jitter: bool = True) -> dict[str, float]:  # fmt: skip
    """The row of `motions` (embedded as `emb`, (N, D)): FID against `reference_emb`, R-precision and matching
    against the repeat's captions, style accuracy, then what applies: with `pair_seed`, diversity over random
    pairs (and multimodality of `mm_emb`, (texts, samples, D)); against `truth`, MPJPE and jitter error instead
    of jitter. `with_jitter` False leaves jitter out (Table 1's real row: its table shows jitter errors only)."""
    batch = repeat.protocol.batch_size
    top = r_precision(repeat.texts, emb, top_k=3, batch_size=batch)
    row = {
        "fid": fid(reference_emb, emb),
        "top1": float(top[0]),
        "top2": float(top[1]),
        "top3": float(top[2]),
        "matching": matching_score(repeat.texts, emb, batch_size=batch),
        **repeat.styles.score(emb, repeat.clips),
    }
    if pair_seed is not None:
        row["diversity"] = diversity(emb, repeat.protocol.diversity_pairs, pair_seed)
        if mm_emb is not None:
            row["multimodality"] = multimodality(mm_emb, repeat.protocol.mm_pairs, pair_seed)
    measured = physical(motions)
    if truth is not None:
        pairs = list(zip(motions, truth))
        row["mpjpe_mm"] = 1000 * float(np.mean([float(mpjpe(p, t)) for (p, _), (t, _) in pairs]))
        row["skeleton_error_mm"] = measured["skeleton_error_mm"]
        row["jitter_error"] = float(np.mean([float(jitter_error(p, t)) for (p, _), (t, _) in pairs]))
    else:
        row["skeleton_error_mm"] = measured["skeleton_error_mm"]
        if with_jitter:
            row["jitter"] = measured["jitter"]
    row["skating_ratio"] = measured["skating_ratio"]
    return row
