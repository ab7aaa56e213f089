"""The checked task model: vocabulary + rule source, analysed once for both compilers.

:func:`analyse` checks what the parser cannot: every predicate is the vocabulary's or
defined (with one arity), definitions are not recursive, every variable is bound
where it is used (clingo's safety), sentences name bound variables, decisions name
declared actions and parameters. It also infers each variable's and each defined
predicate's *sort* (``id``, ``int`` or ``enum``, and for identifiers the list part whose
keys they are), which the OWL compiler needs to place a fact on the right individual.

A rule becomes a :class:`RulePlan`: its preconditions (items) with, per item, the rule
variables it binds. Both compilers encode the same semantics from it:

- ``held(r, k, a)``: alternative ``a`` of precondition ``k`` holds (with its variables);
- the rule *fires* for a binding of its variables when every precondition holds;
- for ``hold``, per binding of the earlier preconditions, the first precondition that
  fails; the explanation reports the latest such precondition over all bindings (the
  first failed precondition of the rule).

:class:`Derived` is what a reasoner concluded, and :func:`read_decision` turns it into a
Decision or the conflict list: the one readback both backends share.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from knowledge.rules import (
    Atom,
    Body,
    Comparison,
    Conditional,
    Const,
    Definition,
    Element,
    Literal,
    Rule,
    RuleSource,
    Var,
    parse_rules,
    placeholders,
    variables,
)
from knowledge.types import Decision, Observation, TaskFileError
from knowledge.vocabulary import Constraint, Predicate, Vocabulary, load_vocabulary

ORDER_PLACEHOLDER = "order"


#: The values each kind of vocabulary constraint reports, in order.
CONSTRAINT_VARIABLES = {
    "duplicate": lambda c: ("key",),
    "unknown": lambda c: ("value",),
    "unknown_item": lambda c: ("key", "value"),
    "repeated_item": lambda c: ("key", "value"),
    "repeated": lambda c: ("value",),
    "omitted": lambda c: ("key",),
    "exact": lambda c: (),
    "nonempty": lambda c: ("key",),
}


@dataclass(frozen=True)
class Sort:
    """``base`` is ``id``, ``int`` or ``enum``; ``part`` the list part an id is a key of."""

    base: str
    part: str | None = None
    values: tuple[str, ...] | None = None


@dataclass
class Defined:
    """A predicate of ``define`` statements."""

    name: str
    arity: int
    definitions: list[Definition]
    sorts: list[Sort | None]
    line: int
    functional: bool = False  # its last argument is determined by the others


@dataclass
class ItemPlan:
    """Precondition ``index`` (1-based) of a rule."""

    index: int
    event: bool
    alternatives: list  # of rules.Alternative
    failed: str
    line: int
    binds: tuple[str, ...]  # rule variables first bound here
    bound_before: tuple[str, ...]  # rule variables bound by earlier preconditions
    #: per alternative: the variables its held fact carries (rule vars + sentence vars)
    held_vars: list[tuple[str, ...]] = field(default_factory=list)
    #: the counterexample variables the `else` sentence names (a conditional's own)
    witness: tuple[str, ...] = ()
    #: per alternative: it uses variables of earlier preconditions that it does not bind,
    #: so its held fact is derived where those preconditions hold
    in_context: list[bool] = field(default_factory=list)


@dataclass
class RulePlan:
    rule: Rule
    index: int
    variables: tuple[str, ...]  # rule variables, in the order they are bound
    items: list[ItemPlan]

    @property
    def name(self) -> str:
        return self.rule.name


@dataclass
class ConflictPlan:
    """A conflict of the rule source (``body``) or implied by the vocabulary (``constraint``).

    ``key`` names it in :class:`Derived` (``c0``, ``c1``... and ``v0``, ``v1``...);
    ``variables`` are the template's placeholders, in the order the reasoners report them.
    """

    key: str
    template: str
    variables: tuple[str, ...]
    body: Body | None = None
    constraint: Constraint | None = None
    line: int | None = None


@dataclass
class TaskModel:
    """A task package's vocabulary and rules, checked."""

    vocabulary: Vocabulary
    source: RuleSource
    defined: dict[str, Defined]
    rules: list[RulePlan]
    conflicts: list[ConflictPlan]
    order: str | None
    var_sorts: dict[tuple[int, str], Sort]  # (line, variable) -> sort

    @property
    def name(self) -> str:
        return self.vocabulary.name

    def predicate_arity(self, name: str) -> int:
        if name in self.vocabulary.predicates:
            return self.vocabulary.predicates[name].arity
        return self.defined[name].arity

    def read(self, derived: Derived, observation: Observation, backend: str) -> Decision:
        return read_decision(self, derived, observation, backend)


