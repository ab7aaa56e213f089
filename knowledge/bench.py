"""Decision latency per backend and mode over the scripted episodes (``surgkb bench knowledge``).

Every step of :func:`knowledge.scenarios.episodes` is decided in-process; the rows
give p50/p95/max of the wall time per decision. ``owl`` cold starts a JVM per call
(the paper's configuration), so it runs on a subset of the steps. When the OWL
backend reports it, Pellet's classification time of the ontology is printed next
to the paper's 258 ms.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from knowledge.backends import create_backend
from knowledge.scenarios import episodes
from knowledge.types import BackendUnavailable

logger = logging.getLogger(__name__)

PAPER_CLASSIFICATION_MS = 258.0
#: (backend, mode, steps used in quick mode, steps used in full mode; None = all)
CONFIGURATIONS = (
    ("asp", "warm", None, None),
    ("asp", "cold", None, None),
    ("owl", "warm", None, None),
    ("owl", "cold", 3, 20),
)


def percentiles(samples_ms: list[float]) -> dict[str, float]:
    """p50, p95 and max of latencies in milliseconds."""
    values = np.asarray(samples_ms, dtype=float)
    return {
        "p50_ms": float(np.percentile(values, 50)),
        "p95_ms": float(np.percentile(values, 95)),
        "max_ms": float(values.max()),
    }


def time_decisions(backend, observations, repeats: int) -> tuple[list[float], float]:
    """Wall time (ms) of ``backend.decide`` per observation over ``repeats`` passes, and the
    mean process CPU time (ms, all threads, JVM included) per decision."""
    samples = []
    cpu_start = time.process_time()
    for _ in range(repeats):
        for observation in observations:
            start = time.perf_counter()
            backend.decide(observation)
            samples.append((time.perf_counter() - start) * 1000.0)
    return samples, (time.process_time() - cpu_start) * 1000.0 / len(samples)


def run(quick: bool) -> dict:
    """The knowledge benchmark: ``{"title", "rows", "notes"}``."""
    observations = [step.observation for episode in episodes() for step in episode.steps]
    rows, notes = [], []
    for name, mode, quick_steps, full_steps in CONFIGURATIONS:
        steps = quick_steps if quick else full_steps
        subset = (
            observations
            if steps is None
            else observations[:: max(1, len(observations) // steps)][:steps]
        )
        try:
            backend = create_backend(name, mode=mode)
        except BackendUnavailable as exc:
            notes.append(f"{name} {mode}: unavailable ({exc})")
            continue
        try:
            backend.decide(subset[0])  # warm-up: imports, JVM start, ontology load
            repeats = 1 if quick or steps is not None else 5
            samples, cpu_ms = time_decisions(backend, subset, repeats)
            info = backend.info()
        finally:
            backend.close()
        rows.append(
            {
                "backend": name,
                "mode": mode,
                "decisions": len(samples),
                **percentiles(samples),
                "cpu_mean_ms": cpu_ms,
            }
        )
        classification = info.get("classification_ms")
        if classification is not None:
            notes.append(
                f"Pellet classification of the task ontology ({name} {mode}): "
                f"{classification:.1f} ms (paper: {PAPER_CLASSIFICATION_MS:.0f} ms on a 3.5 GHz Xeon)."
            )
    notes.append(
        f"{len(observations)} observations from {len(episodes())} scripted episodes; "
        "owl cold starts one JVM per decision and runs on a subset. cpu_mean_ms is process CPU "
        "time per decision (robust when other work shares the cores; a cold JVM's own CPU is "
        "not counted)."
    )
    return {
        "title": "Knowledge: decision latency per backend and mode",
        "rows": rows,
        "notes": notes,
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(quick=False), indent=2))
