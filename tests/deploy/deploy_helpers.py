"""Helpers for the deploy checks: the repo's Dockerfiles parsed by BuildKit's own parser, kustomize renders and
`docker compose config` output, and the server's deploy contract they are compared with."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import dockerfile
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
K8S = ROOT / "deploy" / "k8s"
SERVE_DOCKERFILE = ROOT / "Dockerfile"
TRAIN_DOCKERFILE = ROOT / "deploy" / "training" / "Dockerfile"
ENTRYPOINT = ROOT / "deploy" / "training" / "entrypoint.sh"
COMPOSE = ROOT / "docker-compose.yml"
COMPOSE_CPU = ROOT / "compose.cpu.yaml"

# Every directory a user applies with `kubectl apply -k` (the bases are only reached through them).
KUSTOMIZATIONS = [
    "serving/cpu",
    "serving/gpu",
    "store/redis",
    "monitoring",
    "training/storage",
    "training/job/cpu",
    "training/job/gpu",
    "training/pytorchjob/cpu",
    "training/pytorchjob/gpu",
]


def tool(name: str) -> str:
    """A checker binary from the venv (pinned in pyproject.toml) or, failing that, from PATH."""
    path = BIN / name
    return str(path) if path.exists() else (shutil.which(name) or pytest.fail(f"{name} not installed"))


def instructions(path: Path) -> list[dockerfile.Command]:
    return list(dockerfile.parse_file(str(path)))


def stage(path: Path, name: str) -> list[dockerfile.Command]:
    """The instructions of one build stage (`FROM ... AS name` up to the next FROM)."""
    out: list[dockerfile.Command] | None = None
    for cmd in instructions(path):
        if cmd.cmd == "FROM":
            if out is not None:
                break
            if [v.lower() for v in cmd.value[1:]] == ["as", name]:
                out = []
        elif out is not None:
            out.append(cmd)
    assert out is not None, f"{path}: no stage {name}"
    return out


def env_of(commands: list[dockerfile.Command]) -> dict[str, str]:
    env: dict[str, str] = {}
    for cmd in commands:
        if cmd.cmd == "ENV":
            env.update(zip(cmd.value[::2], cmd.value[1::2], strict=True))
    return env


def one(commands: list[dockerfile.Command], name: str) -> dockerfile.Command:
    found = [c for c in commands if c.cmd == name]
    assert len(found) == 1, f"expected one {name}, found {len(found)}"
    return found[0]


def kubectl() -> str:
    """kubectl (which embeds kustomize) ships with this machine image; CI must have it, elsewhere skip."""
    path = shutil.which("kubectl")
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("kubectl not found: the kustomize renders cannot be checked")
        pytest.skip("kubectl not installed (needed to render deploy/k8s with its built-in kustomize)")
    return path


def render(kustomization: str) -> list[dict]:
    """`kubectl kustomize DIR`: the manifests exactly as `kubectl apply -k DIR` would send them."""
    out = subprocess.run([kubectl(), "kustomize", str(K8S / kustomization)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return [doc for doc in yaml.safe_load_all(out.stdout) if doc]


def by_kind(docs: list[dict], kind: str) -> list[dict]:
    return [d for d in docs if d["kind"] == kind]


def compose_config(*files: Path, profiles: tuple[str, ...] = ("train",), env: dict | None = None) -> dict:
    """`docker compose config` (the real Compose v2 binary): validates and resolves the files."""
    args = [tool("docker-compose")]
    for f in files:
        args += ["-f", str(f)]
    for p in profiles:
        args += ["--profile", p]
    clean_env = {k: v for k, v in os.environ.items() if not k.startswith(("OMNISKEL_", "PET_", "COMPOSE_"))}
    out = subprocess.run(
        [*args, "config", "--format", "json"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env={**clean_env, "OMNISKEL_API_KEYS": "compose-test-key", **(env or {})},
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def settings_from_env(env: dict[str, str], monkeypatch: pytest.MonkeyPatch):
    """The server's Settings built from exactly these env vars (validation included)."""
    from omniskel.service.settings import ENV_PREFIX, Settings

    for key in [k for k in os.environ if k.startswith(ENV_PREFIX)]:
        monkeypatch.delenv(key)
    for key, value in env.items():
        monkeypatch.setenv(key, str(value))
    return Settings()
