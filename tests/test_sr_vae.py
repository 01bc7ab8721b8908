"""SR-VAE networks: K-GCA masking (against a dense reference of Eq. 5-7), each RVQ mechanism, shapes, ablations,
persistence, and that the loss of Eq. (3) goes down when overfitting one real batch."""

from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from omniskel.model.features import MOTION_DIM, SKELETON_DIM, Normalizer
from omniskel.model.kgca import KGCA, ConcatFusion, skeleton_adjacency
from omniskel.model.rvq import EMAQuantizer, ResidualVQ
from omniskel.model.skeleton import NUM_JOINTS
from omniskel.model.sr_vae import SRVAE, SRVAEConfig, sr_vae_loss

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "vae"
KNEE, HIP, ANKLE = 4, 1, 7  # left knee: parent left hip, child left ankle


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def tiny_config(**overrides) -> SRVAEConfig:
    cfg = SRVAEConfig.from_yaml(CONFIGS / "tiny.yaml")
    return SRVAEConfig.from_dict({**cfg.to_dict(), **overrides})


# ---- K-GCA ----


def test_adjacency_is_the_tree_with_self_loops():
    adj = skeleton_adjacency()
    assert adj.shape == (NUM_JOINTS, NUM_JOINTS) and torch.equal(adj, adj.T)
    assert adj.diagonal().all()
    assert int(adj.sum()) == NUM_JOINTS + 2 * (NUM_JOINTS - 1)
    assert adj[KNEE, HIP] and adj[KNEE, ANKLE] and not adj[KNEE, 0]


def test_kgca_attention_matches_dense_equations():
    """The neighbour-list implementation equals Eq. (5)-(7) written densely with −∞ off the graph."""
    torch.manual_seed(0)
    layer = KGCA(dim=12, skel_dim=SKELETON_DIM, n_heads=2, head_dim=4)
    x, s = torch.randn(2, 3, NUM_JOINTS, 12), torch.randn(2, NUM_JOINTS, SKELETON_DIM)
    q = layer.w_m(x).view(2, 3, NUM_JOINTS, 2, 4)
    k = layer.w_s(s).view(2, NUM_JOINTS, 2, 4)
    e = F.leaky_relu(
        (q * layer.a_src).sum(-1).permute(0, 1, 3, 2)[..., :, None]  # (B, T, H, J, 1)
        + (k * layer.a_dst).sum(-1).permute(0, 2, 1)[:, None, :, None, :],  # (B, 1, H, 1, J)
        0.2,
    )
    dense = torch.softmax(e.masked_fill(~skeleton_adjacency(), float("-inf")), dim=-1)  # (B, T, H, J, J)
    ours = layer.attention(x, s)  # (B, T, H, J, K) over nbr_index
    scattered = torch.zeros_like(dense).scatter_add_(-1, layer.nbr_index.expand_as(ours), ours * layer.nbr_valid)
    assert torch.allclose(scattered, dense, atol=1e-6)
    expected = layer.norm(x + layer.w_o(torch.einsum("bthjk,bkhd->btjhd", dense, k).reshape(2, 3, NUM_JOINTS, 8)))
    assert torch.allclose(layer(x, s), expected, atol=1e-5)


def test_kgca_joint_sees_only_its_neighbours_skeleton():
    torch.manual_seed(0)
    layer = KGCA(dim=8, skel_dim=SKELETON_DIM)
    x, s = torch.randn(1, 4, NUM_JOINTS, 8), torch.randn(1, NUM_JOINTS, SKELETON_DIM)
    base = layer(x, s)[:, :, KNEE]
    for k in range(NUM_JOINTS):
        s2 = s.clone()
        s2[:, k] += 1.0
        changed = not torch.allclose(layer(x, s2)[:, :, KNEE], base)
        assert changed == (k in (HIP, KNEE, ANKLE)), k
    x2 = x.clone()
    x2[:, :, [j for j in range(NUM_JOINTS) if j != KNEE]] += 1.0  # other joints' motion never reaches the knee
    assert torch.allclose(layer(x2, s)[:, :, KNEE], base)


