"""``surgkb bench motion``: DMP fit and rollout, sampled IK, and movement_primitives side by side.

Measurements (median wall time over repetitions, one process, one core):

* fit of one gesture on its 15 demonstrations;
* rollout of a 1 s gesture at dt = 10 ms with 3 peg obstacles (target < 2 ms), and
  without obstacles;
* sampled collision-free IK per target (target < 20 ms), cold (seeded from the ready
  configuration) and along a DMP path (seeded from the previous waypoint);
* the same fit and rollouts with ``movement_primitives.dmp.DMP`` (dfki-ric), on the
  same demonstrations and duration, and the ratio of the two.
"""

from __future__ import annotations

import logging
import statistics
import time
from collections.abc import Callable

import numpy as np

from motion.demonstrations import DT, fitted_dmp, load
from motion.dmp import DMP, resample
from motion.kinematics import READY_Q, PandaKinematics, PegShape
from motion.obstacles import peg_obstacle

GESTURE = "carry_and_leave"
PEGS = ((0.52, 0.02), (0.60, -0.08), (0.45, 0.12))
START = np.array([0.62, 0.17, 0.012])
GOAL = np.array([0.40, -0.16, 0.12])


def _median_ms(function: Callable[[], object], repeats: int) -> float:
    function()  # warm caches (transition matrices, imports)
    times = []
    for _ in range(repeats):
        begin = time.perf_counter()
        function()
        times.append(time.perf_counter() - begin)
    return 1e3 * statistics.median(times)


def _row(measurement: str, ours: float, theirs: float | None, target: str = "") -> dict:
    return {
        "measurement": measurement,
        "surgkb [ms]": ours,
        "movement_primitives [ms]": theirs,
        "mp / surgkb": None if theirs is None else theirs / ours,
        "target": target,
    }


