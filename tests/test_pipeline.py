"""The batched generation pipeline on an untrained tiny bundle: shapes, exact durations and bone lengths,
seeds that survive batching, per-request errors and cancellation, the decoding schedule."""

import dataclasses
import itertools
import json
import math

import numpy as np
import pytest
import torch

from omniskel.model.bundle import BundleError, make_random_bundle
from omniskel.model.features import positions_from_features
from omniskel.model.mask_transformer import cosine_schedule
from omniskel.model.pipeline import GenerationResult, Pipeline, RequestCancelledError, sample_tokens
from omniskel.model.request import PIPELINE_STAGES, GenerationRequest, RequestError, SamplingOptions, Segment
from omniskel.model.skeleton import FOOT_JOINTS, PARENTS, Skeleton, presets, resolve_skeleton
from omniskel.model.token_transformer import classifier_free_guidance

TEXTS = ["a person waves the right hand", "walk forward", "jump", "a man runs in a circle", "dance"]


@pytest.fixture(scope="module")
def pipe(tmp_path_factory) -> Pipeline:
    path = tmp_path_factory.mktemp("bundle")
    make_random_bundle(path, "tiny")
    return Pipeline.from_bundle(path, device="cpu")


def skeletons() -> list[Skeleton]:
    return [*presets().values(), resolve_skeleton({"preset": "default", "scale": 1.3})]


def mixed_requests(n: int) -> list[GenerationRequest]:
    skels = skeletons()
    durations = [1.0, 2.35, None, 9.8, 0.5, 4.05]
    return [
        GenerationRequest(
            TEXTS[i % 5],
            skels[i % len(skels)],
            durations[i % 6],
            100 + i,
            SamplingOptions(
                steps=[10, 5, 18][i % 3], guidance_mask=[4.0, 1.0][i % 2], filtered_out_fraction=[0.9, 0.5][i % 2]
            ),
        )
        for i in range(n)
    ]


def test_result_shapes_exact_frames_and_bone_lengths(pipe):
    skels = skeletons()
    durations = [0.5, 0.55, 1.23, 4.0, 9.8]
    reqs = [GenerationRequest("a person waves", skels[i % len(skels)], d, i) for i, d in enumerate(durations)]
    for req, res in zip(reqs, pipe.generate(reqs)):
        assert isinstance(res, GenerationResult), res
        frames = round(req.duration_s * 20)
        assert res.frames == frames and res.duration_s == frames / 20
        assert res.positions.shape == (frames, 22, 3) and res.positions.dtype == np.float32
        assert res.features.shape == (frames, 22, 21)
        assert res.tokens.shape == (math.ceil(frames / 4), 3)
        assert res.model_id == pipe.model_id and res.seed == req.seed
        assert set(PIPELINE_STAGES) | {"total"} == set(res.timings)
        bones = np.linalg.norm(res.positions[:, 1:] - res.positions[:, list(PARENTS[1:])], axis=-1)
        # float32 positions: the error bound scales with how far from the origin the (untrained) motion goes
        atol = 4e-7 * max(1.0, float(np.abs(res.positions).max()))
        np.testing.assert_allclose(
            bones, np.broadcast_to(req.skeleton.bone_lengths[1:], bones.shape), atol=atol, rtol=0
        )


def test_feet_meet_the_floor_where_the_decoder_had_them(pipe):
    """After MRO each clip is shifted so that its lowest foot joint is, in the median frame, as high as in the
    decoder's own positions, recovered from the features it returns, on every skeleton of a batch. Without foot
    pinning: its steps (restoration steps 3–5) then move the feet and the body on purpose."""
    from omniskel.model.restoration import RestorationOptions

    unpinned = Pipeline(pipe.bundle, device="cpu", restoration=RestorationOptions(foot_pinning=False))
    reqs = [GenerationRequest("walk forward", s, 2.0, i) for i, s in enumerate(skeletons())]
    for res in unpinned.generate(reqs):
        predicted = positions_from_features(torch.from_numpy(res.features))
        feet = list(FOOT_JOINTS)
        gap = predicted[:, feet, 1].amin(-1) - torch.from_numpy(res.positions)[:, feet, 1].amin(-1)
        assert abs(float(gap.median())) < 1e-5, float(gap.median())


