"""Two Pandas on one board: the reach bound that lets the workspace skip hopeless IK."""

from __future__ import annotations

import numpy as np

from motion.bimanual import ArmKinematics


def test_the_reach_bound_never_excludes_a_pose_some_configuration_reaches():
    arm = ArmKinematics("left", (0.5, 0.7, 0.0), -np.pi / 2, (0.15, 0.85, -0.48, 0.48))
    rng = np.random.default_rng(0)
    pushed_beyond = 0
    for _ in range(3000):
        pose = arm.fk(rng.uniform(arm.lower, arm.upper))
        assert not arm.beyond_reach(pose[:3, 3], pose[:3, :3])
        # pushed 2 cm farther from the shoulder, a pose at the edge is beyond: the bound is
        # tight there, not merely true
        away = pose[:3, 3] - np.array([0.5, 0.7, 0.333])
        pushed_beyond += arm.beyond_reach(
            pose[:3, 3] + 0.02 * away / np.linalg.norm(away), pose[:3, :3]
        )
    assert pushed_beyond > 0
    assert arm.beyond_reach((0.5, -0.3, 0.01))  # the far side of the board, pointing down
    assert not arm.beyond_reach((0.5, 0.2, 0.01))  # its own side
