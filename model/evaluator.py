"""The project's text-motion evaluator: a motion encoder and a text projection in one embedding space.

No standard evaluator loads here (the T2M/TMR weights are off-line), so the project trains its own, the way
the T2M evaluator was trained: contrastively, on the `train` split, on canonical-skeleton motion. Every
metric computed with it is labelled "project evaluator": comparable within this project, not with papers.

Motion side: any motion is first re-posed onto the canonical rig (bone directions kept), so the evaluator
judges the movement, not the skeleton; then HumanML3D-style features without rotations (root, RIC, velocities,
contacts: 137 per frame) → two strided convolutions (×4 shorter) → bidirectional GRU over the steps of real
frames (padding never reaches them) → 256-d unit vector. Text side: the frozen sentence embedding of the
caption → MLP → 256-d unit vector. Extra heads classify the motion's action (content) and style, for the
paraphrase test.

Below the network: loading a trained evaluator and embedding motions with it, which the tables (model/eval/)
and the training job's report (model/train/evaluator.py) share.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import load_file

from .dataset.loader import SkeleMotion
from .features import motion_parts
from .kinematics import repose
from .paths import DEFAULT_EVALUATOR as DEFAULT_EVALUATOR  # re-exported: its users import it from here
from .paths import EVALUATOR_ENV
from .skeleton import presets

EVAL_FEATURE_DIM = 4 + 21 * 3 + 22 * 3 + 4  # root, RIC (joints 1..21), velocities, contacts
NO_STYLE = -1  # style id of a motion whose source has no style labels (HDM05, DeepMimic, ...): no style loss


@dataclass
class EvaluatorConfig:
    text_dim: int = 384  # the sentence encoder's output size
    hidden: int = 256
    embed: int = 256
    contents: int = 0  # number of action classes (set from the training data)
    styles: int = 0
    dropout: float = 0.1

    def to_dict(self) -> dict:
        return asdict(self)


def evaluator_features(positions: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
    """(B, T−1, 137) features of motions (B, T, 22, 3) on skeletons (B, 22), re-posed on the canonical rig."""
    canonical = torch.as_tensor(presets()["default"].bone_lengths, dtype=positions.dtype, device=positions.device)
    canonical = canonical.expand_as(lengths)
    parts = motion_parts(repose(positions, lengths.to(positions), canonical))
    lead = parts.root.shape[:-1]
    return torch.cat(
        (parts.root, parts.ric[..., 1:, :].reshape((*lead, 63)), parts.vel.reshape((*lead, 66)), parts.contact), dim=-1
    )


class MotionEncoder(nn.Module):
    def __init__(self, cfg: EvaluatorConfig):
        super().__init__()
        self.conv1 = nn.Sequential(
            nn.Conv1d(EVAL_FEATURE_DIM, cfg.hidden, 4, stride=2, padding=1), nn.LeakyReLU(0.2), nn.Dropout(cfg.dropout)
        )
        self.conv2 = nn.Sequential(nn.Conv1d(cfg.hidden, cfg.hidden, 4, stride=2, padding=1), nn.LeakyReLU(0.2))
        self.gru = nn.GRU(cfg.hidden, cfg.hidden, batch_first=True, bidirectional=True)
        self.out = nn.Linear(2 * cfg.hidden, cfg.embed)

    def convolve(self, features: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
        """features (B, T, 137) normalised, frames (B,) valid lengths → (B, ⌊T/4⌋, hidden). Padding is zeroed
        before each convolution: what the convolution's own zero padding gives a clip alone."""
        x = features.transpose(1, 2)  # (B, 137, T)
        for conv in (self.conv1, self.conv2):
            x = x * (torch.arange(x.shape[-1], device=x.device)[None] < frames[:, None]).to(x)[:, None, :]
            x = conv(x)  # (B, hidden, ⌊T/2⌋) per convolution
            frames = frames // 2
        return x.transpose(1, 2)

    def forward(self, features: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
        """features (B, T, 137) normalised, frames (B,) valid lengths → (B, embed) unit vectors.
        A motion's embedding does not depend on the batch it is padded into: the convolutions see zeros past
        its frames, and the GRU runs over the floor(frames / 4) steps computed from real frames only (packed:
        the step counts go to the host, which pack_padded_sequence needs)."""
        x = self.convolve(features, frames)  # (B, ⌊T/4⌋, hidden)
        steps = (frames // 4).clamp(1, x.shape[1]).cpu()
        packed = nn.utils.rnn.pack_padded_sequence(x, steps, batch_first=True, enforce_sorted=False)
        _, last = self.gru(packed)  # (2, B, hidden): final state of each direction
        return F.normalize(self.out(torch.cat((last[0], last[1]), dim=-1)), dim=-1)


class TextProjection(nn.Module):
    def __init__(self, cfg: EvaluatorConfig):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(cfg.text_dim, cfg.hidden),
            nn.LeakyReLU(0.2),
            nn.Dropout(cfg.dropout),
            nn.Linear(cfg.hidden, cfg.embed),
        )

    def forward(self, text_embedding: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.net(text_embedding), dim=-1)


class Evaluator(nn.Module):
    def __init__(self, cfg: EvaluatorConfig):
        super().__init__()
        self.cfg = cfg
        self.motion = MotionEncoder(cfg)
        self.text = TextProjection(cfg)
        self.content_head = nn.Linear(cfg.embed, max(cfg.contents, 1))
        self.style_head = nn.Linear(cfg.embed, max(cfg.styles, 1))
        self.register_buffer("feature_mean", torch.zeros(EVAL_FEATURE_DIM))
        self.register_buffer("feature_std", torch.ones(EVAL_FEATURE_DIM))
        self.log_temperature = nn.Parameter(torch.tensor(-2.3))  # exp → 0.1

    def encode_motion(self, features: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
        return self.motion((features - self.feature_mean) / self.feature_std, frames)

    def loss(
        self,
        motion_emb: torch.Tensor,
        text_emb: torch.Tensor,
        group: torch.Tensor,
        content: torch.Tensor,
        style: torch.Tensor,
    ) -> dict[str, torch.Tensor]:
        """Symmetric InfoNCE where every pair of the same (content, style) group counts as a positive (their
        captions describe the same thing), plus cross-entropy of the content and style heads. A motion whose
        source has no style labels has style NO_STYLE and adds nothing to the style term."""
        logits = motion_emb @ text_emb.T / self.log_temperature.exp()  # (B, B)
        positive = (group[:, None] == group[None, :]).float()
        target = positive / positive.sum(1, keepdim=True)
        contrastive = 0.5 * (
            -(target * logits.log_softmax(1)).sum(1).mean() - (target.T * logits.log_softmax(0)).sum(0).mean()
        )
        content_ce = F.cross_entropy(self.content_head(motion_emb), content)
        labelled = style != NO_STYLE
        style_ce = (F.cross_entropy(self.style_head(motion_emb), style.clamp_min(0), reduction="none") * labelled).sum()
        style_ce = style_ce / labelled.sum().clamp_min(1)  # mean over the labelled motions (no host sync)
        return {"loss": contrastive + 0.5 * (content_ce + style_ce), "contrastive": contrastive, "content": content_ce}


# ---- loading a trained evaluator and embedding with it (the tables, and the training job's report) ----


def load_evaluator(directory: str | Path) -> tuple[Evaluator, dict]:
    """A trained evaluator and its vocabulary ({"contents": [...], "styles": [...], "text_encoder": ref})."""
    directory = Path(directory)
    if not (directory / "config.json").is_file():
        raise FileNotFoundError(
            f"no trained evaluator at {directory}: pass --evaluator DIR or set {EVALUATOR_ENV} (a checkout has one "
            "in models/evaluator; an installed package carries no weights)"
        )
    cfg = EvaluatorConfig(**json.loads((directory / "config.json").read_text()))
    model = Evaluator(cfg)
    model.load_state_dict(load_file(str(directory / "model.safetensors")))
    return model.eval(), json.loads((directory / "vocab.json").read_text())


@dataclass
class MotionSet:
    """Whole clips of one split on the canonical rig, as evaluator features, with labels and captions."""

    features: list[torch.Tensor]  # each (T−1, 137)
    captions: list[list[str]]
    content: list[str]
    style: list[str | None]  # None: the motion's source has no style labels
    weight: list[float]  # its source's sampling weight (the corpus config's)

    @staticmethod
    def load(data_dir: str | Path, split: str) -> MotionSet:
        ds = SkeleMotion(data_dir, split)
        feats = []
        for m in range(len(ds)):
            positions, lengths = ds.sequence(int(ds.sequences_of[m][0]))  # the corpus rig
            feats.append(
                evaluator_features(torch.from_numpy(positions)[None], torch.from_numpy(lengths)[None])[0].float()
            )
        return MotionSet(
            features=feats,
            captions=[m["captions"] for m in ds.motions],
            content=[m["content"] for m in ds.motions],
            style=[m["style"] for m in ds.motions],
            weight=[float(m.get("weight", 1.0)) for m in ds.motions],
        )


def pad_batch(features: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, T_max, 137) zero-padded features and (B,) frame counts."""
    frames = torch.tensor([len(f) for f in features])
    out = torch.zeros(len(features), int(frames.max()), features[0].shape[-1])
    for i, f in enumerate(features):
        out[i, : len(f)] = f
    return out, frames


@torch.no_grad()
def embed_motions(model: Evaluator, features: list[torch.Tensor], batch_size: int = 128) -> torch.Tensor:
    """(N, embed) unit embeddings of evaluator features of any lengths, padded in batches of `batch_size`."""
    out = []
    for start in range(0, len(features), batch_size):
        x, frames = pad_batch(features[start : start + batch_size])
        out.append(model.encode_motion(x, frames))
    return torch.cat(out)