def test_kgca_ignores_padded_joints():
    torch.manual_seed(0)
    layer = KGCA(dim=8, skel_dim=SKELETON_DIM)
    x, s = torch.randn(2, 3, NUM_JOINTS, 8), torch.randn(2, NUM_JOINTS, SKELETON_DIM)
    mask = torch.ones(2, NUM_JOINTS, dtype=torch.bool)
    mask[:, ANKLE] = False
    out = layer(x, s, mask)
    s2 = s.clone()
    s2[:, ANKLE] += 5.0
    assert torch.isfinite(out).all()
    assert torch.allclose(layer(x, s2, mask)[:, :, mask[0]], out[:, :, mask[0]])
    alpha = layer.attention(x, s, mask)  # padded rows attend to nothing, valid rows sum to one
    assert torch.all(alpha[:, :, :, ANKLE] == 0)
    assert torch.allclose(alpha[:, :, :, KNEE].sum(-1), torch.ones(2, 3, 2))


def test_concat_fusion_uses_only_the_joints_own_skeleton():
    torch.manual_seed(0)
    layer = ConcatFusion(8, SKELETON_DIM)
    x, s = torch.randn(1, 2, NUM_JOINTS, 8), torch.randn(1, NUM_JOINTS, SKELETON_DIM)
    s2 = s.clone()
    s2[:, HIP] += 1.0
    assert torch.allclose(layer(x, s2)[:, :, KNEE], layer(x, s)[:, :, KNEE])
    assert not torch.allclose(layer(x, s2)[:, :, HIP], layer(x, s)[:, :, HIP])


# ---- residual VQ, one test per mechanism ----


def _quantizer(codes: torch.Tensor, count: float, decay: float = 0.9) -> EMAQuantizer:
    q = EMAQuantizer(codes.shape[0], codes.shape[1], decay)
    q.codebook.copy_(codes)
    q.code_sum.copy_(codes * count)
    q.code_count.fill_(count)
    q.initialised.fill_(True)
    return q


def test_first_batch_initialises_codebook_from_encoder_vectors():
    q = EMAQuantizer(8, 3)
    x = torch.randn(20, 3)
    q.train()(x)
    assert bool(q.initialised)
    # every code is one of the batch vectors, moved by at most one EMA step towards its cluster mean
    assert torch.cdist(q.codebook, x).min(1).values.max() < 1.0
    assert not torch.equal(q.codebook, torch.zeros(8, 3))