def load_model(folder: str | Path) -> TaskModel:
    """Load and check the task package in ``folder`` (its vocabulary and rules).

    Raises
    ------
    TaskFileError
        naming the file, the line and the reason.
    """
    folder = Path(folder)
    for name in ("vocabulary.toml", "rules.kb"):
        if not (folder / name).is_file():
            raise TaskFileError(folder / name, None, "missing: a task package needs this file")
    vocabulary = load_vocabulary(folder / "vocabulary.toml")
    source = parse_rules(folder / "rules.kb")
    return analyse(vocabulary, source)


# ------------------------------------------------------------------------- analysis
def is_anonymous(name: str) -> bool:
    """Whether a variable was written ``_`` (the parser names each one ``_1``, ``_2``...)."""
    return name.startswith("_")


def _element_atoms(element: Element) -> Iterable[tuple[Literal, bool]]:
    """(literal, inside a conditional) of an element."""
    if isinstance(element, Literal):
        yield element, False
    elif isinstance(element, Conditional):
        for part in (element.head, *element.condition):
            if isinstance(part, Literal):
                yield part, True


def body_globals(body: Body | Iterable[Element]) -> set[str]:
    """Variables that occur outside conditionals, or in several elements (clingo's globals)."""
    elements = body.elements if isinstance(body, Body) else tuple(body)
    outside = set().union(*(variables(e) for e in elements if not isinstance(e, Conditional)))
    counted: dict[str, int] = {}
    for e in elements:
        for name in variables(e):
            counted[name] = counted.get(name, 0) + 1
    return outside | {n for n, c in counted.items() if c > 1}


def conditional_locals(element: Conditional, globals_: set[str]) -> set[str]:
    return variables(element) - globals_


def positive_binders(elements: Iterable[Element]) -> set[str]:
    """Variables bound by the positive literals (and by ``V = constant``) of a body."""
    bound: set[str] = set()
    elements = list(elements)
    for e in elements:
        if isinstance(e, Literal) and e.positive:
            bound |= variables(e)
    changed = True
    while changed:  # V = W with W bound binds V
        changed = False
        for e in elements:
            if isinstance(e, Comparison) and e.op == "=" and len(e.left) == 1:
                (left,), (right,) = e.left, e.right
                for a, b in ((left, right), (right, left)):
                    if (isinstance(a, Var) and a.name not in bound) and (
                        isinstance(b, Const) or (isinstance(b, Var) and b.name in bound)
                    ):
                        bound.add(a.name)
                        changed = True
    return bound


