"""Evaluation suite in the paper's terms (§4, Tables 1–2, Fig. 4), measured with the project evaluator.

    eval_vae   Table 1 analogue: encode each test motion on a random input skeleton, decode to the canonical
               default skeleton and to random target skeletons; position-based (no MRO), rotation-based
               restoration and MRO rows for the SR-VAE and every ablation checkpoint; token invariance.
    eval_t2m   Table 2 analogue: generation from the split's captions on the canonical skeleton and on the
               split's own skeletons; real-motion reference rows (split vs train) give every number a scale.
    style      style accuracy of every row: R-precision barely sees style (a batch of 32 seldom holds two captions of
               one action in different styles), so each motion's style is read off the nearest label (below).
    text_control  paraphrased prompts of our own (configs/eval/paraphrases.yaml) on several skeletons; the
               evaluator's content head must recognise the asked action. Durations come from the bundle's
               length estimator, as the service picks them when a request gives none; a second run at a
               fixed 4 s (below the 10th percentile of the corpus' walk and wave clips) shows how far the
               action survives an untypical length.

Protocol (MoMask's, method-notes §1.5): the split is shuffled and cut into full batches of 32; each motion
gets one random caption and a length rounded down to a multiple of 4 (one time in three one unit shorter),
cropped at a random start; R-precision and matching score within batches, FID against the real motions of
the same repeat, diversity over 300 pairs, multimodality from 30 generations of each text of the first 3
batches (10 pairs); 20 repeats reported as mean ± 1.96·σ/√20. `quick` is a reduced protocol for the test
suite. A split smaller than the protocol needs (the test fixture) shrinks the batch and pair counts to fit;
the report records the protocol actually used.

Every distribution metric is computed with the project evaluator (model/evaluator.py) and labelled so:
comparable within this project, not with HumanML3D papers. Metric formulas: model/metrics.py.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
import yaml

from .bundle import CONFIG_DIR
from .dataset.build import SPLITS
from .dataset.loader import PairBatch, SkeleMotion
from .evaluator import DEFAULT_EVALUATOR, evaluator_features
from .features import motion_features, positions_from_features, skeleton_features
from .kinematics import repose
from .metrics import (
    diversity,
    fid,
    foot_skating_ratio,
    jitter,
    jitter_error,
    matching_score,
    mean_and_interval,
    mpjpe,
    multimodality,
    r_precision,
    skeleton_error_mm,
)
from .mro import motion_restoration, rotation_restoration
from .restoration import SERVED_ROTATION_WEIGHT, RestorationOptions, restore
from .skeleton import JOINT_NAMES, Skeleton, resolve_skeleton
from .sr_vae import SRVAE
from .text_encoder import CachedTextEncoder, build_text_encoder
from .train.evaluator import MotionSet, embed_motions, load_evaluator
from .train.vae import evaluate as vae_validation
from .train.vae import pair_tensors

LABEL = "project evaluator"
LABEL_NOTE = (
    "Distribution metrics (FID, R-precision, matching score, diversity, multimodality) use the project "
    "evaluator (model/evaluator.py, trained on this corpus): comparable within this project, not with "
    "HumanML3D papers."
)
VAE_NOTE = (
    "The evaluator re-poses every motion onto the canonical rig keeping each bone's direction, so it does not "
    "see bone-length errors: MRO (which keeps the directions and the root) shares the position-based row's FID "
    "and R-precision, as in the paper's Table 1."
)
PARAPHRASES = CONFIG_DIR / "eval" / "paraphrases.yaml"
FIXED_DURATION_S = 4.0  # the text-control check's second run: every prompt at this length
FPS = 20
RESTORATIONS = (
    "position-based (no MRO)",
    "rotation-based restoration",
    "MRO",
    "served: mro.restore + foot pinning",
)
AFTER_MRO = tuple(f", {name}" for name in RESTORATIONS[2:])  # row-key endings of the restorations that run MRO


@dataclass(frozen=True)
class Protocol:
    batch_size: int = 32
    repeats: int = 20
    max_batches: int | None = None  # None: every full batch of the split
    mm_batches: int = 3  # multimodality: texts of the first mm_batches batches ...
    mm_samples: int = 30  # ... generated this many times each ...
    mm_pairs: int = 10  # ... compared over this many random pairs
    diversity_pairs: int = 300
    prompt_seeds: int = 3  # text control: generations per (prompt, skeleton)
    token_motions: int = 64  # token invariance: motions encoded on 3 skeletons

    def fitted(self, motions: int) -> Protocol:
        """This protocol shrunk to what a split of `motions` motions can give (the full one on `test`)."""
        batch = min(self.batch_size, motions)
        batches = motions // batch if self.max_batches is None else min(self.max_batches, motions // batch)
        return replace(
            self,
            batch_size=batch,
            max_batches=batches,
            mm_batches=min(self.mm_batches, batches),
            diversity_pairs=min(self.diversity_pairs, batch * batches),
            token_motions=min(self.token_motions, motions),
        )


FULL = Protocol()
QUICK = Protocol(
    repeats=2, max_batches=2, mm_batches=1, mm_samples=3, mm_pairs=2, diversity_pairs=50, prompt_seeds=1,
    token_motions=8,
)  # fmt: skip


class Judge:
    """The project evaluator with its own text encoder: embeddings and action labels of motions on any
    skeleton (it re-poses them onto the canonical rig first)."""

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

    @torch.no_grad()
    def embed_texts(self, texts: list[str]) -> torch.Tensor:
        return self.model.text(self.encoder.encode(texts))

    @torch.no_grad()
    def classify(self, motions: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> list[str]:
        logits = self.model.content_head(self.embed(motions))
        return [self.contents[int(i)] for i in logits.argmax(-1)]

    def describe(self) -> dict[str, Any]:
        return {"label": LABEL, "directory": str(self.directory), "own_quality": self.report}


class StyleReader:
    """Style accuracy. The evaluator has no style head, so a motion's style is that of the nearest (content, style)
    label by cosine similarity to the label's prototype: the mean unit text embedding of up to `per_label` of its
    captions in the split. Real clips score 1.0 on the Bandai `train` split. A split with fewer than two styles
    (a HumanML3D-derived set) has no style to read: `score` then returns nothing."""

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


# ---- sampling the evaluation clips (shared by every row of one repeat, so rows are comparable) ----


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


def _crop(ds: SkeleMotion, sequence: int, start: int, frames: int) -> tuple[torch.Tensor, torch.Tensor]:
    positions, lengths = ds.sequence(sequence)
    return torch.from_numpy(positions[start : start + frames]).float(), torch.from_numpy(lengths).float()


def _summarise(per_repeat: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """{metric: {"mean", "ci95"}} over repeats (MoMask: mean ± 1.96·σ/√n)."""
    out = {}
    for key in per_repeat[0]:
        mean, interval = mean_and_interval([r[key] for r in per_repeat])
        out[key] = {"mean": mean, "ci95": interval}
    return out


def _physical(motions: Sequence[tuple[torch.Tensor, torch.Tensor]]) -> dict[str, float]:
    """Mean skeleton error (mm), jitter (m/s³) and skating ratio over clips of any lengths."""
    return {
        "skeleton_error_mm": float(np.mean([float(skeleton_error_mm(p, lengths)) for p, lengths in motions])),
        "jitter": float(np.mean([float(jitter(p)) for p, _ in motions])),
        "skating_ratio": float(np.mean([float(foot_skating_ratio(p)) for p, _ in motions])),
    }


def _alignment(texts: torch.Tensor, motion: torch.Tensor, protocol: Protocol) -> dict[str, float]:
    top = r_precision(texts, motion, top_k=3, batch_size=protocol.batch_size)
    return {
        "top1": float(top[0]),
        "top2": float(top[1]),
        "top3": float(top[2]),
        "matching": matching_score(texts, motion, batch_size=protocol.batch_size),
    }


def _train_embeddings(judge: Judge, data_dir: str | Path) -> torch.Tensor:
    return embed_motions(judge.model, MotionSet.load(data_dir, "train").features)


# ---- Table 1: SR-VAE cross-skeleton reconstruction ----


def _vae_dir(path: str | Path) -> Path:
    """A bundle's vae/ folder, or the SR-VAE checkpoint directory itself."""
    path = Path(path)
    return path / "vae" if (path / "bundle.json").is_file() else path


