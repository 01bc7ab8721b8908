"""Text control: paraphrased prompts of our own (configs/eval/paraphrases.yaml) on several skeletons.

The evaluator's content head must recognise the asked action. Durations come from the bundle's length
estimator, as the service picks them when a request gives none; a second run at a fixed `FIXED_DURATION_S`
(below the 10th percentile of the corpus' walk and wave clips) shows how far the action survives an untypical
length."""

from __future__ import annotations

from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..bundle import CONFIG_DIR
from ..pipeline import FPS
from ..skeleton import Skeleton, resolve_skeleton
from .generation import EvalRequest, Generator, as_motions
from .judge import Judge
from .rows import physical

PARAPHRASES = CONFIG_DIR / "eval" / "paraphrases.yaml"
FIXED_DURATION_S = 4.0  # the second run: every prompt at this length


def load_paraphrases(path: str | Path) -> tuple[dict[str, list[str]], dict[str, Skeleton]]:
    """(action → prompts, name → skeleton) from a paraphrase file (configs/eval/paraphrases.yaml)."""
    raw = yaml.safe_load(Path(path).read_text()) or {}
    actions = {str(k): [str(p) for p in v] for k, v in (raw.get("actions") or {}).items()}
    specs = raw.get("skeletons") or {"default": {"preset": "default"}}
    skeletons = {str(name): replace(resolve_skeleton(spec), name=str(name)) for name, spec in specs.items()}
    if not actions:
        raise ValueError(f"{path}: no `actions` with prompts")
    return actions, skeletons


def text_control(generate: Generator, judge: Judge, actions: dict[str, list[str]], skeletons: dict[str, Skeleton],
                 seeds: int = 3, seed: int = 0, duration_s: float | None = None) -> dict[str, Any]:  # fmt: skip
    """Accuracy of the evaluator's action classifier on motions generated from paraphrased prompts, per
    skeleton and per action, and how often one (prompt, seed) keeps its classified action on every skeleton.
    Actions the evaluator does not know are skipped (listed). duration_s None: the length estimator's pick
    (text and seed decide it, so every skeleton gets the same); a number: that length for every prompt."""
    known = {a: p for a, p in actions.items() if a in judge.contents}
    rng = np.random.default_rng(seed)
    cases = [(a, p, int(rng.integers(2**31))) for a, prompts in known.items() for p in prompts for _ in range(seeds)]
    frames = None if duration_s is None else round(duration_s * FPS)
    per_skeleton, by_action, predictions, durations = {}, {}, {}, []
    for name, skel in skeletons.items():
        requests = [EvalRequest(p, skel.bone_lengths, frames, s) for _, p, s in cases]
        motions = as_motions(generate(requests), requests)
        durations += [len(m[0]) / FPS for m in motions]
        labels = judge.classify(motions)
        hits = [label == a for label, (a, _, _) in zip(labels, cases)]
        per_skeleton[name] = {
            "accuracy": float(np.mean(hits)),
            "skeleton_error_mm": physical(motions)["skeleton_error_mm"],
        }
        by_action[name] = {a: float(np.mean([h for h, c in zip(hits, cases) if c[0] == a])) for a in known}
        predictions[name] = labels
    names = list(skeletons)
    consistent = np.mean([len({predictions[n][i] for n in names}) == 1 for i in range(len(cases))])
    per_prompt: dict[tuple[str, str], Counter[str]] = {}  # (action, prompt) → labels over seeds and skeletons
    for i, (a, p, _) in enumerate(cases):
        per_prompt.setdefault((a, p), Counter()).update(predictions[n][i] for n in names)
    return {
        "prompts": sum(len(p) for p in known.values()),
        "generations_per_prompt_and_skeleton": seeds,
        "duration_s": duration_s if duration_s is not None else "length estimator",
        "mean_duration_s": float(np.mean(durations)),
        "skipped_unknown_actions": sorted(set(actions) - set(known)),
        "per_skeleton": per_skeleton,
        "per_action": by_action,
        "same_action_on_all_skeletons": float(consistent),
        "per_prompt": [
            {
                "action": a,
                "prompt": p,
                "accuracy": labels[a] / labels.total(),
                "classified_as": dict(labels.most_common()),
            }
            for (a, p), labels in per_prompt.items()
        ],
    }
