"""Feet on the floor (issue 23 §2): how generated walks and runs meet the floor, beside the corpus' real ones.

Each action of ACTIONS has prompts the bundled model knows; each prompt is generated with every seed on every
preset of model/presets.json and on a few skeletons drawn from the data split's skeleton table (the "random"
setting of model/eval), at the length estimator's duration unless one is given (as served). Every clip is
measured by `metrics.floor_contact` (stance height, share of stance on the floor, depth under it, the less
planted foot's share), the skating ratio, jitter and the skeleton error; a figure is summarised over clips as its
mean and its worst. The real clips of the same actions (motions.json "content" among the action's contents), on
their source rigs, give the scale, one row per corpus. The evaluator's content head labels every generated clip,
so a restoration that puts the feet down by stopping the walk shows as a drop in action accuracy.

With `captions`, a broad sample beside them (`eval_captions`): that many of the split's motions whose action the
evaluator knows, each generated from one of its captions at its own length on one of its skeletons (as `eval
t2m` samples clips), measured by the same figures and labelled, beside the same real clips; issue 23's skating bar
and the jitter bar (1.2 × real) are over all actions, so a feet step that helps walks and runs but jerks or skates
the rest shows there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from ..dataset.loader import SkeleMotion
from ..metrics import floor_contact, foot_skating_ratio, jitter, skeleton_error_mm
from ..pipeline import FPS
from ..request import DURATION_RANGE_S
from ..skeleton import Skeleton, presets
from .bars import feet_bars
from .generation import EvalRequest, Generator, as_motions
from .judge import Judge

# action (the evaluator's label) → prompts to generate, and the corpus contents that count as its real clips
ACTIONS = {
    "walk": {"prompts": ("a person walks forward", "an elderly person walks slowly"), "contents": ("walk",)},
    "run": {"prompts": ("a person runs forward", "a person jogs ahead"), "contents": ("run", "jog")},
}
# figure → which end is worse: the worst clip's figure is the max or the min over clips
WORST = {"stance_height_p95": max, "stance_on_floor": min, "below_floor": max, "planted_share": min,
         "skating_ratio": max, "jitter": max, "skeleton_error_mm": max}  # fmt: skip


def clip_figures(positions: np.ndarray | torch.Tensor, lengths: np.ndarray | torch.Tensor) -> dict[str, float]:
    """The figures of WORST for one clip: positions (T, 22, 3) metres at 20 fps, bone lengths (22,)."""
    p = torch.as_tensor(np.asarray(positions), dtype=torch.float64)
    figures = {name: float(value) + 0.0 for name, value in floor_contact(p).items()}  # + 0.0: no −0.0 depth
    figures["skating_ratio"] = float(foot_skating_ratio(p))
    figures["jitter"] = float(jitter(p))
    figures["skeleton_error_mm"] = float(skeleton_error_mm(p, torch.as_tensor(np.asarray(lengths))))
    return figures


def summarise_clips(figures: Sequence[dict[str, float]]) -> dict[str, Any]:
    """{figure: {"mean", "worst"}} over clips, plus "clips" and "no_stance" (clips whose feet never stood still:
    their stance figures are NaN and left out of the mean and the worst)."""
    out: dict[str, Any] = {"clips": len(figures)}
    for name, worst in WORST.items():
        values = [f[name] for f in figures if not math.isnan(f[name])]
        out[name] = {"mean": float(np.mean(values)), "worst": float(worst(values))} if values else None
    out["no_stance"] = sum(math.isnan(f["stance_height_p95"]) for f in figures)
    return out


def feet_skeletons(ds: SkeleMotion, count: int, rng: np.random.Generator) -> dict[str, Skeleton]:
    """Every preset, then `count` skeletons drawn without replacement from the split's skeleton table."""
    drawn = rng.choice(len(ds.skeletons), size=min(count, len(ds.skeletons)), replace=False)
    return {**presets(), **{f"random-{i}": Skeleton.from_lengths(ds.skeletons[i], f"random-{i}") for i in drawn}}


def real_clips(ds: SkeleMotion, contents: Sequence[str]) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """corpus → (positions, bone lengths) of every motion whose content is one of `contents` (or starts with one
    and a dash: "jog-left-circle" is a jog), on its source rig (the motion's first sequence)."""
    out: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for m, motion in enumerate(ds.motions):
        content = motion["content"]
        if any(content == c or content.startswith(c + "-") for c in contents):
            out.setdefault(motion.get("corpus", "corpus"), []).append(ds.sequence(int(ds.sequences_of[m][0])))
    return out