class _Checker:
    def __init__(self, vocabulary: Vocabulary, source: RuleSource) -> None:
        self.v = vocabulary
        self.source = source
        self.defined: dict[str, Defined] = {}
        self.var_sorts: dict[tuple[int, str], Sort] = {}

    def fail(self, line: int | None, reason: str) -> TaskFileError:
        return self.source.fail(line, reason)

    # -- predicates ---------------------------------------------------------------
    def collect(self) -> None:
        for d in self.source.definitions:
            name = d.head.pred
            if name in self.v.predicates:
                raise self.fail(d.line, f"{name} is a fact of the vocabulary; it cannot be defined")
            known = self.defined.get(name)
            if known is None:
                self.defined[name] = Defined(
                    name, len(d.head.args), [d], [None] * len(d.head.args), d.line
                )
            elif known.arity != len(d.head.args):
                raise self.fail(
                    d.line, f"{name} is defined with {known.arity} and {len(d.head.args)} arguments"
                )
            else:
                known.definitions.append(d)

    def arity(self, atom: Atom, line: int) -> None:
        if atom.pred in self.v.predicates:
            expected = self.v.predicates[atom.pred].arity
        elif atom.pred in self.defined:
            expected = self.defined[atom.pred].arity
        else:
            known = sorted({*self.v.predicates, *self.defined})
            raise self.fail(line, f"unknown predicate {atom.pred!r} (known: {', '.join(known)})")
        if expected != len(atom.args):
            raise self.fail(line, f"{atom.pred} takes {expected} arguments, got {len(atom.args)}")

    def check_atoms(self, body: Body) -> None:
        for element in body.elements:
            for literal, _ in _element_atoms(element):
                self.arity(literal.atom, body.line)

    def acyclic(self) -> None:
        graph = {
            name: {
                lit.atom.pred
                for d in defined.definitions
                for e in d.body.elements
                for lit, _ in _element_atoms(e)
                if lit.atom.pred in self.defined
            }
            for name, defined in self.defined.items()
        }
        state: dict[str, int] = {}

        def visit(name: str, path: list[str]) -> None:
            state[name] = 1
            for child in graph[name]:
                if state.get(child) == 1:
                    cycle = (
                        " -> ".join([*path[path.index(child) :], child]) if child in path else child
                    )
                    raise self.fail(self.defined[name].line, f"recursive definition: {cycle}")
                if child not in state:
                    visit(child, [*path, child])
            state[name] = 2

        for name in self.defined:
            if name not in state:
                visit(name, [name])

    # -- safety -------------------------------------------------------------------
    def safe(
        self, elements: tuple[Element, ...], bound: set[str], line: int, what: str
    ) -> set[str]:
        """Check clingo's safety given ``bound``; returns the variables the body binds."""
        globals_ = body_globals(elements)
        binds = positive_binders(e for e in elements if not isinstance(e, Conditional)) | bound
        for e in elements:
            if isinstance(e, Conditional):
                local = conditional_locals(e, globals_)
                inner = positive_binders(e.condition) | binds
                for name in variables(e) - inner:
                    raise self.fail(
                        line,
                        f"{what}: variable {name} in `{e}` is not bound by a positive condition",
                    )
                del local
            else:
                for name in variables(e) - binds:
                    if is_anonymous(name) and isinstance(e, Literal) and not e.positive:
                        continue  # `not p(_)`: no p(X) for any X
                    raise self.fail(
                        line, f"{what}: variable {name} in `{e}` is not bound by a positive literal"
                    )
        return binds

    # -- sorts ----------------------------------------------------------------------
    def position_sort(self, pred: str, index: int) -> Sort | None:
        p: Predicate | None = self.v.predicates.get(pred)
        if p is not None:
            return Sort(p.sorts[index], p.parts[index], p.values[index])
        return self.defined[pred].sorts[index]

    def infer(self) -> None:
        """Sorts of variables and defined predicates, to a fixpoint over the definitions."""
        for _ in range(len(self.defined) + 2):
            for defined in self.defined.values():
                for d in defined.definitions:
                    sorts = self.body_sorts(d.body)
                    for i, term in enumerate(d.head.args):
                        found = sorts.get(term.name) if isinstance(term, Var) else _const_sort(term)
                        if found is not None:
                            defined.sorts[i] = _merge(
                                defined.sorts[i],
                                found,
                                self,
                                d.line,
                                f"{defined.name} argument {i + 1}",
                            )

    def body_sorts(self, body: Body) -> dict[str, Sort]:
        sorts: dict[str, Sort] = {}
        for element in body.elements:
            for literal, _ in _element_atoms(element):
                for i, term in enumerate(literal.atom.args):
                    if isinstance(term, Var):
                        found = self.position_sort(literal.atom.pred, i)
                        if found is not None:
                            sorts[term.name] = _merge(
                                sorts.get(term.name),
                                found,
                                self,
                                body.line,
                                f"variable {term.name}",
                            )
        for element in body.elements:  # V = constant, V = W, V < W ...
            comparisons = [element] if isinstance(element, Comparison) else []
            if isinstance(element, Conditional):
                comparisons = [
                    c for c in (element.head, *element.condition) if isinstance(c, Comparison)
                ]
            for c in comparisons:
                for a, b in zip(c.left, c.right, strict=True):
                    for x, y in ((a, b), (b, a)):
                        if isinstance(x, Var) and x.name not in sorts:
                            other = sorts.get(y.name) if isinstance(y, Var) else _const_sort(y)
                            if other is not None:
                                sorts[x.name] = Sort(other.base, None, other.values)
        for name, sort in sorts.items():
            self.var_sorts[(body.line, name)] = sort
        return sorts


def _const_sort(term: Const) -> Sort:
    return Sort("int") if isinstance(term.value, int) else Sort("id")