@torch.no_grad()
def _reconstruct(model: SRVAE, normalizer, ds: SkeleMotion, clips: list[Clip], device: torch.device,
                rotation_weight: float | torch.Tensor = SERVED_ROTATION_WEIGHT) -> dict[str, list]:  # fmt: skip
    """Ground truth and the restorations of every clip, each a list of (positions (F, 22, 3), lengths).
    Clips of equal length are encoded together (the networks are convolutional in time: no padding)."""
    out: dict[str, list] = {name: [None] * len(clips) for name in ("truth", *RESTORATIONS)}
    for frames in sorted({c.frames for c in clips}):
        group = [i for i, c in enumerate(clips) if c.frames == frames]
        src = [_crop(ds, clips[i].source, clips[i].start, frames + 1) for i in group]
        tgt = [_crop(ds, clips[i].sequence, clips[i].start, frames + 1) for i in group]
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
        served = RestorationOptions(rotation_weight=describe_rotation_weight(rotation_weight))
        rows[RESTORATIONS[3]] = restore(pred, lengths, [pred.shape[1]] * len(group), served)
        for name, positions in rows.items():
            for k, i in enumerate(group):
                out[name][i] = (positions[k], lengths[k])
    return out


def _reconstruction_metrics(judge: Judge, rows: dict[str, list], texts: torch.Tensor, train_emb: torch.Tensor,
                            protocol: Protocol, styles: StyleReader,
                            clips: list[Clip]) -> dict[str, dict[str, float]]:  # fmt: skip
    truth = rows["truth"]
    truth_emb, physical = judge.embed(truth), _physical(truth)
    scores = {
        "real": {
            "fid": fid(train_emb, truth_emb),
            **_alignment(texts, truth_emb, protocol),
            **styles.score(truth_emb, clips),
            "skeleton_error_mm": physical["skeleton_error_mm"],
            "skating_ratio": physical["skating_ratio"],
        }
    }
    for name in RESTORATIONS:
        motions = rows[name]
        emb = judge.embed(motions)
        physical = _physical(motions)
        scores[name] = {
            "fid": fid(truth_emb, emb),
            **_alignment(texts, emb, protocol),
            **styles.score(emb, clips),
            "mpjpe_mm": 1000 * float(np.mean([float(mpjpe(p, t)) for (p, _), (t, _) in zip(motions, truth)])),
            "skeleton_error_mm": physical["skeleton_error_mm"],
            "jitter_error": float(np.mean([float(jitter_error(p, t)) for (p, _), (t, _) in zip(motions, truth)])),
            "skating_ratio": physical["skating_ratio"],
        }
    return scores