def caption_requests(
    ds: SkeleMotion,
    count: int,
    contents: Sequence[str],
    rng: np.random.Generator,
    corpus: str | None = None,
    max_frames: int = 196,
) -> list[tuple[str, EvalRequest, int]]:
    """`count` motions of the split (without replacement) whose content is one of `contents` (and of `corpus`, if
    given), each as (its content, a request: one of its captions, the bone lengths of one of its sequences, its
    frames rounded down to a multiple of 4 and at most `max_frames`, a drawn seed; that sequence). Motions
    shorter than the shortest request once rounded (a 0.5 s HDM05 hop is 8 frames) are left out."""
    shortest = math.ceil(DURATION_RANGE_S.low * FPS)  # frames
    known = [m for m, motion in enumerate(ds.motions)
             if motion["content"] in contents and corpus in (None, motion.get("corpus"))
             and ds.motion_frames(m) // 4 * 4 >= shortest]  # fmt: skip
    out = []
    for m in rng.choice(known, size=min(count, len(known)), replace=False):
        sequence = int(rng.choice(ds.sequences_of[int(m)]))
        frames = min(ds.motion_frames(int(m)) // 4 * 4, max_frames // 4 * 4)
        captions = ds.motions[int(m)]["captions"]
        request = EvalRequest(captions[int(rng.integers(len(captions)))], ds.skeletons[ds.skeleton[sequence]], frames,
                              int(rng.integers(2**31)))  # fmt: skip
        out.append((ds.motions[int(m)]["content"], request, sequence))
    return out


def eval_captions(generate: Generator, judge: Judge, ds: SkeleMotion, count: int, seed: int = 0,
                  corpus: str | None = None, max_frames: int = 196) -> dict[str, Any]:  # fmt: skip
    """The broad sample of `caption_requests` generated, measured and labelled, beside its real clips (the same
    sequences and frames). Returns {"corpus", "generated": summary with "accuracy", "real": summary}."""
    cases = caption_requests(ds, count, judge.contents, np.random.default_rng(seed), corpus, max_frames)
    requests = [request for _, request, _ in cases]
    motions = as_motions(generate(requests), requests)
    labels = judge.classify(motions)
    generated = summarise_clips([clip_figures(p, lengths) for p, lengths in motions])
    generated["accuracy"] = float(np.mean([label == content for (content, _, _), label in zip(cases, labels)]))
    real = [ds.sequence(sequence) for _, _, sequence in cases]
    real = summarise_clips([clip_figures(p[: r.frames], lengths) for (p, lengths), (_, r, _) in zip(real, cases)])
    return {"corpus": corpus, "generated": generated, "real": real}


def eval_feet(generate: Generator, judge: Judge | None, ds: SkeleMotion, seeds: Sequence[int], random_skeletons: int = 3,
              seed: int = 0, duration_s: float | None = None, captions: int = 0, captions_corpus: str | None = None,
              max_frames: int = 196) -> dict[str, Any]:  # fmt: skip
    """Every action's prompts × seeds × skeletons generated in one list of requests, measured and labelled (with
    a judge), and the split's real clips of the actions; with `captions` (and a judge), `eval_captions` beside
    them. Returns {"skeletons", "seeds", "actions": {action: {"generated": summary with "accuracy", "real":
    {corpus: summary}}}, "clips": per generated clip, ["captions",] "bars"}."""
    skeletons = feet_skeletons(ds, random_skeletons, np.random.default_rng(seed))
    frames = None if duration_s is None else round(duration_s * FPS)
    cases = [(action, prompt, name, s) for action, spec in ACTIONS.items() for prompt in spec["prompts"]
             for name in skeletons for s in seeds]  # fmt: skip
    requests = [EvalRequest(prompt, skeletons[name].bone_lengths, frames, s) for _, prompt, name, s in cases]
    motions = as_motions(generate(requests), requests)
    labels = judge.classify(motions) if judge is not None else [None] * len(motions)
    clips = [{"action": action, "prompt": prompt, "skeleton": name, "seed": s, "frames": len(p), "label": label,
              **clip_figures(p, lengths)}
             for (action, prompt, name, s), (p, lengths), label in zip(cases, motions, labels)]  # fmt: skip
    actions = {}
    for action, spec in ACTIONS.items():
        own = [c for c in clips if c["action"] == action]
        generated = summarise_clips(own)
        if judge is not None and action in judge.contents:
            generated["accuracy"] = float(np.mean([c["label"] == action for c in own]))
        real = {corpus: summarise_clips([clip_figures(p, lengths) for p, lengths in pairs])
                for corpus, pairs in real_clips(ds, spec["contents"]).items()}  # fmt: skip
        actions[action] = {"generated": generated, "real": real}
    report = {"skeletons": list(skeletons), "seeds": list(seeds), "duration_s": duration_s, "actions": actions,
              "clips": clips}  # fmt: skip
    if captions and judge is not None:
        report["captions"] = eval_captions(generate, judge, ds, captions, seed, captions_corpus, max_frames)
    report["bars"] = feet_bars(report)
    return report
