"""`omniskel train all` (model/train/chain.py): the plan, what a rerun skips and resumes, the one-process steps on
several nodes, and (slow) the whole chain on a tiny BVH corpus, killed after its first step and run again."""

import json
import os
import signal
import subprocess
import sys
import tarfile
import threading
import time
from pathlib import Path

import pytest

from omniskel import cli
from omniskel.model.dataset.build import split_by_clip
from omniskel.model.train.chain import (
    FINISHED,
    TrainingPlan,
    command,
    plan_steps,
    run_chain,
    runs_one_process_steps,
    status,
)

from .conftest import CORPUS, ROOT

TINY = ROOT / "configs" / "train" / "tiny.yaml"
BVH_CORPUS = ROOT / "configs" / "data" / "bvh_folder.yaml"
ENTRYPOINT = ROOT / "deploy" / "training" / "entrypoint.sh"
OMNISKEL = ["omniskel"]
LAUNCHER = ["omniskel-train"]


def steps_for(out: Path, data: Path | None = None):
    return plan_steps(TrainingPlan.from_yaml(TINY), BVH_CORPUS, [], data or out, out, out / "bundle")


def finish(step) -> None:
    step.out.mkdir(parents=True, exist_ok=True)
    (step.out / FINISHED[step.name]).write_text("{}")


def test_every_training_config_names_existing_stage_configs():
    for path in sorted((ROOT / "configs" / "train").glob("*.yaml")):
        plan = TrainingPlan.from_yaml(path)
        for stage in (plan.vae, plan.t2m, plan.evaluator, *([plan.sampling] if plan.sampling else [])):
            assert Path(stage).is_file(), f"{path.name}: {stage}"


