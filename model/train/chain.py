"""`omniskel train all`: a whole training run on a corpus in one resumable command.

    omniskel data build      → OUT/dataset      (the corpus config's sources, read from --data)
    omniskel train vae       → OUT/vae          (torchrun through --launcher)
    omniskel train tokens    → OUT/tokens
    omniskel train mask      → OUT/mask         (torchrun)
    omniskel train res       → OUT/res          (torchrun)
    omniskel train length    → OUT/length       (torchrun)
    omniskel train evaluator → OUT/evaluator
    omniskel bundle build    → BUNDLE           (default OUT/bundle)

Every step is the same command a user would type, run as a subprocess, so compose, Kubernetes and a shell run
one chain. A step is finished when the file it writes last is there (FINISHED below): a finished step is
skipped, a training step that left a checkpoint continues with --resume, and any other step starts again. A
finished step never runs again, so a changed corpus or config needs a fresh OUT.

The stage configs and step budgets come from one training config (configs/train/*.yaml, `TrainingPlan`).
On several nodes (a PyTorchJob) every pod runs the chain: the training stages rendezvous through torchrun, and
the one-process steps run on the first node only while the others wait for the file that finishes them.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..bundle import WEIGHT_FILES
from ..config import dataclass_from_dict, read_config
from ..paths import CONFIG_DIR

# The file each step writes last, under its output folder: the step is finished when it exists.
FINISHED = {
    "data": "card.json",
    "vae": "summary.json",
    "tokens": "card.json",
    "mask": "summary.json",
    "res": "summary.json",
    "length": "summary.json",
    "evaluator": "report.json",
    "bundle": "bundle.json",
}
TRAINING_STAGES = ("vae", "mask", "res", "length")  # DDP jobs with --resume, started through the launcher
# Where a training stage's weights are in a bundle (TrainingPlan.init_from): its vae/ folder and the files of
# model/bundle.py's WEIGHT_FILES, in the order of the mask, res and length stages
BUNDLE_WEIGHTS = {
    "vae": "vae",
    **{stage: f"{name}.safetensors" for stage, name in zip(TRAINING_STAGES[1:], WEIGHT_FILES)},
}
# What a checkpoint left by an interrupted stage looks like (model/train/common.py: a save killed between its two
# renames leaves checkpoint.old or a complete checkpoint.tmp, which the trainer puts back)
CHECKPOINT_FILES = ("checkpoint/trainer_state.pt", "checkpoint.old/trainer_state.pt", "checkpoint.tmp/digest.json")
POLL_S = 10.0  # how often a node that does not run a one-process step looks for the file that finishes it


@dataclass
class TrainingPlan:
    """A training config (configs/train/*.yaml): the stage configs (paths relative to this file) and budgets."""

    vae: str
    t2m: str  # masked transformer, residual transformer and length estimator
    evaluator: str
    text_encoder: dict[str, Any] | None = None  # the token models' (null: MiniLM, the transformers' default)
    sampling: str | None = None  # a YAML file with the bundle's default sampling options (null: the paper's)
    max_steps: dict[str, int] = field(default_factory=dict)  # per stage (vae, mask, res, length, evaluator)
    bundle_name: str = "omniskel"  # model id prefix
    init_from: str | None = None  # a bundle whose weights start vae, mask, res and length (null: from scratch)

    @classmethod
    def from_yaml(cls, path: str | Path) -> TrainingPlan:
        path = Path(path).resolve()
        plan = dataclass_from_dict(cls, read_config(path), "training")
        unknown = sorted(set(plan.max_steps) - {*TRAINING_STAGES, "evaluator"})
        if unknown:
            raise ValueError(f"{path}: max_steps for unknown stage(s): {', '.join(unknown)}")
        for name in ("vae", "t2m", "evaluator", "sampling", "init_from"):
            value = getattr(plan, name)
            if value is not None:
                setattr(plan, name, str((path.parent / value).resolve()))
        return plan


@dataclass(frozen=True)
class Step:
    name: str  # a key of FINISHED
    args: tuple[str, ...]  # after the program: `data build ...`, `vae ...` for a training stage
    out: Path  # the step's output folder
    cwd: Path | None = None  # data build runs in --data, so relative source paths are read from there
    init_from: Path | None = None  # a training stage's starting weights (--init-from) when it starts afresh

    @property
    def finished(self) -> bool:
        return (self.out / FINISHED[self.name]).is_file()

    @property
    def interrupted(self) -> bool:
        """A training stage that left a checkpoint: it continues from it."""
        return self.name in TRAINING_STAGES and any((self.out / f).is_file() for f in CHECKPOINT_FILES)


def plan_steps(plan: TrainingPlan, corpus: Path, sources: list[str], data: Path, out: Path, bundle: Path) -> list[Step]:
    """The chain's steps, in order, with absolute paths (the data build runs in another folder)."""
    data, out, bundle = data.resolve(), out.resolve(), bundle.resolve()
    dataset, tokens = out / "dataset", out / "tokens"

    def budget(stage: str) -> tuple[str, ...]:
        return ("--max-steps", str(plan.max_steps[stage])) if stage in plan.max_steps else ()

    def start(stage: str) -> Path | None:
        return Path(plan.init_from) / BUNDLE_WEIGHTS[stage] if plan.init_from else None

    source_flags = [a for s in sources for a in ("--source", s)]
    steps = [Step("data", ("data", "build", "--config", str(corpus.resolve()), *source_flags, "--out", str(dataset)),
                  dataset, cwd=data)]  # fmt: skip
    steps.append(Step("vae", ("vae", "--config", plan.vae, "--data", str(dataset), "--out", str(out / "vae"),
                              *budget("vae")), out / "vae", init_from=start("vae")))  # fmt: skip
    steps.append(Step("tokens", ("train", "tokens", "--vae", str(out / "vae" / "checkpoint"), "--data", str(dataset),
                                 "--out", str(tokens)), tokens))  # fmt: skip
    encoder = ("--text-encoder", json.dumps(plan.text_encoder)) if plan.text_encoder else ()
    for kind in ("mask", "res", "length"):
        args = (kind, "--config", plan.t2m, "--tokens", str(tokens), "--out", str(out / kind), *encoder, *budget(kind))
        steps.append(Step(kind, args, out / kind, init_from=start(kind)))
    steps.append(Step("evaluator", ("train", "evaluator", "--config", plan.evaluator, "--data", str(dataset),
                                    "--out", str(out), *budget("evaluator")), out / "evaluator"))  # fmt: skip
    parts = [a for kind in ("vae", "mask", "res", "length") for a in (f"--{kind}", str(out / kind / "checkpoint"))]
    sampling = ("--sampling", plan.sampling) if plan.sampling else ()
    notes = f"trained by `omniskel train all` on {dataset} (its DATASET_CARD.md lists the sources and licences)"
    steps.append(Step("bundle", ("bundle", "build", *parts, "--out", str(bundle), "--name", plan.bundle_name,
                                 "--notes", notes, "--dataset", str(dataset), *sampling), bundle))  # fmt: skip
    return steps


def runs_one_process_steps(env: Mapping[str, str], hostname: str) -> bool:
    """Whether this node runs the one-process steps (data, tokens, evaluator, bundle): the node of rank 0 under a
    static rendezvous (PET_NODE_RANK), the rendezvous host under c10d (a PyTorchJob's endpoint is
    `<job>-worker-0:<port>`, worker 0's own host name), and a single node always."""
    if env.get("PET_NODE_RANK"):
        return env["PET_NODE_RANK"] == "0"
    endpoint = env.get("PET_RDZV_ENDPOINT", "")
    if endpoint and int(env.get("PET_NNODES", "1").split(":")[-1]) > 1:
        return endpoint.rsplit(":", 1)[0] == hostname
    return True


def command(step: Step, omniskel: list[str], launcher: list[str]) -> list[str]:
    """The step's command line: training stages through the launcher, with --resume where a checkpoint waits,
    else with --init-from where the plan starts from a bundle."""
    if step.name in TRAINING_STAGES:
        if step.interrupted:
            return [*launcher, *step.args, "--resume"]
        return [*launcher, *step.args, *(["--init-from", str(step.init_from)] if step.init_from else [])]
    return [*omniskel, *step.args]


def status(step: Step, first_node: bool) -> str:
    """finished (skipped), resume, run, or wait (a one-process step that the first node runs)."""
    if step.finished:
        return "finished"
    if step.name in TRAINING_STAGES:
        return "resume" if step.interrupted else "run"
    return "run" if first_node else "wait"


def run_chain(steps: list[Step], omniskel: list[str], launcher: list[str], first_node: bool,
              execute: Callable[[list[str], Path | None], int] | None = None, poll_s: float = POLL_S) -> int:  # fmt: skip
    """Run the unfinished steps in order; returns the exit status of the first that failed, else 0."""
    execute = execute or (lambda argv, cwd: subprocess.run(argv, cwd=cwd).returncode)
    for step in steps:
        state = status(step, first_node)
        say(f"{step.name}: {state}")
        if state == "finished":
            continue
        if state == "wait":
            while not step.finished:
                time.sleep(poll_s)
            continue
        code = execute(command(step, omniskel, launcher), step.cwd)
        if code != 0:
            say(f"{step.name}: exit status {code}; run the same command again to continue")
            return code
        if not step.finished:
            say(f"{step.name}: ended without writing {step.out / FINISHED[step.name]}")
            return 1
    return 0


def say(message: str) -> None:
    print(f"omniskel train all: {message}", file=sys.stderr, flush=True)


# ---- command line (omniskel/cli.py wires `train all` to these) ----

OMNISKEL = [sys.executable, "-m", "omniskel.cli"]  # this installation's `omniskel`


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=str(CONFIG_DIR / "train" / "small.yaml"),
                        help="training config: the stage configs and step budgets (configs/train/*.yaml)")  # fmt: skip
    parser.add_argument("--corpus", default=str(CONFIG_DIR / "data" / "bandai.yaml"),
                        help="corpus config: its sources and build settings (see `omniskel data build`)")  # fmt: skip
    parser.add_argument("--source", action="append", metavar="KIND=DIR",
                        help="a source instead of the corpus config's, repeatable, as in `omniskel data build`")  # fmt: skip
    parser.add_argument("--data", default=".",
                        help="folder the corpus's relative source paths are read from (a mounted data volume)")  # fmt: skip
    parser.add_argument("--out", required=True,
                        help="run folder: dataset/, vae/, tokens/, mask/, res/, length/, evaluator/ (resumable)")  # fmt: skip
    parser.add_argument("--bundle-out", default=None, help="bundle folder to write (default: OUT/bundle)")
    parser.add_argument("--launcher", default=None,
                        help="command that runs `STAGE ARGS` of a training stage, e.g. 'torchrun --standalone "
                             "--nproc-per-node 2 --no-python omniskel train' (default: `omniskel train`, one "
                             "process; the training image passes its torchrun entrypoint)")  # fmt: skip
    parser.add_argument("--dry-run", action="store_true", help="print each step's state and command, run nothing")


def run(args: argparse.Namespace) -> int:
    try:
        plan = TrainingPlan.from_yaml(args.config)
    except (OSError, ValueError) as exc:
        raise SystemExit(f"train all: --config {args.config}: {exc}") from None
    if not Path(args.corpus).is_file():
        raise SystemExit(f"train all: --corpus {args.corpus}: no such file (the corpus config, see configs/data/)")
    out = Path(args.out)
    bundle = Path(args.bundle_out) if args.bundle_out else out / "bundle"
    steps = plan_steps(plan, Path(args.corpus), args.source or [], Path(args.data), out, bundle)
    launcher = shlex.split(args.launcher) if args.launcher else [*OMNISKEL, "train"]
    first_node = runs_one_process_steps(os.environ, socket.gethostname())
    if args.dry_run:
        for step in steps:
            print(json.dumps({"step": step.name, "state": status(step, first_node),
                              "command": command(step, OMNISKEL, launcher), "cwd": str(step.cwd or "")}))  # fmt: skip
        return 0
    code = run_chain(steps, OMNISKEL, launcher, first_node)
    if code == 0:
        say(f"bundle: {bundle} (serve it: omniskel serve --bundle {bundle})")
    return code
