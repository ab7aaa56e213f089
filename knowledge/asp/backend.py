"""``AspBackend``: decisions from the answer sets of ``peg_and_ring.lp`` (clingo).

Each observation is solved in at most two steps, both parts of the one task model.
The rules (parts ``base``, ``why``, ``hold``) are solved multi-shot, the way clingo
serves a reactive controller: what an episode does not change (which rings and pegs
there are, the sequence to follow) is grounded once per task, and each observation only
sets the truth of the program's ``#external`` atoms (on_peg, gripper, tracking, last
action, the nearest unplaced ring) and solves again. Without a sequence, part ``order``
(R1's classification by distance: the ring order and the nearest unplaced ring) needs
the observation's positions, so it is grounded afresh in a small Control first; a
session passes its fixed order as the sequence, so its decisions skip that step. Facts
always enter as symbols; no part of an observation is ever parsed as program text. The
program derives the decision, the preconditions that held
(``because``), for ``hold`` the first failed precondition of every rule, and
``conflict/1`` atoms for an inconsistent observation; this module only turns those
atoms into the Decision and English sentences.

``mode="warm"`` (default) parses the program once and keeps the grounded Controls of the
last ``cache_size`` tasks; ``mode="cold"`` reads the file and grounds everything anew for
every decision.

A decision's ``deadline`` is enforced inside the call (``_solve_within``): checked before
each step, and a solve that needs a search runs on clingo's own solving thread, cancelled
when the deadline passes. Grounding cannot be interrupted; it is bounded by the 64 rings an
observation may have (tens of ms). A Control whose solve was cancelled is not used again.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import clingo
from clingo import ast as clingo_ast

from knowledge.types import (
    CARRY_OBSTACLE_RADIUS,
    GRASP_OBSTACLE_RADIUS,
    Decision,
    DecisionTimeout,
    InconsistentObservation,
    Observation,
    seconds_left,
    to_millimetres,
)

logger = logging.getLogger(__name__)

MODES = ("warm", "cold")
PROGRAM = Path(str(resources.files("knowledge") / "model" / "peg_and_ring.lp"))
ORDER_PART = "order"
_RULE_NAMES = {"r0": "R0", "r2": "R2", "r3": "R3", "r4": "R4", "r5": "R5", "drop": "drop"}
_HOLD_ORDER = ("r0", "r2", "r3", "r4", "r5", "drop")
_RADIUS = {"r2": GRASP_OBSTACLE_RADIUS, "r3": CARRY_OBSTACLE_RADIUS}
_fn, _num = clingo.Function, clingo.Number
#: clasp's ``--solve-limit`` of every Control: a solve that meets this many conflicts stops
#: (result unknown) and is resumed on clingo's solving thread, where a deadline can cancel it.
#: The task's rules decide every atom by propagation alone (no conflict, no search), so its
#: solves end in the calling thread, which an asynchronous solve would cost a thread start
#: and two hand-offs: about 0.2 ms of CPU, as much as a whole 3-ring solve.
SEARCH_LIMIT = "1"


class Term(NamedTuple):
    """A shown atom (or one of its arguments) as Python values.

    clingo's ``Symbol`` answers every attribute with a call into the C library, and the
    readback asks many; the few atoms a task's answers show are converted once each.
    """

    name: str  # "" for a number
    arguments: tuple[Term, ...]
    number: int | None
    text: str  # clingo's own rendering, e.g. ``last_action(drop,red,done)``


@functools.lru_cache(maxsize=4096)
def _as_term(symbol: clingo.Symbol) -> Term:
    """``symbol`` as a :class:`Term` (cached: a task shows few distinct atoms)."""
    if symbol.type == clingo.SymbolType.Number:
        return Term("", (), symbol.number, str(symbol))
    return Term(symbol.name, tuple(map(_as_term, symbol.arguments)), None, str(symbol))


@dataclass(frozen=True)
class Task:
    """What the rules are grounded for: the rings' and pegs' colors, the names in play
    and the sequence to follow (None: nearest to the base first).

    ``named`` holds every color an observation of the task names: rings, pegs and the
    last action's ring (an unknown one is a conflict, so it must be nameable).
    """

    rings: tuple[str, ...]
    pegs: tuple[str, ...]
    named: tuple[str, ...]
    sequence: tuple[str, ...] | None

    @classmethod
    def of(cls, observation: Observation) -> Task:
        rings = tuple(ring.color for ring in observation.rings)
        pegs = tuple(peg.color for peg in observation.pegs)
        last = observation.last_action
        last_ring = (last.ring,) if last is not None and last.ring is not None else ()
        named = tuple(sorted({*rings, *pegs, *last_ring}))
        return cls(rings, pegs, named, observation.sequence)

    def facts(self) -> list[clingo.Symbol]:
        """The fixed input atoms of part ``base``."""
        facts = [
            *(_fn("ring", [_num(i), _fn(c)]) for i, c in enumerate(self.rings)),
            *(_fn("peg", [_num(j), _fn(c)]) for j, c in enumerate(self.pegs)),
            *(_fn("named", [_fn(c)]) for c in self.named),
        ]
        if self.sequence is not None:
            facts.append(_fn("sequence_given"))
            facts += [_fn("seq", [_num(k), _fn(c)]) for k, c in enumerate(self.sequence)]
        return facts


def observation_atoms(observation: Observation) -> set[clingo.Symbol]:
    """The observation's true ``#external`` atoms of part ``base``, the nearest ring aside."""
    atoms = {_fn("gripper", [_fn(observation.robot.gripper)])}
    if observation.robot.ee_at_start:
        atoms.add(_fn("ee_at_start"))
    atoms.update(_on_peg(observation))
    if observation.tracking is not None:
        atoms.add(_fn("tracking", [_fn("true" if observation.tracking else "false")]))
    last = observation.last_action
    if last is not None:
        atoms.add(_fn("last", [_fn(last.name), _fn(last.status)]))
        if last.ring is not None:
            atoms.add(_fn("last_ring", [_fn(last.ring)]))
    return atoms