def _merge(old: Sort | None, new: Sort, checker: _Checker, line: int, what: str) -> Sort:
    if old is None:
        return new
    numeric = {old.base == "int", new.base == "int"}
    if len(numeric) == 2:
        raise checker.fail(line, f"{what} is used both as a number and as an identifier")
    if old.base == "enum" and new.base == "enum":
        return old if old.values == new.values else Sort("id")
    part = old.part or new.part
    base = "enum" if old.base == new.base == "enum" else ("int" if old.base == "int" else "id")
    return Sort(base, part, old.values if base == "enum" else None)


def analyse(vocabulary: Vocabulary, source: RuleSource) -> TaskModel:
    """Check ``source`` against ``vocabulary`` and plan its rules (see the module docstring)."""
    checker = _Checker(vocabulary, source)
    checker.collect()
    for d in source.definitions:
        checker.check_atoms(d.body)
        binds = checker.safe(d.body.elements, set(), d.line, f"define {d.head.pred}")
        for name in variables(d.head) - binds:
            raise checker.fail(
                d.line, f"define {d.head.pred}: head variable {name} is not bound by the body"
            )
    checker.acyclic()
    checker.infer()
    for name, line in source.functional.items():
        if name not in checker.defined or checker.defined[name].arity < 2:
            raise checker.fail(
                line, f"`functional` names a defined predicate of 2 or more arguments, got {name!r}"
            )
        checker.defined[name].functional = True
    order = None
    if source.order is not None:
        order, line = source.order
        known = checker.defined.get(order)
        if known is None or known.arity != 2:
            raise checker.fail(
                line, f"`order` must name a defined predicate of 2 arguments, got {order!r}"
            )
        if (
            known.sorts[0] is None
            or known.sorts[0].part is None
            or known.sorts[0] != known.sorts[1]
        ):
            raise checker.fail(line, f"`order` {order}(C, D) must relate two objects of one list")
    conflicts = []
    for i, c in enumerate(source.conflicts):
        checker.check_atoms(c.body)
        binds = checker.safe(c.body.elements, set(), c.line, "conflict")
        names = tuple(dict.fromkeys(placeholders(c.template)))
        for name in names:
            if name not in binds:
                raise checker.fail(
                    c.line, f"conflict sentence names {{{name}}}, which the condition does not bind"
                )
        checker.body_sorts(c.body)
        conflicts.append(ConflictPlan(f"c{i}", c.template, names, body=c.body, line=c.line))
    for i, constraint in enumerate(vocabulary.constraints):
        conflicts.append(
            ConflictPlan(
                f"v{i}",
                constraint.template,
                CONSTRAINT_VARIABLES[constraint.kind](constraint),
                constraint=constraint,
            )
        )
    plans = [_plan_rule(checker, rule, i, order) for i, rule in enumerate(source.rules)]
    if not plans:
        raise checker.fail(None, "the rule source has no rules")
    return TaskModel(
        vocabulary, source, checker.defined, plans, conflicts, order, checker.var_sorts
    )


