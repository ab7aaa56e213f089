"""Dynamic Movement Primitives in the formulation of the surgkb paper.

Transformation and canonical systems (Park, Hoffmann et al.; Ginesi et al.)::

    tau v' = K (g - x) - D v - K (g - x0) s + K f(s) + phi(x, v)
    tau x' = v
    tau s' = -alpha s

with diagonal ``K``, critical damping ``D = 2 sqrt(K)`` and the forcing term a
normalised Gaussian radial-basis expansion times the phase,
``f(s) = s sum_i w_i psi_i(s) / sum_i psi_i(s)``, ``psi_i = exp(-h_i (s - c_i)^2)``.
``phi`` is a coupling term: the repulsion of obstacles (``motion.obstacles``)
plus anything a caller adds in closed loop.

With ``frame="world"`` the forcing term lives in the base frame, exactly as in the
paper; it then keeps the demonstrated shape only for start-goal displacements
like the demonstrated ones. With ``frame="gesture"`` (the setting of
:func:`motion.demonstrations.fitted_dmp`) ``f`` is expressed in the frame of the
horizontal start-goal direction, scaled by the horizontal distance (the
roto-dilatation invariance of Ginesi et al., "Overcoming some drawbacks of
Dynamic Movement Primitives", 2021, restricted to rotations about the vertical),
so a gesture learned going one way works in every direction over the board.

Two layers, as in ``movement_primitives``: pure functions over arrays
(:func:`rbf_basis`, :func:`forcing_targets`, :func:`ridge_regression`,
:func:`transition_matrices`) and the :class:`DMP` class holding the parameters.

The transformation system is linear in ``(x, v)``, so it is integrated exactly
over each step with a zero-order hold on its input (the matrix exponential of
the spring-damper, evaluated at the middle of the step): unconditionally stable
for any ``tau`` and second-order accurate, which lets the stiff ``K = 1050`` run
at the paper's ``dt = 0.01 s`` without sub-steps.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.linalg import expm

from motion._validation import finite_array, positive
from motion.obstacles import ObstacleField, Superquadric

logger = logging.getLogger(__name__)

FRAMES = ("world", "gesture")
#: Run past the nominal duration by at most this factor before giving up on the stop test.
MAX_OVERRUN = 3.0
#: Smallest distance to the goal the stop test accepts (same unit as x; 1 mm for positions).
MIN_STOP_RADIUS = 1e-3


def rbf_basis(s: np.ndarray, centers: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Normalised Gaussian basis times the phase.

    Parameters
    ----------
    s : ndarray, shape (n,)
        Phase values in (0, 1].
    centers, widths : ndarray, shape (n_basis,)

    Returns
    -------
    phi : ndarray, shape (n, n_basis)
        ``s psi_i(s) / sum_j psi_j(s)``; ``f(s) = phi @ w``.
    """
    s = np.asarray(s, dtype=float)[:, None]
    psi = np.exp(-widths * (s - centers) ** 2)
    return s * psi / psi.sum(axis=1, keepdims=True)


