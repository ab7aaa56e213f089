"""Expert episodes recorded as Minari datasets (``surgkb dataset``).

``record`` runs seeded expert episodes through ``minari.DataCollector`` and writes them to a
Minari dataset under ``out`` (the datasets root: ``MINARI_DATASETS_PATH=out`` and
``minari.load_dataset(dataset_id)`` find it):

- ``level="motion"``: ``surgkb/PegAndRingMotion-v0`` driven by :class:`~sim.envs.expert.
  MotionExpert` (the reasoner and the DMPs), the fault injected by the expert as in ``surgkb
  run``;
- ``level="task"``: ``surgkb/PegAndRing-v0`` following its ``info["expert_action"]``, the fault
  chosen per episode with ``reset(options={"inject": ...})``.

Each episode's metadata (``dataset.storage.get_episode_metadata``, read back with
:func:`episode_metadata`) holds its decisions with their rules and environment steps, the
fault, the recoveries and the ground-truth outcome. The dataset is written after every
complete episode, with SIGINT held back meanwhile, so a recording stopped half-way leaves the
complete episodes readable and no partial one.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import os
import signal
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym

from sim.envs import MOTION_ENV_ID, TASK_ENV_ID

logger = logging.getLogger(__name__)

LEVELS = ("motion", "task")
ENV_IDS = {"motion": MOTION_ENV_ID, "task": TASK_ENV_ID}
DATASET_IDS = {
    "motion": "surgkb/PegAndRingMotion/expert-v0",
    "task": "surgkb/PegAndRing/expert-v0",
}
METADATA_KEY = "surgkb"
"""Episode metadata key holding the episode's record as JSON (HDF5 attributes are flat)."""


@dataclass(frozen=True)
class Recording:
    """What :func:`record` wrote."""

    dataset_id: str
    path: Path
    episodes: int
    steps: int
    successes: int
    sim_time: float
    wall_time: float
    interrupted: bool = False

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.wall_time if self.wall_time else 0.0


def plan_episodes(episodes: int, seed: int, injects: Sequence[str]) -> list[tuple[int, str]]:
    """``(seed, inject)`` of every episode: seeds ``seed .. seed + episodes - 1`` per fault, as
    ``surgkb eval`` runs them."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    return [(seed + i, inject) for inject in injects for i in range(episodes)]


@contextlib.contextmanager
def datasets_root(path: Path) -> Iterator[None]:
    """Point Minari's ``MINARI_DATASETS_PATH`` at ``path`` for the block."""
    saved = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(path)
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = saved


