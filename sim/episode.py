"""One seeded peg-and-ring episode: scene, perception, service, executor, faults.

:func:`run_episode` builds a :class:`~sim.scene.PegRingScene` for the seed, a
:class:`~perception.pipeline.Perceiver`, the :class:`~sim.executor.Executor`,
opens a session on the reasoning service and runs the :class:`~sim.worker.Worker`
loop until ``end`` (or a hold / time budget). Faults are injected at a seeded
moment:

- ``drop``: during the carry phase of a seeded ``carry_and_leave``, once the
  hand is away from every peg, the ring slips out of the hand
  (``scene.inject_drop()``); the reasoner must answer ``drop`` and then
  re-grasp that ring.
- ``move``: during the approach of a seeded ``move_and_grasp`` the approached
  ring is moved to another free place on the board (``scene.move_ring``, the
  only time a ring is placed by hand: an external agent moving it); the
  decision stays ``move_and_grasp`` and the DMP's goal changes online.

Success is decided only from the scene's final ground truth: every ring
resting around the peg of its color.

What every task's episode shares lives here too, and :mod:`sim.transfer_episode` (the
ring_transfer task) fills in its own parts: the closed loop and the result it yields
(:func:`run_loop`), the worker's plant (:class:`Plant`), the fault's seeded moment
(:class:`SeededFault`), the rings' and pegs' outcomes, :class:`EpisodeResult`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np

from knowledge.types import Decision
from sim.worker import DecisionRecord, ServiceClient, Worker, WorkerConfig, WorkerLog

logger = logging.getLogger(__name__)

INJECTIONS = ("none", "drop", "move")
TASKS = ("peg_and_ring", "ring_transfer")

EE_AT_START_TOLERANCE = 0.01
"""Metres between the grasp frame and its start position that still count as 'at start'."""

DROP_PEG_DISTANCE = 0.09
"""A drop is injected only while the hand is this far (metres, in the plane) from other pegs..."""

DROP_TARGET_PEG_DISTANCE = 0.08
"""...and this far from the peg it carries the ring to (the ring's centre, 3 cm from the hand,
is then at least 5 cm from that peg's axis: a falling ring cannot catch on it)."""

MOVE_MIN_DISTANCE = 0.06
"""A moved ring lands at least this far (metres) from where it was."""

MOVE_ATTEMPTS = 200
"""Seeded places drawn for a moved ring before the fault is skipped as having no free place
(most draws on the board are free: 200 misses mean there is no room to move it to)."""

SETTLE_AFTER_END = 1.0
"""Simulated seconds the scene runs on after the last decision, before the ground truth is read."""


PHASES_AFTER = {
    "carry": ("lower", "release", "retreat"),
    "bring": (
        "present",
        "receive",
        "reach_in",
        "close",
        "release",
        "withdraw",
        "turn",
        "back_off",
        "set_down",
    ),
    "approach": ("descend", "close", "back_off"),
}
"""The phases of an action after the one a fault hits (see :mod:`sim.executor` and
:mod:`sim.transfer_executor`): once the run is in one, the fault's moment has passed."""


@dataclass(frozen=True)
class EpisodeConfig:
    """Everything that determines an episode (with the code version).

    Attributes
    ----------
    backend : str
        ``"asp"`` or ``"owl"``.
    seed : int
        Seeds the scene and the fault's moment.
    inject : str
        ``"none"``, ``"drop"`` or ``"move"``.
    control_period : float
        Simulated seconds between observations while an action runs.
    max_time : float
        Simulated time budget (seconds).
    hold_timeout : float
        Simulated seconds of consecutive ``hold`` after which the episode stops.
    task : str
        ``"peg_and_ring"`` (one Panda, :mod:`sim.scene`) or ``"ring_transfer"`` (two,
        :mod:`sim.transfer_episode`).
    drop_during : str or None
        ring_transfer only: a ``drop`` fault hits only this action (``"carry_and_leave"`` or
        ``"handover"``); None: either.
    """

    backend: str = "asp"
    seed: int = 0
    inject: str = "none"
    control_period: float = 0.1
    max_time: float = 90.0
    hold_timeout: float = 3.0
    task: str = "peg_and_ring"
    drop_during: str | None = None

    def __post_init__(self) -> None:
        if self.inject not in INJECTIONS:
            raise ValueError(f"inject must be one of {list(INJECTIONS)}, got {self.inject!r}")
        if self.task not in TASKS:
            raise ValueError(f"task must be one of {list(TASKS)}, got {self.task!r}")
        if self.drop_during is not None and self.task != "ring_transfer":
            raise ValueError("drop_during applies to the ring_transfer task only")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")

    def worker_config(self) -> WorkerConfig:
        return WorkerConfig(
            control_period=self.control_period,
            max_time=self.max_time,
            hold_timeout=self.hold_timeout,
        )


class SeededFault:
    """What every task's fault injector shares: the seeded moment, a drop that counts once
    the ring is out of the hand, a move to a seeded free place.

    Parameters
    ----------
    kind : str
        One of :data:`INJECTIONS`.
    scene : PegRingScene or RingTransferScene
        The scene to disturb.
    rng : numpy.random.Generator
        The fault's own generator (independent of the scene's).
    n_rings : int
        Rings in the scene: the fault hits the ``occurrence``-th action it may hit
        (uniform in ``[0, n_rings)``) once the phase it hits is ``fraction`` done (uniform
        in [0.2, 0.5]); if that moment passes without a fault, the next such action's.

    ``injected`` describes the fault once it happened: a drop only once the ring has left
    the fingers (``out_of_hand``, simulated seconds); a fault with nothing to act on (a drop
    with nothing in the hand, a move with no free place) is recorded with ``skipped``.
    A task's injector is called every physics step with the running action.
    """

    def __init__(self, kind: str, scene: Any, rng: np.random.Generator, n_rings: int) -> None:
        if kind not in INJECTIONS:
            raise ValueError(f"kind must be one of {list(INJECTIONS)}, got {kind!r}")
        self.kind = kind
        self.scene = scene
        self.rng = rng
        self.occurrence = int(rng.integers(0, n_rings))
        self.fraction = float(rng.uniform(0.2, 0.5))
        self.injected: dict | None = None
        self._slipping: dict | None = None  # a drop begun: the ring has not left the hand yet

    def _follow_slip(self) -> bool:
        """While a begun drop's ring is still in the hand: record the drop once it has left
        the fingers. True while a drop has begun (the step has nothing else to do)."""
        if self._slipping is None:
            return False
        if self._held(self._slipping) != self._slipping["ring"]:
            self.injected = {**self._slipping, "out_of_hand": self.scene.time}
            self._slipping = None
            logger.info("injected %s", self.injected)
        return True

    def _held(self, slipping: dict) -> str | None:
        """The ring in the hand a drop began in (``slipping``, its record)."""
        return self.scene.held_ring()

    @staticmethod
    def _passed(run: Any, phase: str) -> bool:
        """The moment in ``phase`` of ``run`` has passed: it stopped, or a later phase runs."""
        return run.status != "running" or run.phase in PHASES_AFTER[phase]

    def _due(self, run: Any, phase: str) -> bool:
        """It is the fault's moment: ``run`` is in ``phase``, at least ``fraction`` done."""
        return run.phase == phase and run.progress >= self.fraction

    def _place(self, here: np.ndarray) -> np.ndarray:
        """A seeded candidate place (2,) for a ring moved from ``here`` (2,)."""
        raise NotImplementedError

    def _move(self, color: str) -> None:
        """Move ring ``color`` to a seeded free place at least ``MOVE_MIN_DISTANCE`` from
        where it is (:meth:`_place` draws it; the scene refuses a place that is not free),
        and record it: skipped when ``MOVE_ATTEMPTS`` draws found none."""
        here = np.asarray(self._ring(color)["position"][:2], dtype=float)
        for _ in range(MOVE_ATTEMPTS):
            xy = self._place(here)
            if np.linalg.norm(xy - here) < MOVE_MIN_DISTANCE:
                continue
            try:
                self.scene.move_ring(color, xy)
            except ValueError:
                continue
            self.injected = {
                "kind": "move",
                "ring": color,
                "time": self.scene.time,
                "from": [float(v) for v in here],
                "to": [float(v) for v in xy],
            }
            logger.info("injected %s", self.injected)
            return
        logger.warning("no free place to move ring %s; fault skipped", color)
        self.injected = {"kind": "move", "ring": color, "skipped": True}

    def _ring(self, color: str) -> dict:
        return next(r for r in self.scene.ground_truth()["rings"] if r["color"] == color)


class FaultInjector(SeededFault):
    """The peg-and-ring fault (a :class:`SeededFault`): a drop during the carry of the
    ``occurrence``-th ``carry_and_leave``, once the hand is away from the pegs (else it passes
    to the next carry), or a move of the ring the ``occurrence``-th ``move_and_grasp``
    approaches, to a free place on the board. Parameters are :class:`SeededFault`'s.
    """

    def __init__(self, kind: str, scene: Any, rng: np.random.Generator, n_rings: int) -> None:
        super().__init__(kind, scene, rng, n_rings)
        self._pegs_xy = {
            p["color"]: np.asarray(p["position"][:2], dtype=float)
            for p in scene.ground_truth()["pegs"]
        }
        self._action = {"drop": "carry_and_leave", "move": "move_and_grasp"}.get(kind)
        self._phase = {"drop": "carry", "move": "approach"}.get(kind)

    def __call__(self, run: Any) -> None:
        if self._follow_slip() or self._action is None or self.injected is not None:
            return
        if run.name != self._action or run.index != self.occurrence:
            return
        if self._passed(run, self._phase):
            self.occurrence += 1  # its moment passed without a fault: disturb the next one
            return
        if not self._due(run, self._phase):
            return
        if self.kind == "move":
            self._move(run.ring)
        elif not self._near_a_peg(run.peg):  # a ring let go above a peg could fall onto it
            color = self.scene.inject_drop()
            if color is None:  # the hand holds nothing: there is nothing to drop
                self.injected = {"kind": "drop", "ring": run.ring, "skipped": True}
                logger.warning("drop: no ring in the hand at %.2f s; skipped", self.scene.time)
            else:
                self._slipping = {"kind": "drop", "ring": color, "time": self.scene.time}

    def _near_a_peg(self, target_peg: str | None) -> bool:
        hand = np.asarray(self.scene.ee_pose()[0][:2], dtype=float)
        for color, xy in self._pegs_xy.items():
            limit = DROP_TARGET_PEG_DISTANCE if color == target_peg else DROP_PEG_DISTANCE
            if np.linalg.norm(xy - hand) < limit:
                return True
        return False

    def _place(self, here: np.ndarray) -> np.ndarray:
        from sim.scene import WORKSPACE_X, WORKSPACE_Y

        return self.rng.uniform((WORKSPACE_X[0], WORKSPACE_Y[0]), (WORKSPACE_X[1], WORKSPACE_Y[1]))


class Plant:
    """The simulated robot as the worker sees it: camera + perception out, actions in.

    What every task's plant shares: the scene's time, the executor's actions, and the
    record of what perception saw (the last frame and perception for snapshots, the frames
    for ``--video``, settled rings seen elsewhere). A task's :meth:`observe` renders,
    perceives and builds its observation, then hands them to :meth:`_remember`.

    Parameters
    ----------
    scene : PegRingScene or RingTransferScene
    perceiver : Perceiver
    executor : Executor or TransferExecutor
    keep_frames : bool
        Keep every camera frame (RGB, every ``FRAME_STRIDE``-th pixel) for ``--video``.
    """

    FRAME_STRIDE = 1
    """Pixels kept of a video frame: every one (a task with a larger view keeps fewer)."""

    def __init__(self, scene: Any, perceiver: Any, executor: Any, keep_frames: bool = False):
        self.scene = scene
        self.perceiver = perceiver
        self.executor = executor
        self.keep_frames = keep_frames
        self.frames: list[np.ndarray] = []
        self.last_frame: Any = None
        self.last_perception: Any = None
        self.corrections: list[dict] = []  # frames where a settled ring was seen elsewhere
        self.run: Any = None  # the run the worker advances (the executor's last one)
        self._observation: dict | None = None

    @property
    def time(self) -> float:
        return self.scene.time

    def observe(self, last_action: dict | None) -> dict:
        raise NotImplementedError

    def _render(self) -> Any:
        with self.executor.times.measure("render"):
            return self.scene.render()

    def _remember(self, frame: Any, perception: Any, observation: dict) -> None:
        """Keep what this observation was made of; the executor plans from it."""
        self.corrections += [
            {
                "time": round(self.scene.time, 6),
                "ring": ring.color,
                "seen": [round(float(v), 4) for v in ring.pose.center],
            }
            for ring in perception.overridden
        ]
        self.last_frame = frame
        self.last_perception = perception
        self._observation = observation
        self.executor.observation = observation  # a re-targeted approach re-reads the ring
        if self.keep_frames:
            stride = self.FRAME_STRIDE
            self.frames.append(frame.rgb[::stride, ::stride].copy())

    def execute(self, decision: Decision) -> Any:
        self.run = self.executor.execute(decision, self._observation)
        return self.run

    def hold(self) -> Any:
        self.run = self.executor.hold()
        return self.run

    def clear_view(self) -> Any:
        self.run = self.executor.clear_view()
        return self.run

    def _view(self) -> Any:
        """The top view snapshots are drawn in (None: the camera's own)."""
        return None

    def snapshot(self, record: DecisionRecord, observation: dict) -> dict:
        """The camera frame annotated with what perception made of it, at a decision change."""
        from perception.drawing import annotate

        return {
            "time": record.time,
            "decision": record.decision,
            "image": annotate(self.last_frame, self.last_perception, view=self._view()),
            "observation": observation,
            "diagnostics": list(self.last_perception.diagnostics),
        }


class SimPlant(Plant):
    """The peg-and-ring :class:`Plant`: one Panda, perception's observation as it is."""

    def robot_state(self) -> dict:
        """The robot facts perception needs: at start, gripper command, grasp-frame position."""
        from sim.scene import START_EE_POSITION

        position, _ = self.scene.ee_pose()
        at_start = float(np.linalg.norm(position - START_EE_POSITION)) < EE_AT_START_TOLERANCE
        return {
            "ee_at_start": bool(at_start),
            "gripper": self.scene.gripper_state(),
            "ee_position": np.asarray(position, dtype=float),
        }

    def observe(self, last_action: dict | None) -> dict:
        frame = self._render()
        robot = self.robot_state()
        carried = carried_ring(robot, last_action)
        with self.executor.times.measure("perception"):
            perception = self.perceiver.perceive(frame, robot, carried=carried)
        observation = dict(perception.observation)
        observation["last_action"] = last_action
        self._remember(frame, perception, observation)
        return observation


def carried_ring(robot: dict, last_action: dict | None) -> str | None:
    """The ring the robot believes it holds: closed hand after grasping it or while carrying it."""
    if robot["gripper"] != "closed" or last_action is None:
        return None
    if last_action["name"] in ("move_and_grasp", "carry_and_leave"):
        return last_action["ring"]
    return None


@dataclass
class EpisodeResult:
    """What happened in one episode; :meth:`summary` is the JSON for ``result.json``."""

    ACTION_PARAMETERS: ClassVar[tuple[str, ...]] = ("ring",)
    """The decision parameters each entry of the summary's ``actions`` names."""

    config: EpisodeConfig
    session_id: str
    log: WorkerLog
    success: bool
    rings: list[dict]
    pegs: list[dict]
    sim_time: float
    wall_time: float
    fault: dict | None
    corrections: list[dict] = field(default_factory=list)
    snapshots: list[dict] = field(default_factory=list)
    trajectories: list[dict] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    stages: dict = field(default_factory=dict)

    @property
    def recoveries(self) -> int:
        """Drops followed by a new ``carry_and_leave`` of the same ring (a re-grasp)."""
        count = 0
        pending: set[str] = set()
        for record in self.log.records:
            decision = record.decision
            if record.event != "start":
                continue
            if decision["action"] == "drop":
                pending.add(decision["ring"])
            elif decision["action"] == "carry_and_leave" and decision["ring"] in pending:
                pending.discard(decision["ring"])
                count += 1
        return count

    def summary(self) -> dict:
        records = self.log.records
        return {
            "backend": self.config.backend,
            "inject": self.config.inject,
            "seed": self.config.seed,
            "success": self.success,
            "outcome": self.log.outcome,
            "rings_on_peg": sum(r["on_its_peg"] for r in self.rings),
            "rings": self.rings,
            "pegs": self.pegs,
            "fault": self.fault,
            "fault_injected": bool(self.fault and not self.fault.get("skipped")),
            "recoveries": self.recoveries,
            "retargets": self.log.retargets,
            "rejected_observations": self.log.rejected,
            "settled_ring_corrections": len(self.corrections),
            "decisions": len(records),
            "actions": [
                {
                    "time": r.time,
                    "action": r.decision["action"],
                    **{name: r.decision.get(name) for name in self.ACTION_PARAMETERS},
                    "rule": r.decision["rule"],
                }
                for r in records
                if r.event in ("start", "retarget") or r is records[-1]
            ],
            "timeline": [_record_json(r) for r in records],
            "sim_time": round(self.sim_time, 6),
            "wall_time": self.wall_time,
            "real_time_factor": self.sim_time / self.wall_time if self.wall_time else None,
            "latency_ms": [r.latency_ms for r in records],
            "reasoner_ms": [r.decision["elapsed_ms"] for r in records],
            "service_retries": self.log.retries,
            "stages": self.stages,
            "session": self.session_id,
            "config": asdict(self.config),
        }


def _record_json(record: DecisionRecord) -> dict:
    decision = dict(record.decision)
    decision.pop("elapsed_ms", None)  # wall-clock: kept in reasoner_ms
    return {
        "time": record.time,
        "event": record.event,
        "last_action": record.last_action,
        "decision": decision,
    }


def ring_outcome(
    ring: dict, peg: dict, around_peg: str | None, on_its_peg: bool, orientation: bool = False
) -> dict:
    """One ring of the ground truth as ``result.json`` lists it.

    Parameters
    ----------
    ring : dict
        Its ground truth (``color``, ``position`` (3,), ``orientation`` xyzw (4,)).
    peg : dict
        The ground truth of the peg of its color (``position`` (3,), its foot).
    around_peg : str or None
        The peg it is around, as the task's ground truth names it.
    on_its_peg : bool
        It rests on ``peg`` as the task wants it (around it, threaded on it).
    orientation : bool
        Also list its orientation (a task whose rings can end up tilted).
    """
    centre = np.asarray(ring["position"], dtype=float)
    axis = np.asarray(peg["position"], dtype=float)
    outcome: dict = {"color": ring["color"], "position": [round(float(v), 5) for v in centre]}
    if orientation:
        outcome["orientation"] = [round(float(v), 5) for v in ring["orientation"]]
    outcome["distance_to_peg_axis"] = round(float(np.linalg.norm(centre[:2] - axis[:2])), 5)
    outcome["around_peg"] = around_peg
    outcome["on_its_peg"] = bool(on_its_peg)
    return outcome


def ring_outcomes(truth: dict) -> list[dict]:
    """Per ring, from the scene's ground truth only: is it resting around the peg of its color?"""
    pegs = {p["color"]: p for p in truth["pegs"]}
    return [
        ring_outcome(ring, pegs[ring["color"]], ring.get("around_peg"), ring["on_peg"])
        for ring in truth["rings"]
    ]


def peg_outcomes(truth: dict) -> list[dict]:
    """The pegs of the ground truth as ``result.json`` lists them: id (where the task's pegs
    have one), color, the position of the foot (3,) and the height."""
    return [
        {
            **({"id": peg["id"]} if "id" in peg else {}),
            "color": peg["color"],
            "position": [round(float(v), 5) for v in peg["position"]],
            "height": peg["height"],
        }
        for peg in truth["pegs"]
    ]


def run_loop(
    config: EpisodeConfig,
    service_url: str,
    client: ServiceClient | None,
    plant: Plant,
    fault: Any,
    outcomes: Callable[[dict], list[dict]],
    *,
    started: float,
    keep_trajectories: bool,
    on_tick: Callable[[Any, Any], None] | None,
    task: str | None = None,
) -> dict:
    """The closed loop of an episode, the same for every task, and the result it yields.

    Opens a session (for ``task``; None: the service's default) and runs the
    :class:`~sim.worker.Worker` over ``plant`` until it stops: every control period it
    calls ``on_tick(run, scene)``; at each change of decision it keeps a snapshot (with
    ``keep_trajectories``). Then the scene runs on for ``SETTLE_AFTER_END`` and the outcome
    is read from its ground truth only: ``outcomes(truth)`` (the task's rings, each with
    ``on_its_peg``) and :func:`peg_outcomes`.

    Parameters
    ----------
    config, service_url, client, keep_trajectories
        As in :func:`run_episode`.
    plant : Plant
        The task's plant, its scene and executor (whose ``on_step`` injects ``fault``).
    fault
        The task's fault injector: what it ``injected`` is the result's ``fault``.
    outcomes : callable
        The task's ``ring_outcomes``.
    started : float
        ``time.perf_counter()`` when the episode began (its wall time counts the scene's
        construction).
    on_tick : callable or None
        The per-control-period hook of :func:`run_episode` (a task may wrap it).

    Returns
    -------
    dict
        The keyword arguments of an :class:`EpisodeResult` (a task's result adds its own).
    """
    from sim.scene import DT

    scene, executor = plant.scene, plant.executor
    snapshots: list[dict] = []

    def tick(run: Any) -> None:
        if on_tick is not None:
            on_tick(run, scene)

    def snapshot(record: DecisionRecord, observation: dict) -> None:
        if keep_trajectories:
            snapshots.append(plant.snapshot(record, observation))

    own_client = client is None
    client = client or ServiceClient(service_url)
    try:
        session_id = client.create_session(config.backend, task=task)
        worker = Worker(
            plant, client, config.worker_config(), physics_dt=DT, on_tick=tick, on_change=snapshot
        )
        log = worker.run(session_id)
    finally:
        if own_client:
            client.close()
    executor.times.add("http", sum(r.latency_ms for r in log.records) / 1000.0, len(log.records))
    scene.step(round(SETTLE_AFTER_END / DT))  # let a released ring come to rest
    truth = scene.ground_truth()
    rings = outcomes(truth)
    return {
        "config": config,
        "session_id": session_id,
        "log": log,
        "success": all(r["on_its_peg"] for r in rings),
        "rings": rings,
        "pegs": peg_outcomes(truth),
        "sim_time": scene.time,
        "wall_time": time.perf_counter() - started,
        "fault": fault.injected,
        "corrections": plant.corrections,
        "snapshots": snapshots,
        "trajectories": executor.trajectories if keep_trajectories else [],
        "frames": plant.frames,
        "stages": executor.times.to_json(),
    }


def run_episode(
    config: EpisodeConfig,
    service_url: str,
    client: ServiceClient | None = None,
    keep_trajectories: bool = True,
    keep_frames: bool = False,
    on_tick: Any = None,
) -> EpisodeResult:
    """Run one episode against the service at ``service_url``.

    Parameters
    ----------
    config : EpisodeConfig
        Backend, seed, fault and timing.
    service_url : str
        Base URL of a running ``surgkb serve``.
    client : ServiceClient or None
        A client to use instead of a fresh one (tests pass a patient one).
    keep_trajectories : bool
        Keep the executed grasp-frame paths and camera snapshots (for the report).
    keep_frames : bool
        Keep every camera frame (for ``--video``).
    on_tick : callable or None
        Extra per-control-period hook ``f(run, scene)`` (tests restart the service with it).
    """
    if config.task == "ring_transfer":
        from sim.transfer_episode import run_transfer_episode

        return run_transfer_episode(
            config, service_url, client, keep_trajectories, keep_frames, on_tick
        )
    from perception.pipeline import Perceiver
    from sim.executor import Executor
    from sim.scene import PegRingScene

    started = time.perf_counter()
    with PegRingScene(config.seed) as scene:
        n_rings = len(scene.ground_truth()["rings"])
        injector = FaultInjector(
            config.inject, scene, np.random.default_rng([config.seed, 7]), n_rings
        )
        executor = Executor(scene, on_step=injector)
        plant = SimPlant(scene, Perceiver(), executor, keep_frames=keep_frames)
        fields = run_loop(
            config,
            service_url,
            client,
            plant,
            injector,
            ring_outcomes,
            started=started,
            keep_trajectories=keep_trajectories,
            on_tick=on_tick,
        )
        return EpisodeResult(**fields)
