"""One seeded ring_transfer episode: two arms, perception, reach, the service, faults.

:func:`run_transfer_episode` builds a :class:`~sim.transfer_scene.RingTransferScene` for the
seed, a :class:`~perception.pipeline.Perceiver` configured for it, each arm's kinematic
workspace (:class:`ReachModel`), the :class:`~sim.transfer_executor.TransferExecutor`, opens
a ``ring_transfer`` session on the reasoning service and runs the
:class:`~sim.worker.Worker` loop until ``end`` (or a hold, a rejected view, the time
budget). Faults, injected at a seeded moment:

- ``drop``: the ring slips out of the hand (``scene.inject_drop``: the finger force goes
  slack) while a seeded ``carry_and_leave`` carries it or while a seeded ``handover`` brings
  it to the hand-over point, once it is away from every peg and above a place some arm
  reaches; the reasoner must answer ``drop`` (Q6) and re-grasp it (Q2).
- ``move``: during the approach of a seeded ``move_and_grasp`` the approached ring is taken
  by an external agent and laid on a free place of the same side (``scene.move_ring``); the
  decision stays ``move_and_grasp`` and the DMP's goal changes online.

Success is decided only from the scene's final ground truth: every ring threaded on the
peg of its color.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from sim import transfer_scene as ts
from sim.episode import (
    EE_AT_START_TOLERANCE,
    EpisodeConfig,
    EpisodeResult,
    Plant,
    SeededFault,
    ring_outcome,
    run_loop,
)
from sim.executor import down_rotation
from sim.transfer_executor import (
    GRASP_OVER_TUBE,
    PREGRASP_HEIGHT,
    THREAD_DEPTH,
    TransferExecutor,
    arm_kinematics,
)
from sim.transfer_perception import perception_config, top_view
from sim.worker import ServiceClient

logger = logging.getLogger(__name__)

TASK = "ring_transfer"

REACH_LIFT = 0.06
"""A ring is reached when the arm can grasp it and lift it this far (its extraction)."""

REACH_GRID = 0.005
"""Reach is computed once per position on this grid (metres), at the grid point:
perception's millimetre jitter does not re-run the IK, and the answer for a place is the
same whichever episode asked first."""

DROP_PEG_DISTANCE = ts.RING_OUTER_RADIUS + 0.04
"""A drop is injected only while the held ring's centre is this far (metres, in the plane)
from every peg's axis: the falling ring cannot land on or against one."""

DROP_ACTIONS = ("carry_and_leave", "handover")
"""Actions during which a ``drop`` fault may hit; ``drop_in`` narrows it to one."""


class ReachModel:
    """Each arm's kinematic workspace: which arms reach a ring or a peg.

    Reached means every pose of the gesture there has a pinocchio IK solution with the
    gripper pointing down, within the joint limits and clear of the board: for a ring, its
    grasp at the rim, the pre-grasp above it and the lift of an extraction; for a peg, the
    grasp frame of a ring held over it and lowered onto it. Pegs are not obstacles here:
    the workspace is the arm's, whatever stands on the board (a ring threaded on a tall
    peg is still in it; the executor plans around the pegs). Each place is rounded to the
    nearest point of a ``REACH_GRID`` grid, where the poses are solved once and cached.
    """

    def __init__(self, kinematics: dict[str, Any] | None = None) -> None:
        self.kinematics = kinematics or {name: arm_kinematics(name) for name in ts.ARMS}
        self._cache: dict[tuple, bool] = {}

    def ring(self, position: list[float]) -> list[str]:
        """The arms that reach a ring centred at ``position`` (3,): each grasps it at the
        rim facing its base, as the executor does."""
        centre = np.asarray(position, dtype=float)
        z = max(centre[2] + GRASP_OVER_TUBE, ts.RIM_GRASP_HEIGHT)
        reached = []
        for name in ts.ARMS:
            toward = ts.TOWARD_BASE[name]
            at = _on_grid(np.array([*(centre[:2] + toward * ts.RING_RADIUS), z]))
            rotation = down_rotation(math.atan2(toward[1], toward[0]))
            poses = [
                (at + np.array([0.0, 0.0, PREGRASP_HEIGHT]), rotation),
                (at, rotation),
                (at + np.array([0.0, 0.0, REACH_LIFT]), rotation),
            ]
            if self._reach((name, "ring", *_grid(at)), name, poses):
                reached.append(name)
        return reached

    def peg(self, position: list[float], height: float) -> list[str]:
        """The arms that reach a peg with its foot at ``position`` (3,), ``height`` tall: a
        ring held by its rim facing the arm's base, over the peg and lowered onto it."""
        foot, height = _on_grid(np.asarray(position, dtype=float)), round(height, 3)
        top = foot[2] + height
        reached = []
        for name in ts.ARMS:
            toward = ts.TOWARD_BASE[name]
            rim = foot[:2] + toward * ts.RING_RADIUS
            rotation = down_rotation(math.atan2(toward[1], toward[0]))
            poses = [
                (np.array([*rim, top + 0.08 + GRASP_OVER_TUBE]), rotation),
                (np.array([*rim, top - THREAD_DEPTH + GRASP_OVER_TUBE]), rotation),
            ]
            if self._reach((name, "peg", *_grid(foot), height), name, poses):
                reached.append(name)
        return reached

    def _reach(self, key: tuple, name: str, poses: list) -> bool:
        if key not in self._cache:
            self._cache[key] = self.kinematics[name].reaches(poses, ts.START_Q)
        return self._cache[key]

    def point(self, xy: np.ndarray) -> list[str]:
        """The arms that could grasp a ring lying flat with its centre at ``xy`` (2,)."""
        return self.ring([float(xy[0]), float(xy[1]), ts.RING_TUBE_RADIUS])


