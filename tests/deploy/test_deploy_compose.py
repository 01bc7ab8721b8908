"""docker-compose.yml through the real `docker compose config` (Compose v2, pinned in pyproject.toml), then
checked against the server's contract."""

from __future__ import annotations

import os
import re
import subprocess

from deploy_helpers import COMPOSE, COMPOSE_CPU, ROOT, TRAIN_DOCKERFILE, compose_config, settings_from_env, tool

from omniskel import __version__
from omniskel.healthcheck import CHECKS
from omniskel.service.settings import deployment_contract, env_var_names


def seconds(duration: str) -> float:
    """Compose's normalised durations ("45s", "5m0s", "1m30s")."""
    parts = re.findall(r"(\d+(?:\.\d+)?)(h|m|s)", duration)
    assert parts, duration
    return sum(float(n) * {"h": 3600, "m": 60, "s": 1}[u] for n, u in parts)


def test_compose_config_validates_and_rejects_unknown_keys(tmp_path):
    assert set(compose_config(COMPOSE, profiles=())["services"]) == {"api", "redis"}  # train is behind its profile
    assert set(compose_config(COMPOSE, profiles=("train",))["services"]) == {"api", "redis", "train"}
    bad = tmp_path / "docker-compose.yml"
    bad.write_text(COMPOSE.read_text().replace("    stop_grace_period:", "    stop_grace_periods:", 1))
    env = {**os.environ, "OMNISKEL_API_KEYS": "compose-test-key"}
    out = subprocess.run([tool("docker-compose"), "-f", str(bad), "config"], capture_output=True, text=True, env=env)
    assert out.returncode != 0 and "stop_grace_periods" in out.stderr


def test_api_service_matches_the_server_contract(monkeypatch):
    contract = deployment_contract()
    api = compose_config(COMPOSE)["services"]["api"]
    assert {p["target"] for p in api["ports"]} == set(contract["ports"].values())
    assert set(api["environment"]) <= set(env_var_names())
    settings = settings_from_env(api["environment"], monkeypatch)
    assert seconds(api["stop_grace_period"]) > settings.drain_timeout_s
    test = api["healthcheck"]["test"]
    assert test[:4] == ["CMD", "python", "-m", "omniskel.healthcheck"] and test[4] in CHECKS
    assert api["build"]["dockerfile"] == "Dockerfile"
    assert api["image"] == f"omniskel:{__version__}-cuda"
    (bundles,) = [v for v in api["volumes"] if v["target"] == "/bundles"]
    assert bundles["type"] == "volume" and bundles["read_only"] is True


def test_api_needs_keys_and_uses_the_redis_store(monkeypatch):
    out = subprocess.run(
        [tool("docker-compose"), "-f", str(COMPOSE), "config"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={k: v for k, v in os.environ.items() if not k.startswith("OMNISKEL_")},
    )
    assert out.returncode != 0 and "set OMNISKEL_API_KEYS" in out.stderr
    services = compose_config(COMPOSE)["services"]
    settings = settings_from_env(services["api"]["environment"], monkeypatch)
    assert settings.api_keys == ["compose-test-key"] and settings.store.startswith("redis://redis:")
    assert services["api"]["depends_on"]["redis"]["condition"] == "service_healthy"
    assert "--appendonly" in services["redis"]["command"]
    assert {v["target"] for v in services["redis"]["volumes"]} == {"/data"}


def test_ports_follow_the_env(monkeypatch):
    api = compose_config(COMPOSE, env={"OMNISKEL_HTTP_PORT": "18000"})["services"]["api"]
    assert {p["published"] for p in api["ports"]} == {"18000", str(deployment_contract()["ports"]["grpc"])}


def test_gpu_reservation_and_cpu_override():
    gpu = compose_config(COMPOSE)["services"]
    for name in ("api", "train"):
        (device,) = gpu[name]["deploy"]["resources"]["reservations"]["devices"]
        assert device["driver"] == "nvidia" and device["capabilities"] == ["gpu"]
    assert gpu["api"]["environment"]["OMNISKEL_DEVICE"] == "cuda"  # no usable GPU: the server stops, loudly
    cpu = compose_config(COMPOSE, COMPOSE_CPU)["services"]
    for name, service in ((n, cpu[n]) for n in ("api", "train")):
        assert "resources" not in (service.get("deploy") or {}), name
        assert service["build"]["args"]["TORCH_INDEX_URL"].endswith("/whl/cpu")
        assert service["image"].endswith(f":{__version__}-cpu")
    assert cpu["api"]["environment"]["OMNISKEL_DEVICE"] == "cpu"


def test_train_profile_runs_the_training_image_on_volumes():
    train = compose_config(COMPOSE)["services"]["train"]
    assert train["build"]["dockerfile"] == str(TRAIN_DOCKERFILE.relative_to(ROOT))
    mounts = {v["target"]: v for v in train["volumes"]}
    assert mounts["/data"]["read_only"] is True and mounts["/data"]["type"] == "bind"
    assert mounts["/checkpoints"]["type"] == "volume"
    command = train["command"]
    assert (ROOT / command[command.index("--config") + 1]).is_file()
    assert command[command.index("--data") + 1] == "/data"
    assert command[command.index("--out") + 1].startswith("/checkpoints/")
