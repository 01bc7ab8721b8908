"""A bundle's vocabulary (model/vocabulary.py): built from a dataset's captions, stored, loaded, checked per request
by the pipeline, written into the JSON file and the CLI's summary; a bundle without one still generates."""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch
import yaml

from omniskel.model.bundle import load_bundle, make_random_bundle
from omniskel.model.dataset.captions import paraphrase_pool
from omniskel.model.export.json_format import json_schema
from omniskel.model.generate_command import _vocabulary_note, generate_to_file
from omniskel.model.motion_file import motion_file
from omniskel.model.pipeline import GenerationResult, Pipeline
from omniskel.model.request import GenerationRequest, RequestError, Segment
from omniskel.model.skeleton import presets
from omniskel.model.text_encoder import HashTextEncoder
from omniskel.model.vocabulary import (
    DEV_PROMPTS,
    HELD_OUT_PROMPTS,
    OutOfVocabularyError,
    build_vocabulary,
    choose_threshold,
    load_vocabulary,
    prompt_sets,
    run_bundle,
    run_eval,
    save_vocabulary,
    training_captions,
)

MOTIONS = {
    "train": [
        {"content": "walk", "style": "normal", "captions": ["A person walks forward.", "Someone walks ahead."]},
        {"content": "wave-right-hand", "style": "elderly", "captions": ["An old man waves the right hand."]},
        {"content": "walk", "style": "normal", "captions": ["A person walks forward."]},
    ],
    "val": [{"content": "run", "style": "normal", "captions": ["A person runs forward."]}],
}
KNOWN = "A person walks forward."
UNKNOWN = "juggling flaming torches on a unicycle"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("dataset")
    for split, motions in MOTIONS.items():
        (root / split).mkdir()
        (root / split / "motions.json").write_text(json.dumps(motions))
    (root / "card.json").write_text(json.dumps({"cache_key": "k", "sources": {"fake": {"path": "x", "licence": "L"}}}))
    return root


@pytest.fixture(scope="module")
def prompts(tmp_path_factory):
    path = tmp_path_factory.mktemp("prompts") / "dev.yaml"
    known = {
        "walk": ["a person walks ahead", "someone walks forward"],
        "wave-right-hand": ["a man waves the right hand"],
    }
    path.write_text(yaml.safe_dump({"unknown": [UNKNOWN, "cooking soup in a kitchen"], "known": known}))
    return path


@pytest.fixture(scope="module")
def bare_bundle(tmp_path_factory):
    path = tmp_path_factory.mktemp("bundles") / "bare"
    make_random_bundle(path, size="tiny")
    return path


@pytest.fixture(scope="module")
def vocab_bundle(bare_bundle, dataset, prompts, tmp_path_factory):
    """The tiny bundle with a vocabulary of MOTIONS' train split, made by `omniskel bundle vocabulary`."""
    path = tmp_path_factory.mktemp("bundles") / "with_vocabulary"
    shutil.copytree(bare_bundle, path)
    args = argparse.Namespace(bundle=str(path), dataset=str(dataset), splits=["train"], text_augmentation=None,
                              prompts=[str(prompts)])  # fmt: skip
    assert run_bundle(args) == 0
    return path


def test_training_captions_are_the_splits_captions_and_the_paraphrase_pools(dataset):
    plain = training_captions(dataset, ["train"])
    assert plain == {("walk", "normal"): ["A person walks forward.", "Someone walks ahead."],
                     ("wave-right-hand", "elderly"): ["An old man waves the right hand."]}  # fmt: skip
    augmented = training_captions(dataset, ["train", "val"], {"share": 0.5, "per_label": 5, "seed": 3})
    assert set(augmented) == {*plain, ("run", "normal")}
    pool = paraphrase_pool("run", "normal", 5, 3)  # what TokenData.add_paraphrases trains on
    assert len(pool) == 5 and set(augmented["run", "normal"]) == {"A person runs forward.", *pool}
    assert training_captions(dataset, ["train"], {"share": 0.0, "per_label": 5}) == plain  # no paraphrases trained