@pytest.mark.parametrize("weight", [0.0, 0.5, 1.0, "served"])
def test_restoration_with_rotation_based_directions_is_exact_and_batch_safe(pipe, weight):
    """Any share of rotation-based bone directions keeps the bone lengths exact, and a clip padded in a batch
    of longer ones restores as it does alone."""
    from omniskel.model.restoration import RestorationOptions

    options = RestorationOptions() if weight == "served" else RestorationOptions(rotation_weight=weight)
    blended = Pipeline(pipe.bundle, device="cpu", restoration=options)
    reqs = [
        GenerationRequest("walk forward", s, d, 7 + i) for i, (s, d) in enumerate(zip(skeletons(), [0.5, 3.0, 9.8]))
    ]
    for req, together in zip(reqs, blended.generate(reqs)):
        bones = np.linalg.norm(together.positions[:, 1:] - together.positions[:, list(PARENTS[1:])], axis=-1)
        atol = 4e-7 * max(1.0, float(np.abs(together.positions).max()))
        np.testing.assert_allclose(
            bones, np.broadcast_to(req.skeleton.bone_lengths[1:], bones.shape), atol=atol, rtol=0
        )
        np.testing.assert_allclose(blended.generate([req])[0].positions, together.positions, atol=1e-3, rtol=1e-4)


def test_seeds_survive_batching(pipe):
    """Each request alone vs. in a batch of 16 mixed ones (lengths, steps, guidance, top-k, skeletons).

    Tokens must be identical: all random draws come from the request's own generator. Positions agree to
    float rounding only: batched matmuls/convs use other kernel blockings than batch 1, and the root
    trajectory is a cumulative sum over up to 196 frames, so bit-equality cannot be promised."""
    reqs = mixed_requests(16)
    batch = pipe.generate(reqs)
    for req, together in zip(reqs, batch):
        alone = pipe.generate([req])[0]
        assert alone.frames == together.frames
        np.testing.assert_array_equal(alone.tokens, together.tokens)
        np.testing.assert_allclose(alone.positions, together.positions, atol=1e-3, rtol=1e-4)


def test_same_seed_same_motion_other_seed_other_motion(pipe):
    skel = presets()["default"]
    a, b, c = pipe.generate([GenerationRequest("jump", skel, 2.0, s) for s in (5, 5, 6)])
    np.testing.assert_array_equal(a.positions, b.positions)
    assert not np.array_equal(a.tokens, c.tokens)


def test_no_seed_reports_the_seed_it_drew(pipe):
    skel = presets()["default"]
    first = pipe.generate([GenerationRequest("jump", skel, 2.0)])[0]
    replay = pipe.generate([GenerationRequest("jump", skel, 2.0, first.seed)])[0]
    np.testing.assert_array_equal(first.tokens, replay.tokens)


def test_length_estimator_picks_a_duration_when_none_is_given(pipe):
    skel = presets()["default"]
    results = pipe.generate([GenerationRequest("walk forward", skel, None, s) for s in range(8)])
    for r in results:
        assert r.frames % 4 == 0 and 12 <= r.frames <= 196 and r.positions.shape[0] == r.frames
    assert len({r.frames for r in results}) > 1  # sampled, not the argmax


@pytest.mark.parametrize(
    ("change", "loc"),
    [
        ({"text": ""}, ["text"]),
        ({"text": "x" * 1001}, ["text"]),
        ({"skeleton": {"preset": "default"}}, ["skeleton"]),
        ({"duration_s": 0.4}, ["duration_s"]),
        ({"duration_s": 60.05}, ["duration_s"]),
        ({"text": None}, ["text"]),
        ({"duration_s": None, "segments": (Segment("walk", 2.0),)}, ["text"]),  # text and segments together
        ({"text": None, "duration_s": None, "segments": (Segment("walk", 9.85),)}, ["segments", 0, "duration_s"]),
        ({"text": None, "duration_s": None, "segments": (Segment(" ", 2.0),)}, ["segments", 0, "text"]),
        ({"text": None, "duration_s": None, "segments": (Segment("walk", 2.0, 4.5),)}, ["segments", 0, "transition_s"]),
        ({"text": None, "duration_s": None, "segments": (Segment("walk", 9.0),) * 7}, ["segments"]),  # 63 s
        ({"text": None, "duration_s": None, "segments": ()}, ["segments"]),
        ({"root_motion": "inplace"}, ["root_motion"]),
        ({"loop": 1}, ["loop"]),
        ({"duration_s": float("nan")}, ["duration_s"]),
        ({"seed": -1}, ["seed"]),
        ({"seed": True}, ["seed"]),
        ({"sampling": SamplingOptions(steps=0)}, ["sampling", "steps"]),
        ({"sampling": SamplingOptions(filtered_out_fraction=1.0)}, ["sampling", "filtered_out_fraction"]),
        ({"sampling": SamplingOptions(temperature=0.0)}, ["sampling", "temperature"]),
        ({"sampling": SamplingOptions(guidance_res=float("inf"))}, ["sampling", "guidance_res"]),
    ],
)
def test_bad_request_is_an_error_in_its_slot_only(pipe, change, loc):
    good = GenerationRequest("walk", presets()["default"], 1.0, 1)
    bad = GenerationRequest(**{**vars(good), **change})
    out = pipe.generate([good, bad, good])
    assert isinstance(out[0], GenerationResult) and isinstance(out[2], GenerationResult)
    assert isinstance(out[1], RequestError)
    assert [d["loc"] for d in out[1].details] == [loc]


