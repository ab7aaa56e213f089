"""Many seeded episodes in parallel: success rates per backend and fault.

Every episode is a pure function of ``(backend, inject, seed, config)``: the
simulation runs in simulated time and the service's answers depend only on the
observations, so the per-seed results do not depend on how many worker
processes run them, nor in which order. A local process pool (``spawn``: one
fresh pybullet client per process) is the default; with ``ray_address`` each
episode is a Ray task (``surgkb[ray]``, an optional extra): ``"local"`` starts a
cluster of its own for the evaluation and stops it after, ``"auto"`` or
``"HOST:PORT"`` join a running one. Results come back as the tasks' return
values (plain JSON-able dicts) to the process that started the evaluation,
which writes every file.

An evaluation folder holds ``run.json`` (what was asked, and the git commit of the code
that ran it) from the start and ``episodes.jsonl`` growing by each episode as it ends;
:func:`merge_runs` joins several such folders (seed ranges run apart, runs stopped early)
into one summary, refusing episodes that disagree or runs of different code.

All episodes share one reasoning service, the one at ``service_url`` (``surgkb eval``
starts a private one when given none).
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import multiprocessing
import statistics
import subprocess
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

from sim.episode import INJECTIONS, EpisodeConfig, run_episode
from sim.worker import ServiceClient

logger = logging.getLogger(__name__)

BACKEND_NAMES = ("asp", "owl")

# Fields of an episode result that depend on the wall clock or the service, not on the seed.
NONDETERMINISTIC_FIELDS = frozenset(
    {
        "wall_time",
        "latency_ms",
        "reasoner_ms",
        "real_time_factor",
        "session",
        "service_retries",
        "stages",
    }
)


@dataclass(frozen=True)
class EvalTask:
    """One episode of an evaluation (picklable, sent to a pool process)."""

    config: EpisodeConfig
    service_url: str
    service_token: str | None = None  # None: the worker's own SURGKB_TOKEN, if any


def _run_task(task: EvalTask) -> dict:
    with ServiceClient(task.service_url, token=task.service_token) as client:
        result = run_episode(
            task.config, service_url=task.service_url, client=client, keep_trajectories=False
        )
    return result.summary()


def deterministic_part(result: dict) -> dict:
    """An episode result without the fields that depend on the wall clock or the service."""
    return {k: v for k, v in result.items() if k not in NONDETERMINISTIC_FIELDS}


def _without_backend(value):
    """``value`` with every ``backend`` key dropped, recursively."""
    if isinstance(value, dict):
        return {k: _without_backend(v) for k, v in value.items() if k != "backend"}
    if isinstance(value, list):
        return [_without_backend(v) for v in value]
    return value


def episode_digest(result: dict) -> str:
    """A short hash of the episode itself: equal for the same episode on any backend (see
    :func:`same_across_backends`), different when anything the seed determines differs."""
    text = json.dumps(_without_backend(deterministic_part(result)), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def same_across_backends(results: Iterable[dict]) -> dict[str, dict[str, int]]:
    """Per fault: the seeds run on several backends, and how many gave identical episodes.

    An episode is a function of its decisions, and the backends decide alike (the knowledge
    layer's differential test), so a seed must give the same episode on every backend: the
    same decisions at the same simulated times and the same final poses. Only the wall
    clock, the service's answers' timings and the backend's name may differ.
    """
    by_seed: dict[tuple[str, int], list[str]] = {}
    for result in results:
        by_seed.setdefault((result["inject"], result["seed"]), []).append(episode_digest(result))
    counts: dict[str, dict[str, int]] = {}
    for (inject, _), digests in sorted(by_seed.items()):
        if len(digests) < 2:
            continue
        row = counts.setdefault(inject, {"seeds": 0, "identical": 0})
        row["seeds"] += 1
        row["identical"] += len(set(digests)) == 1
    return counts


def make_tasks(
    backends: Sequence[str],
    injects: Sequence[str],
    episodes: int,
    seed: int,
    base: EpisodeConfig,
    service_url: str,
    service_token: str | None = None,
) -> list[EvalTask]:
    """The evaluation's episodes: seeds ``seed .. seed + episodes - 1`` per backend and fault."""
    for backend in backends:
        if backend not in BACKEND_NAMES:
            raise ValueError(f"backends must be in {list(BACKEND_NAMES)}, got {backend!r}")
    for inject in injects:
        if inject not in INJECTIONS:
            raise ValueError(f"injects must be in {list(INJECTIONS)}, got {inject!r}")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    return [
        EvalTask(
            config=EpisodeConfig(
                backend=backend,
                seed=seed + i,
                inject=inject,
                control_period=base.control_period,
                max_time=base.max_time,
                hold_timeout=base.hold_timeout,
                task=base.task,
                drop_during=base.drop_during,
            ),
            service_url=service_url,
            service_token=service_token,
        )
        for backend in backends
        for inject in injects
        for i in range(episodes)
    ]


def _ray_map(tasks: list[EvalTask], address: str, workers: int) -> Iterator[dict]:
    """Each episode a Ray task of one CPU; results in the order they finish.

    ``"local"`` starts a cluster of ``workers`` CPUs (no dashboard) and shuts it down after;
    ``"auto"`` / ``"HOST:PORT"`` connect to a running cluster, whose CPUs set how many
    episodes run at once. A process already connected to Ray uses that connection.
    """
    try:
        import ray
    except ImportError as exc:
        raise RuntimeError("--ray needs Ray: pip install 'surgkb[ray]'") from exc
    started_here = not ray.is_initialized()
    if started_here:
        if address == "local":
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    try:
        run = ray.remote(num_cpus=1)(_run_task)
        pending = [run.remote(task) for task in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started_here:
            ray.shutdown()


def _map(tasks: list[EvalTask], workers: int, ray_address: str | None) -> Iterator[dict]:
    if ray_address is not None:
        yield from _ray_map(tasks, ray_address, workers)
        return
    if workers == 1:
        yield from map(_run_task, tasks)
        return
    pool = multiprocessing.get_context("spawn").Pool(processes=workers)
    try:
        yield from pool.imap_unordered(_run_task, tasks)
    finally:
        pool.terminate()
        pool.join()


def run_tasks(
    tasks: list[EvalTask],
    workers: int = 2,
    ray_address: str | None = None,
    progress: bool = True,
    on_result: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Run the episodes; results sorted by ``(backend, inject, seed)``. ``on_result`` is
    called with each episode's result as it ends."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    results = _map(tasks, workers, ray_address)
    if progress:
        from tqdm import tqdm

        results = tqdm(results, total=len(tasks), unit="episode", desc="eval")
    collected = []
    for result in results:
        collected.append(result)
        if on_result is not None:
            on_result(result)
    return sorted(collected, key=lambda r: (r["backend"], r["inject"], r["seed"]))


def _percentile(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, round(q / 100.0 * (len(ordered) - 1))))
    return ordered[index]


def summarize(results: Iterable[dict]) -> list[dict]:
    """One row per ``(backend, inject)``: success rate, recoveries, times, latencies."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for result in results:
        groups.setdefault((result["backend"], result["inject"]), []).append(result)
    rows = []
    for (backend, inject), items in sorted(groups.items()):
        latencies = [v for r in items for v in r["latency_ms"]]
        reasoner = [v for r in items for v in r["reasoner_ms"]]
        rings_placed = sum(r["rings_on_peg"] for r in items)
        rows.append(
            {
                "backend": backend,
                "inject": inject,
                "episodes": len(items),
                "success": sum(r["success"] for r in items),
                "success_rate": sum(r["success"] for r in items) / len(items),
                "faults_injected": sum(r["fault_injected"] for r in items),
                "recoveries": sum(r["recoveries"] for r in items),
                "retargets": sum(r["retargets"] for r in items),
                "sim_s_per_ring": (
                    sum(r["sim_time"] for r in items) / rings_placed if rings_placed else None
                ),
                "wall_s_per_episode": statistics.fmean(r["wall_time"] for r in items),
                "decision_p50_ms": _percentile(latencies, 50),
                "decision_p99_ms": _percentile(latencies, 99),
                "reasoner_p50_ms": _percentile(reasoner, 50),
            }
        )
        if all("handovers" in r for r in items):  # ring_transfer: attempted, and completed
            rows[-1]["handovers_per_episode"] = statistics.fmean(r["handovers"] for r in items)
            rows[-1]["handovers_done_per_episode"] = statistics.fmean(
                r["handovers_done"] for r in items
            )
    return rows


def markdown_table(rows: list[dict]) -> str:
    """The summary rows as a markdown table."""
    headers = {
        "backend": "backend",
        "inject": "fault",
        "episodes": "episodes",
        "success": "success",
        "success_rate": "rate",
        "faults_injected": "faults fired",
        "recoveries": "recoveries",
        "handovers_per_episode": "hand-overs / episode",
        "handovers_done_per_episode": "completed / episode",
        "retargets": "re-targets",
        "sim_s_per_ring": "sim s / ring",
        "wall_s_per_episode": "wall s / episode",
        "decision_p50_ms": "decision p50 ms",
        "decision_p99_ms": "decision p99 ms",
        "reasoner_p50_ms": "reasoner p50 ms",
    }
    headers = {key: title for key, title in headers.items() if all(key in row for row in rows)}
    lines = ["| " + " | ".join(headers.values()) + " |", "|" + "---|" * len(headers)]
    for row in rows:
        cells = []
        for key in headers:
            value = row[key]
            if key == "success_rate":
                cells.append(f"{100 * value:.1f} %")
            elif isinstance(value, float):
                cells.append(f"{value:.3g}")
            else:
                cells.append("—" if value is None else str(value))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_summary(rows: list[dict], results: list[dict], path: Path) -> None:
    """Success rate per backend and fault, and the distribution of decision latency."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_rate, ax_latency) = plt.subplots(1, 2, figsize=(10, 4))
    labels = [f"{r['backend']}\n{r['inject']}" for r in rows]
    ax_rate.bar(labels, [100 * r["success_rate"] for r in rows], color="tab:green")
    for i, row in enumerate(rows):
        ax_rate.text(i, 50, f"{row['success']}/{row['episodes']}", ha="center", color="white")
    ax_rate.axhline(99, color="k", lw=0.8, ls="--", label="target 99 %")
    ax_rate.set_ylim(0, 105)
    ax_rate.set_ylabel("episodes with every ring on its peg [%]")
    ax_rate.legend(loc="lower right")
    backends = sorted({r["backend"] for r in results})
    data = [[v for r in results if r["backend"] == b for v in r["latency_ms"]] for b in backends]
    ax_latency.boxplot(data, tick_labels=backends, showfliers=False)
    ax_latency.set_ylabel("decision round trip over HTTP [ms]")
    ax_latency.set_yscale("log")
    tasks = sorted({r.get("task", "peg_and_ring") for r in results})
    fig.suptitle(f"surgkb eval: {', '.join(tasks)} episodes in simulation")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def code_version(tree: Path = Path(__file__).parent) -> dict:
    """The git commit of the code running, and whether its tracked files differ from it;
    both None outside a git checkout (an installed package)."""

    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(tree), *args], capture_output=True, text=True, check=True, timeout=30
        ).stdout.strip()

    try:
        return {
            "commit": git("rev-parse", "HEAD"),
            "dirty": bool(git("status", "--porcelain", "--untracked-files=no")),
        }
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


