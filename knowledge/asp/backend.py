"""``AspBackend``: decisions from the answer set of ``peg_and_ring.lp`` (clingo).

Every decision grounds the task model together with the observation's facts in a
fresh ``clingo.Control``, so nothing leaks from one decision into the next. The
facts enter through ``Control.backend()`` as symbols; no part of an observation is
ever parsed as program text. The program derives the decision, the preconditions
that held (``because``), for ``hold`` the first failed precondition of every rule,
and ``conflict/1`` atoms for an inconsistent observation; this module only turns
those atoms into the Decision and English sentences.

``mode="warm"`` (default) parses the program once and re-adds its syntax tree per
decision; ``mode="cold"`` loads the file from disk for every decision.
"""

from __future__ import annotations

import logging
import threading
import time
from importlib import resources
from pathlib import Path

import clingo
from clingo import ast as clingo_ast

from knowledge.types import (
    CARRY_OBSTACLE_RADIUS,
    GRASP_OBSTACLE_RADIUS,
    Decision,
    DecisionTimeout,
    InconsistentObservation,
    Observation,
    to_millimetres,
)

logger = logging.getLogger(__name__)

MODES = ("warm", "cold")
PROGRAM = Path(str(resources.files("knowledge") / "model" / "peg_and_ring.lp"))
_RULE_NAMES = {"r0": "R0", "r2": "R2", "r3": "R3", "r4": "R4", "r5": "R5", "drop": "drop"}
_HOLD_ORDER = ("r0", "r2", "r3", "r4", "r5", "drop")
_RADIUS = {"r2": GRASP_OBSTACLE_RADIUS, "r3": CARRY_OBSTACLE_RADIUS}


def observation_facts(observation: Observation) -> list[clingo.Symbol]:
    """The observation as the program's input atoms (see the head of the ``.lp`` file)."""
    fn, num = clingo.Function, clingo.Number
    facts = [fn("gripper", [fn(observation.robot.gripper)])]
    if observation.robot.ee_at_start:
        facts.append(fn("ee_at_start"))
    for i, ring in enumerate(observation.rings):
        x_mm, y_mm, _ = to_millimetres(ring.position)
        facts += [
            fn("ring", [num(i), fn(ring.color)]),
            fn("ring_xy", [num(i), num(x_mm), num(y_mm)]),
        ]
        if ring.on_peg:
            facts.append(fn("on_peg", [num(i)]))
    facts += [fn("peg", [num(j), fn(peg.color)]) for j, peg in enumerate(observation.pegs)]
    if observation.sequence is not None:
        facts.append(fn("sequence_given"))
        facts += [fn("seq", [num(k), fn(c)]) for k, c in enumerate(observation.sequence)]
    if observation.tracking is not None:
        facts.append(fn("tracking", [fn("true" if observation.tracking else "false")]))
    last = observation.last_action
    if last is not None:
        facts.append(fn("last", [fn(last.name), fn(last.status)]))
        if last.ring is not None:
            facts.append(fn("last_ring", [fn(last.ring)]))
    return facts


def _name(symbol: clingo.Symbol) -> str | None:
    return None if symbol.name == "none" else symbol.name


def _conflict_text(term: clingo.Symbol) -> str:
    if term.name == "open_and_closed":
        return "gripper is both open and closed"
    color = term.arguments[0].name
    return {
        "two_rings": f"two rings of color {color}",
        "two_pegs": f"two pegs of color {color}",
        "no_peg": f"ring {color} has no peg of its color",
        "unknown_in_sequence": f"sequence names unknown color {color}",
        "twice_in_sequence": f"sequence names color {color} twice",
        "omitted_from_sequence": f"sequence omits ring {color}",
        "unknown_last_ring": f"last_action names unknown ring {color}",
        "tracked_on_peg": f"ring {color} is on_peg and tracked in the gripper",
    }[term.name]


def _fact_text(term: clingo.Symbol, order: tuple[str, ...]) -> str:
    """One precondition (held or failed) in words."""
    name, args = term.name, term.arguments
    if name == "classified":
        how = (
            "the observation's sequence"
            if args[0].name == "ordered_by_sequence"
            else ("nearest to the robot base first")
        )
        return f"R1: ring order {', '.join(order)} ({how})"
    if name == "last_action":
        return f"last action {args[0].name}({args[1].name}) is {args[2].name}"
    if name == "running":
        return f"last action {args[0].name} is running"
    if name == "gripper":
        return f"gripper is {args[0].name}"
    if args:
        color = args[0].name
        return {
            "next_ring": f"next ring in the order is {color}",
            "tracked": f"ring {color} is tracked in the gripper",
            "lost": f"ring {color} is not tracked in the gripper",
            "not_on_peg": f"ring {color} is not on its peg",
        }[name]
    return {
        "nothing_ran": "nothing has run yet",
        "ee_not_at_start": "end-effector is not at start",
        "ee_at_start": "end-effector is at start",
        "no_ring_action_yet": "no ring action has run yet",
        "every_ring_on_peg": "every ring is on its peg",
        "already_ran": "an action other than a running move_to_start has run",
        "no_next_ring": "every ring is on its peg (no next ring)",
        "no_grasp_trigger": (
            "not at start before any ring action, no carry_and_leave/drop done, "
            "no move_and_grasp of the next ring running or failed"
        ),
        "no_carry_trigger": "last action is neither move_and_grasp done nor carry_and_leave",
        "not_tracked": "the carried ring is not tracked in the gripper",
        "not_after_carry": "last action is not carry_and_leave done",
        "not_carrying": "no carry_and_leave is running",
        "not_lost": "tracking is not false",
        "not_dropping": "no drop is running",
    }[name]


