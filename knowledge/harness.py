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

import functools
import logging
import multiprocessing
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import numpy as np

from knowledge.backends import create_backend
from knowledge.tasks import Task, add_task_dir, get_task, installed_tasks
from knowledge.types import Decision, InconsistentObservation, Observation

logger = logging.getLogger(__name__)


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

    def merge(self, other: Differential, keep: int = 5) -> None:
        """Add ``other``'s counts (its kept examples while fewer than ``keep`` are)."""
        self.states += other.states
        self.rejected += other.rejected
        for mine, theirs in (
            (self.disagreements, other.disagreements),
            (self.checker, other.checker),
        ):
            for entry in theirs:
                mine.append(entry if sum(1 for e in mine if e) < keep else {})
        for action, n in other.actions.items():
            self.actions[action] = self.actions.get(action, 0) + n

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


def space_sizes(task: Task) -> tuple[int | None, ...]:
    """The sizes of the task's finite state space (its ``space.SIZES``; ``(None,)`` for a
    space without sizes, ``()`` for a task without one)."""
    space = task.module("space")
    return () if space is None else tuple(getattr(space, "SIZES", (None,)))


def space_states(task: Task, size: int | None) -> Sequence[Observation]:
    """The ``size`` space's states in order: the package's ``space.StateSpace(size)`` when
    it has one (built on demand), else its ``exhaustive()`` listed, once per process."""
    space = task.module("space")
    indexed = getattr(space, "StateSpace", None)
    if indexed is not None:
        return indexed() if size is None else indexed(size)
    return _listed(space, size)


@functools.cache
def _listed(space: ModuleType, size: int | None) -> tuple[Observation, ...]:
    # Each state is parsed and validated as a client's would be (peg-and-ring's 39,168
    # take some 7 s): the differential, the checker and compare share one listing.
    return tuple(space.exhaustive() if size is None else space.exhaustive(size))


@dataclass
class Sweep:
    """One size of a state space swept: asp and the checker on the states of the stride,
    asp and owl on the seeded sample among them."""

    size: int | None
    count: int
    checked: Differential
    compared: Differential | None
    seconds: float


def sweep(
    task: Task,
    size: int | None,
    *,
    every: int = 1,
    owl_sample: int | None = 0,
    seed: int = 0,
    workers: int = 1,
    backends: dict | None = None,
) -> Sweep:
    """The differential over the ``size`` space: every ``every``-th state (from a seeded
    offset) decided by asp and judged by the checker, and ``owl_sample`` of them (seeded;
    None: all) decided by owl too. ``workers`` > 1 deals the states out to processes,
    each with its own backends; with one, the given ``backends`` (or fresh ones) decide
    in this process."""
    count = len(space_states(task, size))
    rng = np.random.default_rng(seed)
    offset = int(rng.integers(every)) if every > 1 else 0
    chosen = range(offset, count, every)
    if owl_sample is None or owl_sample >= len(chosen):
        owl = set(chosen)
    else:
        owl = {chosen[i] for i in rng.choice(len(chosen), owl_sample, replace=False)}
    start = time.perf_counter()
    shares = [(task.folder, task.name, size, chosen[w::workers], owl) for w in range(workers)]
    if workers == 1:
        results = [_sweep_share(*shares[0], backends=backends)]
    else:
        level = logging.getLogger().getEffectiveLevel()
        with multiprocessing.get_context("spawn").Pool(
            workers, initializer=_log_at, initargs=(level,)
        ) as pool:
            results = pool.starmap(_sweep_share, shares)
    checked, compared = Differential(), Differential() if owl else None
    for share_checked, share_compared in results:
        checked.merge(share_checked)
        if compared is not None:
            compared.merge(share_compared)
    seconds = time.perf_counter() - start
    checked.seconds = seconds
    if compared is not None:
        compared.seconds = seconds
    return Sweep(size, count, checked, compared, seconds)


def _log_at(level: int) -> None:
    """A sweep worker logs (its progress) at the level of the process that started it."""
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")


def _sweep_share(
    folder: Path,
    name: str,
    size: int | None,
    indices: range,
    owl: set[int],
    backends: dict | None = None,
) -> tuple[Differential, Differential]:
    """One worker's share of :func:`sweep`: the differentials of its states."""
    if name not in installed_tasks():  # a worker process: the package's folder is new here
        add_task_dir(folder)
    task = get_task(name)
    states = space_states(task, size)
    if backends is None:
        backends = backends_for(owl=any(i in owl for i in indices))
    checked, compared = Differential(), Differential()
    for n, i in enumerate(indices, start=1):
        checked.merge(differential(task, [states[i]], {"asp": backends["asp"]}))
        if i in owl:
            compared.merge(differential(task, [states[i]], backends))
        if n % 5000 == 0:
            logger.info("%s, size %s: %d of %d states", name, size, n, len(indices))
    return checked, compared


@dataclass(frozen=True)
class Step:
    """One scripted observation and the decision the rules prescribe for it (``expect``:
    the decision's parameters that must have these values). A package's ``scenarios``
    module lists them in :class:`Episode` s."""

    observation: Observation
    action: str
    expect: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Episode:
    name: str
    steps: tuple[Step, ...]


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
