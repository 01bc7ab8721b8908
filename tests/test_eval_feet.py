"""`omniskel eval feet` (model/eval/feet.py) with a generator of hand-made clips whose figures are known: walks
that stand still on the floor, runs that glide 3 cm above it; the real rows come from the tiny dataset."""

import json

import numpy as np
import pytest

from omniskel.model.dataset.loader import SkeleMotion
from omniskel.model.eval.feet import ACTIONS, eval_feet, summarise_clips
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
