"""Device checks on a fake CUDA device (tests/fake_cuda.py) for the networks: the SR-VAE encoder and decoder
(K-GCA, residual VQ), the evaluator, and one SR-VAE training step up to its loss. A CPU tensor created inside
one of these passes raises here as it would on a GPU.

What cannot run under fake tensors, and is checked on the CPU only: the evaluator's GRU over packed sequences
(`pack_padded_sequence` needs the lengths' values on the host), and the quantizer's EMA learning in a training
step of the whole SR-VAE (its first-batch initialisation and the quantizer-dropout draw decide on values). The
training step here is the decoder-only one (`train.frozen: [encoder, quantizer]`), a real configuration."""

from pathlib import Path

import numpy as np
import pytest
import torch

from omniskel.model.dataset.loader import PairBatch
from omniskel.model.dataset.pairs import PairTensors, pair_tensors
from omniskel.model.evaluator import EVAL_FEATURE_DIM, Evaluator, EvaluatorConfig, evaluator_features
from omniskel.model.features import MOTION_DIM, SKELETON_DIM, Normalizer
from omniskel.model.kgca import KGCA
from omniskel.model.rvq import ResidualVQ
from omniskel.model.skeleton import NUM_JOINTS, presets
from omniskel.model.sr_vae import SRVAE, SRVAEConfig, sr_vae_loss
from omniskel.model.train.common import TrainConfig
from omniskel.model.train.vae import freeze, train_mode
from tests.fake_cuda import CUDA, fake_cuda

pytestmark = pytest.mark.fake_cuda
TINY = Path(__file__).resolve().parents[1] / "configs" / "vae" / "tiny.yaml"


def _tiny(**overrides) -> SRVAEConfig:
    return SRVAEConfig.from_dict({**SRVAEConfig.from_yaml(TINY).to_dict(), **overrides})


def _on_cuda(*tensors: torch.Tensor) -> bool:
    return all(t.device.type == "cuda" for t in tensors)


@pytest.mark.parametrize("use_kgca", [True, False], ids=["kgca", "concat"])
def test_sr_vae_encodes_and_decodes_on_the_device(use_kgca):
    model = SRVAE(_tiny(use_kgca=use_kgca, whole_skeleton=True, per_joint_latent=True)).eval()
    with fake_cuda():
        model = model.to("cuda")
        motion = torch.randn(2, 16, NUM_JOINTS, MOTION_DIM, device="cuda")
        skel = torch.rand(2, NUM_JOINTS, SKELETON_DIM, device="cuda")
        joint_mask = torch.ones(2, NUM_JOINTS, dtype=torch.bool, device="cuda")
        indices = model.encode(motion, skel, joint_mask)  # (2, 4, Q)
        decoded = model.decode(indices[..., :2], skel, joint_mask)  # fewer layers: the rest count as dropped
        assert _on_cuda(indices, decoded) and decoded.shape == motion.shape


def test_kgca_and_the_quantizer_run_on_the_device():
    layer, rvq = KGCA(dim=16, skel_dim=SKELETON_DIM, n_heads=2, head_dim=8), ResidualVQ(3, 32, 16).eval()
    with fake_cuda():
        layer, rvq = layer.to("cuda"), rvq.to("cuda")
        x = torch.randn(2, 5, NUM_JOINTS, 16, device="cuda")
        fused = layer(x, torch.rand(2, NUM_JOINTS, SKELETON_DIM, device="cuda"))
        out = rvq(torch.randn(2, 4, 16, device="cuda"))  # eval: no learning, every layer
        assert _on_cuda(fused, out.quantized, out.indices, out.perplexity, out.commit_loss)