EPISODE_COLUMNS = (
    "backend",
    "inject",
    "seed",
    "success",
    "outcome",
    "failure",
    "rings_on_peg",
    "fault_injected",
    "recoveries",
    "retargets",
    "handovers",
    "handovers_done",
    "decisions",
    "sim_time",
    "wall_time",
)


def write_episode_table(results: list[dict], path: Path) -> None:
    """One CSV row per episode with its :func:`episode_digest`: small enough to keep with
    the code, and enough to tell which episodes another commit or backend changed."""
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([*EPISODE_COLUMNS, "digest"])
        for result in results:
            cells = [result.get(key) for key in EPISODE_COLUMNS]
            cells = [round(v, 3) if isinstance(v, float) else v for v in cells]
            writer.writerow([*cells, episode_digest(result)])


def write_summary(out: Path, header: dict, results: list[dict]) -> dict:
    """Write ``summary.json`` (``header``, the rows, the cross-backend check), ``summary.md``,
    ``summary.png``, ``episodes.csv`` and ``episodes.jsonl`` (in the summary's order) into
    ``out``; return the summary."""
    rows = summarize(results)
    summary = {**header, "rows": rows, "same_across_backends": same_across_backends(results)}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "summary.md").write_text(markdown_table(rows))
    with (out / "episodes.jsonl").open("w") as f:
        for result in results:
            f.write(json.dumps(result) + "\n")
    write_episode_table(results, out / "episodes.csv")
    plot_summary(rows, results, out / "summary.png")
    return summary


