"""`omniskel` command line: one entry point, a subcommand per job (data, train, generate, rig, serve, eval, bench).

The CLI only parses arguments and prints; each job lives in its module and is named in COMMANDS below, which
is imported only when that command runs, so `omniskel --help` stays instant."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import typing
from collections.abc import Callable
from typing import Any

# (command path, help, what it needs before it can run, module, function adding arguments, function running the job)
COMMANDS: list[tuple[tuple[str, ...], str, str, str, str, str]] = [
    (("data", "build"), "corpora → SkeleMotion arrays (cached)", "the corpus config's sources (default: the Bandai tarball, ../shared/data/bandai), or --source KIND=DIR", "omniskel.cli", "_data_build_args", "_data_build"),
    (("train", "vae"), "train the SR-VAE (torchrun-ready)", "a built dataset (`omniskel data build`)", "omniskel.model.train.vae", "add_train_arguments", "run_train"),
    (("train", "tokens"), "tokenise the dataset with the frozen SR-VAE encoder", "a built dataset and a trained SR-VAE (`train vae`)", "omniskel.model.train.tokens", "add_arguments", "run"),
    (("train", "mask"), "train the masked transformer", "`train tokens` output", "omniskel.cli", "_t2m_args", "_train_mask"),
    (("train", "res"), "train the residual transformer", "`train tokens` output", "omniskel.cli", "_t2m_args", "_train_res"),
    (("train", "length"), "train the length estimator", "`train tokens` output", "omniskel.cli", "_t2m_args", "_train_length"),
    (("train", "evaluator"), "train the project's text-motion evaluator", "a built dataset (`omniskel data build`)", "omniskel.model.train.evaluator", "add_train_arguments", "run_train"),
    (("train", "all"), "the whole run: data build, every training stage, bundle build (resumable)", "a corpus config and its sources (--corpus, --data) or --source KIND=DIR", "omniskel.model.train.chain", "add_arguments", "run"),
    (("bundle", "build"), "assemble a model bundle from trained parts", "trained SR-VAE, mask, res and length checkpoints (`train ...`)", "omniskel.model.train.t2m", "add_bundle_arguments", "run_bundle"),
    (("bundle", "vocabulary"), "add what a bundle was trained on (actions, styles, its captions' text embeddings, the out-of-vocabulary threshold)", "a bundle and the built dataset it was trained on (`omniskel data build`)", "omniskel.model.vocabulary", "add_bundle_arguments", "run_bundle"),
    (("bundle", "random"), "a random-init bundle of a config size (tests, benchmarks)", "nothing", "omniskel.model.bundle", "add_random_arguments", "run_random"),
    (("generate",), "text + skeleton → motion file", "a model bundle (the bundled models/default, or --bundle)", "omniskel.model.generate_command", "add_arguments", "run"),
    (("rig", "inspect"), "how a rig file (BVH, glTF/VRM, USD) maps onto the canonical joints", "nothing", "omniskel.model.rig.command", "add_arguments", "run"),
    (("serve",), "REST + gRPC service on one batching engine", "a model bundle (the bundled models/default, --bundle or OMNISKEL_BUNDLE)", "omniskel.cli", "_serve_args", "_serve"),
    (("eval", "vae"), "Table 1 analogue: SR-VAE cross-skeleton reconstruction", "a built dataset (`omniskel data build --out data/skelemotion`, about 45 s) and a trained SR-VAE or a bundle (its vae/)", "omniskel.model.eval.commands", "add_vae_arguments", "run_vae"),
    (("eval", "t2m"), "Table 2 analogue: text-to-motion on canonical and random skeletons", "a built dataset (`omniskel data build --out data/skelemotion`, about 45 s) and a model bundle", "omniskel.model.eval.commands", "add_t2m_arguments", "run_t2m"),
    (("eval", "vocabulary"), "how often a bundle flags unknown-action prompts and paraphrases of known ones as out of vocabulary", "a bundle with a vocabulary (`omniskel bundle vocabulary`)", "omniskel.model.vocabulary", "add_eval_arguments", "run_eval"),
    (("eval", "timeline"), "timelines, loops and in-place clips: transition pops, exact bones, segment recognition, loop seams, root travel (issue 26)", "a model bundle and the trained evaluator (no dataset)", "omniskel.model.eval.commands", "add_timeline_arguments", "run_timeline"),
    (("eval", "feet"), "feet on the floor: stance height, depth under the floor, planted share, skating of generated walks and runs beside the real ones (issue 23)", "a model bundle, the trained evaluator and a built dataset (`omniskel data build`)", "omniskel.model.eval.commands", "add_feet_arguments", "run_feet"),
    (("eval", "sources"), "a bundle per source and per action of a mixed dataset: R-precision, FID, action accuracy from captions and paraphrases on presets and random skeletons, skating, jitter, feet (issue 23)", "a built dataset of several sources (`omniskel data build --config configs/data/mix.yaml`), a model bundle and the trained evaluator", "omniskel.model.eval.commands", "add_sources_arguments", "run_sources"),
    (("bench", "mro"), "Motion Restoration Optimizer timing", "nothing", "omniskel.cli", "_bench_mro_args", "_bench_mro"),
    (("bench", "pipeline"), "per-stage generation timing and throughput", "nothing (random bundles unless --bundle)", "omniskel.bench.pipeline", "add_arguments", "run"),
    (("bench", "export"), "file writing time per format", "nothing", "omniskel.cli", "_bench_export_args", "_bench_export"),
    (("bench", "serve"), "load generator against the service", "nothing (a tiny random bundle unless --bundle or --url)", "omniskel.cli", "_bench_serve_args", "_bench_serve"),
    (("bench", "gpu"), "pipeline, service and training figures of a GPU in one JSON (make bench-gpu)", "nothing (builds no dataset; `make bench-gpu` does)", "omniskel.bench.gpu", "add_arguments", "run"),
]  # fmt: skip


class HelpFormatter(argparse.HelpFormatter):
    """Every flag's help ends with its default, unless the default is None (the help says what omitting it
    means)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        help_text = action.help or ""
        if action.default not in (None, argparse.SUPPRESS) and action.option_strings and "%(default)" not in help_text:
            help_text += " (default: %(default)s)"
        return help_text


