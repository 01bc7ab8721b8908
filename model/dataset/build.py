"""`omniskel data build`: corpora → a SkeleMotion-style dataset on disk.

A corpus config (configs/data/mix.yaml) lists its sources, each a reader (readers/) with its folder, its
joint mapping (a joint_maps/*.json file, else map_rig by names), its captions, a weight and a licence;
configs/data/bandai.yaml is the one-source form (`source:` the tarball, `rig:` its joint map).
Per clip: read → canonical 22 joints at 20 fps, with the sanity checks (sanity.py) at the source's rate (a
failing clip is skipped and listed) → windows of 1–9.8 s → floor/origin/facing → (+ mirrored copy) → the source's rig plus K random
skeletons, the motion re-posed on each → captions (the source's sentences, else its labels through
captions.yaml). Splits: the source's own; else by clip (`split_by_clip`), never by window.
Output per split (train/val/test/test1) under the output folder:

    positions.npy   (frames, 22, 3) float32, metres, 20 fps, all sequences end to end (memory-mappable)
    sequences.npz   per sequence: start, length, motion, skeleton
    skeletons.npy   (skeletons, 22) float32 bone lengths
    motions.json    per motion: source clip, window, mirrored, content, style, captions, corpus, weight

plus card.json / DATASET_CARD.md with the licences, counts per source, split and action, the skipped clips,
build time and peak memory. A rebuild with unchanged inputs (files, config, this code) returns at once.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import resource
import tarfile
import time
from collections import Counter
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from tqdm import tqdm

from ..skeleton import presets
from .captions import make_captions, mirror_label
from .randomize import SkeletonDistribution, repose_numpy
from .readers import READERS, Clip, SourceError
from .readers.bandai import CORPUS_CLIPS, bandai_items, read_bandai_item
from .standardize import align, mirror, windows

SPLITS = ("train", "val", "test", "test1")
SPLIT_RULES = ("own", "by_clip", "train")  # the source's own split (else by clip), always by clip, all in train
KINDS = (*READERS, "bandai")  # Bandai's reader is split in two (parsed in the workers), the others are READERS
UNKNOWN_LICENCE = "not stated: check the corpus's own terms before using a model trained on it"


@dataclass(frozen=True)
class Source:
    """One corpus of a build. `labels` renames the reader's labels to captions.yaml actions: the first
    regular expression that matches a label (re.search) gives its action; unmatched labels stay as they are."""

    name: str
    reader: str  # a key of readers.READERS, or "bandai"
    path: Path
    licence: str = UNKNOWN_LICENCE
    weight: float = 1.0  # how much more often each of its motions is drawn in training than a weight-1 motion
    joint_map: str | None = None  # joint_maps/<name>.json (Bandai), else map_rig by names
    captions: str = "own"  # "own": the source's sentences where a clip has them, else from labels; "labels"
    split: str = "own"  # one of SPLIT_RULES
    labels: dict[str, str] = field(default_factory=dict)
    exclude: tuple[str, ...] = ()  # regular expressions on clip names: clips not taken (e.g. another source's copy)
    min_seconds: float | None = None  # shorter clips are dropped; None: the config's min_seconds

    def action(self, label: str) -> str:
        return next((action for pattern, action in self.labels.items() if re.search(pattern, label)), label)


def split_by_clip(name: str) -> str:
    """The split of a clip of a source without its own: by the SHA-256 of the clip's name (the part before
    "#", so a clip's segments stay together), 2 in 20 to test, 1 in 20 to val, the rest to train."""
    bucket = int.from_bytes(hashlib.sha256(name.split("#")[0].encode()).digest()[:8], "little") % 20
    return "test" if bucket < 2 else "val" if bucket == 2 else "train"


def parse_source_flag(flag: str) -> Source:
    """`--source KIND=DIR` (a reader with its defaults) → a Source."""
    kind, sep, path = flag.partition("=")
    if not sep or kind not in KINDS:
        raise ValueError(f"--source {flag!r}: expected KIND=DIR with KIND one of {', '.join(KINDS)}")
    return Source(name=kind, reader=kind, path=Path(path), joint_map="bandai" if kind == "bandai" else None)


