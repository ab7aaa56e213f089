"""The paper's Fig. 6: demonstrations, the learned DMP re-targeted, pegs and their potentials.

``surgkb plot dmp --gesture carry_and_leave --out fig6.png`` calls :func:`plot_dmp`.
matplotlib is imported inside the function (Agg backend), so importing
``motion`` never needs it.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motion.demonstrations import fitted_dmp, load
from motion.obstacles import Superquadric, peg_obstacle

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Scenario:
    """A re-targeting to draw: new start and goal, the pegs, which of them are obstacles."""

    start: tuple[float, float, float]
    goal: tuple[float, float, float]
    pegs: tuple[tuple[float, float], ...]
    obstacle_pegs: tuple[int, ...]
    inflation: float
    duration: float = 2.0


#: One scene per gesture: the target peg (carry) is not an obstacle, the others are.
SCENARIOS = {
    "carry_and_leave": Scenario(
        start=(0.62, 0.17, 0.012),
        goal=(0.40, -0.16, 0.12),
        pegs=((0.40, -0.16), (0.52, 0.02), (0.60, -0.08)),
        obstacle_pegs=(1, 2),
        inflation=0.08,
        duration=2.4,
    ),
    "move_and_grasp": Scenario(
        start=(0.40, 0.0, 0.30),
        goal=(0.60, 0.14, 0.012),
        pegs=((0.55, 0.12), (0.47, 0.10), (0.62, -0.05)),
        obstacle_pegs=(0, 1, 2),
        inflation=0.03,
    ),
}
PEG_RADIUS = 0.01
PEG_HEIGHT = 0.10


def _cylinder(ax, centre: Sequence[float], radius: float, height: float, **style) -> None:
    angle, z = np.meshgrid(np.linspace(0, 2 * np.pi, 40), np.linspace(0, height, 2))
    ax.plot_surface(
        centre[0] + radius * np.cos(angle), centre[1] + radius * np.sin(angle), z, **style
    )


def _superquadric_surface(ax, quadric: Superquadric, z_top: float, **style) -> None:
    """The surface C = 0 above the board, drawn from its parametric form."""
    n = quadric.exponents
    u, w = np.meshgrid(np.linspace(-np.pi, np.pi, 48), np.linspace(0.0, np.pi / 2, 24))

    def signed_power(value, exponent):
        return np.sign(value) * np.abs(value) ** exponent

    # C = sum |x_i / a_i|^(2 n_i) - 1 parametrised with exponents 1 / n_i.
    x = quadric.axes[0] * signed_power(np.cos(w), 1 / n[2]) * signed_power(np.cos(u), 1 / n[0])
    y = quadric.axes[1] * signed_power(np.cos(w), 1 / n[2]) * signed_power(np.sin(u), 1 / n[1])
    z = quadric.axes[2] * signed_power(np.sin(w), 1 / n[2])
    z = np.minimum(z, z_top)
    ax.plot_surface(x + quadric.center[0], y + quadric.center[1], z, **style)


def plot_dmp(gesture: str, out: str | Path, dpi: int = 200) -> Path:
    """Draw Fig. 6 for ``gesture`` and save it to ``out`` (format from the suffix).

    Panels: (a) 3-D view of the 15 demonstrations, the DMP reproducing their mean,
    and the DMP re-targeted to a new start and goal with and without the pegs'
    superquadric potentials; (b) the same from above with the inflated footprints;
    (c) the vertical plane through the new start and goal with the potential and
    the surfaces ``C = 0`` cut by it.

    Returns
    -------
    Path
        ``out``.
    """
    if gesture not in SCENARIOS:
        raise ValueError(f"gesture must be in {sorted(SCENARIOS)}, got {gesture!r}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demos = load(gesture)
    dmp = fitted_dmp(gesture)
    scene = SCENARIOS[gesture]
    start, goal = np.array(scene.start), np.array(scene.goal)
    pegs = [np.array([x, y, 0.0]) for x, y in scene.pegs]
    obstacles = [
        peg_obstacle(pegs[i], PEG_RADIUS, PEG_HEIGHT, scene.inflation) for i in scene.obstacle_pegs
    ]
    reproduction = dmp.rollout(dmp.start_, dmp.goal_, dmp.duration_)
    free = dmp.rollout(start, goal, scene.duration)
    avoiding = dmp.rollout(start, goal, scene.duration, obstacles=obstacles)
    logger.info(
        "re-targeted %s: %d steps, clipped %d, final error %.4f m",
        gesture,
        len(avoiding.t),
        avoiding.clipped_steps,
        float(np.linalg.norm(avoiding.x[-1] - goal)),
    )

    colours = {"demo": "0.65", "repro": "#1b9e77", "free": "#7570b3", "dmp": "#d95f02"}
    figure = plt.figure(figsize=(13.5, 4.6), layout="constrained")
    grid = figure.add_gridspec(1, 3, width_ratios=[1.3, 0.9, 1.1])
    ax3d = figure.add_subplot(grid[0], projection="3d")
    ax_top = figure.add_subplot(grid[1])
    ax_side = figure.add_subplot(grid[2])

    for i, demo in enumerate(demos):
        label = "demonstrations (15)" if i == 0 else None
        ax3d.plot(*demo.T, color=colours["demo"], lw=0.8, label=label)
        ax_top.plot(demo[:, 0], demo[:, 1], color=colours["demo"], lw=0.8, label=label)
    for run, key, style, label in (
        (reproduction, "repro", "-", "DMP, mean start and goal"),
        (free, "free", "--", "DMP re-targeted, no obstacles"),
        (avoiding, "dmp", "-", "DMP re-targeted, avoiding pegs"),
    ):
        ax3d.plot(*run.x.T, style, color=colours[key], lw=2.0, label=label)
        ax_top.plot(run.x[:, 0], run.x[:, 1], style, color=colours[key], lw=2.0, label=label)

    for i, peg in enumerate(pegs):
        is_obstacle = i in scene.obstacle_pegs
        _cylinder(ax3d, peg, PEG_RADIUS, PEG_HEIGHT, color="0.25" if is_obstacle else "#e7298a")
        ax_top.add_patch(
            plt.Circle(peg[:2], PEG_RADIUS, color="0.25" if is_obstacle else "#e7298a", zorder=3)
        )
    for quadric in obstacles:
        _superquadric_surface(ax3d, quadric, 0.25, color="#d95f02", alpha=0.08, linewidth=0)

    # Top view: the inflated footprints (C = 0 on the board).
    for quadric in obstacles:
        ax_top.add_patch(
            plt.Circle(quadric.center[:2], quadric.axes[0], color=colours["dmp"], alpha=0.15, lw=0)
        )
        ax_top.add_patch(
            plt.Circle(
                quadric.center[:2], quadric.axes[0], fill=False, ec=colours["dmp"], lw=0.8, ls=":"
            )
        )
    # Side view: the vertical plane through the new start and goal, potential and C = 0 in it.
    chord = goal[:2] - start[:2]
    length = float(np.linalg.norm(chord))
    along = chord / length
    S, Z = np.meshgrid(np.linspace(-0.05, length + 0.05, 400), np.linspace(0.0, 0.3, 240))
    plane = np.stack([start[0] + S * along[0], start[1] + S * along[1], Z], axis=-1)
    potential = sum(q.potential(plane) for q in obstacles)
    inside = np.any([q.contains(plane) for q in obstacles], axis=0)
    ax_side.contourf(
        S, Z, np.where(inside, np.nan, np.log10(potential)), levels=14, cmap="Oranges", alpha=0.45
    )
    for quadric in obstacles:
        ax_side.contour(
            S, Z, quadric.isopotential(plane), levels=[0.0], colors=colours["dmp"], linewidths=1.0
        )
    for i, peg in enumerate(pegs):
        relative = peg[:2] - start[:2]
        offset = float(along[0] * relative[1] - along[1] * relative[0])
        if abs(offset) < 0.03:  # the peg stands in the plane: draw it
            centre = float((peg[:2] - start[:2]) @ along)
            ax_side.add_patch(
                plt.Rectangle(
                    (centre - PEG_RADIUS, 0.0),
                    2 * PEG_RADIUS,
                    PEG_HEIGHT,
                    color="0.25" if i in scene.obstacle_pegs else "#e7298a",
                    zorder=3,
                )
            )
    for run, key, style in ((free, "free", "--"), (avoiding, "dmp", "-")):
        ax_side.plot(
            (run.x[:, :2] - start[:2]) @ along, run.x[:, 2], style, color=colours[key], lw=2.0
        )
    ax_side.plot(0.0, start[2], "ko", ms=5)
    ax_side.plot(length, goal[2], "k*", ms=10)

    ax3d.scatter(*start, color="k", marker="o", s=25, depthshade=False)
    ax3d.scatter(*goal, color="k", marker="*", s=70, depthshade=False)
    ax_top.plot(*start[:2], "ko", ms=5, label="new start")
    ax_top.plot(*goal[:2], "k*", ms=10, label="new goal")

    ax3d.set(
        xlabel="x [m]",
        ylabel="y [m]",
        zlabel="z [m]",
        xlim=(0.3, 0.72),
        ylim=(-0.28, 0.28),
        zlim=(0, 0.32),
    )
    ax3d.set_box_aspect((0.42, 0.56, 0.32))
    ax3d.view_init(elev=22, azim=-58)
    ax3d.set_title("(a) demonstrations and DMP rollouts", fontsize=10)
    ax_top.set(xlabel="x [m]", ylabel="y [m]", xlim=(0.3, 0.72), ylim=(-0.28, 0.28), aspect="equal")
    ax_top.set_title(f"(b) top view, pegs inflated by {scene.inflation:.2f} m", fontsize=10)
    ax_top.grid(alpha=0.3)
    ax_side.set(
        xlabel="distance along the new start-goal line [m]",
        ylabel="z [m]",
        xlim=(-0.05, length + 0.05),
        ylim=(0.0, 0.3),
        aspect="equal",
    )
    ax_side.set_title("(c) side view: potential in the start-goal plane", fontsize=10)
    ax_side.grid(alpha=0.3)
    handles, labels = ax_top.get_legend_handles_labels()
    from matplotlib.patches import Patch

    handles.append(Patch(color="0.25", label="peg (obstacle)"))
    if len(scene.obstacle_pegs) < len(pegs):
        handles.append(Patch(color="#e7298a", label="target peg"))
    handles.append(Patch(color=colours["dmp"], alpha=0.3, label="inflated peg, C(x) < 0"))
    labels += [h.get_label() for h in handles[len(labels) :]]
    figure.legend(handles, labels, loc="outside lower center", ncol=5, fontsize=8, frameon=False)
    figure.suptitle(
        f"{gesture}: DMP learned from 15 demonstrations (K = {dmp.K[0]:.0f}, "
        f"alpha = {dmp.alpha:g}, {dmp.n_basis} basis functions)",
        fontsize=11,
    )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=dpi)
    plt.close(figure)
    return out
