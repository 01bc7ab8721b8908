"""Table 1 analogue: SR-VAE cross-skeleton reconstruction.

Each test motion is encoded on one of its skeletons (the clip's source) and decoded onto another (the clip's
reference: the canonical default rig, or one of the split's random skeletons), then restored four ways
(`RESTORATIONS`): positions read off the features (no MRO), rotation-based restoration, MRO, and the served
chain. Each row is scored against the ground truth; the SR-VAE and every ablation checkpoint see the same
clips. The report adds the token invariance check (model/eval/token_invariance.py) and the training job's
validation metrics."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..dataset.loader import PairBatch, SkeleMotion
from ..dataset.pairs import pair_tensors
from ..features import positions_from_features
from ..mro import motion_restoration, rotation_restoration
from ..pipeline import pick_device
from ..restoration import RestorationOptions, restore
from ..sr_vae import SRVAE
from .bars import vae_bars
from .clips import Clip, crop, sample_clips
from .judge import Judge
from .protocol import FULL, QUICK, Protocol, summarise
from .report import describe_rotation_weight
from .rows import RESTORATIONS, Motions, Repeat, metric_row
from .style import StyleReader
from .text_control import PARAPHRASES, load_paraphrases
from .token_invariance import token_invariance
from .vae_validation import vae_validation


def vae_dir(path: str | Path) -> Path:
    """A bundle's vae/ folder, or the SR-VAE checkpoint directory itself."""
    path = Path(path)
    return path / "vae" if (path / "bundle.json").is_file() else path


@torch.no_grad()
def reconstruct(model: SRVAE, normalizer, ds: SkeleMotion, clips: list[Clip], device: torch.device,
                restoration: RestorationOptions) -> dict[str, list]:  # fmt: skip
    """Ground truth and the restorations of every clip, each a list of (positions (F, 22, 3), lengths).
    Clips of equal length are encoded together (the networks are convolutional in time: no padding)."""
    out: dict[str, list] = {name: [None] * len(clips) for name in ("truth", *RESTORATIONS)}
    for frames in sorted({c.frames for c in clips}):
        group = [i for i, c in enumerate(clips) if c.frames == frames]
        src = [crop(ds, clips[i].source, clips[i].start, frames + 1) for i in group]
        tgt = [crop(ds, clips[i].sequence, clips[i].start, frames + 1) for i in group]
        batch = PairBatch(
            positions_in=torch.stack([p for p, _ in src]).numpy(),
            lengths_in=torch.stack([s for _, s in src]).numpy(),
            positions_tgt=torch.stack([p for p, _ in tgt]).numpy(),
            lengths_tgt=torch.stack([s for _, s in tgt]).numpy(),
            motion_id=np.array([clips[i].motion for i in group]),
        )
        x = pair_tensors(batch, normalizer, device)
        pred = normalizer.denormalize(model.decode(model.encode(x.motion_in, x.skel_in), x.skel_tgt)).cpu()
        # the truth goes through the same feature → position recovery, so both share a world frame
        truth = positions_from_features(normalizer.denormalize(x.target).cpu())
        lengths = x.lengths_tgt.cpu()
        position_based = positions_from_features(pred)
        rows = {
            "truth": truth,
            RESTORATIONS[0]: position_based,
            RESTORATIONS[1]: rotation_restoration(pred, lengths),
            RESTORATIONS[2]: motion_restoration(position_based, lengths),
        }
        rows[RESTORATIONS[3]] = restore(pred, lengths, [pred.shape[1]] * len(group), restoration)
        for name, positions in rows.items():
            for k, i in enumerate(group):
                out[name][i] = (positions[k], lengths[k])
    return out


def reconstruction_rows(judge: Judge, restored: dict[str, Motions], repeat: Repeat,
                        train_emb: torch.Tensor) -> dict[str, dict[str, float]]:  # fmt: skip
    """The real row (the truth, FID against the train split) and one row per restoration (FID against the
    truth)."""
    truth = restored["truth"]
    truth_emb = judge.embed(truth)
    scores = {"real": metric_row(repeat, truth, truth_emb, train_emb, with_jitter=False)}
    for name in RESTORATIONS:
        motions = restored[name]
        scores[name] = metric_row(repeat, motions, judge.embed(motions), truth_emb, truth=truth)
    return scores


def eval_vae(bundle_or_vae_dir: str | Path, evaluator_dir: str | Path, data_dir: str | Path, split: str = "test",
             quick: bool = False, ablations: dict[str, str | Path] | None = None, protocol: Protocol | None = None,
             paraphrases: str | Path = PARAPHRASES, seed: int = 0,
             restoration: RestorationOptions | None = None) -> dict[str, Any]:  # fmt: skip
    """Table 1 analogue on `split` (see the module docstring); returns the JSON-able report. `restoration`: the
    served row's options (`restoration.restore`; None: the served defaults)."""
    restoration = restoration or RestorationOptions()
    started = time.perf_counter()
    device = pick_device()
    judge = Judge(evaluator_dir)
    ds = SkeleMotion(data_dir, split)
    protocol = (protocol or (QUICK if quick else FULL)).fitted(len(ds))
    train_emb = judge.embed_split(data_dir, "train")
    styles = StyleReader(judge, ds)
    checkpoints = {"SR-VAE": vae_dir(bundle_or_vae_dir)} | {k: vae_dir(v) for k, v in (ablations or {}).items()}
    models = {name: SRVAE.from_pretrained(path, device=device) for name, path in checkpoints.items()}
    settings: dict[str, dict[str, Any]] = {}
    for setting in ("canonical", "random"):
        per_repeat: dict[str, list[dict[str, float]]] = {}
        for r in range(protocol.repeats):
            clips = [c for b in sample_clips(ds, protocol, np.random.default_rng([seed, r]), setting, extra=1) for c in b]  # fmt: skip
            repeat = Repeat(clips, judge.embed_texts([c.caption for c in clips]), protocol, styles)
            for name, (model, normalizer) in models.items():
                restored = reconstruct(model, normalizer, ds, clips, device, restoration)
                for row, scores in reconstruction_rows(judge, restored, repeat, train_emb).items():
                    if row == "real" and name != "SR-VAE":
                        continue
                    key = f"real {split} (reference)" if row == "real" else f"{name}, {row}"
                    per_repeat.setdefault(key, []).append(scores)
        settings[setting] = {key: summarise(values) for key, values in per_repeat.items()}
    model, normalizer = models["SR-VAE"]
    # the paraphrase file's non-default skeletons (child, tall adult, asymmetric) for the token check
    invariance_skeletons = {k: v for k, v in load_paraphrases(paraphrases)[1].items() if k != "default"}
    window = min(64, min(ds.motion_frames(m) for m in range(len(ds))) - 1) // 4 * 4
    report = {
        "kind": "vae",
        "split": split,
        "motions": len(ds),
        "evaluator": judge.describe(),
        "checkpoints": {k: str(v) for k, v in checkpoints.items()},
        "rotation_weight": describe_rotation_weight(restoration),
        "protocol": asdict(protocol),
        "settings": settings,
        "token_invariance": token_invariance(
            model, normalizer, ds, invariance_skeletons, protocol.token_motions, device, seed
        ),
        # the training job's validation metrics (codebook usage, paired-window token agreement, MPJPE)
        "validation": vae_validation(model, normalizer, ds, 1 if quick else 8, protocol.batch_size, window, device),
        "wall_s": round(time.perf_counter() - started, 1),
    }
    report["bars"] = vae_bars(report)
    return report