def sources_of(config: dict[str, Any], flags: list[str] | None = None) -> list[Source]:
    """The build's sources: `--source KIND=DIR` flags if given (a repeated kind gets "-2", "-3", …), a bare
    `--source PATH` the one-source config's tarball, else the config's `sources` (or `source` + `rig`)."""
    flags = list(flags or [])
    if any("=" in f for f in flags):
        count: Counter[str] = Counter()
        out = []
        for source in map(parse_source_flag, flags):
            count[source.name] += 1
            out.append(
                source if count[source.name] == 1 else replace(source, name=f"{source.name}-{count[source.name]}")
            )
        return out
    if "sources" in config:
        return [
            Source(name=name, **{**spec, "path": Path(spec["path"]), "exclude": tuple(spec.get("exclude", ()))})
            for name, spec in config["sources"].items()
        ]
    path = Path(flags[0]) if flags else Path(config["source"])  # relative paths: from the working directory
    return [Source(name="bandai", reader="bandai", path=path, licence=config.get("licence", UNKNOWN_LICENCE),
                   joint_map=config["rig"], captions="labels")]  # fmt: skip


def check_sources(sources: list[Source]) -> None:
    for s in sources:
        if s.reader not in KINDS:
            raise ValueError(f"source {s.name}: reader {s.reader!r} is not one of {', '.join(KINDS)}")
        if s.split not in SPLIT_RULES:
            raise ValueError(f"source {s.name}: split {s.split!r} is not one of {', '.join(SPLIT_RULES)}")
        if not s.path.exists():
            raise SourceError(s.path, f"source {s.name} not found; pass --source {s.reader}=PATH")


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


def _split(source: Source, clip: Clip) -> str:
    if source.split == "train":
        return "train"
    split = clip.split if source.split == "own" and clip.split else split_by_clip(clip.name)
    if split not in SPLITS:
        raise SourceError(source.path / clip.name, f"split {split!r} is not one of {', '.join(SPLITS)}")
    return split


def _captions(source: Source, clip: Clip, action: str, mirrored: bool, count: int, rng) -> list[str]:
    if clip.captions and source.captions == "own":
        return [mirror_label(c) for c in clip.captions] if mirrored else list(clip.captions)
    return make_captions(action, clip.style, count, rng)


Job = tuple[Source, Clip | tuple[str, str], dict[str, Any]]  # a read clip, or a Bandai (name, BVH text) to read


def _process_clip(job: Job) -> tuple[Source, Clip, str | None, list[tuple[dict, list]]]:
    """One clip → its problem (None if it passes the sanity checks) and motions (windows × mirroring), each on
    the source's rig and K random skeletons. Randomness (skeletons, captions) is seeded by the config seed and
    the clip name, so a clip's output does not depend on which worker builds it or in which order."""
    source, item, config = job
    clip = read_bandai_item(item, source.joint_map or "bandai") if isinstance(item, tuple) else item
    problem = clip.problem
    if problem is not None:
        return source, _without_positions(clip), problem, []
    digest = int.from_bytes(hashlib.sha256(clip.name.encode()).digest()[:8], "little")
    rng = np.random.default_rng([config["seed"], digest])
    base = presets()["default"].bone_lengths
    distribution = SkeletonDistribution(base=base, config=config["skeleton_distribution"])
    action = source.action(clip.label)
    min_seconds = config["min_seconds"] if source.min_seconds is None else source.min_seconds
    spans = windows(len(clip.positions), config["max_frames"], round(min_seconds * config["fps"]))
    out = []
    for w, (start, length) in enumerate(spans):
        window = align(clip.positions[start : start + length])
        variants = [(window, action, False)]
        if config["mirror"]:
            variants.append((align(mirror(window)), mirror_label(action), True))
        for pose, content, mirrored in variants:
            record = {
                "source": clip.name,
                "window": w,
                "mirrored": mirrored,
                "content": content,
                "style": clip.style,
                "captions": _captions(source, clip, content, mirrored, config["captions_per_motion"], rng),
                "corpus": source.name,
                "weight": source.weight,
            }
            # The source rig too is rebuilt from directions: resampling shortened bones slightly.
            skeletons = [base] + [distribution.sample(rng) for _ in range(config["skeletons_per_motion"])]
            out.append((record, [(repose_numpy(pose, base, lengths), lengths) for lengths in skeletons]))
    return source, _without_positions(clip), None, out


