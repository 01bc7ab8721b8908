"""Residual vector quantisation with EMA codebooks (MoMask-style, written for this project).

Hand-written rather than `vector-quantize-pytorch`: that library's defaults differ from MoMask's on decay,
rotation trick, commitment weight and dropout semantics (method-notes §5), and its einx dependency churns;
the semantics below fit in one file and are tested mechanism by mechanism.

    residual r⁰ = x
    layer v:  b^v = nearest code of r^v,  r^{v+1} = r^v − b^v,   quantized = Σ_v b^v
    commitment = Σ_v mean ‖r^v − sg[b^v]‖²                       (paper Eq. 3 sums over layers)
    gradient: straight-through, quantized_st = x + sg[quantized − x]

Codebook learning is by exponential moving average (no codebook loss), per layer:
    init:   on the first training batch, codes are random encoder vectors of that batch
    update: code_sum ← μ·code_sum + (1−μ)·Σ assigned vectors,  code_count ← μ·code_count + (1−μ)·counts
            codebook = code_sum / code_count
    reset:  a code whose code_count < 1 is dead; it is replaced by a random encoder vector of the batch and
            its statistics restart as (that vector, count 1)
Quantizer dropout: with probability p per forward pass, a k ~ U{0..Q−1} is drawn and only layers 0..k run;
the indices of the dropped layers are −1, which `decode_indices` maps to zero vectors.

Under torch.distributed the EMA statistics are summed over ranks and the random choices (dropout draw, init
and reset vectors) come from rank 0, so every rank keeps an identical codebook without broadcasting buffers.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import nn


def _distributed() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def _all_reduce_sum(t: torch.Tensor) -> torch.Tensor:
    if _distributed():
        dist.all_reduce(t)
    return t


def _from_rank0(t: torch.Tensor) -> torch.Tensor:
    if _distributed():
        dist.broadcast(t, src=0)
    return t


class EMAQuantizer(nn.Module):
    """One codebook of `num_codes` × `dim`, updated by EMA with dead-code reset. No parameters, only buffers."""

    def __init__(self, num_codes: int, dim: int, decay: float = 0.99):
        super().__init__()
        self.num_codes, self.dim, self.decay = num_codes, dim, decay
        self.register_buffer("codebook", torch.zeros(num_codes, dim))
        self.register_buffer("code_sum", torch.zeros(num_codes, dim))
        self.register_buffer("code_count", torch.ones(num_codes))
        self.register_buffer("initialised", torch.tensor(False))

    def _random_vectors(self, x: torch.Tensor, n: int) -> torch.Tensor:
        """(n, dim) random rows of x (N, dim), tiled with tiny noise when N < n; the same on every rank."""
        if x.shape[0] < n:
            reps = (n + x.shape[0] - 1) // x.shape[0]
            x = x.repeat(reps, 1)
            x = x + torch.randn_like(x) * (0.01 / self.dim**0.5)
        picked = x[torch.randperm(x.shape[0], device=x.device)[:n]].contiguous()
        return _from_rank0(picked)

    def nearest(self, x: torch.Tensor) -> torch.Tensor:
        """(N,) index of the nearest code (squared L2) of each row of x (N, dim)."""
        dist2 = x.pow(2).sum(-1, keepdim=True) - 2 * x @ self.codebook.t() + self.codebook.pow(2).sum(-1)[None]
        return dist2.argmin(dim=-1)

    @torch.no_grad()
    def _update(self, x: torch.Tensor, indices: torch.Tensor) -> None:
        onehot = F.one_hot(indices, self.num_codes).to(x.dtype)  # (N, K)
        counts = _all_reduce_sum(onehot.sum(0))  # (K,)
        sums = _all_reduce_sum(onehot.t() @ x)  # (K, dim)
        self.code_count.mul_(self.decay).add_(counts, alpha=1 - self.decay)
        self.code_sum.mul_(self.decay).add_(sums, alpha=1 - self.decay)
        dead = self.code_count < 1.0  # (K,)
        fresh = self._random_vectors(x, self.num_codes)
        self.code_sum.copy_(torch.where(dead[:, None], fresh, self.code_sum))
        self.code_count.copy_(torch.where(dead, torch.ones_like(self.code_count), self.code_count))
        self.codebook.copy_(self.code_sum / self.code_count[:, None])

    @torch.no_grad()
    def _init_from(self, x: torch.Tensor) -> None:
        vectors = self._random_vectors(x, self.num_codes)
        self.codebook.copy_(vectors)
        self.code_sum.copy_(vectors)
        self.code_count.fill_(1.0)
        self.initialised.fill_(True)

    @torch.no_grad()
    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """x (N, dim) → code vectors (N, dim), indices (N,), perplexity (); in training also learns."""
        if self.training and not bool(self.initialised):
            self._init_from(x)
        indices = self.nearest(x)
        if self.training:
            self._update(x, indices)
        codes = F.embedding(indices, self.codebook)  # after the update, as MoMask does
        # counted by index_add_, not bincount: bincount's output size depends on the values (a host sync on a GPU)
        usage = x.new_zeros(self.num_codes).index_add_(0, indices, x.new_ones(indices.shape))
        p = usage / usage.sum().clamp_min(1.0)
        perplexity = torch.exp(-(p * torch.log(p + 1e-10)).sum())
        return codes, indices, perplexity


@dataclass
class RVQOutput:
    quantized: torch.Tensor  # (B, N, dim) straight-through: value Σ codes, gradient of the input
    indices: torch.Tensor  # (B, N, Q) long, −1 for dropped layers
    commit_loss: torch.Tensor  # () sum over active layers
    perplexity: torch.Tensor  # (Q,) per layer, 0 for dropped layers


class ResidualVQ(nn.Module):
    """Q stacked EMA quantizers on successive residuals, with quantizer dropout."""

    def __init__(self, num_quantizers: int = 6, num_codes: int = 512, dim: int = 512, decay: float = 0.99,
                 dropout: float = 0.2):  # fmt: skip
        super().__init__()
        self.layers = nn.ModuleList(EMAQuantizer(num_codes, dim, decay) for _ in range(num_quantizers))
        self.dropout = dropout

    @property
    def num_quantizers(self) -> int:
        return len(self.layers)

    def _active_layers(self, device: torch.device) -> int:
        """How many layers run in this forward pass (all in eval; truncated with probability `dropout`)."""
        if not self.training or self.dropout <= 0 or self.num_quantizers == 1:
            return self.num_quantizers
        draw = torch.rand((), device=device)
        k = torch.randint(0, self.num_quantizers, (), device=device)
        n = torch.where(draw < self.dropout, k + 1, torch.tensor(self.num_quantizers, device=device))
        return int(_from_rank0(n))

    def forward(self, x: torch.Tensor, n_layers: int | None = None) -> RVQOutput:
        """x (B, N, dim); `n_layers` forces the number of active layers (tests, coarse encodings)."""
        with torch.autocast(device_type=x.device.type, enabled=False):  # distances and EMA in float32
            return self._quantize(x, self._active_layers(x.device) if n_layers is None else n_layers)

    def _quantize(self, x: torch.Tensor, active: int) -> RVQOutput:
        B, N, D = x.shape
        flat = x.reshape(B * N, D).float()
        residual = flat.detach()
        summed = torch.zeros_like(flat)
        indices = torch.full((B * N, self.num_quantizers), -1, dtype=torch.long, device=x.device)
        perplexity = torch.zeros(self.num_quantizers, device=x.device)
        commit = flat.new_zeros(())
        for v, layer in enumerate(self.layers[:active]):
            # commitment of layer v: r^v (with gradient through x, minus the stopped earlier codes) vs sg[b^v]
            r_v = flat - summed
            codes, idx, perplexity[v] = layer(residual)
            commit = commit + F.mse_loss(r_v, codes)
            indices[:, v] = idx
            summed = summed + codes
            residual = residual - codes
        quantized = flat + (summed - flat).detach()  # straight-through
        return RVQOutput(quantized.view(B, N, D).to(x.dtype), indices.view(B, N, -1), commit, perplexity)

    @torch.no_grad()
    def quantize_indices(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, N, dim) → indices (B, N, Q) of all layers, without learning (inference tokenisation)."""
        residual = x.reshape(-1, x.shape[-1]).float()
        indices = []
        for layer in self.layers:
            idx = layer.nearest(residual)
            residual = residual - F.embedding(idx, layer.codebook)
            indices.append(idx)
        return torch.stack(indices, -1).view(*x.shape[:-1], -1)

    def decode_indices(self, indices: torch.Tensor) -> torch.Tensor:
        """(B, N, Q') indices (Q' ≤ Q, −1 = dropped layer) → (B, N, dim) sum of the selected codes."""
        out = None
        for v in range(indices.shape[-1]):
            idx = indices[..., v]
            codes = F.embedding(idx.clamp_min(0), self.layers[v].codebook) * (idx >= 0)[..., None]
            out = codes if out is None else out + codes
        return out
