"""Task packages: the registry, a third-party task served from its folder, packages that
are refused with file, line and reason, and the structure the framework promises."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from knowledge.compiler import stale, write
from knowledge.compiler.model import load_model
from knowledge.compiler.owl import encode
from knowledge.harness import scenario_failures
from knowledge.tasks import ENVIRONMENT, get_task, installed_tasks, reload_tasks, task_errors
from knowledge.types import Observation, TaskFileError, UnknownTask
from knowledge.vocabulary import STATUSES
from surgkb.cli import main

ROOT = Path(__file__).resolve().parents[2]
TOY = ROOT / "tests" / "tasks" / "block_sorting"


@pytest.fixture
def third_party(monkeypatch):
    """The toy task's folder on SURGKB_TASK_DIRS (the registry reloaded around the test)."""
    monkeypatch.setenv(ENVIRONMENT, str(TOY.parent))
    reload_tasks()
    yield get_task("block_sorting")
    monkeypatch.delenv(ENVIRONMENT)
    reload_tasks()


def test_the_builtin_task_is_installed_and_unknown_ones_are_named():
    assert "peg_and_ring" in installed_tasks()
    info = get_task("peg_and_ring").info()
    assert info["rules"] == 6 and info["actions"][-1] == "hold"
    with pytest.raises(UnknownTask, match=r"installed: .*peg_and_ring"):
        get_task("no_such_task")


def test_a_third_party_task_is_served_by_both_backends_from_its_folder(
    third_party, asp_backend, owl_backend
):
    assert stale(TOY) == []
    assert list(scenario_failures(third_party, asp_backend)) == []
    assert list(scenario_failures(third_party, owl_backend)) == []
    first = third_party.module("scenarios").episodes()[0].steps[0].observation
    assert Observation.from_json(first.to_json(), task="block_sorting") == first
    decision = owl_backend.decide(first)
    assert (decision.action, decision.block, decision.rule) == ("pick", "a", "pick")
    assert decision.to_json()["bin"] is None and "ring" not in decision.to_json()


def test_task_list_and_check_take_a_folder(capsys):
    assert main(["task", "list", "--task-dir", str(TOY)]) == 0
    assert "block_sorting" in capsys.readouterr().out
    assert main(["task", "compile", str(TOY), "--check"]) == 0
    reload_tasks()