@functools.cache
def shared_reach() -> ReachModel:
    """The process's one :class:`ReachModel`: the arms' bases never move, so a place's answer
    holds for every episode (an evaluation's worker process computes it once)."""
    return ReachModel()


def _grid(point: np.ndarray) -> tuple[int, ...]:
    return tuple(int(v) for v in np.round(np.asarray(point, dtype=float) / REACH_GRID))


def _on_grid(point: np.ndarray) -> np.ndarray:
    """``point``'s nearest point of the ``REACH_GRID`` grid (a cached answer is that point's,
    not the first asker's: an evaluation's worker asks in the order its episodes run)."""
    return np.asarray(_grid(point), dtype=float) * REACH_GRID


class TransferFaults(SeededFault):
    """The ring_transfer fault (a :class:`~sim.episode.SeededFault`): a drop during the
    ``occurrence``-th carry or hand-over, or a move of the ring the ``occurrence``-th
    ``move_and_grasp`` approaches, to a free place on the same side.

    Parameters
    ----------
    kind : str
        ``"none"``, ``"drop"`` or ``"move"``.
    scene : RingTransferScene
    rng : numpy.random.Generator
        The fault's own generator (independent of the scene's).
    reach : ReachModel
        Where a dropped ring could be grasped again (a drop is held back until the ring
        is above a place some arm reaches).
    drop_in : str or None
        ``"carry_and_leave"`` or ``"handover"``: drop only during that action.
    """

    def __init__(
        self,
        kind: str,
        scene: ts.RingTransferScene,
        rng: np.random.Generator,
        reach: ReachModel,
        drop_in: str | None = None,
    ) -> None:
        if drop_in not in (None, *DROP_ACTIONS):
            raise ValueError(
                f"drop_in must be one of {list(DROP_ACTIONS)} or None, got {drop_in!r}"
            )
        super().__init__(kind, scene, rng, len(scene.layout.colors))
        self.reach = reach
        self.actions = {
            "drop": (drop_in,) if drop_in else DROP_ACTIONS,
            "move": ("move_and_grasp",),
        }.get(kind, ())
        self._seen = 0  # fault-eligible actions started so far
        self._current: Any = None

    def __call__(self, run: Any) -> None:
        if self._follow_slip():
            return
        if not self.actions or self.injected is not None or run.name not in self.actions:
            return
        if run is not self._current:
            self._current = run
            self._index = self._seen
            self._seen += 1
        if self._index < self.occurrence:
            return
        phase = {"carry_and_leave": "carry", "handover": "bring", "move_and_grasp": "approach"}[
            run.name
        ]
        if self._passed(run, phase):
            self.occurrence = self._seen  # its moment passed without a fault: the next one
            return
        if not self._due(run, phase):
            return
        if self.kind == "drop":
            self._drop(run)
        else:
            self._move(run.ring)

    def _held(self, slipping: dict) -> str | None:
        return self.scene.held_ring(slipping["arm"])

    def _drop(self, run: Any) -> None:
        holder = run.holder or run.arm
        color = self.scene.held_ring(holder)
        if color is None:
            return
        centre = np.asarray(self._ring(color)["position"], dtype=float)
        # where it would land: it keeps the hand's horizontal velocity while it falls
        velocity = np.asarray(self.scene.client.getBaseVelocity(self.scene.rings[color])[0])
        fall = math.sqrt(2.0 * max(centre[2] - ts.RING_TUBE_RADIUS, 0.0) / 9.81)
        landing = centre[:2] + velocity[:2] * fall
        pegs = [spec.xy for spec in self.scene.peg_specs.values()]
        for xy in (centre[:2], landing):
            if min(np.linalg.norm(xy - peg) for peg in pegs) < DROP_PEG_DISTANCE:
                return  # a ring let go above a peg could land on it or lean on it
        if not self.reach.point(landing):
            return  # nobody could grasp it where it would fall
        self.scene.inject_drop(holder)
        self._slipping = {
            "kind": "drop",
            "during": run.name,
            "arm": holder,
            "ring": color,
            "time": self.scene.time,
            "at": [round(float(v), 4) for v in centre],
            "landing": [round(float(v), 4) for v in landing],
        }

    def _place(self, here: np.ndarray) -> np.ndarray:
        """A seeded place on ``here``'s side of the board (the zone mirrored to the right)."""
        xy = self.rng.uniform((ts.ZONE_X[0], ts.ZONE_Y[0]), (ts.ZONE_X[1], ts.ZONE_Y[1]))
        xy[1] *= 1.0 if ts.side_of(here) == "left" else -1.0
        return xy