def _plan_rule(checker: _Checker, rule: Rule, index: int, order: str | None) -> RulePlan:
    v = checker.v
    decision = rule.decision
    if decision.action not in v.actions:
        raise checker.fail(
            rule.line,
            f"rule {rule.name}: unknown action {decision.action!r} (declared: {', '.join(v.actions)})",
        )
    action = v.actions[decision.action]
    given = [name for name, _ in decision.params]
    if sorted(given) != sorted(action.params):
        raise checker.fail(
            rule.line,
            f"rule {rule.name}: {action.name} takes parameters {list(action.params)}, got {given}",
        )
    if decision.target is not None:
        point, arg = decision.target
        if point not in v.points:
            raise checker.fail(
                rule.line,
                f"rule {rule.name}: unknown point {point!r} (declared: {', '.join(v.points)})",
            )
        if (v.points[point].of is None) != (arg is None):
            raise checker.fail(
                rule.line,
                f"rule {rule.name}: point {point} "
                + (
                    "takes no argument"
                    if arg is not None
                    else "needs the key of the object it belongs to"
                ),
            )
    if (
        decision.order or any(a.order for p in rule.preconditions for a in p.alternatives)
    ) and order is None:
        raise checker.fail(
            rule.line, f"rule {rule.name}: `with order` needs an `order` declaration"
        )
    decision_vars = [t.name for _, t in decision.params if isinstance(t, Var)]
    if decision.target is not None and isinstance(decision.target[1], Var):
        decision_vars.append(decision.target[1].name)
    item_vars = []
    for p in rule.preconditions:
        names: set[str] = set()
        for alt in p.alternatives:
            checker.check_atoms(alt.body)
            names |= body_globals(alt.body)
        item_vars.append(names)
    counts: dict[str, int] = {}
    for names in item_vars:
        for name in names:
            counts[name] = counts.get(name, 0) + 1
    shared = {n for n, c in counts.items() if c > 1} | set(decision_vars)
    bound: list[str] = []
    items = []
    for k, p in enumerate(rule.preconditions, start=1):
        before = tuple(bound)
        new: set[str] | None = None
        held_vars = []
        for alt in p.alternatives:
            binds = checker.safe(alt.body.elements, set(before), alt.line, f"rule {rule.name}")
            own = binds - set(before)
            new = own & shared if new is None else new & own
            sentence_vars = [
                n for s in alt.sentences for n in placeholders(s) if n != ORDER_PLACEHOLDER
            ]
            for name in sentence_vars:
                if name not in binds and name not in shared:
                    raise checker.fail(
                        alt.line, f"rule {rule.name}: sentence names {{{name}}}, which is not bound"
                    )
            own_binds = positive_binders(
                e for e in alt.body.elements if not isinstance(e, Conditional)
            )
            carried = [n for n in body_globals(alt.body) if n in shared]
            carried += [n for n in sentence_vars if n in own_binds and n not in carried]
            held_vars.append(tuple(sorted(set(carried), key=lambda n: (n not in shared, n))))
            checker.body_sorts(alt.body)
        in_context = []
        for alt in p.alternatives:
            own = positive_binders(e for e in alt.body.elements if not isinstance(e, Conditional))
            used = set().union(set(), *(variables(e) for e in alt.body.elements))
            in_context.append(bool((used & set(before)) - own))
        binds_here = tuple(sorted(new or ()))
        bound += [n for n in binds_here if n not in bound]
        witness = _witness(checker, rule, p, before)
        items.append(
            ItemPlan(
                k,
                p.event,
                list(p.alternatives),
                p.failed,
                p.line,
                binds_here,
                before,
                held_vars,
                witness,
                in_context,
            )
        )
        if "{order}" in p.failed:
            raise checker.fail(p.line, "an else sentence cannot name {order}")
    for name in shared:
        if name not in bound:
            raise checker.fail(
                rule.line,
                f"rule {rule.name}: variable {name} is not bound by every condition of one of its preconditions",
            )
    for alt in (a for p in rule.preconditions for a in p.alternatives):
        if any("{order}" in s for s in alt.sentences) and order is None:
            raise checker.fail(alt.line, "{order} needs an `order` declaration")
    return RulePlan(rule, index, tuple(bound), items)


def _witness(checker: _Checker, rule: Rule, p, before: tuple[str, ...]) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(placeholders(p.failed)))
    unbound = [n for n in names if n not in before]
    if not unbound:
        return ()
    only = p.alternatives[0].body.elements if len(p.alternatives) == 1 else ()
    if len(only) == 1 and isinstance(only[0], Conditional):
        local = conditional_locals(only[0], body_globals(only))
        if set(unbound) <= local:
            return tuple(unbound)
    raise checker.fail(
        p.line,
        f"rule {rule.name}: the else sentence names {{{unbound[0]}}}: it may only name variables "
        "of earlier preconditions, or the variables of a condition `h(X) : c(X)` that is the "
        "whole precondition (its counterexamples)",
    )


# ------------------------------------------------------------------------- readback
@dataclass
class Derived:
    """What a reasoner concluded for one observation, by internal relation.

    ``held[(rule, item, alt)]``, ``fired[rule]``, ``failed[(rule, item)]`` and
    ``conflicts[index]`` are sets of tuples of values (in the variable order of the plan);
    ``order`` the pairs of the order relation; ``hold`` whether no rule fired.
    """

    held: dict[tuple[int, int, int], set[tuple]] = field(default_factory=dict)
    fired: dict[int, set[tuple]] = field(default_factory=dict)
    failed: dict[tuple[int, int], set[tuple]] = field(default_factory=dict)
    conflicts: dict[str, set[tuple]] = field(default_factory=dict)
    order: set[tuple] = field(default_factory=set)
    hold: bool = False


