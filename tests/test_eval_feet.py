"""`omniskel eval feet` (model/eval/feet.py) with a generator of hand-made clips whose figures are known: walks
that stand still on the floor, runs that glide 3 cm above it; the real rows come from the tiny dataset."""

import json

import numpy as np
import pytest

from omniskel.model.dataset.loader import SkeleMotion
from omniskel.model.eval.feet import ACTIONS, caption_requests, clip_figures, eval_feet, summarise_clips
from omniskel.model.eval.generation import EvalRequest
from omniskel.model.eval.report import write_report
from omniskel.model.skeleton import Skeleton, presets

FRAMES = 30


def hand_made(requests: list[EvalRequest]) -> list[np.ndarray]:
    """A walk prompt: its skeleton's rest pose standing still on the floor; a run prompt: the same pose 3 cm up,
    gliding forward at 1 m/s (never planted, in stance nowhere)."""
    out = []
    for r in requests:
        pose = Skeleton.from_lengths(r.lengths).rest_positions()
        pose[:, 1] -= pose[:, 1].min()
        motion = np.repeat(pose[None], FRAMES, axis=0)
        if r.text in ACTIONS["run"]["prompts"]:
            motion[:, :, 1] += 0.03
            motion[:, :, 2] += np.arange(FRAMES)[:, None] / 20
        out.append(motion)
    return out


@pytest.fixture(scope="module")
def report(tiny_dataset):
    return eval_feet(hand_made, None, SkeleMotion(tiny_dataset, "test"), seeds=[1, 2], random_skeletons=1)


def test_every_prompt_on_every_skeleton_and_seed_is_measured(report):
    skeletons = len(presets()) + 1
    assert report["skeletons"][: len(presets())] == list(presets()) and len(report["skeletons"]) == skeletons
    for action, spec in ACTIONS.items():
        assert report["actions"][action]["generated"]["clips"] == len(spec["prompts"]) * skeletons * 2
    assert len(report["clips"]) == sum(len(s["prompts"]) for s in ACTIONS.values()) * skeletons * 2


def test_the_figures_and_bars_of_standing_and_gliding_clips(report):
    walk, run = report["actions"]["walk"]["generated"], report["actions"]["run"]["generated"]
    assert walk["stance_height_p95"]["worst"] < 0.01  # the shorter leg's foot of an asymmetric skeleton: 8 mm up
    assert walk["stance_on_floor"]["worst"] == 1.0 and walk["planted_share"]["worst"] == 1.0
    assert walk["below_floor"]["worst"] == 0.0 and walk["skating_ratio"]["worst"] == 0.0
    assert walk["skeleton_error_mm"]["worst"] < 1e-3
    assert run["stance_height_p95"] is None and run["no_stance"] == run["clips"]  # it never stands still
    assert run["planted_share"] == {"mean": 0.0, "worst": 0.0} and run["skating_ratio"]["mean"] == 1.0
    assert "accuracy" not in walk  # no judge
    passed = {b["bar"]: b["pass"] for b in report["bars"]}
    assert passed["stance height p95 ≤ 1 cm (walk, mean)"] and not passed["stance height p95 ≤ 1 cm (run, mean)"]
    assert not passed["each foot planted ≥ 25% of the time (run, mean)"]


def test_real_clips_by_corpus_and_the_report_files(report, tiny_dataset, tmp_path):
    """The tiny test split holds one Bandai walk and one run, each with its mirrored copy."""
    assert report["actions"]["walk"]["real"]["bandai"]["clips"] == 2
    assert report["actions"]["run"]["real"]["bandai"]["clips"] == 2
    full = {"kind": "feet", "model_id": "hand-made", "data": str(tiny_dataset), "real_split": "test", **report}
    json_path, md_path = write_report(full, tmp_path)
    assert json_path.name == "eval_feet.json" and json.loads(json_path.read_text())["kind"] == "feet"
    markdown = md_path.read_text()
    assert "## walk" in markdown and "## run" in markdown and "| real bandai | 2 |" in markdown
    assert "| generated | 24 | 24 | — |" in markdown  # the runs: no stance, so no stance height


