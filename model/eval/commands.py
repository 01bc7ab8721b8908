"""`omniskel eval t2m`, `omniskel eval vae`, `omniskel eval timeline`, `omniskel eval feet` and `omniskel eval
sources` (wired in omniskel/cli.py): arguments, then one report per split (timeline, feet and sources reports have
none)."""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from ..bundle import DEFAULT_BUNDLE
from ..dataset.build import SPLITS
from ..dataset.loader import SkeleMotion
from ..evaluator import DEFAULT_EVALUATOR
from ..pipeline import Pipeline
from ..restoration import RestorationOptions
from .feet import eval_feet
from .generation import generate_in_batches, pipeline_generator
from .judge import Judge
from .protocol import FULL, QUICK, Protocol
from .reconstruction import eval_vae
from .report import render_markdown, write_report
from .sources import PARAPHRASES as MIX_PARAPHRASES
from .sources import eval_sources, load_baseline
from .text_control import PARAPHRASES
from .text_to_motion import eval_t2m
from .timeline import TIMELINES, eval_timelines, load_timelines


def _common_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR),
                        help="trained evaluator directory (the committed models/evaluator measures every table)")  # fmt: skip
    parser.add_argument("--data", default="data/skelemotion", help="built dataset directory (`omniskel data build`)")
    parser.add_argument("--split", nargs="+", default=["test", "test1"], choices=SPLITS,
                        help="splits to evaluate, one report each")  # fmt: skip
    parser.add_argument("--out", required=True, help="directory for eval_<kind>_<split>.{md,json}")
    parser.add_argument("--quick", action="store_true", help="reduced protocol (2 repeats, 2 batches)")
    parser.add_argument("--repeats", type=int, default=None, help="override the protocol's repeat count")
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of every random choice (repeat r samples its clips with [seed, r])"
    )
    parser.add_argument("--threads", type=int, default=None, help="CPU threads (default: torch's)")
    parser.add_argument("--paraphrases", default=str(PARAPHRASES),
                        help="prompts and skeletons: the text-control check of t2m, the token check of vae")  # fmt: skip
    parser.add_argument("--rotation-weight", type=float, default=None,
                        help="share of rotation-based bone directions on every bone (default: the served "
                             "restoration's, 1 on the torso and girdle bones)")  # fmt: skip


def add_t2m_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bundle", default=str(DEFAULT_BUNDLE), help="model bundle directory")
    _common_arguments(parser)
    parser.add_argument("--mm-samples", type=int, default=None, help="override generations per multimodality text")
    parser.add_argument("--no-foot-pinning", action="store_true", help="generate without the served foot pinning")


def add_vae_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="SR-VAE directory or a bundle (its vae/ is used)")
    parser.add_argument("--ablation", action="append", default=[], metavar="NAME=DIR",
                        help="an ablation checkpoint to add as rows; repeatable")  # fmt: skip
    _common_arguments(parser)


def _restoration(args: argparse.Namespace) -> RestorationOptions:
    """The served restoration, with --rotation-weight on every bone and --no-foot-pinning where given."""
    given = {} if args.rotation_weight is None else {"rotation_weight": args.rotation_weight}
    return RestorationOptions(foot_pinning=not getattr(args, "no_foot_pinning", False), **given)


def _protocol(args: argparse.Namespace) -> Protocol:
    protocol = QUICK if args.quick else FULL
    if args.repeats:
        protocol = replace(protocol, repeats=args.repeats)
    if getattr(args, "mm_samples", None):
        protocol = replace(protocol, mm_samples=args.mm_samples, mm_pairs=min(protocol.mm_pairs, args.mm_samples))
    return protocol


def _finish(report: dict[str, Any], out: str) -> None:
    json_path, md_path = write_report(report, out)
    print(render_markdown(report))
    print(f"wrote {json_path} and {md_path}")


def run_t2m(args: argparse.Namespace) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    for i, split in enumerate(args.split):
        report = eval_t2m(args.bundle, args.evaluator, args.data, split, protocol=_protocol(args),
                          paraphrases=args.paraphrases if i == 0 else None, seed=args.seed, threads=args.threads,
                          restoration=_restoration(args))  # fmt: skip
        _finish(report, args.out)
    return 0


def run_vae(args: argparse.Namespace) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    ablations = {}
    for item in args.ablation:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise SystemExit(f"--ablation: expected NAME=DIR, got {item!r}")
        ablations[name] = path
    for split in args.split:
        report = eval_vae(args.checkpoint, args.evaluator, args.data, split, protocol=_protocol(args),
                          ablations=ablations, paraphrases=args.paraphrases, seed=args.seed,
                          restoration=_restoration(args))  # fmt: skip
        _finish(report, args.out)
    return 0