class AspBackend:
    """The ``asp`` reasoning backend (see ``knowledge.backends.ReasoningBackend``).

    Parameters
    ----------
    mode : {"warm", "cold"}
        warm re-uses the parsed program, cold reads the file for every decision.
    program : path or None
        another task-model file (default ``knowledge/model/peg_and_ring.lp``).
    """

    name = "asp"

    def __init__(self, mode: str = "warm", program: str | Path | None = None):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {list(MODES)}, got {mode!r}")
        self.mode = mode
        self.program = Path(program) if program is not None else PROGRAM
        self._statements: list[clingo_ast.AST] = []
        if mode == "warm":
            clingo_ast.parse_files([str(self.program)], self._statements.append)
        self._lock = threading.Lock()
        self._control_lock = threading.Lock()
        self._active: clingo.Control | None = None
        self._interrupted = False

    # -- the protocol --------------------------------------------------------
    def decide(self, observation: Observation) -> Decision:
        start = time.perf_counter()
        atoms = self._solve(observation)
        conflicts = self._conflicts(atoms)
        if conflicts:
            raise InconsistentObservation(conflicts)
        return self._decision(observation, atoms, (time.perf_counter() - start) * 1000.0)

    def check(self, observation: Observation) -> tuple[str, ...]:
        return self._conflicts(self._solve(observation))

    def info(self) -> dict:
        return {
            "name": self.name,
            "mode": self.mode,
            "version": clingo.__version__,
            "program": str(self.program),
        }

    def interrupt(self) -> None:
        with self._control_lock:
            if self._active is not None:
                self._interrupted = True
                self._active.interrupt()

    def close(self) -> None:
        self.interrupt()

    # -- internals -----------------------------------------------------------
    def _control(self) -> clingo.Control:
        ctl = clingo.Control(["--warn=none"], logger=lambda code, msg: logger.debug(msg))
        if self.mode == "warm":
            with clingo_ast.ProgramBuilder(ctl) as builder:
                for statement in self._statements:
                    builder.add(statement)
        else:
            ctl.load(str(self.program))
        return ctl

    def _solve(self, observation: Observation) -> list[clingo.Symbol]:
        if not isinstance(observation, Observation):
            raise ValueError(
                f"observation must be an Observation, got {type(observation).__name__}"
            )
        facts = observation_facts(observation.validated())
        with self._lock:
            ctl = self._control()
            with self._control_lock:
                self._interrupted = False
                self._active = ctl
            try:
                with ctl.backend() as backend:
                    for fact in facts:
                        backend.add_rule([backend.add_atom(fact)])
                ctl.ground([("base", [])])
                ctl.ground([(self._explanation_part(ctl), [])])
                atoms: list[clingo.Symbol] = []
                # Control.interrupt() from another thread stops this solve, or the next
                # one right at its start when it arrives during grounding.
                result = ctl.solve(on_model=lambda m: atoms.extend(m.symbols(shown=True)))
            finally:
                with self._control_lock:
                    self._active = None
            if result.interrupted or self._interrupted:
                raise DecisionTimeout("the ASP decision was interrupted")
            if not result.satisfiable:
                raise RuntimeError("the task model has no answer set (a bug in peg_and_ring.lp)")
            return atoms

    @staticmethod
    def _explanation_part(ctl: clingo.Control) -> str:
        """The program part that explains this decision ("why", "hold"; "none" if inconsistent)."""
        atoms = ctl.symbolic_atoms
        if any(True for _ in atoms.by_signature("conflict", 1)):
            return "none"
        return "why" if clingo.Function("fired") in atoms else "hold"

    @staticmethod
    def _conflicts(atoms: list[clingo.Symbol]) -> tuple[str, ...]:
        return tuple(
            sorted({_conflict_text(a.arguments[0]) for a in atoms if a.name == "conflict"})
        )

    def _decision(
        self, observation: Observation, atoms: list[clingo.Symbol], elapsed_ms: float
    ) -> Decision:
        by_name: dict[str, list[clingo.Symbol]] = {}
        for atom in atoms:
            by_name.setdefault(atom.name, []).append(atom)
        (chosen,) = by_name["decision"]
        action, ring_sym, peg_sym, rule_sym = chosen.arguments
        rule_key = rule_sym.name
        ring, peg = _name(ring_sym), _name(peg_sym)
        order = tuple(
            c.name
            for _, c in sorted(
                (a.arguments[0].number, a.arguments[1]) for a in by_name.get("order", [])
            )
        )
        if rule_key == "hold":
            failed = {a.arguments[0].name: a.arguments[1] for a in by_name.get("failed", [])}
            because = tuple(
                f"{_RULE_NAMES[r]}: {_fact_text(failed[r], order)}"
                for r in _HOLD_ORDER
                if r in failed
            )
        else:
            steps = sorted(
                (a.arguments[0].number, str(a.arguments[1]), a.arguments[1])
                for a in by_name.get("because", [])
            )
            because = tuple(_fact_text(term, order) for _, _, term in steps)
        target = None
        if rule_key == "r2":
            target = next(r.grasp_point for r in observation.rings if r.color == ring)
        elif rule_key == "r3":
            target = next(p.release_point() for p in observation.pegs if p.color == peg)
        return Decision(
            action=action.name,
            ring=ring,
            peg=peg,
            target=target,
            obstacle_radius=_RADIUS.get(rule_key),
            rule=_RULE_NAMES.get(rule_key, rule_key),
            because=because,
            backend=self.name,
            elapsed_ms=elapsed_ms,
            order=order if rule_key == "r2" else None,
        )
