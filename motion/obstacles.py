"""Volumetric obstacle avoidance with superquadric potentials (Ginesi et al., ICAR 2019).

An obstacle is the superquadric isopotential::

    C(x) = sum_i ((x_i - c_i) / a_i)^(2 n_i) - 1        (C = 0 on the surface, < 0 inside)

with the repulsive potential ``U(x) = A exp(-eta C(x)) / C(x)``; the DMP adds
``phi(x) = -grad U(x)`` to its acceleration. ``U`` diverges on the surface and is
undefined inside, so ``C`` is clipped from below at ``c_min``: the force stays finite
(and points outward) however close a path comes, and each clipped evaluation is
counted so the caller can say so.

A peg is a vertical, cylinder-like superquadric (``n = (1, 1, 2)``: a round section
and a rounded top) whose lateral semi-axes are the peg radius plus an inflation
that the Decision carries (0.03 m while reaching, 0.08 m while carrying a ring).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from motion._validation import finite_array

logger = logging.getLogger(__name__)

#: Default gain and decay of the potential, tuned so a 0.3 m/s approach stops outside the
#: surface at the paper's dt = 0.01 s without a visible kink further away.
DEFAULT_A = 0.05
DEFAULT_ETA = 1.0
#: Smallest isopotential value the force is evaluated at.
DEFAULT_C_MIN = 0.05
#: Superquadric exponents of a peg: circular section, a top rounded enough that a path
#: rises over it smoothly instead of bouncing off a sharp rim.
PEG_EXPONENTS = (1.0, 1.0, 2.0)


@dataclass(frozen=True)
class Superquadric:
    """A superquadric obstacle and its repulsive potential.

    Parameters
    ----------
    center : array_like, shape (n_dims,)
    axes : array_like, shape (n_dims,)
        Semi-axes ``a_i > 0``, metres.
    exponents : array_like, shape (n_dims,)
        ``n_i >= 1`` (the isopotential uses the power ``2 n_i``).
    A : float
        Gain of the potential.
    eta : float
        Decay of the potential with ``C``.
    c_min : float
        ``C`` is clipped to at least this value before the force is evaluated.
    """

    center: np.ndarray
    axes: np.ndarray
    exponents: np.ndarray
    A: float = DEFAULT_A
    eta: float = DEFAULT_ETA
    c_min: float = DEFAULT_C_MIN
    n_dims: int = field(init=False)

    def __post_init__(self) -> None:
        center = np.asarray(self.center, dtype=float)
        if center.ndim != 1 or len(center) == 0:
            raise ValueError(f"center must be a 1-D array, got shape {center.shape}")
        n_dims = len(center)
        object.__setattr__(self, "n_dims", n_dims)
        object.__setattr__(self, "center", finite_array(center, "center", (n_dims,)))
        axes = finite_array(self.axes, "axes", (n_dims,))
        if np.any(axes <= 0):
            raise ValueError(f"axes must be positive, got {axes}")
        object.__setattr__(self, "axes", axes)
        exponents = finite_array(self.exponents, "exponents", (n_dims,))
        if np.any(exponents < 1):
            raise ValueError(f"exponents must be >= 1, got {exponents}")
        object.__setattr__(self, "exponents", exponents)
        for name in ("A", "eta", "c_min"):
            value = float(getattr(self, name))
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be positive and finite, got {value}")
            object.__setattr__(self, name, value)

    def isopotential(self, x: np.ndarray) -> np.ndarray:
        """``C(x)``; ``x`` of shape ``(..., n_dims)``, result of shape ``(...)``."""
        d = (np.asarray(x, dtype=float) - self.center) / self.axes
        return np.sum((d * d) ** self.exponents, axis=-1) - 1.0

    def potential(self, x: np.ndarray) -> np.ndarray:
        """``U(x)`` with ``C`` clipped at ``c_min``; shape ``(...)``."""
        c = np.maximum(self.isopotential(x), self.c_min)
        return self.A * np.exp(-self.eta * c) / c

    def force(self, x: np.ndarray) -> np.ndarray:
        """``-grad U(x)``, finite everywhere; ``x`` of shape ``(..., n_dims)``."""
        return ObstacleField([self], self.n_dims).forces(np.asarray(x, dtype=float))[0]

    def contains(self, x: np.ndarray) -> np.ndarray:
        """Whether points lie strictly inside the surface; shape ``(...)``."""
        return self.isopotential(x) < 0.0


def peg_obstacle(
    position: Sequence[float],
    radius: float = 0.01,
    height: float = 0.10,
    inflation: float = 0.03,
    A: float = DEFAULT_A,
    eta: float = DEFAULT_ETA,
) -> Superquadric:
    """The inflated superquadric around a vertical peg standing at ``position``.

    Parameters
    ----------
    position : array_like, shape (3,)
        Foot of the peg (on the board, z = 0 in the base frame).
    radius, height : float
        Peg geometry, metres.
    inflation : float
        Safety margin added to the radius and to the height (the Decision's
        ``obstacle_radius``).

    Returns
    -------
    Superquadric
        Centred at the foot, lateral semi-axes ``radius + inflation``, vertical
        semi-axis ``height + inflation`` (the half below the board is never reached).
    """
    foot = finite_array(position, "position", (3,))
    for name, value in (("radius", radius), ("height", height)):
        if not np.isfinite(value) or value <= 0:
            raise ValueError(f"{name} must be positive, got {value}")
    if not np.isfinite(inflation) or inflation < 0:
        raise ValueError(f"inflation must be >= 0, got {inflation}")
    lateral = radius + inflation
    return Superquadric(
        center=foot,
        axes=(lateral, lateral, height + inflation),
        exponents=PEG_EXPONENTS,
        A=A,
        eta=eta,
    )


def peg_obstacles(
    pegs: Sequence[Mapping],
    inflation: float,
    exclude: Sequence[str] = (),
    radius: float = 0.01,
    height: float = 0.10,
) -> list[Superquadric]:
    """Obstacles for every peg of an Observation (or of the scene's ground truth).

    Parameters
    ----------
    pegs : sequence of mappings
        Each with ``position`` (3,) and optionally ``color``, ``radius``, ``height``
        (the Observation's ``pegs`` entries).
    inflation : float
        The Decision's ``obstacle_radius``.
    exclude : sequence of str
        Colors of pegs that are not obstacles (the target peg of ``carry_and_leave``:
        the ring goes onto it).
    radius, height : float
        Used where a peg does not say.

    Returns
    -------
    list of Superquadric
    """
    obstacles = []
    for i, peg in enumerate(pegs):
        if "position" not in peg:
            raise ValueError(f"pegs[{i}] has no position")
        if peg.get("color") in exclude:
            continue
        obstacles.append(
            peg_obstacle(
                peg["position"],
                peg.get("radius") or radius,
                peg.get("height") or height,
                inflation,
            )
        )
    return obstacles


class ObstacleField:
    """Several superquadrics stacked into arrays, evaluated together.

    Parameters
    ----------
    obstacles : sequence of Superquadric
    n_dims : int
        Dimension every obstacle must have.
    """

    def __init__(self, obstacles: Sequence[Superquadric], n_dims: int) -> None:
        obstacles = list(obstacles)
        for i, obstacle in enumerate(obstacles):
            if not isinstance(obstacle, Superquadric):
                raise ValueError(f"obstacles[{i}] must be a Superquadric, got {type(obstacle)}")
            if obstacle.n_dims != n_dims:
                raise ValueError(f"obstacles[{i}] has {obstacle.n_dims} dims, expected {n_dims}")
        self.obstacles = obstacles
        if obstacles:
            self.centers = np.array([o.center for o in obstacles])
            self.inverse_axes = 1.0 / np.array([o.axes for o in obstacles])
            self.exponents = np.array([o.exponents for o in obstacles])
            self.gains = np.array([o.A for o in obstacles])
            self.etas = np.array([o.eta for o in obstacles])
            self.c_mins = np.array([o.c_min for o in obstacles])
            self.exponents_less_one = self.exponents - 1.0
            # 2 n_i / a_i, the constant factor of dC/dx_i.
            self.gradient_scale = 2.0 * self.exponents * self.inverse_axes

    def __bool__(self) -> bool:
        return bool(self.obstacles)

    def forces(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Repulsion of every obstacle at points ``x``.

        Parameters
        ----------
        x : ndarray, shape (..., n_dims)

        Returns
        -------
        force : ndarray, shape (..., n_dims)
            Sum over obstacles of ``-grad U``.
        clipped : ndarray of bool, shape (...)
            Whether some obstacle's ``C`` was clipped at that point.
        """
        d = (x[..., None, :] - self.centers) * self.inverse_axes
        d2 = d * d
        lower = d2**self.exponents_less_one  # (d^2)^(n - 1), shared by C and grad C
        c = np.sum(lower * d2, axis=-1) - 1.0
        clipped = np.any(c < self.c_mins, axis=-1)
        c = np.maximum(c, self.c_mins)
        ec = self.etas * c
        magnitude = self.gains * np.exp(-ec) * (ec + 1.0) / (c * c)
        force = np.sum(magnitude[..., None] * (self.gradient_scale * d * lower), axis=-2)
        return force, clipped

    def force(self, x: np.ndarray) -> tuple[np.ndarray, bool]:
        """Repulsion at one point, ``x`` of shape ``(n_dims,)``: ``(force (n_dims,), clipped)``.

        The single-point path of the DMP's inner loop, without the broadcasting of
        :meth:`forces`.
        """
        d = (x - self.centers) * self.inverse_axes
        d2 = d * d
        lower = d2**self.exponents_less_one
        c = (lower * d2).sum(axis=1) - 1.0
        clipped = bool((c < self.c_mins).any())
        np.maximum(c, self.c_mins, out=c)
        ec = self.etas * c
        magnitude = self.gains * np.exp(-ec) * (ec + 1.0) / (c * c)
        return magnitude @ (self.gradient_scale * d * lower), clipped