def add_timeline_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bundle", default=str(DEFAULT_BUNDLE), help="model bundle directory")
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR),
                        help="trained evaluator directory, for the segment recognition")  # fmt: skip
    parser.add_argument("--timelines", default=str(TIMELINES), help="prompt set: the timelines to generate")
    parser.add_argument(
        "--seeds", type=int, default=3, help="generations of each timeline, with seeds drawn from --seed"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the seed draw")
    parser.add_argument("--batch-size", type=int, default=16, help="requests per Pipeline.generate batch")
    parser.add_argument("--out", required=True, help="directory for eval_timeline.{md,json}")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads (default: torch's)")


def run_timeline(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    pipeline = Pipeline.from_bundle(args.bundle, threads=args.threads)
    judge = Judge(args.evaluator)
    seeds = [int(s) for s in np.random.default_rng(args.seed).integers(2**31, size=args.seeds)]
    report = eval_timelines(lambda requests: generate_in_batches(pipeline, requests, args.batch_size), judge,
                            load_timelines(args.timelines), seeds)  # fmt: skip
    report = {"kind": "timeline", "model_id": pipeline.model_id, "timelines": args.timelines,
              "evaluator": judge.describe(), **report, "wall_s": round(time.perf_counter() - started, 1)}  # fmt: skip
    _finish(report, args.out)
    return 0


def add_feet_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bundle", default=str(DEFAULT_BUNDLE), help="model bundle directory")
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR),
                        help="trained evaluator directory, for the action accuracy of the generated clips")  # fmt: skip
    parser.add_argument("--data", default="data/skelemotion",
                        help="built dataset: its real walks and runs, and its skeleton table for the random skeletons")  # fmt: skip
    parser.add_argument("--split", default="test", choices=SPLITS, help="split of --data read")
    parser.add_argument("--seeds", type=int, default=4, help="generations of each prompt on each skeleton")
    parser.add_argument("--seed", type=int, default=0, help="seed of the seed draw and of the random skeletons")
    parser.add_argument("--random-skeletons", type=int, default=3,
                        help="skeletons drawn from the split's table, besides every preset")  # fmt: skip
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds of every clip (default: the length estimator's pick, as served)")  # fmt: skip
    parser.add_argument("--batch-size", type=int, default=16, help="requests per Pipeline.generate batch")
    parser.add_argument("--no-foot-pinning", action="store_true", help="generate without the served foot pinning")
    parser.add_argument("--captions", type=int, default=0,
                        help="also generate this many of the split's motions whose action the evaluator knows, from "
                             "their captions at their own lengths and skeletons: skating, jitter and action accuracy "
                             "over all actions beside the same real clips")  # fmt: skip
    parser.add_argument("--captions-corpus", default=None,
                        help="draw the --captions motions from this corpus only (default: every corpus)")  # fmt: skip
    parser.add_argument("--out", required=True, help="directory for eval_feet.{md,json}")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads (default: torch's)")


def run_feet(args: argparse.Namespace) -> int:
    started = time.perf_counter()
    pipeline = Pipeline.from_bundle(args.bundle, threads=args.threads,
                                    restoration=RestorationOptions(foot_pinning=not args.no_foot_pinning))  # fmt: skip
    judge = Judge(args.evaluator)
    seeds = [int(s) for s in np.random.default_rng(args.seed).integers(2**31, size=args.seeds)]
    report = eval_feet(pipeline_generator(pipeline, args.batch_size), judge, SkeleMotion(args.data, args.split),
                       seeds, args.random_skeletons, args.seed, args.duration, args.captions, args.captions_corpus,
                       pipeline.max_frames)  # fmt: skip
    report = {"kind": "feet", "model_id": pipeline.model_id, "data": args.data, "real_split": args.split,
              "foot_pinning": not args.no_foot_pinning, "evaluator": judge.describe(), **report,
              "wall_s": round(time.perf_counter() - started, 1)}  # fmt: skip
    _finish(report, args.out)
    return 0


def add_sources_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--bundle", default=str(DEFAULT_BUNDLE), help="model bundle directory")
    parser.add_argument("--evaluator", default=str(DEFAULT_EVALUATOR),
                        help="trained evaluator directory; actions its content head does not know are listed, "
                             "not counted")  # fmt: skip
    parser.add_argument("--data", required=True, help="built dataset of several sources (`omniskel data build`)")
    parser.add_argument("--paraphrases", default=str(MIX_PARAPHRASES),
                        help="prompts of our own for every action of the dataset")  # fmt: skip
    parser.add_argument("--clips-per-action", type=int, default=8,
                        help="clips evaluated per source and action (fewer where it has fewer)")  # fmt: skip
    parser.add_argument("--seeds", type=int, default=2, help="generations of each clip per condition")
    parser.add_argument("--seed", type=int, default=0, help="seed of the clip, caption, skeleton and seed draws")
    parser.add_argument("--baseline", default=None,
                        help="eval_sources.json of another bundle (same evaluator): per-action accuracy deltas of "
                             "the Bandai actions (the current bundle's), and a bar on any loss over 0.05")  # fmt: skip
    parser.add_argument("--out", required=True, help="directory for eval_sources.{md,json}")
    parser.add_argument("--threads", type=int, default=None, help="CPU threads (default: torch's)")


def run_sources(args: argparse.Namespace) -> int:
    if args.threads:
        torch.set_num_threads(args.threads)
    report = eval_sources(args.bundle, args.evaluator, args.data, paraphrases=args.paraphrases,
                          clips_per_action=args.clips_per_action, seeds=args.seeds, seed=args.seed,
                          threads=args.threads, baseline=load_baseline(args.baseline))  # fmt: skip
    _finish(report, args.out)
    return 0
