"""``surgkb decide``: JSON / JSON Lines in, one Decision or problem per line out, exit codes."""

from __future__ import annotations

import io
import json
import subprocess
import sys

import pytest
from pegring import scenarios

from surgkb.cli import main


def run(argv, stdin_text, monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdin", io.StringIO(stdin_text))
    code = main(["decide", *argv])
    out = capsys.readouterr().out
    return code, [json.loads(line) for line in out.splitlines()]


def observation_json(step: int = 2) -> dict:
    return scenarios.full_task(None).steps[step].observation.to_json()


@pytest.fixture(params=["asp", "owl"])
def backend_name(request):
    if request.param == "owl":
        request.getfixturevalue("owl_backend")  # skips until the owl backend exists
    return request.param


def test_one_pretty_printed_observation(monkeypatch, capsys):
    code, out = run(
        ["--backend", "asp"], json.dumps(observation_json(), indent=2), monkeypatch, capsys
    )
    assert code == 0
    assert [(d["action"], d["ring"], d["rule"], d["backend"]) for d in out] == [
        ("move_and_grasp", "green", "R2", "asp")
    ]


def test_json_lines_with_bad_lines_give_problems_and_exit_2(backend_name, monkeypatch, capsys):
    invalid = observation_json()
    invalid["rings"][0]["color"] = "Red :- x"
    inconsistent = observation_json()
    inconsistent["pegs"] = inconsistent["pegs"][1:]
    lines = [
        json.dumps(observation_json(0)),
        "{not json",
        json.dumps(invalid),
        "",
        json.dumps(inconsistent),
        json.dumps(observation_json(4)),
    ]
    code, out = run(["--backend", backend_name], "\n".join(lines), monkeypatch, capsys)
    assert code == 2
    assert [o.get("action") or o["type"].rsplit(":", 1)[1] for o in out] == [
        "move_to_start",
        "malformed-json",
        "invalid-observation",
        "inconsistent-observation",
        "carry_and_leave",
    ]
    assert [o.get("line") for o in out[1:4]] == [2, 3, 5]
    assert out[2]["errors"][0]["field"] == "rings[0].color"
    assert out[3]["conflicts"] == ["ring red has no peg of its color"]


def test_reads_a_file_argument(tmp_path, monkeypatch, capsys):
    path = tmp_path / "obs.json"
    path.write_text(json.dumps(observation_json(0)))
    code, out = run(["--backend", "asp", "--mode", "cold", str(path)], "", monkeypatch, capsys)
    assert code == 0 and out[0]["action"] == "move_to_start"


def test_empty_input_and_missing_file_never_trace(tmp_path, monkeypatch, capsys):
    code, out = run([], "  \n", monkeypatch, capsys)
    assert code == 2 and out[0]["type"].endswith("malformed-json")
    monkeypatch.setattr(sys, "stdin", io.StringIO(""))
    assert main(["decide", str(tmp_path / "missing.json")]) == 2
    assert "cannot read" in capsys.readouterr().err


def test_the_task_comes_from_the_option_or_the_observation(monkeypatch, capsys):
    tagged = {**observation_json(0), "task": "peg_and_ring"}
    code, out = run(["--task", "peg_and_ring"], json.dumps(tagged), monkeypatch, capsys)
    assert code == 0 and out[0]["action"] == "move_to_start"
    code, out = run([], json.dumps({**tagged, "task": "no_such_task"}), monkeypatch, capsys)
    assert code == 2 and out[0]["type"].endswith("unknown-task")
    monkeypatch.setattr(sys, "stdin", io.StringIO("{}"))
    assert main(["decide", "--task", "no_such_task"]) == 2
    assert "unknown task 'no_such_task'" in capsys.readouterr().err


def test_console_script_on_garbage_prints_no_traceback():
    result = subprocess.run(
        [sys.executable, "-m", "surgkb", "decide"],
        input="\x00garbage\n[1, 2]\n",
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr + result.stdout
    assert len(result.stdout.splitlines()) == 2


def test_ring_transfer_json_lines_give_decisions_with_arms_or_problems(
    backend_name, monkeypatch, capsys
):
    from knowledge.tasks import get_task

    episode = get_task("ring_transfer").module("scenarios").drop_during_handover()
    lines = [json.dumps(step.observation.to_json()) for step in episode.steps]
    broken = {**episode.steps[2].observation.to_json(), "arms": []}
    lines.insert(3, json.dumps(broken))
    code, out = run(
        ["--task", "ring_transfer", "--backend", backend_name],
        "\n".join(lines),
        monkeypatch,
        capsys,
    )
    assert code == 2 and len(out) == len(lines)
    problem = out.pop(3)
    assert problem["type"].endswith("inconsistent-observation") and problem["line"] == 4
    assert "the arms are not exactly left and right" in problem["conflicts"]
    for step, decision in zip(episode.steps, out, strict=True):
        assert decision["action"] == step.action and decision["backend"] == backend_name
        assert {k: decision[k] for k in step.expect} == step.expect
    assert any(d["action"] == "handover" and d["to_arm"] for d in out)
