"""The bidirectional transformer shared by the masked and the residual transformer (MoMask's backbone).

Sequence = [text condition token, extra prefix tokens..., motion tokens...], sinusoidal positions on the
motion tokens, a post-LN GELU `nn.TransformerEncoder`, and an output MLP on the motion positions. The two
token models differ only in what they feed in (token ids vs. sums of lower-layer embeddings) and in their
heads, which live in their own files.

`word_attention` adds, after every encoder layer, cross-attention from the sequence to the caption's word-piece
features (plus one learnt "no word" slot, so an unconditional row still has a key to attend to), scaled by
tanh of a per-layer gate that starts at 0. Why: one pooled sentence vector blurs words such as "left" and
"wave"; the gate at 0 makes a new model exactly the pooled-only one, so it can start from trained weights.

The inference paths of the token models slice with narrow/select/unsqueeze rather than Python indexing: on a
CPU-only build, Python indexing of a tensor on the fake CUDA device of tests/fake_cuda.py asks for CUDA hooks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

from .config import dataclass_from_dict


@dataclass
class TokenTransformerConfig:
    """Sizes of one token transformer. The paper: 6 layers, 6 heads, 384 wide (MoMask: 8 layers, ff 1024)."""

    d_model: int = 384
    n_heads: int = 6
    n_layers: int = 6
    d_ff: int = 1024
    dropout: float = 0.2
    cond_drop: float = 0.1  # probability of training a sample unconditionally (classifier-free guidance)
    max_tokens: int = 49  # 196 frames / 4
    word_attention: bool = False  # gated cross-attention to the caption's word-piece features (module doc)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TokenTransformerConfig:
        return dataclass_from_dict(cls, data, "transformer")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def classifier_free_guidance(
    forward: Callable[[torch.Tensor], torch.Tensor],
    text: torch.Tensor,
    scale: torch.Tensor,
    conditional_only: bool | None = None,
) -> torch.Tensor:
    """u + s·(c − u) with per-sample scales s (B,) on the text's device. forward(conditions) runs the network on
    its inputs stacked as many times as `conditions` (k·B, text_dim) asks and returns (k·B, N, K) logits. Rows with
    s = 1 get c itself, and a batch where every s is 1 skips the unconditional pass (half the work).
    conditional_only: whether every s is 1, if the caller knows it on the host (None: read from `scale`, a
    host sync on a GPU)."""
    B = text.shape[0]
    if conditional_only is None:
        conditional_only = bool((scale == 1).all())
    if conditional_only:
        return forward(text)
    logits = forward(torch.cat((text, torch.zeros_like(text))))  # conditional rows, then unconditional
    cond, uncond = logits.split(B)
    s = scale.view(B, 1, 1)
    return torch.where(s == 1, cond, uncond + s * (cond - uncond))


def sinusoidal_positions(length: int, dim: int) -> torch.Tensor:
    """(length, dim) fixed sin/cos position table (Vaswani et al.)."""
    pos = torch.arange(length, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    table = torch.zeros(length, dim)
    table[:, 0::2] = torch.sin(pos * freq)
    table[:, 1::2] = torch.cos(pos * freq)[:, : dim // 2]
    return table


class TokenTransformer(nn.Module):
    """Text-conditioned bidirectional encoder over a padded batch of motion-token embeddings."""

    def __init__(self, config: TokenTransformerConfig, text_dim: int):
        super().__init__()
        self.config = config
        d = config.d_model
        self.cond_proj = nn.Linear(text_dim, d)
        self.register_buffer("positions", sinusoidal_positions(config.max_tokens, d), persistent=False)
        self.input_drop = nn.Dropout(config.dropout)
        layer = nn.TransformerEncoderLayer(
            d, config.n_heads, config.d_ff, config.dropout, activation="gelu", batch_first=True, norm_first=False
        )
        self.encoder = nn.TransformerEncoder(layer, config.n_layers, enable_nested_tensor=False)
        self.out = nn.Sequential(nn.Linear(d, d), nn.GELU(), nn.LayerNorm(d, eps=1e-12))
        if config.word_attention:
            self.word_proj = nn.Sequential(nn.LayerNorm(text_dim), nn.Linear(text_dim, d))
            self.no_word = nn.Parameter(torch.zeros(1, 1, d))
            self.word_norms = nn.ModuleList(nn.LayerNorm(d) for _ in range(config.n_layers))
            self.word_attn = nn.ModuleList(
                nn.MultiheadAttention(d, config.n_heads, dropout=config.dropout, batch_first=True)
                for _ in range(config.n_layers)
            )
            self.word_gates = nn.Parameter(torch.zeros(config.n_layers))

    def drop_condition(
        self, text: torch.Tensor, words_valid: torch.Tensor | None = None, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """With probability cond_drop per sample (training only), zero its text embedding and hide its words."""
        if not self.training or self.config.cond_drop <= 0:
            return text, words_valid
        keep = torch.rand(text.shape[0], 1, device=text.device, generator=generator) >= self.config.cond_drop
        return text * keep.to(text), None if words_valid is None else words_valid & keep

    def forward(
        self,
        x: torch.Tensor,
        text: torch.Tensor,
        valid: torch.Tensor,
        prefix: torch.Tensor | None = None,
        words: torch.Tensor | None = None,
        words_valid: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """x: (B, N, d) token embeddings; text: (B, text_dim), all-zero = unconditional; valid: (B, N) bool,
        False at padding; prefix: (B, P, d) extra tokens after the condition; words: (B, L, text_dim) word-piece
        features with words_valid (B, L) bool, all False = unconditional (`word_attention` models only).
        Returns (B, N, d)."""
        B, N, _ = x.shape
        x = x + self.positions.narrow(0, 0, N)
        parts = [self.cond_proj(text).unsqueeze(1)]  # (B, 1, d)
        if prefix is not None:
            parts.append(prefix)
        n_prefix = sum(p.shape[1] for p in parts)
        seq = self.input_drop(torch.cat(parts + [x], dim=1))  # (B, n_prefix + N, d)
        # Additive key mask, −inf = ignore this key, made once: the layers would each convert a boolean one again.
        pad = torch.cat((seq.new_zeros(B, n_prefix), torch.where(valid, 0.0, -torch.inf).to(seq.dtype)), dim=1)
        if self.config.word_attention:
            if words is None or words_valid is None:
                raise ValueError("a word_attention model needs the caption's word features")
            keys = torch.cat((self.no_word.expand(B, 1, -1), self.word_proj(words)), dim=1)  # (B, 1 + L, d)
            ignore = torch.cat((words_valid.new_zeros(B, 1), ~words_valid), dim=1)  # the no-word slot is never hidden
        h = seq
        for i, layer in enumerate(self.encoder.layers):
            h = layer(h, src_key_padding_mask=pad)
            if self.config.word_attention:
                q = self.word_norms[i](h)
                gate = torch.tanh(self.word_gates.select(0, i))
                h = h + gate * self.word_attn[i](q, keys, keys, key_padding_mask=ignore)[0]
        return self.out(h.narrow(1, n_prefix, N))  # (B, N, d)
