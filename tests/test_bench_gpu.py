"""`omniskel bench gpu --quick --device cpu`: the GPU benchmark's command runs on this CPU machine and writes the
JSON shape a GPU run writes (the figures themselves are for a GPU)."""

import json

import pytest

from omniskel.bench.gpu import PRECISIONS, QUICK
from omniskel.cli import main
from omniskel.model.request import PIPELINE_STAGES

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_quick_cpu_run_writes_every_section(tiny_dataset, tmp_path):
    out = tmp_path / "bench" / "gpu.json"
    assert main(["bench", "gpu", "--quick", "--device", "cpu", "--data", str(tiny_dataset), "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["device"] == "cpu" and report["gpu"] is None and report["plan"]["quick"]
    assert set(report["pipeline"]) == set(QUICK.models)
    for model in report["pipeline"].values():
        assert model["parameters"]["total"] > 0 and set(model["precisions"]) == set(PRECISIONS)
        for rows in model["precisions"].values():
            assert list(rows) == [str(b) for b in QUICK.batch_sizes]
            for row in rows.values():
                assert all(row[stage] >= 0 for stage in PIPELINE_STAGES) and row["total"] > 0 and row["throughput"] > 0
                assert row["token_agreement_alone_vs_batched"] == 1.0  # on the CPU, alone == batched
                assert "peak_memory_mb" in row and "profile" in row
    serve = report["serve"]
    assert [level["clients"] for level in serve["levels"]] == list(QUICK.serve_levels)
    assert all(level["ok"] > 0 for level in serve["levels"]) and serve["server_env"]["OMNISKEL_DEVICE"] == "cpu"
    assert report["train_vae"]["steps"] == QUICK.vae_steps and report["train_vae"]["samples_per_s"] > 0


def test_a_missing_dataset_is_named(tmp_path):
    with pytest.raises(SystemExit, match="no built dataset"):
        main(["bench", "gpu", "--quick", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "gpu.json")])
