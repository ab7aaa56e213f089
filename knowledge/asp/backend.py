"""``AspBackend``: decisions from the answer set of a task's ``task.lp`` (clingo).

The program is the one ``surgkb task compile`` generated from the task's rule source
(``knowledge.compiler.asp``); it is parsed once per task and solved multi-shot, the way
clingo serves a reactive controller:

- what an episode does not change -- which objects there are, whether a sequence is
  given and its length, the references that name no object and the values of
  identifiers that name none (its *structure*) -- is grounded once, and the grounded
  program of the last ``cache_size`` structures is kept;
- every other fact of an observation (the sequence's order included) is an
  ``#external`` atom, false until a decision first makes it true and free from then
  on: a decision solves again under assumptions that give each free external its
  value, so the grounded program stays unchanged;
- what compares the observation's measures (R1's order by distance) is part
  ``measure``, grounded afresh in a small Control first (grounding decides it), its
  answer true externals of the rest.

Facts always enter as symbols through clingo's backend, never as program text, so no
identifier can become code. The stratified program has exactly one answer set; its
shown relations are read into :class:`~knowledge.compiler.model.Derived` and, by the
readback both backends share, into the Decision or the conflict list.

``mode="cold"`` grounds the program anew for every decision (no grounded structure is
kept, nothing of an earlier decision is reused but the parsed program text). The deadline
is enforced inside the call (``_run``): checked before each step, and a solve that needs a
search runs on clingo's own solving thread, cancelled when the deadline passes; a Control
whose solve failed is not used again. Grounding cannot be interrupted; it is bounded by
the 64 objects an observation may list.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import clingo
from clingo import ast as clingo_ast

from knowledge.compiler import asp
from knowledge.compiler.model import Derived, TaskModel, conflict_texts
from knowledge.tasks import Task, get_task
from knowledge.types import (
    Decision,
    DecisionTimeout,
    InconsistentObservation,
    Observation,
    seconds_left,
)

logger = logging.getLogger(__name__)

MODES = ("warm", "cold")
MEASURE_PART = "measure"
#: clasp's ``--solve-limit`` of every Control: a solve that meets this many conflicts stops
#: (result unknown) and is resumed on clingo's solving thread, where a deadline can cancel it.
#: A compiled task decides every atom by propagation alone (no conflict, no search), so its
#: solves end in the calling thread, which an asynchronous solve would cost a thread start
#: and two hand-offs: about 0.2 ms of CPU, as much as a whole 3-ring solve.
SEARCH_LIMIT = "1"
#: values kept per part of the observation with their facts (see ``_Program.facts``)
PART_CACHE = 16


def _symbol(value) -> clingo.Symbol:
    return clingo.Number(value) if isinstance(value, int) else clingo.Function(value)


@functools.lru_cache(maxsize=65536)
def _atom(pred: str, args: tuple) -> clingo.Symbol:
    """A fact as a clingo symbol (cached: a task's observations repeat their facts)."""
    return clingo.Function(pred, [_symbol(a) for a in args])


def _fact(symbol: clingo.Symbol) -> tuple[str, tuple]:
    """An atom as ``(predicate, arguments)``, the way the vocabulary gives facts (the
    inverse of :func:`_atom`)."""
    return symbol.name, tuple(
        a.number if a.type == clingo.SymbolType.Number else a.name for a in symbol.arguments
    )


@dataclass
class _Program:
    """A task's parsed program: its two parts, what is structural, and the readback map."""

    model: TaskModel
    base: list
    measure: list
    structural: frozenset[str]
    #: the predicates of the measures: numbers, facts of part ``measure`` only
    measures: frozenset[str]
    #: the predicates part ``measure`` reads: its facts are the observation's facts of these
    measure_reads: frozenset[str]
    #: the signatures part ``measure`` shows: (name, arity)
    measured: tuple[tuple[str, int], ...]
    readers: dict[str, tuple]
    guards: list[tuple[tuple[str, bool], ...]]
    #: per external fact that references list items: (argument, ``_key_<list>``,
    #: ``_stray_<list>``) of each reference
    references: dict[str, tuple[tuple[int, str, str], ...]]
    #: per external fact with identifiers that name no object: (argument, ``_value_`` fact)
    values: dict[str, tuple[tuple[int, str], ...]]
    #: ``_index_<part>`` of each list of references, a fact per position
    indexed: dict[str, str]
    #: the ``_key_<list>`` facts' names
    keys: frozenset[str]
    #: whether part ``base`` reads ``_universe/1`` (a hand-written program may)
    reads_universe: bool
    #: the vocabulary's internal facts that the program derives (``asp.derived_facts``)
    by_rule: frozenset[str]
    #: each part of the observation, with its predicates but the measures
    parts: tuple[tuple[str, frozenset[str]], ...]
    #: per part, its last values with their facts (see :meth:`facts`)
    cache: dict[str, dict] = field(default_factory=dict, repr=False)

    @classmethod
    def load(cls, task: Task) -> _Program:
        base: list = []
        measure: list = []
        current = base

        def sort(statement) -> None:
            nonlocal current
            if statement.ast_type == clingo_ast.ASTType.Program:
                current = measure if statement.name == MEASURE_PART else base
            # part measure is added to a new Control per decision; a ``#defined`` only
            # silences a warning, and every Control runs with ``--warn=none``
            if current is measure and statement.ast_type == clingo_ast.ASTType.Defined:
                return
            current.append(statement)

        clingo_ast.parse_files([str(task.asp_path)], sort)
        model = task.model
        structural = {
            p.name for p in model.vocabulary.predicates.values() if p.origin in asp.STRUCTURAL
        }
        structural |= {f.name for f in asp.internal_facts(model) if f.structural}
        structural |= {asp.stray_name(part) for part in asp.referenced(model)}
        valued = asp.valued(model)
        structural |= {asp.value_name(pred, i) for pred, args in valued.items() for i in args}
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
        return cls(
            model=model,
            base=base,
            measure=measure,
            structural=frozenset(structural),
            measures=frozenset(
                p.name for p in model.vocabulary.predicates.values() if p.origin == "measure"
            ),
            measure_reads=asp.measure_reads(model),
            measured=tuple(
                (asp.measured_name(name), model.defined[name].arity) for name in asp.measured(model)
            ),
            readers=readers,
            guards=asp.measure_guards(model),
            references={
                name: tuple(
                    (i, asp.key_name(part), asp.stray_name(part))
                    for i, part in enumerate(refs)
                    if part
                )
                for name, refs in asp.references(model).items()
            },
            values={
                pred: tuple((i, asp.value_name(pred, i)) for i in args)
                for pred, args in valued.items()
            },
            indexed={
                name: asp.index_name(name)
                for name, part in model.vocabulary.parts.items()
                if part.kind == "refs"
            },
            keys=frozenset(
                asp.key_name(name)
                for name, part in model.vocabulary.parts.items()
                if part.kind == "list"
            ),
            reads_universe=any(
                "_universe" in str(statement)
                for statement in base
                if statement.ast_type != clingo_ast.ASTType.Defined
            ),
            by_rule=frozenset(f.name for f in asp.derived_facts(model)),
            parts=tuple(
                (
                    name,
                    frozenset(
                        p.name
                        for p in model.vocabulary.predicates.values()
                        if p.part == name and p.origin != "measure"
                    ),
                )
                for name in model.vocabulary.parts
            ),
        )

    def needs_measure(self, structure: frozenset) -> bool:
        """Whether part ``measure`` can derive anything for this structure."""
        return any(
            all(((pred, ()) in structure) == positive for pred, positive in guard)
            for guard in self.guards
        )

    def facts(self, observation: Observation) -> tuple[frozenset, set[tuple], list[tuple]]:
        """(structural facts, the true dynamic atoms, the facts part ``measure`` reads but
        the measures), each fact ``(predicate, arguments)``: plain tuples until a fact
        enters a Control.

        The facts are read part by part (:meth:`_part_facts`), and the last
        ``PART_CACHE`` values of each part are kept with theirs: a part that repeats (the
        pegs; in an episode, also the arms or the last action) is not read again. The
        measures are read by :meth:`measure_facts`, only for a structure that needs part
        ``measure``."""
        structure, true, measure = set(), set(), []
        for part, predicates in self.parts:
            value = getattr(observation, part)
            cache = self.cache.setdefault(part, {})
            found = cache.get(value)
            if found is None:
                if len(cache) >= PART_CACHE:
                    cache.clear()
                found = cache[value] = self._part_facts(observation, part, predicates)
            structure.update(found[0])
            true.update(found[1])
            measure += found[2]
        # a reference that names no key of its list (a conflict) is a stray of the list
        keys = {(pred, args[1]) for pred, args in structure if pred in self.keys}
        for pred, args in true:
            for i, key, stray in self.references.get(pred, ()):
                if (key, args[i]) not in keys:
                    structure.add((stray, (args[i],)))
            for i, name in self.values.get(pred, ()):
                structure.add((name, (args[i],)))
        return frozenset(structure), true, measure

    def _part_facts(
        self, observation: Observation, part: str, predicates: frozenset[str]
    ) -> tuple[tuple, tuple, tuple]:
        """(structural, dynamic, read by part ``measure``) facts of one part, which depend
        on that part's value alone. The universe (what ``Vocabulary.universe`` gives) is
        collected only for a program that reads it: a generated one does not, since a
        reference ranges over ``_ref_<list>`` and an identifier that names no object over
        ``_value_<fact>_<argument>``."""
        v = self.model.vocabulary
        facts = list(v.facts(observation, predicates))
        structure_facts = list(v.structure_facts(observation, (part,)))
        structure = [f for f in (*facts, *structure_facts) if f[0] in self.structural]
        true = [f for f in facts if f[0] not in self.structural]
        true += [f for f in structure_facts if f[0] not in self.structural | self.by_rule]
        measure = [f for f in facts if f[0] in self.measure_reads]
        if self.reads_universe:
            names = v.universe(observation, facts, structure_facts)
            structure += [("_universe", (name,)) for name in names]
        index = self.indexed.get(part)
        value = getattr(observation, part)
        if index is not None and value is not None:
            structure += [(index, (i,)) for i in range(len(value))]
        return tuple(structure), tuple(true), tuple(measure)

    def measure_facts(self, observation: Observation, read: list[tuple]) -> list[tuple]:
        """The facts of part ``measure``: ``read`` (from :meth:`facts`) and the measures."""
        return [*read, *self.model.vocabulary.facts(observation, self.measures)]

    def derived(self, atoms) -> Derived:
        """The relations of the shown ``(predicate, arguments)`` atoms of an answer set."""
        derived = Derived()
        for name, values in atoms:
            kind, key = self.readers[name]
            if kind == "hold":
                derived.hold = True
            elif kind == "order":
                derived.order.add(values)
            else:
                getattr(derived, kind).setdefault(key, set()).add(values)
        return derived


class _Grounded:
    """Part ``base`` grounded for one structure; each decision solves it under assumptions.

    An external is false until a decision first makes it true; from then on it is free
    and every solve assumes its value. Assigning the externals instead changes the
    program: clingo updates it before the next solve (the first assignment after a solve
    took 0.6 ms of CPU for 4 rings of ring_transfer, the solve itself 1 ms).

    Externals are keyed by their ``(predicate, arguments)`` tuples and assumed by program
    literal, and answer symbols are read once per structure: a clingo Symbol's name,
    arguments, hash and equality are each a call into the library, some 10 times the cost
    of the same on a tuple of Python strings. An external's literal is looked up when a
    decision first sets it: listing all of them (then 900 for 4 rings of ring_transfer,
    189 since references and identifiers range over what the structure names) cost half
    as much as grounding.
    """

    def __init__(self, control: clingo.Control) -> None:
        self.control = control
        # kept: each ``control.symbolic_atoms`` is a new object, as costly as a lookup
        self._atoms = control.symbolic_atoms
        #: the program literal of each external atom set so far
        self._literal: dict[tuple, int] = {}
        #: the externals made free, in the order they were
        self._free: dict[int, None] = {}
        #: the answer symbols met so far, as facts (bounded by the structure's ground atoms)
        self._facts: dict[clingo.Symbol, tuple[str, tuple]] = {}

    def facts(self, symbols) -> list[tuple[str, tuple]]:
        """``symbols`` (of this structure's answers, or its part ``measure``'s) as facts."""
        known = self._facts
        found = []
        for symbol in symbols:
            fact = known.get(symbol)
            if fact is None:
                fact = known[symbol] = _fact(symbol)
            found.append(fact)
        return found

    def _external(self, fact: tuple) -> int | None:
        found = self._atoms[_atom(*fact)]
        if found is None or not found.is_external:
            return None
        literal = self._literal[fact] = found.literal
        return literal

    def assumptions(self, atoms: set[tuple]) -> list[int]:
        """The assumptions that make exactly ``atoms`` the true externals."""
        known = self._literal
        true = {known[a] if a in known else self._external(a) for a in atoms}
        if None in true:
            unknown = [a for a in atoms if a not in known]
            raise RuntimeError(
                "not external atoms of the grounded task: "
                f"{sorted(str(_atom(*fact)) for fact in unknown)}"
            )
        for lit in true.difference(self._free):
            self.control.assign_external(lit, None)
            self._free[lit] = None
        return [lit if lit in true else -lit for lit in self._free]


class AspBackend:
    """The ``asp`` reasoning backend (see ``knowledge.backends.ReasoningBackend``).

    Parameters
    ----------
    mode : {"warm", "cold"}
        warm keeps the grounded structures, cold grounds anew for every decision.
    cache_size : int
        grounded structures kept in warm mode (least recently used out).
    """

    name = "asp"

    def __init__(self, mode: str = "warm", cache_size: int = 8):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {list(MODES)}, got {mode!r}")
        if int(cache_size) != cache_size or cache_size < 1:
            raise ValueError(f"cache_size must be a positive int, got {cache_size!r}")
        self.mode = mode
        self.cache_size = int(cache_size)
        self._programs: dict[str, _Program] = {}
        self._grounded: OrderedDict[tuple, _Grounded] = OrderedDict()
        self._lock = threading.Lock()

    # -- the protocol ------------------------------------------------------------
    def decide(self, observation: Observation, *, deadline: float | None = None) -> Decision:
        start = time.perf_counter()
        program, derived = self._solve(observation, deadline)
        conflicts = conflict_texts(program.model, derived)
        if conflicts:
            raise InconsistentObservation(conflicts)
        decision = program.model.read(derived, observation, self.name)
        return replace(decision, elapsed_ms=(time.perf_counter() - start) * 1000.0)

    def check(self, observation: Observation) -> tuple[str, ...]:
        program, derived = self._solve(observation, None)
        return conflict_texts(program.model, derived)

    def info(self) -> dict:
        return {"name": self.name, "mode": self.mode, "version": clingo.__version__}

    def close(self) -> None:
        with self._lock:
            self._grounded.clear()
            self._programs.clear()

    def ground_size(self, observation: Observation) -> dict:
        """Atoms and rules of the ground program of ``observation``'s structure."""
        program = _Program.load(get_task(observation.task))
        structure, _, _ = program.facts(observation.validated())
        ctl = self._ground(program, structure, ["--stats"])
        ctl.solve()
        lp = ctl.statistics["problem"]["lp"]
        return {"ground_atoms": int(lp["atoms"]), "ground_rules": int(lp["rules"])}

    # -- internals -----------------------------------------------------------------
    def _program(self, task: Task) -> _Program:
        program = self._programs.get(task.name)
        if program is None or program.model is not task.model:
            program = self._programs[task.name] = _Program.load(task)
        return program

    @staticmethod
    def _control(statements, facts, options=()) -> clingo.Control:
        ctl = clingo.Control(
            ["--warn=none", f"--solve-limit={SEARCH_LIMIT}", *options],
            logger=lambda code, msg: logger.debug(msg),
        )
        with clingo_ast.ProgramBuilder(ctl) as builder:
            for statement in statements:
                builder.add(statement)
        with ctl.backend() as backend:
            for symbol in facts:
                backend.add_rule([backend.add_atom(symbol)])
        return ctl

    def _ground(self, program: _Program, structure: frozenset, options=()) -> clingo.Control:
        ctl = self._control(program.base, (_atom(p, a) for p, a in sorted(structure)), options)
        ctl.ground([("base", [])])
        return ctl

    def _grounded_for(self, program: _Program, structure: frozenset) -> _Grounded:
        key = (program.model.name, structure)
        if self.mode == "cold":
            return _Grounded(self._ground(program, structure))
        grounded = self._grounded.get(key)
        if grounded is None:
            grounded = self._grounded[key] = _Grounded(self._ground(program, structure))
            while len(self._grounded) > self.cache_size:
                self._grounded.popitem(last=False)
        self._grounded.move_to_end(key)
        return grounded

    @staticmethod
    def _run(
        ctl: clingo.Control, deadline: float | None, assumptions: Sequence[int] = ()
    ) -> list[clingo.Symbol]:
        """Solve ``ctl`` under ``assumptions``, stopping when ``deadline``
        (``time.monotonic()``; None: never) passes.

        The solve first runs in the calling thread, where the Control's ``SEARCH_LIMIT``
        bounds it: a solve that decides by propagation (every compiled task's does: the
        program is stratified) ends there. One that needs a search is resumed without the
        limit on clingo's solving thread, waited for until the deadline and cancelled then.
        """
        symbols: list[clingo.Symbol] = []

        def on_model(model: clingo.Model) -> None:
            symbols.extend(model.symbols(shown=True))

        seconds_left(deadline)
        result = ctl.solve(assumptions=assumptions, on_model=on_model)
        if result.unknown:
            logger.debug(
                "the solve needs a search: continued on clingo's thread until the deadline"
            )
            solve = ctl.configuration.solve
            solve.solve_limit = "umax"
            try:
                with ctl.solve(assumptions=assumptions, on_model=on_model, async_=True) as handle:
                    if not handle.wait(seconds_left(deadline)):
                        handle.cancel()
                        raise DecisionTimeout("the ASP solve was cancelled at its deadline")
                    result = handle.get()
            finally:
                solve.solve_limit = SEARCH_LIMIT
        if not result.satisfiable:
            raise RuntimeError("the task's program has no answer set (a bug in the compiler)")
        return symbols

    def _measured(
        self, program: _Program, ctl: clingo.Control, deadline: float | None
    ) -> list[clingo.Symbol]:
        """The shown atoms of part ``measure``'s answer, grounded in ``ctl``.

        The part is stratified, so grounding it decides it: every atom the grounder
        keeps of a shown signature is a fact, and the answer is read off the symbolic
        atoms without a solve (a solve took about a third of the part's CPU). An atom
        the grounder left undecided sends the part to the solver, as before.
        """
        atoms = ctl.symbolic_atoms
        found = []
        for name, arity in program.measured:
            for atom in atoms.by_signature(name, arity):
                if not atom.is_fact:
                    return self._run(ctl, deadline)
                found.append(atom.symbol)
        return found

    def _solve(self, observation: Observation, deadline: float | None) -> tuple[_Program, Derived]:
        if not isinstance(observation, Observation):
            raise ValueError(
                f"observation must be an Observation, got {type(observation).__name__}"
            )
        observation = observation.validated()
        with self._lock:
            program = self._program(get_task(observation.task))
            structure, true, measure_facts = program.facts(observation)
            grounded = self._grounded_for(program, structure)
            if program.measure and program.needs_measure(structure):
                measure_facts = program.measure_facts(observation, measure_facts)
                ctl = self._control(program.measure, (_atom(*fact) for fact in measure_facts))
                ctl.ground([(MEASURE_PART, [])])
                true.update(grounded.facts(self._measured(program, ctl, deadline)))
            try:
                symbols = self._run(grounded.control, deadline, grounded.assumptions(true))
            except BaseException:
                # a cancelled or failed solve leaves the Control unusable
                self._grounded.pop((program.model.name, structure), None)
                raise
            return program, program.derived(grounded.facts(symbols))
