"""Static checks of docker/: no Docker engine runs on the development machines or in CI,
so the images are never built here; these tests catch what would break a build or a
`docker compose up` before anyone runs one."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import yaml

from surgkb.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker" / "compose.yml"


def dockerfile_instructions(path: Path) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) pairs, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", path.read_text())
    pairs = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            keyword, _, rest = line.partition(" ")
            pairs.append((keyword.upper(), rest.strip()))
    return pairs


def compose_services() -> dict:
    return yaml.safe_load(COMPOSE.read_text())["services"]


def test_compose_declares_the_service_and_the_worker_with_buildable_dockerfiles():
    services = compose_services()
    assert {"service", "worker"} <= set(services)
    for name, spec in services.items():
        context = (COMPOSE.parent / spec["build"]["context"]).resolve()
        dockerfile = context / spec["build"]["dockerfile"]
        assert dockerfile.is_file(), f"{name}: {dockerfile} is missing"


def test_the_service_is_published_on_loopback_only():
    ports = compose_services()["service"]["ports"]
    assert ports and all(str(port).startswith("127.0.0.1:") for port in ports)


@pytest.mark.parametrize("name", ["Dockerfile.service", "Dockerfile.worker"])
def test_every_copied_path_exists_and_the_base_is_slim_python(name):
    instructions = dockerfile_instructions(ROOT / "docker" / name)
    assert instructions[0] == ("FROM", "python:3.11-slim")
    copies = [args.split() for keyword, args in instructions if keyword == "COPY"]
    assert copies
    for *sources, _destination in copies:
        for source in sources:
            if not source.startswith("--"):
                assert (ROOT / source).exists(), f"{name} copies {source}, which is not in the tree"


@pytest.mark.parametrize("name", ["Dockerfile.service", "Dockerfile.worker"])
def test_the_image_command_is_a_real_surgkb_command(name):
    (command,) = [
        args
        for keyword, args in dockerfile_instructions(ROOT / "docker" / name)
        if keyword == "CMD"
    ]
    argv = yaml.safe_load(command) if command.startswith("[") else shlex.split(command)
    assert argv[0] == "surgkb"
    build_parser().parse_args(argv[1:])  # argparse exits on an unknown command or option


def test_the_worker_command_in_compose_parses_and_targets_the_service():
    argv = compose_services()["worker"]["command"]
    assert argv[0] == "surgkb"
    args = build_parser().parse_args(argv[1:])
    assert args.service == "http://service:8000"