def _print(result: Any) -> int:
    print(json.dumps(result, indent=2, default=str))
    return 0


def _data_build_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--config",
        default="configs/data/bandai.yaml",
        help="corpus config: its sources and build settings (configs/data/mix.yaml lists five corpora)",
    )
    p.add_argument("--source", action="append", metavar="KIND=DIR",
                   help="a source instead of the config's, repeatable: KIND is a reader (asf_amc, bandai, bvh, "
                        "deepmimic, humanml3d, poselib), DIR its folder (bandai: its tarball); each gets its "
                        "default reader, mapping by names, its own captions (else labels from file or folder "
                        "names) and weight 1. A bare PATH is the one-source config's tarball")  # fmt: skip
    p.add_argument("--out", default="data/skelemotion", help="dataset directory to write")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _data_build(args: argparse.Namespace) -> int:
    from omniskel.model.dataset.build import build_dataset
    from omniskel.model.dataset.readers import SourceError

    try:
        card = build_dataset(args.config, args.out, sources=args.source, progress=not args.quiet)
    except (SourceError, ValueError) as e:  # one line: the file (or source) and what is wrong
        raise SystemExit(f"data build: {e}") from None
    return _print({"out": args.out, **card["all"], "build_seconds": card["build_seconds"]})


def _t2m_args(p: argparse.ArgumentParser) -> None:
    from omniskel.model.train.t2m import add_train_arguments

    add_train_arguments(p)


def _train_t2m(kind: str) -> Callable[[argparse.Namespace], int]:
    """The `train mask|res|length` handler: one job in model/train/t2m.py, picked by kind."""

    def run(args: argparse.Namespace) -> int:
        from omniskel.model.train.t2m import run_train

        return run_train(kind, args)

    return run


_train_mask, _train_res, _train_length = (_train_t2m(kind) for kind in ("mask", "res", "length"))


# `serve` flags: each sets the Settings field of its name (service/settings.py), over its OMNISKEL_* env var.
SERVE_FLAGS = ("host", "http_port", "grpc_port", "bundle", "device", "max_batch_size", "max_wait_ms", "max_queue")


def _serve_args(p: argparse.ArgumentParser) -> None:
    from omniskel.service.settings import ENV_PREFIX, Settings

    for name in SERVE_FLAGS:
        field = Settings.model_fields[name]
        choices = typing.get_args(field.annotation) if typing.get_origin(field.annotation) is typing.Literal else None
        kind = field.annotation if field.annotation in (int, float) else str
        default = "unset" if field.default is None else field.default
        p.add_argument(f"--{name.replace('_', '-')}", type=kind, choices=choices, default=None,
                       help=f"{field.description} Setting {name}, env {ENV_PREFIX}{name.upper()} (default: {default})")  # fmt: skip


def _serve(args: argparse.Namespace) -> int:
    from omniskel.service.server import run
    from omniskel.service.settings import Settings

    given = {k: v for k, v in vars(args).items() if k in Settings.model_fields and v is not None}
    return run(Settings(**given))