@torch.no_grad()
def token_invariance(model: SRVAE, normalizer, ds: SkeleMotion, skeletons: dict[str, Skeleton], motions: int,
                     device: torch.device, seed: int = 0) -> dict[str, Any]:  # fmt: skip
    """Paper §4.1 / Fig. 4: base-layer tokens of the same motions re-posed onto several skeletons. Reports the
    agreement rate between skeletons for the same motion, against the rate between different motions (each
    motion's tokens against the next motion's, over their common length) and chance (1 / codes)."""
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


def eval_vae(bundle_or_vae_dir: str | Path, evaluator_dir: str | Path, data_dir: str | Path, split: str = "test",
             quick: bool = False, ablations: dict[str, str | Path] | None = None, protocol: Protocol | None = None,
             paraphrases: str | Path = PARAPHRASES, seed: int = 0,
             rotation_weight: float | torch.Tensor = SERVED_ROTATION_WEIGHT) -> dict[str, Any]:  # fmt: skip
    """Table 1 analogue on `split` (see the module docstring); returns the JSON-able report. `rotation_weight`:
    the served row's share of rotation-based bone directions (`mro.restore`)."""
    started = time.perf_counter()
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    judge = Judge(evaluator_dir)
    ds = SkeleMotion(data_dir, split)
    protocol = (protocol or (QUICK if quick else FULL)).fitted(len(ds))
    train_emb = _train_embeddings(judge, data_dir)
    styles = StyleReader(judge, ds)
    checkpoints = {"SR-VAE": _vae_dir(bundle_or_vae_dir)} | {k: _vae_dir(v) for k, v in (ablations or {}).items()}
    models = {name: SRVAE.from_pretrained(path, device=device) for name, path in checkpoints.items()}
    settings: dict[str, dict[str, Any]] = {}
    for setting in ("canonical", "random"):
        per_repeat: dict[str, list[dict[str, float]]] = {}
        for r in range(protocol.repeats):
            clips = [c for b in sample_clips(ds, protocol, np.random.default_rng([seed, r]), setting, extra=1) for c in b]  # fmt: skip
            texts = judge.embed_texts([c.caption for c in clips])
            for name, (model, normalizer) in models.items():
                rows = _reconstruct(model, normalizer, ds, clips, device, rotation_weight)
                for row, scores in _reconstruction_metrics(
                    judge, rows, texts, train_emb, protocol, styles, clips
                ).items():
                    if row == "real" and name != "SR-VAE":
                        continue
                    key = f"real {split} (reference)" if row == "real" else f"{name}, {row}"
                    per_repeat.setdefault(key, []).append(scores)
        settings[setting] = {key: _summarise(values) for key, values in per_repeat.items()}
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
        "rotation_weight": describe_rotation_weight(rotation_weight),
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