def test_not_a_request_and_empty_batch(pipe):
    out = pipe.generate([{"text": "walk"}])
    assert isinstance(out[0], RequestError) and out[0].details[0]["loc"] == ["request"]
    assert pipe.generate([]) == []


def test_cancel_between_stages_drops_only_that_request(pipe):
    reqs = mixed_requests(4)
    stages: list[str] = []
    cancel = {"flag": False}

    def on_stage(name: str) -> None:
        stages.append(name)
        cancel["flag"] = name == "residual"

    out = pipe.generate(reqs, on_stage=on_stage, should_cancel=lambda i: i == 2 and cancel["flag"])
    assert stages == list(PIPELINE_STAGES)
    assert isinstance(out[2], RequestCancelledError)
    for i in (0, 1, 3):
        np.testing.assert_array_equal(out[i].tokens, pipe.generate([reqs[i]])[0].tokens)
    everything = pipe.generate(reqs, should_cancel=lambda i: True)
    assert all(isinstance(r, RequestCancelledError) for r in everything)


def test_batch_failure_comes_back_as_exceptions(pipe, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("decoder exploded")

    monkeypatch.setattr(pipe.bundle.vae, "decode", boom)
    out = pipe.generate(
        [GenerationRequest("walk", presets()["default"], 1.0, 1), GenerationRequest("", presets()["default"])]
    )
    assert isinstance(out[0], RuntimeError) and isinstance(out[1], RequestError)


def test_masked_decoding_follows_the_cosine_schedule(pipe, monkeypatch):
    """Count the [MASK] tokens the masked transformer sees at each step: round(cos(πt/2)·n), at least 1,
    for t = 0, 1/(S−1), ..., 1; and each step's masked set lies inside the previous one (kept tokens stay)."""
    model = pipe.bundle.mask
    seen: list[torch.Tensor] = []
    original = model.guided_logits

    def spy(ids, *conditions):
        seen.append(ids == model.mask_id)
        return original(ids, *conditions)

    monkeypatch.setattr(model, "guided_logits", spy)
    steps, frames = 7, 80
    pipe.generate([GenerationRequest("walk", presets()["default"], frames / 20, 3, SamplingOptions(steps=steps))])
    n = frames // 4
    expect = [max(1, round(float(cosine_schedule(torch.tensor(t / (steps - 1)))) * n)) for t in range(steps)]
    assert [int(s.sum()) for s in seen] == expect
    for before, after in itertools.pairwise(seen):
        assert not (after & ~before).any()


def test_sample_tokens_top_k_and_temperature():
    g = torch.Generator().manual_seed(0)
    logits = torch.randn(100, 16, generator=g)
    uniform = torch.rand(100, 16, generator=g)
    ones = torch.ones(100)
    greedy = sample_tokens(logits, ones, torch.ones(100, dtype=torch.long), uniform)
    torch.testing.assert_close(greedy, logits.argmax(-1))
    top3 = logits.topk(3, dim=-1).indices
    picked = sample_tokens(logits, ones * 5, torch.full((100,), 3), uniform)
    assert bool((picked[:, None] == top3).any(-1).all())
    assert (picked != logits.argmax(-1)).any()  # hot: not always the best
    cold = sample_tokens(logits, ones * 1e-4, torch.full((100,), 16), uniform)
    torch.testing.assert_close(cold, logits.argmax(-1))
    # Gumbel-max draws follow softmax(logits): compare frequencies over many draws of one row
    row = torch.tensor([[2.0, 1.0, 0.0, -1.0]]).expand(20000, 4)
    draws = sample_tokens(row, torch.ones(20000), torch.full((20000,), 4), torch.rand(20000, 4, generator=g))
    freq = torch.bincount(draws, minlength=4).float() / 20000
    torch.testing.assert_close(freq, row[0].softmax(-1), atol=0.015, rtol=0)


@pytest.mark.parametrize("ext", [".bvh", ".json", ".npy"])
def test_generate_to_file_writes_the_format_of_the_extension(pipe, tmp_path, ext):
    from omniskel.model.generate_command import generate_to_file

    skel_file = tmp_path / "skel.json"
    skel_file.write_text('{"preset": "default", "scale": 1.1}')
    info = generate_to_file(
        "a person waves", tmp_path / f"wave{ext}", skeleton=skel_file, duration_s=1.5, seed=7, pipeline=pipe
    )
    assert info["seed"] == 7 and info["frames"] == 30 and (tmp_path / f"wave{ext}").stat().st_size > 0
    if ext == ".npy":
        assert np.load(tmp_path / "wave.npy").shape == (30, 22, 3)


def test_generate_to_file_names_bad_arguments(pipe, tmp_path):
    from omniskel.model.generate_command import generate_to_file
    from omniskel.model.skeleton import SkeletonError

    with pytest.raises(ValueError, match="unknown extension"):
        generate_to_file("walk", tmp_path / "a.mp4", pipeline=pipe)
    with pytest.raises(SkeletonError, match="preset"):
        generate_to_file("walk", tmp_path / "a.json", preset="hobbit", pipeline=pipe)
    with pytest.raises(RequestError, match="duration_s"):
        generate_to_file("walk", tmp_path / "a.json", duration_s=60.5, pipeline=pipe)


def test_generate_command_prints_file_seed_and_time(tmp_path, capsys):
    import argparse

    from omniskel.model import generate_command

    make_random_bundle(tmp_path / "b", "tiny")
    parser = argparse.ArgumentParser()
    generate_command.add_arguments(parser)
    out = tmp_path / "wave.json"
    args = parser.parse_args(
        ["--text", "wave", "--out", str(out), "--duration", "2", "--seed", "7", "--bundle", str(tmp_path / "b")]
    )
    assert generate_command.run(args) == 0
    printed = capsys.readouterr().out
    assert str(out) in printed and "seed 7" in printed and "40 frames" in printed and out.is_file()
    bad = parser.parse_args(
        ["--text", "wave", "--out", str(out), "--preset", "hobbit", "--bundle", str(tmp_path / "b")]
    )
    assert generate_command.run(bad) == 2
    assert "skeleton.preset" in capsys.readouterr().err
    missing = parser.parse_args(["--text", "wave", "--out", str(out), "--bundle", str(tmp_path / "nope")])
    assert generate_command.run(missing) == 2


def test_classifier_free_guidance_skips_the_unconditional_pass_only_when_every_scale_is_one():
    """u + s·(c − u) per row; a row at s = 1 gets c itself; one forward of B rows when every s is 1, else one of
    2B rows (conditional, then unconditional)."""
    rows_seen: list[int] = []

    def forward(conditions: torch.Tensor) -> torch.Tensor:  # c = 1 + Σ text, u = 1 (the text is zeroed)
        rows_seen.append(conditions.shape[0])
        return (1.0 + conditions.sum(-1))[:, None, None].expand(-1, 2, 3)

    text = torch.tensor([[0.5, 0.5], [1.0, 2.0], [0.25, 0.0]])
    guided = classifier_free_guidance(forward, text, torch.tensor([1.0, 4.0, 0.0]))
    assert rows_seen == [6]
    np.testing.assert_allclose(guided[:, 0, 0], [2.0, 1.0 + 4.0 * 3.0, 1.0])
    plain = classifier_free_guidance(forward, text, torch.ones(3))
    assert rows_seen == [6, 3]
    np.testing.assert_array_equal(plain[:, 0, 0], [2.0, 4.0, 1.25])


def _bundle_with_sampling(path, sampling) -> Pipeline:
    make_random_bundle(path, "tiny")
    manifest = json.loads((path / "bundle.json").read_text())
    (path / "bundle.json").write_text(json.dumps({**manifest, "sampling": sampling}))
    return Pipeline.from_bundle(path, device="cpu")


def test_a_request_without_options_gets_the_bundles_sampling_defaults(tmp_path):
    pipe = _bundle_with_sampling(tmp_path, {"guidance_mask": 1.0, "steps": 4})
    assert pipe.sampling == SamplingOptions(guidance_mask=1.0, steps=4)
    request = GenerationRequest("walk forward", presets()["default"], 3.0, 11)
    implicit, explicit, paper = pipe.generate([
        request,
        dataclasses.replace(request, sampling=SamplingOptions(guidance_mask=1.0, steps=4)),
        dataclasses.replace(request, sampling=SamplingOptions()),
    ])  # fmt: skip
    np.testing.assert_array_equal(implicit.tokens, explicit.tokens)
    assert not np.array_equal(implicit.tokens, paper.tokens)


@pytest.mark.parametrize(("sampling", "match"), [({"guidanc_mask": 1.0}, "guidanc_mask"), ({"steps": 0}, "steps")])
def test_a_bundle_with_bad_sampling_defaults_is_refused_at_load(tmp_path, sampling, match):
    with pytest.raises(BundleError, match=match):
        _bundle_with_sampling(tmp_path, sampling)
