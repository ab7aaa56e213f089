"""Checking a task package: scenarios, the exhaustive differential, model sizes.

:func:`check_package` is what ``surgkb task check DIR`` runs on a task package (and what
the tests run on the installed ones): the compiled artefacts must be fresh, both backends
must load them, every scripted episode must be decided as its steps expect, and on the
task's finite state space (its ``space.exhaustive()``) the ASP and OWL backends must give
the same outcome -- the same Decision, ``because`` included, or the same conflicts --
and the package's hand-written checker must accept every decision and name the same
conflicts. Only outcomes are compared: latency lives in ``surgkb bench``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

from knowledge.backends import create_backend
from knowledge.tasks import Task
from knowledge.types import Decision, InconsistentObservation, Observation


def outcome(backend, observation: Observation) -> dict:
    """The backend's Decision (without latency and backend name) or its conflicts."""
    try:
        decision = backend.decide(observation).to_json()
    except InconsistentObservation as exc:
        return {"conflicts": list(exc.conflicts)}
    decision.pop("elapsed_ms")
    decision.pop("backend")
    return decision


def checker_problems(task: Task, observation: Observation, result: dict) -> list[str]:
    """What the task's hand-written checker objects to in ``result`` (empty: agrees)."""
    checker = task.module("checker")
    if checker is None:
        return []
    if "conflicts" in result:
        expected = list(checker.conflicts(observation))
        return [] if expected == result["conflicts"] else [f"checker names conflicts {expected}"]
    return list(checker.check(observation, Decision.from_json(result)))


@dataclass
class Differential:
    """The outcome of comparing the backends (and the checker) over a set of states."""

    states: int = 0
    rejected: int = 0
    disagreements: list[dict] = field(default_factory=list)
    checker: list[dict] = field(default_factory=list)
    actions: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return {
            "states": self.states,
            "rejected": self.rejected,
            "disagreements": len(self.disagreements),
            "checker_problems": len(self.checker),
            "actions": dict(sorted(self.actions.items())),
            "seconds": round(self.seconds, 1),
        }


def differential(
    task: Task,
    observations: Iterable[Observation],
    backends: dict,
    *,
    keep: int = 5,
    progress: Callable[[int], None] | None = None,
) -> Differential:
    """Every backend's outcome on each observation, compared with the first's and with
    the checker's verdict (the first ``keep`` disagreements of each kind are kept)."""
    (first_name, first), *others = backends.items()
    result = Differential()
    start = time.perf_counter()
    for observation in observations:
        result.states += 1
        reference = outcome(first, observation)
        if "conflicts" in reference:
            result.rejected += 1
        else:
            result.actions[reference["action"]] = result.actions.get(reference["action"], 0) + 1
        problems = checker_problems(task, observation, reference)
        if problems and len(result.checker) < keep:
            result.checker.append(
                {"observation": observation.to_json(), first_name: reference, "checker": problems}
            )
        elif problems:
            result.checker.append({})
        for name, backend in others:
            other = outcome(backend, observation)
            if other != reference:
                entry = {"observation": observation.to_json(), first_name: reference, name: other}
                result.disagreements.append(entry if len(result.disagreements) < keep else {})
        if progress is not None:
            progress(result.states)
    result.seconds = time.perf_counter() - start
    return result


def scenario_failures(task: Task, backend) -> Iterator[str]:
    """Each step of the package's scripted episodes that ``backend`` decides otherwise."""
    scenarios = task.module("scenarios")
    if scenarios is None:
        return
    for episode in scenarios.episodes():
        for i, step in enumerate(episode.steps):
            got = outcome(backend, step.observation)
            wanted = {"action": step.action, **step.expect}
            have = {k: got.get(k) for k in wanted}
            if "conflicts" in got or have != wanted:
                yield f"{episode.name}, step {i}: expected {wanted}, got {got}"


def model_sizes(task: Task) -> dict:
    """Sizes of the generated models: ASP rules, SWRL rules and the ontology's counts."""
    from knowledge.compiler import asp
    from knowledge.compiler.owl import encode
    from knowledge.owl.metrics import ontology_metrics

    text = task.asp_path.read_text(encoding="utf-8")
    statements = [line for line in text.splitlines() if line and not line.startswith("%")]
    return {
        "rules_kb": {
            "rules": len(task.model.rules),
            "preconditions": sum(len(p.items) for p in task.model.rules),
            "definitions": sum(len(d.definitions) for d in task.model.defined.values()),
            "conflicts": len(task.model.conflicts),
        },
        "asp": {
            "statements": len(statements),
            "rules": sum(1 for line in statements if ":-" in line),
            "measured": asp.measured(task.model),
        },
        "owl": {
            **ontology_metrics(task.owl_path),
            "swrl_rules_encoded": len(encode(task.model).rules),
        },
    }


def backends_for(owl: bool) -> dict:
    found = {"asp": create_backend("asp")}
    if owl:
        found["owl"] = create_backend("owl")
    return found