def vae_bars(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 7: skeleton error after MRO ≤ 1e-6 m on every skeleton, for every checkpoint."""
    bars = []
    for setting, rows in report["settings"].items():
        for key, row in rows.items():
            if key.endswith(AFTER_MRO):
                value = row["skeleton_error_mm"]["mean"]
                bars.append(_bar(f"skeleton error after MRO ({key}, {setting})", value, 1e-3, value <= 1e-3, "mm"))
    return bars


# ---- Table 2: text-to-motion generation ----


@dataclass
class Job:
    """One generation: the caption, the skeleton's bone lengths, the frame count (None: the length estimator
    picks it), the seed, and the clip it stands for (the oracle generator of the tests reads it)."""

    text: str
    lengths: np.ndarray  # (22,)
    frames: int | None
    seed: int
    clip: Clip | None = None


Generator = Callable[[list[Job]], list[np.ndarray]]  # jobs → positions (frames, 22, 3) each, in order


def pipeline_generator(pipeline: Any, batch_size: int = 32) -> Generator:
    """Jobs through `Pipeline.generate` in batches, at the bundle's sampling defaults (as the service serves)."""
    from .pipeline import GenerationRequest

    def generate(jobs: list[Job]) -> list[np.ndarray]:
        out = []
        for start in range(0, len(jobs), batch_size):
            chunk = jobs[start : start + batch_size]
            requests = [
                GenerationRequest(text=j.text, skeleton=Skeleton.from_lengths(j.lengths),
                                  duration_s=None if j.frames is None else j.frames / FPS, seed=j.seed)
                for j in chunk
            ]  # fmt: skip
            for result in pipeline.generate(requests):
                if isinstance(result, Exception):
                    raise result
                out.append(result.positions)
        return out

    return generate


def _jobs(clips: list[Clip], ds: SkeleMotion, rng: np.random.Generator) -> list[Job]:
    return [Job(c.caption, ds.skeletons[ds.skeleton[c.sequence]], c.frames, int(rng.integers(2**31)), c) for c in clips]


def _as_motions(positions: list[np.ndarray], jobs: list[Job]) -> list[tuple[torch.Tensor, torch.Tensor]]:
    return [(torch.as_tensor(p, dtype=torch.float32), torch.as_tensor(j.lengths, dtype=torch.float32))
            for p, j in zip(positions, jobs)]  # fmt: skip


def _t2m_repeat(generate: Generator, judge: Judge, ds: SkeleMotion, train_emb: torch.Tensor, protocol: Protocol,
                rng: np.random.Generator, setting: str, max_frames: int,
                styles: StyleReader) -> dict[str, dict[str, float]]:  # fmt: skip
    batches = sample_clips(ds, protocol, rng, setting, max_frames=max_frames)
    clips = [c for b in batches for c in b]
    jobs = _jobs(clips, ds, rng)
    real = [_crop(ds, c.sequence, c.start, c.frames) for c in clips]
    generated = _as_motions(generate(jobs), jobs)
    texts = judge.embed_texts([c.caption for c in clips])
    real_emb, gen_emb = judge.embed(real), judge.embed(generated)
    # multimodality: the texts of the first batches, mm_samples generations each with fresh seeds
    mm_clips = [c for b in batches[: protocol.mm_batches] for c in b]
    mm_jobs = [j for _ in range(protocol.mm_samples) for j in _jobs(mm_clips, ds, rng)]
    mm_emb = judge.embed(_as_motions(generate(mm_jobs), mm_jobs)).view(protocol.mm_samples, len(mm_clips), -1)
    seed = int(rng.integers(2**31))
    return {
        "real": {
            "fid": fid(train_emb, real_emb),
            **_alignment(texts, real_emb, protocol),
            **styles.score(real_emb, clips),
            "diversity": diversity(real_emb, protocol.diversity_pairs, seed),
            **_physical(real),
        },
        "generated": {
            "fid": fid(real_emb, gen_emb),
            **_alignment(texts, gen_emb, protocol),
            **styles.score(gen_emb, clips),
            "diversity": diversity(gen_emb, protocol.diversity_pairs, seed),
            "multimodality": multimodality(mm_emb.transpose(0, 1), protocol.mm_pairs, seed),
            **_physical(generated),
        },
    }


