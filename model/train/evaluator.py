"""`omniskel train evaluator`: the project's text-motion evaluator, trained contrastively on the `train`
split's canonical-rig motions and their captions (see model/evaluator.py). Single process; it trains in
minutes on a CPU. Writes out_dir/evaluator/{model.safetensors, config.json, vocab.json, report.json}."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file

from ..config import read_config
from ..evaluator import NO_STYLE, Evaluator, EvaluatorConfig, MotionSet, embed_motions, pad_batch
from ..metrics import r_precision
from ..text_encoder import CachedTextEncoder, TextEncoder, build_text_encoder
from .common import RunLogger, TrainConfig, init_runtime, make_optimizer, make_scheduler, seed_everything

EVALUATOR_DIR = "evaluator"


@torch.no_grad()
def retrieval_report(model: Evaluator, encoder: TextEncoder, motions: MotionSet, seed: int = 0) -> dict[str, float]:
    """R-precision top-1/2/3 of the split's motions against one random caption each (batches of 32, or the
    whole split when it is smaller, as in the test fixture)."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(motions.features))
    texts = [motions.captions[i][rng.integers(len(motions.captions[i]))] for i in order]
    motion_emb = embed_motions(model, [motions.features[i] for i in order])
    text_emb = model.text(encoder.encode(texts))
    top = r_precision(text_emb.numpy(), motion_emb.numpy(), top_k=3, batch_size=min(32, len(texts)))
    return {"r_precision_top1": float(top[0]), "r_precision_top2": float(top[1]), "r_precision_top3": float(top[2])}


def train_evaluator(config_path: str | Path, data_dir: str | Path, out_dir: str | Path, text_encoder: TextEncoder | None = None,
                    max_steps: int | None = None) -> Path:  # fmt: skip
    raw = read_config(config_path)
    cfg = TrainConfig.from_dict(raw.get("train", {}))
    if max_steps is not None:
        cfg.max_steps = max_steps
    rt = init_runtime()
    rng = seed_everything(cfg.seed, rt.rank)
    out_dir = Path(out_dir) / EVALUATOR_DIR
    encoder = CachedTextEncoder(text_encoder or build_text_encoder(raw.get("text_encoder")))
    train, test = MotionSet.load(data_dir, "train"), MotionSet.load(data_dir, "test")
    contents, styles = sorted(set(train.content)), sorted({s for s in train.style if s is not None})
    model_cfg = EvaluatorConfig(
        **{**raw.get("model", {}), "text_dim": encoder.dim, "contents": len(contents), "styles": len(styles)}
    )
    model = Evaluator(model_cfg)
    stacked = torch.cat(train.features)
    model.feature_mean.copy_(stacked.mean(0))
    model.feature_std.copy_(stacked.std(0).clamp_min(1e-4))
    content_id = torch.tensor([contents.index(c) for c in train.content])
    style_id = torch.tensor([NO_STYLE if s is None else styles.index(s) for s in train.style])
    group = content_id * (len(styles) + 1) + torch.where(style_id == NO_STYLE, len(styles), style_id)
    # motions drawn ∝ their source's weight, as the generator's training draws them (small corpora oversampled)
    draw = np.asarray(train.weight) / np.sum(train.weight)
    optimizer = make_optimizer(model, cfg)
    scheduler = make_scheduler(optimizer, cfg)
    log = RunLogger(out_dir, rt, 0, cfg.max_steps, cfg.batch_size)
    started = time.perf_counter()
    model.train()
    for step in range(1, cfg.max_steps + 1):
        idx = rng.choice(len(train.features), size=cfg.batch_size, replace=False, p=draw)
        x, frames = pad_batch([train.features[i] for i in idx])
        texts = [train.captions[i][rng.integers(len(train.captions[i]))] for i in idx]
        losses = model.loss(
            model.encode_motion(x, frames),
            model.text(encoder.encode(texts)),
            group[idx],
            content_id[idx],
            style_id[idx],
        )
        optimizer.zero_grad(set_to_none=True)
        losses["loss"].backward()
        optimizer.step()
        scheduler.step()
        log.advance(step, {"loss": f"{float(losses['loss'].detach()):.3f}"})
        if step % cfg.log_every == 0:
            log.log(step, {k: float(v.detach()) for k, v in losses.items()}, "train")
    model.eval()
    report = {
        "train_steps": cfg.max_steps,
        "wall_s": round(time.perf_counter() - started, 1),
        "test": retrieval_report(model, encoder, test),
        "content_accuracy_test": _content_accuracy(model, test, contents),
    }
    log.write(f"evaluator: {json.dumps(report)}")
    log.close()
    out_dir.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(out_dir / "model.safetensors"))
    (out_dir / "config.json").write_text(json.dumps(model_cfg.to_dict(), indent=2) + "\n")
    (out_dir / "vocab.json").write_text(
        json.dumps({"contents": contents, "styles": styles, "text_encoder": encoder.reference}, indent=2) + "\n"
    )
    (out_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    return out_dir


@torch.no_grad()
def _content_accuracy(model: Evaluator, motions: MotionSet, contents: list[str]) -> float:
    known = [i for i, c in enumerate(motions.content) if c in contents]
    if not known:
        return float("nan")
    pred = model.content_head(embed_motions(model, [motions.features[i] for i in known])).argmax(-1)
    truth = torch.tensor([contents.index(motions.content[i]) for i in known])
    return float((pred == truth).float().mean())


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="configs/evaluator/small.yaml", help="evaluator config file")
    parser.add_argument("--data", default="data/skelemotion", help="built dataset directory (omniskel data build)")
    parser.add_argument("--out", default="runs/small", help="run directory; the evaluator goes to its evaluator/")
    parser.add_argument("--max-steps", type=int, default=None, help="override the config's train.max_steps")


def run_train(args: argparse.Namespace) -> int:
    print(train_evaluator(args.config, args.data, args.out, max_steps=args.max_steps))
    return 0
