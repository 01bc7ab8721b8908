"""Masked transformer: base-layer (layer 0) motion tokens from text, paper §3.3 (MoMask's design).

Training: a cosine-scheduled fraction of each clip's tokens is hidden with BERT-style corruption and the
network predicts the originals at those positions. Inference (model/pipeline.py) starts from all-[MASK] and
fills the clip in a few steps, keeping the confident predictions. Vocabulary: the SR-VAE's K codes, then
[MASK] = K and [PAD] = K + 1.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .token_transformer import TokenTransformer, TokenTransformerConfig, classifier_free_guidance

RANDOM_TOKEN_PROB = 0.1  # BERT corruption of a masked position: 10 % random code,
MASK_TOKEN_PROB = 0.88  # of the rest 88 % [MASK] (79.2 % overall), the remaining 10.8 % left unchanged


def cosine_schedule(t: torch.Tensor) -> torch.Tensor:
    """Fraction of tokens masked at progress t ∈ [0, 1]: cos(πt/2), from all masked to none."""
    return torch.cos(t * math.pi / 2)


class MaskTransformer(nn.Module):
    def __init__(self, config: TokenTransformerConfig, num_tokens: int, text_dim: int):
        super().__init__()
        self.config = config
        self.num_tokens = num_tokens
        self.mask_id = num_tokens
        self.pad_id = num_tokens + 1
        self.token_emb = nn.Embedding(num_tokens + 2, config.d_model)
        self.backbone = TokenTransformer(config, text_dim)
        self.head = nn.Linear(config.d_model, num_tokens)  # never predicts [MASK] or [PAD]

    def forward(
        self,
        ids: torch.Tensor,
        text: torch.Tensor,
        valid: torch.Tensor,
        words: torch.Tensor | None = None,
        words_valid: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """ids: (B, N) codes / [MASK] / [PAD]; text: (B, text_dim), zeros = unconditional; valid: (B, N);
        words (B, L, text_dim), words_valid (B, L): the caption's word pieces (`word_attention` only).
        Returns logits (B, N, K)."""
        return self.head(self.backbone(self.token_emb(ids), text, valid, words=words, words_valid=words_valid))

    def guided_logits(
        self,
        ids: torch.Tensor,
        text: torch.Tensor,
        valid: torch.Tensor,
        scale: torch.Tensor,
        words: torch.Tensor | None = None,
        words_valid: torch.Tensor | None = None,
        conditional_only: bool | None = None,
    ) -> torch.Tensor:
        """Classifier-free guidance with per-sample scales s (B,), conditional and unconditional rows in one
        batched forward (`classifier_free_guidance`, which takes conditional_only); unconditional rows see no
        words. Returns (B, N, K)."""
        B = ids.shape[0]

        def forward(conditions: torch.Tensor) -> torch.Tensor:
            k = conditions.shape[0] // B  # 1: conditional rows only; 2: conditional, then unconditional
            shown = None if words_valid is None else torch.cat((words_valid, torch.zeros_like(words_valid))[:k])
            shown_words = None if words is None else words.repeat(k, 1, 1)
            return self(ids.repeat(k, 1), conditions, valid.repeat(k, 1), shown_words, shown)

        return classifier_free_guidance(forward, text, scale, conditional_only)

    def corrupt(
        self, ids: torch.Tensor, lengths: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Training input for codes ids (B, N) of clips with `lengths` (B,) tokens: a cos(πτ/2) share
        (τ ~ U(0, 1), at least one) of each clip's real tokens is chosen and BERT-corrupted; padding becomes
        [PAD]. Returns (input ids (B, N), chosen (B, N) bool)."""
        B, N = ids.shape
        dev = ids.device
        valid = torch.arange(N, device=dev)[None] < lengths[:, None]
        ratio = cosine_schedule(torch.rand(B, device=dev, generator=generator))
        n_mask = (ratio * lengths).round().clamp(min=1)
        order = torch.rand(B, N, device=dev, generator=generator).masked_fill(~valid, 2.0)
        rank = order.argsort(dim=1).argsort(dim=1)  # random rank of each real position, padding last
        chosen = (rank < n_mask[:, None]) & valid
        r = torch.rand(B, N, device=dev, generator=generator)
        random_ids = torch.randint(0, self.num_tokens, (B, N), device=dev, generator=generator)
        x = torch.where(chosen & (r < RANDOM_TOKEN_PROB), random_ids, ids)
        to_mask = (
            chosen & (r >= RANDOM_TOKEN_PROB) & (r < RANDOM_TOKEN_PROB + (1 - RANDOM_TOKEN_PROB) * MASK_TOKEN_PROB)
        )
        x = x.masked_fill(to_mask, self.mask_id).masked_fill(~valid, self.pad_id)
        return x, chosen

    def loss(
        self,
        ids: torch.Tensor,
        text: torch.Tensor,
        lengths: torch.Tensor,
        generator: torch.Generator | None = None,
        words: torch.Tensor | None = None,
        words_valid: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Cross-entropy on the chosen positions, with condition dropout. Returns (loss, accuracy)."""
        x, chosen = self.corrupt(ids, lengths, generator)
        valid = x != self.pad_id
        text, words_valid = self.backbone.drop_condition(text, words_valid, generator)
        logits = self(x, text, valid, words, words_valid)
        target = ids[chosen]
        pred = logits[chosen]
        return F.cross_entropy(pred, target), (pred.argmax(-1) == target).float().mean()
