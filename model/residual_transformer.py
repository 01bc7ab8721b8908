"""Residual transformer: token layers 1..Q−1 of the SR-VAE's residual quantiser, one layer per pass, paper
§3.3 (MoMask's design).

To predict layer j it sees the text, a layer-index token and, at each position, the sum of the embeddings
of the tokens of layers 0..j−1. Each layer k has its own embedding table E_k; the prediction head of layer
j is tied to E_j (j = 1..Q−2) and the last layer has its own head, so head and input embedding of a layer
share weights (ALBERT-style, as MoMask's `share_weight`). Vocabulary: K codes, then [PAD] = K.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .token_transformer import TokenTransformer, TokenTransformerConfig, classifier_free_guidance


class ResidualTransformer(nn.Module):
    def __init__(self, config: TokenTransformerConfig, num_tokens: int, num_quantizers: int, text_dim: int):
        super().__init__()
        if num_quantizers < 2:
            raise ValueError("a residual transformer needs at least 2 quantiser layers")
        self.config = config
        self.num_tokens = num_tokens
        self.num_quantizers = num_quantizers
        self.pad_id = num_tokens
        d = config.d_model
        # E_0..E_{Q−2}: input embeddings of the layers below the predicted one; E_j[:K] is also head j.
        self.embeds = nn.Parameter(torch.randn(num_quantizers - 1, num_tokens + 1, d) * 0.02)
        self.last_head = nn.Parameter(torch.randn(num_tokens, d) * 0.02)  # head of layer Q−1
        self.layer_token = nn.Embedding(num_quantizers, d)  # which layer is predicted
        self.backbone = TokenTransformer(config, text_dim)

    def heads(self) -> torch.Tensor:
        """(Q−1, K, d) prediction weights of layers 1..Q−1."""
        layers = self.embeds.narrow(0, 1, self.num_quantizers - 2).narrow(1, 0, self.num_tokens)
        return torch.cat((layers, self.last_head.unsqueeze(0)), dim=0)

    def embed_lower(self, ids: torch.Tensor, layer: torch.Tensor) -> torch.Tensor:
        """Σ_{k < layer} E_k[ids_k]: ids (B, N, L ≥ max layer) codes or [PAD], layer (B,) → (B, N, d)."""
        L = min(ids.shape[-1], self.num_quantizers - 1)
        offset = torch.arange(L, device=ids.device) * (self.num_tokens + 1)  # flatten the tables into one
        tables = self.embeds.narrow(0, 0, L).reshape(-1, self.config.d_model)
        emb = F.embedding(ids.narrow(-1, 0, L) + offset, tables)  # (B, N, L, d)
        below = torch.arange(L, device=ids.device) < layer.unsqueeze(1)  # (B, L)
        return (emb * below.to(emb).view(-1, 1, L, 1)).sum(dim=2)

    def forward(self, ids: torch.Tensor, layer: torch.Tensor, text: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Logits (B, N, K) of layer `layer` (B,) ∈ [1, Q−1] from the lower layers ids (B, N, ≥layer)."""
        x = self.embed_lower(ids, layer)
        prefix = self.layer_token(layer).unsqueeze(1)  # (B, 1, d)
        h = self.backbone(x, text, valid, prefix=prefix)  # (B, N, d)
        return torch.einsum("bnd,bkd->bnk", h, self.heads().index_select(0, layer - 1))

    def guided_logits(
        self,
        ids: torch.Tensor,
        layer: torch.Tensor,
        text: torch.Tensor,
        valid: torch.Tensor,
        scale: torch.Tensor,
        conditional_only: bool | None = None,
    ) -> torch.Tensor:
        """Classifier-free guidance with per-sample scales s (B,), as the masked transformer's."""
        B = ids.shape[0]

        def forward(conditions: torch.Tensor) -> torch.Tensor:
            k = conditions.shape[0] // B
            return self(ids.repeat(k, 1, 1), layer.repeat(k), conditions, valid.repeat(k, 1))

        return classifier_free_guidance(forward, text, scale, conditional_only)

    def sample_layer(self, batch: int, device: torch.device, generator: torch.Generator | None = None) -> torch.Tensor:
        """Training layer per sample: round((1 − cos(πu/2))·(Q − 2)) + 1, u ~ U(0, 1), biased to low layers."""
        u = torch.rand(batch, device=device, generator=generator)
        return ((1 - torch.cos(u * math.pi / 2)) * (self.num_quantizers - 2)).round().long() + 1

    def loss(
        self, ids: torch.Tensor, text: torch.Tensor, lengths: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """ids: (B, N, Q) all layers' codes; cross-entropy of one random layer per sample over its real
        positions, with condition dropout. Returns (loss, accuracy)."""
        B, N, _ = ids.shape
        valid = torch.arange(N, device=ids.device)[None] < lengths[:, None]
        layer = self.sample_layer(B, ids.device, generator)
        x = ids.masked_fill(~valid[..., None], self.pad_id)
        text, _ = self.backbone.drop_condition(text, generator=generator)
        logits = self(x, layer, text, valid)
        target = ids.gather(2, layer[:, None, None].expand(B, N, 1))[..., 0]
        pred, target = logits[valid], target[valid]
        return F.cross_entropy(pred, target), (pred.argmax(-1) == target).float().mean()