def test_a_training_config_refuses_unknown_keys_and_stages(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("vae: a.yaml\nt2m: b.yaml\nevaluator: c.yaml\nepochs: 3\n")
    with pytest.raises(ValueError, match=r"unknown training config field.*epochs"):
        TrainingPlan.from_yaml(bad)
    bad.write_text("vae: a.yaml\nt2m: b.yaml\nevaluator: c.yaml\nmax_steps: {tokens: 3}\n")
    with pytest.raises(ValueError, match=r"max_steps for unknown stage.*tokens"):
        TrainingPlan.from_yaml(bad)


def test_the_plan_runs_the_cli_commands_in_order(tmp_path):
    out, data = tmp_path / "run", tmp_path / "corpus"
    steps = steps_for(out, data)
    assert [s.name for s in steps] == ["data", "vae", "tokens", "mask", "res", "length", "evaluator", "bundle"]
    by_name = {s.name: s for s in steps}
    assert by_name["data"].cwd == data and by_name["data"].out == out / "dataset"
    assert command(by_name["data"], OMNISKEL, LAUNCHER)[:4] == ["omniskel", "data", "build", "--config"]
    vae = command(by_name["vae"], OMNISKEL, LAUNCHER)
    assert vae[:2] == ["omniskel-train", "vae"] and vae[vae.index("--max-steps") + 1] == "20"  # tiny.yaml's budget
    assert vae[vae.index("--data") + 1] == str(out / "dataset")
    assert command(by_name["tokens"], OMNISKEL, LAUNCHER)[:3] == ["omniskel", "train", "tokens"]
    mask = command(by_name["mask"], OMNISKEL, LAUNCHER)
    assert json.loads(mask[mask.index("--text-encoder") + 1]) == {"kind": "hash", "dim": 32}
    bundle = command(by_name["bundle"], OMNISKEL, LAUNCHER)
    assert bundle[bundle.index("--mask") + 1] == str(out / "mask" / "checkpoint")
    assert bundle[bundle.index("--out") + 1] == str(out / "bundle")
    # every command parses with the CLI (a training stage as `omniskel train STAGE`)
    for step in steps:
        argv = command(step, [], ["train"])
        path = next(p for p, *_ in cli.COMMANDS if tuple(argv[: len(p)]) == p)
        assert cli.build_parser(path).parse_args(argv).run


def test_a_rerun_skips_finished_steps_and_resumes_the_interrupted_one(tmp_path):
    steps = steps_for(tmp_path)
    assert {status(s, first_node=True) for s in steps} == {"run"}
    data, vae, tokens = steps[:3]
    finish(data)
    (vae.out / "checkpoint").mkdir(parents=True)
    (vae.out / "checkpoint" / "trainer_state.pt").write_bytes(b"")
    assert [status(s, first_node=True) for s in steps[:3]] == ["finished", "resume", "run"]
    assert command(vae, OMNISKEL, LAUNCHER)[-1] == "--resume"
    assert "--resume" not in command(tokens, OMNISKEL, LAUNCHER)
    # a save killed between its two renames left only checkpoint.old: still a checkpoint to resume from
    (vae.out / "checkpoint").rename(vae.out / "checkpoint.old")
    assert status(vae, first_node=True) == "resume"
    ran: list[str] = []

    def execute(fail: str | None):
        """A stand-in for running a step's command: it writes the step's last file, or fails in step `fail`."""

        def run(argv, cwd):
            step = next(s for s in steps if command(s, OMNISKEL, LAUNCHER) == argv)
            ran.append(step.name)
            if step.name == fail:
                return 1
            finish(step)
            return 0

        return run

    assert run_chain(steps, OMNISKEL, LAUNCHER, first_node=True, execute=execute(fail="tokens")) == 1
    assert ran == ["vae", "tokens"]
    ran.clear()
    assert run_chain(steps, OMNISKEL, LAUNCHER, first_node=True, execute=execute(fail=None)) == 0
    assert ran == ["tokens", "mask", "res", "length", "evaluator", "bundle"]


def test_a_plan_with_init_from_starts_each_training_stage_from_the_bundle_and_resumes_over_it(tmp_path):
    config = tmp_path / "continue.yaml"
    config.write_text(TINY.read_text().replace("../", str(TINY.parent.parent) + "/") + "init_from: bundle\n")
    plan = TrainingPlan.from_yaml(config)
    assert plan.init_from == str(tmp_path / "bundle")  # relative to the training config, as its stage configs
    steps = {s.name: s for s in plan_steps(plan, BVH_CORPUS, [], tmp_path, tmp_path / "run", tmp_path / "out")}
    starts = {}
    for name, step in steps.items():
        argv = command(step, OMNISKEL, LAUNCHER)
        starts[name] = argv[argv.index("--init-from") + 1] if "--init-from" in argv else None
    bundle = tmp_path / "bundle"
    assert starts == {"data": None, "vae": str(bundle / "vae"), "tokens": None,
                      "mask": str(bundle / "mask_transformer.safetensors"),
                      "res": str(bundle / "residual_transformer.safetensors"),
                      "length": str(bundle / "length_estimator.safetensors"), "evaluator": None, "bundle": None}  # fmt: skip
    # an interrupted stage continues its own checkpoint: --resume instead of --init-from (the two exclude each other)
    (steps["mask"].out / "checkpoint").mkdir(parents=True)
    (steps["mask"].out / "checkpoint" / "trainer_state.pt").write_bytes(b"")
    argv = command(steps["mask"], OMNISKEL, LAUNCHER)
    assert argv[-1] == "--resume" and "--init-from" not in argv


def test_a_step_that_exits_0_without_its_last_file_stops_the_chain(tmp_path):
    steps = steps_for(tmp_path)
    assert run_chain(steps, OMNISKEL, LAUNCHER, first_node=True, execute=lambda argv, cwd: 0) == 1


def test_one_node_runs_the_one_process_steps():
    assert runs_one_process_steps({}, "laptop")
    assert runs_one_process_steps({"PET_NPROC_PER_NODE": "2"}, "laptop")  # one node, several GPUs
    pytorchjob = {"PET_NNODES": "2:4", "PET_RDZV_BACKEND": "c10d", "PET_RDZV_ENDPOINT": "omniskel-train-worker-0:23456"}
    assert runs_one_process_steps(pytorchjob, "omniskel-train-worker-0")
    assert not runs_one_process_steps(pytorchjob, "omniskel-train-worker-1")
    trainjob = {"PET_NNODES": "2", "PET_MASTER_ADDR": "node-0", "PET_MASTER_PORT": "29500"}
    assert runs_one_process_steps({**trainjob, "PET_NODE_RANK": "0"}, "any")
    assert not runs_one_process_steps({**trainjob, "PET_NODE_RANK": "1"}, "any")


def test_the_other_nodes_wait_for_the_one_process_steps(tmp_path):
    """A node that does not run the data build waits for the dataset, then runs the training stage itself."""
    steps = steps_for(tmp_path)[:2]
    assert [status(s, first_node=False) for s in steps] == ["wait", "run"]
    ran: list[list[str]] = []

    def execute(argv, cwd):
        ran.append(argv)
        finish(steps[1])
        return 0

    timer = threading.Timer(0.3, finish, [steps[0]])
    timer.start()
    started = time.perf_counter()
    code = run_chain(steps, OMNISKEL, LAUNCHER, first_node=False, execute=execute, poll_s=0.05)
    timer.join()
    assert code == 0 and time.perf_counter() - started >= 0.3
    assert [argv[1] for argv in ran] == ["vae"]


def test_dry_run_prints_each_step_and_runs_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", "all", "--config", str(TINY), "--corpus", str(BVH_CORPUS), "--data", str(tmp_path), "--out",
            str(out), "--launcher", "omniskel-train", "--dry-run"]  # fmt: skip
    assert cli.main(argv) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(r["step"], r["state"]) for r in rows][:2] == [("data", "run"), ("vae", "run")]
    assert rows[1]["command"][0] == "omniskel-train" and rows[0]["cwd"] == str(tmp_path)
    assert not out.exists()


