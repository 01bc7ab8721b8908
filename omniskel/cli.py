"""`omniskel` command line: one entry point, a subcommand per job (data, train, generate, serve, eval, bench).

The CLI only parses arguments and prints; each job lives in its module and is named in COMMANDS below, which
is imported only when that command runs, so `omniskel --help` stays instant."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Callable
from typing import Any

# (command path, help, module, function adding arguments, function running the job)
COMMANDS: list[tuple[tuple[str, ...], str, str, str, str]] = [
    (("data", "build"), "Bandai corpus → SkeleMotion arrays (cached)", "omniskel.cli", "_data_build_args", "_data_build"),
    (("train", "vae"), "train the SR-VAE (torchrun-ready)", "omniskel.model.train.vae", "add_train_arguments", "run_train"),
    (("train", "tokens"), "tokenise the dataset with the frozen SR-VAE encoder", "omniskel.model.train.tokens", "add_arguments", "run"),
    (("train", "mask"), "train the masked transformer", "omniskel.cli", "_t2m_args", "_train_mask"),
    (("train", "res"), "train the residual transformer", "omniskel.cli", "_t2m_args", "_train_res"),
    (("train", "length"), "train the length estimator", "omniskel.cli", "_t2m_args", "_train_length"),
    (("train", "evaluator"), "train the project's text-motion evaluator", "omniskel.model.train.evaluator", "add_train_arguments", "run_train"),
    (("bundle", "build"), "assemble a model bundle from trained parts", "omniskel.model.train.t2m", "add_bundle_arguments", "run_bundle"),
    (("bundle", "random"), "a random-init bundle of a config size (tests, benchmarks)", "omniskel.model.bundle", "add_random_arguments", "run_random"),
    (("generate",), "text + skeleton → motion file", "omniskel.model.generate", "add_arguments", "run"),
    (("serve",), "REST + gRPC service on one batching engine", "omniskel.cli", "_serve_args", "_serve"),
    (("eval", "vae"), "Table 1 analogue: SR-VAE cross-skeleton reconstruction", "omniskel.model.evaluation", "add_vae_arguments", "run_vae"),
    (("eval", "t2m"), "Table 2 analogue: text-to-motion on canonical and random skeletons", "omniskel.model.evaluation", "add_t2m_arguments", "run_t2m"),
    (("bench", "mro"), "Motion Restoration Optimizer timing", "omniskel.cli", "_bench_mro_args", "_bench_mro"),
    (("bench", "pipeline"), "per-stage generation timing and throughput", "omniskel.model.bench_pipeline", "add_arguments", "run"),
    (("bench", "export"), "file writing time per format", "omniskel.cli", "_bench_export_args", "_bench_export"),
    (("bench", "serve"), "load generator against the service", "omniskel.cli", "_bench_serve_args", "_bench_serve"),
]  # fmt: skip


def _print(result: Any) -> int:
    print(json.dumps(result, indent=2, default=str))
    return 0


def _data_build_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default="configs/data/bandai.yaml")
    p.add_argument("--source", default=None, help="corpus tarball (default: the config's `source`)")
    p.add_argument("--out", default="data/skelemotion")
    p.add_argument("--quiet", action="store_true")


def _data_build(args: argparse.Namespace) -> int:
    from omniskel.model.dataset.build import build_dataset

    card = build_dataset(args.config, args.out, source=args.source, progress=not args.quiet)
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


def _serve_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default=None)
    p.add_argument("--http-port", type=int, default=None)
    p.add_argument("--grpc-port", type=int, default=None)
    p.add_argument("--bundle", default=None)
    p.add_argument("--max-batch-size", type=int, default=None)
    p.add_argument("--max-wait-ms", type=float, default=None)
    p.add_argument("--max-queue", type=int, default=None)
    p.add_argument("--device", default=None, choices=["auto", "cpu", "cuda"])


def _serve(args: argparse.Namespace) -> int:
    from omniskel.service.server import run
    from omniskel.service.settings import Settings

    given = {k: v for k, v in vars(args).items() if k in Settings.model_fields and v is not None}
    return run(Settings(**given))


def _bench_mro_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--frames", type=int, default=196)
    p.add_argument("--repeats", type=int, default=50)
    p.add_argument("--threads", type=int, default=None)


def _bench_mro(args: argparse.Namespace) -> int:
    from omniskel.model.bench_mro import run_mro_benchmark

    return _print(run_mro_benchmark(batch=args.batch, frames=args.frames, repeats=args.repeats, threads=args.threads))


def _bench_export_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repeats", type=int, default=5, help="runs per figure; each figure is their median")
    p.add_argument("--fps", type=int, default=20, help="output frame rate (20 = the native rate, no resampling)")
    p.add_argument("--batch", type=int, default=16, help="clips in the batched rig solve, reported per clip")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (1: how an export worker runs)")


def _bench_export(args: argparse.Namespace) -> int:
    from omniskel.model.export.bench import run_export_benchmark

    return _print(
        run_export_benchmark(fps=args.fps, repeats=args.repeats, torch_threads=args.threads, batch=args.batch)
    )


def _bench_serve_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bundle", default=None, help="default: the settings' bundle, else a tiny random one (flagged)")
    p.add_argument("--url", default=None, help="an already running server instead of starting one")
    p.add_argument("--levels", default="1,4,16,32", help="concurrent clients per level")
    p.add_argument("--seconds", type=float, default=20.0, help="load time per level")
    p.add_argument("--clip", type=float, default=3.0, help="seconds of motion per request")
    p.add_argument("--format", default="bvh")
    p.add_argument("--soak", type=float, default=0.0, help="extra soak seconds at the highest level (RSS start/end)")


def _bench_serve(args: argparse.Namespace) -> int:
    from omniskel.service.bench import format_report, run_serve_benchmark

    levels = tuple(int(n) for n in args.levels.split(","))
    result = run_serve_benchmark(
        args.bundle, levels, args.seconds, args.clip, args.format, soak_s=args.soak, url=args.url
    )
    print(format_report(result))
    return 0


def build_parser(selected: tuple[str, ...] | None = None) -> argparse.ArgumentParser:
    """The parser; argument definitions are imported only for the `selected` command."""
    parser = argparse.ArgumentParser(prog="omniskel", description=__doc__.splitlines()[0])
    groups: dict[tuple[str, ...], Any] = {(): parser.add_subparsers(dest="command", required=True, metavar="COMMAND")}
    for path, help_text, module, add_args, run in COMMANDS:
        for depth in range(1, len(path)):
            prefix = path[:depth]
            if prefix not in groups:
                sub = groups[path[: depth - 1]].add_parser(path[depth - 1], help=f"{path[depth - 1]} jobs")
                groups[prefix] = sub.add_subparsers(dest=f"sub{depth}", required=True, metavar="JOB")
        command = groups[path[:-1]].add_parser(path[-1], help=help_text)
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