def _bench_mro_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--batch", type=int, default=32, help="clips restored together")
    p.add_argument("--frames", type=int, default=196, help="frames per clip (196 = 9.8 s at 20 fps)")
    p.add_argument("--repeats", type=int, default=50, help="timed runs; the report gives min, median and max")
    p.add_argument("--threads", type=int, default=None, help="torch intra-op threads (default: torch's)")


def _bench_mro(args: argparse.Namespace) -> int:
    from omniskel.bench.mro import run_mro_benchmark

    return _print(run_mro_benchmark(batch=args.batch, frames=args.frames, repeats=args.repeats, threads=args.threads))


def _bench_export_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repeats", type=int, default=5, help="runs per figure; each figure is their median")
    p.add_argument("--fps", type=int, default=20, help="output frame rate (20 = the native rate, no resampling)")
    p.add_argument("--batch", type=int, default=16, help="clips in the batched rig solve, reported per clip")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (1: how an export worker runs)")
    p.add_argument("--rig", default=None,
                   help="a rig file (.bvh .gltf .glb .vrm .usda .usdc .usdz): time registering it and writing the "
                        "motion on its own joints in every format it can be written in, instead of the canonical "
                        "writers (--batch is then unused)")  # fmt: skip


def _bench_export(args: argparse.Namespace) -> int:
    from omniskel.bench.export import run_export_benchmark, run_rig_export_benchmark

    if args.rig is not None:
        from omniskel.model.errors import InvalidInputError

        try:
            summary = run_rig_export_benchmark(args.rig, fps=args.fps, repeats=args.repeats, torch_threads=args.threads)
        except InvalidInputError as exc:  # an unreadable or unmappable rig
            print(f"error: {getattr(exc, 'code', 'invalid_input')}: {exc}", file=sys.stderr)
            return 2
        return _print(summary)
    return _print(
        run_export_benchmark(fps=args.fps, repeats=args.repeats, torch_threads=args.threads, batch=args.batch)
    )


def _bench_serve_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bundle", default=None, help="default: the settings' bundle, else a tiny random one (flagged)")
    p.add_argument("--url", default=None, help="an already running server instead of starting one")
    p.add_argument("--levels", default="1,4,16,32", help="concurrent clients per level")
    p.add_argument("--seconds", type=float, default=20.0, help="load time per level")
    p.add_argument("--clip", type=float, default=3.0, help="seconds of motion per request")
    p.add_argument("--format", default="bvh", help="file format every request asks for")
    p.add_argument("--soak", type=float, default=0.0, help="extra soak seconds at the highest level (RSS start/end)")
    p.add_argument(
        "--jobs", type=int, default=0, help="async-job round trips after the levels: the job store's overhead over "
        "the generation (the server's store: OMNISKEL_STORE=redis://… or SQLite)",
    )  # fmt: skip


def _bench_serve(args: argparse.Namespace) -> int:
    from omniskel.bench.serve import format_report, run_serve_benchmark

    levels = tuple(int(n) for n in args.levels.split(","))
    result = run_serve_benchmark(
        args.bundle, levels, args.seconds, args.clip, args.format, soak_s=args.soak, url=args.url, jobs=args.jobs
    )
    print(format_report(result))
    return 0


def build_parser(selected: tuple[str, ...] | None = None) -> argparse.ArgumentParser:
    """The parser; argument definitions are imported only for the `selected` command."""
    parser = argparse.ArgumentParser(
        prog="omniskel", description=__doc__.splitlines()[0], formatter_class=HelpFormatter
    )
    groups: dict[tuple[str, ...], Any] = {(): parser.add_subparsers(dest="command", required=True, metavar="COMMAND")}
    for path, help_text, needs, module, add_args, run in COMMANDS:
        for depth in range(1, len(path)):
            prefix = path[:depth]
            if prefix not in groups:
                sub = groups[path[: depth - 1]].add_parser(
                    path[depth - 1], help=f"{path[depth - 1]} jobs", formatter_class=HelpFormatter
                )
                groups[prefix] = sub.add_subparsers(dest=f"sub{depth}", required=True, metavar="JOB")
        command = groups[path[:-1]].add_parser(
            path[-1], help=help_text, description=f"{help_text}. Needs: {needs}.", formatter_class=HelpFormatter
        )
        if selected == path:
            getattr(importlib.import_module(module), add_args)(command)
            command.set_defaults(run=getattr(importlib.import_module(module), run))
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    words = tuple(a for a in argv if not a.startswith("-"))
    selected = next((path for path, *_ in COMMANDS if words[: len(path)] == path), None)
    args = build_parser(selected).parse_args(argv)
    run: Callable[[argparse.Namespace], int] = args.run
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
