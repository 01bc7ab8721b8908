"""Masked transformer, residual transformer and length estimator: masking schedule, CFG, padding, ties."""

import math

import pytest
import torch

from omniskel.model.length_estimator import LengthEstimator
from omniskel.model.mask_transformer import MaskTransformer, cosine_schedule
from omniskel.model.residual_transformer import ResidualTransformer
from omniskel.model.token_transformer import TokenTransformerConfig

K, Q, D = 32, 4, 16
CFG = TokenTransformerConfig(d_model=32, n_heads=2, n_layers=2, d_ff=64, dropout=0.1, cond_drop=0.1)


@pytest.fixture
def mask_model() -> MaskTransformer:
    torch.manual_seed(0)
    return MaskTransformer(CFG, K, D).eval()


@pytest.fixture
def res_model() -> ResidualTransformer:
    torch.manual_seed(0)
    return ResidualTransformer(CFG, K, Q, D).eval()


def test_cosine_schedule_goes_from_all_to_none():
    t = torch.linspace(0, 1, 10)
    r = cosine_schedule(t)
    assert r[0] == 1 and abs(float(r[-1])) < 1e-6 and bool((r[1:] <= r[:-1]).all())


def test_corrupt_masks_a_cosine_share_of_real_tokens_only(mask_model):
    g = torch.Generator().manual_seed(1)
    ids = torch.randint(0, K, (4000, 20), generator=g)
    lengths = torch.randint(1, 21, (4000,), generator=g)
    x, chosen = mask_model.corrupt(ids, lengths, generator=g)
    valid = torch.arange(20)[None] < lengths[:, None]
    assert not (chosen & ~valid).any()
    assert bool((x[~valid] == mask_model.pad_id).all())
    n = chosen.sum(1)
    assert bool((n >= 1).all()) and bool((n <= lengths).all())
    # E[cos(πτ/2)] = 2/π for τ ~ U(0, 1): the chosen share of real tokens is close to it
    assert abs(float(n.sum() / lengths.sum()) - 2 / math.pi) < 0.02
    # BERT corruption of chosen positions: 79.2 % [MASK], 10 % random code, the rest left as they were
    masked = float((x[chosen] == mask_model.mask_id).float().mean())
    unchanged = float((x[chosen] == ids[chosen]).float().mean())
    assert abs(masked - 0.792) < 0.01
    assert abs(unchanged - (0.108 + 0.1 / K)) < 0.01  # a random code can equal the original
    assert bool((x[valid & ~chosen] == ids[valid & ~chosen]).all())


def test_mask_loss_trains_and_uses_only_chosen_positions(mask_model):
    mask_model.train()
    g = torch.Generator().manual_seed(2)
    ids = torch.randint(0, K, (8, 12), generator=g)
    text = torch.randn(8, D, generator=g)
    loss, acc = mask_model.loss(ids, text, torch.full((8,), 12), generator=g)
    assert loss.ndim == 0 and torch.isfinite(loss) and 0 <= float(acc) <= 1
    loss.backward()
    assert mask_model.head.weight.grad.abs().sum() > 0


def test_padding_does_not_leak_into_real_positions(mask_model, res_model):
    g = torch.Generator().manual_seed(3)
    ids = torch.randint(0, K, (2, 10), generator=g)
    valid = torch.arange(10)[None] < torch.tensor([[6], [10]])
    text = torch.randn(2, D, generator=g)
    other = ids.clone()
    other[0, 6:] = torch.randint(0, K, (4,), generator=g)
    a, b = mask_model(ids, text, valid), mask_model(other, text, valid)
    torch.testing.assert_close(a[0, :6], b[0, :6])
    layer = torch.tensor([2, 2])
    rids = torch.randint(0, K, (2, 10, Q), generator=g)
    rother = rids.clone()
    rother[0, 6:] = torch.randint(0, K, (4, Q), generator=g)
    torch.testing.assert_close(res_model(rids, layer, text, valid)[0, :6], res_model(rother, layer, text, valid)[0, :6])


def test_cfg_batched_equals_separate_passes(mask_model, res_model):
    g = torch.Generator().manual_seed(4)
    ids = torch.randint(0, K + 1, (3, 8), generator=g)
    valid = torch.ones(3, 8, dtype=torch.bool)
    valid[1, 5:] = False
    text = torch.randn(3, D, generator=g)
    scale = torch.tensor([4.0, 1.0, 0.0])
    cond, uncond = mask_model(ids, text, valid), mask_model(ids, torch.zeros_like(text), valid)
    expect = uncond + scale[:, None, None] * (cond - uncond)
    torch.testing.assert_close(mask_model.guided_logits(ids, text, valid, scale), expect, rtol=1e-4, atol=1e-5)
    rids = torch.randint(0, K, (3, 8, Q), generator=g)
    layer = torch.tensor([1, 2, 3])
    cond, uncond = res_model(rids, layer, text, valid), res_model(rids, layer, torch.zeros_like(text), valid)
    expect = uncond + scale[:, None, None] * (cond - uncond)
    torch.testing.assert_close(res_model.guided_logits(rids, layer, text, valid, scale), expect, rtol=1e-4, atol=1e-5)


def test_condition_dropout_zeroes_whole_captions():
    torch.manual_seed(0)
    model = MaskTransformer(TokenTransformerConfig(d_model=32, n_heads=2, n_layers=1, d_ff=64, cond_drop=0.5), K, D)
    text = torch.randn(1000, D) + 3
    words_valid = torch.ones(1000, 5, dtype=torch.bool)
    dropped, shown = model.backbone.drop_condition(text, words_valid, torch.Generator().manual_seed(0))
    zero_rows = (dropped == 0).all(1)
    assert abs(float(zero_rows.float().mean()) - 0.5) < 0.06
    torch.testing.assert_close(dropped[~zero_rows], text[~zero_rows])
    assert torch.equal(shown, ~zero_rows[:, None].expand(-1, 5))  # a dropped caption loses its words too
    model.eval()
    assert model.backbone.drop_condition(text)[0] is text


