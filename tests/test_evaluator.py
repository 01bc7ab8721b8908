"""The project evaluator: skeleton-invariant inputs, training on the fixture, loading."""

import json

import numpy as np
import pytest
import torch

from omniskel.model.dataset.loader import SkeleMotion
from omniskel.model.evaluator import (
    EVAL_FEATURE_DIM,
    NO_STYLE,
    Evaluator,
    EvaluatorConfig,
    evaluator_features,
    load_evaluator,
)
from omniskel.model.text_encoder import HashTextEncoder
from omniskel.model.train.evaluator import train_evaluator

from .conftest import ROOT


def test_features_do_not_depend_on_the_skeleton(tiny_dataset):
    ds = SkeleMotion(tiny_dataset, "train")
    seqs = ds.sequences_of[0]
    feats = []
    for s in seqs[:3]:
        positions, lengths = ds.sequence(int(s))
        feats.append(
            evaluator_features(torch.from_numpy(positions)[None].double(), torch.from_numpy(lengths)[None].double())
        )
    assert feats[0].shape[-1] == EVAL_FEATURE_DIM
    # the same motion on different skeletons, re-posed onto the canonical rig, gives the same features
    assert (feats[0] - feats[1]).abs().max() < 1e-3 and (feats[0] - feats[2]).abs().max() < 1e-3


def test_a_motion_embeds_the_same_alone_or_padded_into_a_longer_batch():
    """The paraphrase check judges equal-length clips (no padding), the tables judge clips of mixed lengths:
    both must see the same embedding, for every clip length modulo the ×4 downsampling."""
    torch.manual_seed(0)
    model = Evaluator(EvaluatorConfig(text_dim=8, hidden=32, embed=16, contents=3, styles=2)).eval()
    longest = torch.randn(1, 90, EVAL_FEATURE_DIM)
    for frames in (37, 38, 39, 40):
        clip = torch.randn(1, frames, EVAL_FEATURE_DIM)
        alone = model.encode_motion(clip, torch.tensor([frames]))
        batch = torch.zeros(2, 90, EVAL_FEATURE_DIM)
        batch[0, :frames], batch[1] = clip[0], longest[0]
        padded = model.encode_motion(batch, torch.tensor([frames, 90]))
        assert torch.allclose(alone[0], padded[0], atol=1e-5), frames
        assert torch.allclose(padded[1], model.encode_motion(longest, torch.tensor([90]))[0], atol=1e-5)


def test_train_and_load(tiny_dataset, tmp_path):
    out = train_evaluator(
        ROOT / "configs/evaluator/tiny.yaml", tiny_dataset, tmp_path, text_encoder=HashTextEncoder(32)
    )
    report = json.loads((out / "report.json").read_text())
    assert set(report["test"]) == {"r_precision_top1", "r_precision_top2", "r_precision_top3"}
    losses = [json.loads(line)["loss"] for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert losses[-1] < losses[0]
    model, vocab = load_evaluator(out)
    assert "walk" in vocab["contents"] and model.cfg.contents == len(vocab["contents"])
    x = torch.zeros(2, 40, EVAL_FEATURE_DIM)
    emb = model.encode_motion(x, torch.tensor([40, 20]))
    assert emb.shape == (2, model.cfg.embed) and np.allclose(emb.norm(dim=-1).detach().numpy(), 1, atol=1e-5)


def test_motions_without_a_style_label_add_nothing_to_the_style_loss():
    """HDM05, DeepMimic and AMP clips have no style: the style head learns from the labelled motions only."""
    torch.manual_seed(0)
    model = Evaluator(EvaluatorConfig(text_dim=8, contents=3, styles=2, embed=16))
    motion, text = torch.nn.functional.normalize(torch.randn(4, 16), dim=-1), torch.randn(4, 8)
    content, group = torch.tensor([0, 1, 2, 0]), torch.arange(4)
    unlabelled = model.loss(motion, model.text(text), group, content, torch.tensor([1, NO_STYLE, NO_STYLE, 0]))
    labelled = torch.nn.functional.cross_entropy(model.style_head(motion[[0, 3]]), torch.tensor([1, 0]))
    contrastive, content_ce = unlabelled["contrastive"], unlabelled["content"]
    assert torch.allclose(unlabelled["loss"], contrastive + 0.5 * (content_ce + labelled))
    none = model.loss(motion, model.text(text), group, content, torch.full((4,), NO_STYLE))
    assert torch.allclose(none["loss"], none["contrastive"] + 0.5 * none["content"])  # no NaN from an empty mean


def test_the_committed_evaluator_recognises_real_motions_on_any_skeleton(tiny_dataset):
    """models/evaluator, which every table is measured with: its action head names the action of every real
    fixture clip on each of its skeletons, and the fixture caption closest to each clip describes its action."""
    from omniskel.model.eval.judge import Judge
    from omniskel.model.evaluator import DEFAULT_EVALUATOR

    judge = Judge(DEFAULT_EVALUATOR)
    motions, labels, captions = [], [], []
    for split in ("train", "test", "test1"):
        ds = SkeleMotion(tiny_dataset, split)
        for m, meta in enumerate(ds.motions):
            for s in ds.sequences_of[m]:
                positions, lengths = ds.sequence(int(s))
                motions.append((torch.from_numpy(positions), torch.from_numpy(lengths)))
                labels.append(meta["content"])
                captions.append(meta["captions"][0])
    predicted = judge.classify(motions)
    accuracy = np.mean([p == t for p, t in zip(predicted, labels)])
    assert accuracy >= 0.9, list(zip(predicted, labels))
    action_of = dict(zip(captions, labels))
    unique = sorted(action_of)
    similarity = judge.embed(motions) @ judge.embed_texts(unique).T  # (N, unique captions)
    best = [action_of[unique[int(i)]] for i in similarity.argmax(-1)]
    assert np.mean([b == t for b, t in zip(best, labels)]) >= 0.75  # measured 0.85; its top-1 R-precision is 0.78


def test_a_missing_evaluator_names_what_to_set(tmp_path):
    with pytest.raises(FileNotFoundError, match="OMNISKEL_EVALUATOR"):
        load_evaluator(tmp_path)