def test_summaries_leave_clips_without_stance_out_of_the_stance_figures():
    clips = [
        {"stance_height_p95": 0.02, "stance_on_floor": 0.5, "below_floor": 0.0, "planted_share": 0.4,
         "skating_ratio": 0.1, "jitter": 10.0, "skeleton_error_mm": 0.0},
        {"stance_height_p95": float("nan"), "stance_on_floor": float("nan"), "below_floor": 0.03, "planted_share": 0.0,
         "skating_ratio": 0.3, "jitter": 30.0, "skeleton_error_mm": 0.0},
    ]  # fmt: skip
    s = summarise_clips(clips)
    assert s["stance_height_p95"] == {"mean": 0.02, "worst": 0.02} and s["no_stance"] == 1
    assert s["planted_share"] == {"mean": 0.2, "worst": 0.0} and s["below_floor"]["worst"] == 0.03
    assert s["jitter"] == {"mean": 20.0, "worst": 30.0}


class LabelsEverythingAWalk:
    """A judge that knows walks and waves (not runs) and calls every motion a walk."""

    contents = ("walk", "wave-left-hand", "wave-right-hand")

    def classify(self, motions):
        return ["walk"] * len(motions)


def gliding(requests: list[EvalRequest]) -> list[np.ndarray]:
    """Every request: its skeleton's rest pose 3 cm above the floor, gliding at 1 m/s (skating in every step)."""
    out = []
    for r in requests:
        pose = Skeleton.from_lengths(r.lengths).rest_positions()
        motion = np.repeat(pose[None] - [0.0, pose[:, 1].min() - 0.03, 0.0], FRAMES, axis=0)
        motion[:, :, 2] += np.arange(FRAMES)[:, None] / 20
        out.append(motion)
    return out


def test_the_broad_caption_sample_beside_its_real_clips_and_its_bars(tiny_dataset, tmp_path):
    """--captions: the split's motions whose action the judge knows (the tiny test split: two walks, two waves;
    its two runs are unknown to this judge), at most that many, each once, at its own length rounded down to 4
    frames, beside the same real sequences and frames; the accuracy is the judge's (every motion called a walk:
    half right); standing clips pass the skating and jitter bars over all actions, gliding ones fail skating."""
    ds = SkeleMotion(tiny_dataset, "test")
    judge = LabelsEverythingAWalk()
    cases = caption_requests(ds, 10, judge.contents, np.random.default_rng(0))
    assert sorted(content for content, _, _ in cases) == ["walk", "walk", "wave-left-hand", "wave-right-hand"]
    assert len({int(ds.motion[sequence]) for _, _, sequence in cases}) == 4
    for content, request, sequence in cases:
        motion = ds.motions[int(ds.motion[sequence])]
        assert motion["content"] == content and request.text in motion["captions"]
        assert request.frames == ds.motion_frames(int(ds.motion[sequence])) // 4 * 4
    short = SkeleMotion(tiny_dataset, "test")
    short.motion_frames = lambda m: 11 if short.motions[m]["content"] == "walk" else ds.motion_frames(m)  # < 0.5 s
    kept = caption_requests(short, 10, judge.contents, np.random.default_rng(0))
    assert sorted(content for content, _, _ in kept) == ["wave-left-hand", "wave-right-hand"]  # no request < 0.5 s
    standing = eval_feet(hand_made, judge, ds, seeds=[1], random_skeletons=1, captions=10)
    sample = standing["captions"]
    assert sample["generated"]["clips"] == sample["real"]["clips"] == 4 and sample["generated"]["accuracy"] == 0.5
    real = [(ds.sequence(sequence)[0][: r.frames], ds.sequence(sequence)[1]) for _, r, sequence in cases]
    assert sample["real"] == summarise_clips([clip_figures(p, lengths) for p, lengths in real])
    assert sample["generated"]["skating_ratio"]["mean"] == 0.0 and sample["real"]["jitter"]["mean"] > 0
    passed = {b["bar"]: b["pass"] for b in standing["bars"]}
    assert passed["skating ratio ≤ 0.09 (all actions, mean)"] and passed["jitter ≤ 1.2 × real (all actions, mean)"]
    slides = {b["bar"]: b["pass"] for b in eval_feet(gliding, judge, ds, [1], 1, captions=10)["bars"]}
    assert not slides["skating ratio ≤ 0.09 (all actions, mean)"]
    full = {"kind": "feet", "model_id": "hand-made", "data": str(tiny_dataset), "real_split": "test", **standing}
    markdown = write_report(full, tmp_path)[1].read_text()
    assert "## all actions" in markdown and "| generated | 4 | 0 |" in markdown and "| 0.500 |" in markdown
    assert "captions" not in eval_feet(hand_made, None, ds, [1], 1, captions=10)  # no judge, no labels: no sample