def test_a_missing_corpus_config_is_one_line(tmp_path):
    with pytest.raises(SystemExit, match=r"--corpus .*nope\.yaml: no such file"):
        cli.main(["train", "all", "--corpus", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "run")])


# ---- the whole chain, for real (slow: a few minutes on the shared CPU) ----


def bvh_corpus(root: Path) -> Path:
    """A corpus folder as a user mounts it: mocap/ with six real Bandai BVH files (four train, one val, one test
    by the build's split of clips) and a captions.jsonl for three of them."""
    mocap = root / "mocap"
    mocap.mkdir(parents=True)
    wanted = {"train": 4, "val": 1, "test": 1}
    with tarfile.open(CORPUS, "r:xz") as tar:
        for member in tar:
            name = Path(member.name).name
            if name.endswith(".bvh") and wanted.get(split_by_clip(name), 0) > 0:
                wanted[split_by_clip(name)] -= 1
                (mocap / name).write_bytes(tar.extractfile(member).read())
            if not any(wanted.values()):
                break
    files = sorted(p.name for p in mocap.glob("*.bvh"))
    captions = [{"file": files[0], "captions": ["a person waves goodbye", "someone says bye with a hand"]},
                {"file": files[1], "captions": ["a person walks"], "start_s": 0.0, "end_s": 2.0},
                {"file": files[2], "captions": ["a person runs forward"]}]  # fmt: skip
    (mocap / "captions.jsonl").write_text("".join(json.dumps(c) + "\n" for c in captions))
    return root


def train_steps(run: Path) -> list[int]:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return [r["step"] for r in rows if r["split"] == "train"]


@pytest.mark.slow
def test_the_chain_killed_after_its_first_step_continues(tmp_path):
    """`omniskel-train all` (the image's entrypoint: every stage under torchrun) on a tiny BVH corpus: killed while
    the SR-VAE trains, the second run keeps the dataset, resumes the SR-VAE from its checkpoint, and ends with a
    bundle that generates."""
    data = bvh_corpus(tmp_path / "corpus")
    plan = TrainingPlan.from_yaml(TINY)
    training = tmp_path / "train.yaml"  # tiny.yaml with a longer SR-VAE, so that the kill lands inside it
    training.write_text(f"vae: {plan.vae}\nt2m: {plan.t2m}\nevaluator: {plan.evaluator}\n"
                        "text_encoder: {kind: hash, dim: 32}\n"
                        "max_steps: {vae: 200, mask: 10, res: 10, length: 10, evaluator: 10}\n")  # fmt: skip
    out = tmp_path / "run"
    argv = [str(ENTRYPOINT), "all", "--config", str(training), "--corpus", str(BVH_CORPUS), "--data", str(data),
            "--out", str(out)]  # fmt: skip
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "PET_NPROC_PER_NODE": "1", "OMP_NUM_THREADS": "1"}  # fmt: skip
    checkpoint = out / "vae" / "checkpoint" / "trainer_state.pt"
    log = tmp_path / "first.log"
    with log.open("w") as sink:
        first = subprocess.Popen(argv, env=env, stdout=sink, stderr=sink, start_new_session=True)
        deadline = time.monotonic() + 300
        while not checkpoint.is_file() and first.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        os.killpg(first.pid, signal.SIGKILL)  # the chain, torchrun and its worker
        first.wait()
    assert checkpoint.is_file() and not (out / "vae" / "summary.json").is_file(), log.read_text()[-3000:]
    dataset_card = (out / "dataset" / "card.json").stat().st_mtime_ns
    before = train_steps(out / "vae")
    saved_at = json.loads((checkpoint.parent / "digest.json").read_text())["step"]

    second = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900)
    assert second.returncode == 0, second.stderr[-3000:]
    assert "data: finished" in second.stderr and "vae: resume" in second.stderr
    assert (out / "dataset" / "card.json").stat().st_mtime_ns == dataset_card
    steps = train_steps(out / "vae")
    assert steps[: len(before)] == before and min(steps[len(before) :]) > saved_at, steps  # continued, not restarted
    assert json.loads((out / "vae" / "summary.json").read_text())["step"] == 200
    generated = tmp_path / "wave.bvh"
    gen = subprocess.run([sys.executable, "-m", "omniskel.cli", "generate", "--bundle", str(out / "bundle"),
                          "--text", "a person waves goodbye", "--duration", "2", "--seed", "1", "--out", str(generated)],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    assert gen.returncode == 0, gen.stderr
    assert generated.read_text().startswith("HIERARCHY")
