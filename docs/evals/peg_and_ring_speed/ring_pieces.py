"""A ring of fewer capsules: the physics step's cost and the scripted carry's quality.

Seeds 3400-3405, the green ring built from 12 (as in the scene), 8 and 6 capsules: the
rings settle, the green one is grasped at its rim, lifted, carried over its peg at 0.3 m/s
and let go there (the helpers of tests/sim/test_scene.py). Printed per case: the mean wall
time of a physics step over the whole manipulation, whether the ring was still held over
the peg, its tilt and centre error there, and whether it ended on the peg.

Run from the repository: python docs/evals/peg_and_ring_speed/ring_pieces.py
"""

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repository

import sim.scene as S
import tests.sim.test_scene as T

COLOR = "green"


def carry(seed: int, pieces: int) -> str:
    S.RING_PIECES = pieces  # read when the scene builds its rings
    with S.PegRingScene(seed) as scene:
        scene.step(600)
        steps, seconds = 0, 0.0
        step = scene.step

        def timed_step(n: int = 1) -> None:
            nonlocal steps, seconds
            started = time.perf_counter()
            step(n)
            seconds += time.perf_counter() - started
            steps += n

        scene.step = timed_step
        offset, quaternion = T._grasp_and_lift(scene, COLOR)
        peg = np.array(T._peg(scene, COLOR)["position"])
        above = peg - offset
        above[2] = S.PEG_HEIGHT + 0.1
        T._move(scene, above, quaternion, peak_speed=0.3)
        ring = T._ring(scene, COLOR)
        error_mm = 1e3 * float(np.linalg.norm(np.subtract(ring["position"][:2], peg[:2])))
        tilt = math.degrees(T._tilt(ring["orientation"]))
        above[2] = S.PEG_HEIGHT + S.RING_TUBE_RADIUS + 0.01 - offset[2]
        T._move(scene, above, quaternion, peak_speed=0.1)
        scene.open_gripper()
        scene.step(480)
        on_peg = {r["color"]: r for r in scene.ground_truth()["rings"]}[COLOR]["on_peg"]
        return (
            f"seed {seed}, {pieces:2d} capsules: {seconds / steps * 1e3:.3f} ms a step, "
            f"held {ring['in_gripper']}, tilt {tilt:.1f} deg, {error_mm:.1f} mm off the peg's "
            f"axis, on its peg {on_peg}"
        )


if __name__ == "__main__":
    for seed in range(3400, 3406):
        for pieces in (12, 8, 6):
            print(carry(seed, pieces), flush=True)