def test_ema_moves_codes_towards_assigned_vectors():
    codes = torch.tensor([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    q = _quantizer(codes, count=5.0, decay=0.9).train()
    x = torch.tensor([[1.0, 1.0], [1.0, -1.0], [11.0, 2.0]])  # two vectors to code 0, one to code 1
    q(x)
    expected_count = torch.tensor([0.9 * 5 + 0.1 * 2, 0.9 * 5 + 0.1 * 1, 0.9 * 5])
    expected_sum = 0.9 * codes * 5 + 0.1 * torch.stack([x[0] + x[1], x[2], torch.zeros(2)])
    assert torch.allclose(q.code_count, expected_count)
    assert torch.allclose(q.codebook, expected_sum / expected_count[:, None])
    assert q.codebook[0, 0] > 0 and q.codebook[1, 1] > 0  # moved towards their vectors
    assert torch.equal(q.codebook[2], codes[2])  # unassigned (and still alive): unchanged


def test_dead_code_is_reset_to_a_batch_vector():
    codes = torch.tensor([[0.0, 0.0], [100.0, 100.0]])
    q = _quantizer(codes, count=1.0, decay=0.99).train()  # code 1 never wins: its count falls below 1
    x = torch.randn(16, 2)
    q(x)
    assert q.code_count[1] == 1.0  # restarted
    assert torch.isclose(torch.cdist(q.codebook[1:], x), torch.zeros(())).any()  # exactly a batch vector
    assert q.code_count[0] > 1.0  # the live code kept its statistics


def test_quantizer_dropout_truncates_layers():
    torch.manual_seed(0)
    rvq = ResidualVQ(num_quantizers=4, num_codes=16, dim=4, dropout=1.0).train()
    x = torch.randn(2, 5, 4)
    seen = set()
    for _ in range(40):
        out = rvq(x)
        active = (out.indices[0, 0] >= 0).tolist()
        n = sum(active)
        assert active == [True] * n + [False] * (4 - n)  # layers 0..k kept, the rest −1
        assert (out.indices[..., n:] == -1).all() and (out.indices[..., :n] >= 0).all()
        assert torch.all(out.perplexity[n:] == 0)
        seen.add(n)
    assert seen == {1, 2, 3, 4}
    rvq.dropout = 0.0
    assert (rvq(x).indices >= 0).all()
    assert (rvq.eval()(x).indices >= 0).all()


@pytest.mark.parametrize("training", [False, True])
def test_decode_indices_equals_quantized_output(training):
    torch.manual_seed(0)
    rvq = ResidualVQ(num_quantizers=3, num_codes=8, dim=4, dropout=0.5)
    rvq.train()(torch.randn(4, 6, 4))  # initialise the codebooks
    rvq.train(training)
    x = torch.randn(4, 6, 4)
    out = rvq(x, n_layers=2 if training else None)
    assert torch.allclose(rvq.decode_indices(out.indices), out.quantized, atol=1e-6)
    if not training:
        assert torch.equal(rvq.quantize_indices(x), out.indices)
        residual = x - rvq.decode_indices(out.indices[..., :2])  # the last layer quantises what is left
        assert torch.equal(rvq.layers[2].nearest(residual.reshape(-1, 4)).view(4, 6), out.indices[..., 2])


def test_straight_through_gradient_and_commitment():
    torch.manual_seed(0)
    rvq = ResidualVQ(num_quantizers=2, num_codes=8, dim=4, dropout=0.0).train()
    rvq(torch.randn(3, 5, 4))
    x = torch.randn(3, 5, 4, requires_grad=True)
    out = rvq(x)
    out.quantized.sum().backward()
    assert torch.allclose(x.grad, torch.ones_like(x))  # identity through the quantiser
    codes = rvq.decode_indices(out.indices)
    first = rvq.decode_indices(out.indices[..., :1])
    expected = F.mse_loss(x, first) + F.mse_loss(x - first, codes - first)  # Σ_v ‖r^v − sg[b^v]‖²
    assert torch.isclose(out.commit_loss, expected)


# ---- the SR-VAE ----


def _inputs(batch: int = 2, frames: int = 16):
    torch.manual_seed(0)
    return torch.randn(batch, frames, NUM_JOINTS, MOTION_DIM), torch.rand(batch, NUM_JOINTS, SKELETON_DIM)


@pytest.mark.parametrize(
    "overrides",
    [{}, {"kgca_heads": 1}, {"use_kgca": False}, {"num_quantizers": 1}, {"symmetric": True}],
    ids=["full", "single-head", "no-kgca", "no-rvq", "symmetric"],
)
def test_shapes_and_ablations(overrides):
    cfg = tiny_config(**overrides)
    model = SRVAE(cfg)
    motion, skel = _inputs()
    out = model.train()(motion, skel, skel)
    assert out.features.shape == motion.shape
    assert out.indices.shape == (2, 4, cfg.num_quantizers) and out.perplexity.shape == (cfg.num_quantizers,)
    model.eval()
    idx = model.encode(motion[:, :15], skel)  # any length: T // 4 tokens
    assert idx.shape == (2, 3, cfg.num_quantizers) and idx.dtype == torch.long
    assert model.decode(idx, skel).shape == (2, 12, NUM_JOINTS, MOTION_DIM)
    has_kgca = any(type(m).__name__ == "KGCA" for m in model.modules())
    assert has_kgca == cfg.use_kgca


def test_decoder_follows_the_target_skeleton():
    model = SRVAE(tiny_config())
    motion, skel = _inputs()
    model.train()(motion, skel, skel)  # initialise codebooks
    model.eval()
    idx = model.encode(motion, skel)
    other = skel.clone()
    other[:, :, 7] *= 1.5  # longer bones
    assert not torch.allclose(model.decode(idx, skel), model.decode(idx, other))


def test_bad_shapes_raise_clear_errors():
    model = SRVAE(tiny_config()).eval()
    motion, skel = _inputs()
    with pytest.raises(ValueError, match="motion must be"):
        model.encode(motion[..., :5], skel)
    with pytest.raises(ValueError, match="skeleton must be"):
        model.encode(motion, skel[:1])
    with pytest.raises(ValueError, match="multiple of 4"):
        model.train()(motion[:, :15], skel, skel)
    with pytest.raises(ValueError, match="indices must be"):
        model.decode(torch.zeros(2, 3, 9, dtype=torch.long), skel)
    with pytest.raises(ValueError, match="unknown SR-VAE config field"):
        SRVAEConfig.from_dict({"widht": 3})


def test_save_and_load_pretrained(tmp_path):
    model = SRVAE(tiny_config())
    motion, skel = _inputs()
    model.train()(motion, skel, skel)
    norm = Normalizer(torch.randn(NUM_JOINTS, MOTION_DIM), torch.rand(NUM_JOINTS, MOTION_DIM) + 0.5)
    model.save_pretrained(tmp_path, norm)
    loaded, norm2 = SRVAE.from_pretrained(tmp_path)
    model.eval()
    assert loaded.config == model.config and torch.equal(norm2.std, norm.std)
    idx = model.encode(motion, skel)
    assert torch.equal(loaded.encode(motion, skel), idx)
    assert torch.equal(loaded.decode(idx, skel), model.decode(idx, skel))


def test_paper_config_parameter_count_matches_the_paper():
    """The paper reports 38.73M parameters for the whole OmniSkel (SR-VAE + both transformers)."""
    from omniskel.model.bundle import T2MConfig, build_token_models

    vae_config = SRVAEConfig.from_yaml(CONFIGS / "paper.yaml")
    counts = SRVAE(vae_config).num_parameters()
    assert counts["total"] == counts["encoder"] + counts["decoder"]
    assert counts["codebook_entries"] == 6 * 512 * 512  # EMA buffers, not parameters
    token_models = build_token_models(T2MConfig.from_yaml("paper"), vae_config, text_dim=512)
    total = counts["total"] + sum(p.numel() for m in token_models for p in m.parameters())
    print(f"paper config: SR-VAE {counts['total'] / 1e6:.2f}M, whole OmniSkel {total / 1e6:.2f}M (paper 38.73M)")
    assert abs(total - 38.73e6) / 38.73e6 < 0.05


def test_loss_decreases_when_overfitting_one_batch(tiny_dataset):
    from omniskel.model.dataset.loader import SkeleMotion
    from omniskel.model.dataset.pairs import pair_tensors
    from omniskel.model.train.vae import fit_normalizer

    ds = SkeleMotion(tiny_dataset, "train")
    norm = fit_normalizer(ds, 64, 16, seed=0)
    x = pair_tensors(ds.sample_pairs(8, 16, np.random.default_rng(0)), norm, torch.device("cpu"))
    torch.manual_seed(0)
    cfg = tiny_config(quantizer_dropout=0.0, conv_dropout=0.0)
    model = SRVAE(cfg).train()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    history = []
    for _ in range(60):
        losses = sr_vae_loss(model(x.motion_in, x.skel_in, x.skel_tgt), x.target, norm, cfg)
        opt.zero_grad()
        losses["loss"].backward()
        opt.step()
        history.append({k: float(v.detach()) for k, v in losses.items()})
    assert np.isfinite([h["loss"] for h in history]).all()
    assert history[-1]["loss"] < 0.6 * history[0]["loss"], (history[0], history[-1])
    assert history[-1]["positions"] < history[0]["positions"]


def test_contact_loss_is_minimised_by_the_contact_probability():
    """Where 70 % of the steps are planted, predicting 0.7 must cost less than predicting "always planted"
    (an L1 term would prefer the majority label, which leaves foot pinning nothing to work with)."""
    from omniskel.model.features import CONTACT, MOTION_DIM, NUM_JOINTS, Normalizer
    from omniskel.model.skeleton import FOOT_JOINTS
    from omniskel.model.sr_vae import SRVAEOutput

    identity = Normalizer(mean=torch.zeros(NUM_JOINTS, MOTION_DIM), std=torch.ones(NUM_JOINTS, MOTION_DIM))
    target = torch.zeros(1, 10, NUM_JOINTS, MOTION_DIM)
    target[:, :7, list(FOOT_JOINTS), CONTACT.start] = 1.0

    def loss_when_predicting(value: float) -> float:
        features = target.clone()
        features[..., list(FOOT_JOINTS), CONTACT.start] = value
        out = SRVAEOutput(features=features, commit_loss=torch.zeros(()), perplexity=torch.zeros(1),
                          indices=torch.zeros(1, 2, 1, dtype=torch.long))  # fmt: skip
        return float(sr_vae_loss(out, target, identity, tiny_config())["loss"])

    assert loss_when_predicting(0.7) < loss_when_predicting(1.0)
    assert loss_when_predicting(0.7) < loss_when_predicting(0.6)


def test_planted_foot_term_charges_a_sliding_foot_only_where_the_target_plants_it():
    """A prediction whose foot slides while the target's is planted costs more than the same slide while the
    target's foot is in the air, and the term is zero when the prediction plants the foot too."""
    from omniskel.model.metrics import FPS
    from omniskel.model.skeleton import FOOT_JOINTS
    from omniskel.model.sr_vae import _planted_foot_slide

    frames, foot = 8, FOOT_JOINTS[0]
    planted = torch.zeros(1, frames, 22, 3)  # every joint on the floor, still
    lifted = planted.clone()
    lifted[..., 1] = 0.5  # every joint half a metre up
    slide = torch.zeros(1, frames, 22, 3)
    slide[:, :, foot, 0] = torch.arange(frames) * (1.0 / FPS)  # 1 m/s along x
    assert float(_planted_foot_slide(planted, planted)) == 0.0
    on_floor = float(_planted_foot_slide(planted + slide, planted))
    in_air = float(_planted_foot_slide(lifted + slide, lifted))
    assert in_air == 0.0
    assert on_floor == pytest.approx((1.0 / FPS) / (2 * len(FOOT_JOINTS)))  # one of F feet, |x| of (x, z)


def test_position_terms_grow_with_a_spurious_spin_instead_of_forgiving_a_full_turn():
    """A decoded body that spins where the target stands still must cost more the further it spins. With the
    body placed on the predicted heading, a full turn ends facing the right way and cost less than a half
    turn, a local minimum the bundles up to 2026-12-16 sat in (sr_vae_loss)."""
    from omniskel.model.features import ANCESTORS, ROOT, canonical_offsets, motion_features
    from omniskel.model.skeleton import presets
    from omniskel.model.sr_vae import SRVAEOutput

    lengths = torch.as_tensor(presets()["default"].bone_lengths, dtype=torch.float32)
    rest = ANCESTORS @ canonical_offsets(lengths)  # (22, 3) T-pose, arms out to the sides
    rest[:, 1] += 1.0 - rest[:, 1].min()
    target = motion_features(rest.expand(33, 22, 3).clone(), lengths)[None]  # (1, 32, 22, 21), standing still
    identity = Normalizer(mean=torch.zeros(NUM_JOINTS, MOTION_DIM), std=torch.ones(NUM_JOINTS, MOTION_DIM))

    def position_terms(turns: float) -> float:
        features = target.clone()
        features[:, 8:24, 0, ROOT.start] = turns * torch.pi / 16  # half the yaw change per frame, 16 frames
        out = SRVAEOutput(features=features, commit_loss=torch.zeros(()), perplexity=torch.zeros(1),
                          indices=torch.zeros(1, 8, 1, dtype=torch.long))  # fmt: skip
        losses = sr_vae_loss(out, target, identity, tiny_config())
        return float(losses["positions"] + losses["velocities"] + losses["features"])

    costs = [position_terms(t) for t in (0.0, 0.25, 0.5, 0.75, 1.0)]
    assert costs[0] == pytest.approx(0.0, abs=1e-6)
    assert all(a < b for a, b in pairwise(costs)), costs


def test_direction_term_counts_a_turned_short_bone_like_a_long_one_and_ignores_scale():
    """The bone-direction term is blind to a uniformly scaled body (MRO rescales it exactly) and charges a
    90° turn of the 7 cm pelvis-to-hip bone as much as the same turn of the 40 cm thigh."""
    from omniskel.model.features import ANCESTORS, canonical_offsets
    from omniskel.model.skeleton import JOINT_NAMES, PARENTS, presets
    from omniskel.model.sr_vae import _bone_direction_error

    lengths = torch.as_tensor(presets()["default"].bone_lengths, dtype=torch.float32)
    rest = (ANCESTORS @ canonical_offsets(lengths))[None, None]  # (1, 1, 22, 3)

    def turned(joint: str) -> torch.Tensor:
        """The pose with bone parent → `joint` turned 90° about z; the joint's subtree moves with it."""
        j = JOINT_NAMES.index(joint)
        bone = rest[..., j, :] - rest[..., PARENTS[j], :]
        shift = torch.stack((-bone[..., 1], bone[..., 0], bone[..., 2]), -1) - bone  # rotate (x, y) by 90°
        subtree = ANCESTORS[:, j] > 0  # joints whose root path uses bone j
        return rest + shift[..., None, :] * subtree[:, None]

    assert float(_bone_direction_error(rest, rest, None)) == pytest.approx(0.0, abs=1e-6)
    assert float(_bone_direction_error(1.5 * rest, rest, None)) == pytest.approx(0.0, abs=1e-6)
    hip, thigh = turned("left_hip"), turned("left_knee")
    assert float(_bone_direction_error(hip, rest, None)) == pytest.approx(1 / 21, abs=1e-5)
    assert float(_bone_direction_error(thigh, rest, None)) == pytest.approx(1 / 21, abs=1e-5)


def test_whole_skeleton_lets_the_root_see_the_shins():
    """K-GCA reaches one kinematic hop per decoder stage, so with 1 stage the root's output cannot depend on the
    shin length; `whole_skeleton` adds all bone lengths to every joint, and it starts as a no-op (zero init)."""
    from omniskel.model.features import skeleton_features
    from omniskel.model.skeleton import JOINT_NAMES, presets

    torch.manual_seed(0)
    lengths = torch.as_tensor(presets()["default"].bone_lengths, dtype=torch.float32)
    longer_shins = lengths.clone()
    longer_shins[[JOINT_NAMES.index("left_ankle"), JOINT_NAMES.index("right_ankle")]] *= 1.3
    codes = torch.randint(0, 8, (1, 4, 2))

    def root_change(model: SRVAE) -> float:
        model.eval()
        a = model.decode(codes, skeleton_features(lengths)[None])[..., 0, :]
        b = model.decode(codes, skeleton_features(longer_shins)[None])[..., 0, :]
        return float((a - b).abs().max())

    plain = SRVAE(tiny_config(num_codes=8, num_quantizers=2, decoder_stages=1))
    whole = SRVAE(tiny_config(num_codes=8, num_quantizers=2, decoder_stages=1, whole_skeleton=True))
    missing, _ = whole.load_state_dict(plain.state_dict(), strict=False)
    assert sorted(missing) == ["decoder.expand_body.bias", "decoder.expand_body.weight"]
    assert root_change(plain) == 0.0 and root_change(whole) == 0.0  # zero-initialised: the same decoder
    torch.nn.init.normal_(whole.decoder.expand_body.weight)  # as training would move it
    assert root_change(whole) > 1e-3


def test_per_joint_latent_starts_as_the_old_decoder_and_moves_joints_one_by_one():
    """`per_joint_latent` adds a map of the latent of each joint's own (zero-initialised, so a decoder warm-started
    from one without it decodes the same); its rows for one joint change that joint's features and no other's."""
    from omniskel.model.features import skeleton_features
    from omniskel.model.skeleton import JOINT_NAMES, presets

    torch.manual_seed(0)
    skeleton = skeleton_features(torch.as_tensor(presets()["default"].bone_lengths, dtype=torch.float32))[None]
    codes = torch.randint(0, 8, (1, 4, 2))
    plain = SRVAE(tiny_config(num_codes=8, num_quantizers=2)).eval()
    joint = SRVAE(tiny_config(num_codes=8, num_quantizers=2, per_joint_latent=True)).eval()
    missing, _ = joint.load_state_dict(plain.state_dict(), strict=False)
    assert sorted(missing) == ["decoder.expand_joint.bias", "decoder.expand_joint.weight"]
    before = joint.decode(codes, skeleton)
    assert torch.equal(before, plain.decode(codes, skeleton))
    wrist, d = JOINT_NAMES.index("left_wrist"), joint.config.joint_dim
    with torch.no_grad():
        torch.nn.init.normal_(joint.decoder.expand_joint.weight[wrist * d : (wrist + 1) * d])
    change = (joint.decode(codes, skeleton) - before).abs().amax(dim=(0, 1, 3))  # (J,)
    assert change[wrist] > 1e-3
    assert float(change[torch.arange(NUM_JOINTS) != wrist].max()) == 0.0


def test_tokenizer_fields_ignore_loss_weights_and_decoder_options_only():
    """Bundling checks the transformers' SR-VAE by these fields: a decoder retrained with other loss weights or
    `whole_skeleton` keeps the tokens, another codebook size or encoder width does not."""
    base = tiny_config()
    assert (
        tiny_config(
            direction_lambda=1.0, velocity_lambda=5.0, whole_skeleton=True, per_joint_latent=True, decoder_stages=3
        ).tokenizer_fields()
        == base.tokenizer_fields()
    )
    assert tiny_config(num_codes=base.num_codes * 2).tokenizer_fields() != base.tokenizer_fields()
    assert tiny_config(width=base.width * 2).tokenizer_fields() != base.tokenizer_fields()