def eval_t2m(bundle: str | Path | None, evaluator_dir: str | Path, data_dir: str | Path, split: str = "test",
             quick: bool = False, protocol: Protocol | None = None, paraphrases: str | Path | None = PARAPHRASES,
             seed: int = 0, generator: Generator | None = None, threads: int | None = None,
             foot_pinning: bool = True, rotation_weight: float | torch.Tensor = SERVED_ROTATION_WEIGHT) -> dict[str, Any]:  # fmt: skip
    """Table 2 analogue on `split` (module docstring), plus the text-control check when `paraphrases` is given.
    `generator` replaces the bundle's pipeline (tests use an oracle that returns the real motions);
    `foot_pinning` False measures the bundle without the served foot pinning (model/foot_contact.py); `rotation_weight`
    is the served restoration's share of rotation-based bone directions (`mro.restore`)."""
    started = time.perf_counter()
    judge = Judge(evaluator_dir)
    ds = SkeleMotion(data_dir, split)
    protocol = (protocol or (QUICK if quick else FULL)).fitted(len(ds))
    model_id, max_frames = "custom generator", 196
    if generator is None:
        from .pipeline import Pipeline

        restoration = RestorationOptions(foot_pinning, describe_rotation_weight(rotation_weight))
        pipeline = Pipeline.from_bundle(bundle, threads=threads, restoration=restoration)
        generator, model_id, max_frames = pipeline_generator(pipeline), pipeline.model_id, pipeline.max_frames
    train_emb = _train_embeddings(judge, data_dir)
    styles = StyleReader(judge, ds)
    settings = {}
    for setting in ("canonical", "random"):
        per_repeat: dict[str, list[dict[str, float]]] = {"real": [], "generated": []}
        for r in range(protocol.repeats):
            scores = _t2m_repeat(generator, judge, ds, train_emb, protocol, np.random.default_rng([seed, r]), setting,
                                 max_frames, styles)  # fmt: skip
            for row, values in scores.items():
                per_repeat[row].append(values)
        settings[setting] = {
            f"real {split} (reference, FID vs train)": _summarise(per_repeat["real"]),
            f"OmniSkel ({model_id}{'' if foot_pinning else ', no foot pinning'})": _summarise(per_repeat["generated"]),
        }
    report: dict[str, Any] = {
        "kind": "t2m",
        "split": split,
        "motions": len(ds),
        "model_id": model_id,
        "foot_pinning": foot_pinning,
        "rotation_weight": describe_rotation_weight(rotation_weight),
        "evaluator": judge.describe(),
        "protocol": asdict(protocol),
        "settings": settings,
    }
    if paraphrases is not None:
        actions, skeletons = load_paraphrases(paraphrases)
        report["text_control"] = text_control(generator, judge, actions, skeletons, protocol.prompt_seeds, seed)
        report["text_control_fixed_duration"] = text_control(generator, judge, actions, skeletons,
                                                             protocol.prompt_seeds, seed, duration_s=FIXED_DURATION_S)  # fmt: skip
    report["wall_s"] = round(time.perf_counter() - started, 1)
    report["bars"] = t2m_bars(report)
    return report


# ---- text control: paraphrases of the known actions on several skeletons ----


def load_paraphrases(path: str | Path) -> tuple[dict[str, list[str]], dict[str, Skeleton]]:
    """(action → prompts, name → skeleton) from a paraphrase file (configs/eval/paraphrases.yaml)."""
    raw = yaml.safe_load(Path(path).read_text()) or {}
    actions = {str(k): [str(p) for p in v] for k, v in (raw.get("actions") or {}).items()}
    specs = raw.get("skeletons") or {"default": {"preset": "default"}}
    skeletons = {str(name): replace(resolve_skeleton(spec), name=str(name)) for name, spec in specs.items()}
    if not actions:
        raise ValueError(f"{path}: no `actions` with prompts")
    return actions, skeletons


def text_control(generate: Generator, judge: Judge, actions: dict[str, list[str]], skeletons: dict[str, Skeleton],
                 seeds: int = 3, seed: int = 0, duration_s: float | None = None) -> dict[str, Any]:  # fmt: skip
    """Accuracy of the evaluator's action classifier on motions generated from paraphrased prompts, per
    skeleton and per action, and how often one (prompt, seed) keeps its classified action on every skeleton.
    Actions the evaluator does not know are skipped (listed). duration_s None: the length estimator's pick
    (text and seed decide it, so every skeleton gets the same); a number: that length for every prompt."""
    known = {a: p for a, p in actions.items() if a in judge.contents}
    rng = np.random.default_rng(seed)
    cases = [(a, p, int(rng.integers(2**31))) for a, prompts in known.items() for p in prompts for _ in range(seeds)]
    frames = None if duration_s is None else round(duration_s * FPS)
    per_skeleton, by_action, predictions, durations = {}, {}, {}, []
    for name, skel in skeletons.items():
        jobs = [Job(p, skel.bone_lengths, frames, s) for _, p, s in cases]
        motions = _as_motions(generate(jobs), jobs)
        durations += [len(m[0]) / FPS for m in motions]
        labels = judge.classify(motions)
        hits = [label == a for label, (a, _, _) in zip(labels, cases)]
        per_skeleton[name] = {
            "accuracy": float(np.mean(hits)),
            "skeleton_error_mm": _physical(motions)["skeleton_error_mm"],
        }
        by_action[name] = {a: float(np.mean([h for h, c in zip(hits, cases) if c[0] == a])) for a in known}
        predictions[name] = labels
    names = list(skeletons)
    consistent = np.mean([len({predictions[n][i] for n in names}) == 1 for i in range(len(cases))])
    per_prompt: dict[tuple[str, str], Counter[str]] = {}  # (action, prompt) → labels over seeds and skeletons
    for i, (a, p, _) in enumerate(cases):
        per_prompt.setdefault((a, p), Counter()).update(predictions[n][i] for n in names)
    return {
        "prompts": sum(len(p) for p in known.values()),
        "generations_per_prompt_and_skeleton": seeds,
        "duration_s": duration_s if duration_s is not None else "length estimator",
        "mean_duration_s": float(np.mean(durations)),
        "skipped_unknown_actions": sorted(set(actions) - set(known)),
        "per_skeleton": per_skeleton,
        "per_action": by_action,
        "same_action_on_all_skeletons": float(consistent),
        "per_prompt": [
            {
                "action": a,
                "prompt": p,
                "accuracy": labels[a] / labels.total(),
                "classified_as": dict(labels.most_common()),
            }
            for (a, p), labels in per_prompt.items()
        ],
    }


