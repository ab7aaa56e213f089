"""The demonstrations of each gesture, shipped as package data, and their fitted DMPs.

>>> from motion.demonstrations import load, fitted_dmp
>>> demos = load("carry_and_leave")          # 15 arrays of shape (n_steps, 3), DT apart
>>> dmp = fitted_dmp("carry_and_leave")      # fitted once per process
"""

from __future__ import annotations

from functools import cache
from importlib import resources

import numpy as np

from motion.dmp import DMP

#: Sampling period of the shipped demonstrations, seconds.
DT = 0.01
#: The gestures with demonstrations, one per motion action of the task model.
GESTURES = ("move_and_grasp", "carry_and_leave")

__all__ = ["DT", "GESTURES", "fitted_dmp", "load"]


def load(gesture: str) -> list[np.ndarray]:
    """The shipped demonstrations of ``gesture``.

    Returns
    -------
    demos : list of ndarray, shape (n_steps_i, 3)
        Grasp-frame positions in the base frame, sampled every ``DT`` seconds.
    """
    if gesture not in GESTURES:
        raise ValueError(f"gesture must be in {list(GESTURES)}, got {gesture!r}")
    path = resources.files(__name__).joinpath(f"{gesture}.npz")
    with resources.as_file(path) as file, np.load(file) as data:
        return [data[key] for key in sorted(k for k in data.files if k.startswith("demo_"))]


@cache
def fitted_dmp(gesture: str, n_basis: int = 50) -> DMP:
    """A 3-D :class:`~motion.dmp.DMP` fitted on all demonstrations of ``gesture`` (cached).

    Its forcing term lives in the gesture frame (``frame="gesture"``), so it can be
    re-targeted in any direction over the board. Treat it as read-only: it is shared.
    """
    return DMP(3, n_basis=n_basis, frame="gesture").fit(load(gesture), DT)