def test_task_check_runs_the_scenarios_and_the_differential():
    result = subprocess.run(
        [sys.executable, "-m", "surgkb", "task", "check", str(TOY)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "state space: 288 observations" in result.stdout
    assert re.search(
        r'asp vs owl \(all states\): \{"states": 288, "rejected": \d+, "disagreements": 0',
        result.stdout,
    )
    assert result.stdout.strip().endswith("OK")


BROKEN = {
    "syntax error": (
        "rules.kb",
        "define sorted(B) :- block(B), color(B, C), in_bin(B, N), accepts(N, C).",
        "define sorted(B) :- block(B) color(B).",
        4,
        "column",
    ),
    "unknown predicate": (
        "rules.kb",
        "define before(A, B) :- block(A), block(B), A < B.",
        "define before(A, B) :- block(A), blok(B), A < B.",
        5,
        "unknown predicate 'blok'",
    ),
    "unsafe rule": (
        "rules.kb",
        "define goal(B, N) :- color(B, C), accepts(N, C).",
        "define goal(B, N) :- color(B, C), not accepts(N, C).",
        8,
        "variable N",
    ),
    "SWRL cannot express": (
        "rules.kb",
        "define goal(B, N) :- color(B, C), accepts(N, C).",
        "define goal(B, N) :- block(B), bin(N), accepts(N, X) : color(B, X).",
        8,
        "SWRL cannot express",
    ),
    "no final action": (
        "vocabulary.toml",
        'end = { doc = "every block is sorted", final = true }',
        'end = { doc = "every block is sorted" }',
        None,
        "exactly one action `final = true`",
    ),
    "final not a bool": (
        "vocabulary.toml",
        'end = { doc = "every block is sorted", final = true }',
        'end = { doc = "every block is sorted", final = "yes" }',
        None,
        "`final` must be true or false",
    ),
    "vocabulary clash": (
        "vocabulary.toml",
        'fields.accepts = { type = "id", fact = "accepts" }',
        'fields.accepts = { type = "id", fact = "color" }',
        None,
        "declared twice",
    ),
}


@pytest.mark.parametrize("case", list(BROKEN), ids=list(BROKEN))
def test_a_broken_package_is_refused_with_file_line_and_reason(tmp_path, case, capsys, monkeypatch):
    name, old, new, line, reason = BROKEN[case]
    folder = tmp_path / "block_sorting"
    shutil.copytree(TOY, folder)
    path = folder / name
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    with pytest.raises(TaskFileError) as info:
        model = load_model(folder)
        encode(model)
    assert info.value.path == path and reason in info.value.reason
    if line is not None:
        assert info.value.line == line
    assert main(["task", "check", str(folder)]) == 1
    err = capsys.readouterr().err
    assert str(path) in err and reason in err and "Traceback" not in err
    # a broken package never stops the others from being served
    monkeypatch.setenv(ENVIRONMENT, str(tmp_path))
    reload_tasks()
    try:
        assert "peg_and_ring" in installed_tasks() and "block_sorting" not in installed_tasks()
        assert folder in task_errors()
    finally:
        monkeypatch.delenv(ENVIRONMENT)
        reload_tasks()


def test_stale_artefacts_are_found_refused_and_rewritten(tmp_path, monkeypatch):
    folder = tmp_path / "block_sorting"
    shutil.copytree(TOY, folder)
    (folder / "rules.kb").write_text(
        (folder / "rules.kb").read_text().replace('"the hand is empty"', '"the hand is free"', 1)
    )
    assert sorted(p.name for p in stale(folder)) == ["task.lp", "task.owl"]
    assert main(["task", "compile", str(folder), "--check"]) == 1
    # an edited package is not served until it is compiled again
    monkeypatch.setenv(ENVIRONMENT, str(tmp_path))
    reload_tasks()
    try:
        assert "block_sorting" not in installed_tasks()
        assert "run surgkb task compile" in task_errors()[folder].reason
        assert sorted(p.name for p in write(folder)) == ["task.lp", "task.owl"]
        assert stale(folder) == []
        reload_tasks()
        assert installed_tasks()["block_sorting"].folder == folder.resolve()
    finally:
        monkeypatch.delenv(ENVIRONMENT)
        reload_tasks()


def _task_words() -> tuple[set[str], set[str]]:
    """The installed tasks' words: (distinctive ones, every one that code would quote).

    Every word is an action, a Decision parameter, a list part, a list's fixed keys, a
    value of an enum field other than the framework's action statuses, or a color of the
    task's scenarios. The distinctive ones (with an underscore, or 7 letters and more)
    are not English words: code may not name them at all.
    """
    quoted = set()
    for task in (get_task("peg_and_ring"), get_task("ring_transfer")):
        v = task.vocabulary
        quoted |= set(v.actions) | set(v.params)
        for part in v.parts.values():
            if part.kind == "list":
                quoted |= {part.name, *(part.keys or ())}
            quoted |= {x for f in part.fields if f.type == "enum" for x in f.values}
        quoted |= set(task.module("scenarios").COLORS)
    quoted -= set(STATUSES)
    return {n for n in quoted if "_" in n or len(n) >= 7}, quoted


#: A task's word in framework code, each with its reason: reading what the first wave
#: stored, before tasks were packages.
ALLOWED = {("service/episode.py", "ring")}


def test_no_task_knowledge_outside_the_task_packages():
    """No Python file of knowledge/ (outside knowledge/tasks/) or service/ names a task's
    actions, parameters, parts, arms, enum values or colors: not in code, not in a string."""
    distinctive, quoted = _task_words()
    assert {"move_and_grasp", "extract", "handover", "to_arm"} <= distinctive
    assert {"end", "drop", "ring", "rings", "arms", "left", "red", "closed"} <= quoted
    offenders = []
    for folder in ("knowledge", "service"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if (ROOT / "knowledge" / "tasks") in path.parents:
                continue
            name, text = str(path.relative_to(ROOT)), path.read_text()
            found = {n for n in distinctive if re.search(rf"\b{n}\b", text)}
            found |= {n for n in quoted if re.search(rf"[\"'`]{n}[\"'`]", text)}
            offenders += [f"{name}: {n}" for n in sorted(found) if (name, n) not in ALLOWED]
    assert offenders == []
