"""The SkeleMotion build from real mocap: standardisation, splits, randomised skeletons, captions."""

import itertools
import json
import re

import numpy as np
import pytest
import torch
import yaml

from omniskel.model.dataset.build import SPLITS, build_dataset
from omniskel.model.dataset.captions import make_captions, mirror_label, vocabulary
from omniskel.model.dataset.loader import SkeleMotion
from omniskel.model.dataset.randomize import SkeletonDistribution, repose_numpy
from omniskel.model.dataset.readers.bandai import split_of
from omniskel.model.dataset.standardize import align, mirror, resample, windows
from omniskel.model.features import bone_lengths_of, facing_rotation
from omniskel.model.skeleton import JOINT_INDEX, presets

from .conftest import CORPUS, DATA_CONFIG, ROOT, TINY_CLIPS


def test_splits_follow_the_corpus_readme():
    assert split_of(2, 10) == "test" and split_of(2, 20) == "test"
    assert split_of(2, 11) == "train" and split_of(2, 1) == "train" and split_of(2, 15) == "train"
    assert split_of(2, 5) == "val" and split_of(2, 25) == "val"
    assert split_of(1, 10) == "test1" and split_of(1, 3) == "test1"


def test_no_clip_is_in_two_splits(tiny_dataset):
    sources = {split: {m["source"] for m in SkeleMotion(tiny_dataset, split).motions} for split in SPLITS}
    assert all(sources.values())
    for a, b in itertools.combinations(SPLITS, 2):
        assert not sources[a] & sources[b], (a, b)
    for name in sources["train"]:
        assert name.startswith("dataset-2_") and int(name.rsplit("_", 1)[1][:3]) % 10 not in (0, 5)


def test_standardised_clips(tiny_dataset):
    ds = SkeleMotion(tiny_dataset, "train")
    for seq in range(len(ds.start)):
        pos, lengths = ds.sequence(seq)
        assert 20 <= len(pos) <= 196
        assert abs(pos[..., 1].min()) < 1e-5  # floor at y = 0
        assert np.abs(pos[0, 0, [0, 2]]).max() < 1e-5  # root at the xz origin at frame 0
        # faces +Z at frame 0 and the left hip is on +X (re-posing on an asymmetric skeleton moves the
        # hip/shoulder "across" vector by a few mrad, hence the tolerance)
        to_front = facing_rotation(torch.from_numpy(pos[:1]).double(), smooth=False)
        assert abs(to_front[0, 2].item()) < 1e-2 and to_front[0, 0].item() > 0.999
        assert pos[0, JOINT_INDEX["left_hip"], 0] > pos[0, JOINT_INDEX["right_hip"], 0]
        # the bone lengths are the sequence's skeleton on every frame
        assert np.abs(bone_lengths_of(torch.from_numpy(pos)).numpy() - lengths).max() < 1e-4


def test_each_motion_has_the_corpus_rig_and_k_random_skeletons(tiny_dataset):
    ds = SkeleMotion(tiny_dataset, "train")
    base = presets()["default"].bone_lengths
    for m in range(len(ds)):
        seqs = ds.sequences_of[m]
        assert len(seqs) == 5
        lengths = ds.skeletons[ds.skeleton[seqs]]
        assert np.allclose(lengths[0], base, atol=1e-6)
        assert len({tuple(np.round(s, 4)) for s in lengths}) == 5
        frames = {int(ds.length[s]) for s in seqs}
        assert len(frames) == 1


def test_mirrored_motions_swap_sides_and_text(tiny_dataset):
    ds = SkeleMotion(tiny_dataset, "train")
    wave = [m for m in ds.motions if m["source"] == "dataset-2_wave-right-hand_normal_001.bvh"]
    assert {m["mirrored"] for m in wave} == {False, True}
    mirrored = next(m for m in wave if m["mirrored"])
    assert mirrored["content"] == "wave-left-hand"
    assert all("right" not in c for c in mirrored["captions"])
    assert mirror_label("walk-turn-left") == "walk-turn-right"


def test_repose_keeps_directions_and_sets_lengths():
    rng = np.random.default_rng(0)
    base = presets()["default"].bone_lengths
    pos = align(presets()["default"].rest_positions()[None].repeat(3, 0) + rng.normal(0, 0.01, (3, 22, 3)))
    dist = SkeletonDistribution(base=base, config=json.loads(json.dumps(_distribution())))
    target = dist.sample(rng)
    out = repose_numpy(pos, bone_lengths_of(torch.from_numpy(pos)).numpy()[0], target)
    new = torch.from_numpy(out)
    assert np.abs(bone_lengths_of(new).numpy() - target).max() < 1e-9
    old_dir = pos[:, 1:] - pos[:, [0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]]
    new_dir = out[:, 1:] - out[:, [0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]]
    cos = (old_dir * new_dir).sum(-1) / np.linalg.norm(old_dir, axis=-1) / np.linalg.norm(new_dir, axis=-1)
    assert cos.min() > 1 - 1e-9
    assert abs(out[..., 1].min()) < 1e-12


def _distribution():
    import yaml

    return yaml.safe_load(DATA_CONFIG.read_text())["skeleton_distribution"]