def _bar(name: str, value: float, threshold: float, passed: bool, unit: str = "") -> dict[str, Any]:
    return {"bar": name, "value": value, "threshold": threshold, "unit": unit, "pass": bool(passed)}


def t2m_bars(report: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 7's quality bars, from the means: R-precision top-3 ≥ 90 % of real; FID ≤ 3× real test vs train;
    skating ≤ real + 0.02 and ≤ 0.090; jitter ≤ 1.2× real; skeleton error ≤ 1e-6 m; text control ≥ 80 %."""
    bars = []
    for setting, rows in report["settings"].items():
        (_, real), (_, gen) = rows.items()
        m = {k: v["mean"] for k, v in gen.items()}
        r = {k: v["mean"] for k, v in real.items()}
        bars += [
            _bar(f"R-precision top-3 ≥ 0.9 × real ({setting})", m["top3"], 0.9 * r["top3"], m["top3"] >= 0.9 * r["top3"]),
            _bar(f"FID ≤ 3 × real FID vs train ({setting})", m["fid"], 3 * r["fid"], m["fid"] <= 3 * r["fid"]),
            _bar(f"skating ratio ≤ min(real + 0.02, 0.090) ({setting})", m["skating_ratio"],
                 min(r["skating_ratio"] + 0.02, 0.090), m["skating_ratio"] <= min(r["skating_ratio"] + 0.02, 0.090)),
            _bar(f"jitter ≤ 1.2 × real ({setting})", m["jitter"], 1.2 * r["jitter"], m["jitter"] <= 1.2 * r["jitter"],
                 "m/s³"),
            _bar(f"skeleton error ≤ 1e-6 m ({setting})", m["skeleton_error_mm"], 1e-3, m["skeleton_error_mm"] <= 1e-3,
                 "mm"),
        ]  # fmt: skip
    for name, row in report.get("text_control", {}).get("per_skeleton", {}).items():
        bars.append(_bar(f"text control accuracy ≥ 0.8 ({name})", row["accuracy"], 0.8, row["accuracy"] >= 0.8))
        bars.append(_bar(f"skeleton error ≤ 1e-6 m (text control, {name})", row["skeleton_error_mm"], 1e-3,
                         row["skeleton_error_mm"] <= 1e-3, "mm"))  # fmt: skip
    return bars


# ---- output: markdown tables and JSON ----

VAE_COLUMNS = [("fid", "FID↓", 3), ("top1", "Top 1↑", 3), ("top2", "Top 2↑", 3), ("top3", "Top 3↑", 3),
               ("style_accuracy", "Style↑", 3), ("mpjpe_mm", "MPJPE (mm)↓", 1),
               ("skeleton_error_mm", "Skeleton error (mm)↓", 4), ("jitter_error", "Jitter error (m/s³)↓", 2),
               ("skating_ratio", "Skating ratio↓", 3)]  # fmt: skip
T2M_COLUMNS = [("fid", "FID↓", 3), ("top1", "Top 1↑", 3), ("top2", "Top 2↑", 3), ("top3", "Top 3↑", 3),
               ("matching", "Matching↓", 3), ("style_accuracy", "Style↑", 3), ("diversity", "Diversity→", 3),
               ("multimodality", "MModality↑", 3), ("skeleton_error_mm", "Skeleton error (mm)↓", 4),
               ("jitter", "Jitter (m/s³)", 2), ("skating_ratio", "Skating ratio↓", 3)]  # fmt: skip
SETTING_TITLES = {
    "canonical": "Canonical default skeleton",
    "random": "Random skeletons (the split's skeleton table)",
}


def _cell(value: dict[str, float] | None, digits: int) -> str:
    if value is None or not math.isfinite(value["mean"]):
        return "—"
    return f"{value['mean']:.{digits}f} ± {value['ci95']:.{digits}f}"


def render_markdown(report: dict[str, Any]) -> str:
    """The report as markdown tables (one per skeleton setting), then the checks and the quality bars."""
    columns = VAE_COLUMNS if report["kind"] == "vae" else T2M_COLUMNS
    title = "SR-VAE cross-skeleton reconstruction (Table 1 analogue)" if report["kind"] == "vae" else (
        "Text-to-motion generation (Table 2 analogue)")  # fmt: skip
    p = report["protocol"]
    lines = [
        f"# {title}: split `{report['split']}`, {LABEL}",
        "",
        LABEL_NOTE + (" " + VAE_NOTE if report["kind"] == "vae" else ""),
        "",
        f"Protocol on {report['motions']} motions: {p['repeats']} repeats × {p['max_batches']} batches of {p['batch_size']}, mean ± 1.96σ/√n; "
        f"diversity over {p['diversity_pairs']} pairs"
        + (
            f"; multimodality {p['mm_samples']} generations × {p['mm_batches']} batches, {p['mm_pairs']} pairs"
            if report["kind"] == "t2m"
            else ""
        )
        + f". Evaluator's own test R-precision: {json.dumps(report['evaluator']['own_quality'].get('test', {}))}.",
    ]
    if "rotation_weight" in report:
        weight = report["rotation_weight"]
        share = ", ".join(f"{b} {w:g}" for b, w in weight.items()) if isinstance(weight, dict) else f"{weight:g}"
        lines.append(f"Served restoration (`mro.restore`): share of rotation-based bone directions: {share or 'none'}"
                     " (other bones: MRO).")  # fmt: skip
    for setting, rows in report["settings"].items():
        lines += ["", f"## {SETTING_TITLES[setting]}", ""]
        lines.append("| Method | " + " | ".join(h for _, h, _ in columns) + " |")
        lines.append("|---|" + "---|" * len(columns))
        for name, row in rows.items():
            lines.append(f"| {name} | " + " | ".join(_cell(row.get(k), d) for k, _, d in columns) + " |")
    if "token_invariance" in report:
        t = report["token_invariance"]
        lines += ["", "## Token invariance (paper §4.1)", "",
                  f"Base-layer tokens of {t['motions']} motions re-posed on {', '.join(t['skeletons'])}: "
                  f"same motion agree {t['same_motion_agreement']:.3f}, different motions {t['other_motion_agreement']:.3f} "
                  f"(chance {t['chance']:.4f})."]  # fmt: skip
    for key, title in (("text_control", "durations from the length estimator, as served"),
                       ("text_control_fixed_duration", "every prompt at a fixed length")):  # fmt: skip
        if key in report:
            lines += text_control_markdown(report[key], title)
    lines += ["", "## Quality bars (issue 7)", "", "| Bar | Value | Threshold | Pass |", "|---|---|---|---|"]
    lines += [f"| {b['bar']} | {b['value']:.4g} {b['unit']} | {b['threshold']:.4g} | {'yes' if b['pass'] else 'NO'} |"
              for b in report["bars"]]  # fmt: skip
    return "\n".join(lines) + "\n"


def text_control_markdown(tc: dict[str, Any], title: str) -> list[str]:
    """Lines of one text-control section: accuracy per skeleton and per action, then the missed prompts."""
    duration = tc["duration_s"] if isinstance(tc["duration_s"], str) else f"{tc['duration_s']} s"
    lines = ["", f"## Text control: paraphrased prompts, {title} (content head of the project evaluator)", "",
             f"{tc['prompts']} prompts × {tc['generations_per_prompt_and_skeleton']} seed(s), duration: "
             f"{duration} (mean {tc['mean_duration_s']:.1f} s); "
             f"same action on all skeletons: {tc['same_action_on_all_skeletons']:.3f}"
             + (f"; skipped (unknown to the evaluator): {', '.join(tc['skipped_unknown_actions'])}"
                if tc["skipped_unknown_actions"] else ""), "",
             "| Skeleton | Accuracy | Skeleton error (mm) |", "|---|---|---|"]  # fmt: skip
    lines += [f"| {n} | {r['accuracy']:.3f} | {r['skeleton_error_mm']:.4f} |" for n, r in tc["per_skeleton"].items()]
    names = list(tc["per_action"])
    lines += [
        "",
        "Accuracy per action:",
        "",
        "| Action | " + " | ".join(names) + " |",
        "|---" * (len(names) + 1) + "|",
    ]
    lines += [f"| {a} | " + " | ".join(f"{tc['per_action'][n][a]:.2f}" for n in names) + " |"
              for a in tc["per_action"][names[0]]]  # fmt: skip
    missed = sorted((r for r in tc["per_prompt"] if r["accuracy"] < 1), key=lambda r: r["accuracy"])
    if missed:
        lines += ["", "Prompts not always recognised (all skeletons and seeds; what the evaluator took them for):",
                  "", "| Prompt | Action | Accuracy | Classified as |", "|---|---|---|---|"]  # fmt: skip
        lines += [
            f"| {r['prompt']} | {r['action']} | {r['accuracy']:.2f} | "
            + ", ".join(f"{label} {n}" for label, n in r["classified_as"].items())
            + " |"
            for r in missed
        ]
    return lines


def write_report(report: dict[str, Any], out_dir: str | Path) -> tuple[Path, Path]:
    """<out>/eval_<kind>_<split>.{json,md}."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = out_dir / f"eval_{report['kind']}_{report['split']}"
    stem.with_suffix(".json").write_text(json.dumps(report, indent=2) + "\n")
    stem.with_suffix(".md").write_text(render_markdown(report))
    return stem.with_suffix(".json"), stem.with_suffix(".md")


# ---- command line: `omniskel eval t2m` and `omniskel eval vae` (wired in omniskel/cli.py) ----


def _common_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR),
                        help="trained evaluator directory (default: the committed models/evaluator)")  # fmt: skip
    parser.add_argument("--data", default="data/skelemotion", help="built dataset directory")
    parser.add_argument("--split", nargs="+", default=["test", "test1"], choices=SPLITS)
    parser.add_argument("--out", required=True, help="directory for eval_<kind>_<split>.{md,json}")
    parser.add_argument("--quick", action="store_true", help="reduced protocol (2 repeats, 2 batches)")
    parser.add_argument("--repeats", type=int, default=None, help="override the protocol's repeat count")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="CPU threads (default: torch's)")
    parser.add_argument("--paraphrases", default=str(PARAPHRASES), help="prompts and skeletons (text control)")
    parser.add_argument("--rotation-weight", type=float, default=None,
                        help="share of rotation-based bone directions on every bone (default: the served "
                             "mro.SERVED_ROTATION_WEIGHT, 1 on the torso and girdle bones)")  # fmt: skip