def order_facts(observation: Observation) -> list[clingo.Symbol]:
    """The input atoms of part ``order``: rings, positions in millimetres, on_peg."""
    facts = _on_peg(observation)
    for i, ring in enumerate(observation.rings):
        x_mm, y_mm, _ = to_millimetres(ring.position)
        facts += [
            _fn("ring", [_num(i), _fn(ring.color)]),
            _fn("ring_xy", [_num(i), _num(x_mm), _num(y_mm)]),
        ]
    return facts


def _on_peg(observation: Observation) -> list[clingo.Symbol]:
    return [_fn("on_peg", [_num(i)]) for i, r in enumerate(observation.rings) if r.on_peg]


class _GroundTask:
    """A task's program grounded once; each decision assigns the externals and solves."""

    def __init__(self, control: clingo.Control):
        self.control = control
        self._literal = {a.symbol: a.literal for a in control.symbolic_atoms if a.is_external}
        self._true: set[clingo.Symbol] = set()

    def assign(self, atoms: set[clingo.Symbol]) -> None:
        """Make exactly ``atoms`` true among the externals (only the changes are sent)."""
        unknown = atoms - self._literal.keys()
        if unknown:
            raise RuntimeError(
                f"not external atoms of the grounded task: {sorted(map(str, unknown))}"
            )
        for atom in self._true - atoms:
            self.control.assign_external(self._literal[atom], False)
        for atom in atoms - self._true:
            self.control.assign_external(self._literal[atom], True)
        self._true = atoms


def _name(symbol: Term) -> str | None:
    return None if symbol.name == "none" else symbol.name


