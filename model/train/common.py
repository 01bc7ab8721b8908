"""Shared training harness: runtime (device, DDP), optimiser and schedule, logging, exact checkpoints.

Every trainer (SR-VAE, token transformers) runs unchanged on one CPU, one GPU or several processes under
`torchrun`: `init_runtime` reads torchrun's environment (RANK, WORLD_SIZE, LOCAL_RANK), picks gloo on CPU and
nccl on GPU, and only rank 0 writes files. The configured batch size is global and split over the ranks.

A checkpoint directory holds
    model.safetensors      weights and buffers (the model's own `from_pretrained` reads this directory)
    config.json            the model config
    normalizer.safetensors feature statistics
    train_config.json      the training config it was trained with
    trainer_state.pt       step, optimiser, schedule and every rank's RNG states, for an exact `--resume`

A resume on another number of ranks (or GPUs) is not exact but works: rank r continues the random streams that
rank r saved, and ranks the checkpoint did not have start theirs from the seed.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from safetensors.torch import load_file, save_file
from torch import nn
from tqdm import tqdm

from ..config import dataclass_from_dict, read_config
from ..features import Normalizer

CHECKPOINT = "checkpoint"


@dataclass
class TrainConfig:
    """The `train:` section of a config file."""

    batch_size: int = 512  # global, over all ranks
    window: int = 64  # frames per training window
    max_steps: int = 300_000
    lr: float = 2e-4
    warmup_steps: int = 2000
    betas: tuple[float, float] = (0.9, 0.99)
    weight_decay: float = 0.0
    lr_milestones: list[int] = field(default_factory=list)  # the LR is multiplied by lr_gamma at each
    lr_gamma: float = 0.1
    seed: int = 3407
    log_every: int = 50
    val_every: int = 2000
    val_batches: int = 4
    checkpoint_every: int = 1000
    normalizer_windows: int = 2048
    mixed_precision: bool = True  # bf16 (or fp16 with loss scaling) on GPUs; ignored on CPU
    # SR-VAE job only: submodules kept as initialised, e.g. [encoder, quantizer] retrains the decoder of an
    # --init-from SR-VAE without changing one token, so the transformers trained on its tokens stay valid
    frozen: list[str] = field(default_factory=list)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        if "betas" in data:
            data = {**data, "betas": tuple(data["betas"])}
        return dataclass_from_dict(cls, data, "train")

    @classmethod
    def from_yaml(cls, path: str | Path) -> TrainConfig:
        return cls.from_dict(read_config(path).get("train", {}))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ---- runtime ----


@dataclass
class TrainProcess:
    rank: int
    world_size: int
    local_rank: int
    device: torch.device

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1


def init_runtime() -> TrainProcess:
    """Device auto-detection and, under torchrun, the process group (nccl on GPU, gloo on CPU)."""
    world_size = int(os.environ.get("WORLD_SIZE", "1"))
    rank, local_rank = int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0"))
    if torch.cuda.is_available():
        device = torch.device("cuda", local_rank % torch.cuda.device_count())
        torch.cuda.set_device(device)
    else:
        device = torch.device("cpu")
    if world_size > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return TrainProcess(rank=rank, world_size=world_size, local_rank=local_rank, device=device)


def shutdown(rt: TrainProcess) -> None:
    if rt.distributed and dist.is_initialized():
        dist.destroy_process_group()


def barrier(rt: TrainProcess) -> None:
    """Wait for every rank (nothing when one process runs)."""
    if rt.distributed and dist.is_initialized():
        dist.barrier()


def leave_together(rt: TrainProcess) -> None:
    """Barrier at the end of a finished run. Without it, a rank tore down its process group while rank 0
    still ran the final validation, and under CPU load it aborted at exit (gloo: "terminate called
    without an active exception")."""
    barrier(rt)


def wrap_ddp(model: nn.Module, rt: TrainProcess) -> nn.Module:
    """DistributedDataParallel when several ranks run. Buffers are not broadcast: models whose buffers
    learn (EMA codebooks) keep them identical across ranks themselves."""
    if not rt.distributed:
        return model
    device_ids = [rt.device.index] if rt.device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(model, device_ids=device_ids, broadcast_buffers=False)


def autocast(rt: TrainProcess, cfg: TrainConfig) -> contextlib.AbstractContextManager:
    """Mixed precision on GPUs: bf16 where supported, else fp16 (with `grad_scaler`); nothing on CPU."""
    if rt.device.type != "cuda" or not cfg.mixed_precision:
        return contextlib.nullcontext()
    dtype = torch.bfloat16 if _native_bf16() else torch.float16
    return torch.autocast("cuda", dtype=dtype)


def _native_bf16() -> bool:
    """bf16 in hardware: the default of is_bf16_supported counts the emulated bf16 of T4 and older cards too."""
    return torch.cuda.is_bf16_supported(including_emulation=False)


def grad_scaler(rt: TrainProcess, cfg: TrainConfig) -> torch.amp.GradScaler:
    fp16 = rt.device.type == "cuda" and cfg.mixed_precision and not _native_bf16()
    return torch.amp.GradScaler("cuda", enabled=fp16)


# ---- optimisation ----


def make_optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.AdamW:
    return torch.optim.AdamW(model.parameters(), lr=cfg.lr, betas=cfg.betas, weight_decay=cfg.weight_decay)


def make_scheduler(optimizer: torch.optim.Optimizer, cfg: TrainConfig) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up lr·(step+1)/(warmup+1), then step decays by lr_gamma at each milestone."""

    def factor(step: int) -> float:
        warm = min(1.0, (step + 1) / (cfg.warmup_steps + 1))
        return warm * cfg.lr_gamma ** sum(step >= m for m in cfg.lr_milestones)

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


# ---- RNG ----


def seed_everything(seed: int, rank: int) -> np.random.Generator:
    """Torch seeded identically on all ranks (same init; DDP broadcasts it anyway); the data generator
    per rank, so ranks draw different batches."""
    torch.manual_seed(seed)
    return np.random.default_rng([seed, rank])


def rng_state(data_rng: np.random.Generator, device: torch.device) -> dict[str, Any]:
    """This rank's random streams: torch's CPU generator, the data generator and the generator of the rank's own
    GPU only, so that a rank resuming on another machine restores all it was given (every visible GPU's state
    did not fit a resume with fewer GPUs per process)."""
    state: dict[str, Any] = {"torch": torch.get_rng_state(), "numpy": data_rng.bit_generator.state}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def set_rng_state(state: dict[str, Any], data_rng: np.random.Generator, device: torch.device) -> None:
    """Restore `rng_state`; a GPU generator only where both the saved and this rank run on a GPU."""
    torch.set_rng_state(state["torch"])
    data_rng.bit_generator.state = state["numpy"]
    if "cuda" in state and device.type == "cuda":
        torch.cuda.set_rng_state(state["cuda"], device)


def gather_objects(rt: TrainProcess, obj: Any) -> list[Any]:
    """One object per rank, in rank order (on every rank)."""
    if not rt.distributed:
        return [obj]
    out: list[Any] = [None] * rt.world_size
    dist.all_gather_object(out, obj)
    return out


def state_digest(model: nn.Module) -> str:
    """SHA-256 of every parameter and buffer, to check that ranks hold identical weights."""
    h = hashlib.sha256()
    for name, tensor in sorted(model.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


# ---- checkpoints ----


def save_checkpoint(
    out_dir: Path,
    rt: TrainProcess,
    model: nn.Module,
    model_config: dict[str, Any],
    train_config: TrainConfig,
    normalizer: Normalizer,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    step: int,
    data_rng: np.random.Generator,
) -> Path:
    """Write out_dir/checkpoint atomically (rank 0). Collective: every rank must call it. Raises if the
    ranks' weights differ, which would mean the distributed run is broken."""
    rngs = gather_objects(rt, rng_state(data_rng, rt.device))
    digests = gather_objects(rt, state_digest(model))
    if len(set(digests)) != 1:
        raise RuntimeError(f"ranks hold different weights at step {step}: {digests}")
    final = out_dir / CHECKPOINT
    if rt.is_main:
        tmp = out_dir / f"{CHECKPOINT}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        save_file(
            {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, str(tmp / "model.safetensors")
        )
        save_file(normalizer.state_dict(), str(tmp / "normalizer.safetensors"))
        (tmp / "config.json").write_text(json.dumps(model_config, indent=2) + "\n")
        (tmp / "train_config.json").write_text(json.dumps(train_config.to_dict(), indent=2) + "\n")
        state = {"step": step, "optimizer": optimizer.state_dict(), "scheduler": scheduler.state_dict(), "rng": rngs}
        torch.save(state, tmp / "trainer_state.pt")
        (tmp / "digest.json").write_text(json.dumps({"step": step, "rank_digests": digests}, indent=2) + "\n")
        old = out_dir / f"{CHECKPOINT}.old"
        if final.exists():
            final.rename(old)
        tmp.rename(final)
        shutil.rmtree(old, ignore_errors=True)
    if rt.distributed:
        dist.barrier()
    return final


def recover_checkpoint(out_dir: Path) -> Path:
    """out_dir/checkpoint, put back if a save was killed between its two renames (`checkpoint` → `.old`,
    `.tmp` → `checkpoint`): the complete new one (`.tmp` holds digest.json, written last) or else the previous
    one. Only the global rank 0 renames; the trainers call this before deciding whether to resume."""
    final, tmp, old = (out_dir / f"{CHECKPOINT}{suffix}" for suffix in ("", ".tmp", ".old"))
    if not final.exists() and int(os.environ.get("RANK", "0")) == 0:
        if (tmp / "digest.json").is_file():
            tmp.rename(final)
        elif old.is_dir():
            old.rename(final)
    return final


def load_normalizer(directory: Path) -> Normalizer:
    stats = load_file(str(directory / "normalizer.safetensors"))
    return Normalizer(mean=stats["mean"], std=stats["std"])


def load_checkpoint(
    directory: Path,
    rt: TrainProcess,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    data_rng: np.random.Generator,
) -> int:
    """Restore weights, optimiser, schedule and this rank's RNG states (the ones rank `rt.rank` saved, if the
    checkpoint has that rank; see the module docstring); returns the step to continue from."""
    model.load_state_dict(load_file(str(directory / "model.safetensors"), device=str(rt.device)))
    state = torch.load(directory / "trainer_state.pt", map_location="cpu", weights_only=True)  # moved by the optimiser
    optimizer.load_state_dict(state["optimizer"])
    scheduler.load_state_dict(state["scheduler"])
    rngs = state["rng"]
    if rt.rank < len(rngs):
        set_rng_state(rngs[rt.rank], data_rng, rt.device)
    if len(rngs) != rt.world_size and rt.is_main:
        print(f"resume: checkpoint saved by {len(rngs)} rank(s), now {rt.world_size}: ranks below "
              f"{min(len(rngs), rt.world_size)} continue their random streams, the others start from the seed")  # fmt: skip
    return int(state["step"])


def run_checkpoint(out_dir: Path, resume: bool, init_from: str | Path | None) -> Path:
    """The run's checkpoint directory (recovered, see above), after checking the way the run starts:
    `--resume` needs a checkpoint there, and it cannot be combined with `--init-from` (a resumed run already
    holds its weights; to restart an interrupted --init-from run, pass --resume alone)."""
    if resume and init_from is not None:
        raise ValueError("--resume continues the run in --out, --init-from starts a new one: pass only one")
    checkpoint = recover_checkpoint(out_dir)
    if resume and not (checkpoint / "trainer_state.pt").is_file():
        raise FileNotFoundError(f"--resume: no checkpoint at {checkpoint}")
    return checkpoint


def warm_start(model: nn.Module, weights: str | Path, rt: TrainProcess) -> None:
    """Start a new run from trained weights (`--init-from`: a checkpoint directory, or a .safetensors file
    such as a bundle's): the optimiser and schedule start fresh, so this continues training with a new
    budget, unlike `--resume`, which continues one run exactly. The architecture must match, except for parts
    the new config adds (listed when the run starts)."""
    weights = Path(weights)
    if weights.is_dir():
        weights = weights / "model.safetensors"
    # Parts the config adds (e.g. SR-VAE `whole_skeleton`) keep their own initialisation; anything else that
    # does not match is an error.
    missing, unexpected = model.load_state_dict(load_file(str(weights), device=str(rt.device)), strict=False)
    if unexpected:
        raise ValueError(f"init-from {weights}: weights the model does not have: {', '.join(unexpected)}")
    if rt.is_main:
        added = f"; new in this config, as initialised: {', '.join(missing)}" if missing else ""
        print(f"init-from: weights of {weights}{added}")


# ---- logging ----


class RunLogger:
    """tqdm progress bar, TensorBoard scalars (when tensorboard is installed) and metrics.jsonl; rank 0 only."""

    def __init__(self, out_dir: Path, rt: TrainProcess, start_step: int, max_steps: int, samples_per_step: int):
        self.active = rt.is_main
        self.samples_per_step = samples_per_step
        self.bar = tqdm(total=max_steps, initial=start_step, disable=not self.active, dynamic_ncols=True)
        self.writer = None
        self.metrics = None
        self.t0, self.step0 = time.perf_counter(), start_step
        if self.active:
            out_dir.mkdir(parents=True, exist_ok=True)
            self.metrics = (out_dir / "metrics.jsonl").open("a")
            try:
                from torch.utils.tensorboard import SummaryWriter

                self.writer = SummaryWriter(str(out_dir / "tensorboard"), purge_step=start_step)
            except ImportError:
                self.bar.write("tensorboard is not installed (pip install '.[train]'): no TensorBoard logs")

    def throughput(self, step: int) -> float:
        """Samples per second (all ranks) since this run started."""
        elapsed = time.perf_counter() - self.t0
        return (step - self.step0) * self.samples_per_step / max(elapsed, 1e-9)

    def advance(self, step: int, postfix: dict[str, str]) -> None:
        if self.active:
            self.bar.update(1)
            self.bar.set_postfix(postfix, refresh=False)

    def log(self, step: int, scalars: dict[str, float], prefix: str) -> None:
        if not self.active:
            return
        for key, value in scalars.items():
            if self.writer is not None:
                self.writer.add_scalar(f"{prefix}/{key}", value, step)
        self.metrics.write(json.dumps({"step": step, "split": prefix, **scalars}) + "\n")
        self.metrics.flush()

    def write(self, message: str) -> None:
        if self.active:
            self.bar.write(message)

    def close(self) -> None:
        if self.active:
            self.bar.close()
            if self.writer is not None:
                self.writer.close()
            self.metrics.close()