def _without_positions(clip: Clip) -> Clip:
    """What the main process keeps of a clip (its name, labels and split): no need to send the frames back."""
    return replace(clip, positions=np.zeros((0, 22, 3)))


def unpacked(source: Source, cache: Path) -> Path:
    """The folder a reader reads: the source's own, or its .tar.xz unpacked once under `cache` (the tarball's
    single top folder, if it has one)."""
    if source.path.is_dir():
        return source.path
    target = cache / source.name
    done = target / ".unpacked"
    stamp = f"{source.path.resolve()} {source.path.stat().st_size} {source.path.stat().st_mtime_ns}"
    if not done.exists() or done.read_text() != stamp:
        try:
            with tarfile.open(source.path, "r:*") as tar:
                tar.extractall(target, filter="data")
        except (OSError, tarfile.TarError, EOFError) as e:
            raise SourceError(source.path, f"not a readable tarball ({e})") from None
        done.write_text(stamp)
    tops = [p for p in target.iterdir() if p.name != ".unpacked"]
    return tops[0] if len(tops) == 1 and tops[0].is_dir() else target


def _jobs(sources: list[Source], config: dict[str, Any], members: list[str] | None, cache: Path,
          excluded: dict[str, list[str]]) -> Iterator[Job]:  # fmt: skip
    """Bandai clips are parsed in the workers (most of its build time); the others are read here, as they come.
    Clips a source excludes are listed in `excluded`."""
    for source in sources:
        if source.reader == "bandai":
            yield from ((source, item, config) for item in bandai_items(source.path, members))
            continue
        for clip in READERS[source.reader](unpacked(source, cache)):
            if any(re.search(pattern, clip.name) for pattern in source.exclude):
                excluded[source.name].append(clip.name)
            else:
                yield source, clip, config


def _hash_path(h, path: Path) -> None:
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for file in files:
        h.update(file.relative_to(path).as_posix().encode() if file != path else b"")
        with file.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)


def _cache_key(config_text: str, sources: list[Source], members: list[str] | None) -> str:
    h = hashlib.sha256(config_text.encode())
    for source in sources:
        h.update(json.dumps({**source.__dict__, "path": None}, sort_keys=True).encode())
        _hash_path(h, source.path)
    here = Path(__file__).parent
    for code in sorted(
        [*here.glob("*.py"), *here.glob("*.yaml"), *here.glob("readers/*.py"), *here.glob("readers/*.json")]
    ):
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
    sources: list[str] | None = None,
) -> dict[str, Any]:
    """Build (or reuse) the dataset; returns the card. `sources`: `--source` flags (KIND=DIR, or the one-source
    config's tarball), replacing the config's; `source`: that tarball (the older keyword); `members` restricts a
    Bandai build to those BVH names (the test fixture); `workers` processes (default: one per core)."""
    started = time.perf_counter()
    config_text = Path(config_path).read_text()
    config = yaml.safe_load(config_text)
    chosen = sources_of(config, sources or ([str(source)] if source else None))
    check_sources(chosen)
    out_dir = Path(out_dir)
    key = _cache_key(config_text, chosen, members)
    card_file = out_dir / "card.json"
    if card_file.exists() and json.loads(card_file.read_text()).get("cache_key") == key:
        return json.loads(card_file.read_text())

    buffers = {split: _SplitBuffer() for split in SPLITS}
    per_source = {s.name: {"clips_read": 0, "dropped_too_short": 0, "skipped": {}, "excluded": []} for s in chosen}
    excluded = {name: counts["excluded"] for name, counts in per_source.items()}
    jobs = _jobs(chosen, config, members, out_dir / "sources", excluded)
    expected = len(members) if members else sum(CORPUS_CLIPS for s in chosen if s.reader == "bandai") or None
    with ProcessPoolExecutor(workers or os.cpu_count() or 1, initializer=_one_thread) as pool:
        bar = tqdm(total=expected, desc="clips", unit="clip", disable=not progress)
        # map() keeps the sources' order, so the output is the same for any number of workers
        for src, clip, problem, variants in pool.map(_process_clip, jobs, chunksize=8):
            counts = per_source[src.name]
            counts["clips_read"] += 1
            bar.update()
            if problem is not None:
                counts["skipped"][clip.name] = problem
                continue
            counts["dropped_too_short"] += not variants
            buffer = buffers[_split(src, clip)]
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
        "config": config,
        "sources": {
            s.name: {
                "reader": s.reader,
                "path": str(s.path),
                "licence": s.licence,
                "weight": s.weight,
                "split_rule": s.split,
                "min_seconds": config["min_seconds"] if s.min_seconds is None else s.min_seconds,
                **per_source[s.name],
                "motions": {split: _counts(b, s.name) for split, b in buffers.items()},
            }
            for s in chosen
        },
        "clips_read": sum(c["clips_read"] for c in per_source.values()),
        "clips_dropped_too_short": sum(c["dropped_too_short"] for c in per_source.values()),
        "clips_skipped": sum(len(c["skipped"]) for c in per_source.values()),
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


