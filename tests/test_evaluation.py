"""The evaluation suite (model/eval/) on the tiny fixture: an untrained tiny bundle and a quickly trained
tiny evaluator, with the reduced protocol. Numbers of untrained models mean nothing; what is checked is the
plumbing (an oracle generator must reproduce the real-motion rows), the restorations (exact bone lengths) and
the report (every row, label and bar)."""

import argparse
import json

import numpy as np
import pytest
import torch

from omniskel.model.dataset.loader import SkeleMotion
from omniskel.model.eval.clips import Clip, sample_clips
from omniskel.model.eval.commands import add_vae_arguments, run_vae
from omniskel.model.eval.judge import Judge
from omniskel.model.eval.protocol import FULL, QUICK
from omniskel.model.eval.report import text_control_markdown, write_report
from omniskel.model.eval.rows import RESTORATIONS
from omniskel.model.eval.style import StyleReader
from omniskel.model.eval.text_control import PARAPHRASES, load_paraphrases, text_control
from omniskel.model.eval.text_to_motion import eval_t2m

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# the leading keys of every metric row, in the order of the reports the model card's tables come from
ALIGNMENT = ["fid", "top1", "top2", "top3", "matching", "style_accuracy"]


def test_protocol_fits_the_split():
    full = FULL.fitted(442)  # the real `test` split keeps MoMask's protocol
    assert (full.batch_size, full.max_batches, full.mm_batches, full.diversity_pairs) == (32, 13, 3, 300)
    small = FULL.fitted(3)
    assert (small.batch_size, small.max_batches, small.diversity_pairs) == (3, 1, 3)
    assert QUICK.fitted(442).max_batches == 2


def test_clips_follow_the_momask_lengths(tiny_dataset):
    ds = SkeleMotion(tiny_dataset, "train")
    protocol = FULL.fitted(len(ds))
    for setting in ("canonical", "random"):
        clips = [c for b in sample_clips(ds, protocol, np.random.default_rng(1), setting, extra=1) for c in b]
        assert len({c.motion for c in clips}) == len(clips) == protocol.batch_size * protocol.max_batches
        for c in clips:
            total = ds.motion_frames(c.motion)
            assert c.frames % 4 == 0 and total - 1 - 8 < c.frames <= total - 1
            assert c.start >= 0 and c.start + c.frames + 1 <= total
            seqs = list(ds.sequences_of[c.motion])
            assert c.sequence in seqs and c.source in seqs and c.source != c.sequence
            assert c.caption in ds.motions[c.motion]["captions"]
            if setting == "canonical":
                assert c.sequence == seqs[0]


def test_oracle_generator_reproduces_the_real_rows(tiny_dataset, evaluator_dir):
    """A generator that returns the real clips must score exactly like the real reference rows."""
    ds = SkeleMotion(tiny_dataset, "test")

    def oracle(requests):
        return [ds.sequence(r.clip.sequence)[0][r.clip.start : r.clip.start + r.frames] for r in requests]

    report = eval_t2m(None, evaluator_dir, tiny_dataset, "test", quick=True, paraphrases=None, generator=oracle)
    for setting, rows in report["settings"].items():
        (_, real), (_, gen) = rows.items()
        assert gen["fid"]["mean"] == pytest.approx(0.0, abs=1e-4), setting
        assert gen["multimodality"]["mean"] == pytest.approx(0.0, abs=1e-6)
        for key in ("top1", "top2", "top3", "matching", "style_accuracy", "diversity", "jitter", "skating_ratio",
                    "skeleton_error_mm"):  # fmt: skip
            assert gen[key]["mean"] == pytest.approx(real[key]["mean"], abs=1e-5), (setting, key)
        assert real["fid"]["mean"] > 0  # test vs train differ
    bars = {b["bar"]: b["pass"] for b in report["bars"]}
    assert bars["R-precision top-3 ≥ 0.9 × real (canonical)"] and bars["jitter ≤ 1.2 × real (random)"]


