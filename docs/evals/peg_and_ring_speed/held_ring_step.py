"""Where a physics step with one ring held still in the hand goes: collision or solver.

Seed 3400: the rings settle and sleep, the red one is grasped at its rim and lifted to
0.2 m; from that saved state, 960 steps are timed at 50, 20, 10 and 1 solver iterations
(twice each), and the contact points of one step are counted per body pair.

Run from the repository: python docs/evals/peg_and_ring_speed/held_ring_step.py
"""

import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repository

import sim.scene as S
from tests.sim.test_scene import _grasp_and_lift

COLOR = "red"


def main() -> None:
    scene = S.PegRingScene(seed=3400)
    scene.step(600)  # the rings settle and fall asleep
    _grasp_and_lift(scene, COLOR, lift_to=0.2)
    client = scene.client
    held = client.saveState()
    for _ in range(2):
        for iterations in (50, 20, 10, 1):
            client.restoreState(held)
            client.setPhysicsEngineParameter(numSolverIterations=iterations)
            started = time.perf_counter()
            for _ in range(960):
                client.stepSimulation()
            per_step_ms = (time.perf_counter() - started) / 960 * 1e3
            z = client.getBasePositionAndOrientation(scene.rings[COLOR])[0][2]
            print(f"{iterations:2d} iterations: {per_step_ms:.3f} ms a step, ring at z {z:.4f} m")
    client.restoreState(held)
    client.setPhysicsEngineParameter(numSolverIterations=50)
    client.stepSimulation()
    names = {body: color for color, body in scene.rings.items()}
    names[scene.robot] = "panda"
    pairs = Counter(
        (names.get(p[1], p[1]), p[3], names.get(p[2], p[2]), p[4])
        for p in client.getContactPoints()
    )
    for (body_a, link_a, body_b, link_b), count in sorted(pairs.items(), key=str):
        print(f"contact points {body_a} link {link_a} - {body_b} link {link_b}: {count}")


if __name__ == "__main__":
    main()
