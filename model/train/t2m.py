"""Token-model training jobs (`omniskel train mask|res|length`, paper §3.3) and bundle assembly.

Each job reads a token directory (`omniskel train tokens`), draws random (sequence, caption) pairs (a share of
the captions paraphrased, `TextAugmentation`), embeds captions with the frozen text encoder (cached per
caption, on disk next to the tokens) and trains one network with the shared harness (train/common.py: DDP
under torchrun, warm-up schedule, exact resume, TensorBoard, safetensors checkpoints). Validation: loss and
token (or length) accuracy on a fixed sample of the `val` split (held out of `train`; `test` stays unseen).

`build_bundle` puts a trained SR-VAE and the three trained networks into one model bundle.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from safetensors.torch import load_file
from torch import nn

from ..bundle import BundleError, T2MConfig, build_token_models, save_bundle
from ..config import dataclass_from_dict, read_config
from ..dataset.captions import paraphrase_pool
from ..pipeline import sampling_from_dict
from ..sr_vae import SRVAE, SRVAEConfig
from ..text_encoder import CachedTextEncoder, build_text_encoder, pad_words
from ..vocabulary import dataset_vocabulary, save_vocabulary
from .common import (
    RunLogger,
    TrainConfig,
    TrainProcess,
    autocast,
    barrier,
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

KINDS = ("mask", "res", "length")
EVAL_SEED = 20250102


@dataclass
class TextAugmentation:
    """configs/t2m `text_augmentation`: a `share` of the training captions is drawn from `per_label`
    paraphrases of the motion's (content, style) label (captions.yaml `paraphrases`) instead of its corpus
    captions, so the models learn the action and not the templates' exact words. Validation stays on the
    corpus captions."""

    share: float = 0.0
    per_label: int = 24
    seed: int = 0

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TextAugmentation:
        return dataclass_from_dict(cls, data, "text_augmentation")


@dataclass
class TokenCrop:
    """configs/t2m `token_crop`: a `share` of the training sequences is cut to a random window of at least
    `min_share` of its tokens (masked and residual transformer; the length estimator learns whole lengths).
    Why: the corpus' runs are short and its walks long, and the masked transformer took the length for the
    action. For "A person walks forward." it sampled walk codes at 6 s and run codes at 3 s."""

    share: float = 0.0
    min_share: float = 0.5

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TokenCrop:
        return dataclass_from_dict(cls, data, "token_crop")


class TokenData:
    """One tokenised split: codes (S, N, Q) with −1 padding, token counts, captions and source weights per
    motion."""

    def __init__(self, tokens_dir: str | Path, split: str):
        folder = Path(tokens_dir)
        if not (folder / f"{split}.npz").is_file():
            raise FileNotFoundError(f"no tokens for split {split!r} in {folder}; run `omniskel train tokens` first")
        self.folder, self.split = folder, split
        arrays = np.load(folder / f"{split}.npz")
        self.tokens, self.n_tokens, self.motion = arrays["tokens"], arrays["n_tokens"], arrays["motion"]
        self.captions: list[list[str]] = json.loads((folder / f"{split}_captions.json").read_text())
        weights_file = folder / f"{split}_weights.json"
        if not weights_file.is_file():
            raise FileNotFoundError(f"{weights_file} is missing (each motion's source weight); re-run `omniskel train "
                                    "tokens`")  # fmt: skip
        # sequences drawn ∝ their motion's source weight (the corpus config's), as the SR-VAE's windows are
        weight = np.asarray(json.loads(weights_file.read_text()), dtype=np.float64)[self.motion]
        self.draw = weight / weight.sum()  # (S,)
        self.paraphrases: list[list[str]] = []
        self.paraphrase_share = 0.0
        self.crop = TokenCrop()

    def add_paraphrases(self, augmentation: TextAugmentation) -> None:
        """Give every motion the paraphrase pool of its label (one pool per label, seeded by the label)."""
        labels_file = self.folder / f"{self.split}_labels.json"
        if not labels_file.is_file():
            raise FileNotFoundError(f"{labels_file} is missing (text_augmentation needs each motion's label); "
                                    "re-run `omniskel train tokens`")  # fmt: skip
        labels = [tuple(label) for label in json.loads(labels_file.read_text())]
        pools = {label: paraphrase_pool(*label, augmentation.per_label, augmentation.seed) for label in set(labels)}
        self.paraphrases = [pools[label] for label in labels]
        self.paraphrase_share = augmentation.share

    def all_captions(self) -> list[str]:
        return sorted({c for caps in self.captions + self.paraphrases for c in caps})

    def sample(self, batch: int, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor, list[str]]:
        """(ids (B, N, Q) long, −1 at padding; n_tokens (B,); one random caption of each sequence's motion,
        a paraphrase with probability `paraphrase_share`); with `crop`, some sequences cut to a window."""
        seq = rng.choice(len(self.n_tokens), size=batch, p=self.draw)
        texts = []
        for m in self.motion[seq]:
            pool = self.captions[m]
            if self.paraphrase_share and rng.random() < self.paraphrase_share:
                pool = self.paraphrases[m]
            texts.append(pool[rng.integers(len(pool))])
        ids, n = self.tokens[seq].astype(np.int64), self.n_tokens[seq].copy()
        if self.crop.share:
            self._crop(ids, n, rng)
        return torch.from_numpy(ids), torch.from_numpy(n), texts

    def _crop(self, ids: np.ndarray, n: np.ndarray, rng: np.random.Generator) -> None:
        """In place: each row, with probability crop.share, keeps a random window of ≥ min_share of its tokens."""
        for row in range(len(n)):
            if rng.random() < self.crop.share:
                keep = int(rng.integers(math.ceil(self.crop.min_share * n[row]), n[row] + 1))
                start = int(rng.integers(0, n[row] - keep + 1))
                ids[row, :keep] = ids[row, start : start + keep].copy()
                ids[row, keep:] = -1
                n[row] = keep


class _Loss(nn.Module):
    """Routes the loss through forward() so DistributedDataParallel sees (and syncs) the call."""

    def __init__(self, model: nn.Module, kind: str):
        super().__init__()
        self.model, self.kind = model, kind
        self.uses_words = kind == "mask" and model.config.word_attention

    def conditions(self, encoder: CachedTextEncoder, texts: list[str], device: torch.device) -> list[torch.Tensor]:
        """The text inputs of the network: the pooled embeddings, and the padded word features if it reads them."""
        out = [encoder.encode(texts)]
        if self.uses_words:
            out += pad_words(encoder.encode_words(texts))
        return [t.to(device) for t in out]

    def forward(self, ids: torch.Tensor, n: torch.Tensor, text: torch.Tensor, words: torch.Tensor | None = None,
                words_valid: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
        if self.kind == "mask":
            return self.model.loss(ids[..., 0], text, n, words=words, words_valid=words_valid)
        if self.kind == "res":
            return self.model.loss(ids, text, n)
        return self.model.loss(text, n)


def _text_encoder(reference: dict[str, Any] | None, tokens_dir: Path, captions: list[str], rt: TrainProcess,
                  words: bool = False) -> CachedTextEncoder:  # fmt: skip
    """The frozen encoder with every caption embedded once (and its word features, with `words`); the cache
    file is keyed by the encoder reference. Only rank 0 writes it: the other ranks wait for it, then read it
    (several ranks writing one file could leave a torn cache for the next run)."""
    encoder = CachedTextEncoder(build_text_encoder(reference))
    key = hashlib.sha256(json.dumps(encoder.reference, sort_keys=True).encode()).hexdigest()[:12]
    cache = tokens_dir / f"text_cache_{key}.pt"
    if rt.is_main:
        _embed_captions(encoder, cache, captions, words, write=True)
    barrier(rt)
    if not rt.is_main:
        _embed_captions(encoder, cache, captions, words, write=False)
    return encoder


def _embed_captions(encoder: CachedTextEncoder, cache: Path, captions: list[str], words: bool, write: bool) -> None:
    """Read the cache file, embed the captions it lacks and, with `write`, save it if it grew."""
    if cache.is_file():
        encoder.load(cache)
    missing = [c for c in captions if c not in encoder.cache]
    missing_words = [c for c in captions if c not in encoder.word_cache] if words else []
    for i in range(0, len(missing), 256):
        encoder.encode(missing[i : i + 256])
    for i in range(0, len(missing_words), 256):
        encoder.encode_words(missing_words[i : i + 256])
    if write and (missing or missing_words):
        encoder.save(cache)


@torch.no_grad()
def evaluate(loss: _Loss, data: TokenData, encoder: CachedTextEncoder, batches: int, batch: int,
             device: torch.device) -> dict[str, float]:  # fmt: skip
    """Mean loss and accuracy over a fixed sample (the masking draws are fixed too)."""
    was_training = loss.training
    loss.eval()
    rng = np.random.default_rng(EVAL_SEED)
    totals = {"loss": 0.0, "accuracy": 0.0}
    with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
        torch.manual_seed(EVAL_SEED)
        for _ in range(batches):
            ids, n, texts = data.sample(batch, rng)
            value, acc = loss(ids.to(device), n.to(device), *loss.conditions(encoder, texts, device))
            totals["loss"] += float(value) / batches
            totals["accuracy"] += float(acc) / batches
    loss.train(was_training)
    return totals


def train_t2m(kind: str, config_path: str | Path, tokens_dir: str | Path, out_dir: str | Path,
              text_encoder: dict[str, Any] | None = None, resume: bool = False,
              max_steps: int | None = None, init_from: str | Path | None = None) -> Path:  # fmt: skip
    """Train the masked transformer (`mask`), residual transformer (`res`) or length estimator (`length`)
    on a token directory; returns the checkpoint directory. `init_from`: trained weights of the same
    network (a checkpoint directory or a bundle's .safetensors) to start a new run from. Under torchrun
    every rank calls this."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}")
    config = T2MConfig.from_yaml(config_path)
    cfg = TrainConfig.from_dict({**config.train, **(config.length_train if kind == "length" else {})})
    if max_steps is not None:
        cfg.max_steps = max_steps
    tokens_dir, out_dir = Path(tokens_dir), Path(out_dir)
    checkpoint = run_checkpoint(out_dir, resume, init_from)
    card = json.loads((tokens_dir / "card.json").read_text())
    vae_config = SRVAEConfig.from_dict(card["vae_config"])
    rt = init_runtime()
    try:
        if cfg.batch_size % rt.world_size:
            raise ValueError(f"batch_size {cfg.batch_size} is not divisible by the {rt.world_size} ranks")
        local_batch = cfg.batch_size // rt.world_size
        data_rng = seed_everything(cfg.seed, rt.rank)
        train_data, val_data = TokenData(tokens_dir, "train"), TokenData(tokens_dir, "val")
        augmentation = TextAugmentation.from_dict(config.text_augmentation)
        if augmentation.share > 0:
            train_data.add_paraphrases(augmentation)
        if kind != "length":
            train_data.crop = TokenCrop.from_dict(config.token_crop)
        words = kind == "mask" and config.mask.word_attention
        captions = train_data.all_captions() + val_data.all_captions()
        encoder = _text_encoder(text_encoder, tokens_dir, captions, rt, words)
        nets = dict(zip(KINDS, build_token_models(config, vae_config, encoder.dim)))
        model = nets[kind].to(rt.device)
        if init_from is not None:
            warm_start(model, init_from, rt)
        loss_fn = _Loss(model, kind)
        optimizer = make_optimizer(model, cfg)
        scheduler = make_scheduler(optimizer, cfg)
        step = load_checkpoint(checkpoint, rt, model, optimizer, scheduler, data_rng) if resume else 0
        ddp = wrap_ddp(loss_fn, rt)
        scaler = grad_scaler(rt, cfg)
        normalizer = load_normalizer(Path(card["vae"]))  # the statistics the tokens were made with
        model_config = {
            "kind": kind,
            "t2m": config.to_dict(),
            "vae_config": vae_config.to_dict(),
            "text_encoder": encoder.reference,
        }
        log = RunLogger(out_dir, rt, step, cfg.max_steps, cfg.batch_size)
        params = sum(p.numel() for p in model.parameters())
        log.write(f"{kind}: {params} parameters; device {rt.device}, {rt.world_size} rank(s)")

        def validate() -> None:
            if rt.is_main:
                scores = evaluate(loss_fn, val_data, encoder, cfg.val_batches, local_batch, rt.device)
                log.log(step, scores, "val")
                log.write(f"step {step} val: " + ", ".join(f"{k} {v:.4g}" for k, v in scores.items()))

        model.train()
        t_start = time.perf_counter()
        while step < cfg.max_steps:
            ids, n, texts = train_data.sample(local_batch, data_rng)
            conditions = loss_fn.conditions(encoder, texts, rt.device)
            with autocast(rt, cfg):
                value, acc = ddp(ids.to(rt.device), n.to(rt.device), *conditions)
            optimizer.zero_grad(set_to_none=True)
            scaler.scale(value).backward()
            scaler.step(optimizer)
            scaler.update()
            scheduler.step()
            step += 1
            log.advance(step, {"loss": f"{float(value.detach()):.4f}", "acc": f"{float(acc):.3f}"})
            if step % cfg.log_every == 0 or step == cfg.max_steps:
                scalars = {"loss": float(value.detach()), "accuracy": float(acc), "lr": scheduler.get_last_lr()[0]}
                log.log(step, scalars | {"samples_per_s": log.throughput(step)}, "train")
            if step % cfg.val_every == 0:
                validate()
            if step % cfg.checkpoint_every == 0 or step == cfg.max_steps:
                save_checkpoint(out_dir, rt, model, model_config, cfg, normalizer, optimizer, scheduler, step, data_rng)
        if step % cfg.val_every:
            validate()
        if rt.is_main:
            summary = {"kind": kind, "step": step, "wall_s": time.perf_counter() - t_start, "parameters": params}
            (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        log.close()
        leave_together(rt)
        return checkpoint
    finally:
        shutdown(rt)


def _last_val(run_dir: Path) -> dict[str, Any]:
    metrics = run_dir / "metrics.jsonl"
    rows = [json.loads(line) for line in metrics.read_text().splitlines()] if metrics.is_file() else []
    vals = [r for r in rows if r.get("split") == "val"]
    return vals[-1] if vals else {}


def _checkpoint_config(directory: Path, kind: str) -> dict[str, Any]:
    """A token-model checkpoint's config.json, refused (BundleError) when unreadable or of another kind."""
    try:
        config = json.loads((directory / "config.json").read_text())
    except (OSError, ValueError) as exc:
        raise BundleError(f"{directory} is not a readable {kind} checkpoint: {exc}") from exc
    found = config.get("kind") if isinstance(config, dict) else None
    if found != kind:
        raise BundleError(f"{directory} holds a {found!r} checkpoint, not {kind!r}")
    return config


def build_bundle(vae_dir: str | Path, mask_dir: str | Path, res_dir: str | Path, length_dir: str | Path,
                 out: str | Path, name: str = "omniskel", notes: str = "",
                 weights_dtype: torch.dtype = torch.float32, sampling: dict[str, Any] | None = None,
                 dataset: str | Path | None = None, splits: Sequence[str] = ("train",)) -> str:  # fmt: skip
    """One bundle from a trained SR-VAE and the three token-model checkpoints; returns the model id.
    sampling: the bundle's default SamplingOptions fields (validated here; the paper's settings when None).
    dataset: the built dataset the parts were trained on (its `splits`): the bundle's vocabulary is made from its
    captions and the masked transformer's paraphrases (model/vocabulary.py); None: a bundle without one."""
    if sampling:
        try:
            sampling_from_dict(sampling)
        except ValueError as exc:
            raise BundleError(f"bad sampling defaults: {exc}") from exc
    try:
        vae, normalizer = SRVAE.from_pretrained(vae_dir)
    except (OSError, ValueError, RuntimeError) as exc:  # missing files, a foreign config, mismatched weights
        raise BundleError(f"{vae_dir} is not a readable SR-VAE checkpoint: {exc}") from exc
    dirs = {"mask": Path(mask_dir), "res": Path(res_dir), "length": Path(length_dir)}
    configs = {k: _checkpoint_config(d, k) for k, d in dirs.items()}
    for kind, cfg in configs.items():
        if SRVAEConfig.from_dict(cfg["vae_config"]).tokenizer_fields() != vae.config.tokenizer_fields():
            raise BundleError(f"{dirs[kind]} was trained on tokens of another SR-VAE than {vae_dir}")
        if cfg["text_encoder"] != configs["mask"]["text_encoder"]:
            raise BundleError("the three checkpoints use different text encoders")
    reference = configs["mask"]["text_encoder"]
    vocabulary = None
    if dataset is not None:  # made before anything is written: a dataset that cannot be read stops the build
        augmentation = configs["mask"]["t2m"].get("text_augmentation")
        try:
            vocabulary = dataset_vocabulary(build_text_encoder(reference), dataset, list(splits), augmentation)
        except (OSError, ValueError, KeyError) as exc:
            raise BundleError(f"--dataset {dataset}: no vocabulary can be made from it: {exc}") from exc
    # each network keeps the t2m config it was trained with; the bundle records them as one config
    parts = {k: T2MConfig.from_dict(c["t2m"]) for k, c in configs.items()}
    config = T2MConfig(mask=parts["mask"].mask, residual=parts["res"].residual, length=parts["length"].length,
                       train=parts["mask"].train, length_train=parts["length"].length_train)  # fmt: skip
    mask, residual, length = build_token_models(config, vae.config, int(reference["dim"]))
    for kind, module in zip(("mask", "res", "length"), (mask, residual, length)):
        try:
            module.load_state_dict(load_file(str(dirs[kind] / "model.safetensors")))
        except (OSError, RuntimeError) as exc:
            raise BundleError(f"{dirs[kind]}: weights that do not fit its config.json: {exc}") from exc
    runs = {}
    for kind, d in dirs.items():
        summary = d.parent / "summary.json"
        runs[kind] = {
            "steps": json.loads(summary.read_text())["step"] if summary.is_file() else None,
            "val": _last_val(d.parent),
        }
    vae_summary = Path(vae_dir).parent / "summary.json"
    runs["vae"] = {
        "steps": json.loads(vae_summary.read_text())["step"] if vae_summary.is_file() else None,
        "val": _last_val(Path(vae_dir).parent),
    }
    card = TRAINED_CARD.format(name=name, text_encoder=json.dumps(reference), runs=json.dumps(runs, indent=2),
                               notes=notes or "(none)", training_data=training_data(dataset))  # fmt: skip
    model_id = save_bundle(out, name=name, vae=vae, normalizer=normalizer, mask=mask, residual=residual,
                           length=length, text_encoder_reference=reference, config=config, card=card,
                           extra={"trained": True, "training": runs, **({"sampling": sampling} if sampling else {})},
                           weights_dtype=weights_dtype)  # fmt: skip
    card_path = Path(out) / "MODEL_CARD.md"
    card_path.write_text(card_path.read_text().replace("{model_id}", model_id))
    if vocabulary is not None:
        save_vocabulary(out, vocabulary)
    return model_id


def training_data(dataset: str | Path | None) -> str:
    """The card's line on the training data: each source of the dataset's card.json with its licence, which the
    weights inherit; without the dataset, a note that the bundle does not know it."""
    card = Path(dataset) / "card.json" if dataset is not None else None
    if card is None or not card.is_file():
        return ("not recorded (the bundle was built without --dataset); the weights carry the licences of the "
                "data they were trained on")  # fmt: skip
    sources = json.loads(card.read_text())["sources"]
    listed = "; ".join(f"{name} ({source['licence']})" for name, source in sources.items())
    return f"{listed}. The weights inherit these licences (a non-commercial source makes them non-commercial)."


TRAINED_CARD = """# {{model_id}}

OmniSkel text-to-any-skeleton motion model ({name}): SR-VAE + masked transformer + residual transformer +
length estimator, generating 22-joint motion for a requested skeleton (paper: "Text-to-Any-Skeleton Motion
Generation Without Retargeting").

- Training data: {training_data}
- Text encoder (frozen, not part of these weights): {text_encoder}.
- Training runs (steps and last validation metrics):

```json
{runs}
```

- Limits: 0.5–9.8 s at 20 fps; the caption vocabulary of the training data is small (content × style
  templates), so prompts far from it generalise poorly.
- Notes: {notes}
"""


# ---- command line (wired into omniskel/cli.py as `train mask|res|length` and `bundle build`) ----


def add_train_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="configs/t2m/{tiny,small,paper}.yaml or another file")
    parser.add_argument("--tokens", required=True, help="token directory (omniskel train tokens)")
    parser.add_argument("--out", required=True, help="run directory: checkpoint/, tensorboard/, metrics.jsonl")
    parser.add_argument("--text-encoder", default=None,
                        help='JSON reference, e.g. \'{"kind": "clip", "path": "/models/clip"}\' (default: MiniLM)')  # fmt: skip
    parser.add_argument("--resume", action="store_true", help="continue exactly from <out>/checkpoint")
    parser.add_argument("--max-steps", type=int, default=None, help="override the config's train.max_steps")
    parser.add_argument("--init-from", default=None,
                        help="start a new run from trained weights (checkpoint/ or a bundle's .safetensors)")  # fmt: skip