def evaluate(
    backends: Sequence[str],
    injects: Sequence[str],
    episodes: int,
    seed: int,
    out: Path,
    service_url: str,
    service_token: str | None = None,
    workers: int = 2,
    ray_address: str | None = None,
    base: EpisodeConfig | None = None,
    progress: bool = True,
) -> dict:
    """Run an evaluation and write ``run.json`` first, then ``summary.json``,
    ``summary.md``, ``summary.png``, ``episodes.csv`` and ``episodes.jsonl`` into ``out``;
    return the summary. ``episodes.jsonl`` grows by each episode as it ends, then holds
    them all in the summary's order."""
    base = base or EpisodeConfig()
    out.mkdir(parents=True, exist_ok=True)
    tasks = make_tasks(backends, injects, episodes, seed, base, service_url, service_token)
    header = {
        "backends": list(backends),
        "injects": list(injects),
        "episodes": episodes,
        "seed": seed,
        "workers": workers,
        "ray": ray_address,
        "config": asdict(base),
        "code": code_version(),
    }
    (out / "run.json").write_text(json.dumps(header, indent=2))
    with (out / "episodes.jsonl").open("w") as stream:

        def keep(result: dict) -> None:
            # each episode as it ends: an evaluation stopped early keeps the ones it ran
            stream.write(json.dumps(result) + "\n")
            stream.flush()

        results = run_tasks(
            tasks, workers=workers, ray_address=ray_address, progress=progress, on_result=keep
        )
    return write_summary(out, header, results)


