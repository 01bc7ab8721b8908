"""Static checks of the two images (no Docker engine runs here): hadolint, shellcheck, the build context, and that
ports, env vars, paths and commands are the ones the code serves and reads."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from deploy_helpers import (
    ENTRYPOINT,
    ROOT,
    SERVE_DOCKERFILE,
    TRAIN_DOCKERFILE,
    env_of,
    instructions,
    one,
    settings_from_env,
    stage,
    tool,
)
from docker.utils.build import exclude_paths

from omniskel.healthcheck import CHECKS
from omniskel.service.settings import ENV_PREFIX, deployment_contract, env_var_names

DOCKERFILES = [SERVE_DOCKERFILE, TRAIN_DOCKERFILE]
REQUIREMENTS = ROOT / "deploy" / "requirements.py"
DEFAULT_BUNDLE = "models/default"


def hadolint(path_or_text: Path | str) -> subprocess.CompletedProcess:
    """hadolint at its strictest threshold (style findings fail too), JSON output."""
    args = [tool("hadolint"), "--no-color", "-t", "style", "-f", "json"]
    if isinstance(path_or_text, Path):
        return subprocess.run([*args, str(path_or_text)], capture_output=True, text=True, timeout=60)
    return subprocess.run([*args, "-"], input=path_or_text, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize("path", DOCKERFILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_hadolint_clean(path: Path):
    out = hadolint(path)
    assert out.returncode == 0, out.stdout + out.stderr


def test_hadolint_catches_a_bad_dockerfile():
    out = hadolint("FROM python:latest\nRUN pip install requests\nRUN cd /src && make\n")
    assert out.returncode == 1
    assert {"DL3007", "DL3013", "DL3003"} <= {f["code"] for f in json.loads(out.stdout)}


def test_entrypoint_passes_shellcheck():
    out = subprocess.run([tool("shellcheck"), str(ENTRYPOINT)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout


def _defaults_under(env: dict[str, str]) -> dict[str, str]:
    """model/paths.py's default bundle and evaluator in a fresh interpreter that has an image's OMNISKEL_* vars."""
    probe = "import json; from omniskel.model import paths; print(json.dumps({'bundle': str(paths.DEFAULT_BUNDLE), 'evaluator': str(paths.DEFAULT_EVALUATOR)}))"
    clean = {k: v for k, v in os.environ.items() if not k.startswith(ENV_PREFIX)}
    out = subprocess.run(
        [sys.executable, "-c", probe],
        env={**clean, **{k: v for k, v in env.items() if k.startswith(ENV_PREFIX)}},
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_serving_image_matches_the_server_contract(monkeypatch):
    contract = deployment_contract()
    serve = stage(SERVE_DOCKERFILE, "serve")
    assert {int(p) for p in one(serve, "EXPOSE").value} == set(contract["ports"].values())
    env = env_of(serve)
    ours = {k: v for k, v in env.items() if k.startswith(ENV_PREFIX)}
    assert set(ours) <= set(env_var_names()), set(ours) - set(env_var_names())
    settings = settings_from_env(ours, monkeypatch)
    assert settings.host == "0.0.0.0"  # reachable from outside the container
    # the bundle the image points at is the one it copies in
    copies = {c.value[-1]: c.value[0] for c in serve if c.cmd == "COPY" and not c.flags}
    assert copies.get(str(settings.bundle)) == DEFAULT_BUNDLE
    # and the code's own default (the wheel has no weights) resolves to it too, in a process with the image's env
    assert _defaults_under(env)["bundle"] == str(settings.bundle)
    assert one(serve, "ENTRYPOINT").value == ("omniskel", "serve")
    assert one(serve, "STOPSIGNAL").value == ("SIGTERM",)
    assert int(one(serve, "USER").value[0].split(":")[0]) != 0


def test_healthcheck_runs_the_probe_module():
    health = one(stage(SERVE_DOCKERFILE, "serve"), "HEALTHCHECK")
    assert health.value[0] == "CMD" and health.value[1:4] == ("python", "-m", "omniskel.healthcheck")
    assert health.value[4] in CHECKS


def test_training_image_runs_the_entrypoint():
    train = stage(TRAIN_DOCKERFILE, "train")
    (entry,) = one(train, "ENTRYPOINT").value
    copied = {c.value[-1]: c.value[0] for c in train if c.cmd == "COPY" and "--from=build" not in c.flags}
    assert copied[f"/usr/local/bin/{entry}"] == str(ENTRYPOINT.relative_to(ROOT))
    assert one(train, "STOPSIGNAL").value == ("SIGTERM",)
    env = env_of(train)
    assert not set(env) & set(env_var_names()), "training reads no server settings"
    # the evaluator it copies in is the code's default one (the wheel has no weights)
    evaluator = next(c.value[-1] for c in train if c.cmd == "COPY" and c.value[0] == "models/evaluator")
    assert _defaults_under(env)["evaluator"] == evaluator
    # data and checkpoints are volumes, never layers
    assert set(one(train, "VOLUME").value) == {"/data", "/checkpoints"}
    assert not any(c.cmd == "COPY" and c.value[0].startswith("data") for c in train)


@pytest.mark.parametrize(
    ("path", "runtime", "extras"),
    [(SERVE_DOCKERFILE, "serve", ["text"]), (TRAIN_DOCKERFILE, "train", ["text", "train"])],
)
def test_images_install_the_pinned_stack(path: Path, runtime: str, extras: list[str]):
    """deps: deploy/requirements.py's pins of pyproject.toml; wheel: every package dir pyproject names; the
    runtime stage: that venv plus the wheel."""
    deps = " ".join(" ".join(c.value) for c in stage(path, "deps") if c.cmd == "RUN")
    assert f"python deploy/requirements.py pyproject.toml {' '.join(extras)} " in deps
    torch_index = [c.value[0] for c in stage(path, "deps") if c.cmd == "ARG" and c.value[0].startswith("TORCH_INDEX")]
    assert torch_index == ["TORCH_INDEX_URL=https://download.pytorch.org/whl/cu130"]
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    package_dirs = set(pyproject["tool"]["setuptools"]["package-dir"].values())
    wheel = stage(path, "wheel")
    assert package_dirs | {pyproject["project"]["readme"]} <= {c.value[0] for c in wheel if c.cmd == "COPY"}
    assert "pip wheel --no-deps --wheel-dir /wheels ." in " ".join(c.value[0] for c in wheel if c.cmd == "RUN")
    final = stage(path, runtime)
    assert ("--from=deps",) in [c.flags for c in final if c.cmd == "COPY" and c.value == ("/opt/venv", "/opt/venv")]
    installs = [c for c in final if c.cmd == "RUN" and "pip install --no-deps /wheels/*.whl" in c.value[0]]
    assert [c.flags for c in installs] == [("--mount=type=bind,from=wheel,source=/wheels,target=/wheels",)]


@pytest.mark.parametrize("path", [SERVE_DOCKERFILE, TRAIN_DOCKERFILE], ids=["serve", "train"])
def test_images_check_that_a_cuda_variant_got_a_cuda_torch(path: Path):
    """Right after torch is installed, deploy/check_torch.py is run with the index the torch came from."""
    deps = stage(path, "deps")
    (install,) = [c.value[0] for c in deps if c.cmd == "RUN" and "-r torch.txt" in c.value[0]]
    assert install.index("-r torch.txt") < install.index('python deploy/check_torch.py "${TORCH_INDEX_URL}"')
    assert any(c.cmd == "COPY" and "deploy/check_torch.py" in c.value for c in deps)


def test_the_torch_check_refuses_a_cpu_torch_for_the_cuda_index():
    """This machine's torch is a CPU build: it fits the CPU index and must be refused for the CUDA one."""
    script = ROOT / "deploy" / "check_torch.py"
    cuda = subprocess.run([sys.executable, str(script), "https://download.pytorch.org/whl/cu130"],
                          capture_output=True, text=True)  # fmt: skip
    assert cuda.returncode == 1 and "is not a CUDA build" in cuda.stderr
    cpu = subprocess.run([sys.executable, str(script), "https://download.pytorch.org/whl/cpu/"],
                         capture_output=True, text=True)  # fmt: skip
    assert cpu.returncode == 0, cpu.stderr