class TransferPlant(Plant):
    """The two simulated arms as the worker sees them: camera + perception + reach out,
    actions in (a :class:`~sim.episode.Plant`).

    Parameters
    ----------
    scene : RingTransferScene
    perceiver : Perceiver
        Configured with :func:`perception_config`.
    executor : TransferExecutor
    reach : ReachModel
    keep_frames : bool
        Keep every camera frame (RGB, half resolution) for ``--video``.
    """

    FRAME_STRIDE = 2

    def __init__(
        self,
        scene: ts.RingTransferScene,
        perceiver: Any,
        executor: TransferExecutor,
        reach: ReachModel,
        keep_frames: bool = False,
    ) -> None:
        super().__init__(scene, perceiver, executor, keep_frames)
        self.reach = reach

    def arms(self) -> list[dict]:
        facts = []
        for name in ts.ARMS:
            position, _ = self.scene.arm(name).ee_pose()
            at_start = np.linalg.norm(position - ts.START_EE_POSITION[name]) < EE_AT_START_TOLERANCE
            facts.append(
                {
                    "name": name,
                    "at_start": bool(at_start),
                    "gripper": self.scene.arm(name).gripper_state(),
                }
            )
        return facts

    def observe(self, last_action: dict | None) -> dict:
        times = self.executor.times
        frame = self._render()
        ring = None if last_action is None else last_action.get("ring")
        holder = self.executor.tracked_arm(self.run, ring) if ring else None
        hand = holder or ts.ARMS[0]
        robot = {
            "ee_at_start": False,  # peg-and-ring's robot fact; this task reports arms instead
            "gripper": self.scene.arm(hand).gripper_state(),
            "ee_position": np.asarray(self.scene.arm(hand).ee_pose()[0], dtype=float),
        }
        with times.measure("perception"):
            perception = self.perceiver.perceive(frame, robot, carried=ring if holder else None)
        with times.measure("reach"):
            rings = [
                {
                    "color": r.color,
                    "position": _round(r.pose.center),
                    "grasp_point": _round(r.grasp_point),
                    "on_peg": r.around_peg,
                    "reach": self.reach.ring(_round(r.pose.center)),
                }
                for r in perception.rings
            ]
            pegs = [
                {
                    **_peg_fact(p),
                    "reach": self.reach.peg(_round(p.pose.position), round(p.pose.height, 4)),
                }
                for p in perception.pegs
            ]
        observation = {
            "task": TASK,
            "arms": self.arms(),
            "rings": rings,
            "pegs": pegs,
            "handover_point": list(ts.HANDOVER_POINT),
            "tracking": _tracking(last_action, perception, holder),
            "last_action": last_action,
        }
        self._remember(frame, perception, observation)
        self.executor.perception = perception
        return observation

    def _view(self) -> Any:
        return top_view()


def _round(vector: Any) -> list[float]:
    return [round(float(v), 4) for v in vector]


def _peg_fact(peg: Any) -> dict:
    return {
        "id": peg.id,
        "color": peg.color,
        "position": _round(peg.pose.position),
        "height": round(float(peg.pose.height), 4),
    }