def _conflict_text(conflict: Term) -> str:
    if conflict.name == "open_and_closed":
        return "gripper is both open and closed"
    color = conflict.arguments[0].name
    return {
        "two_rings": f"two rings of color {color}",
        "two_pegs": f"two pegs of color {color}",
        "no_peg": f"ring {color} has no peg of its color",
        "unknown_in_sequence": f"sequence names unknown color {color}",
        "twice_in_sequence": f"sequence names color {color} twice",
        "omitted_from_sequence": f"sequence omits ring {color}",
        "unknown_last_ring": f"last_action names unknown ring {color}",
        "tracked_on_peg": f"ring {color} is on_peg and tracked in the gripper",
    }[conflict.name]


def _fact_text(fact: Term, order: tuple[str, ...]) -> str:
    """One precondition (held or failed) in words."""
    name, args = fact.name, fact.arguments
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

    def __init__(self, mode: str = "warm", program: str | Path | None = None, cache_size: int = 8):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {list(MODES)}, got {mode!r}")
        if int(cache_size) != cache_size or cache_size < 1:
            raise ValueError(f"cache_size must be a positive int, got {cache_size!r}")
        self.mode = mode
        self.program = Path(program) if program is not None else PROGRAM
        self.cache_size = int(cache_size)
        self._parts = self._parse() if mode == "warm" else None
        self._tasks: OrderedDict[Task, _GroundTask] = OrderedDict()
        self._lock = threading.Lock()

    # -- the protocol --------------------------------------------------------
    def decide(self, observation: Observation, *, deadline: float | None = None) -> Decision:
        start = time.perf_counter()
        atoms = self._solve(observation, deadline)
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

    def close(self) -> None:
        with self._lock:
            self._tasks.clear()

    def ground_size(self, observation: Observation) -> dict:
        """Atoms and rules of the task's ground program (clingo's statistics)."""
        ctl = self._ground_task(
            Task.of(observation.validated()), self._program_parts(), ["--stats"]
        )
        ctl.solve()
        lp = ctl.statistics["problem"]["lp"]
        return {"ground_atoms": int(lp["atoms"]), "ground_rules": int(lp["rules"])}

    # -- internals -----------------------------------------------------------
    def _parse(self) -> tuple[list[clingo_ast.AST], list[clingo_ast.AST]]:
        """The program's statements: those of the task parts, and those of part ``order``."""
        task: list[clingo_ast.AST] = []
        order: list[clingo_ast.AST] = []
        current = task

        def sort(statement: clingo_ast.AST) -> None:
            nonlocal current
            if statement.ast_type == clingo_ast.ASTType.Program:
                current = order if statement.name == ORDER_PART else task
            current.append(statement)

        clingo_ast.parse_files([str(self.program)], sort)
        return task, order

    def _program_parts(self) -> tuple[list[clingo_ast.AST], list[clingo_ast.AST]]:
        return self._parts if self._parts is not None else self._parse()

    @staticmethod
    def _new_control(statements: list[clingo_ast.AST], options: list[str]) -> clingo.Control:
        ctl = clingo.Control(
            ["--warn=none", f"--solve-limit={SEARCH_LIMIT}", *options],
            logger=lambda code, msg: logger.debug(msg),
        )
        with clingo_ast.ProgramBuilder(ctl) as builder:
            for statement in statements:
                builder.add(statement)
        return ctl

    def _ground_task(
        self, task: Task, parts: tuple[list, list], options: list[str] = ()
    ) -> clingo.Control:
        ctl = self._new_control(parts[0], list(options))
        with ctl.backend() as backend:
            for fact in task.facts():
                backend.add_rule([backend.add_atom(fact)])
        ctl.ground([("base", []), ("why", []), ("hold", [])])
        return ctl

    def _task_control(self, task: Task, parts: tuple[list, list]) -> _GroundTask:
        """The grounded Control of ``task``: cached in warm mode (least recently used out)."""
        if self.mode == "cold":
            return _GroundTask(self._ground_task(task, parts))
        ground = self._tasks.get(task)
        if ground is None:
            ground = self._tasks[task] = _GroundTask(self._ground_task(task, parts))
            while len(self._tasks) > self.cache_size:
                self._tasks.popitem(last=False)
        self._tasks.move_to_end(task)
        return ground

    def _classify(
        self, observation: Observation, order_part: list, deadline: float | None
    ) -> list[clingo.Symbol]:
        """Part ``order``: the ring order by distance and the nearest unplaced ring."""
        ctl = self._new_control(order_part, [])
        with ctl.backend() as backend:
            for fact in order_facts(observation):
                backend.add_rule([backend.add_atom(fact)])
        ctl.ground([(ORDER_PART, [])])
        shown: list[clingo.Symbol] = []
        self._check(_solve_within(ctl, lambda m: shown.extend(m.symbols(shown=True)), deadline))
        return shown

    def _check(self, result: clingo.SolveResult) -> None:
        if not result.satisfiable:
            raise RuntimeError("the task model has no answer set (a bug in peg_and_ring.lp)")

    def _solve(self, observation: Observation, deadline: float | None = None) -> list[Term]:
        if not isinstance(observation, Observation):
            raise ValueError(
                f"observation must be an Observation, got {type(observation).__name__}"
            )
        observation = observation.validated()
        task, true = Task.of(observation), observation_atoms(observation)
        left = seconds_left(deadline)
        if not self._lock.acquire(timeout=-1 if left is None else left):
            raise DecisionTimeout("the ASP decision waited past its deadline for its turn")
        try:
            parts = self._program_parts()
            atoms = (
                [] if task.sequence is not None else self._classify(observation, parts[1], deadline)
            )
            true |= {atom for atom in atoms if atom.name == "next_nearest"}
            atoms = list(map(_as_term, atoms))
            ground = self._task_control(task, parts)
            ground.assign(true)

            def on_model(model: clingo.Model) -> None:
                atoms.extend(map(_as_term, model.symbols(shown=True)))

            try:
                self._check(_solve_within(ground.control, on_model, deadline))
            except DecisionTimeout:
                # A cancelled solve may leave the Control halfway: it is not used again.
                self._tasks.pop(task, None)
                raise
            return atoms
        finally:
            self._lock.release()

    @staticmethod
    def _conflicts(atoms: list[Term]) -> tuple[str, ...]:
        return tuple(
            sorted({_conflict_text(a.arguments[0]) for a in atoms if a.name == "conflict"})
        )

    def _decision(self, observation: Observation, atoms: list[Term], elapsed_ms: float) -> Decision:
        by_name: dict[str, list[Term]] = {}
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
                (a.arguments[0].number, a.arguments[1].text, a.arguments[1])
                for a in by_name.get("because", [])
            )
            because = tuple(_fact_text(fact, order) for _, _, fact in steps)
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


def _solve_within(
    ctl: clingo.Control, on_model: Callable[[clingo.Model], None], deadline: float | None
) -> clingo.SolveResult:
    """Solve ``ctl`` and stop when ``deadline`` (``time.monotonic()``; None: never) passes.

    The solve first runs in the calling thread, where the Control's ``SEARCH_LIMIT``
    bounds it: a solve that decides by propagation ends there. One that needs a search
    is resumed without the limit on clingo's solving thread, waited for until the
    deadline and cancelled then (``SolveHandle.cancel`` returns once the search stopped).

    Raises
    ------
    DecisionTimeout
        when the deadline passed before or during the solve.
    """
    seconds_left(deadline)
    result = ctl.solve(on_model=on_model)
    if not result.unknown:
        return result
    logger.debug("the solve needs a search: continued on clingo's thread until the deadline")
    solve = ctl.configuration.solve
    solve.solve_limit = "umax"
    try:
        with ctl.solve(on_model=on_model, async_=True) as handle:
            if not handle.wait(seconds_left(deadline)):
                handle.cancel()
                raise DecisionTimeout("the ASP solve was cancelled at its deadline")
            return handle.get()
    finally:
        solve.solve_limit = SEARCH_LIMIT