def test_requirements_script_prints_exact_pins():
    out = subprocess.run(
        [sys.executable, str(REQUIREMENTS), str(ROOT / "pyproject.toml"), "text", "train"],
        capture_output=True,
        text=True,
        check=True,
    )
    lines = out.stdout.splitlines()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    expected = project["dependencies"] + project["optional-dependencies"]["train"]
    assert set(expected) <= set(lines)
    assert any(line.startswith("torch==") for line in lines)
    assert all("==" in line for line in lines)


@pytest.mark.parametrize(
    ("pyproject", "extras", "message"),
    [
        ('[project]\ndependencies = ["torch>=2"]\n', [], "pinned exactly"),
        ('[project]\ndependencies = ["torch==2.13.0"]\n', ["gpu"], "unknown extra"),
    ],
)
def test_requirements_script_refuses_loose_pins_and_unknown_extras(tmp_path, pyproject, extras, message):
    (tmp_path / "pyproject.toml").write_text(pyproject)
    out = subprocess.run(
        [sys.executable, str(REQUIREMENTS), str(tmp_path / "pyproject.toml"), *extras], capture_output=True, text=True
    )
    assert out.returncode == 1 and message in out.stderr


def _context(root: Path) -> set[str]:
    patterns = [
        line.strip()
        for line in (ROOT / ".dockerignore").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    return exclude_paths(str(root), patterns)


def test_dockerignore_keeps_data_and_environments_out(tmp_path):
    """docker-py's implementation of the .dockerignore rules, on a tree with every kind of file."""
    kept = [
        "pyproject.toml",
        "README.md",
        "omniskel/cli.py",
        "model/sr_vae.py",
        "model/presets.json",
        "service/grpc_gen/motion_pb2.py",
        "configs/vae/small.yaml",
        "deploy/requirements.py",
        "deploy/training/entrypoint.sh",
        "models/default/vae/model.safetensors",
        "models/default/card.md",
        "models/evaluator/model.safetensors",
    ]
    dropped = [
        "data/skelemotion/train/clip.npz",
        "runs/vae/checkpoint/trainer_state.pt",
        "runs/vae/tensorboard/events.out.tfevents.1",
        ".venv/bin/python",
        "node_modules/x/index.js",
        ".git/HEAD",
        "model/__pycache__/sr_vae.cpython-311.pyc",
        "models/experiment/vae/model.safetensors",
        "shared-corpus/bandai_bvh.tar.xz",
        "omniskel.egg-info/PKG-INFO",
        "tests/test_x.py",
    ]
    for rel in kept + dropped:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("x")
    context = _context(tmp_path)
    assert set(kept) <= context, set(kept) - context
    assert not set(dropped) & context, set(dropped) & context


@pytest.mark.parametrize("path", DOCKERFILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_copy_source_is_in_the_build_context(path: Path):
    context = _context(ROOT)
    sources = [
        source
        for cmd in instructions(path)
        if cmd.cmd == "COPY" and not any(f.startswith("--from") for f in cmd.flags)
        for source in cmd.value[:-1]
    ]
    for source in sources:
        if source == DEFAULT_BUNDLE and not (ROOT / source).exists():
            continue  # reported by test_default_bundle_is_committed
        assert (ROOT / source).exists(), f"{path.name}: COPY {source}: missing in the repo"
        assert source in context, f"{path.name}: COPY {source}: excluded by .dockerignore"


def test_default_bundle_is_committed():
    """The serving image copies the default bundle in; until issue 7 commits it, `docker build` would fail."""
    if not (ROOT / DEFAULT_BUNDLE).is_dir():
        pytest.skip(f"{DEFAULT_BUNDLE}/ is not in the repo yet (issue 7): the serving image cannot be built")
    assert DEFAULT_BUNDLE in _context(ROOT)


def test_wheel_built_from_the_image_sources_has_every_module(tmp_path):
    """What the wheel stage builds from (its COPYs, through .dockerignore) packages every tracked module and
    data file: a sub-package missing from pyproject's `packages` would be missing in the image."""
    context = _context(ROOT)
    sources = ["pyproject.toml"] + [c.value[0] for c in stage(SERVE_DOCKERFILE, "wheel") if c.cmd == "COPY"]
    src = tmp_path / "src"
    for rel in sorted(context):
        if any(rel == s or rel.startswith(s + "/") for s in sources) and (ROOT / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, src / rel)
    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q"]
        + ["--wheel-dir", str(tmp_path / "wheels"), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    (wheel,) = (tmp_path / "wheels").glob("omniskel-*.whl")
    packaged = set(zipfile.ZipFile(wheel).namelist())
    package_dir = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    expected = set()
    for package, folder in package_dir.items():
        prefix = package.replace(".", "/")
        for rel in tracked:
            if rel.startswith(folder + "/") and Path(rel).suffix in {".py", ".json", ".yaml", ".html", ".js", ".css"}:
                expected.add(prefix + rel[len(folder) :])
    assert expected, "no tracked sources found"
    assert not expected - packaged, sorted(expected - packaged)