def _counts(buffer: _SplitBuffer, corpus: str) -> dict[str, int]:
    """Motions of one source in one split, per action (content label), mirrored copies included."""
    return dict(sorted(Counter(m["content"] for m in buffer.motions if m["corpus"] == corpus).items()))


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


def _source_sections(card: dict[str, Any]) -> str:
    out = []
    for name, s in card["sources"].items():
        actions = sorted({a for split in s["motions"].values() for a in split})
        rows = "\n".join(
            f"| {a} | " + " | ".join(str(s["motions"][split].get(a, 0)) for split in SPLITS) + " |" for a in actions
        )
        skipped = "".join(f"\n  - `{clip}`: {why}" for clip, why in s["skipped"].items())
        out.append(f"""### {name}

- Reader `{s["reader"]}` on {s["path"]}; licence: **{s["licence"]}**; weight {s["weight"]}; split: {s["split_rule"]}.
- Clips read: {s["clips_read"]}; excluded by the config: {len(s["excluded"])}{"".join(f" `{c}`" for c in s["excluded"])}; dropped as shorter than {s["min_seconds"]} s: {s["dropped_too_short"]}; skipped by the sanity checks: {len(s["skipped"])}{skipped}

| action | {" | ".join(SPLITS)} |
| --- | {" | ".join("---" for _ in SPLITS)} |
{rows}
""")
    return "\n".join(out)


def _card_markdown(card: dict[str, Any]) -> str:
    rows = "\n".join(
        f"| {name} | {s['motions']} | {s['skeleton_configurations']} | {s['triplets']} | {s['captions']} | {s['unique_words']} | {s['frames']} |"
        for name, s in [*card["splits"].items(), ("all", card["all"])]
    )
    licences = "\n".join(f"- {name}: {s['licence']}" for name, s in card["sources"].items())
    return f"""# SkeleMotion dataset card

Built by `omniskel data build` from {len(card["sources"])} source(s). Licences (a model trained on this set
inherits every restriction listed):

{licences}

| split | motions | skeleton configurations | text-motion-skeleton triplets | captions | unique words | frames (20 fps) |
| --- | --- | --- | --- | --- | --- | --- |
{rows}

Paper (SkeleMotion-3D, §3.1): 14,616 motions, 29,233 skeleton configurations, 43,848 triplets, 44,970
captions, 5,371 unique words. Labelled sources get captions from their labels through the caption templates
(model/dataset/captions.yaml), so their vocabulary is the templates'.

- Clips read: {card["clips_read"]}; dropped as too short: {card["clips_dropped_too_short"]}; skipped by the sanity checks (NaN, a joint moving further than a leg in one frame, a bone drifting > 5 %): {card["clips_skipped"]}.
- Per motion: the source rig plus {card["config"]["skeletons_per_motion"]} random skeletons; mirroring: {card["config"]["mirror"]}.
- Splits: a source's own where it has them, else by clip: the SHA-256 of the clip name puts 2 in 20 clips in
  test, 1 in 20 in val, the rest in train (`split_by_clip`); a source with `split: train` is all train.
- Build time: {card["build_seconds"]} s; peak memory (ru_maxrss): {card["peak_memory_mb"]["main"]} MB main process,
  {card["peak_memory_mb"]["largest_worker"]} MB largest worker.

## Per source: motions per action and split (mirrored copies included)

{_source_sections(card)}"""
