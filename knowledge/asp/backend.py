"""``AspBackend``: decisions from the answer set of a task's ``task.lp`` (clingo).

The program is the one ``surgkb task compile`` generated from the task's rule source
(``knowledge.compiler.asp``); it is parsed once per task. Each observation's facts (the
vocabulary's, :meth:`Vocabulary.facts`, and those of its structure) enter as symbols
through clingo's backend, never as program text, so no identifier can become code.
The stratified program has exactly one answer set; its shown relations are read into
:class:`~knowledge.compiler.model.Derived` and from there, by the readback both backends
share, into the Decision or the conflict list.

``mode="warm"`` (default) keeps the parsed program; ``mode="cold"`` reads and parses the
file for every decision. The deadline is enforced inside the call: the solve runs
asynchronously and is cancelled when the deadline passes (grounding, bounded by the
observation's size, is not interruptible).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, replace

import clingo
from clingo import ast as clingo_ast

from knowledge.compiler import asp
from knowledge.compiler.model import Derived, TaskModel, conflict_texts
from knowledge.tasks import Task, get_task
from knowledge.types import Decision, DecisionTimeout, InconsistentObservation, Observation

logger = logging.getLogger(__name__)

MODES = ("warm", "cold")


def _symbol(value) -> clingo.Symbol:
    return clingo.Number(value) if isinstance(value, int) else clingo.Function(value)


@dataclass
class _Program:
    """A task's parsed program and where each shown relation goes in :class:`Derived`."""

    model: TaskModel
    statements: list
    readers: dict[str, tuple]

    @classmethod
    def load(cls, task: Task) -> _Program:
        statements: list = []
        clingo_ast.parse_files([str(task.asp_path)], statements.append)
        model = task.model
        readers: dict[str, tuple] = {}
        for plan in model.rules:
            readers[asp.fired_name(plan)] = ("fired", plan.index)
            for item in plan.items:
                for a in range(len(item.alternatives)):
                    readers[asp.held_name(plan, item, a)] = ("held", (plan.index, item.index, a))
                readers[asp.fail_name(plan, item.index)] = ("failed", (plan.index, item.index))
        for c in model.conflicts:
            readers[asp.conflict_name(c)] = ("conflicts", c.key)
        if model.order:
            readers[model.order] = ("order", None)
        readers["_hold"] = ("hold", None)
        return cls(model, statements, readers)

    def derived(self, symbols: list[clingo.Symbol]) -> Derived:
        derived = Derived()
        for symbol in symbols:
            kind, key = self.readers[symbol.name]
            values = tuple(
                a.number if a.type == clingo.SymbolType.Number else a.name for a in symbol.arguments
            )
            if kind == "hold":
                derived.hold = True
            elif kind == "order":
                derived.order.add(values)
            else:
                getattr(derived, kind).setdefault(key, set()).add(values)
        return derived


class AspBackend:
    """The ``asp`` reasoning backend (see ``knowledge.backends.ReasoningBackend``).

    Parameters
    ----------
    mode : {"warm", "cold"}
        warm keeps each task's parsed program, cold parses it for every decision.
    """

    name = "asp"

    def __init__(self, mode: str = "warm"):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {list(MODES)}, got {mode!r}")
        self.mode = mode
        self._programs: dict[str, _Program] = {}
        self._lock = threading.Lock()

    # -- the protocol ------------------------------------------------------------
    def decide(self, observation: Observation, *, deadline: float | None = None) -> Decision:
        start = time.perf_counter()
        program, derived = self._solve(observation, deadline)
        conflicts = conflict_texts(program.model, derived)
        if conflicts:
            raise InconsistentObservation(conflicts)
        decision = program.model.read(derived, observation, self.name)
        return _timed(decision, start)

    def check(self, observation: Observation) -> tuple[str, ...]:
        program, derived = self._solve(observation, None)
        return conflict_texts(program.model, derived)

    def info(self) -> dict:
        return {"name": self.name, "mode": self.mode, "version": clingo.__version__}

    def close(self) -> None:
        self._programs.clear()

    def ground_size(self, observation: Observation) -> dict:
        """Atoms and rules of the ground program for ``observation`` (clingo's statistics)."""
        program = self._program(get_task(observation.task))
        ctl = self._control(program, observation.validated(), ["--stats"])
        ctl.solve()
        lp = ctl.statistics["problem"]["lp"]
        return {"ground_atoms": int(lp["atoms"]), "ground_rules": int(lp["rules"])}

    # -- internals -----------------------------------------------------------------
    def _program(self, task: Task) -> _Program:
        if self.mode == "cold":
            return _Program.load(task)
        program = self._programs.get(task.name)
        if program is None or program.model is not task.model:
            program = self._programs[task.name] = _Program.load(task)
        return program

    @staticmethod
    def _control(program: _Program, observation: Observation, options: list[str] = ()) -> clingo.Control:
        ctl = clingo.Control(["--warn=none", *options], logger=lambda code, msg: logger.debug(msg))
        with clingo_ast.ProgramBuilder(ctl) as builder:
            for statement in program.statements:
                builder.add(statement)
        vocabulary = program.model.vocabulary
        with ctl.backend() as backend:
            for facts in (vocabulary.facts(observation), vocabulary.structure_facts(observation)):
                for pred, args in facts:
                    atom = backend.add_atom(clingo.Function(pred, [_symbol(a) for a in args]))
                    backend.add_rule([atom])
        ctl.ground([("base", [])])
        return ctl

    def _solve(self, observation: Observation, deadline: float | None) -> tuple[_Program, Derived]:
        if not isinstance(observation, Observation):
            raise ValueError(
                f"observation must be an Observation, got {type(observation).__name__}"
            )
        observation = observation.validated()
        with self._lock:
            program = self._program(get_task(observation.task))
            ctl = self._control(program, observation)
            symbols: list[clingo.Symbol] = []
            with ctl.solve(on_model=lambda m: symbols.extend(m.symbols(shown=True)), async_=True) as handle:
                remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
                if not handle.wait(remaining):
                    handle.cancel()
                    raise DecisionTimeout("the ASP decision did not end before its deadline")
                result = handle.get()
            if not result.satisfiable:
                raise RuntimeError(f"the program of task {program.model.name} has no answer set")
            return program, program.derived(symbols)


def _timed(decision: Decision, start: float) -> Decision:
    return replace(decision, elapsed_ms=(time.perf_counter() - start) * 1000.0)