class ModelError(RuntimeError):
    """A reasoner's conclusions break an invariant of the task model (a bug in the model)."""


def conflict_texts(
    model: TaskModel, derived: Derived, extra: Iterable[str] = ()
) -> tuple[str, ...]:
    texts = set(extra)
    for plan in model.conflicts:
        for values in derived.conflicts.get(plan.key, ()):
            texts.add(_format(plan.template, dict(zip(plan.variables, values, strict=True))))
    return tuple(sorted(texts))


def _format(template: str, values: dict) -> str:
    return template.format(**{k: ("" if v is None else v) for k, v in values.items()})


def _order(model: TaskModel, derived: Derived, observation: Observation) -> tuple[str, ...]:
    """The objects of the order's list, by how many the order relation puts before them."""
    part = model.vocabulary.parts[model.defined[model.order].sorts[0].part]
    items = [getattr(item, part.key) for item in getattr(observation, part.name) or ()]
    before = dict.fromkeys(items, 0)
    for _, later in derived.order:
        before[later] = before.get(later, 0) + 1
    return tuple(sorted(before, key=lambda i: (before[i], i)))


def read_decision(
    model: TaskModel, derived: Derived, observation: Observation, backend: str
) -> Decision:
    """The Decision of a consistent observation from the derived relations.

    The first rule (in the source's order) that fired decides; its variables must have
    one binding. ``because`` explains, per precondition (the ``after`` one first), its
    first alternative that held; for ``hold``, per rule, the latest precondition that
    failed, with its smallest counterexample.
    """
    v = model.vocabulary
    order = _order(model, derived, observation) if model.order else ()
    for plan in model.rules:
        bindings = derived.fired.get(plan.index)
        if not bindings:
            continue
        if len(bindings) > 1:
            raise ModelError(f"rule {plan.name} fired with several bindings: {sorted(bindings)}")
        values = dict(zip(plan.variables, next(iter(bindings)), strict=True))
        spec = plan.rule.decision
        items = sorted(plan.items, key=lambda item: not item.event)
        because: list[str] = []
        reports_order = spec.order
        for item in items:
            alt, binding = _held_alternative(plan, item, derived, values)
            reports_order |= alt.order
            because += [
                _format(s.replace("{order}", ", ".join(order)), binding) for s in alt.sentences
            ]
        params = {name: _value(term, values) for name, term in spec.params}
        target = None
        if spec.target is not None:
            point, arg = spec.target
            target = v.point(point, observation, None if arg is None else _value(arg, values))
        return Decision(
            action=spec.action,
            arguments=tuple((name, params.get(name)) for name in _param_order(v)),
            target=target,
            obstacle_radius=spec.radius,
            rule=plan.name,
            because=tuple(because),
            backend=backend,
            order=order if reports_order else None,
        )
    if not derived.hold:
        raise ModelError("no rule fired and hold was not derived")
    because = []
    for plan in model.rules:
        failing = [k for (r, k) in derived.failed if r == plan.index and derived.failed[(r, k)]]
        if not failing:
            raise ModelError(f"hold, but rule {plan.name} has no failed precondition")
        item = plan.items[max(failing) - 1]
        names = (*item.bound_before, *item.witness)
        values = dict(zip(names, min(derived.failed[(plan.index, item.index)]), strict=True))
        because.append(f"{plan.name}: {_format(item.failed, values)}")
    return Decision(
        action="hold",
        arguments=tuple((name, None) for name in _param_order(v)),
        rule="hold",
        because=tuple(because),
        backend=backend,
    )


def _param_order(v: Vocabulary) -> tuple[str, ...]:
    return tuple(v.params)


def _value(term, values: dict):
    return term.value if isinstance(term, Const) else values[term.name]


def _held_alternative(plan: RulePlan, item: ItemPlan, derived: Derived, values: dict):
    """The first alternative of ``item`` that held for the fired binding ``values``, and the
    values its sentences name."""
    for a, alt in enumerate(item.alternatives):
        names = item.held_vars[a]
        for held in sorted(derived.held.get((plan.index, item.index, a), ())):
            binding = dict(zip(names, held, strict=True))
            if all(values.get(n, binding[n]) == binding[n] for n in names if n in values):
                return alt, {**binding, **values}
    raise ModelError(
        f"rule {plan.name} fired, but no alternative of precondition {item.index} held"
    )