# What an episode's config may differ in between the runs of one merged summary.
PER_EPISODE_SETTINGS = frozenset({"backend", "seed", "inject"})


def load_run(folder: Path) -> tuple[dict, list[dict]]:
    """An evaluation folder's ``run.json`` (``{}`` if it predates it) and its episodes."""
    path = folder / "episodes.jsonl"
    if not path.is_file():
        raise ValueError(f"{folder}: no episodes.jsonl, not an evaluation folder")
    results = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            results.append(json.loads(line))
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}, line {number}: not JSON ({exc.msg})") from None
        if not isinstance(results[-1], dict) or "config" not in results[-1]:
            raise ValueError(f"{path}, line {number}: not an episode result")
    header_path = folder / "run.json"
    header = json.loads(header_path.read_text()) if header_path.is_file() else {}
    return header, results


def merge_runs(folders: Sequence[Path], mixed_code: bool = False) -> tuple[dict, list[dict]]:
    """Join evaluation folders into one set of episodes: the summary's header (each run's
    folder, commit and episode count; the shared config) and the results, sorted.

    Raises ValueError when the runs' episodes were set up differently (anything but backend,
    seed and fault), when one ``(backend, fault, seed)`` ran twice with different episodes,
    or when the runs' code differs (two commits, or changes not committed) unless
    ``mixed_code``. An episode run twice alike counts once.
    """
    runs = []
    kept: dict[tuple, tuple[dict, str, Path]] = {}  # (backend, fault, seed): result, digest, folder
    settings, settings_from = None, None
    for folder in folders:
        header, results = load_run(folder)
        code = header.get("code", {"commit": None, "dirty": None})
        runs.append({"folder": str(folder), "code": code, "episodes": len(results)})
        for result in results:
            own = {k: v for k, v in result["config"].items() if k not in PER_EPISODE_SETTINGS}
            if settings is None:
                settings, settings_from = own, folder
            elif own != settings:
                changed = sorted(
                    k for k in own.keys() | settings.keys() if own.get(k) != settings.get(k)
                )
                raise ValueError(
                    f"{folder} and {settings_from} ran episodes set up differently: "
                    + ", ".join(f"{k} {own.get(k)!r} against {settings.get(k)!r}" for k in changed)
                )
            key = (result["backend"], result["inject"], result["seed"])
            digest = episode_digest(result)
            if key in kept and kept[key][1] != digest:
                raise ValueError(
                    f"{key[0]} {key[1]} seed {key[2]} ran in {kept[key][2]} and in {folder} "
                    "with different episodes"
                )
            kept.setdefault(key, (result, digest, folder))
    if not kept:
        raise ValueError("no episodes in " + ", ".join(str(f) for f in folders))
    versions = {(r["code"]["commit"], r["code"]["dirty"]) for r in runs}
    if not mixed_code and (len(versions) > 1 or any(dirty for _, dirty in versions)):
        raise ValueError(
            "the runs ran different code: "
            + "; ".join(f"{r['folder']} at {describe_code(r['code'])}" for r in runs)
        )
    header = {
        "runs": runs,
        "backends": sorted({key[0] for key in kept}),
        "injects": sorted({key[1] for key in kept}),
        "seeds": sorted({key[2] for key in kept}),
        "config": settings,
        "code": runs[0]["code"] if len(versions) == 1 else None,
    }
    return header, [kept[key][0] for key in sorted(kept)]


def describe_code(code: dict) -> str:
    """``code_version``'s answer in words: a short commit, or that it is unknown."""
    if code["commit"] is None:
        return "an unknown commit"
    return code["commit"][:7] + (" with uncommitted changes" if code["dirty"] else "")