def add_t2m_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bundle", default=None, help="model bundle (default: models/default)")
    _common_arguments(parser)
    parser.add_argument("--mm-samples", type=int, default=None, help="override generations per multimodality text")
    parser.add_argument("--no-foot-pinning", action="store_true", help="generate without the served foot pinning")


def add_vae_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="SR-VAE directory or a bundle (its vae/ is used)")
    parser.add_argument("--ablation", action="append", default=[], metavar="NAME=DIR",
                        help="an ablation checkpoint to add as rows; repeatable")  # fmt: skip
    _common_arguments(parser)


def _rotation_weight(args: argparse.Namespace) -> float | torch.Tensor:
    return SERVED_ROTATION_WEIGHT if args.rotation_weight is None else args.rotation_weight


def describe_rotation_weight(weight: float | torch.Tensor) -> float | dict[str, float]:
    """JSON form of a `restore` rotation weight: a number, or {bone: weight} for the bones above 0."""
    weight = torch.as_tensor(weight, dtype=torch.float64)
    if weight.dim() == 0:
        return float(weight)
    return {name: float(w) for name, w in zip(JOINT_NAMES, weight.tolist()) if w > 0}


def _protocol(args: argparse.Namespace) -> Protocol:
    protocol = QUICK if args.quick else FULL
    if args.repeats:
        protocol = replace(protocol, repeats=args.repeats)
    if getattr(args, "mm_samples", None):
        protocol = replace(protocol, mm_samples=args.mm_samples, mm_pairs=min(protocol.mm_pairs, args.mm_samples))
    return protocol