@contextlib.contextmanager
def _interrupts_held() -> Iterator[None]:
    """Hold SIGINT back for the block (a dataset write), then deliver it."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, _frame: received.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


class _NoEpisodeStatistics:
    """Minari's default episode metadata (reward statistics) only reaches the first episode of
    a dataset written episode by episode; :func:`record` writes its own for every one."""

    def __call__(self, episode: dict) -> dict:
        return {}


def record(
    out: str | Path,
    plan: Sequence[tuple[int, str]],
    level: str = "motion",
    backend: str = "asp",
    max_steps: int | None = None,
    on_episode: Callable[[dict], None] | None = None,
    on_step: Callable[[int, str, int], None] | None = None,
    env_kwargs: dict | None = None,
) -> Recording:
    """Record the expert's episodes of ``plan`` (``(seed, inject)`` pairs) into ``out``.

    Parameters
    ----------
    out : path
        The Minari datasets root; the dataset goes to ``out / DATASET_IDS[level]``.
    level : str
        ``"motion"`` or ``"task"``.
    backend : str
        The reasoner: ``"asp"`` or ``"owl"``.
    max_steps : int or None
        Truncate every episode after this many steps (default: the environment's limit).
    on_episode : callable or None
        Called with each episode's metadata once it is written (progress).
    on_step : callable or None
        Called with ``(seed, inject, steps so far)`` after every step of an episode.
    env_kwargs : dict or None
        Extra arguments of the environment (e.g. ``control_period``).

    Raises
    ------
    ValueError
        for a bad level, an empty plan, or a dataset already in ``out``.
    """
    import minari

    if level not in LEVELS:
        raise ValueError(f"level must be one of {list(LEVELS)}, got {level!r}")
    if not plan:
        raise ValueError("plan must hold at least one episode")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    out = Path(out).resolve()  # minari's storage loses its way in a relative datasets root
    dataset_id = DATASET_IDS[level]
    if (out / dataset_id).exists():
        raise ValueError(f"{out / dataset_id} already holds dataset {dataset_id}")
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    written = steps = successes = 0
    sim_time = 0.0
    interrupted = False
    with datasets_root(out):
        kwargs: dict[str, Any] = dict(env_kwargs or {})
        if max_steps is not None:
            kwargs["max_episode_steps"] = max_steps
        if level == "task":
            kwargs["expert"] = backend
        env = gym.make(ENV_IDS[level], **kwargs)
        collector = minari.DataCollector(env, episode_metadata_callback=_NoEpisodeStatistics)
        expert = None
        if level == "motion":
            from sim.envs.expert import MotionExpert

            expert = MotionExpert(collector, backend=backend)
        dataset = None
        try:
            for seed, inject in plan:
                stepped = None if on_step is None else functools.partial(on_step, seed, inject)
                if level == "motion":
                    metadata = expert.run_episode(seed, inject, stepped).metadata()
                else:
                    metadata = _task_episode(collector, seed, inject, stepped)
                with _interrupts_held():
                    dataset = _write(collector, dataset, dataset_id, level, backend)
                    dataset.storage.update_episode_metadata(
                        [_episode_attributes(metadata)], [dataset.total_episodes - 1]
                    )
                written += 1
                steps += metadata["steps"]
                successes += bool(metadata["success"])
                sim_time += metadata["sim_time"]
                if on_episode is not None:
                    on_episode(metadata)
        except KeyboardInterrupt:
            interrupted = True
            logger.warning("recording interrupted: %d complete episodes kept", written)
        finally:
            if expert is not None:
                expert.close()
            collector.close()
    return Recording(
        dataset_id=dataset_id,
        path=out / dataset_id,
        episodes=written,
        steps=steps,
        successes=successes,
        sim_time=sim_time,
        wall_time=time.perf_counter() - started,
        interrupted=interrupted,
    )


def _write(collector: Any, dataset: Any, dataset_id: str, level: str, backend: str) -> Any:
    """The collector's finished episode into the dataset (created with the first one)."""
    if dataset is not None:
        collector.add_to_dataset(dataset)
        return dataset
    with warnings.catch_warnings():
        # minari asks for a contact e-mail and a versioned code link: the project has neither
        # to give (the version is in the requirements and in each episode's config)
        warnings.filterwarnings("ignore", message="`author_email` is set to None")
        warnings.filterwarnings("ignore", message="`code_permalink` is set to None")
        return collector.create_dataset(
            dataset_id=dataset_id,
            eval_env=ENV_IDS[level],
            algorithm_name=f"surgkb expert: {backend} reasoner + DMPs ({level} level)",
            author="surgkb",
            description=(
                f"Seeded expert episodes of {ENV_IDS[level]}: the {backend} reasoner decides, "
                "the DMP executor moves; faults (a ring dropped mid-carry, a ring moved during "
                "the approach) and the recoveries in each episode's metadata."
            ),
            requirements=["surgkb[learning]"],
        )


def _task_episode(
    env: gym.Env, seed: int, inject: str, on_step: Callable[[int], None] | None
) -> dict:
    """One task-level episode following ``info["expert_action"]``; its metadata."""
    _, info = env.reset(seed=seed, options={"inject": inject})
    terminated = truncated = False
    steps = 0
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(info["expert_action"])
        steps += 1
        if on_step is not None:
            on_step(steps)
    record = env.unwrapped.episode_record()
    record.terminated, record.truncated = terminated, truncated
    if record.result.log.outcome == "running":
        record.result.log.outcome = "truncated"  # by the step limit (gymnasium's TimeLimit)
    return record.metadata()


def _episode_attributes(metadata: dict) -> dict:
    """The flat attributes an HDF5 episode group can hold: a few scalars to filter on, and
    the whole record as JSON under :data:`METADATA_KEY`."""
    fault = metadata.get("fault") or {}
    return {
        METADATA_KEY: json.dumps(metadata, sort_keys=True),
        "success": bool(metadata["success"]),
        "inject": str(metadata["inject"]),
        "fault_injected": bool(fault) and not fault.get("skipped", False),
        "recoveries": int(metadata["recoveries"]),
    }


def episode_metadata(dataset: Any) -> list[dict]:
    """Each episode's record (decisions, rules, fault, recoveries, outcome), in order."""
    attributes = dataset.storage.get_episode_metadata(dataset.episode_indices)
    return [json.loads(a[METADATA_KEY]) for a in attributes]
