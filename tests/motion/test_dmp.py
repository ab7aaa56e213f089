"""The DMP core: convergence, reproduction, re-targeting, goal change, bad input."""

from __future__ import annotations

import logging
import re

import numpy as np
import pytest

from motion.demonstrations import DT, fitted_dmp, load
from motion.dmp import DMP, resample
from motion.obstacles import Superquadric, peg_obstacle, peg_obstacles


def _lift_demo(start, goal, n=101, lift=0.08):
    t = np.linspace(0.0, 1.0, n)
    profile = t**3 * (10 - 15 * t + 6 * t**2)
    demo = np.asarray(start) + np.outer(profile, np.subtract(goal, start))
    demo[:, 2] += lift * 64 * t**3 * (1 - t) ** 3
    return demo


@pytest.mark.parametrize("gesture", ["move_and_grasp", "carry_and_leave"])
def test_converges_within_tolerance_for_random_start_goal_pairs(gesture):
    rng = np.random.default_rng(0)
    dmp = fitted_dmp(gesture)
    for _ in range(10):
        start = rng.uniform([0.35, -0.25, 0.01], [0.65, 0.25, 0.3])
        goal = rng.uniform([0.35, -0.25, 0.01], [0.65, 0.25, 0.3])
        run = dmp.rollout(start, goal, duration=rng.uniform(0.5, 3.0))
        assert run.converged
        tolerance = dmp.tolerance * np.linalg.norm(goal - start)
        assert np.linalg.norm(run.x[-1] - goal) <= tolerance
        np.testing.assert_allclose(run.x[0], start)


@pytest.mark.parametrize("gesture", ["move_and_grasp", "carry_and_leave"])
def test_reproduces_the_mean_demonstration(gesture):
    demos = load(gesture)
    dmp = fitted_dmp(gesture)
    n = max(len(d) for d in demos)
    mean = np.mean([resample(d, n)[0] for d in demos], axis=0)
    run = dmp.rollout(mean[0], mean[-1], dmp.duration_, dt=dmp.duration_ / (n - 1))
    assert np.abs(run.x[:n] - mean).max() < 0.003  # a few millimetres


def test_world_frame_fit_reproduces_a_single_demonstration_exactly():
    demo = _lift_demo([0.45, -0.1, 0.01], [0.55, 0.15, 0.12])
    run = DMP(3).fit(demo, 0.01).rollout(demo[0], demo[-1], 1.0)
    assert np.abs(run.x[: len(demo)] - demo).max() < 1e-3


def test_shape_is_kept_under_retargeting():
    dmp = fitted_dmp("carry_and_leave")
    demo = dmp.rollout(dmp.start_, dmp.goal_, 2.0).x
    # Opposite direction, other place, longer way: the lift over the chord stays.
    start = np.array([0.62, 0.2, dmp.start_[2]])
    goal = np.array([0.38, -0.2, dmp.goal_[2]])
    moved = dmp.rollout(start, goal, 2.0).x

    def shape(path, a, b):
        chord = b[:2] - a[:2]
        lateral = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
        return (path[:, :2] - a[:2]) @ lateral, path[:, 2] - np.linspace(a[2], b[2], len(path))

    _, lift_demo = shape(demo, dmp.start_, dmp.goal_)
    lateral_moved, lift_moved = shape(moved, start, goal)
    n = min(len(demo), len(moved))
    assert np.abs(lift_moved[:n] - lift_demo[:n]).max() < 0.005
    assert np.abs(lateral_moved).max() < 0.01
    assert lift_moved.max() > 0.05  # the lift arc is there at all


def test_world_frame_keeps_the_deviation_from_the_straight_profile():
    # Paper formulation: x(t) = straight-line response + a start/goal independent part.
    demo = _lift_demo([0.45, -0.1, 0.01], [0.55, 0.15, 0.12])
    fitted = DMP(3).fit(demo, 0.01)
    plain = DMP(3).fit(np.linspace(demo[0], demo[-1], len(demo)), 0.01)
    plain.weights_ = np.zeros_like(plain.weights_)
    rng = np.random.default_rng(0)
    deviations = []
    for _ in range(3):
        start, goal = rng.uniform(0.0, 0.5, 3), rng.uniform(0.0, 0.5, 3)
        deviations.append(
            fitted.rollout(start, goal, 1.0).x[:101] - plain.rollout(start, goal, 1.0).x[:101]
        )
    np.testing.assert_allclose(deviations[0], deviations[1], atol=1e-9)
    np.testing.assert_allclose(deviations[0], deviations[2], atol=1e-9)