def test_style_reader_names_the_nearest_labels_style(tiny_dataset, evaluator_dir):
    """A motion embedded at a label's prototype reads as that label's style; a split of one style has none."""
    ds = SkeleMotion(tiny_dataset, "train")
    reader = StyleReader(Judge(evaluator_dir), ds)
    assert reader.active and len({style for _, style in reader.labels}) >= 2
    own = {
        label: next(m for m, x in enumerate(ds.motions) if (x["content"], x["style"]) == label)
        for label in reader.labels
    }
    clips = [Clip(own[label], 0, 0, 0, 4, "") for label in reader.labels]
    assert reader.score(reader.prototypes * 3.0, clips) == {"style_accuracy": 1.0}  # scale does not matter
    shifted = clips[1:] + clips[:1]  # each embedding now stands for the next label's motion
    expected = np.mean([a[1] == b[1] for a, b in zip(reader.labels, reader.labels[1:] + reader.labels[:1])])
    assert reader.score(reader.prototypes, shifted)["style_accuracy"] == pytest.approx(expected) and expected < 1
    for motion in ds.motions:
        motion["style"] = "normal"
    assert StyleReader(Judge(evaluator_dir), ds).score(reader.prototypes, clips) == {}


def test_text_control_names_what_each_prompt_was_taken_for(tiny_dataset, evaluator_dir):
    """A generator that answers every prompt with one real clip: every prompt is classified as that clip's
    label on every skeleton and seed, so exactly the prompts of that action are right."""
    ds = SkeleMotion(tiny_dataset, "train")
    judge = Judge(evaluator_dir)
    clip = ds.sequence(0)[0][:60]
    label = judge.classify([(torch.as_tensor(clip), torch.as_tensor(ds.sequence(0)[1]))])[0]
    actions, skeletons = load_paraphrases(PARAPHRASES)
    report = text_control(lambda requests: [clip] * len(requests), judge, actions, skeletons, seeds=2)
    known = [a for a in actions if a in judge.contents]
    assert [r["prompt"] for r in report["per_prompt"]] == [p for a in known for p in actions[a]]
    for row in report["per_prompt"]:
        assert row["classified_as"] == {label: 2 * len(skeletons)}
        assert row["accuracy"] == float(row["action"] == label)
    text = "\n".join(text_control_markdown(report, "as served"))
    missed = [r for r in report["per_prompt"] if r["action"] != label]
    assert missed and all(f"| {r['prompt']} | {r['action']} | 0.00 | {label} {2 * len(skeletons)} |" in text
                          for r in missed)  # fmt: skip