def test_random_skeletons_are_mostly_symmetric_and_varied():
    rng = np.random.default_rng(1)
    dist = SkeletonDistribution(base=presets()["default"].bone_lengths, config=_distribution())
    samples = np.array([dist.sample(rng) for _ in range(400)])
    left, right = JOINT_INDEX["left_knee"], JOINT_INDEX["right_knee"]
    symmetric = np.isclose(samples[:, left], samples[:, right])
    assert 0.7 < symmetric.mean() < 0.9  # asymmetry_probability = 0.2
    ratio = samples[:, JOINT_INDEX["left_ankle"]] / presets()["default"].bone_lengths[JOINT_INDEX["left_ankle"]]
    assert ratio.min() < 0.6 and ratio.max() > 1.3  # children and tall adults


def test_resample_and_windows():
    pos = np.arange(31, dtype=float)[:, None, None] * np.ones((1, 22, 3))
    out = resample(pos, 30, 20)
    assert out.shape[0] == 21 and np.allclose(out[:, 0, 0], np.arange(21) * 1.5)
    assert windows(39, 196, 40) == []
    assert windows(196, 196, 40) == [(0, 196)]
    assert windows(400, 196, 40) == [(0, 133), (133, 133), (266, 133)]
    m = mirror(np.random.default_rng(0).normal(size=(2, 22, 3)))
    assert np.allclose(mirror(mirror(m)), m)
    assert np.allclose(mirror(m)[:, JOINT_INDEX["left_wrist"], 0], -m[:, JOINT_INDEX["right_wrist"], 0])


def test_captions_vary():
    rng = np.random.default_rng(0)
    caps = make_captions("walk", "exhausted", 3, rng)
    assert len(set(caps)) == 3 and all(c[0].isupper() and c.endswith(".") for c in caps)


def _words(value) -> set[str]:
    if isinstance(value, str):
        return set(re.findall(r"[a-z\-]+", value.lower()))
    items = value.items() if isinstance(value, dict) else enumerate(value)
    return set().union(set(), *(_words(v) | (_words(k) if isinstance(k, str) else set()) for k, v in items))


def test_training_paraphrases_teach_no_word_of_the_text_control_prompts():
    """The text-control check (configs/eval/paraphrases.yaml) measures wordings the models were not taught:
    no word of its prompts that the corpus captions lack may appear in the training-time paraphrases."""
    corpus, paraphrases = vocabulary("corpus"), vocabulary("paraphrases")
    taught = _words({k: corpus[k] for k in ("subjects", "templates", "nouns", "contents", "styles")})
    prompts = _words(yaml.safe_load((ROOT / "configs/eval/paraphrases.yaml").read_text())["actions"])
    assert prompts - taught  # the check's own wordings exist...
    assert not _words(corpus["paraphrases"]) & (prompts - taught)  # ...and the augmentation avoids them
    assert set(paraphrases["contents"]) == set(corpus["contents"])
    caps = make_captions("walk", "exhausted", 3, np.random.default_rng(0), kind="paraphrases")
    assert len(set(caps)) == 3 and not set(caps) & set(make_captions("walk", "exhausted", 30, np.random.default_rng(0)))


def test_development_prompts_share_no_untaught_word_with_the_text_control_prompts():
    """configs/eval/dev_paraphrases.yaml is for choices, paraphrases.yaml for the report: the words of their
    own (in neither the corpus captions nor the training paraphrases) differ, and they cover the same actions."""
    corpus = vocabulary("corpus")
    taught = _words({k: corpus[k] for k in ("subjects", "templates", "nouns", "contents", "styles")})
    taught |= _words(corpus["paraphrases"])
    files = [yaml.safe_load((ROOT / "configs/eval" / f).read_text())["actions"]
             for f in ("paraphrases.yaml", "dev_paraphrases.yaml")]  # fmt: skip
    held_out, development = (_words(actions) - taught for actions in files)
    assert development and held_out and not development & held_out
    assert set(files[0]) == set(files[1])


def test_rebuild_is_cached(tiny_dataset):
    card = json.loads((tiny_dataset / "card.json").read_text())
    again = build_dataset(DATA_CONFIG, tiny_dataset, source=CORPUS, members=TINY_CLIPS, progress=False)
    assert again["cache_key"] == card["cache_key"] and again["build_seconds"] == card["build_seconds"]
    assert card["clips_read"] == len(TINY_CLIPS)


def test_pairs_are_one_motion_on_two_skeletons(tiny_dataset):
    ds = SkeleMotion(tiny_dataset, "train")
    batch = ds.sample_pairs(16, 32, np.random.default_rng(0))
    assert batch.positions_in.shape == (16, 33, 22, 3) == batch.positions_tgt.shape
    assert (np.abs(batch.lengths_in - batch.lengths_tgt).max(axis=1) > 1e-6).all()
    # same motion: bone directions agree
    a, b = (torch.from_numpy(np.ascontiguousarray(x)) for x in (batch.positions_in, batch.positions_tgt))
    from omniskel.model.kinematics import bone_vectors

    da, db = bone_vectors(a)[..., 1:, :], bone_vectors(b)[..., 1:, :]
    cos = (da * db).sum(-1) / da.norm(dim=-1) / db.norm(dim=-1)
    assert cos.min() > 0.999
    with pytest.raises(ValueError):
        ds.sample_pairs(2, 10_000, np.random.default_rng(0))
