"""Generate the synthetic demonstrations shipped with surgkb.

No human demonstrations exist for this set-up, so each gesture gets 15
human-like executions (the paper learned each gesture from 15): minimum-jerk
profiles, a lift arc, and per-demonstration variability in start and goal,
height, timing, duration and a small smooth lateral deviation. Everything comes
from one seeded generator, so the shipped ``*.npz`` files can be regenerated
bit for bit::

    python -m motion.demonstrations.generate          # rewrites motion/demonstrations/*.npz

Positions are metres in the robot base frame (board top at z = 0), sampled every
``DT`` seconds, of the grasp frame ``panda_grasptarget``.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from motion.demonstrations import DT, GESTURES

logger = logging.getLogger(__name__)

N_DEMOS = 15
SEED = 20190101
FOLDER = Path(__file__).resolve().parent

#: Nominal scene points of the gestures (the workspace of docs/SIM_API: x 0.35-0.65, y +-0.25).
START_POSITION = np.array([0.40, 0.0, 0.30])  # above the board, gripper down
RING_GRASP = np.array([0.46, -0.12, 0.009])  # grasp frame at the rim of a ring lying flat
PEG_RELEASE = np.array([0.56, 0.14, 0.12])  # 2 cm above a 10 cm peg


def minimum_jerk(u: np.ndarray) -> np.ndarray:
    """The minimum-jerk profile ``10 u^3 - 15 u^4 + 6 u^5``, ``u`` clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def bump(u: np.ndarray) -> np.ndarray:
    """A smooth bump peaking at 1 for ``u = 0.5``, flat (zero velocity and acceleration) at 0 and 1."""
    u = np.clip(u, 0.0, 1.0)
    return 64.0 * u**3 * (1.0 - u) ** 3


def _lateral(start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Unit horizontal vector perpendicular to the start-goal direction."""
    direction = goal[:2] - start[:2]
    lateral = np.array([-direction[1], direction[0], 0.0])
    return lateral / max(np.linalg.norm(lateral), 1e-9)


def move_and_grasp(rng: np.random.Generator) -> np.ndarray:
    """Approach from above and descend: fly to a hover point over the ring, then go down.

    Returns
    -------
    demo : ndarray, shape (n_steps, 3)
    """
    start = START_POSITION + rng.normal(0.0, [0.01, 0.01, 0.008])
    goal = RING_GRASP + rng.normal(0.0, [0.015, 0.015, 0.001])
    duration = rng.uniform(1.8, 2.3)
    t = np.linspace(0.0, 1.0, round(duration / DT) + 1)
    arrive = rng.uniform(0.68, 0.8)  # when the hand is over the ring
    hover = goal[2] + rng.uniform(0.04, 0.07)
    descend = arrive - rng.uniform(0.05, 0.12)  # the descent overlaps the end of the approach
    demo = start + np.outer(minimum_jerk(t / arrive), goal - start)
    demo[:, 2] = (
        start[2]
        + (hover - start[2]) * minimum_jerk(t / arrive)
        + (goal[2] - hover) * minimum_jerk((t - descend) / (1.0 - descend))
    )
    demo += np.outer(rng.normal(0.0, 0.004) * bump(t / arrive), _lateral(start, goal))
    return demo


def carry_and_leave(rng: np.random.Generator) -> np.ndarray:
    """Lift the ring, carry it over the board and lower it onto the peg.

    Returns
    -------
    demo : ndarray, shape (n_steps, 3)
    """
    start = RING_GRASP + rng.normal(0.0, [0.015, 0.015, 0.001])
    goal = PEG_RELEASE + rng.normal(0.0, [0.015, 0.015, 0.004])
    duration = rng.uniform(2.0, 2.6)
    t = np.linspace(0.0, 1.0, round(duration / DT) + 1)
    leave = rng.uniform(0.08, 0.18)  # the hand lifts before it moves sideways
    arrive = rng.uniform(0.8, 0.9)  # and is over the peg before it lowers
    lift = rng.uniform(0.07, 0.11)
    horizontal = minimum_jerk((t - leave) / (arrive - leave))
    demo = start + np.outer(horizontal, goal - start)
    demo[:, 2] = start[2] + (goal[2] - start[2]) * minimum_jerk(t) + lift * bump(t)
    demo += np.outer(rng.normal(0.0, 0.004) * bump(horizontal), _lateral(start, goal))
    return demo


GENERATORS: dict[str, Callable[[np.random.Generator], np.ndarray]] = {
    "move_and_grasp": move_and_grasp,
    "carry_and_leave": carry_and_leave,
}
if tuple(GENERATORS) != GESTURES:  # pragma: no cover - a programming error, caught on import
    raise ImportError(f"generators {tuple(GENERATORS)} do not match GESTURES {GESTURES}")


def generate(gesture: str, n_demos: int = N_DEMOS, seed: int = SEED) -> list[np.ndarray]:
    """The demonstrations of one gesture, deterministic per ``seed``.

    Returns
    -------
    demos : list of ndarray, shape (n_steps_i, 3)
    """
    if gesture not in GENERATORS:
        raise ValueError(f"gesture must be in {list(GESTURES)}, got {gesture!r}")
    # One stream per gesture, so adding a gesture does not change the others.
    rng = np.random.default_rng([seed, GESTURES.index(gesture)])
    return [GENERATORS[gesture](rng) for _ in range(n_demos)]


def write(gesture: str, folder: Path = FOLDER) -> Path:
    """Generate ``gesture`` and save it as ``<folder>/<gesture>.npz``."""
    demos = generate(gesture)
    path = Path(folder) / f"{gesture}.npz"
    np.savez_compressed(path, dt=DT, **{f"demo_{i:02d}": demo for i, demo in enumerate(demos)})
    logger.info("wrote %d demonstrations of %s to %s", len(demos), gesture, path)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=FOLDER, help="folder for the .npz files")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    for gesture in GENERATORS:
        write(gesture, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