def test_no_path_point_inside_an_inflated_peg():
    rng = np.random.default_rng(0)
    dmp = fitted_dmp("carry_and_leave")
    for inflation in (0.03, 0.08):
        for _ in range(5):
            start = np.array([0.4, rng.uniform(-0.22, -0.15), 0.012])
            goal = np.array([0.6, rng.uniform(0.15, 0.22), 0.12])
            # Pegs on and near the straight line, low enough that the lift does not clear them.
            middle = (start + goal) / 2 + [rng.uniform(-0.02, 0.02), 0.0, 0.0]
            pegs = [
                peg_obstacle([middle[0], middle[1], 0.0], 0.01, 0.10, inflation),
                peg_obstacle([middle[0] + 0.15, middle[1] - 0.05, 0.0], 0.01, 0.10, inflation),
            ]
            run = dmp.rollout(start, goal, 2.0, obstacles=pegs)
            for peg in pegs:
                assert np.all(peg.isopotential(run.x) > 0.0)
            assert run.converged


def test_obstacles_bend_the_path_but_not_the_goal():
    dmp = fitted_dmp("move_and_grasp")
    start, goal = np.array([0.4, 0.0, 0.3]), np.array([0.5, -0.12, 0.012])
    free = dmp.rollout(start, goal, 2.0)
    # A peg right next to the descent.
    peg = peg_obstacle([0.5 + 0.035, -0.12, 0.0], 0.01, 0.10, 0.03)
    avoided = dmp.rollout(start, goal, 2.0, obstacles=[peg])
    n = min(len(free.x), len(avoided.x))
    assert np.abs(avoided.x[:n] - free.x[:n]).max() > 0.005
    assert np.all(peg.isopotential(avoided.x) > 0)
    assert avoided.converged


def test_potential_never_produces_nan_or_inf_inside_the_surface(caplog):
    peg = peg_obstacle([0.5, 0.0, 0.0], 0.01, 0.10, 0.03)
    grid = np.stack(np.meshgrid(*[np.linspace(-0.1, 0.1, 21)] * 3), axis=-1).reshape(-1, 3)
    points = grid + np.array([0.5, 0.0, 0.05])
    assert np.all(np.isfinite(peg.force(points)))
    assert np.all(np.isfinite(peg.potential(points)))
    # A rollout that starts inside the obstacle is pushed out, finitely, and says so.
    dmp = DMP(3).fit(_lift_demo([0.4, 0.0, 0.05], [0.6, 0.0, 0.05], lift=0.0), 0.01)
    with caplog.at_level(logging.WARNING, logger="motion.dmp"):
        run = dmp.rollout([0.5, 0.003, 0.05], [0.6, 0.0, 0.05], 1.0, obstacles=[peg])
    assert np.all(np.isfinite(run.x))
    assert run.clipped_steps > 0
    assert "clipped" in caplog.text


def test_force_is_minus_the_gradient_of_the_potential():
    quadric = Superquadric([0.1, -0.2, 0.3], [0.05, 0.08, 0.1], [1.0, 2.0, 3.0], A=0.3, eta=1.5)
    rng = np.random.default_rng(0)
    points = quadric.center + rng.uniform(-2.0, 2.0, (200, 3)) * quadric.axes
    outside = points[quadric.isopotential(points) > 2 * quadric.c_min]
    assert len(outside) > 20
    for x in outside[:20]:
        numeric = np.array(
            [(quadric.potential(x - h) - quadric.potential(x + h)) / 2e-7 for h in np.eye(3) * 1e-7]
        )
        np.testing.assert_allclose(quadric.force(x), numeric, rtol=1e-4, atol=1e-6)
    # Inside the surface the clipped force still pushes outwards.
    inside = points[quadric.isopotential(points) < 0]
    radial = (inside - quadric.center) / quadric.axes**2
    assert np.all(np.sum(quadric.force(inside) * radial, axis=1) > 0)


@pytest.mark.parametrize("frame", ["world", "gesture"])
def test_converges_after_a_goal_change_mid_rollout(frame):
    demos = load("move_and_grasp")
    dmp = DMP(3, frame=frame).fit(demos, DT)
    start, goal = np.array([0.4, 0.0, 0.3]), np.array([0.5, -0.12, 0.012])
    moved = np.array([0.58, 0.05, 0.012])
    run = dmp.runner(start, goal, 2.0)
    while not run.done:
        run.step(goal=moved if run.state.t >= 0.8 else None)
    assert run.converged
    assert np.linalg.norm(run.x[-1] - moved) <= 0.05 * np.linalg.norm(moved - start)
    assert np.abs(np.diff(run.v, axis=0)).max() / run.dt < 50.0  # no velocity jump


