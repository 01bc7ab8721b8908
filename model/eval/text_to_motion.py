"""Table 2 analogue: text-to-motion from the split's captions, on the canonical rig and on the split's own
skeletons. Real-motion reference rows (split vs train) give every number a scale; the text-control check
(model/eval/text_control.py) follows when a paraphrase file is given."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..dataset.loader import SkeleMotion
from ..pipeline import Pipeline
from ..restoration import RestorationOptions
from .bars import t2m_bars
from .clips import crop, sample_clips
from .generation import Generator, as_motions, pipeline_generator, requests_for
from .judge import Judge
from .protocol import FULL, QUICK, Protocol, summarise
from .report import describe_rotation_weight
from .rows import Repeat, metric_row
from .style import StyleReader
from .text_control import FIXED_DURATION_S, PARAPHRASES, load_paraphrases, text_control


def t2m_repeat(generate: Generator, judge: Judge, ds: SkeleMotion, train_emb: torch.Tensor, protocol: Protocol,
               rng: np.random.Generator, setting: str, max_frames: int,
               styles: StyleReader) -> dict[str, dict[str, float]]:  # fmt: skip
    """The real and the generated row of one repeat: generated clips share the real clips' captions, skeletons
    and lengths; FID of the real row is against the train split, of the generated row against the real clips."""
    batches = sample_clips(ds, protocol, rng, setting, max_frames=max_frames)
    clips = [c for b in batches for c in b]
    requests = requests_for(clips, ds, rng)
    real = [crop(ds, c.sequence, c.start, c.frames) for c in clips]
    generated = as_motions(generate(requests), requests)
    repeat = Repeat(clips, judge.embed_texts([c.caption for c in clips]), protocol, styles)
    real_emb, gen_emb = judge.embed(real), judge.embed(generated)
    # multimodality: the texts of the first batches, mm_samples generations each with fresh seeds
    mm_clips = [c for b in batches[: protocol.mm_batches] for c in b]
    mm_requests = [r for _ in range(protocol.mm_samples) for r in requests_for(mm_clips, ds, rng)]
    mm_emb = judge.embed(as_motions(generate(mm_requests), mm_requests)).view(protocol.mm_samples, len(mm_clips), -1)
    seed = int(rng.integers(2**31))
    return {
        "real": metric_row(repeat, real, real_emb, train_emb, pair_seed=seed),
        "generated": metric_row(repeat, generated, gen_emb, real_emb, pair_seed=seed, mm_emb=mm_emb.transpose(0, 1)),
    }


def eval_t2m(bundle: str | Path | None, evaluator_dir: str | Path, data_dir: str | Path, split: str = "test",
             quick: bool = False, protocol: Protocol | None = None, paraphrases: str | Path | None = PARAPHRASES,
             seed: int = 0, generator: Generator | None = None, threads: int | None = None,
             restoration: RestorationOptions | None = None) -> dict[str, Any]:  # fmt: skip
    """Table 2 analogue on `split` (module docstring), plus the text-control check when `paraphrases` is given.
    `generator` replaces the bundle's pipeline (tests use an oracle that returns the real motions);
    `restoration` replaces the served restoration's options (model/restoration.py; None: the served defaults), e.g.
    without foot pinning."""
    restoration = restoration or RestorationOptions()
    started = time.perf_counter()
    judge = Judge(evaluator_dir)
    ds = SkeleMotion(data_dir, split)
    protocol = (protocol or (QUICK if quick else FULL)).fitted(len(ds))
    model_id, max_frames = "custom generator", 196
    if generator is None:
        pipeline = Pipeline.from_bundle(bundle, threads=threads, restoration=restoration)
        generator, model_id, max_frames = pipeline_generator(pipeline), pipeline.model_id, pipeline.max_frames
    train_emb = judge.embed_split(data_dir, "train")
    styles = StyleReader(judge, ds)
    settings = {}
    for setting in ("canonical", "random"):
        per_repeat: dict[str, list[dict[str, float]]] = {"real": [], "generated": []}
        for r in range(protocol.repeats):
            scores = t2m_repeat(generator, judge, ds, train_emb, protocol, np.random.default_rng([seed, r]), setting,
                                max_frames, styles)  # fmt: skip
            for row, values in scores.items():
                per_repeat[row].append(values)
        settings[setting] = {
            f"real {split} (reference, FID vs train)": summarise(per_repeat["real"]),
            f"OmniSkel ({model_id}{'' if restoration.foot_pinning else ', no foot pinning'})": summarise(
                per_repeat["generated"]
            ),
        }
    report: dict[str, Any] = {
        "kind": "t2m",
        "split": split,
        "motions": len(ds),
        "model_id": model_id,
        "foot_pinning": restoration.foot_pinning,
        "rotation_weight": describe_rotation_weight(restoration),
        "evaluator": judge.describe(),
        "protocol": asdict(protocol),
        "settings": settings,
    }
    if paraphrases is not None:
        actions, skeletons = load_paraphrases(paraphrases)
        report["text_control"] = text_control(generator, judge, actions, skeletons, protocol.prompt_seeds, seed)
        report["text_control_fixed_duration"] = text_control(generator, judge, actions, skeletons,
                                                             protocol.prompt_seeds, seed, duration_s=FIXED_DURATION_S)  # fmt: skip
    report["wall_s"] = round(time.perf_counter() - started, 1)
    report["bars"] = t2m_bars(report)
    return report
