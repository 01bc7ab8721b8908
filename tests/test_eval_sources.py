"""`omniskel eval sources` (model/eval/sources.py) on a two-source copy of the tiny fixture: the Bandai clips, and
an "extra" source holding the walk-turn clips (as a new action, only in train) and the raise-up-both-hands clips
relabelled "cartwheel" (an action the tiny evaluator does not know). An untrained tiny bundle and the quickly
trained tiny evaluator: the numbers mean nothing, the plumbing, the rows, the baseline deltas and the bars are
checked."""

import argparse
import json
import re
import shutil

import pytest
import torch
import yaml

from omniskel.model.dataset.loader import SkeleMotion
from omniskel.model.eval.commands import add_sources_arguments, run_sources
from omniskel.model.eval.judge import Judge
from omniskel.model.eval.sources import CONDITIONS, PARAPHRASES, REAL, eval_sources
from omniskel.model.metrics import jitter

from .conftest import ROOT

pytestmark = pytest.mark.usefixtures("one_torch_thread")

EXTRA = {"walk-turn-left": "walk-turn-left", "walk-turn-right": "walk-turn-right", "raise-up-both-hands": "cartwheel"}


@pytest.fixture(scope="module")
def two_sources(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("two_sources")
    shutil.copytree(tiny_dataset, out, dirs_exist_ok=True)
    for split in ("train", "val", "test", "test1"):
        path = out / split / "motions.json"
        motions = json.loads(path.read_text())
        for motion in motions:
            if motion["content"] in EXTRA:
                motion["corpus"], motion["content"] = "extra", EXTRA[motion["content"]]
        path.write_text(json.dumps(motions))
    return out


def run(bundle_dir, evaluator_dir, data, out, *extra):
    parser = argparse.ArgumentParser()
    add_sources_arguments(parser)
    args = parser.parse_args(["--bundle", str(bundle_dir), "--evaluator", str(evaluator_dir), "--data", str(data),
                              "--clips-per-action", "2", "--out", str(out), *extra])  # fmt: skip
    assert run_sources(args) == 0
    return json.loads((out / "eval_sources.json").read_text()), (out / "eval_sources.md").read_text()


@pytest.fixture(scope="module")
def first_run(bundle_dir, evaluator_dir, two_sources, tmp_path_factory):
    return run(bundle_dir, evaluator_dir, two_sources, tmp_path_factory.mktemp("sources"))


def test_every_source_and_action_gets_its_rows(first_run, two_sources):
    report, markdown = first_run
    test, train = SkeleMotion(two_sources, "test"), SkeleMotion(two_sources, "train")
    assert set(report["sources"]) == {"bandai", "extra"}
    expected = {}  # (source, action) → the split evaluated: test where the source has test clips of it
    for split, ds in (("train", train), ("test", test)):
        for motion in ds.motions:
            expected[motion["corpus"], motion["content"]] = split
    measured = {(s, a): row["split"] for s, rows in report["actions"].items() for a, row in rows.items()}
    assert measured == expected and ("extra", "walk-turn-left") in measured and ("bandai", "walk") in measured
    assert measured["extra", "walk-turn-left"] == "train" and measured["bandai", "run"] == "test"
    for source, rows in report["actions"].items():
        for action, row in rows.items():
            split = train if row["split"] == "train" else test
            available = sum(m["corpus"] == source and m["content"] == action for m in split.motions)
            assert row["clips"] == min(2, available) and row["train_captions"] == (row["split"] == "train")
            assert row["new"] == (source == "extra")  # the extra source's actions are not Bandai's
            assert list(row["accuracy"]) == [REAL, *CONDITIONS]
    extra = report["actions"]["extra"]
    assert not extra["cartwheel"]["known_to_evaluator"] and set(extra["cartwheel"]["accuracy"].values()) == {None}
    assert report["skipped_unknown_actions"] == ["extra/cartwheel"]
    for row in (extra["walk-turn-left"], report["actions"]["bandai"]["walk"]):
        assert all(0 <= v <= 1 for v in row["accuracy"].values())
    for source, measured_source in report["sources"].items():
        clips = sum(row["clips"] for row in report["actions"][source].values())
        assert measured_source["clips"] == clips and measured_source["r_precision_batch"] == min(32, clips)
        assert list(measured_source["rows"]) == [REAL, *CONDITIONS]
        assert measured_source["reference_clips"] == clips  # the fixture's sources have at most 2 clips an action
        assert measured_source["rows"][REAL]["fid"] == pytest.approx(0, abs=1e-4)  # real clips = the reference
        for name, row in measured_source["rows"].items():
            assert 0 <= row["top1"] <= row["top2"] <= row["top3"] <= 1 and row["fid"] > -1e-6
            assert {"stance_height_p95", "stance_on_floor", "below_floor", "planted_share", "jitter"} <= set(row)
            assert row["skeleton_error_mm"] < 1e-3, (source, name)  # MRO; the real clips are exact too
    bars = {b["bar"]: b for b in report["bars"]}
    assert bars["skeleton error ≤ 1e-6 m in every condition (extra)"]["pass"]
    assert "action accuracy ≥ 0.7 in every condition (extra/walk-turn-left, train captions)" in bars
    assert not any("bandai/" in name or "cartwheel" in name for name in bars)  # no accuracy bar on current actions
    assert not any("baseline" in name for name in bars)
    assert f"| extra | walk-turn-left (new), train captions | {extra['walk-turn-left']['clips']} |" in markdown
    assert (
        re.search(r"\| bandai \| walk \| \d \| ", markdown)
        and "Not counted" in markdown
        and "extra/cartwheel" in markdown
    )


def test_a_baseline_gives_deltas_and_flags_a_loss(first_run, bundle_dir, evaluator_dir, two_sources, tmp_path):
    """The same bundle against a baseline whose walk was far better and whose run was 0.01 better: walk's loss
    is flagged, run's is not; the extra source's actions have no baseline."""
    report, _ = first_run
    baseline = json.loads(json.dumps(report))
    walk, run_ = (baseline["actions"]["bandai"][a]["accuracy"] for a in ("walk", "run"))
    for condition in CONDITIONS:
        walk[condition] = 2.0
        run_[condition] += 0.01
    path = tmp_path / "baseline.json"
    path.write_text(json.dumps(baseline))
    again, markdown = run(bundle_dir, evaluator_dir, two_sources, tmp_path / "out", "--baseline", str(path))
    bandai = again["actions"]["bandai"]
    assert {a: r["accuracy"] for a, r in bandai.items()} == {
        a: r["accuracy"] for a, r in report["actions"]["bandai"].items()
    }  # the same seeds give the same generations
    for condition in CONDITIONS:
        assert bandai["walk"]["baseline_delta"][condition] == pytest.approx(bandai["walk"]["accuracy"][condition] - 2)
        assert bandai["run"]["baseline_delta"][condition] == pytest.approx(-0.01)
    assert bandai["walk"]["baseline_delta"][REAL] == 0  # the same evaluator sees the same real clips
    assert not any("baseline_delta" in row for row in again["actions"]["extra"].values())
    bars = {b["bar"]: b for b in again["bars"]}
    walk_bar = bars["accuracy loss against the baseline ≤ 0.05 in every condition (bandai/walk)"]
    run_bar = bars["accuracy loss against the baseline ≤ 0.05 in every condition (bandai/run)"]
    assert not walk_bar["pass"] and walk_bar["value"] <= -1 and run_bar["pass"]
    assert run_bar["value"] == pytest.approx(-0.01)
    assert f"| {walk_bar['bar']} | {walk_bar['value']:.4g}  | -0.05 | NO |" in markdown
    assert again["baseline"]["model_id"] == report["model_id"]


def test_an_oracle_answering_each_text_with_a_clip_of_its_action(two_sources, evaluator_dir):
    """A generator that answers a caption or paraphrase of action A with one real clip of A: in every condition
    A's accuracy is whether the evaluator labels that clip A, and a source row's jitter is its clips' mean."""
    action_of = {w: a for a, wordings in yaml.safe_load(PARAPHRASES.read_text())["actions"].items() for w in wordings}
    datasets = [SkeleMotion(two_sources, split) for split in ("train", "test")]
    for ds in datasets:
        action_of |= {caption: motion["content"] for motion in ds.motions for caption in motion["captions"]}
    train = datasets[0]
    clip_of = {}  # action → (positions (40, 22, 3), bone lengths) of its first train clip on the corpus rig
    for m, motion in enumerate(train.motions):
        positions, lengths = train.sequence(int(train.sequences_of[m][0]))
        clip_of.setdefault(motion["content"], (torch.as_tensor(positions[:40]), torch.as_tensor(lengths)))
    judge = Judge(evaluator_dir)
    label = dict(zip(clip_of, judge.classify(list(clip_of.values()))))
    report = eval_sources(None, evaluator_dir, two_sources, clips_per_action=2, seeds=2,
                          generator=lambda requests: [clip_of[action_of[r.text]][0] for r in requests])  # fmt: skip
    counted = 0
    for source, rows in report["actions"].items():
        for action, row in rows.items():
            if row["known_to_evaluator"]:
                counted += 1
                assert all(row["accuracy"][c] == float(label[action] == action) for c in CONDITIONS), action
        expected = sum(row["clips"] * float(jitter(clip_of[a][0])) for a, row in rows.items()) / sum(
            row["clips"] for row in rows.values()
        )
        for condition in CONDITIONS:
            assert report["sources"][source]["rows"][condition]["jitter"] == pytest.approx(expected, rel=1e-5)
    assert counted >= 5 and len(set(label.values())) >= 3  # clips of different actions get different labels


def test_the_mix_paraphrases_are_our_own_wordings():
    """3–5 wordings for every action the mix config names and every current action, none holding a phrase of
    that action's caption templates or training paraphrases (captions.yaml's "raises one hand, the left" reads as
    two YAML items; the bare "the left"/"the right" are not phrases)."""
    actions = yaml.safe_load(PARAPHRASES.read_text())["actions"]
    vocabulary = yaml.safe_load((ROOT / "model/dataset/captions.yaml").read_text())
    mix = yaml.safe_load((ROOT / "configs/data/mix.yaml").read_text())
    named = {a for source in mix["sources"].values() for a in (source.get("labels") or {}).values()}
    current = set(yaml.safe_load((ROOT / "configs/eval/paraphrases.yaml").read_text())["actions"])
    assert named | current <= set(actions) <= set(vocabulary["contents"])
    for action, wordings in actions.items():
        assert 3 <= len(wordings) <= 5 and len(set(wordings)) == len(wordings), action
        phrases = vocabulary["contents"][action] + vocabulary["paraphrases"]["contents"][action]
        for wording in wordings:
            for phrase in phrases:
                if phrase not in ("the left", "the right"):
                    assert not re.search(rf"\b{re.escape(phrase)}\b", wording), (action, wording, phrase)
