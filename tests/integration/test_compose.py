"""docker-compose.yml and Dockerfile: validated by Compose itself (``docker compose config``, or
Debian's Compose-spec ``docker-compose`` 1.29 where the v2 plugin is not installed; ``.ci/run``
installs the latter), and checked structurally for what the deployment relies on. No Docker
engine is needed for either."""
from __future__ import annotations

import re
import shlex
import shutil
import subprocess

import pytest
import yaml

from graspdb.cli import build_parser
from tests.integration.servers import REPO

COMPOSE = yaml.safe_load((REPO / "docker-compose.yml").read_text())
SERVICES = COMPOSE["services"]


def command_of(service: str) -> list[str]:
    command = SERVICES[service]["command"]
    return shlex.split(command) if isinstance(command, str) else command


def compose_command() -> list[str] | None:
    """``docker compose`` when the v2 plugin answers, else ``docker-compose``, else None."""
    if shutil.which("docker"):
        probe = subprocess.run(["docker", "compose", "version"], capture_output=True)
        if probe.returncode == 0:
            return ["docker", "compose"]
    return ["docker-compose"] if shutil.which("docker-compose") else None


def test_compose_config_validates():
    command = compose_command()
    if command is None:
        pytest.skip("neither `docker compose` nor `docker-compose` is installed (.ci/run installs docker-compose)")
    done = subprocess.run([*command, "-f", str(REPO / "docker-compose.yml"), "config", "-q"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    scaled = subprocess.run([*command, "-f", str(REPO / "docker-compose.yml"), "config", "--services"],
                            cwd=REPO, capture_output=True, text=True, timeout=60)
    assert set(scaled.stdout.split()) == {"redis", "store", "api", "worker"}


def test_services_volumes_and_scalable_worker():
    assert set(SERVICES) == {"redis", "store", "api", "worker"}
    assert set(COMPOSE["volumes"]) == {"store", "redis-data"}
    for name in ("store", "api", "worker"):
        assert "store:/data" in SERVICES[name]["volumes"]
        assert SERVICES[name]["environment"]["GRASPDB_REDIS_URL"] == "redis://redis:6379/0"
    # --scale worker=N needs no fixed container name or host port on the worker.
    assert "container_name" not in SERVICES["worker"] and "ports" not in SERVICES["worker"]


def test_redis_is_durable_and_never_evicts():
    command = " ".join(command_of("redis"))
    assert "--appendonly yes" in command and "--maxmemory-policy noeviction" in command
    assert "redis-data:/data" in SERVICES["redis"]["volumes"]


def test_every_long_running_service_has_a_healthcheck_and_waits_for_its_dependencies():
    for name in ("redis", "api", "worker"):
        assert SERVICES[name]["healthcheck"]["test"]
    assert "/readyz" in " ".join(SERVICES["api"]["healthcheck"]["test"])
    assert SERVICES["api"]["depends_on"] == {
        "redis": {"condition": "service_healthy"},
        "store": {"condition": "service_completed_successfully"},
    }
    # the workers build the store (store build --cluster), so they must not wait for it
    for name in ("worker", "store"):
        assert SERVICES[name]["depends_on"] == {"redis": {"condition": "service_healthy"}}


def test_the_store_service_builds_on_the_scaled_workers():
    """`docker compose run store` with `--scale worker=N`: the build's objects are the worker service's tasks."""
    script = command_of("store")[-1]
    build = shlex.split(script.split("||")[1].replace("$${GRASPDB_PROFILE}", "small"))
    args = build_parser().parse_args(build[1:])
    assert args.cluster and args.workers is None  # no local workers: the worker containers build
    assert SERVICES["store"]["environment"]["GRASPDB_REDIS_URL"] == SERVICES["worker"]["environment"]["GRASPDB_REDIS_URL"]
    assert "ports" not in SERVICES["store"] and "container_name" not in SERVICES["store"]


def test_commands_are_real_graspdb_cli_invocations():
    parser = build_parser()
    for name in ("api", "worker"):
        argv = [re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", a) for a in command_of(name)]
        assert argv[0] == "graspdb"
        parser.parse_args(argv[1:])  # exits (fails the test) on an unknown option
    store_script = command_of("store")[-1]
    for part in store_script.split("||"):
        words = shlex.split(part.replace("$${GRASPDB_PROFILE}", "small"))
        parser.parse_args(words[1:])


def test_dockerfile_installs_the_package_and_exposes_the_api():
    dockerfile = (REPO / "Dockerfile").read_text()
    assert "pip install" in dockerfile and "EXPOSE 8000" in dockerfile
    for package in ("api", "workers", "models_store", "graspdb"):
        assert f"COPY {package} {package}" in dockerfile