def test_eval_t2m_quick_on_a_random_bundle(tiny_dataset, evaluator_dir, bundle_dir, tmp_path):
    report = eval_t2m(bundle_dir, evaluator_dir, tiny_dataset, "test", quick=True)
    assert report["evaluator"]["label"] == "project evaluator" and report["protocol"]["repeats"] == 2
    for rows in report["settings"].values():
        assert len(rows) == 2
        for row in rows.values():
            assert 0 <= row["top1"]["mean"] <= row["top2"]["mean"] <= row["top3"]["mean"] <= 1
            assert all(np.isfinite(v["mean"]) and v["ci95"] >= 0 for v in row.values())
        real, gen = rows.values()
        assert list(real) == [*ALIGNMENT, "diversity", "skeleton_error_mm", "jitter", "skating_ratio"]
        assert list(gen) == [*ALIGNMENT, "diversity", "multimodality", "skeleton_error_mm", "jitter", "skating_ratio"]
        assert gen["skeleton_error_mm"]["mean"] < 1e-3  # MRO: exact bones on every generated skeleton
        assert gen["multimodality"]["mean"] > 0  # different seeds give different motions
    tc = report["text_control"]
    assert set(tc["per_skeleton"]) == {"default", "child", "tall_adult", "asymmetric"}
    assert "wave-both-hands" in tc["skipped_unknown_actions"]  # not in the fixture's train split
    assert all(0 <= r["accuracy"] <= 1 and r["skeleton_error_mm"] < 1e-3 for r in tc["per_skeleton"].values())
    mean_over_prompts = np.mean([r["accuracy"] for r in tc["per_prompt"]])
    assert mean_over_prompts == pytest.approx(np.mean([r["accuracy"] for r in tc["per_skeleton"].values()]))
    generations = tc["generations_per_prompt_and_skeleton"] * len(tc["per_skeleton"])
    assert all(sum(r["classified_as"].values()) == generations for r in tc["per_prompt"])
    fixed = report["text_control_fixed_duration"]
    assert tc["duration_s"] == "length estimator" and fixed["duration_s"] == fixed["mean_duration_s"] == 4.0
    assert set(fixed["per_skeleton"]) == set(tc["per_skeleton"])
    json_path, md_path = write_report(report, tmp_path)
    assert json.loads(json_path.read_text())["kind"] == "t2m"
    text = md_path.read_text()
    assert "project evaluator" in text and "## Random skeletons" in text and text.count("\n| asymmetric | ") == 2
    assert text.count("| Action | default | child | tall_adult | asymmetric |") == 2 and "| walk | " in text
    assert text.count("| OmniSkel (omniskel-tiny-untrained-") == 2


def test_eval_vae_cli_quick(tiny_dataset, evaluator_dir, bundle_dir, tmp_path):
    parser = argparse.ArgumentParser()
    add_vae_arguments(parser)
    args = parser.parse_args(
        ["--checkpoint", str(bundle_dir), "--ablation", f"copy={bundle_dir / 'vae'}", "--evaluator",
         str(evaluator_dir), "--data", str(tiny_dataset), "--split", "test", "test1", "--out", str(tmp_path),
         "--quick"]
    )  # fmt: skip
    assert run_vae(args) == 0
    for split in ("test", "test1"):
        report = json.loads((tmp_path / f"eval_vae_{split}.json").read_text())
        for rows in report["settings"].values():
            assert list(rows[f"real {split} (reference)"]) == [*ALIGNMENT, "skeleton_error_mm", "skating_ratio"]
            for restoration in RESTORATIONS:
                assert list(rows[f"SR-VAE, {restoration}"]) == [
                    *ALIGNMENT, "mpjpe_mm", "skeleton_error_mm", "jitter_error", "skating_ratio"
                ], restoration  # fmt: skip
            mro, rot, pos = (
                rows[f"SR-VAE, {r}"] for r in ("MRO", "rotation-based restoration", "position-based (no MRO)")
            )
            assert mro["skeleton_error_mm"]["mean"] < 1e-3 and rot["skeleton_error_mm"]["mean"] < 1e-3
            assert pos["skeleton_error_mm"]["mean"] > 1.0  # an untrained decoder's bones are far off
            assert rows["copy, MRO"] == mro  # every checkpoint sees the same clips
        t = report["token_invariance"]
        assert t["skeletons"] == ["child", "tall_adult", "asymmetric"] and t["chance"] == 1 / 32
        assert 0 <= t["same_motion_agreement"] <= 1 and 0 <= t["other_motion_agreement"] <= 1
        assert set(t["same_motion_agreement_by_pair"]) == {
            "child~tall_adult",
            "child~asymmetric",
            "tall_adult~asymmetric",
        }
        assert "codebook_usage_0" in report["validation"]
        assert all(b["pass"] for b in report["bars"])  # MRO's bones are exact
        assert "| SR-VAE, rotation-based restoration |" in (tmp_path / f"eval_vae_{split}.md").read_text()
    with pytest.raises(SystemExit, match="NAME=DIR"):
        run_vae(parser.parse_args([*map(str, ["--checkpoint", bundle_dir, "--ablation", "bad", "--evaluator",
                                                  evaluator_dir, "--out", tmp_path])]))  # fmt: skip