WORDS_CFG = TokenTransformerConfig(**{**CFG.to_dict(), "word_attention": True})


def word_inputs(seed: int, B: int = 3, N: int = 8, L: int = 5) -> tuple[torch.Tensor, ...]:
    """(ids, valid, text, words, words_valid) for a word_attention model; rows have 5, 2 and 4 word pieces."""
    g = torch.Generator().manual_seed(seed)
    ids, text = torch.randint(0, K + 1, (B, N), generator=g), torch.randn(B, D, generator=g)
    words = torch.randn(B, L, D, generator=g)
    words_valid = torch.arange(L)[None] < torch.tensor([[L], [2], [4]])[:B]
    return ids, torch.ones(B, N, dtype=torch.bool), text, words, words_valid


def test_word_attention_starts_as_the_pooled_only_model(mask_model):
    """Gates at 0: a new word_attention model loaded from a pooled-only one predicts exactly as it did."""
    model = MaskTransformer(WORDS_CFG, K, D).eval()
    missing, unexpected = model.load_state_dict(mask_model.state_dict(), strict=False)
    assert not unexpected and all(k.startswith("backbone.word_") or k == "backbone.no_word" for k in missing)
    ids, valid, text, words, words_valid = word_inputs(5)
    torch.testing.assert_close(model(ids, text, valid, words, words_valid), mask_model(ids, text, valid))
    with pytest.raises(ValueError, match="needs the caption's word features"):
        model(ids, text, valid)


def test_open_gates_read_the_words_but_not_their_padding():
    torch.manual_seed(0)
    model = MaskTransformer(WORDS_CFG, K, D).eval()
    with torch.no_grad():
        model.backbone.word_gates.fill_(1.0)
    ids, valid, text, words, words_valid = word_inputs(6)
    g = torch.Generator().manual_seed(7)
    base = model(ids, text, valid, words, words_valid)
    other_pad = words.clone()
    other_pad[~words_valid] = torch.randn(int((~words_valid).sum()), D, generator=g)
    torch.testing.assert_close(model(ids, text, valid, other_pad, words_valid), base)
    other_words = words.clone()
    other_words[words_valid] = torch.randn(int(words_valid.sum()), D, generator=g)
    assert (model(ids, text, valid, other_words, words_valid) - base).abs().amax(dim=(1, 2)).min() > 1e-3
    # CFG: the unconditional rows see no words (and a zero text vector)
    scale = torch.tensor([4.0, 1.0, 0.0])
    cond = base
    uncond = model(ids, torch.zeros_like(text), valid, words, torch.zeros_like(words_valid))
    guided = model.guided_logits(ids, text, valid, scale, words, words_valid)
    torch.testing.assert_close(guided, uncond + scale[:, None, None] * (cond - uncond), rtol=1e-4, atol=1e-5)


def test_residual_sees_only_lower_layers_and_ties_heads(res_model):
    g = torch.Generator().manual_seed(5)
    ids = torch.randint(0, K, (2, 6, Q), generator=g)
    valid = torch.ones(2, 6, dtype=torch.bool)
    text = torch.randn(2, D, generator=g)
    layer = torch.tensor([2, 2])
    other = ids.clone()
    other[..., 2:] = torch.randint(0, K, (2, 6, Q - 2), generator=g)  # layers ≥ 2 must not matter
    torch.testing.assert_close(res_model(ids, layer, text, valid), res_model(other, layer, text, valid))
    other[..., 1] = (ids[..., 1] + 1) % K  # layer 1 must matter
    assert not torch.allclose(res_model(ids, layer, text, valid), res_model(other, layer, text, valid))
    heads = res_model.heads()
    assert heads.shape == (Q - 1, K, CFG.d_model)
    torch.testing.assert_close(heads[0], res_model.embeds[1, :K])  # head of layer 1 is E_1
    torch.testing.assert_close(heads[-1], res_model.last_head)


def test_residual_training_layers_and_loss(res_model):
    layers = res_model.sample_layer(5000, torch.device("cpu"), torch.Generator().manual_seed(6))
    assert int(layers.min()) == 1 and int(layers.max()) == Q - 1
    assert (layers == 1).sum() > (layers == Q - 1).sum()  # biased towards low layers
    res_model.train()
    ids = torch.randint(0, K, (4, 7, Q))
    loss, _ = res_model.loss(ids, torch.randn(4, D), torch.tensor([7, 5, 3, 1]))
    loss.backward()
    assert torch.isfinite(loss) and res_model.embeds.grad.abs().sum() > 0


def test_length_estimator_samples_per_generator_and_fits():
    torch.manual_seed(0)
    model = LengthEstimator(D, max_tokens=49, hidden=64, dropout=0.0)
    text = torch.randn(6, D)
    draw = lambda seed: model.sample(text, [torch.Generator().manual_seed(seed + i) for i in range(6)], min_tokens=3)  # noqa: E731
    assert torch.equal(draw(1), draw(1))
    assert bool((draw(2) >= 3).all()) and bool((draw(2) <= 49).all())
    target = torch.tensor([5, 10, 20, 30, 40, 49])
    opt = torch.optim.Adam(model.parameters(), 1e-2)
    for _ in range(100):
        loss, acc = model.loss(text, target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(acc) == 1.0
