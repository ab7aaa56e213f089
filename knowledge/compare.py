"""Comparing the OWL and ASP planners: agreement, latency, scaling with the task, model size.

:func:`run` writes ``compare.json``, ``compare.md`` and ``latency.svg`` (log-log latency
against the task's size) into a folder; ``surgkb compare`` is its command line.

- Agreement on (a) the exhaustive 3-ring space, (b) observations recorded in trace
  files (JSON Lines, one observation or ``{"observation": ...}`` per line), (c) random
  observations of larger tasks. Two outcomes agree when both backends reject the
  observation with the same conflicts, or choose the same decision (``same_choice``).
- Latency per backend and mode (asp warm/cold; owl warm; owl cold, the paper's setup).
- Scaling: decision latency and process memory per backend for one task of size N (the
  objects the space's ``SIZE_UNIT`` names, e.g. rings and their pegs) per N (random states;
  the observations that follow a sequence share it, as in an episode), and the exponent k
  of a fit ``latency ~ N^k``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from knowledge import harness
from knowledge.backends import create_backend
from knowledge.bench import percentiles
from knowledge.harness import model_sizes
from knowledge.tasks import DEFAULT_TASK, get_task
from knowledge.types import (
    BackendUnavailable,
    Decision,
    InconsistentObservation,
    InvalidObservation,
    Observation,
)

logger = logging.getLogger(__name__)

PAPER_OWL_SIZE = {
    "logical_axioms": 113,
    "classes": 40,
    "object_properties": 14,
    "data_properties": 17,
}
#: --quick compares every QUICK_STRIDE-th state of the exhaustive 3-ring space.
QUICK_STRIDE = 100
#: A state space of more than WHOLE_SPACE states (peg-and-ring's 39,168 are compared whole)
#: is compared on a seeded sample of SPACE_SAMPLE states; the whole of it is
#: ``surgkb task check``'s job.
WHOLE_SPACE = 50_000
SPACE_SAMPLE = 5_000


def outcome(backend, observation: Observation) -> Decision | tuple[str, ...]:
    """The backend's decision, or its conflicts when it rejects the observation."""
    try:
        return backend.decide(observation)
    except InconsistentObservation as exc:
        return exc.conflicts


def _agree(a: Decision | tuple[str, ...], b: Decision | tuple[str, ...]) -> bool:
    if isinstance(a, Decision) and isinstance(b, Decision):
        return a.same_choice(b)
    return a == b


def _as_json(result: Decision | tuple[str, ...]) -> dict:
    return result.to_json() if isinstance(result, Decision) else {"conflicts": list(result)}


def agreement(backends: dict, observations: Iterable[Observation]) -> tuple[int, list[dict]]:
    """(states compared, disagreements) of the first backend against the others."""
    (first_name, first), *others = backends.items()
    states, disagreements = 0, []
    for observation in observations:
        states += 1
        reference = outcome(first, observation)
        for name, backend in others:
            other = outcome(backend, observation)
            if not _agree(reference, other):
                disagreements.append(
                    {
                        "observation": observation.to_json(),
                        first_name: _as_json(reference),
                        name: _as_json(other),
                    }
                )
    return states, disagreements


def trace_observations(folder: Path, task: str) -> list[Observation]:
    """Observations of ``task`` recorded in ``folder/**/*.jsonl`` (lines that are not
    valid observations of the task are skipped)."""
    found = []
    for path in sorted(Path(folder).rglob("*.jsonl")):
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                data = json.loads(line)
                data = data.get("observation", data) if isinstance(data, dict) else data
                found.append(Observation.from_json(data, task=task))
            except (json.JSONDecodeError, InvalidObservation, AttributeError):
                continue
    return found


def latency(backend, observations: Sequence[Observation]) -> dict[str, float]:
    """p50/p95/max decision wall time (ms) of ``backend`` over ``observations``, and the
    p50 of the process's CPU time per decision (all threads, the JVM's included): on a
    machine shared with other jobs, wall time grows with the load and CPU time does not."""
    samples, cpu = [], []
    for observation in observations:
        start, start_cpu = time.perf_counter(), time.process_time()
        outcome(backend, observation)
        samples.append((time.perf_counter() - start) * 1000.0)
        cpu.append((time.process_time() - start_cpu) * 1000.0)
    return {**percentiles(samples), "cpu_p50_ms": float(np.median(cpu)), "decisions": len(samples)}