def test_the_evaluator_runs_on_the_device_up_to_its_gru():
    """The normalisation, the convolutions over real frames only, and the text side (the GRU: see the module
    docstring)."""
    model = Evaluator(EvaluatorConfig(text_dim=8, hidden=16, embed=8, contents=3, styles=2)).eval()
    with fake_cuda():
        model = model.to("cuda")
        features, frames = torch.randn(2, 11, EVAL_FEATURE_DIM, device="cuda"), torch.tensor([11, 7], device="cuda")
        convolved = model.motion.convolve((features - model.feature_mean) / model.feature_std, frames)
        text = model.text(torch.randn(2, 8, device="cuda"))
        assert _on_cuda(convolved, text) and convolved.shape == (2, 2, 16)


# features.py and kinematics.py are not this branch's to change. At b71aa29 the features mix CPU constants into
# device work (canonical_offsets, _gaussian_smooth) and facing_rotation reads a value (quat_between's
# `opposite.any()`); the restoration branch fixes the first. Strict: these fail as XPASS once the features run on
# the fake device, which is when to remove the mark.
def test_evaluator_features_are_computed_on_the_device():
    """The re-posing onto the canonical rig (whose bone lengths were a CPU tensor at b71aa29) and the features."""
    lengths = torch.as_tensor(presets()["child"].bone_lengths, dtype=torch.float32)[None].repeat(2, 1)
    with fake_cuda():
        features = evaluator_features(torch.randn(2, 12, NUM_JOINTS, 3, device="cuda"), lengths.to("cuda"))
        assert _on_cuda(features) and features.shape == (2, 11, EVAL_FEATURE_DIM)


def test_a_decoder_training_step_runs_on_the_device_up_to_its_loss():
    cfg = _tiny(velocity_lambda=1.0, planted_foot_lambda=1.0, direction_lambda=1.0, whole_skeleton=True)
    model = SRVAE(cfg)
    frozen = freeze(model, TrainConfig(frozen=["encoder", "quantizer"]).frozen)
    normalizer = Normalizer(mean=torch.zeros(NUM_JOINTS, MOTION_DIM), std=torch.ones(NUM_JOINTS, MOTION_DIM))
    lengths = torch.as_tensor(np.stack([presets()[p].bone_lengths for p in ("child", "stocky")]), dtype=torch.float32)
    with fake_cuda():
        model = model.to("cuda")
        train_mode(model, frozen)
        x = PairTensors(
            motion_in=torch.randn(2, 16, NUM_JOINTS, MOTION_DIM, device="cuda"),
            skel_in=torch.rand(2, NUM_JOINTS, SKELETON_DIM, device="cuda"),
            target=torch.randn(2, 16, NUM_JOINTS, MOTION_DIM, device="cuda"),
            skel_tgt=torch.rand(2, NUM_JOINTS, SKELETON_DIM, device="cuda"),
            lengths_tgt=lengths.to("cuda"),
        )
        out = model(x.motion_in, x.skel_in, x.skel_tgt)
        losses = sr_vae_loss(out, x.target, normalizer, cfg)
        assert _on_cuda(*losses.values()) and losses["loss"].shape == ()


def test_a_training_batch_gets_its_features_on_the_device():
    """pair_tensors computes the motion and skeleton features on the training device (at b71aa29: on the CPU)."""
    lengths = np.stack([presets()[p].bone_lengths for p in ("child", "stocky")]).astype(np.float32)
    batch = PairBatch(positions_in=np.random.default_rng(0).normal(size=(2, 17, NUM_JOINTS, 3)).astype(np.float32),
                      positions_tgt=np.zeros((2, 17, NUM_JOINTS, 3), np.float32), lengths_in=lengths,
                      lengths_tgt=lengths[::-1].copy(), motion_id=np.arange(2))  # fmt: skip
    normalizer = Normalizer(mean=torch.zeros(NUM_JOINTS, MOTION_DIM), std=torch.ones(NUM_JOINTS, MOTION_DIM))
    with fake_cuda():
        x = pair_tensors(batch, normalizer, CUDA)
        assert _on_cuda(x.motion_in, x.skel_in, x.target, x.skel_tgt, x.lengths_tgt)