def _tracking(last_action: dict | None, perception: Any, holder: str | None) -> bool | None:
    """Whether the ring of a running or failed carry or hand-over is seen in a gripper."""
    if last_action is None or last_action["name"] not in DROP_ACTIONS:
        return None
    if last_action["status"] not in ("running", "failed"):
        return None
    return bool(holder and perception.tracking is not None and perception.tracking.tracked)


@dataclass
class TransferResult(EpisodeResult):
    """An :class:`~sim.episode.EpisodeResult` of a ring_transfer episode."""

    ACTION_PARAMETERS: ClassVar[tuple[str, ...]] = ("arm", "to_arm", "ring")

    predicted_contacts: dict = field(default_factory=dict)
    arm_contacts: int = 0
    failure: str | None = None

    @property
    def handovers(self) -> int:
        """Hand-overs started (each ``handover`` decision that began an action)."""
        return sum(
            1 for r in self.log.records if r.event == "start" and r.decision["action"] == "handover"
        )

    def summary(self) -> dict:
        summary = super().summary()
        records = self.log.records
        summary.update(
            {
                "task": TASK,
                "handovers": self.handovers,
                "handovers_done": sum(
                    1
                    for r in records
                    if (r.last_action or {}).get("name") == "handover"
                    and (r.last_action or {}).get("status") == "done"
                    and r.event == "start"
                ),
                "predicted_contacts": self.predicted_contacts,
                "arm_contacts": self.arm_contacts,
                "failure": self.failure,
            }
        )
        return summary


def failure_reason(success: bool, log: Any, rings: list[dict], reach: ReachModel) -> str | None:
    """Why an episode failed, in one sentence: how the loop stopped, what the service said
    last, and each ring left off its peg (out of both arms' reach, if so)."""
    if success:
        return None
    parts = [f"the loop stopped with {log.outcome!r}"]
    if log.records and log.outcome in ("hold", "rejected"):
        parts.append("last: " + "; ".join(log.records[-1].decision.get("because") or ()))
    for ring in rings:
        if ring["on_its_peg"]:
            continue
        x, y, z = ring["position"]
        where = f"ring {ring['color']} at ({x:.3f}, {y:.3f}, {z:.3f})"
        if z < 2 * ts.RING_TUBE_RADIUS and not reach.point(np.array([x, y])):
            where += ", out of both arms' reach"
        parts.append(where)
    return "; ".join(parts)


def ring_outcomes(truth: dict) -> list[dict]:
    """Per ring, from the scene's ground truth only: is it threaded on the peg of its color?"""
    pegs = {p["id"]: p for p in truth["pegs"]}
    return [
        ring_outcome(ring, pegs[ring["color"]], ring["on_peg"], ring["on_target"], orientation=True)
        for ring in truth["rings"]
    ]


def run_transfer_episode(
    config: EpisodeConfig,
    service_url: str,
    client: ServiceClient | None = None,
    keep_trajectories: bool = True,
    keep_frames: bool = False,
    on_tick: Any = None,
) -> TransferResult:
    """Run one ring_transfer episode against the service at ``service_url``.

    Parameters are :func:`~sim.episode.run_episode`'s (``config.drop_during`` narrows a
    ``drop`` fault to one action). Every control period also counts whether the two arms
    touch (``arm_contacts``).
    """
    from perception.pipeline import Perceiver

    started = time.perf_counter()
    with ts.RingTransferScene(config.seed) as scene:
        reach = shared_reach()
        faults = TransferFaults(
            config.inject, scene, np.random.default_rng([config.seed, 7]), reach, config.drop_during
        )
        executor = TransferExecutor(scene, on_step=faults)
        plant = TransferPlant(scene, Perceiver(perception_config()), executor, reach, keep_frames)
        arm_contacts = [0]

        def tick(run: Any, scene: ts.RingTransferScene) -> None:
            if scene.client.getContactPoints(scene.arms["left"].body, scene.arms["right"].body):
                arm_contacts[0] += 1
            if on_tick is not None:
                on_tick(run, scene)

        fields = run_loop(
            config,
            service_url,
            client,
            plant,
            faults,
            ring_outcomes,
            started=started,
            keep_trajectories=keep_trajectories,
            on_tick=tick,
            task=TASK,
        )
        return TransferResult(
            **fields,
            predicted_contacts=executor.predicted_contacts(),
            arm_contacts=arm_contacts[0],
            failure=failure_reason(fields["success"], fields["log"], fields["rings"], reach),
        )