def test_an_unstyled_source_beside_a_styled_one_gives_its_captions_and_paraphrases_but_no_style(tmp_path):
    """A mix: Bandai's run has styles, ASE's run (and HDM05's squat) none; paraphrases come from `unstyled`."""
    motions = [{"content": "run", "style": "normal", "captions": ["A person runs forward."]},
               {"content": "run", "style": None, "captions": ["A person runs ahead."]},
               {"content": "squat", "style": None, "captions": ["A person does a squat."]}]  # fmt: skip
    (tmp_path / "train").mkdir()
    (tmp_path / "train" / "motions.json").write_text(json.dumps(motions))
    found = training_captions(tmp_path, ["train"], {"share": 0.5, "per_label": 4, "seed": 3})
    assert list(found) == [("run", None), ("run", "normal"), ("squat", None)]
    assert set(paraphrase_pool("squat", None, 4, 3)) <= set(found["squat", None])
    dev = tmp_path / "dev.yaml"
    dev.write_text(yaml.safe_dump({"unknown": [UNKNOWN], "known": {"squat": ["someone squats down"]}}))
    vocabulary = build_vocabulary(HashTextEncoder(32), found, {}, prompts=[dev])
    assert vocabulary.actions == ["run", "squat"] and vocabulary.styles == ["normal"]


def test_choose_threshold_keeps_the_most_room_to_both_bars_in_the_middle_of_the_widest_gap():
    assert choose_threshold(np.array([0.1, 0.3]), np.array([0.7, 0.9])) == 0.5
    # overlapping: flagging one unknown and no known prompt (gap 0.1–0.5) beats flagging all of both halves
    assert choose_threshold(np.array([0.1, 0.6]), np.array([0.5, 0.9])) == 0.3
    # 9 of 10 unknown flagged and no known one (room 0.1 to both bars) beats all unknown and 1 of 5 known
    unknown, known = np.linspace(0.1, 0.5, 9).tolist() + [0.8], [0.7, 0.85, 0.9, 0.95, 1.0]
    assert choose_threshold(np.array(unknown), np.array(known)) == 0.6  # the gap 0.5–0.7


def test_the_vocabulary_round_trips_and_says_where_it_came_from(vocab_bundle, bare_bundle, tmp_path):
    bundle = load_bundle(vocab_bundle)
    vocabulary = bundle.vocabulary
    assert vocabulary.actions == ["walk", "wave-right-hand"] and vocabulary.styles == ["elderly", "normal"]
    assert sorted(vocabulary.captions) == sorted({c for m in MOTIONS["train"] for c in m["captions"]})
    exact = bundle.text_encoder.encode(vocabulary.captions)
    torch.testing.assert_close(vocabulary.embeddings, exact, atol=2e-3, rtol=0)  # stored as float16
    about = json.loads((vocab_bundle / "vocabulary.json").read_text())
    assert about["dataset"] == {
        "splits": ["train"],
        "cache_key": "k",
        "sources": {"fake": {"path": "x", "licence": "L"}},
    }
    assert about["unknown_prompts"] == 2 and about["known_prompts"] == 3  # the rates of the chosen threshold
    assert 0 < vocabulary.threshold < 1
    save_vocabulary(tmp_path, vocabulary)
    again = load_vocabulary(tmp_path, bundle.text_encoder)
    assert again.captions == vocabulary.captions and again.labels == vocabulary.labels
    assert again.threshold == vocabulary.threshold
    torch.testing.assert_close(again.embeddings, vocabulary.embeddings, atol=1e-3, rtol=0)
    assert load_bundle(bare_bundle).vocabulary is None


def test_eval_vocabulary_prints_the_flag_rates(vocab_bundle, bare_bundle, prompts, capsys):
    assert run_eval(argparse.Namespace(bundle=str(vocab_bundle), prompts=[str(prompts)])) == 0
    report = json.loads(capsys.readouterr().out)
    vocabulary = load_bundle(vocab_bundle).vocabulary
    rates = report[str(prompts)]
    assert report["threshold"] == vocabulary.threshold and (rates["unknown_prompts"], rates["known_prompts"]) == (2, 3)
    assert rates["unknown_flagged"] == vocabulary.about["unknown_flagged"]  # the rates it was chosen with
    assert run_eval(argparse.Namespace(bundle=str(bare_bundle), prompts=[str(prompts)])) == 2
    assert "has no vocabulary" in capsys.readouterr().err


def test_prompt_sets_count_the_prompts_of_lacking_actions_as_unknown(prompts):
    assert prompt_sets(prompts, ["walk", "wave-right-hand"]) == (
        [UNKNOWN, "cooking soup in a kitchen"],
        ["a person walks ahead", "someone walks forward", "a man waves the right hand"],
    )
    unknown, known = prompt_sets(prompts, ["walk"])
    assert unknown[-1] == "a man waves the right hand" and known == ["a person walks ahead", "someone walks forward"]


def test_the_development_prompts_are_not_the_held_out_ones():
    dev = yaml.safe_load(DEV_PROMPTS[0].read_text())
    ours = {*dev["unknown"], *(p for prompts in dev["known"].values() for p in prompts)}
    held_out = {p for prompts in yaml.safe_load(HELD_OUT_PROMPTS.read_text())["actions"].values() for p in prompts}
    assert len(dev["unknown"]) >= 40 and sum(map(len, dev["known"].values())) >= 40
    assert not {p.lower() for p in ours} & {p.lower() for p in held_out}


