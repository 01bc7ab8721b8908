"""SR-VAE training job (`omniskel train vae`) and its validation metrics (also used by `omniskel eval vae`).

Asymmetric training (paper §3.2, Table 1): every sample is one motion window on two different skeletons of
the dataset; the encoder reads (motion, S_in), the decoder must produce the motion of S_tgt. The
`symmetric` ablation decodes to S_in instead. Features are computed per batch from positions, on the training
device.

Validation on the `val` split (held out of `train`, so `test` stays unseen until evaluation), with a fixed
sample so numbers are comparable across steps: feature L1, cross-skeleton MPJPE before and after MRO (global
and root-aligned, mm), bone-length error before and after MRO (mm), codebook usage per RVQ layer, and
base-layer token agreement between the two skeletons of the same motion against the agreement between
different motions (the skeleton-invariance check of paper §4.1).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..dataset.loader import SkeleMotion
from ..dataset.pairs import pair_tensors
from ..eval.vae_validation import vae_validation
from ..features import Normalizer, motion_features
from ..skeleton import presets
from ..sr_vae import SRVAE, SRVAEConfig, sr_vae_loss
from .common import (
    RunLogger,
    TrainConfig,
    autocast,
    grad_scaler,
    init_runtime,
    leave_together,
    load_checkpoint,
    load_normalizer,
    make_optimizer,
    make_scheduler,
    run_checkpoint,
    save_checkpoint,
    seed_everything,
    shutdown,
    warm_start,
    wrap_ddp,
)

FEATURE_CHUNK = 256  # windows per motion_features call when fitting the normaliser (bounds memory)


def fit_normalizer(ds: SkeleMotion, n_windows: int, window: int, seed: int) -> Normalizer:
    """Feature statistics over random training windows (deterministic in `seed`, so equal on all ranks)."""
    positions, lengths = ds.normalizer_sample(n_windows, window, np.random.default_rng(seed))
    feats = [
        motion_features(torch.from_numpy(positions[i : i + FEATURE_CHUNK]).float(),
                        torch.from_numpy(lengths[i : i + FEATURE_CHUNK]).float())
        for i in range(0, len(positions), FEATURE_CHUNK)
    ]  # fmt: skip
    return Normalizer.fit(torch.cat(feats).flatten(0, 1))


def freeze(model: SRVAE, names: list[str]) -> list[nn.Module]:
    """The submodules named in `names` (attributes of SRVAE), with gradients switched off."""
    modules = []
    for name in names:
        module = getattr(model, name, None)
        if not isinstance(module, nn.Module):
            raise ValueError(f"train.frozen: SRVAE has no submodule {name!r} (encoder, quantizer, decoder)")
        module.requires_grad_(False)
        modules.append(module)
    return modules


def train_mode(model: SRVAE, frozen: list[nn.Module]) -> None:
    """Training mode except for frozen parts, which stay in eval mode: a frozen quantizer neither moves its EMA
    codebooks nor drops layers, and a frozen encoder keeps its dropout off."""
    model.train()
    for module in frozen:
        module.eval()


def train_vae(config_path: str | Path, data_dir: str | Path, out_dir: str | Path, resume: bool = False,
              max_steps: int | None = None, init_from: str | Path | None = None) -> Path:  # fmt: skip
    """Train an SR-VAE; returns the checkpoint directory (loadable with `SRVAE.from_pretrained`).

    `init_from`: an SR-VAE directory (checkpoint/ or a bundle's vae/) whose weights and normaliser a new
    run starts from. Under torchrun every rank calls this; the batch size of the config is split over the ranks."""
    model_cfg, cfg = SRVAEConfig.from_yaml(config_path), TrainConfig.from_yaml(config_path)
    if max_steps is not None:
        cfg.max_steps = max_steps
    out_dir = Path(out_dir)
    checkpoint = run_checkpoint(out_dir, resume, init_from)
    rt = init_runtime()
    try:
        if cfg.batch_size % rt.world_size:
            raise ValueError(f"batch_size {cfg.batch_size} is not divisible by the {rt.world_size} ranks")
        local_batch = cfg.batch_size // rt.world_size
        data_rng = seed_everything(cfg.seed, rt.rank)
        train_ds = SkeleMotion(data_dir, "train")
        val_ds = SkeleMotion(data_dir, "val") if rt.is_main else None
        if resume or init_from is not None:
            normalizer = load_normalizer(checkpoint if resume else Path(init_from))
        else:
            normalizer = fit_normalizer(train_ds, cfg.normalizer_windows, cfg.window, cfg.seed)
        model = SRVAE(model_cfg).to(rt.device)
        if init_from is not None:
            warm_start(model, init_from, rt)
        frozen = freeze(model, cfg.frozen)
        optimizer = make_optimizer(model, cfg)
        scheduler = make_scheduler(optimizer, cfg)
        step = load_checkpoint(checkpoint, rt, model, optimizer, scheduler, data_rng) if resume else 0
        ddp = wrap_ddp(model, rt)
        scaler = grad_scaler(rt, cfg)
        log = RunLogger(out_dir, rt, step, cfg.max_steps, cfg.batch_size)
        log.write(f"SR-VAE parameters: {model.num_parameters()}; device {rt.device}, {rt.world_size} rank(s)")

        def checkpoint_now() -> Path:
            return save_checkpoint(out_dir, rt, model, model_cfg.to_dict(), cfg, normalizer, optimizer, scheduler,
                                   step, data_rng)  # fmt: skip

        def validate() -> None:
            if rt.is_main:
                with torch.random.fork_rng(devices=[rt.device] if rt.device.type == "cuda" else []):
                    scores = vae_validation(
                        model, normalizer, val_ds, cfg.val_batches, local_batch, cfg.window, rt.device
                    )
                log.log(step, scores, "val")
                log.write(f"step {step} val: " + ", ".join(f"{k} {v:.4g}" for k, v in scores.items()))
            train_mode(model, frozen)

        train_mode(model, frozen)
        t_start = time.perf_counter()
        while step < cfg.max_steps:
            batch = train_ds.sample_pairs(local_batch, cfg.window, data_rng, symmetric=model_cfg.symmetric)
            x = pair_tensors(batch, normalizer, rt.device)
            with autocast(rt, cfg):
                out = ddp(x.motion_in, x.skel_in, x.skel_tgt)
                losses = sr_vae_loss(out, x.target, normalizer, model_cfg)
            optimizer.zero_grad(set_to_none=True)
            scaler.scale(losses["loss"]).backward()
            scaler.step(optimizer)
            scaler.update()
            scheduler.step()
            step += 1
            ppl = out.perplexity.detach().cpu().tolist()
            log.advance(step, {"loss": f"{float(losses['loss'].detach()):.4f}", "ppl": "/".join(f"{p:.0f}" for p in ppl),
                               "samples/s": f"{log.throughput(step):.1f}"})  # fmt: skip
            if step % cfg.log_every == 0 or step == cfg.max_steps:
                scalars = {k: float(v.detach()) for k, v in losses.items()}
                scalars |= {f"perplexity_{v}": p for v, p in enumerate(ppl)}
                scalars |= {"lr": scheduler.get_last_lr()[0], "samples_per_s": log.throughput(step)}
                log.log(step, scalars, "train")
            if step % cfg.val_every == 0:
                validate()
            if step % cfg.checkpoint_every == 0 or step == cfg.max_steps:
                checkpoint_now()
        if step % cfg.val_every:
            validate()
        if rt.is_main:
            summary = {"step": step, "wall_s": time.perf_counter() - t_start, "parameters": model.num_parameters()}
            (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        log.close()
        leave_together(rt)
        return checkpoint
    finally:
        shutdown(rt)


def evaluate_checkpoint(checkpoint: str | Path, data_dir: str | Path, split: str = "test", batches: int = 8,
                        batch_size: int = 32, window: int = 64, target_preset: str | None = None) -> dict[str, float]:  # fmt: skip
    """The validation metrics of a trained SR-VAE on a split; with `target_preset` (e.g. "humanml3d") every
    motion is decoded to that preset skeleton, as in the paper's Table 1. (`omniskel eval vae` reports these
    metrics among others.)"""
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    model, normalizer = SRVAE.from_pretrained(checkpoint, device=device)
    target = None
    if target_preset is not None:
        known = presets()
        if target_preset not in known:
            raise ValueError(f"target_preset: unknown preset {target_preset!r}; presets: {', '.join(known)}")
        target = known[target_preset].bone_lengths
    return vae_validation(model, normalizer, SkeleMotion(data_dir, split), batches, batch_size, window, device,
                    target_lengths=target)  # fmt: skip


# ---- command line (omniskel/cli.py wires `train vae` to these) ----


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="configs/vae/{tiny,small,paper}.yaml or another file")
    parser.add_argument("--data", required=True, help="built dataset directory (omniskel data build)")
    parser.add_argument("--out", required=True, help="run directory: checkpoint/, tensorboard/, metrics.jsonl")
    parser.add_argument("--resume", action="store_true", help="continue exactly from <out>/checkpoint")
    parser.add_argument("--max-steps", type=int, default=None, help="override the config's train.max_steps")
    parser.add_argument("--init-from", default=None,
                        help="start a new run from a trained SR-VAE directory (checkpoint/ or <bundle>/vae)")  # fmt: skip
    parser.add_argument("--threads", type=int, default=None, help="CPU threads per process (default: torch's)")


def run_train(args: argparse.Namespace) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    path = train_vae(args.config, args.data, args.out, resume=args.resume, max_steps=args.max_steps,
                     init_from=args.init_from)  # fmt: skip
    print(f"checkpoint: {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m omniskel.model.train.vae` (what torchrun launches): the training job."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_train_arguments(parser)
    return run_train(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
