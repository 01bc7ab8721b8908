"""`omniskel data build`: the Bandai corpus → a SkeleMotion-style dataset on disk.

Per clip: BVH → canonical 22 joints (joint map) → 20 fps → windows of 2–9.8 s → floor/origin/facing →
(+ mirrored copy) → the corpus rig plus K random skeletons, the motion re-posed on each → captions.
Output per split (train/val/test/test1) under the output folder:

    positions.npy   (frames, 22, 3) float32, metres, 20 fps, all sequences end to end (memory-mappable)
    sequences.npz   per sequence: start, length, motion, skeleton
    skeletons.npy   (skeletons, 22) float32 bone lengths
    motions.json    per motion: source clip, window, mirrored, content, style, captions

plus card.json / DATASET_CARD.md with the statistics, build time and peak memory. A rebuild with unchanged
inputs (tarball, config, this code) returns at once.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import resource
import tarfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from tqdm import tqdm

from ..bvh import parse_bvh
from ..skeleton import presets
from .captions import make_captions, mirror_label
from .randomize import SkeletonDistribution, repose_numpy
from .sources import load_joint_map
from .standardize import align, mirror, resample, windows

SPLITS = ("train", "val", "test", "test1")
CORPUS_CLIPS = 3076
_NAME = re.compile(r"dataset-(?P<part>\d)_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<id>\d+)\.bvh$")


def split_of(part: int, clip_id: int) -> str:
    """The corpus README's splits: test = part 2 ids that are multiples of 10; test1 = all of part 1.
    val (part 2 ids 5, 25, 45, …: 5 % of train) is what training runs validate on, so `test` stays unseen
    until the evaluation."""
    if part == 1:
        return "test1"
    if clip_id % 10 == 0:
        return "test"
    return "val" if clip_id % 20 == 5 else "train"


@dataclass
class _SplitBuffer:
    positions: list[np.ndarray] = field(default_factory=list)
    sequences: list[tuple[int, int, int, int]] = field(default_factory=list)  # start, length, motion, skeleton
    skeletons: list[np.ndarray] = field(default_factory=list)
    motions: list[dict[str, Any]] = field(default_factory=list)
    frames: int = 0

    def add_skeleton(self, lengths: np.ndarray) -> int:
        self.skeletons.append(lengths.astype(np.float32))
        return len(self.skeletons) - 1

    def add_sequence(self, positions: np.ndarray, motion: int, skeleton: int) -> None:
        self.sequences.append((self.frames, len(positions), motion, skeleton))
        self.positions.append(positions.astype(np.float32))
        self.frames += len(positions)


def _one_thread() -> None:
    """Workers run one torch thread each: the pool, not torch, uses the cores."""
    import torch

    torch.set_num_threads(1)


def _process_clip(job: tuple[str, str, dict[str, Any]]) -> tuple[str, list[tuple[dict, list]]]:
    """One BVH clip → its motions (windows × mirroring), each on the corpus rig and K random skeletons.
    Randomness (skeletons, captions) is seeded by the config seed and the clip name, so a clip's output does
    not depend on which worker builds it or in which order."""
    name, text, config = job
    rng = np.random.default_rng([config["seed"], int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")])
    match = _NAME.search(name)
    assert match is not None
    base = presets()["default"].bone_lengths
    distribution = SkeletonDistribution(base=base, config=config["skeleton_distribution"])
    motion = parse_bvh(text)
    positions = resample(load_joint_map(config["rig"]).canonical_positions(motion), motion.fps, config["fps"])
    spans = windows(len(positions), config["max_frames"], round(config["min_seconds"] * config["fps"]))
    out = []
    for w, (start, length) in enumerate(spans):
        window = align(positions[start : start + length])
        variants = [(window, match["content"], False)]
        if config["mirror"]:
            variants.append((align(mirror(window)), mirror_label(match["content"]), True))
        for pose, content, mirrored in variants:
            record = {
                "source": name,
                "window": w,
                "mirrored": mirrored,
                "content": content,
                "style": match["style"],
                "captions": make_captions(content, match["style"], config["captions_per_motion"], rng),
            }
            # The corpus rig too is rebuilt from directions: resampling shortened bones slightly.
            skeletons = [base] + [distribution.sample(rng) for _ in range(config["skeletons_per_motion"])]
            out.append((record, [(repose_numpy(pose, base, lengths), lengths) for lengths in skeletons]))
    return name, out


def _cache_key(config_text: str, source: Path, members: list[str] | None) -> str:
    h = hashlib.sha256(config_text.encode())
    with source.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    for code in sorted(Path(__file__).parent.glob("*.py")) + sorted(Path(__file__).parent.glob("*.yaml")):
        h.update(code.read_bytes())
    h.update(json.dumps(members).encode())
    return h.hexdigest()


def build_dataset(
    config_path: str | Path,
    out_dir: str | Path,
    source: str | Path | None = None,
    members: list[str] | None = None,
    progress: bool = True,
    workers: int | None = None,
) -> dict[str, Any]:
    """Build (or reuse) the dataset; returns the card. `members` restricts the build to those BVH names
    (used for the test fixture); `workers` processes build clips in parallel (default: one per core)."""
    started = time.perf_counter()
    config_path = Path(config_path)
    config_text = config_path.read_text()
    config = yaml.safe_load(config_text)
    source = Path(source or config["source"])  # relative paths are relative to the working directory
    if not source.exists():
        raise FileNotFoundError(f"corpus not found at {source}; pass --source PATH")
    out_dir = Path(out_dir)
    key = _cache_key(config_text, source, members)
    card_file = out_dir / "card.json"
    if card_file.exists() and json.loads(card_file.read_text()).get("cache_key") == key:
        return json.loads(card_file.read_text())

    buffers = {split: _SplitBuffer() for split in SPLITS}
    clips = dropped = 0
    with (
        tarfile.open(source, "r:xz") as tar,
        ProcessPoolExecutor(workers or os.cpu_count() or 1, initializer=_one_thread) as pool,
    ):
        bar = tqdm(total=len(members) if members else CORPUS_CLIPS, desc="clips", unit="clip", disable=not progress)
        jobs = (
            (Path(m.name).name, tar.extractfile(m).read().decode(), config)  # type: ignore[union-attr]
            for m in tar
            if m.isfile() and _NAME.search(m.name) and (members is None or Path(m.name).name in members)
        )
        # map() keeps the corpus order, so the output is the same for any number of workers
        for name, variants in pool.map(_process_clip, jobs, chunksize=8):
            clips += 1
            dropped += not variants
            bar.update()
            match = _NAME.search(name)
            assert match is not None
            buffer = buffers[split_of(int(match["part"]), int(match["id"]))]
            for record, sequences in variants:
                motion_index = len(buffer.motions)
                buffer.motions.append(record)
                for positions, lengths in sequences:
                    buffer.add_sequence(positions, motion_index, buffer.add_skeleton(lengths))
        bar.close()

    out_dir.mkdir(parents=True, exist_ok=True)
    stats: dict[str, Any] = {}
    for split, buffer in buffers.items():
        folder = out_dir / split
        folder.mkdir(exist_ok=True)
        positions = np.concatenate(buffer.positions) if buffer.positions else np.zeros((0, 22, 3), np.float32)
        np.save(folder / "positions.npy", positions)
        seq = np.array(buffer.sequences, dtype=np.int64).reshape(-1, 4)
        np.savez(folder / "sequences.npz", start=seq[:, 0], length=seq[:, 1], motion=seq[:, 2], skeleton=seq[:, 3])
        np.save(folder / "skeletons.npy", np.array(buffer.skeletons, dtype=np.float32).reshape(-1, 22))
        (folder / "motions.json").write_text(json.dumps(buffer.motions))
        stats[split] = _statistics(buffer)
    card = {
        "cache_key": key,
        "source": str(source),
        "config": config,
        "clips_read": clips,
        "clips_dropped_too_short": dropped,
        "splits": stats,
        "all": _statistics_total(stats, buffers),
        "build_seconds": round(time.perf_counter() - started, 1),
        "peak_memory_mb": {
            "main": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
            "largest_worker": round(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, 1),
        },
    }
    card_file.write_text(json.dumps(card, indent=2))
    (out_dir / "DATASET_CARD.md").write_text(_card_markdown(card))
    return card


def _words(captions: list[str]) -> set[str]:
    return {w for c in captions for w in re.findall(r"[a-z\-]+", c.lower())}


def _statistics(buffer: _SplitBuffer) -> dict[str, Any]:
    captions = [c for m in buffer.motions for c in m["captions"]]
    skeletons = {tuple(np.round(s, 5)) for s in buffer.skeletons}
    return {
        "motions": len(buffer.motions),
        "sequences": len(buffer.sequences),
        "skeleton_configurations": len(skeletons),
        "triplets": sum(len(m["captions"]) for m in buffer.motions)
        * (len(buffer.sequences) // max(len(buffer.motions), 1)),
        "captions": len(captions),
        "unique_captions": len(set(captions)),
        "unique_words": len(_words(captions)),
        "frames": buffer.frames,
        "hours": round(buffer.frames / 20 / 3600, 2),
    }


def _statistics_total(stats: dict[str, Any], buffers: dict[str, _SplitBuffer]) -> dict[str, Any]:
    captions = [c for b in buffers.values() for m in b.motions for c in m["captions"]]
    skeletons = {tuple(np.round(s, 5)) for b in buffers.values() for s in b.skeletons}
    total = {k: sum(s[k] for s in stats.values()) for k in ("motions", "sequences", "triplets", "captions", "frames")}
    total.update(
        skeleton_configurations=len(skeletons), unique_captions=len(set(captions)), unique_words=len(_words(captions))
    )
    return total


def _card_markdown(card: dict[str, Any]) -> str:
    rows = "\n".join(
        f"| {name} | {s['motions']} | {s['skeleton_configurations']} | {s['triplets']} | {s['captions']} | {s['unique_words']} | {s['frames']} |"
        for name, s in [*card["splits"].items(), ("all", card["all"])]
    )
    return f"""# SkeleMotion-Bandai dataset card

Built by `omniskel data build` from {card["source"]} (Bandai Namco Research Motion Dataset, Bandai Namco
Entertainment Inc., CC BY-NC 4.0: anything trained on it inherits the non-commercial restriction).

| split | motions | skeleton configurations | text-motion-skeleton triplets | captions | unique words | frames (20 fps) |
| --- | --- | --- | --- | --- | --- | --- |
{rows}

Paper (SkeleMotion-3D, §3.1): 14,616 motions, 29,233 skeleton configurations, 43,848 triplets, 44,970
captions, 5,371 unique words. This corpus is far smaller and labelled by (content, style), so its
vocabulary is the caption templates' (model/dataset/captions.yaml).

- Clips read: {card["clips_read"]}; dropped as shorter than {card["config"]["min_seconds"]} s: {card["clips_dropped_too_short"]}.
- Per motion: the corpus rig plus {card["config"]["skeletons_per_motion"]} random skeletons; mirroring: {card["config"]["mirror"]}.
- Build time: {card["build_seconds"]} s; peak memory (ru_maxrss): {card["peak_memory_mb"]["main"]} MB main process,
  {card["peak_memory_mb"]["largest_worker"]} MB largest worker.
"""
