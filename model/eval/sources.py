"""`omniskel eval sources` (issue 23 §2): a bundle per source and per action of a mixed dataset.

Clips: per source (a motion's "corpus") and action ("content"), the source's held-out `test` clips of that action
where it has any, else its `train` clips (a source with `split: train`, or an action a split by clip left wholly
in train): such rows are marked "train captions". Up to `clips_per_action` of them, drawn with the seed, each from
its first frame at its own length (at most the pipeline's one window).

Generations: every clip `seeds` times (one seed per clip and repeat, shared by its four conditions) from one of its
own captions and from one of its action's paraphrases (configs/eval/mix_paraphrases.yaml, in turn), each on a
skeleton preset (model/presets.json, in turn) and on one of the clip's random skeletons (the dataset's, as
model/eval/clips.py samples them).

Per source, for the real clips (on the corpus rig) and for each condition: R-precision in batches of up to 32 (the
protocol's, fewer when the source has fewer clips), FID against every real clip of the source's evaluated actions
and splits, bone error, jitter, skating and the floor contact. Per action: the share of motions the evaluator's
content head labels with the action, per condition and on the real clips (the evaluator's ceiling); actions the
head does not know are listed, not counted. With a baseline report (this command's JSON for another bundle, same
evaluator), the base corpus' actions get their accuracy deltas."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..bundle import CONFIG_DIR
from ..dataset.loader import SkeleMotion
from ..metrics import fid, r_precision
from ..pipeline import Pipeline
from ..skeleton import presets
from .bars import sources_bars
from .clips import Clip, crop
from .generation import EvalRequest, Generator, as_motions, pipeline_generator
from .judge import Judge
from .rows import Motions, floor_figures, physical
from .text_control import load_paraphrases

PARAPHRASES = CONFIG_DIR / "eval" / "mix_paraphrases.yaml"
BASE_SOURCE = "bandai"  # the current bundle's corpus: its actions are compared with a baseline, all others are new
REAL = "real clips"
TEXTS = ("own captions", "paraphrases")
SKELETONS = ("presets", "random skeletons")
CONDITIONS = tuple(f"{text}, {skeletons}" for text in TEXTS for skeletons in SKELETONS)
R_PRECISION_BATCH = 32  # the protocol's batch (model/eval/protocol.py)


@dataclass
class Group:
    """The clips of one source and action: motion indices into `split`."""

    source: str
    action: str
    split: str  # "test", or "train" where the source holds no test clip of the action
    motions: list[int]


def select_groups(datasets: dict[str, SkeleMotion], per_action: int, rng: np.random.Generator) -> list[Group]:
    """Up to `per_action` clips of every (source, action) of the `test` and `train` splits, test clips first."""
    members: dict[str, dict[tuple[str, str], list[int]]] = {split: {} for split in datasets}
    for split, ds in datasets.items():
        for m, motion in enumerate(ds.motions):
            members[split].setdefault((motion["corpus"], motion["content"]), []).append(m)
    groups = []
    for key in sorted(members["test"].keys() | members["train"].keys()):
        split = "test" if key in members["test"] else "train"
        chosen = rng.permutation(members[split][key])[:per_action]
        groups.append(Group(*key, split, [int(m) for m in chosen]))
    return groups


@dataclass
class Item:
    """One evaluated clip: its group, its split's dataset, its sequence on the corpus rig (the real clip) and its
    Clip for every repeat (caption and random skeleton drawn per repeat)."""

    group: Group
    ds: SkeleMotion
    rig_sequence: int
    clips: list[Clip]  # one per repeat


def make_items(groups: list[Group], datasets: dict[str, SkeleMotion], seeds: int, max_frames: int,
               rng: np.random.Generator) -> list[Item]:  # fmt: skip
    """Every group's clips, from frame 0 at their own length (at most max_frames); per repeat a caption and a random
    skeleton (one of the motion's sequences past the corpus rig's) are drawn. Clip.source is unused here."""
    items = []
    for group in groups:
        ds = datasets[group.split]
        for m in group.motions:
            seqs = [int(s) for s in ds.sequences_of[m]]
            frames = min(ds.motion_frames(m), max_frames)
            captions = ds.motions[m]["captions"]
            clips = [
                Clip(m, int(rng.choice(seqs[1:] or seqs)), seqs[0], 0, frames, captions[int(rng.integers(len(captions)))])
                for _ in range(seeds)
            ]  # fmt: skip
            items.append(Item(group, ds, seqs[0], clips))
    return items


def requests_for_conditions(items: list[Item], paraphrases: dict[str, list[str]], seeds: int,
                            rng: np.random.Generator) -> dict[str, list[EvalRequest]]:  # fmt: skip
    """{condition: requests}, repeat-major (repeat k's requests for every item, then k + 1). Item i in repeat k
    takes preset (i + k) mod P and paraphrase (i + k) mod its action's count."""
    preset_lengths = [skeleton.bone_lengths for skeleton in presets().values()]
    out: dict[str, list[EvalRequest]] = {condition: [] for condition in CONDITIONS}
    for k in range(seeds):
        for i, item in enumerate(items):
            clip, seed = item.clips[k], int(rng.integers(2**31))
            wordings = paraphrases[item.group.action]
            texts = {TEXTS[0]: clip.caption, TEXTS[1]: wordings[(i + k) % len(wordings)]}
            skeletons = {
                SKELETONS[0]: preset_lengths[(i + k) % len(preset_lengths)],
                SKELETONS[1]: item.ds.skeletons[item.ds.skeleton[clip.sequence]],
            }
            for text in TEXTS:
                for name in SKELETONS:
                    out[f"{text}, {name}"].append(EvalRequest(texts[text], skeletons[name], clip.frames, seed, clip))
    return out


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def source_row(motions: Motions, emb: torch.Tensor, texts: torch.Tensor, reference: torch.Tensor,
               order: np.ndarray, batch: int) -> dict[str, Any]:  # fmt: skip
    """One source row: motions (repeat-major, len(order) per repeat) embedded as emb (N, D) against their texts
    (N, D). R-precision per repeat over the source's clips in `order` (batches of `batch`), averaged; FID of all
    of them against `reference`; physical and floor figures."""
    n, top = len(order), [None, None, None]  # one clip: no R-precision
    if batch >= 2:
        tops = [r_precision(texts[k * n + order], emb[k * n + order], 3, batch) for k in range(len(emb) // n)]
        top = [float(v) for v in np.mean(tops, axis=0)]
    return {
        "top1": top[0],
        "top2": top[1],
        "top3": top[2],
        "fid": fid(reference, emb) if min(len(emb), len(reference)) >= 2 else None,
        **physical(motions),
        **floor_figures(motions),
    }


def eval_sources(bundle: str | Path | None, evaluator_dir: str | Path, data_dir: str | Path,
                 paraphrases: str | Path = PARAPHRASES, clips_per_action: int = 4, seeds: int = 1, seed: int = 0,
                 generator: Generator | None = None, threads: int | None = None,
                 baseline: dict[str, Any] | None = None) -> dict[str, Any]:  # fmt: skip
    """The report of the module docstring. `generator` replaces the bundle's pipeline (the tests' oracle)."""
    started = time.perf_counter()
    judge = Judge(evaluator_dir)
    datasets = {split: SkeleMotion(data_dir, split) for split in ("test", "train")}
    wordings, _ = load_paraphrases(paraphrases)
    model_id, max_frames = "custom generator", 196
    if generator is None:
        pipeline = Pipeline.from_bundle(bundle, threads=threads)
        generator, model_id, max_frames = pipeline_generator(pipeline), pipeline.model_id, pipeline.max_frames
    rng = np.random.default_rng(seed)
    groups = select_groups(datasets, clips_per_action, rng)
    missing = sorted({g.action for g in groups} - set(wordings))
    if missing:
        raise ValueError(f"{paraphrases}: no paraphrases for the dataset's actions {', '.join(missing)}")
    items = make_items(groups, datasets, seeds, max_frames, rng)
    requests = requests_for_conditions(items, wordings, seeds, rng)

    real = [crop(item.ds, item.rig_sequence, 0, item.clips[0].frames) for item in items]
    motions = {REAL: real}
    for condition, batch in requests.items():
        motions[condition] = as_motions(generator(batch), batch)
    embeddings = {condition: judge.embed(m) for condition, m in motions.items()}
    labels = {condition: judge.labels(emb) for condition, emb in embeddings.items()}
    texts = {REAL: judge.embed_texts([item.clips[0].caption for item in items])}
    texts |= {condition: judge.embed_texts([r.text for r in batch]) for condition, batch in requests.items()}

    report_sources = {}
    for source in sorted({g.source for g in groups}):
        index = np.array([i for i, item in enumerate(items) if item.group.source == source])
        evaluated = {(g.action, g.split) for g in groups if g.source == source}
        reference = judge.embed([
            crop(ds, int(ds.sequences_of[m][0]), 0, min(ds.motion_frames(m), max_frames))
            for split, ds in datasets.items() for m, x in enumerate(ds.motions)
            if x["corpus"] == source and (x["content"], split) in evaluated
        ])  # fmt: skip
        order = rng.permutation(len(index))
        batch = min(R_PRECISION_BATCH, len(index))
        rows = {}
        for condition, all_motions in motions.items():
            repeats = 1 if condition == REAL else seeds
            picked = np.concatenate([k * len(items) + index for k in range(repeats)])
            rows[condition] = source_row([all_motions[i] for i in picked], embeddings[condition][picked],
                                         texts[condition][picked], reference, order, batch)  # fmt: skip
        report_sources[source] = {"clips": len(index), "reference_clips": len(reference),
                                  "r_precision_batch": batch, "rows": rows}  # fmt: skip

    base_actions = {g.action for g in groups if g.source == BASE_SOURCE}
    actions: dict[str, dict[str, Any]] = {}
    for g in groups:
        index = [i for i, item in enumerate(items) if item.group is g]
        known = g.action in judge.contents
        accuracy = {}
        for condition, names in labels.items():
            repeats = 1 if condition == REAL else seeds
            hits = [names[k * len(items) + i] == g.action for k in range(repeats) for i in index]
            accuracy[condition] = _mean(hits) if known else None
        actions.setdefault(g.source, {})[g.action] = {
            "split": g.split,
            "train_captions": g.split == "train",
            "clips": len(index),
            "new": g.action not in base_actions,
            "known_to_evaluator": known,
            "accuracy": accuracy,
        }
    report: dict[str, Any] = {
        "kind": "sources",
        "model_id": model_id,
        "data": str(data_dir),
        "evaluator": judge.describe(),
        "paraphrases": str(paraphrases),
        "clips_per_action": clips_per_action,
        "seeds": seeds,
        "presets": list(presets()),
        "conditions": list(CONDITIONS),
        "sources": report_sources,
        "actions": actions,
        "skipped_unknown_actions": sorted(f"{g.source}/{g.action}" for g in groups if g.action not in judge.contents),
    }
    if baseline is not None:
        compare_with_baseline(report, baseline)
    report["wall_s"] = round(time.perf_counter() - started, 1)
    report["bars"] = sources_bars(report)
    return report


def compare_with_baseline(report: dict[str, Any], baseline: dict[str, Any]) -> None:
    """Adds "baseline_delta" {condition: accuracy − the baseline's} to every BASE_SOURCE action both reports
    measured, and report["baseline"] naming the baseline (its model and evaluator)."""
    old = baseline["actions"].get(BASE_SOURCE, {})
    for action, row in report["actions"].get(BASE_SOURCE, {}).items():
        if action not in old:
            continue
        before = old[action]["accuracy"]
        row["baseline_delta"] = {
            c: v - before[c] for c, v in row["accuracy"].items() if v is not None and before.get(c) is not None
        }
    report["baseline"] = {"model_id": baseline["model_id"], "evaluator": baseline["evaluator"]["directory"]}


def load_baseline(path: str | Path | None) -> dict[str, Any] | None:
    return None if path is None else json.loads(Path(path).read_text())