def _request(text: str, **kw) -> GenerationRequest:
    return GenerationRequest(text=text, skeleton=presets()["default"], duration_s=1.0, seed=1, **kw)


def test_every_result_says_how_well_its_prompt_is_known(vocab_bundle):
    pipeline = Pipeline.from_bundle(vocab_bundle, device="cpu")
    known, unknown = pipeline.generate([_request(KNOWN), _request(UNKNOWN)])
    assert known.text_match == pytest.approx(1.0, abs=1e-3) and known.out_of_vocabulary is False
    assert unknown.text_match < pipeline.vocabulary.threshold and unknown.out_of_vocabulary is True
    assert isinstance(unknown, GenerationResult)  # "generate" (the default) generates it all the same


def test_reject_refuses_an_unknown_prompt_before_decoding_and_names_the_nearest_actions(vocab_bundle):
    pipeline = Pipeline.from_bundle(vocab_bundle, device="cpu")
    stages: list[str] = []
    refused, kept = pipeline.generate([_request(UNKNOWN, unknown_text="reject"), _request(KNOWN, unknown_text="reject")],
                                      on_stage=stages.append)  # fmt: skip
    assert isinstance(refused, OutOfVocabularyError) and isinstance(kept, GenerationResult)
    assert refused.details[0]["loc"] == ["text"] and "below this model's threshold" in refused.details[0]["msg"]
    nearest = [d["msg"] for d in refused.details[1:]]
    assert len(nearest) == 2 and all(m.startswith("nearest known action: ") for m in nearest)  # both actions known
    assert {m.split(",")[0].removeprefix("nearest known action: ") for m in nearest} == {"walk", "wave-right-hand"}
    stages.clear()
    (alone,) = pipeline.generate([_request(UNKNOWN, unknown_text="reject")], on_stage=stages.append)
    assert isinstance(alone, OutOfVocabularyError) and stages == ["text"]  # no token stage ran for it


def test_a_bundle_without_vocabulary_generates_without_text_match_and_refuses_reject(bare_bundle):
    pipeline = Pipeline.from_bundle(bare_bundle, device="cpu")
    result, refused = pipeline.generate([_request(KNOWN), _request(KNOWN, unknown_text="reject")])
    assert result.text_match is None and result.out_of_vocabulary is None
    assert type(refused) is RequestError and refused.details[0]["loc"] == ["unknown_text"]
    assert "has no vocabulary" in refused.details[0]["msg"]


def test_the_json_file_and_the_cli_summary_carry_text_match(vocab_bundle, tmp_path):
    import jsonschema

    pipeline = Pipeline.from_bundle(vocab_bundle, device="cpu")
    (result,) = pipeline.generate([_request(UNKNOWN)])
    written = json.loads(motion_file(result, presets()["default"], "json").data)
    jsonschema.validate(written, json_schema())
    assert written["text_match"] == pytest.approx(result.text_match) and written["out_of_vocabulary"] is True
    plain = json.loads(motion_file(replace(result, text_match=None, out_of_vocabulary=None),
                                   presets()["default"], "json").data)  # fmt: skip
    assert "text_match" not in plain and "out_of_vocabulary" not in plain
    info = generate_to_file(UNKNOWN, tmp_path / "m.bvh", pipeline=pipeline, duration_s=1.0, seed=1)
    assert info["text_match"] == pytest.approx(result.text_match) and info["out_of_vocabulary"] is True
    assert _vocabulary_note(info).startswith(f" text_match {result.text_match:.3f} OUT OF VOCABULARY")
    assert _vocabulary_note({**info, "text_match": None, "out_of_vocabulary": None}) == ""


def test_a_timeline_is_as_known_as_its_least_known_segment_and_refused_by_its_place(vocab_bundle):
    pipeline = Pipeline.from_bundle(vocab_bundle, device="cpu")
    segments = (Segment(KNOWN, 1.0), Segment(UNKNOWN, 1.0))
    timeline = GenerationRequest(None, presets()["default"], seed=1, segments=segments)
    result, alone = pipeline.generate([timeline, _request(UNKNOWN)])
    assert result.text_match == pytest.approx(alone.text_match, abs=1e-6) and result.out_of_vocabulary is True
    refused, kept = pipeline.generate(
        [replace(timeline, unknown_text="reject"), _request(KNOWN, unknown_text="reject")]
    )
    assert isinstance(refused, OutOfVocabularyError) and isinstance(kept, GenerationResult)
    assert refused.details[0]["loc"] == ["segments", 1, "text"]