def resident_mb() -> float:
    """This process's resident memory (MB), JVM included."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return math.nan


def fit_exponent(sizes: Sequence[int], values: Sequence[float]) -> float | None:
    """k of the least-squares fit ``log value = k log N + c`` (None with fewer than 2 N)."""
    if len(sizes) < 2:
        return None
    return float(np.polyfit(np.log(sizes), np.log(values), 1)[0])


#: Scaling-table column -> row key of Pellet's work per decision (owl rows only).
PELLET_COLUMNS = {
    "Pellet rule rounds": "rule_rounds",
    "Pellet Rete ms": "rete_ms",
    "Pellet tableau ms": "tableau_ms",
}


def _pellet_timers(backend, task: str) -> dict[str, tuple[float, int]] | None:
    timers = getattr(backend, "reasoner_timers", None)
    return timers(task) if timers is not None else None


def _pellet_work(before: dict | None, after: dict | None, decisions: int) -> dict:
    """Per decision, from Pellet's timers: rule rounds (Rete passes), the Rete's ms and the
    tableau's ms (completion without the Rete). Empty for a backend without them."""
    if before is None or after is None:
        return {}

    def spent(name: str) -> tuple[float, int]:
        total, count = after.get(name, (0.0, 0))
        total0, count0 = before.get(name, (0.0, 0))
        return total - total0, count - count0

    rete_ms, rounds = spent("rule-reteRun")
    complete_ms, _ = spent("complete")
    return {
        "rule_rounds": rounds / decisions,
        "rete_ms": rete_ms / decisions,
        "tableau_ms": (complete_ms - rete_ms) / decisions,
    }


def _make(name: str, mode: str, notes: list[str]):
    try:
        return create_backend(name, mode=mode)
    except BackendUnavailable as exc:
        notes.append(f"{name} {mode} unavailable: {exc}")
        return None


