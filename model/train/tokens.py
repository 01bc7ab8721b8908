"""Tokenisation job (`omniskel train tokens`, paper §3.3): every sequence of a built dataset → SR-VAE codes.

The frozen SR-VAE encoder reads each sequence on its own skeleton; the codes are the targets of the masked
transformer (layer 0) and the residual transformer (layers 1..Q−1). Every skeleton variant of a motion is
tokenised, so the token models see each motion through several skeletons' encodings.

    <out>/card.json            SR-VAE config, vocabulary, splits, counts
    <out>/<split>.npz          tokens (S, max_tokens, Q) int16 (−1 = padding), n_tokens (S,), motion (S,)
    <out>/<split>_captions.json  captions per motion (the token jobs need no dataset directory)
    <out>/<split>_labels.json    (content, style) per motion, for training-time caption paraphrases
    <out>/<split>_weights.json   source weight per motion (the corpus config's), by which the token jobs draw

A sequence of T frames gives T − 1 feature frames, of which the first 4·floor((T − 1)/4) are encoded (the
encoder downsamples ×4; the decoder is trained on whole windows).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from ..dataset.loader import SkeleMotion
from ..features import Normalizer, motion_features, skeleton_features
from ..sr_vae import SRVAE

MAX_TOKENS = 49  # 196 frames


@torch.no_grad()
def tokenize_split(
    model: SRVAE, normalizer: Normalizer, ds: SkeleMotion, device: torch.device, batch: int = 64
) -> dict[str, np.ndarray]:
    """Codes of every sequence of one split, encoded in batches of sequences with equal length."""
    Q = model.config.num_quantizers
    count = len(ds.start)
    tokens = np.full((count, MAX_TOKENS, Q), -1, dtype=np.int16)
    n_tokens = np.zeros(count, dtype=np.int64)
    for length in np.unique(ds.length):
        same = np.flatnonzero(ds.length == length)
        n = min((int(length) - 1) // 4, MAX_TOKENS)
        for chunk in np.array_split(same, max(1, len(same) // batch)):
            pos, lengths = zip(*(ds.sequence(int(s)) for s in chunk))
            pos_t = torch.from_numpy(np.stack(pos)).to(device, torch.float32)
            len_t = torch.from_numpy(np.stack(lengths)).to(device, torch.float32)
            feats = normalizer.normalize(motion_features(pos_t, len_t)[:, : 4 * n])  # (b, 4n, 22, 21), on the device
            codes = model.encode(feats, skeleton_features(len_t))  # (b, n, Q)
            tokens[chunk, :n] = codes.cpu().numpy().astype(np.int16)
            n_tokens[chunk] = n
    return {"tokens": tokens, "n_tokens": n_tokens, "motion": ds.motion.astype(np.int64)}


def tokenize_dataset(
    vae_dir: str | Path, data_dir: str | Path, out_dir: str | Path, splits: tuple[str, ...] = ("train", "val", "test")
) -> Path:
    """Tokenise `splits` of a built dataset with the SR-VAE at `vae_dir` (a checkpoint or a bundle's vae/)."""
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    model, normalizer = SRVAE.from_pretrained(vae_dir, device=device)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    card = {
        "vae": str(Path(vae_dir).resolve()),
        "vae_config": model.config.to_dict(),
        "max_tokens": MAX_TOKENS,
        "splits": {},
    }
    for split in splits:
        t = time.perf_counter()
        ds = SkeleMotion(data_dir, split)
        arrays = tokenize_split(model, normalizer, ds, device)
        np.savez_compressed(out / f"{split}.npz", **arrays)
        (out / f"{split}_captions.json").write_text(json.dumps([m["captions"] for m in ds.motions]))
        (out / f"{split}_labels.json").write_text(json.dumps([[m["content"], m["style"]] for m in ds.motions]))
        (out / f"{split}_weights.json").write_text(json.dumps([float(m.get("weight", 1.0)) for m in ds.motions]))
        card["splits"][split] = {
            "sequences": len(arrays["n_tokens"]),
            "motions": len(ds),
            "tokens": int(arrays["n_tokens"].sum()),
            "seconds": round(time.perf_counter() - t, 1),
        }
    (out / "card.json").write_text(json.dumps(card, indent=2) + "\n")
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--vae", required=True, help="trained SR-VAE directory (a run's checkpoint/)")
    parser.add_argument("--data", required=True, help="built dataset directory (omniskel data build)")
    parser.add_argument("--out", required=True, help="token directory for `train mask|res|length`")
    parser.add_argument("--splits", nargs="+", default=["train", "val", "test"], help="dataset splits to tokenise")


def run(args: argparse.Namespace) -> int:
    out = tokenize_dataset(args.vae, args.data, args.out, tuple(args.splits))
    print(json.dumps(json.loads((out / "card.json").read_text())["splits"], indent=2))
    return 0