def basis_parameters(n_basis: int, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Centres evenly spaced in normalised time, widths from the neighbour spacing.

    Returns
    -------
    centers, widths : ndarray, shape (n_basis,)
    """
    centers = np.exp(-alpha * np.linspace(0.0, 1.0, n_basis))
    if n_basis == 1:
        return centers, np.ones(1)
    spacing = np.abs(np.diff(centers))
    spacing = np.append(spacing, spacing[-1])
    return centers, 1.0 / spacing**2


def forcing_targets(
    x: np.ndarray, xd: np.ndarray, xdd: np.ndarray, s: np.ndarray, K: np.ndarray, D: np.ndarray
) -> np.ndarray:
    """The forcing term a demonstration needs, in normalised time (``tau = 1``).

    Parameters
    ----------
    x, xd, xdd : ndarray, shape (n, n_dims)
        Position and its first two derivatives with respect to normalised time.
    s : ndarray, shape (n,)
        Phase at each sample.
    K, D : ndarray, shape (n_dims,)

    Returns
    -------
    f : ndarray, shape (n, n_dims)
        ``(xdd + D xd) / K - (g - x) + (g - x0) s`` with ``x0 = x[0]``, ``g = x[-1]``.
    """
    x0, goal = x[0], x[-1]
    return (xdd + D * xd) / K - (goal - x) + (goal - x0) * s[:, None]


def ridge_regression(
    features: np.ndarray, targets: np.ndarray, regularization: float
) -> np.ndarray:
    """Regularised least squares ``argmin_W |features W - targets|^2 + lambda |W|^2``.

    ``lambda`` is ``regularization`` times the mean diagonal of ``features^T features``,
    so the setting does not depend on how many samples are stacked.

    Returns
    -------
    weights : ndarray, shape (n_features, n_targets)
    """
    gram = features.T @ features
    ridge = regularization * np.trace(gram) / gram.shape[0]
    return np.linalg.solve(gram + ridge * np.eye(gram.shape[0]), features.T @ targets)


def transition_matrices(
    K: np.ndarray, D: np.ndarray, tau: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of ``x'' = (-K x - D tau x' + u) / tau^2``.

    Parameters
    ----------
    K, D : ndarray, shape (n_dims,)
    tau, dt : float

    Returns
    -------
    Ad : ndarray, shape (2 n_dims, 2 n_dims)
        ``z_{k+1} = Ad z_k + Bd u_k`` for the stacked state ``z = (x, x')``.
    Bd : ndarray, shape (2 n_dims, n_dims)
    """
    n = len(K)
    augmented = np.zeros((3 * n, 3 * n))
    eye = np.eye(n)
    augmented[:n, n : 2 * n] = eye
    augmented[n : 2 * n, :n] = -np.diag(K) / tau**2
    augmented[n : 2 * n, n : 2 * n] = -np.diag(D) / tau
    augmented[n : 2 * n, 2 * n :] = eye / tau**2
    exact = expm(augmented * dt)
    return exact[: 2 * n, : 2 * n], exact[: 2 * n, 2 * n :]


def gesture_frame(displacement: np.ndarray) -> np.ndarray:
    """The linear map from the normalised gesture frame to the base frame.

    The gesture frame has its x axis along the horizontal start-to-goal direction and
    its unit equal to the horizontal start-to-goal distance; z stays vertical and in
    metres (a lift over a 10 cm peg stays 10 cm high wherever the gesture goes).

    Parameters
    ----------
    displacement : ndarray, shape (3,)
        ``goal - start``.

    Returns
    -------
    S : ndarray, shape (3, 3)
        A rotation about z times the horizontal distance, ``S[2] = (0, 0, 1)``.
    """
    dx, dy = displacement[0], displacement[1]
    return np.array([[dx, -dy, 0.0], [dy, dx, 0.0], [0.0, 0.0, 1.0]])


def resample(demo: np.ndarray, n_samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time-normalise a demonstration onto ``n_samples`` points of ``[0, 1]``.

    Returns
    -------
    x, xd, xdd : ndarray, shape (n_samples, n_dims)
        Position and derivatives with respect to normalised time (cubic spline).
    """
    spline = CubicSpline(np.linspace(0.0, 1.0, len(demo)), demo, axis=0)
    grid = np.linspace(0.0, 1.0, n_samples)
    return spline(grid), spline(grid, 1), spline(grid, 2)


@dataclass
class DMPState:
    """The integrator state at one instant.

    ``x``, ``xd`` : ndarray, shape (n_dims,), position and velocity (per second);
    ``s`` the phase; ``t`` seconds since the start.
    """

    t: float
    x: np.ndarray
    xd: np.ndarray
    s: float


class DMP:
    """A learned gesture: fit it on demonstrations, roll it out anywhere.

    Parameters
    ----------
    n_dims : int
        Dimensions of the movement (3 for a Cartesian position).
    n_basis : int
        Gaussian basis functions per dimension.
    K : float or array_like, shape (n_dims,)
        Stiffness (diagonal); the damping is ``D = 2 sqrt(K)``.
    alpha : float
        Decay of the canonical system; ``s(tau) = exp(-alpha)``.
    tolerance : float
        Stop test: the movement is over once the nominal duration has passed and
        ``|x - g| <= max(tolerance |g - x0|, MIN_STOP_RADIUS)``.
    regularization : float
        Relative ridge of the least-squares fit (see :func:`ridge_regression`).
    frame : {"world", "gesture"}
        Where the forcing term is expressed (see the module docstring); ``"gesture"``
        needs ``n_dims == 3`` and equal stiffness in x and y.

    Attributes
    ----------
    weights_ : ndarray, shape (n_basis, n_dims)
    start_, goal_ : ndarray, shape (n_dims,)
        Mean start and goal of the demonstrations.
    duration_ : float
        Mean duration of the demonstrations, seconds.
    """

    def __init__(
        self,
        n_dims: int,
        n_basis: int = 50,
        K: float | Sequence[float] = 1050.0,
        alpha: float = 3.0,
        tolerance: float = 0.05,
        regularization: float = 1e-8,
        frame: str = "world",
    ) -> None:
        if int(n_dims) != n_dims or n_dims < 1:
            raise ValueError(f"n_dims must be a positive integer, got {n_dims}")
        if int(n_basis) != n_basis or n_basis < 1:
            raise ValueError(f"n_basis must be a positive integer, got {n_basis}")
        self.n_dims = int(n_dims)
        self.n_basis = int(n_basis)
        stiffness = np.broadcast_to(np.asarray(K, dtype=float), (self.n_dims,)).copy()
        if not np.all(np.isfinite(stiffness)) or np.any(stiffness <= 0):
            raise ValueError(f"K must be positive and finite, got {K}")
        self.K = stiffness
        self.D = 2.0 * np.sqrt(stiffness)
        self.alpha = positive(alpha, "alpha")
        self.tolerance = positive(tolerance, "tolerance")
        if regularization < 0:
            raise ValueError(f"regularization must be >= 0, got {regularization}")
        self.regularization = float(regularization)
        if frame not in FRAMES:
            raise ValueError(f"frame must be in {FRAMES}, got {frame!r}")
        if frame == "gesture" and (self.n_dims != 3 or stiffness[0] != stiffness[1]):
            raise ValueError("frame='gesture' needs n_dims=3 and the same K in x and y")
        self.frame = frame
        self.centers, self.widths = basis_parameters(self.n_basis, self.alpha)
        self.weights_: np.ndarray | None = None
        self.start_: np.ndarray | None = None
        self.goal_: np.ndarray | None = None
        self.duration_: float | None = None
        self._transitions: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]] = {}

    # -- learning ---------------------------------------------------------------------------

    def fit(self, demos: np.ndarray | Sequence[np.ndarray], dt: float) -> DMP:
        """Learn the forcing term from one or many demonstrations at once.

        Parameters
        ----------
        demos : ndarray, shape (n_steps, n_dims), or a list of them
            Sampled every ``dt`` seconds; lengths may differ. Each is time-normalised
            onto a common grid and all are regressed together.
        dt : float
            Sampling period of the demonstrations, seconds.

        Returns
        -------
        self
        """
        dt = positive(dt, "dt")
        if isinstance(demos, np.ndarray) and demos.ndim == 2:
            demos = [demos]
        demos = [np.asarray(demo, dtype=float) for demo in demos]
        if not demos:
            raise ValueError("demos must hold at least one demonstration")
        for i, demo in enumerate(demos):
            if demo.ndim != 2 or demo.shape[1] != self.n_dims:
                raise ValueError(
                    f"demos[{i}] must have shape (n_steps, {self.n_dims}), got {demo.shape}"
                )
            if len(demo) < 3:
                raise ValueError(f"demos[{i}] must have at least 3 samples, got {len(demo)}")
            if not np.all(np.isfinite(demo)):
                raise ValueError(f"demos[{i}] contains non-finite values")
        originals = demos
        n_samples = max(len(demo) for demo in demos)
        s = np.exp(-self.alpha * np.linspace(0.0, 1.0, n_samples))
        features = rbf_basis(s, self.centers, self.widths)
        if self.frame == "gesture":
            demos = [self._to_gesture_frame(demo, f"demos[{i}]") for i, demo in enumerate(demos)]
        targets = [forcing_targets(*resample(demo, n_samples), s, self.K, self.D) for demo in demos]
        self.weights_ = ridge_regression(
            np.tile(features, (len(demos), 1)), np.concatenate(targets), self.regularization
        )
        self.start_ = np.mean([demo[0] for demo in originals], axis=0)
        self.goal_ = np.mean([demo[-1] for demo in originals], axis=0)
        self.duration_ = float(np.mean([(len(demo) - 1) * dt for demo in demos]))
        logger.debug("fitted %d demonstrations of %d samples", len(demos), n_samples)
        return self

    def _to_gesture_frame(self, demo: np.ndarray, name: str) -> np.ndarray:
        displacement = demo[-1] - demo[0]
        if np.hypot(displacement[0], displacement[1]) < 1e-6:
            raise ValueError(f"{name} has no horizontal displacement; use frame='world'")
        return (demo - demo[0]) @ np.linalg.inv(gesture_frame(displacement)).T

    def forcing(
        self, s: np.ndarray, start: np.ndarray | None = None, goal: np.ndarray | None = None
    ) -> np.ndarray:
        """The learned forcing term ``f(s)`` in the base frame.

        Parameters
        ----------
        s : ndarray, shape (n,)
        start, goal : ndarray, shape (n_dims,)
            Needed with ``frame="gesture"``: they fix the gesture frame.

        Returns
        -------
        f : ndarray, shape (n, n_dims)
        """
        if self.weights_ is None:
            raise RuntimeError("DMP is not fitted: call fit(demos, dt) first")
        f = rbf_basis(np.atleast_1d(s), self.centers, self.widths) @ self.weights_
        if self.frame == "gesture":
            if start is None or goal is None:
                raise ValueError("start and goal are needed for frame='gesture'")
            f = f @ gesture_frame(np.asarray(goal) - np.asarray(start)).T
        return f

    # -- execution --------------------------------------------------------------------------

    def transitions(self, tau: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Cached :func:`transition_matrices` for this stiffness."""
        key = (tau, dt)
        if key not in self._transitions:
            if len(self._transitions) > 64:
                self._transitions.clear()
            self._transitions[key] = transition_matrices(self.K, self.D, tau, dt)
        return self._transitions[key]

    def runner(
        self,
        start: Sequence[float],
        goal: Sequence[float],
        duration: float,
        dt: float = 0.01,
        obstacles: Sequence[Superquadric] = (),
    ) -> DMPRun:
        """Prepare a closed-loop execution; advance it with :meth:`DMPRun.step`."""
        if self.weights_ is None:
            raise RuntimeError("DMP is not fitted: call fit(demos, dt) first")
        return DMPRun(
            self,
            finite_array(start, "start", (self.n_dims,)),
            finite_array(goal, "goal", (self.n_dims,)),
            positive(duration, "duration"),
            positive(dt, "dt"),
            ObstacleField(obstacles, self.n_dims),
        )

    def rollout(
        self,
        start: Sequence[float],
        goal: Sequence[float],
        duration: float,
        dt: float = 0.01,
        obstacles: Sequence[Superquadric] = (),
    ) -> DMPRun:
        """Open-loop rollout from ``start`` to ``goal`` in about ``duration`` seconds.

        Runs until the nominal duration has passed and the stop test holds (or
        ``MAX_OVERRUN`` times the duration, with a warning).

        Returns
        -------
        DMPRun
            ``.t`` (n,), ``.x`` (n, n_dims), ``.v`` (n, n_dims); it can be stepped on.
        """
        run = self.runner(start, goal, duration, dt, obstacles)
        run.run()
        return run


class DMPRun:
    """One execution of a :class:`DMP`: the history so far and the current state.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Times, seconds.
    x, v : ndarray, shape (n, n_dims)
        Positions and velocities (per second) at those times.
    goal : ndarray, shape (n_dims,)
        The current goal (it can change while running).
    tau : float
        The current temporal scale; the nominal duration of the movement.
    clipped_steps : int
        Steps at which an obstacle potential had to be clipped (the path came
        closer to a surface than the potential can represent).
    """

    def __init__(
        self,
        dmp: DMP,
        start: np.ndarray,
        goal: np.ndarray,
        duration: float,
        dt: float,
        field: ObstacleField,
    ) -> None:
        self.dmp = dmp
        self.start = start
        self.goal = goal
        self.tau = duration
        self.dt = dt
        self.field = field
        self.clipped_steps = 0
        self._warned_clipping = False
        self.state = DMPState(0.0, start.copy(), np.zeros_like(start), 1.0)
        self._t: list[float] = [0.0]
        self._x: list[np.ndarray] = [start.copy()]
        self._v: list[np.ndarray] = [np.zeros_like(start)]

    @property
    def t(self) -> np.ndarray:
        return np.asarray(self._t)

    @property
    def x(self) -> np.ndarray:
        return np.asarray(self._x)

    @property
    def v(self) -> np.ndarray:
        return np.asarray(self._v)

    @property
    def converged(self) -> bool:
        """The stop test: nominal duration over and within tolerance of the goal."""
        close = np.linalg.norm(self.state.x - self.goal) <= self.stop_radius
        return bool(self.state.t >= self.tau - 1e-9 and close)

    @property
    def stop_radius(self) -> float:
        """``tolerance |g - x0|``, at least ``MIN_STOP_RADIUS`` (a goal at the start)."""
        distance = float(np.linalg.norm(self.goal - self.start))
        return max(self.dmp.tolerance * distance, MIN_STOP_RADIUS)

    @property
    def done(self) -> bool:
        """Converged, or overran ``MAX_OVERRUN`` times the duration."""
        return self.converged or self.state.t >= MAX_OVERRUN * self.tau

    def set_goal(self, goal: Sequence[float]) -> None:
        """Change the goal online (a ring moved); the movement bends towards it."""
        self.goal = finite_array(goal, "goal", (self.dmp.n_dims,))

    def set_duration(self, duration: float) -> None:
        """Temporal scaling online: the remaining phase runs at the new speed."""
        self.tau = positive(duration, "duration")

    def step(
        self,
        coupling: Sequence[float] | None = None,
        goal: Sequence[float] | None = None,
        duration: float | None = None,
    ) -> np.ndarray:
        """Advance one ``dt``.

        Parameters
        ----------
        coupling : array_like, shape (n_dims,), optional
            External coupling term added to ``phi`` (same units as ``K (g - x)``).
        goal : array_like, shape (n_dims,), optional
            A new goal, as :meth:`set_goal`.
        duration : float, optional
            A new temporal scale, as :meth:`set_duration`.

        Returns
        -------
        x : ndarray, shape (n_dims,)
            The new position.
        """
        if goal is not None:
            self.set_goal(goal)
        if duration is not None:
            self.set_duration(duration)
        extra = None
        if coupling is not None:
            extra = finite_array(coupling, "coupling", (self.dmp.n_dims,))
        self._advance(1, extra)
        return self.state.x.copy()

    def run(self) -> DMPRun:
        """Step open loop until :attr:`done`; returns ``self``."""
        nominal = max(math.ceil((self.tau - self.state.t) / self.dt - 1e-9), 0)
        if nominal:
            self._advance(nominal, None)
        if not self.done:
            # Overrun: the stop test, checked at every step inside the loop.
            remaining = math.ceil((MAX_OVERRUN * self.tau - self.state.t) / self.dt - 1e-9)
            self._advance(max(remaining, 1), None, stop_radius=self.stop_radius)
        if not self.converged:
            logger.warning(
                "DMP did not reach the goal within %.0f %% after %.2f s (distance %.4f)",
                100 * self.dmp.tolerance,
                self.state.t,
                float(np.linalg.norm(self.state.x - self.goal)),
            )
        return self

    def _advance(
        self, n_steps: int, extra: np.ndarray | None, stop_radius: float | None = None
    ) -> None:
        """Integrate ``n_steps`` with constant goal and ``tau``: the inner loop.

        With ``stop_radius`` it stops early at the first step within that distance of
        the goal.
        """
        dmp, tau, dt, state = self.dmp, self.tau, self.dt, self.state
        Ad, Bd = dmp.transitions(tau, dt)
        decay = math.exp(-dmp.alpha * dt / tau)
        # Phase at the middle of each step: the forcing is held over the step.
        s_mid = state.s * math.exp(-dmp.alpha * 0.5 * dt / tau) * decay ** np.arange(n_steps)
        drive = dmp.K * (
            self.goal
            + dmp.forcing(s_mid, self.start, self.goal)
            - (self.goal - self.start) * s_mid[:, None]
        )
        if extra is not None:
            drive += extra
        z = np.concatenate([state.x, state.xd])
        history = np.empty((n_steps, len(z)))
        field = self.field
        n = dmp.n_dims
        clipped = 0
        done = n_steps
        for k in range(n_steps):
            u = drive[k]
            if field:
                repulsion, near = field.force(z[:n])
                u = u + repulsion
                clipped += near
            z = Ad @ z + Bd @ u
            history[k] = z
            if stop_radius is not None and np.linalg.norm(z[:n] - self.goal) <= stop_radius:
                done = k + 1
                break
        t0 = state.t
        self._t.extend(t0 + dt * np.arange(1, done + 1))
        self._x.extend(history[:done, :n])
        self._v.extend(history[:done, n:])
        self.clipped_steps += clipped
        if clipped and not self._warned_clipping:
            self._warned_clipping = True
            logger.warning(
                "obstacle potential clipped at %d steps: the path came within the clipping "
                "distance of a superquadric surface",
                clipped,
            )
        self.state = DMPState(t0 + done * dt, z[:n].copy(), z[n:].copy(), state.s * decay**done)
