"""The `omniskel` command line, run as a user runs it (a subprocess of the installed entry point)."""

import json
import subprocess
import sys
from pathlib import Path

from omniskel.model.bundle import make_random_bundle

BIN = Path(sys.executable).with_name("omniskel")


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN), *args], capture_output=True, text=True, timeout=300)


def test_help_lists_every_job():
    out = run("--help")
    assert out.returncode == 0
    for command in ("data", "train", "generate", "rig", "serve", "eval", "bench"):
        assert command in out.stdout


def test_bench_mro_prints_figures():
    out = run("bench", "mro", "--batch", "4", "--frames", "20", "--repeats", "3")
    assert out.returncode == 0, out.stderr
    figures = json.loads(out.stdout)
    assert figures["batch"] == 4 and figures["median_ms"] > 0


def test_generate_writes_the_file_and_reports_errors(tmp_path):
    bundle = tmp_path / "bundle"
    make_random_bundle(bundle, size="tiny")
    target = tmp_path / "wave.bvh"
    out = run("generate", "--text", "a person waves the right hand", "--preset", "child", "--duration", "2",
              "--seed", "7", "--bundle", str(bundle), "--out", str(target))  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "seed 7" in out.stdout and target.read_text().startswith("HIERARCHY")
    assert "Frames: 40" in target.read_text()
    same = tmp_path / "same.bvh"  # the flags given as the bundle's own defaults (the paper's): the same motion
    out = run("generate", "--text", "a person waves the right hand", "--preset", "child", "--duration", "2",
              "--seed", "7", "--bundle", str(bundle), "--out", str(same), "--guidance-mask", "4", "--steps", "10")  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert same.read_text() == target.read_text()
    bad = run("generate", "--text", "x", "--steps", "0", "--bundle", str(bundle), "--out", str(tmp_path / "x.bvh"))
    assert bad.returncode == 2 and "steps" in bad.stderr and "Traceback" not in bad.stderr
    bad = run(
        "generate", "--text", "x", "--preset", "nobody", "--bundle", str(bundle), "--out", str(tmp_path / "x.bvh")
    )
    assert bad.returncode == 2 and "preset" in bad.stderr and "Traceback" not in bad.stderr
    bad = run("generate", "--text", "x", "--bundle", str(bundle), "--out", str(tmp_path / "x.xyz"))
    assert bad.returncode == 2 and ".bvh" in bad.stderr
    bad = run("generate", "--text", "x", "--bundle", str(tmp_path / "nothing"), "--out", str(tmp_path / "x.bvh"))
    assert bad.returncode == 2 and "bundle" in bad.stderr and "Traceback" not in bad.stderr


def _command_parser(path: tuple[str, ...]):
    import argparse

    from omniskel.cli import build_parser

    parser = build_parser(path)
    for word in path:
        parser = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[word]
    return parser


def test_every_flag_has_a_help_text_and_every_command_says_what_it_needs():
    import argparse

    from omniskel.cli import COMMANDS

    for path, *_ in COMMANDS:
        parser = _command_parser(path)
        assert "Needs: " in parser.description, path
        flags = [a for a in parser._actions if not isinstance(a, argparse._HelpAction)]
        assert flags and all(a.help for a in flags), (path, [a.option_strings for a in flags if not a.help])
        assert "(default: " in parser.format_help() or all(a.default is None for a in flags), path


def test_serve_help_names_the_setting_and_env_var_of_each_flag():
    from omniskel.cli import SERVE_FLAGS
    from omniskel.service.settings import Settings

    help_text = " ".join(_command_parser(("serve",)).format_help().split())
    for name in SERVE_FLAGS:
        description = " ".join(Settings.model_fields[name].description.split())
        assert f"{description} Setting {name}, env OMNISKEL_{name.upper()}" in help_text, name