def run_train(kind: str, args: argparse.Namespace) -> int:
    reference = json.loads(args.text_encoder) if args.text_encoder else None
    path = train_t2m(kind, args.config, args.tokens, args.out, reference, resume=args.resume, max_steps=args.max_steps,
                     init_from=args.init_from)  # fmt: skip
    print(f"checkpoint: {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """`python -m omniskel.model.train.t2m KIND ...` (what torchrun launches)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("kind", choices=KINDS)
    add_train_arguments(parser)
    args = parser.parse_args(argv)
    return run_train(args.kind, args)


if __name__ == "__main__":
    raise SystemExit(main())


def add_bundle_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vae", required=True, help="trained SR-VAE directory (its run's checkpoint/)")
    parser.add_argument("--mask", required=True, help="masked-transformer checkpoint/")
    parser.add_argument("--res", required=True, help="residual-transformer checkpoint/")
    parser.add_argument("--length", required=True, help="length-estimator checkpoint/")
    parser.add_argument("--out", required=True, help="bundle directory to write")
    parser.add_argument("--name", default="omniskel", help="model id prefix")
    parser.add_argument("--notes", default="", help="free text for the model card")
    parser.add_argument("--dtype", default="float32", choices=["float32", "float16"],
                        help="storage type of the weights (float16: half the size; they run in float32)")  # fmt: skip
    parser.add_argument("--sampling", default=None,
                        help="YAML file with a `sampling:` section: the bundle's default sampling options")  # fmt: skip
    parser.add_argument("--dataset", default=None,
                        help="the built dataset the parts were trained on: the bundle's vocabulary (actions, styles, "
                             "an index of its training captions, the out-of-vocabulary threshold) is made from it; "
                             "omitted: a bundle without a vocabulary (add one later: `omniskel bundle vocabulary`)")  # fmt: skip
    parser.add_argument("--splits", nargs="+", default=["train"], help="the dataset splits the parts were trained on")


def run_bundle(args: argparse.Namespace) -> int:
    """`omniskel bundle build`: a wrong part or setting is one line on stderr and exit status 2, not a traceback
    (nothing is written then)."""
    dtype = getattr(torch, args.dtype)
    try:
        sampling = None
        if args.sampling:
            try:
                sampling = read_config(args.sampling)["sampling"]
            except KeyError:
                raise BundleError(f"--sampling {args.sampling}: no `sampling:` section") from None
            except (ValueError, yaml.YAMLError) as exc:
                raise BundleError(f"--sampling {args.sampling}: {exc}") from exc
        model_id = build_bundle(args.vae, args.mask, args.res, args.length, args.out, args.name, args.notes, dtype,
                                sampling, args.dataset, args.splits)  # fmt: skip
    except BundleError as exc:
        print(f"omniskel bundle build: {exc}", file=sys.stderr)
        return 2
    print(model_id)
    return 0
