"""The package as a user installs it: the wheel's contents, and `pip install` (not editable) into a fresh venv
running `omniskel bundle random`, `generate` and `serve` from a directory outside the checkout.

The fresh venv sees the project venv's third-party packages through a .pth line (offline and fast), not its
editable finder, so every `omniskel` module comes from the installed wheel."""

from __future__ import annotations

import ast
import importlib.metadata
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import sysconfig
import time
import tomllib
import urllib.request
import zipfile
from pathlib import Path

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from omniskel.model import paths

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def _git_files() -> list[str]:
    """Tracked and new (not ignored) files: what a clean clone plus this change holds."""
    out = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    return [rel for rel in out.stdout.splitlines() if (ROOT / rel).is_file()]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel built from a copy of the checkout, models/ included (so leaving the weights out is tested)."""
    tmp = tmp_path_factory.mktemp("wheel")
    for rel in _git_files():
        (tmp / "src" / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, tmp / "src" / rel)
    out = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q"]
        + ["--wheel-dir", str(tmp / "dist"), str(tmp / "src")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    (built,) = (tmp / "dist").glob("omniskel-*.whl")
    return built


def _in_wheel(path: Path) -> str:
    """Where a file under paths.ROOT lands in the wheel (the package keeps the checkout's layout under omniskel/)."""
    return "omniskel/" + path.relative_to(paths.ROOT).as_posix()


def test_wheel_ships_configs_proto_and_data_but_no_weights(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    tracked = _git_files()
    configs = [ROOT / rel for rel in tracked if rel.startswith("configs/") and rel.endswith(".yaml")]
    assert configs and {_in_wheel(paths.CONFIG_DIR / p.relative_to(ROOT / "configs")) for p in configs} <= names
    assert _in_wheel(paths.PROTO_DIR / "omniskel" / "v1" / "motion.proto") in names
    for data in ("model/presets.json", "model/export/motion.schema.json", "model/dataset/captions.yaml"):
        assert "omniskel/" + data in names
    # the weights (CC BY-NC 4.0) stay out: neither models/ nor any weight file anywhere
    assert (ROOT / "models" / "default" / "bundle.json").is_file()
    assert not [n for n in names if n.startswith(_in_wheel(paths.MODELS_DIR)) or n.endswith(".safetensors")]
    # the playground and the offline /docs, with their pinned three.js and Swagger UI copies (service/page.py)
    web = ["index.html", "page.js", "page.css", "vendor/three/build/three.core.js", "vendor/swagger-ui/swagger-ui.css"]
    assert {f"omniskel/service/web/{f}" for f in web} <= names
    # the benchmarks live together, none in the runtime packages
    assert {f"omniskel/bench/{m}.py" for m in ("mro", "pipeline", "export", "serve")} <= names
    assert not [n for n in names if "bench" in n and not n.startswith("omniskel/bench/")]
    entry_points = (
        zipfile.ZipFile(wheel).read(f"omniskel-{PYPROJECT['project']['version']}.dist-info/entry_points.txt").decode()
    )
    assert "omniskel = omniskel.cli:main" in entry_points


def _module_level_imports(source: str) -> set[str]:
    """Top-level names a module imports when it is imported (not inside functions or `if TYPE_CHECKING:`)."""
    found: set[str] = set()

    def walk(body: list[ast.stmt]) -> None:
        for node in body:
            if isinstance(node, ast.Import):
                found.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
            elif isinstance(node, ast.If) and "TYPE_CHECKING" not in ast.unparse(node.test):
                walk(node.body)
                walk(node.orelse)
            elif isinstance(node, ast.Try):
                walk(node.body)
                for handler in node.handlers:
                    walk(handler.body)

    walk(ast.parse(source).body)
    return found


def _normalized(distribution: str) -> str:
    """A distribution name as PEP 503 compares them (prometheus_client == prometheus-client)."""
    return re.sub(r"[-_.]+", "-", distribution).lower()


def test_importing_any_module_needs_only_the_runtime_dependencies(wheel):
    """Dev-only packages (httpx, grpcio-tools, …) are imported inside the function that needs them, so every
    module of an installed package imports without the `dev` extra."""
    runtime = {_normalized(d.split("==")[0]) for d in PYPROJECT["project"]["dependencies"]}
    providers = importlib.metadata.packages_distributions()
    archive = zipfile.ZipFile(wheel)
    offending = {}
    for name in archive.namelist():
        if not name.endswith(".py"):
            continue
        imported = _module_level_imports(archive.read(name).decode())
        third_party = imported - set(sys.stdlib_module_names) - {"omniskel", "__future__"}
        outside = {m for m in third_party if not {_normalized(d) for d in providers.get(m, [m])} & runtime}
        if outside:
            offending[name] = sorted(outside)
    assert not offending, offending


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed; returns its bin/ directory."""
    venv = tmp_path_factory.mktemp("venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    site = Path(sysconfig.get_path("purelib", vars={"base": str(venv), "platbase": str(venv)}))
    (site / "project_venv.pth").write_text(sysconfig.get_path("purelib") + "\n")  # a path line: no .pth runs there
    out = subprocess.run(
        [sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "-q", "--no-deps"]
        + ["--no-index", "--ignore-installed", str(wheel)],  # never touch the project venv's editable install
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    return venv / "bin"


@pytest.fixture
def outside(tmp_path, monkeypatch) -> dict[str, str]:
    """The environment of a user outside the checkout: cwd elsewhere, no PYTHONPATH, no OMNISKEL_* settings."""
    monkeypatch.chdir(tmp_path)
    env = {k: v for k, v in os.environ.items() if not k.startswith("OMNISKEL_") and k != "PYTHONPATH"}
    return {**env, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1"}


def _run(command: list[str], env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)


def test_installed_package_is_the_wheel_and_finds_its_configs(installed, outside):
    probe = "import json, omniskel; from omniskel.model import paths; print(json.dumps([omniskel.__file__, str(paths.CONFIG_DIR)]))"
    out = _run([str(installed / "python"), "-c", probe], outside)
    assert out.returncode == 0, out.stderr
    package_file, config_dir = (Path(p) for p in json.loads(out.stdout))
    assert package_file.is_relative_to(installed.parent) and not package_file.is_relative_to(ROOT)
    assert (config_dir / "t2m" / "tiny.yaml").is_file() and config_dir.is_relative_to(installed.parent)


def _free_ports(n: int) -> list[int]:
    """n distinct free ports (all held open while picking, so none is picked twice)."""
    sockets = [socket.socket() for _ in range(n)]
    for s in sockets:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in sockets]
    for s in sockets:
        s.close()
    return ports


def _get(url: str, body: dict | None = None) -> tuple[int, bytes]:
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(url, data=data, headers={"content-type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=60) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def test_installed_cli_makes_a_bundle_generates_and_serves(installed, outside, tmp_path):
    omniskel = str(installed / "omniskel")
    made = _run([omniskel, "bundle", "random", "--out", "bundle"], outside)
    assert made.returncode == 0, made.stderr
    assert (tmp_path / "bundle" / "bundle.json").is_file()

    wrote = _run([omniskel, "generate", "--text", "a person walks", "--bundle", "bundle", "--duration", "1"]
                 + ["--seed", "3", "--out", "walk.bvh"], outside)  # fmt: skip
    assert wrote.returncode == 0, wrote.stderr
    assert (tmp_path / "walk.bvh").read_text().startswith("HIERARCHY")

    # no weights in the package: the default bundle is absent and the error says what to set
    absent = _run([omniskel, "generate", "--text", "a person walks", "--out", "x.bvh"], outside)
    assert absent.returncode == 2 and "OMNISKEL_BUNDLE" in absent.stderr and "Traceback" not in absent.stderr

    http_port, grpc_port = _free_ports(2)
    log = tmp_path / "serve.log"
    with log.open("w") as output:
        server = subprocess.Popen(
            [omniskel, "serve", "--bundle", "bundle", "--host", "127.0.0.1", "--http-port", str(http_port)]
            + ["--grpc-port", str(grpc_port)],
            env=outside,
            stdout=output,
            stderr=subprocess.STDOUT,
        )
    try:
        base = f"http://127.0.0.1:{http_port}"
        deadline = time.monotonic() + 120
        while _get_or_none(f"{base}/readyz") != 200:
            assert server.poll() is None, f"the server exited:\n{log.read_text()}"
            assert time.monotonic() < deadline, f"not ready within 120 s:\n{log.read_text()}"
            time.sleep(0.5)
        request = {"text": "a person waves", "skeleton": {"preset": "child"}, "duration_s": 1, "format": "bvh"}
        status, body = _get(f"{base}/v1/generate", request)
        assert status == 200 and body.startswith(b"HIERARCHY")
        status, page = _get(f"{base}/")
        assert status == 200 and b"/static/page.js" in page
        assert _get(f"{base}/static/vendor/three/build/three.module.js")[0] == 200
        with grpc.insecure_channel(f"127.0.0.1:{grpc_port}") as channel:
            health = health_pb2_grpc.HealthStub(channel).Check(health_pb2.HealthCheckRequest(service=""), timeout=30)
        assert health.status == health_pb2.HealthCheckResponse.SERVING
    finally:
        server.terminate()
        server.wait(timeout=60)


def _get_or_none(url: str) -> int | None:
    try:
        return _get(url)[0]
    except OSError:
        return None
