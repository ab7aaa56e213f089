"""Schemathesis over the service's own OpenAPI document: in-process, positive cases made
consistent; and from outside, every check against a live ``surgkb serve``."""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

import schemathesis
from hypothesis import HealthCheck, settings
from servicekit import shared_reasoners

from service.app import create_app
from service.settings import Settings
from surgkb.launcher import ServiceProcess

#: The repository's schemathesis configuration (why a semantic 422 is expected).
CONFIG = Path(__file__).resolve().parents[2] / "schemathesis.toml"


def _app(tmp_dir: str):
    # Shared backends: schemathesis starts and stops the app's lifespan around each call.
    # a 30 s deadline: see test_schemathesis_from_outside_finds_no_failure
    settings = Settings(
        db=f"{tmp_dir}/schemathesis.sqlite3", backends=("asp",), decision_timeout=30
    )
    return create_app(settings, reasoners=shared_reasoners(("asp",)))


def _make_consistent(observation: dict) -> None:
    """Repair a generated Observation so its facts can all hold.

    JSON Schema cannot say "each ring has a peg of its color" or "sequence
    lists exactly the rings", so positive cases are made consistent here (the
    inconsistent ones are covered by the contract suite, answered with 422).
    """
    rings = {ring["color"]: ring for ring in observation["rings"]}
    observation["rings"] = list(rings.values())
    pegs = {peg["color"]: peg for peg in observation["pegs"]}
    template = {"position": [0.5, 0.0, 0.0]}
    observation["pegs"] = [pegs.get(color, {**template, "color": color}) for color in rings]
    if observation.get("sequence") is not None:
        observation["sequence"] = list(rings)
    last = observation.get("last_action")
    if last is not None and last.get("ring") is not None and last["ring"] not in rings:
        observation["last_action"] = None
    if observation.get("tracking") and last is not None:
        ring = rings.get(last.get("ring"))
        if ring is not None:
            ring["on_peg"] = False


schema = schemathesis.openapi.from_asgi(
    "/openapi.json", _app(tempfile.mkdtemp(prefix="surgkb-st-"))
)


@schema.parametrize()
@settings(
    max_examples=15,
    deadline=None,
    suppress_health_check=list(HealthCheck),
)
def test_api_conforms_to_its_openapi_document(case):
    positive = case.meta is not None and case.meta.generation.mode.is_positive
    if positive and isinstance(case.body, dict):
        observation = case.body.get("observation", case.body)
        if isinstance(observation, dict) and {"robot", "rings", "pegs"} <= set(observation):
            _make_consistent(observation)
    case.call_and_validate()


def test_schemathesis_from_outside_finds_no_failure(tmp_path):
    """``schemathesis run URL/openapi.json --checks all`` as a user runs it, seeded and with
    few examples per operation; the repo's schemathesis.toml declares the semantic 422."""
    command = [
        str(Path(sys.executable).with_name("schemathesis")),
        "--config-file",
        str(CONFIG),
        "run",
        "--checks",
        "all",
        "--max-examples",
        "10",
        "--seed",
        "1",
        "--generation-database",
        "none",
        "--no-color",
        "--request-timeout",  # the relaxed deadline below, not schemathesis's own 10 s
        "40",
    ]
    # Conformance, not latency: a fuzzed observation naming hundreds of identifiers is a
    # new task instance to ground (about 0.5 s idle, several seconds on a loaded machine),
    # and a 503 past the default 2 s deadline would count as a server error here.
    relaxed = {"SURGKB_DECISION_TIMEOUT": "30"}
    with ServiceProcess(tmp_path / "st.sqlite3", backends=("asp",), env=relaxed) as server:
        run = subprocess.run(
            [*command, f"{server.url}/openapi.json"],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=tmp_path,
        )
    assert run.returncode == 0, run.stdout[-6000:] + run.stderr[-2000:]
    generated = re.search(r"(\d+) generated", run.stdout)
    assert generated is not None and int(generated.group(1)) > 100, run.stdout[-2000:]