def _finish(report: dict[str, Any], out: str) -> None:
    json_path, md_path = write_report(report, out)
    print(render_markdown(report))
    print(f"wrote {json_path} and {md_path}")


def run_t2m(args: argparse.Namespace) -> int:
    from .bundle import DEFAULT_BUNDLE

    if args.threads:
        torch.set_num_threads(args.threads)
    for i, split in enumerate(args.split):
        report = eval_t2m(args.bundle or DEFAULT_BUNDLE, args.evaluator, args.data, split, protocol=_protocol(args),
                          paraphrases=args.paraphrases if i == 0 else None, seed=args.seed, threads=args.threads,
                          foot_pinning=not args.no_foot_pinning, rotation_weight=_rotation_weight(args))  # fmt: skip
        _finish(report, args.out)
    return 0


def run_vae(args: argparse.Namespace) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    ablations = {}
    for item in args.ablation:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise SystemExit(f"--ablation: expected NAME=DIR, got {item!r}")
        ablations[name] = path
    for split in args.split:
        report = eval_vae(args.checkpoint, args.evaluator, args.data, split, protocol=_protocol(args),
                          ablations=ablations, paraphrases=args.paraphrases, seed=args.seed,
                          rotation_weight=_rotation_weight(args))  # fmt: skip
        _finish(report, args.out)
    return 0
