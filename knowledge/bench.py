"""Decision latency per backend and mode (``surgkb bench knowledge [--task T]``).

Two sets of observations, decided in-process:

- *random*: consistent states of the task's space drawn by its ``space.sample`` --
  every observation on a fresh random layout with random facts (the order, grippers,
  last action, tracking), so nothing repeats between decisions; observations a backend
  rejects as inconsistent are drawn again. The sizes are the task's ``BENCH_SIZES``
  (peg-and-ring: 3 and 50 rings).
- *scripted*: every step of the task's scripted episodes.

The rows give p50/p95/max of the wall time per decision, the mean CPU time of the
process per decision (which other load on the machine inflates far less) and, for the
warm OWL backend, Pellet's rule rounds per decision (passes of its Rete network over the
SWRL rules, from Pellet's own timers). ``owl`` cold starts a JVM per call (the paper's
configuration), so it runs on a few observations.
"""

from __future__ import annotations

import contextlib
import logging
import time

import numpy as np

from knowledge.backends import create_backend
from knowledge.tasks import DEFAULT_TASK, get_task
from knowledge.types import BackendUnavailable, InconsistentObservation

logger = logging.getLogger(__name__)

PAPER_CLASSIFICATION_MS = 258.0
#: (backend, mode, observations at most in quick mode, in full mode; None = all)
CONFIGURATIONS = (
    ("asp", "warm", 60, None),
    ("asp", "cold", 20, 200),
    ("owl", "warm", 20, None),
    ("owl", "cold", 2, 10),
)
RANDOM_PER_SIZE = 300
SEED = 20261216


def percentiles(samples_ms: list[float]) -> dict[str, float]:
    """p50, p95 and max of latencies in milliseconds."""
    values = np.asarray(samples_ms, dtype=float)
    return {
        "p50_ms": float(np.percentile(values, 50)),
        "p95_ms": float(np.percentile(values, 95)),
        "max_ms": float(values.max()),
    }


def time_decisions(backend, observations) -> tuple[list[float], float]:
    """Wall time (ms) of ``backend.decide`` per observation, and the mean process CPU
    time (ms, all threads, the JVM's included) per decision."""
    samples = []
    cpu_start = time.process_time()
    for observation in observations:
        start = time.perf_counter()
        # a scripted step may be rejected on purpose; it still costs a decision
        with contextlib.suppress(InconsistentObservation):
            backend.decide(observation)
        samples.append((time.perf_counter() - start) * 1000.0)
    return samples, (time.process_time() - cpu_start) * 1000.0 / len(samples)


def consistent_sample(task, size: int, count: int, seed: int) -> list:
    """``count`` random observations of ``size`` objects that the task's checker finds
    consistent (drawn by the task's ``space.sample``)."""
    space, checker = task.module("space"), task.module("checker")
    rng = np.random.default_rng([seed, size])
    found: list = []
    while len(found) < count:
        for observation in space.sample(rng, size, count):
            if checker is None or not checker.conflicts(observation):
                found.append(observation)
    return found[:count]


def _rounds(backend, task: str):
    timers = getattr(backend, "reasoner_timers", None)
    found = timers(task) if timers is not None else None
    return None if found is None else found.get("rule-reteRun", (0.0, 0))[1]


def run(quick: bool, task: str = DEFAULT_TASK) -> dict:
    """The knowledge benchmark: ``{"title", "rows", "notes"}``."""
    package = get_task(task)
    space, scenarios = package.module("space"), package.module("scenarios")
    sizes = getattr(space, "BENCH_SIZES", (3,)) if space is not None else ()
    count = 30 if quick else RANDOM_PER_SIZE
    sets = {f"random, {n} objects": consistent_sample(package, n, count, SEED) for n in sizes}
    if scenarios is not None:
        sets["scripted"] = [step.observation for e in scenarios.episodes() for step in e.steps]
    rows, notes = [], []
    for name, mode, quick_limit, full_limit in CONFIGURATIONS:
        limit = quick_limit if quick else full_limit
        try:
            backend = create_backend(name, mode=mode)
        except BackendUnavailable as exc:
            notes.append(f"{name} {mode}: unavailable ({exc})")
            continue
        try:
            for set_name, observations in sets.items():
                subset = (
                    observations
                    if limit is None
                    else observations[:: max(1, len(observations) // limit)][:limit]
                )
                time_decisions(backend, subset[:1])  # warm-up: imports, JVM start, ontology load
                before = _rounds(backend, task)
                samples, cpu_ms = time_decisions(backend, subset)
                after = _rounds(backend, task)
                rows.append(
                    {
                        "backend": name,
                        "mode": mode,
                        "observations": set_name,
                        "decisions": len(samples),
                        **percentiles(samples),
                        "cpu_mean_ms": cpu_ms,
                        "pellet_rounds": None
                        if before is None
                        else (after - before) / len(samples),
                    }
                )
        finally:
            backend.close()
    notes.append(
        f"Task {task}. random: {count} consistent states per size from the task's space.sample "
        f"(seed {SEED}), a new random layout for every observation; scripted: the steps of "
        "the task's scripted episodes. owl cold starts one JVM per decision and runs on a "
        "subset; its JVM's CPU is not counted in cpu_mean_ms. pellet_rounds: passes of "
        "Pellet's Rete network over the SWRL rules per decision (Pellet's timers)."
    )
    return {
        "title": "Knowledge: decision latency per backend and mode",
        "rows": rows,
        "notes": notes,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=False), indent=2))