class _SumOfCouplings:
    """movement_primitives coupling terms added together (it takes one per obstacle)."""

    def __init__(self, terms: list) -> None:
        self.terms = terms

    def coupling(self, y: np.ndarray, yd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        velocity, acceleration = np.zeros_like(y), np.zeros_like(y)
        for term in self.terms:
            cd, cdd = term.coupling(y, yd)
            velocity += cd
            acceleration += cdd
        return velocity, acceleration


def _movement_primitives_rows(demos: list[np.ndarray], repeats: int) -> dict[str, float]:
    from movement_primitives.dmp import DMP as MPDMP
    from movement_primitives.dmp import CouplingTermObstacleAvoidance3D

    def make() -> MPDMP:
        return MPDMP(n_dims=3, execution_time=1.0, dt=0.01, n_weights_per_dim=50)

    grid = np.linspace(0.0, 1.0, 101)
    normalised = [resample(demo, 101)[0] for demo in demos]

    def fit_all() -> MPDMP:
        dmp = make()
        for demo in normalised:  # it imitates one demonstration at a time
            dmp.imitate(grid, demo)
        return dmp

    fit = _median_ms(fit_all, repeats)
    dmp = make()
    dmp.imitate(grid, np.mean(normalised, axis=0))
    dmp.configure(start_y=START, goal_y=GOAL)
    obstacles = _SumOfCouplings(
        [CouplingTermObstacleAvoidance3D(np.array([x, y, 0.05])) for x, y in PEGS]
    )
    rollout_obstacles = _median_ms(lambda: dmp.open_loop(coupling_term=obstacles), repeats)
    rollout_free = _median_ms(lambda: dmp.open_loop(), repeats)
    return {"fit": fit, "obstacles": rollout_obstacles, "free": rollout_free}


def run(quick: bool) -> dict:
    repeats = 5 if quick else 50
    demos = load(GESTURE)
    fit = _median_ms(lambda: DMP(3, frame="gesture").fit(demos, DT), max(3, repeats // 5))
    dmp = fitted_dmp(GESTURE)
    obstacles = [peg_obstacle([x, y, 0.0], 0.01, 0.10, 0.08) for x, y in PEGS]
    sample = dmp.rollout(START, GOAL, 1.0, dt=0.01, obstacles=obstacles)
    closest = min(float(o.isopotential(sample.x).min()) for o in obstacles)
    dmp_logger = logging.getLogger("motion.dmp")
    level = dmp_logger.level
    dmp_logger.setLevel(logging.ERROR)  # the clipping warning once, not once per repetition
    try:
        rollout_obstacles = _median_ms(
            lambda: dmp.rollout(START, GOAL, 1.0, dt=0.01, obstacles=obstacles), repeats
        )
    finally:
        dmp_logger.setLevel(level)
    rollout_free = _median_ms(lambda: dmp.rollout(START, GOAL, 1.0, dt=0.01), repeats)
    try:
        theirs = _movement_primitives_rows(demos, max(3, repeats // 5))
    except ImportError:
        theirs = {"fit": None, "obstacles": None, "free": None}

    kinematics = PandaKinematics()
    kinematics.set_pegs([PegShape((x, y, 0.0)) for x, y in PEGS])
    rng = np.random.default_rng(0)
    targets = []
    while len(targets) < (10 if quick else 60):
        target = rng.uniform([0.35, -0.25, 0.02], [0.65, 0.25, 0.3])
        if min(np.hypot(target[0] - x, target[1] - y) for x, y in PEGS) > 0.06:
            targets.append(target)
    successes, times = 0, []
    for target in targets:
        begin = time.perf_counter()
        result = kinematics.sample_ik(target, q_prev=READY_Q, rng=rng)
        times.append(time.perf_counter() - begin)
        successes += result.success
    cold = 1e3 * statistics.median(times)
    path = dmp.rollout(START, GOAL, 1.0, dt=0.01, obstacles=obstacles[1:]).x
    q0 = kinematics.sample_ik(path[0], q_prev=READY_Q).q
    begin = time.perf_counter()
    kinematics.cartesian_to_joint_path(path, q0)
    along_path = 1e3 * (time.perf_counter() - begin) / len(path)

    rows = [
        _row("fit, 15 demonstrations", fit, theirs["fit"]),
        _row("rollout 1 s at 10 ms, 3 obstacles", rollout_obstacles, theirs["obstacles"], "< 2 ms"),
        _row("rollout 1 s at 10 ms, no obstacles", rollout_free, theirs["free"]),
        _row(
            f"sampled IK per target, cold ({successes}/{len(targets)} solved)",
            cold,
            None,
            "< 20 ms",
        ),
        _row(
            f"sampled IK per waypoint along a DMP path ({len(path)})", along_path, None, "< 20 ms"
        ),
    ]
    return {
        "title": "motion: DMP and kinematics",
        "rows": rows,
        "notes": [
            "surgkb fits the 15 time-normalised demonstrations in one regularised least-squares "
            "problem; movement_primitives imitates one demonstration per call, so its fit row is "
            "15 imitate() calls and its rollouts use the DMP imitating the mean demonstration.",
            "Obstacles: surgkb uses the superquadric potentials of the pegs (inflation 0.08 m); "
            "movement_primitives has no volumetric potential, so its row uses its "
            "CouplingTermObstacleAvoidance3D (Hoffmann et al. 2009), one per peg, summed.",
            "movement_primitives' rollouts use its default integrator (rk4, Cython when built); "
            "surgkb integrates the linear part exactly (matrix exponential) at dt = 10 ms.",
            f"The 1 s rollout with obstacles passes the pegs with closest isopotential "
            f"C = {closest:.3f} (C < 0 is inside) and {sample.clipped_steps} clipped step(s).",
            "Sampled IK: the previous configuration plus 6 random seeds, damped least squares "
            "(pinocchio), collision check of the URDF meshes against 3 pegs and the board (coal).",
        ],
    }