def test_step_matches_rollout_and_coupling_pushes():
    dmp = fitted_dmp("carry_and_leave")
    start, goal = np.array([0.45, -0.1, 0.012]), np.array([0.55, 0.15, 0.12])
    rollout = dmp.rollout(start, goal, 1.5)
    run = dmp.runner(start, goal, 1.5)
    for _ in range(len(rollout.t) - 1):
        run.step()
    np.testing.assert_allclose(run.x, rollout.x, atol=1e-12)
    pushed = dmp.runner(start, goal, 1.5)
    for _ in range(50):
        pushed.step(coupling=[0.0, 0.0, 200.0])
    assert pushed.x[-1, 2] > run.x[50, 2] + 0.01


def test_temporal_scaling():
    dmp = fitted_dmp("carry_and_leave")
    start, goal = np.array([0.45, -0.1, 0.012]), np.array([0.55, 0.15, 0.12])
    slow, fast = dmp.rollout(start, goal, 3.0, dt=0.002), dmp.rollout(start, goal, 1.5, dt=0.001)
    # Same path in space in half the time: x_fast(k dt_fast) = x_slow(k dt_slow).
    n = min(len(fast.x), len(slow.x))
    np.testing.assert_allclose(fast.x[:n], slow.x[:n], atol=1e-6)
    # Changing the duration online slows down the rest of the movement.
    run = dmp.runner(start, goal, 1.5)
    while run.state.t < 0.5:
        run.step()
    run.set_duration(3.0)
    while not run.done:
        run.step()
    assert run.converged and run.t[-1] > 2.0


@pytest.mark.parametrize(
    ("call", "argument"),
    [
        (lambda d: d.fit([np.zeros((10, 2))], 0.01), "demos[0]"),
        (lambda d: d.fit([np.zeros((2, 3))], 0.01), "demos[0]"),
        (lambda d: d.fit([np.full((10, 3), np.nan)], 0.01), "demos[0]"),
        (lambda d: d.fit([np.zeros((10, 3))], 0.0), "dt"),
        (lambda d: d.fit([], 0.01), "demos"),
        (lambda d: d.rollout([0, 0, 0], [1, 1, 1], 0.0), "duration"),
        (lambda d: d.rollout([0, 0], [1, 1, 1], 1.0), "start"),
        (lambda d: d.rollout([0, 0, 0], [1, np.inf, 1], 1.0), "goal"),
        (lambda d: d.rollout([0, 0, 0], [1, 1, 1], 1.0, dt=-1), "dt"),
        (lambda d: d.runner([0, 0, 0], [1, 1, 1], 1.0).step(coupling=[1, 2]), "coupling"),
    ],
)
def test_bad_input_raises_value_error_naming_the_argument(call, argument):
    dmp = DMP(3).fit(_lift_demo([0, 0, 0], [1, 1, 1]), 0.01)
    with pytest.raises(ValueError, match="^" + re.escape(argument)):
        call(dmp)


def test_bad_obstacles_raise_value_error():
    with pytest.raises(ValueError, match="axes"):
        Superquadric([0, 0, 0], [0.1, -0.1, 0.1], [1, 1, 1])
    with pytest.raises(ValueError, match="exponents"):
        Superquadric([0, 0, 0], [0.1, 0.1, 0.1], [0.5, 1, 1])
    with pytest.raises(ValueError, match="inflation"):
        peg_obstacle([0.5, 0.0, 0.0], inflation=-0.01)
    dmp = DMP(2).fit(np.zeros((5, 2)), 0.01)
    with pytest.raises(ValueError, match="obstacles"):
        dmp.rollout([0, 0], [1, 1], 1.0, obstacles=[peg_obstacle([0.5, 0.0, 0.0])])


def test_peg_obstacles_from_an_observation_skip_the_target_peg():
    pegs = [
        {"color": "red", "position": [0.55, 0.15, 0.0], "height": 0.10},
        {"color": "blue", "position": [0.45, -0.1, 0.0]},
    ]
    obstacles = peg_obstacles(pegs, inflation=0.08, exclude=("red",))
    assert len(obstacles) == 1
    np.testing.assert_allclose(obstacles[0].axes, [0.09, 0.09, 0.18])
    with pytest.raises(ValueError, match=r"pegs\[0\]"):
        peg_obstacles([{"color": "red"}], 0.03)


def test_a_goal_at_the_start_stops_at_the_floor_radius():
    dmp = fitted_dmp("carry_and_leave")
    run = dmp.rollout([0.5, 0.0, 0.05], [0.5, 0.0, 0.05], 1.0)
    assert run.converged
    assert np.linalg.norm(run.x[-1] - [0.5, 0.0, 0.05]) <= 1e-3
