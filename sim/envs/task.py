"""``surgkb/PegAndRing-v0``: peg-and-ring at the task level, one decision per step.

A step takes one choice of :class:`~sim.envs.spaces.ActionTable` (an action of the task on a
ring slot) and, when the task's checker accepts it on the current observation, executes it
with the project's executor (DMPs, IK, the simulated Panda) until it is done or failed, or
until the observation no longer supports it: a ring that slips out of the hand mid-carry
(tracking lost) ends the step with ``carry_and_leave`` still ``running``, and the next choice
must be ``drop``. In between, every control period, the camera is rendered and perceived as
the worker does it, a moved ring re-targets the approach online, and a frame the checker finds
inconsistent is passed over. A refused choice costs ``invalid_penalty``, executes nothing and
lists the checker's reasons in ``info["refused"]``.

The same choice, the same physics: following ``info["expert_action"]`` (the reasoner's decision
on the same observation, the ring order fixed as a session fixes it) reproduces the episode
``surgkb run`` drives over HTTP for the same seed and fault, decision for decision.

Rewards: +1 for every ring that comes to rest around its peg (ground truth), -1 for one that
leaves it, ``-invalid_penalty`` for a refused choice. ``end`` terminates (accepted only once
every ring is on its peg and the last carry is done); ``info["is_success"]`` is then the
episode's ground truth after ``SETTLE_AFTER_END``. Truncated when the simulated time budget
``max_time`` runs out or the robot holds still for ``hold_timeout`` (a state no rule covers).
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from typing import Any

from gymnasium.error import InvalidAction

from knowledge.types import Decision, InconsistentObservation, Observation
from sim import scene as scene_module
from sim.envs.base import (
    EpisodeRecord,
    SceneEnv,
    episode_result,
    rings_on_peg,
    shared_gestures,
    shared_kinematics,
)
from sim.envs.reasoner import ReasonerSession, task_checker
from sim.envs.spaces import PARAMS, ActionTable, encode_observation, observation_space
from sim.episode import (
    INJECTIONS,
    SETTLE_AFTER_END,
    EpisodeConfig,
    FaultInjector,
    SimPlant,
)
from sim.worker import DecisionRecord, WorkerLog

logger = logging.getLogger(__name__)

# The rules of DESIGN.md's table that decide each action (the checker judges them).
_RULES_OF = {
    "move_to_start": ("R0",),
    "move_and_grasp": ("R2",),
    "carry_and_leave": ("R3",),
    "drop": ("R5", "drop"),
    "end": ("R4",),
    "hold": ("hold",),
}

RETARGET_TOLERANCE = 0.005
"""A ring seen this far (metres) from the running approach's target re-targets it (the
worker's default)."""


def _distance(a: Any, b: Any) -> float:
    return math.dist(tuple(a), tuple(b))


def _arguments(**given: str | None) -> tuple[tuple[str, str | None], ...]:
    """A Decision's ``arguments``: every parameter of the task in order, None unless given."""
    return tuple((name, given.get(name)) for name in PARAMS)


