"""Skeleton-aware Residual VQ-VAE (SR-VAE), paper §3.2, Fig. 2a.

    encode:  M_in (B, T, J, 21), S_in (B, J, 11)
             → joint embedding (B, T, J, d_j) → K-GCA(S_in) → per-joint projection (B, T, J, C)
             → masked max over joints (B, T, C)   ← the skeleton-invariant latent
             → temporal conv stack, ×4 down (B, T/4, code_dim) → residual VQ → indices (B, T/4, Q)
    decode:  indices → Σ codes (B, T/4, code_dim) → temporal conv stack, ×4 up (B, T, C)
             → expansion to joints: W_h h_t + W_s S_tgt,j (B, T, J, d_j)
             → n_stages × [K-GCA(S_tgt) → per-joint temporal residual conv] → linear → M_tgt (B, T, J, 21)

Joint pooling is a masked max over joints (as SAME pools its graph): it is permutation- and joint-count-
invariant, so the latent cannot carry the skeleton's layout, and since the per-joint features carry the
topology features, each joint can own its own channels of the max, so little is lost against concatenation.
The temporal stacks follow MoMask (method-notes §1.1): conv k4 s2 + Resnet1D (dilations 9, 3, 1) per ×2.
The decoder's K-GCA layers sit at several decoding stages after the expansion to joints; each stage is
followed by a temporal residual conv shared by all joints, which smooths per-joint trajectories.

X in Eq. (4) is the per-joint embedding of M (width d_j), not M itself: Eq. (8)'s LayerNorm over the 21 raw
channels would erase each joint's feature magnitude.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from safetensors.torch import load_file, save_file
from torch import nn

from .config import dataclass_from_dict, read_config
from .features import (
    CONTACT,
    MOTION_DIM,
    RIC,
    ROOT,
    SKELETON_DIM,
    SKELETON_LENGTH,
    Normalizer,
    applicable_mask,
    place_body,
    positions_from_features,
    recover_root,
)
from .kgca import fusion_layer
from .kinematics import bone_vectors
from .metrics import foot_steps
from .rvq import ResidualVQ
from .skeleton import NUM_JOINTS


@dataclass
class SRVAEConfig:
    """SR-VAE sizes and loss weights; the ablation switches of Table 1 are `kgca_heads` (1 = single head),
    `use_kgca` (False = concatenate skeleton features), `num_quantizers` (1 = no RVQ) and `symmetric`
    (training decodes to the input skeleton)."""

    joint_dim: int = 128  # d_j, per-joint width (K-GCA's D)
    kgca_heads: int = 2
    kgca_head_dim: int = 64  # d_k
    use_kgca: bool = True
    encoder_kgca_layers: int = 1
    decoder_stages: int = 3  # K-GCA layers with the target skeleton in the decoder
    width: int = 512  # C, temporal conv width
    down_t: int = 2  # ×2 temporal downsamplings (2 → ×4)
    resnet_depth: int = 3
    dilation_growth: int = 3
    conv_dropout: float = 0.2
    code_dim: int = 512
    num_codes: int = 512
    num_quantizers: int = 6
    quantizer_dropout: float = 0.2
    ema_decay: float = 0.99
    commit_beta: float = 0.02
    position_lambda: float = 2.0
    velocity_lambda: float = 0.0  # not in the paper's Eq. (3): L1 on frame-to-frame joint displacements
    planted_foot_lambda: float = 0.0  # not in the paper either: L1 on the steps of feet the target plants
    direction_lambda: float = 0.0  # nor this: 1 − cos between predicted and target bone directions (MRO keeps them)
    # Not in the paper: the decoder adds a linear map of all 22 target bone lengths to every joint. The root's
    # own skeleton features are zeros, and with 2 K-GCA stages it sees 2 hops (hips, thighs), not the shins, so
    # the small decoder's root height followed the target's at slope 0.33 (runs of 2026-12-16).
    whole_skeleton: bool = False
    # Not in the paper either: every target joint also reads a linear map of the frame's latent of its own, added
    # to the map all joints share. Why: the small decoder broadcast one 32-d vector to all 22 joints, and dropped
    # what that vector could not hold. On `train` windows a linear probe on the codes recovers the wrist's and
    # the ankle's sideways position with R² 0.45 and 0.66; the decoder's R² was 0.01 (runs of 2026-12-16).
    per_joint_latent: bool = False
    symmetric: bool = False
    motion_dim: int = MOTION_DIM
    skeleton_dim: int = SKELETON_DIM

    @property
    def downsample(self) -> int:
        return 2**self.down_t

    @classmethod
    def from_dict(cls, data: dict) -> SRVAEConfig:
        return dataclass_from_dict(cls, data, "SR-VAE")

    @classmethod
    def from_yaml(cls, path: str | Path) -> SRVAEConfig:
        """From a YAML file: its `model:` section (configs/vae/*.yaml), or the whole file if it has none."""
        data = read_config(path)
        return cls.from_dict(data.get("model", data))

    def to_dict(self) -> dict:
        return asdict(self)

    def tokenizer_fields(self) -> dict:
        """The fields that shape the encoder and the codebooks, hence the tokens. Loss weights and decoder-only
        options are left out: a decoder retrained with `train.frozen` keeps the tokens of the original."""
        decoder_only = {"decoder_stages", "whole_skeleton", "per_joint_latent"}
        return {
            k: v for k, v in self.to_dict().items() if not k.endswith(("_lambda", "_beta")) and k not in decoder_only
        }


class ResConv1D(nn.Module):
    """MoMask's residual block on (N, C, T): act → conv k3 (dilated) → act → conv k1 → dropout → + x."""

    def __init__(self, channels: int, dilation: int = 1, dropout: float = 0.2):
        super().__init__()
        self.conv1 = nn.Conv1d(channels, channels, 3, padding=dilation, dilation=dilation)
        self.conv2 = nn.Conv1d(channels, channels, 1)
        self.dropout = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.dropout(self.conv2(F.relu(self.conv1(F.relu(x)))))


def resnet1d(channels: int, depth: int, growth: int, dropout: float) -> nn.Sequential:
    """Residual blocks with dilations growth^(depth−1) … growth^0 (9, 3, 1), MoMask's reversed order."""
    return nn.Sequential(*(ResConv1D(channels, growth**d, dropout) for d in reversed(range(depth))))


class JointTemporalBlock(nn.Module):
    """A ResConv1D over time applied to every joint with shared weights: (B, T, J, d) → (B, T, J, d)."""

    def __init__(self, dim: int, dropout: float):
        super().__init__()
        self.block = ResConv1D(dim, 1, dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, T, J, D = x.shape
        y = self.block(x.permute(0, 2, 3, 1).reshape(B * J, D, T))  # (B·J, d, T)
        return y.view(B, J, D, T).permute(0, 3, 1, 2)


class Encoder(nn.Module):
    def __init__(self, cfg: SRVAEConfig):
        super().__init__()
        d, C = cfg.joint_dim, cfg.width
        self.embed = nn.Linear(cfg.motion_dim, d)
        self.fusion = nn.ModuleList(
            fusion_layer(d, cfg.skeleton_dim, cfg.use_kgca, cfg.kgca_heads, cfg.kgca_head_dim)
            for _ in range(cfg.encoder_kgca_layers)
        )
        self.joint_mlp = nn.Sequential(nn.Linear(d, 2 * d), nn.ReLU(), nn.Linear(2 * d, d))
        self.project = nn.Linear(d, C)
        blocks: list[nn.Module] = [nn.Conv1d(C, C, 3, padding=1), nn.ReLU()]
        for _ in range(cfg.down_t):
            blocks += [
                nn.Conv1d(C, C, 4, stride=2, padding=1),
                resnet1d(C, cfg.resnet_depth, cfg.dilation_growth, cfg.conv_dropout),
            ]
        blocks.append(nn.Conv1d(C, cfg.code_dim, 3, padding=1))
        self.temporal = nn.Sequential(*blocks)

    def forward(self, motion: torch.Tensor, skel: torch.Tensor, joint_mask: torch.Tensor | None) -> torch.Tensor:
        """motion (B, T, J, 21), skel (B, J, 11), joint_mask (B, J) → latent (B, T // 4, code_dim)."""
        x = self.embed(motion)  # (B, T, J, d)
        for layer in self.fusion:
            x = layer(x, skel, joint_mask)
        x = self.project(x + self.joint_mlp(x))  # (B, T, J, C)
        if joint_mask is not None:
            x = x.masked_fill(~joint_mask[:, None, :, None], float("-inf"))
        pooled = x.amax(dim=2)  # (B, T, C)
        return self.temporal(pooled.transpose(1, 2)).transpose(1, 2)  # (B, T/4, code_dim)


class Decoder(nn.Module):
    def __init__(self, cfg: SRVAEConfig):
        super().__init__()
        d, C = cfg.joint_dim, cfg.width
        blocks: list[nn.Module] = [nn.Conv1d(cfg.code_dim, C, 3, padding=1), nn.ReLU()]
        for _ in range(cfg.down_t):
            blocks += [
                resnet1d(C, cfg.resnet_depth, cfg.dilation_growth, cfg.conv_dropout),
                nn.Upsample(scale_factor=2, mode="nearest"),
                nn.Conv1d(C, C, 3, padding=1),
            ]
        blocks += [nn.Conv1d(C, C, 3, padding=1), nn.ReLU()]
        self.temporal = nn.Sequential(*blocks)
        self.expand_latent = nn.Linear(C, d)  # W_h
        self.expand_skel = nn.Linear(cfg.skeleton_dim, d)  # W_s: the target joint's identity and bones
        self.expand_body = nn.Linear(NUM_JOINTS, d) if cfg.whole_skeleton else None  # all bone lengths
        self.expand_joint = nn.Linear(C, NUM_JOINTS * d) if cfg.per_joint_latent else None  # W_h per joint
        for added in (self.expand_body, self.expand_joint):  # zero: a decoder trained without them starts unchanged
            if added is not None:  # (--init-from)
                nn.init.zeros_(added.weight)
                nn.init.zeros_(added.bias)
        self.fusion = nn.ModuleList(
            fusion_layer(d, cfg.skeleton_dim, cfg.use_kgca, cfg.kgca_heads, cfg.kgca_head_dim)
            for _ in range(cfg.decoder_stages)
        )
        self.stages = nn.ModuleList(JointTemporalBlock(d, cfg.conv_dropout) for _ in range(cfg.decoder_stages))
        self.out = nn.Linear(d, cfg.motion_dim)

    def forward(self, latent: torch.Tensor, skel: torch.Tensor, joint_mask: torch.Tensor | None) -> torch.Tensor:
        """latent (B, N, code_dim), skel (B, J, 11) target → features (B, 4N, J, 21)."""
        h = self.temporal(latent.transpose(1, 2)).transpose(1, 2)  # (B, 4N, C)
        x = self.expand_latent(h)[:, :, None, :] + self.expand_skel(skel)[:, None, :, :]  # (B, 4N, J, d)
        if self.expand_body is not None:
            x = x + self.expand_body(skel[..., SKELETON_LENGTH])[:, None, None, :]  # (B, 1, 1, d) to every joint
        if self.expand_joint is not None:
            x = x + self.expand_joint(h).unflatten(-1, (NUM_JOINTS, -1))  # (B, 4N, J, d), one map per joint
        for fusion, stage in zip(self.fusion, self.stages):
            x = stage(fusion(x, skel, joint_mask))
        return self.out(x)


@dataclass
class SRVAEOutput:
    features: torch.Tensor  # (B, T, J, 21) predicted target features, normalised
    commit_loss: torch.Tensor  # ()
    perplexity: torch.Tensor  # (Q,)
    indices: torch.Tensor  # (B, T/4, Q), −1 for dropped layers


class SRVAE(nn.Module):
    def __init__(self, config: SRVAEConfig):
        super().__init__()
        self.config = config
        self.encoder = Encoder(config)
        self.quantizer = ResidualVQ(
            config.num_quantizers, config.num_codes, config.code_dim, config.ema_decay, config.quantizer_dropout
        )
        self.decoder = Decoder(config)

    def _check(self, motion: torch.Tensor, skel: torch.Tensor) -> None:
        cfg = self.config
        if motion.dim() != 4 or motion.shape[-1] != cfg.motion_dim:
            raise ValueError(f"motion must be (B, T, J, {cfg.motion_dim}), got {tuple(motion.shape)}")
        if skel.shape != (motion.shape[0], motion.shape[2], cfg.skeleton_dim):
            raise ValueError(f"skeleton must be (B, J, {cfg.skeleton_dim}) matching motion, got {tuple(skel.shape)}")
        if motion.shape[1] < cfg.downsample:
            raise ValueError(f"motion needs at least {cfg.downsample} frames, got {motion.shape[1]}")

    @torch.no_grad()
    def encode(
        self, motion: torch.Tensor, skeleton: torch.Tensor, joint_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """motion (B, T, 22, 21) normalised, skeleton (B, 22, 11) → indices (B, T // 4, Q) long, all layers."""
        self._check(motion, skeleton)
        latent = self.encoder(motion, skeleton, joint_mask)
        return self.quantizer.quantize_indices(latent)

    @torch.no_grad()
    def decode(
        self, indices: torch.Tensor, skeleton: torch.Tensor, joint_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """indices (B, N, Q') (−1 = unused layer) and target skeleton (B, 22, 11) → (B, 4N, 22, 21) normalised."""
        if indices.dim() != 3 or indices.shape[-1] > self.quantizer.num_quantizers:
            raise ValueError(f"indices must be (B, N, ≤{self.quantizer.num_quantizers}), got {tuple(indices.shape)}")
        if skeleton.dim() != 3 or skeleton.shape[0] != indices.shape[0]:
            raise ValueError(f"skeleton must be (B, J, {self.config.skeleton_dim}), got {tuple(skeleton.shape)}")
        return self.decoder(self.quantizer.decode_indices(indices), skeleton, joint_mask)

    def forward(self, motion_in: torch.Tensor, skel_in: torch.Tensor, skel_tgt: torch.Tensor,
                joint_mask: torch.Tensor | None = None) -> SRVAEOutput:  # fmt: skip
        """Training pass: motion on S_in → tokens → motion on S_tgt. T must be a multiple of 4."""
        self._check(motion_in, skel_in)
        if motion_in.shape[1] % self.config.downsample:
            raise ValueError(f"training windows need a multiple of {self.config.downsample} frames")
        q = self.quantizer(self.encoder(motion_in, skel_in, joint_mask))
        features = self.decoder(q.quantized, skel_tgt, joint_mask)
        return SRVAEOutput(features, q.commit_loss, q.perplexity, q.indices)

    def num_parameters(self) -> dict[str, int]:
        """Trainable parameters per part (the codebooks are EMA buffers, counted separately)."""
        count = {name: sum(p.numel() for p in getattr(self, name).parameters()) for name in ("encoder", "decoder")}
        count["total"] = count["encoder"] + count["decoder"]
        count["codebook_entries"] = sum(b.numel() for n, b in self.quantizer.named_buffers() if n.endswith("codebook"))
        return count

    # ---- persistence: safetensors weights + JSON config + normaliser stats ----

    def save_pretrained(
        self, directory: str | Path, normalizer: Normalizer, dtype: torch.dtype = torch.float32
    ) -> None:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        save_file(weights_state(self, dtype), str(directory / "model.safetensors"))
        save_file(normalizer.state_dict(), str(directory / "normalizer.safetensors"))
        (directory / "config.json").write_text(json.dumps(self.config.to_dict(), indent=2) + "\n")

    @classmethod
    def from_pretrained(cls, directory: str | Path, device: str | torch.device = "cpu") -> tuple[SRVAE, Normalizer]:
        directory = Path(directory)
        config = SRVAEConfig.from_dict(json.loads((directory / "config.json").read_text()))
        model = cls(config)
        model.load_state_dict(load_file(str(directory / "model.safetensors")))
        stats = load_file(str(directory / "normalizer.safetensors"))
        return model.to(device).eval(), Normalizer(mean=stats["mean"], std=stats["std"])


def weights_state(module: nn.Module, dtype: torch.dtype = torch.float32) -> dict[str, torch.Tensor]:
    """A module's tensors for a safetensors file, floating-point ones stored as `dtype` (float16 halves a
    bundle; loading casts them back to the model's float32)."""
    return {
        k: (v.to(dtype) if v.is_floating_point() else v).detach().cpu().contiguous()
        for k, v in module.state_dict().items()
    }


def sr_vae_loss(out: SRVAEOutput, target: torch.Tensor, normalizer: Normalizer, config: SRVAEConfig,
                joint_mask: torch.Tensor | None = None) -> dict[str, torch.Tensor]:  # fmt: skip
    """Eq. (3): L1 on the applicable target features (squared error on contacts) + β·commitment + λ·L1 on joint
    positions, plus three terms of our own: λ_vel·L1 on the joints' frame-to-frame displacements (a velocity
    term as MoMask's VQ-VAE has), λ_foot·L1 on the horizontal steps of the predicted feet wherever the
    target's foot is planted (grounded and not sliding, by the skating metric's own thresholds), and
    λ_dir·(1 − cos) between predicted and target bone directions (`_bone_direction_error`).

    Why: without the velocity term the recovered positions were right on average but their per-frame
    displacements were nearly noise (L1 error 8.7 mm/frame against a true mean of 10.0 on the bundle of
    2026-12-15), which is jitter. With it, decoded stance feet still slid at a median 0.7 m/s (real: 0.002),
    a skating ratio of 0.48 against 0.08: the foot joints are 4 of 22 in the velocity mean, and an error
    spread over the body costs the same as one that makes the feet slide. The foot term is 5 in
    configs/vae/small.yaml: retraining the decoder alone with it cut the decoded skating 0.38 → 0.25 at the same
    action accuracy. At 20 on the whole model (session 4) it had cost R-precision and smoothness
    (models/default/MODEL_CARD.md).

    The predicted positions in these terms turn the predicted body by the *target's* heading and set it on the
    predicted root path (`_loss_positions`). Why: the heading is the integral of the yaw-velocity channel, so
    a position loss on the predicted heading is periodic in it. A decoder that spins a full turn is then in a
    local minimum, since any slower spin leaves the body facing the wrong way. The bundles up to 2026-12-16
    were trained that way and turned waving motions by 360° in under a second (57 % of 64-frame training
    windows). The yaw channel is still learned by the feature term, and the heading still moves the root
    path, which is where it matters for walks.

    target (B, T, J, 21) normalised. Positions are recovered differentiably from the denormalised features,
    in metres."""
    mask = applicable_mask().to(target.device).to(target.dtype)[None, None]  # (1, 1, J, 21)
    if joint_mask is not None:
        mask = mask * joint_mask[:, None, :, None].to(target.dtype)  # (B, 1, J, 21)
    mask = mask.expand(target.shape)
    error = out.features - target
    # The binary contact channel takes a squared error: its minimiser is the contact probability, where L1's
    # is the majority label (measured: an L1-trained decoder called every step "planted").
    is_contact = torch.zeros(error.shape[-1], dtype=torch.bool, device=error.device)
    is_contact[CONTACT] = True
    per_entry = torch.where(is_contact, error.square(), error.abs())
    features = (per_entry * mask).sum() / mask.sum()
    pred_pos, true_pos = _loss_positions(
        normalizer.denormalize(out.features.float()), normalizer.denormalize(target.float())
    )
    pos_err = pred_pos - true_pos  # (B, T, J, 3)
    vel_err = pos_err[:, 1:] - pos_err[:, :-1]  # (B, T−1, J, 3) error of the per-frame displacements
    positions, velocities = _joint_mean(pos_err.abs(), joint_mask), _joint_mean(vel_err.abs(), joint_mask)
    planted_feet = _planted_foot_slide(pred_pos, true_pos)
    directions = _bone_direction_error(pred_pos, true_pos, joint_mask)
    total = (features + config.commit_beta * out.commit_loss + config.position_lambda * positions
             + config.velocity_lambda * velocities + config.planted_foot_lambda * planted_feet
             + config.direction_lambda * directions)  # fmt: skip
    return {"loss": total, "features": features, "commit": out.commit_loss, "positions": positions,
            "velocities": velocities, "planted_feet": planted_feet, "directions": directions}  # fmt: skip


def _bone_direction_error(
    pred_pos: torch.Tensor, true_pos: torch.Tensor, joint_mask: torch.Tensor | None
) -> torch.Tensor:
    """Mean 1 − cos between predicted and target bone vectors (parent → joint) over the bones present, from
    positions (B, T, J, 3). Every bone counts the same, however short: MRO keeps each predicted direction, and a
    2 cm error on a 5 cm pelvis-to-hip bone turns the whole leg, yet costs little in the position terms."""
    cos = F.cosine_similarity(bone_vectors(pred_pos)[..., 1:, :], bone_vectors(true_pos)[..., 1:, :], dim=-1, eps=1e-6)
    error = 1.0 - cos  # (B, T, J − 1), bone j − 1 ends at joint j
    return _joint_mean(error[..., None], None if joint_mask is None else joint_mask[:, 1:])


def _loss_positions(pred: torch.Tensor, true: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Positions (B, T, J, 3) for the loss from denormalised features (B, T, J, 21): the predicted body turned
    by the target's heading on the predicted root path, and the target's own positions."""
    true_heading, _ = recover_root(true[..., 0, ROOT])  # (B, T, 4)
    _, pred_path = recover_root(pred[..., 0, ROOT])  # (B, T, 3)
    return place_body(true_heading, pred_path, pred[..., 1:, RIC]), positions_from_features(true)


def _planted_foot_slide(pred_pos: torch.Tensor, true_pos: torch.Tensor) -> torch.Tensor:
    """Mean |x|, |z| step (metres/frame) of the predicted foot joints over the steps (B, T−1, F) in which the
    target's foot is planted; 0 when no foot is planted. Positions (B, T, J, 3)."""
    grounded, sliding, _ = foot_steps(true_pos)  # (B, T−1, F) each
    planted = grounded & ~sliding
    _, _, pred_step = foot_steps(pred_pos)  # (B, T−1, F, 2)
    weight = planted[..., None].to(pred_step.dtype).expand(pred_step.shape)
    return (pred_step.abs() * weight).sum() / weight.sum().clamp_min(1.0)


def _joint_mean(values: torch.Tensor, joint_mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of (B, T, J, C) over the joints present (all of them without a mask (B, J))."""
    if joint_mask is None:
        return values.mean()
    weight = joint_mask[:, None, :, None].to(values.dtype).expand(values.shape)
    return (values * weight).sum() / weight.sum()