def run(
    sizes: Sequence[int] | None = None,
    out: Path | str = "out/compare",
    traces: Path | str | None = None,
    quick: bool = False,
    seed: int = 0,
    task: str = DEFAULT_TASK,
) -> dict:
    """Compare the backends on ``task`` and write ``compare.json``, ``compare.md``,
    ``latency.svg``.

    Parameters
    ----------
    sizes : sequence of int or None
        task sizes N (objects of the task's ``space.sample``) for the scaling study, each
        in [1, the space's ``MAX_OBJECTS``, 64 by default]; None: its ``SCALING_SIZES``.
    out : path
        output folder (created).
    traces : path or None
        folder of ``*.jsonl`` observation traces to include in the agreement.
    quick : bool
        every ``QUICK_STRIDE``-th exhaustive state, fewer random observations and samples.
    seed : int
        seed of the random observations.
    """
    package = get_task(task)
    space, scenarios = package.module("space"), package.module("scenarios")
    largest = getattr(space, "MAX_OBJECTS", 64)
    unit = getattr(space, "SIZE_UNIT", "objects")
    sizes = sorted({int(n) for n in (sizes or getattr(space, "SCALING_SIZES", ()))})
    if not sizes or sizes[0] < 1 or sizes[-1] > largest:
        raise ValueError(f"{unit} must be integers in [1, {largest}] for {task}, got {sizes}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    notes: list[str] = []
    warm = {name: _make(name, "warm", notes) for name in ("asp", "owl")}
    warm = {k: v for k, v in warm.items() if v is not None}

    sets = {}
    for size in harness.space_sizes(package):
        states = harness.space_states(package, size)
        name = "exhaustive" if size is None else f"exhaustive, {size} objects"
        if len(states) > WHOLE_SPACE:  # a seeded sample of a large space, in order
            picked = np.sort(rng.choice(len(states), SPACE_SAMPLE, replace=False))
            states, name = [states[int(i)] for i in picked], f"{name} (sampled)"
        sets[name] = list(states)[::QUICK_STRIDE] if quick else list(states)
    if traces is not None:
        sets["traces"] = trace_observations(Path(traces), task)
    per_n = 5 if quick else 40
    if space is not None:
        sets["random"] = [o for n in sizes for o in space.sample(rng, n, per_n)]

    agreement_rows, disagreements = {}, []
    for set_name, observations in sets.items():
        if len(warm) < 2:
            break
        states, found = agreement(warm, observations)
        agreement_rows[set_name] = {"states": states, "disagreements": len(found)}
        disagreements += [{"set": set_name, **d} for d in found]
    states = sum(r["states"] for r in agreement_rows.values())
    if len(warm) < 2:
        notes.append("agreement needs both backends; only " + ", ".join(warm) + " available")

    trace = (
        [step.observation for e in scenarios.episodes() for step in e.steps]
        if scenarios
        else sets["random"]
    )
    latency_ms = {}
    for name, mode in (("asp", "warm"), ("asp", "cold"), ("owl", "warm"), ("owl", "cold")):
        backend = warm.get(name) if mode == "warm" else _make(name, mode, notes)
        if backend is None:
            continue
        if (name, mode) == ("owl", "cold"):  # a JVM per decision: a few samples
            sample = trace[:1] if quick else trace[:: len(trace) // 10]
        else:
            sample = trace[::5] if quick else trace
        outcome(backend, sample[0])
        latency_ms[f"{name}/{mode}"] = latency(backend, sample)
        if mode == "cold":
            backend.close()

    scaling = []
    for name, backend in warm.items():
        for n in sizes if space is not None else ():
            observations = space.sample(rng, n, 5 if quick else 30, one_task=True)
            outcome(backend, observations[0])
            before = _pellet_timers(backend, task)
            stats = latency(backend, observations)
            scaling.append(
                {
                    "backend": name,
                    unit: n,
                    "p50_ms": stats["p50_ms"],
                    "p95_ms": stats["p95_ms"],
                    "cpu_p50_ms": stats["cpu_p50_ms"],
                    "rss_mb": resident_mb(),
                    **_pellet_work(before, _pellet_timers(backend, task), len(observations)),
                }
            )
    exponents = {
        name: fit_exponent(
            [r[unit] for r in scaling if r["backend"] == name],
            [r["p50_ms"] for r in scaling if r["backend"] == name],
        )
        for name in warm
    }
    for backend in warm.values():
        backend.close()

    report = {
        "task": task,
        "agreement": 1.0 if states == 0 else 1.0 - len(disagreements) / states,
        "states": states,
        "disagreements": len(disagreements),
        "sets": agreement_rows,
        "latency_ms": latency_ms,
        "size_unit": unit,
        "scaling": scaling,
        "exponents": exponents,
        "model_size": {**model_sizes(package), "paper_owl": PAPER_OWL_SIZE},
        "quick": quick,
        "notes": notes,
    }
    (out / "compare.json").write_text(json.dumps(report, indent=2))
    with (out / "disagreements.jsonl").open("w") as stream:
        for d in disagreements:
            stream.write(json.dumps(d) + "\n")
    (out / "latency.svg").write_text(loglog_svg(scaling, unit))
    (out / "compare.md").write_text(render_markdown(report))
    return report


def _table(header: Sequence[str], rows: Iterable[Sequence]) -> str:
    def cell(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def render_markdown(report: dict) -> str:
    """The report's tables and a short reading of the numbers."""
    parts = [f"# surgkb: OWL (Pellet) vs ASP (clingo), task {report['task']}\n\n## Agreement\n\n"]
    parts.append(
        _table(
            ["set", "states", "disagreements"],
            [(k, v["states"], v["disagreements"]) for k, v in report["sets"].items()],
        )
    )
    parts.append(f"\nOverall agreement {report['agreement']:.4f} over {report['states']} states.\n")
    parts.append("\n## Latency per decision (ms, in-process)\n\n")
    parts.append(
        _table(
            ["backend/mode", "decisions", "p50", "p95", "max", "CPU p50"],
            [
                (k, v["decisions"], v["p50_ms"], v["p95_ms"], v["max_ms"], v["cpu_p50_ms"])
                for k, v in report["latency_ms"].items()
            ],
        )
    )
    parts.append(
        "\nCPU p50 is this process's CPU time per decision, all its threads (the warm JVM's"
        " included); owl cold runs Pellet in a child `java` process, which it does not count.\n"
    )
    unit = report["size_unit"]
    parts.append(f"\n## Scaling with the number of {unit}\n\n![latency](latency.svg)\n\n")
    parts.append(
        _table(
            ["backend", unit, "p50 ms", "p95 ms", "CPU p50 ms", "RSS MB", *PELLET_COLUMNS],
            [
                [r["backend"], r[unit], r["p50_ms"], r["p95_ms"], r["cpu_p50_ms"], r["rss_mb"]]
                + [r.get(k, "") for k in PELLET_COLUMNS.values()]
                for r in report["scaling"]
            ],
        )
    )
    parts.append(
        "\nThe Pellet columns are per decision, from Pellet's own timers (ms resolution): "
        "Pellet applies the SWRL rules in rounds, each a pass of their Rete network and a "
        "tableau completion of the whole ABox.\n"
    )
    for name, k in report["exponents"].items():
        if k is not None:
            parts.append(f"\n{name}: latency grows like N^{k:.2f}.\n")
    size = report["model_size"]
    parts.append(f"\n## Task-model size ({report['task']})\n\n")
    kb, asp = size["rules_kb"], size["asp"]
    parts.append(
        f"rules.kb: {kb['rules']} rules ({kb['preconditions']} preconditions), "
        f"{kb['definitions']} definitions, {kb['conflicts']} conflicts.\n\n"
        f"ASP (task.lp): {asp['rules']} rules ({asp['statements']} statements).\n\n"
    )
    parts.append(
        "OWL (task.owl): " + ", ".join(f"{k} {v}" for k, v in size["owl"].items()) + "\n\n"
    )
    parts.append(
        "Paper's ontology: " + ", ".join(f"{k} {v}" for k, v in size["paper_owl"].items()) + "\n"
    )
    parts.append("\n## Which backend\n\n" + _advice(report) + "\n")
    for note in report["notes"]:
        parts.append(f"\n- {note}")
    return "".join(parts) + "\n"


def _advice(report: dict) -> str:
    lat = report["latency_ms"]
    if "asp/warm" not in lat or "owl/warm" not in lat:
        return "Only one backend was measured."
    asp, owl = lat["asp/warm"]["p50_ms"], lat["owl/warm"]["p50_ms"]
    asp_cpu, owl_cpu = lat["asp/warm"]["cpu_p50_ms"], lat["owl/warm"]["cpu_p50_ms"]
    text = (
        f"Both backends agree on {report['agreement']:.2%} of {report['states']} states. "
        f"ASP decides in {asp:.2g} ms (p50; {asp_cpu:.2g} ms of CPU), OWL warm in {owl:.2g} ms "
        f"({owl_cpu:.2g} ms of CPU), {owl / asp:.0f} times slower"
    )
    if "owl/cold" in lat:
        text += f"; OWL cold (a JVM per call, the paper's setup) takes {lat['owl/cold']['p50_ms']:.0f} ms"
    exps, unit = report["exponents"], report["size_unit"]
    if exps.get("asp") is not None and exps.get("owl") is not None:
        text += (
            f". With N {unit} ASP grows like N^{exps['asp']:.2f} and OWL like N^{exps['owl']:.2f}"
        )
    largest = max(
        (r for r in report["scaling"] if r.get("rule_rounds")),
        key=lambda r: r[unit],
        default=None,
    )
    if largest is not None:
        text += (
            f"; at {largest[unit]} {unit} Pellet runs {largest['rule_rounds']:.0f} rounds of rules "
            f"per decision ({largest['tableau_ms']:.0f} ms of tableau, {largest['rete_ms']:.0f} ms "
            "of Rete): SWRL has no negation or aggregates, so the compiler's universals walk "
            "a tree over the listed objects, one level per round"
        )
    return text + (
        ". Choose ASP inside a control loop or for larger tasks; choose OWL when the task model "
        "must be shared as a standard ontology (RDF tooling, SPARQL, Protégé) and a few ms per "
        "decision are affordable."
    )


def loglog_svg(scaling: list[dict], unit: str, width: int = 480, height: int = 320) -> str:
    """A log-log plot of p50 latency against N ``unit``, one polyline per backend (plain SVG)."""
    if not scaling:
        return f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}"></svg>'
    xs = [math.log10(r[unit]) for r in scaling]
    ys = [math.log10(max(r["p50_ms"], 1e-3)) for r in scaling]
    x0, x1 = min(xs), max(xs) + 1e-9
    y0, y1 = math.floor(min(ys)), math.ceil(max(ys) + 1e-9)
    pad = 50

    def px(x, y):
        return (
            pad + (x - x0) / (x1 - x0) * (width - 2 * pad),
            height - pad - (y - y0) / max(y1 - y0, 1e-9) * (height - 2 * pad),
        )

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        'font-family="sans-serif" font-size="11">',
        f'<rect width="{width}" height="{height}" fill="white"/>',
    ]
    for decade in range(y0, y1 + 1):
        _, y = px(x0, decade)
        parts.append(
            f'<line x1="{pad}" x2="{width - pad}" y1="{y:.1f}" y2="{y:.1f}" stroke="#ddd"/>'
        )
        parts.append(f'<text x="5" y="{y + 4:.1f}">{10.0**decade:g} ms</text>')
    for n in sorted({r[unit] for r in scaling}):
        x, _ = px(math.log10(n), y0)
        parts.append(f'<text x="{x - 6:.1f}" y="{height - pad + 15}">{n}</text>')
    parts.append(f'<text x="{width / 2 - 30}" y="{height - 10}">{unit} N (log)</text>')
    colors = {"asp": "#1f77b4", "owl": "#d62728"}
    for i, name in enumerate(sorted({r["backend"] for r in scaling})):
        rows = sorted((r for r in scaling if r["backend"] == name), key=lambda r: r[unit])
        points = " ".join(
            "{:.1f},{:.1f}".format(*px(math.log10(r[unit]), math.log10(max(r["p50_ms"], 1e-3))))
            for r in rows
        )
        color = colors.get(name, "#333")
        parts.append(f'<polyline points="{points}" fill="none" stroke="{color}" stroke-width="2"/>')
        parts.append(f'<text x="{width - pad + 5}" y="{pad + 15 * i}" fill="{color}">{name}</text>')
    parts.append("</svg>")
    return "\n".join(parts)