class PegAndRingEnv(SceneEnv):
    """Peg-and-ring at the task level (see the module docstring).

    Parameters
    ----------
    inject : str
        The fault of every episode: ``"none"``, ``"drop"`` (a ring slips out of the hand
        mid-carry) or ``"move"`` (the approached ring is moved), at the seeded moment of
        ``surgkb run --inject``.
    expert : str or None
        Backend of ``info["expert_action"]`` (``"asp"`` or ``"owl"``); None: no expert.
    max_rings : int or None
        Ring slots of the spaces (default: the scene's three rings).
    invalid_penalty : float
        Cost of a choice the checker refuses.
    max_time, hold_timeout, control_period : float
        Simulated seconds: the episode's budget, the longest stand-still, the time between two
        perceived frames while an action runs (``surgkb run``'s defaults).
    render_mode : str or None
        ``"rgb_array"``: ``render()`` returns the scene camera's RGB frame.
    """

    def __init__(
        self,
        inject: str = "none",
        expert: str | None = "asp",
        max_rings: int | None = None,
        invalid_penalty: float = 0.1,
        max_time: float = 90.0,
        hold_timeout: float = 3.0,
        control_period: float = 0.1,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(render_mode)
        if inject not in INJECTIONS:
            raise ValueError(f"inject must be one of {list(INJECTIONS)}, got {inject!r}")
        for name, value in (
            ("max_time", max_time),
            ("hold_timeout", hold_timeout),
            ("control_period", control_period),
        ):
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value!r}")
        if invalid_penalty < 0:
            raise ValueError(f"invalid_penalty must be >= 0, got {invalid_penalty!r}")
        self.inject = inject
        self.max_rings = len(self.colors) if max_rings is None else int(max_rings)
        self.actions = ActionTable(self.colors, self.max_rings)
        self.action_space = self.actions.space
        self.observation_space = observation_space(self.max_rings)
        self.invalid_penalty = float(invalid_penalty)
        self.max_time = float(max_time)
        self.hold_timeout = float(hold_timeout)
        self.steps_per_period = max(1, round(control_period / scene_module.DT))
        self.checker = task_checker()
        self._expert_backend = None
        if expert is not None:
            from knowledge.backends import create_backend

            self._expert_backend = create_backend(expert)
        self._plant: SimPlant | None = None

    # -- episode -------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode on the layout of ``seed``; ``options={"inject": kind}`` sets this
        episode's fault (default: the constructor's)."""
        super().reset(seed=seed)
        from perception.pipeline import Perceiver
        from sim.executor import Executor

        inject = (options or {}).get("inject", self.inject)
        if inject not in INJECTIONS:
            raise ValueError(f"options['inject'] must be one of {list(INJECTIONS)}, got {inject!r}")
        scene = self._reset_scene(seed)
        self.fault = FaultInjector(inject, scene, self.fault_rng(), len(self.colors))
        self.config = EpisodeConfig(
            backend=self._expert_backend.name if self._expert_backend else "",
            seed=self.layout_seed,
            inject=inject,
            control_period=self.steps_per_period * scene_module.DT,
            max_time=self.max_time,
            hold_timeout=self.hold_timeout,
        )
        executor = Executor(scene, shared_kinematics(), shared_gestures(), on_step=self.fault)
        self._plant = SimPlant(scene, Perceiver(), executor)
        self.session = ReasonerSession(self._expert_backend)
        self._last_action: dict | None = None
        self._held_since: float | None = None
        self._placed = rings_on_peg(scene.ground_truth())
        self.log = WorkerLog()
        self._steps = 0
        self._ended = (False, False)  # (terminated, truncated)
        self._outcome = self._observe()
        self._look_again()
        return self._encode(), self._info()

    def step(self, action: Any):
        if self._plant is None:
            raise RuntimeError("call reset() before step()")
        if not self.action_space.contains(action):
            raise InvalidAction(
                f"action must be an int in [0, {self.action_space.n}), got {action!r}"
            )
        self._steps += 1
        decision, problems = self.judge(int(action))
        if decision is None:
            refused = Decision(
                action="hold", arguments=_arguments(), rule="refused", because=tuple(problems)
            )
            self._record(refused, "refused")
            info = self._info()
            info["refused"] = problems
            return self._encode(), -self.invalid_penalty, False, False, info
        self.session.fix_order(decision)
        self._record(decision, "start")
        terminated = truncated = False
        if decision.action == "end":
            self.scene.step(round(SETTLE_AFTER_END / scene_module.DT))
            self.log.outcome = "end"
            terminated = True
        else:
            truncated = self._execute(decision)
            if not truncated:
                truncated = self._look_again()
        self._ended = (terminated, truncated)
        placed = rings_on_peg(self.scene.ground_truth())
        reward = float(placed - self._placed)
        self._placed = placed
        info = self._info()
        if terminated:
            info["is_success"] = placed == len(self.colors)
        return self._encode(), reward, terminated, truncated, info

    def judge(self, index: int) -> tuple[Decision | None, list[str]]:
        """The decision choice ``index`` stands for on the current observation, if the task's
        checker accepts it; else None and the checker's reasons (or why it has no decision)."""
        observation = self._outcome
        if isinstance(observation, InconsistentObservation):
            return None, [f"observation is inconsistent: {c}" for c in observation.conflicts]
        name, ring = self.actions.choice(index)
        candidate, missing = self._candidate(observation, name, ring)
        if candidate is None:
            return None, [missing]
        problems: list[str] = []
        for rule in _RULES_OF[name]:
            decision = replace(candidate, rule=rule)
            found = self.checker.check_decision(observation, decision)
            if not found:
                return decision, []
            problems += found
        return None, problems

    def _candidate(
        self, observation: Observation, name: str, ring: str | None
    ) -> tuple[Decision | None, str]:
        """Choice ``name(ring)`` as a Decision with the parameters its action takes (targets,
        obstacle radius, the order it follows), the rule left for :meth:`judge` to try."""
        if ring == "":
            return None, f"{name}: its ring slot holds no ring of this task"
        if name == "move_and_grasp":
            seen = next((r for r in observation.rings if r.color == ring), None)
            if seen is None:
                return None, f"move_and_grasp: ring {ring} is not in the observation"
            return Decision(
                action=name,
                arguments=_arguments(ring=ring),
                target=seen.grasp_point,
                obstacle_radius=self.checker.GRASP_OBSTACLE_RADIUS,
                order=self.checker.ring_order(observation),
            ), ""
        if name == "carry_and_leave":
            peg = next((p for p in observation.pegs if p.color == ring), None)
            if peg is None:
                return None, f"carry_and_leave: peg {ring} is not in the observation"
            return Decision(
                action=name,
                arguments=_arguments(ring=ring, peg=ring),
                target=self.checker.release_point(peg),
                obstacle_radius=self.checker.CARRY_OBSTACLE_RADIUS,
            ), ""
        return Decision(action=name, arguments=_arguments(ring=ring)), ""

    # -- execution -----------------------------------------------------------------------

    def _execute(self, decision: Decision) -> bool:
        """Run ``decision`` until it ends or the observation stops supporting it; True when the
        episode is truncated meanwhile."""
        plant = self._plant
        if decision.action == "hold":
            run = plant.hold()
            self._held_since = self._held_since if self._held_since is not None else plant.time
        else:
            run = plant.execute(decision)
            self._held_since = None
        while True:
            self._advance(run)
            if run.name != "hold":
                self._last_action = {"name": run.name, "ring": run.ring, "status": run.status}
            self._outcome = self._observe()
            if self._out_of_time():
                return True
            if run.status != "running":
                break
            if isinstance(self._outcome, InconsistentObservation):
                continue  # a frame the reasoner would reject: keep going, look again
            continuation, _ = self.judge(self.actions.index(run.name, run.ring))
            if continuation is None:
                break  # e.g. tracking lost mid-carry: the agent chooses next
            if (
                run.name == "move_and_grasp"
                and _distance(continuation.target, run.target) > RETARGET_TOLERANCE
                and run.retarget(continuation.target)
            ):
                self.log.retargets += 1
                self._record(continuation, "retarget")
        if self._held_since is not None and plant.time - self._held_since >= self.hold_timeout:
            logger.info("held still for %.1f s: truncated", self.hold_timeout)
            self.log.outcome = "hold"
            return True
        return False

    def _look_again(self) -> bool:
        """While the observation is inconsistent (the arm hides a ring, say), take the arm out
        of the camera's view and look again, as the worker does; True when that takes longer
        than ``hold_timeout`` or the time budget."""
        if not isinstance(self._outcome, InconsistentObservation):
            return False
        logger.info("observation rejected at %.2f s: %s", self.scene.time, self._outcome)
        run = self._plant.clear_view()
        clear_since: float | None = None
        while isinstance(self._outcome, InconsistentObservation):
            self._advance(run)
            self._outcome = self._observe()
            if self._out_of_time():
                return True
            if run.status != "running":
                clear_since = self.scene.time if clear_since is None else clear_since
                if self.scene.time - clear_since >= self.hold_timeout:
                    self.log.outcome = "rejected"
                    return True
        return False

    def _advance(self, run: Any) -> None:
        """One control period, and on through a committed (atomic) part of the action."""
        run.advance(self.steps_per_period)
        while run.status == "running" and run.atomic and not self._out_of_time():
            run.advance(self.steps_per_period)

    def _out_of_time(self) -> bool:
        if self.scene.time < self.max_time:
            return False
        self.log.outcome = "timeout"
        return True

    def _record(self, decision: Decision, event: str) -> None:
        self.log.records.append(
            DecisionRecord(
                time=round(self.scene.time, 6),
                decision=decision.to_json(),
                latency_ms=0.0,
                event=event,
                last_action=self._last_action,
            )
        )

    def episode_record(self) -> EpisodeRecord:
        """The episode so far as ``surgkb run`` reports one (refused choices are decisions
        with event ``refused``), its outcome from ground truth now."""
        result = episode_result(
            self.config, self.log, self.scene, self.fault.injected, self._plant.corrections, 0.0
        )
        return EpisodeRecord(result, self._steps, *self._ended)

    def _observe(self) -> Observation | InconsistentObservation:
        """Render, perceive, and the observation with the session's order, or its conflicts."""
        data = self._plant.observe(self._last_action)
        self._observation_json = data
        observation = self.session.observation(data)
        conflicts = self.checker.observation_conflicts(observation)
        if conflicts:
            return InconsistentObservation(conflicts)
        return observation

    # -- observation and info ------------------------------------------------------------

    def _encode(self) -> dict:
        data = self.session.observation(self._observation_json)
        return encode_observation(data, self.colors, self.max_rings)

    def _info(self) -> dict:
        info: dict[str, Any] = {
            "observation": self.session.observation(self._observation_json).to_json(),
            "sim_time": round(self.scene.time, 6),
            "rings_on_peg": self._placed,
            "layout_seed": self.layout_seed,
        }
        if self._expert_backend is not None:
            expert = self._expert()
            info["expert_action"] = self.actions.index(expert.action, expert.ring)
            info["expert_decision"] = _decision_record(expert)
        return info

    def _expert(self) -> Decision:
        if isinstance(self._outcome, InconsistentObservation):
            return Decision(
                action="hold", arguments=_arguments(), rule="hold", because=self._outcome.conflicts
            )
        return self.session.decide(self._outcome)

    def close(self) -> None:
        if self._expert_backend is not None:
            self._expert_backend.close()
            self._expert_backend = None
        super().close()


def _decision_record(decision: Decision) -> dict:
    """A Decision's JSON without its wall-clock fields (episodes repeat exactly per seed)."""
    data = decision.to_json()
    data.pop("elapsed_ms", None)
    data.pop("backend", None)
    return data
