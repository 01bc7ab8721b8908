"""Model bundle: random bundle round trip, model ids, honest card, clear errors on broken bundles."""

import json
import shutil

import pytest
import torch

from omniskel.model.bundle import BundleError, load_bundle, make_random_bundle
from omniskel.model.pipeline import GenerationRequest, GenerationResult, Pipeline
from omniskel.model.skeleton import presets


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("bundle")
    make_random_bundle(path, "tiny", seed=3)
    return path


def test_round_trip_restores_every_weight(bundle_dir, tmp_path):
    b = load_bundle(bundle_dir)
    assert b.model_id.startswith("omniskel-tiny-untrained-")
    assert b.text_encoder.reference == {"kind": "hash", "dim": 32}
    assert "UNTRAINED" in b.card and b.manifest["trained"] is False
    assert b.max_frames == 196
    again = load_bundle(bundle_dir)
    for name in ("vae", "mask", "residual", "length"):
        sa, sb = getattr(b, name).state_dict(), getattr(again, name).state_dict()
        assert sa.keys() == sb.keys()
        for key in sa:
            torch.testing.assert_close(sa[key], sb[key])
    counts = b.num_parameters()
    assert counts["total"] == sum(counts[k] for k in ("vae", "mask", "residual", "length")) > 0


def test_model_id_is_a_digest_of_the_weights(bundle_dir, tmp_path):
    assert make_random_bundle(tmp_path / "same", "tiny", seed=3) == load_bundle(bundle_dir).model_id
    assert make_random_bundle(tmp_path / "other", "tiny", seed=4) != load_bundle(bundle_dir).model_id


def test_pipeline_from_bundle_generates(bundle_dir):
    out = Pipeline.from_bundle(bundle_dir).generate([GenerationRequest("walk", presets()["default"], 1.0, 0)])
    assert isinstance(out[0], GenerationResult) and out[0].positions.shape == (20, 22, 3)


def test_broken_bundles_fail_clearly(bundle_dir, tmp_path):
    with pytest.raises(BundleError, match="not a model bundle"):
        load_bundle(tmp_path)
    broken = tmp_path / "broken"
    shutil.copytree(bundle_dir, broken)
    (broken / "mask_transformer.safetensors").unlink()
    with pytest.raises(BundleError, match=r"missing bundle files: mask_transformer\.safetensors"):
        load_bundle(broken)
    shutil.copy(bundle_dir / "mask_transformer.safetensors", broken)
    manifest = json.loads((broken / "bundle.json").read_text())
    (broken / "bundle.json").write_text(json.dumps({**manifest, "format": "other/9"}))
    with pytest.raises(BundleError, match="unsupported bundle format"):
        load_bundle(broken)
    (broken / "bundle.json").write_text(json.dumps({**manifest, "text_encoder": {"kind": "hash", "dim": 8}}))
    with pytest.raises(BundleError, match="weights do not fit"):
        load_bundle(broken)


def test_the_shipped_model_id_survives_the_filtered_out_fraction_rename(bundle_dir, tmp_path):
    """The id counts the sampling options as bundle.json states them, so renaming SamplingOptions.top_k changes
    no id: the shipped one is the digest of its files and options (omniskel-small-bandai-db95e0064562, built
    before the rename, was too), and a bundle that still says "top_k" loads with that value as
    filtered_out_fraction."""
    from omniskel.model.bundle import DEFAULT_BUNDLE, _digest
    from omniskel.model.pipeline import bundle_sampling

    manifest = json.loads((DEFAULT_BUNDLE / "bundle.json").read_text())
    digest = _digest(DEFAULT_BUNDLE, manifest["files"], manifest.get("sampling"))
    name = manifest["model_id"].rsplit("-", 1)[0]
    assert manifest["model_id"] == f"{name}-{digest}"
    old = tmp_path / "old"
    shutil.copytree(bundle_dir, old)
    old_manifest = json.loads((old / "bundle.json").read_text())
    (old / "bundle.json").write_text(json.dumps({**old_manifest, "sampling": {"top_k": 0.5}}))
    loaded = load_bundle(old)
    assert loaded.model_id == old_manifest["model_id"] and bundle_sampling(loaded).filtered_out_fraction == 0.5
