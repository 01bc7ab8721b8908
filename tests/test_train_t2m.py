"""Token jobs end to end on the tiny dataset: tokenise with a (random) tiny SR-VAE, train the three token
models a few steps, resume exactly, assemble a bundle and generate from it."""

import argparse
import json
import shutil

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from omniskel.model.bundle import CONFIG_DIR, BundleError, load_bundle
from omniskel.model.dataset.captions import vocabulary
from omniskel.model.features import Normalizer, skeleton_features
from omniskel.model.pipeline import GenerationRequest, GenerationResult, Pipeline, SamplingOptions
from omniskel.model.skeleton import presets
from omniskel.model.sr_vae import SRVAE, SRVAEConfig
from omniskel.model.train.common import TrainProcess
from omniskel.model.train.t2m import (
    TextAugmentation,
    TokenCrop,
    TokenData,
    _text_encoder,
    build_bundle,
    run_bundle,
    train_t2m,
)
from omniskel.model.train.tokens import tokenize_dataset

HASH = {"kind": "hash", "dim": 32}
TINY = CONFIG_DIR / "t2m" / "tiny.yaml"


@pytest.fixture(scope="module")
def tokens(tiny_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("t2m")
    torch.manual_seed(0)
    vae = SRVAE(SRVAEConfig.from_yaml(CONFIG_DIR / "vae" / "tiny.yaml"))
    for q in vae.quantizer.layers:  # an untrained codebook is all zeros: give it distinct codes
        q.codebook.normal_()
        q.initialised.fill_(True)
    vae.save_pretrained(root / "vae", Normalizer(torch.zeros(22, 21), torch.ones(22, 21)))
    return root, tokenize_dataset(root / "vae", tiny_dataset, root / "tokens")


def test_tokens_cover_every_sequence(tokens, tiny_dataset):
    _, tok = tokens
    card = json.loads((tok / "card.json").read_text())
    data = TokenData(tok, "train")
    seq = np.load(tiny_dataset / "train" / "sequences.npz")
    assert len(data.n_tokens) == len(seq["length"]) == card["splits"]["train"]["sequences"]
    np.testing.assert_array_equal(data.n_tokens, np.minimum((seq["length"] - 1) // 4, 49))
    for i, n in enumerate(data.n_tokens):
        assert (data.tokens[i, :n] >= 0).all() and (data.tokens[i, n:] == -1).all()
    assert data.tokens.max() < card["vae_config"]["num_codes"]
    ids, n, texts = data.sample(5, np.random.default_rng(0))
    assert ids.shape == (5, 49, 3) and len(texts) == 5 and all(isinstance(t, str) and t for t in texts)


def test_paraphrased_captions_name_the_motions_own_action(tokens):
    """text_augmentation: about `share` of the sampled captions are paraphrases, each from the motion's own
    label's pool (an action wording of its content in captions.yaml `paraphrases`), never a corpus caption."""
    _, tok = tokens
    data = TokenData(tok, "train")
    data.add_paraphrases(TextAugmentation(share=0.5, per_label=8, seed=1))
    labels = json.loads((tok / "train_labels.json").read_text())
    wordings = vocabulary("paraphrases")["contents"]
    for m, pool in enumerate(data.paraphrases):
        assert pool and not set(pool) & set(data.captions[m])
        assert all(any(w in c for w in wordings[labels[m][0]]) for c in pool)
    rng = np.random.default_rng(0)
    texts = [t for _ in range(40) for t in data.sample(16, rng)[2]]
    paraphrased = np.mean([t in set(c for pool in data.paraphrases for c in pool) for t in texts])
    assert 0.4 < paraphrased < 0.6


def test_sequences_are_drawn_in_proportion_to_their_source_weight(tokens, tmp_path):
    """A small corpus oversampled by its weight in the corpus config is seen that much more by the token models
    (they drew every sequence alike, so the mix's one-clip actions were hardly learnt)."""
    _, tok = tokens
    weighted = tmp_path / "weighted"
    shutil.copytree(tok, weighted)
    weights = json.loads((weighted / "train_weights.json").read_text())
    assert weights == [1.0] * len(weights)  # the fixture's one source
    weights[0] = 50.0
    (weighted / "train_weights.json").write_text(json.dumps(weights))
    plain, heavy = TokenData(tok, "train"), TokenData(weighted, "train")
    rng = np.random.default_rng(0)
    share = {name: np.mean([data.motion[s] == 0 for s in rng.choice(len(data.n_tokens), 4000, p=data.draw)])
             for name, data in (("plain", plain), ("heavy", heavy))}  # fmt: skip
    expected = 50 * np.sum(heavy.motion == 0) / (50 * np.sum(heavy.motion == 0) + np.sum(heavy.motion != 0))
    assert abs(share["heavy"] - expected) < 0.03 and share["plain"] < share["heavy"] / 5
    captions = [t for _ in range(50) for t in heavy.sample(16, rng)[2]]
    assert np.mean([t in heavy.captions[0] for t in captions]) > 0.5 * expected  # sample() draws by the weights
    (weighted / "train_weights.json").unlink()
    with pytest.raises(FileNotFoundError, match="re-run `omniskel train tokens`"):
        TokenData(weighted, "train")


def test_token_crops_are_windows_of_the_sequence_and_off_by_default(tokens):
    """token_crop: about `share` of the sampled sequences become a contiguous window of ≥ min_share of their
    tokens, padded with −1 after it; without it, sampling is what it was (the same draws, whole sequences)."""
    _, tok = tokens
    plain, cropped = TokenData(tok, "train"), TokenData(tok, "train")
    cropped.crop = TokenCrop(share=0.5, min_share=0.5)
    ids, n, _ = plain.sample(200, np.random.default_rng(0))
    again, n_again, _ = TokenData(tok, "train").sample(200, np.random.default_rng(0))
    assert torch.equal(ids, again) and torch.equal(n, n_again)
    rng = np.random.default_rng(0)
    seq = rng.choice(len(plain.n_tokens), size=200, p=plain.draw)  # the rows `sample` draws first with this seed
    ids, n, _ = cropped.sample(200, np.random.default_rng(0))
    whole = plain.n_tokens[seq]
    shorter = 0
    for row, s in enumerate(seq):
        k = int(n[row])
        assert np.ceil(0.5 * whole[row]) <= k <= whole[row] and (ids[row, k:] == -1).all()
        windows = [plain.tokens[s, start : start + k] for start in range(whole[row] - k + 1)]
        assert any(np.array_equal(ids[row, :k].numpy(), w) for w in windows)
        shorter += k < whole[row]
    assert 0.25 < shorter / 200 < 0.55  # half are cropped; a crop may keep every token


def test_paraphrase_config_trains(tokens, tmp_path):
    _, tok = tokens
    config = tmp_path / "paraphrases.yaml"
    config.write_text(f"base: {TINY}\ntext_augmentation: {{share: 0.5, per_label: 4, seed: 3}}\n")
    run = train_t2m("mask", config, tok, tmp_path / "run", HASH, max_steps=2)
    saved = json.loads((run / "config.json").read_text())
    assert saved["t2m"]["text_augmentation"] == {"share": 0.5, "per_label": 4, "seed": 3}


def test_word_attention_warm_starts_trains_and_generates(tokens, tmp_path):
    """A word_attention masked transformer starts from a pooled-only run (gates at 0), trains, is bundled, and
    its pipeline passes the words: generation follows the words once the gates are open."""
    root, tok = tokens
    config = tmp_path / "words.yaml"
    config.write_text(f"base: {TINY}\nmask: {{word_attention: true}}\n")
    plain = train_t2m("mask", TINY, tok, tmp_path / "plain", HASH, max_steps=2)
    words = train_t2m("mask", config, tok, tmp_path / "words", HASH, max_steps=3, init_from=plain)
    trained = load_file(str(words / "model.safetensors"))
    assert float(trained["backbone.word_gates"].abs().max()) > 0  # the gates moved off 0
    runs = {k: train_t2m(k, TINY, tok, tmp_path / k, HASH, max_steps=2) for k in ("res", "length")}
    build_bundle(root / "vae", words, runs["res"], runs["length"], tmp_path / "bundle", name="w")
    bundle = load_bundle(tmp_path / "bundle")
    assert bundle.mask.config.word_attention
    with torch.no_grad():
        bundle.mask.backbone.word_gates.fill_(1.0)
        bundle.mask.backbone.cond_proj.weight.zero_()  # only the words tell the captions apart now
    pipe = Pipeline(bundle)

    def tokens_of(text: str) -> np.ndarray:
        return pipe.generate([GenerationRequest(text, presets()["default"], 3.0, 5)])[0].tokens

    assert not np.array_equal(tokens_of("a person walks"), tokens_of("a person waves"))
    assert np.array_equal(tokens_of("a person walks"), tokens_of("A person walks."))  # same words, same tokens


@pytest.mark.parametrize("kind", ["mask", "res", "length"])
def test_training_resumes_exactly(tokens, tmp_path, kind):
    _, tok = tokens
    straight = train_t2m(kind, TINY, tok, tmp_path / "a", HASH, max_steps=6)
    train_t2m(kind, TINY, tok, tmp_path / "b", HASH, max_steps=3)
    resumed = train_t2m(kind, TINY, tok, tmp_path / "b", HASH, resume=True, max_steps=6)
    a, b = load_file(str(straight / "model.safetensors")), load_file(str(resumed / "model.safetensors"))
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    rows = [json.loads(line) for line in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    assert any(r["split"] == "val" and np.isfinite(r["loss"]) for r in rows)


def test_init_from_warm_starts_a_new_run(tokens, tmp_path):
    """--init-from: the new run starts at the given weights (a fresh optimiser, step 1 after one step)."""
    _, tok = tokens
    first = train_t2m("mask", TINY, tok, tmp_path / "first", HASH, max_steps=20)
    warm = train_t2m("mask", TINY, tok, tmp_path / "warm", HASH, max_steps=1, init_from=first)
    cold = train_t2m("mask", TINY, tok, tmp_path / "cold", HASH, max_steps=1)
    a, w, c = (load_file(str(d / "model.safetensors")) for d in (first, warm, cold))
    distance = lambda x: sum(float((x[k] - a[k]).abs().sum()) for k in a)  # noqa: E731
    assert 0 < distance(w) < 0.25 * distance(c)  # cold: the same seed, one step from the initial weights
    assert torch.load(warm / "trainer_state.pt", weights_only=True)["step"] == 1


def test_bundle_from_trained_parts_generates(tokens, tiny_dataset, tmp_path, capsys):
    root, tok = tokens
    runs = {k: train_t2m(k, TINY, tok, tmp_path / k, HASH, max_steps=2) for k in ("mask", "res", "length")}
    parts = (root / "vae", runs["mask"], runs["res"], runs["length"])
    model_id = build_bundle(*parts, tmp_path / "bundle", name="omniskel-test", sampling={"guidance_mask": 1.0})
    bundle = load_bundle(tmp_path / "bundle")
    assert bundle.model_id == model_id and bundle.manifest["trained"] is True
    assert model_id in bundle.card and '"steps": 2' in bundle.card
    pipe = Pipeline(bundle)
    assert pipe.sampling == SamplingOptions(guidance_mask=1.0)  # the rest stays at the paper's settings
    out = pipe.generate([GenerationRequest("a person walks", presets()["default"], None, 1)])
    assert isinstance(out[0], GenerationResult) and out[0].positions.shape[1:] == (22, 3)
    with pytest.raises(BundleError, match="holds a 'res' checkpoint"):
        build_bundle(root / "vae", runs["res"], runs["res"], runs["length"], tmp_path / "bad")
    plain = build_bundle(*parts, tmp_path / "plain", name="omniskel-test")
    assert plain != model_id  # same weights, other default sampling: another id
    with pytest.raises(BundleError, match="guidance_mask"):  # refused before anything is written
        build_bundle(*parts, tmp_path / "bad_sampling", sampling={"guidance_mask": -1.0})
    assert not (tmp_path / "bad_sampling").exists()
    no_section = tmp_path / "no_section.yaml"
    no_section.write_text("guidance_mask: 1.0\n")  # the fields without their `sampling:` section
    args = argparse.Namespace(vae=parts[0], mask=parts[1], res=parts[2], length=parts[3], out=tmp_path / "nosec",
                              name="x", notes="", dtype="float32", sampling=str(no_section), dataset=None,
                              splits=["train"])  # fmt: skip
    assert run_bundle(args) == 2  # one line on stderr, no traceback
    assert "no `sampling:` section" in capsys.readouterr().err
    assert not (tmp_path / "nosec").exists()
    args.sampling, args.res = None, parts[1]  # a masked-transformer checkpoint given as the residual one
    assert run_bundle(args) == 2 and "holds a 'mask' checkpoint" in capsys.readouterr().err
    args.res, args.vae = parts[2], parts[1]  # the masked transformer given as the SR-VAE
    assert run_bundle(args) == 2 and "is not a readable SR-VAE checkpoint" in capsys.readouterr().err
    args.vae, args.length = parts[0], tmp_path / "missing"
    assert run_bundle(args) == 2 and "is not a readable length checkpoint" in capsys.readouterr().err
    assert not (tmp_path / "nosec").exists()
    # --dataset: the bundle says what it was trained on (model/vocabulary.py); the model id stays the weights'
    assert build_bundle(*parts, tmp_path / "vocab", name="omniskel-test", dataset=tiny_dataset) == plain
    motions = json.loads((tiny_dataset / "train" / "motions.json").read_text())
    assert load_bundle(tmp_path / "vocab").vocabulary.actions == sorted({m["content"] for m in motions})
    sources = json.loads((tiny_dataset / "card.json").read_text())["sources"]
    card = (tmp_path / "vocab" / "MODEL_CARD.md").read_text()
    assert all(f"{name} ({s['licence']})" in card for name, s in sources.items())  # its data and their licences
    assert "not recorded" in (tmp_path / "plain" / "MODEL_CARD.md").read_text()  # built without --dataset
    with pytest.raises(BundleError, match="no vocabulary can be made"):
        build_bundle(*parts, tmp_path / "no_data", dataset=tmp_path / "missing")
    assert not (tmp_path / "no_data").exists()


def test_float16_bundle_is_half_the_size_and_generates_nearly_the_same_motion(tokens, tmp_path):
    root, tok = tokens
    runs = {k: train_t2m(k, TINY, tok, tmp_path / k, HASH, max_steps=2) for k in ("mask", "res", "length")}
    parts = (root / "vae", runs["mask"], runs["res"], runs["length"])
    build_bundle(*parts, tmp_path / "full", name="full")
    build_bundle(*parts, tmp_path / "half", name="half", weights_dtype=torch.float16)
    full, half = load_bundle(tmp_path / "full"), load_bundle(tmp_path / "half")
    assert half.manifest["weights_dtype"] == "float16" and full.manifest["weights_dtype"] == "float32"
    for f in full.manifest["files"]:
        if f.endswith("model.safetensors") or not f.startswith("vae/"):
            ratio = (tmp_path / "half" / f).stat().st_size / (tmp_path / "full" / f).stat().st_size
            assert 0.45 < ratio < 0.6, (f, ratio)
    for name in ("vae", "mask", "residual", "length"):  # stored half, run in float32: the rounded weights
        a, b = getattr(full, name).state_dict(), getattr(half, name).state_dict()
        for key, value in a.items():
            expected = value.half().float() if value.is_floating_point() else value
            assert b[key].dtype == value.dtype and torch.equal(b[key], expected), (name, key)
    tokens = Pipeline(full).generate([GenerationRequest("a person walks", presets()["default"], 3.0, 5)])[0].tokens
    ids, skeleton = (
        torch.from_numpy(tokens)[None],
        skeleton_features(torch.from_numpy(presets()["default"].bone_lengths)),
    )
    a, b = (bundle.vae.decode(ids, skeleton[None].float()) for bundle in (full, half))
    assert (a - b).abs().max() < 0.01 * a.abs().max()  # the same tokens decode to nearly the same motion


def test_only_rank_0_writes_the_text_feature_cache(tmp_path):
    """Under torchrun the other ranks wait at a barrier for rank 0's cache file and read it; none of them writes
    it (here one process plays each rank: without a process group the barrier is a no-op)."""
    ranks = [TrainProcess(rank=r, world_size=2, local_rank=r, device=torch.device("cpu")) for r in (1, 0, 1)]
    other = _text_encoder(HASH, tmp_path, ["a person walks"], ranks[0])
    assert not list(tmp_path.glob("text_cache_*.pt")) and "a person walks" in other.cache
    _text_encoder(HASH, tmp_path, ["a person walks"], ranks[1])
    (cache,) = tmp_path.glob("text_cache_*.pt")
    written = cache.stat().st_mtime_ns
    reader = _text_encoder(HASH, tmp_path, ["a person walks", "a person runs"], ranks[2])  # reads, never writes
    assert cache.stat().st_mtime_ns == written and {"a person walks", "a person runs"} <= set(reader.cache)
