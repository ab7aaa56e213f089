"""The OWL 2 ontology with DL-safe SWRL rules of a task model, for Pellet.

SWRL is monotone: it has no negation as failure, no aggregates and no disjunction in a
body. This compiler produces, once for every task, what the rule source says with them:

- **Values and individuals.** A rule variable is a literal (an identifier, a number).
  Facts about the state are data properties of the one ``State`` individual
  (``ring(C)`` -> ``ring(?s, ?C)``; 0-ary facts are its classes); a fact relating an
  object to a value (``distance(C, X)``) lives on that object's individual, which the
  rule finds by its key (``rings__key(?o1, ?C), distance(?o1, ?X)``).
- **Complements of observed facts** (``not on_peg(C)``, ``not last(_, _)``): the
  translator states them explicitly over the observation's finite vocabulary (every
  identifier it mentions or the rules name, every enum value) as ``co__<fact>__<mask>``
  facts, the mask saying which arguments are given (the others: "for no value").
- **Complements of defined conditions** are pushed inwards: De Morgan, a comparison
  flips, and "no X with p(C, X) and q(X)" splits on a functional fact that fixes X (a
  measure, a list position, a field of the last action) or else becomes "for every X of
  the list part: not (p and q)". A defined condition or its complement is derived by
  rules of its own when it can be stated (at most one value, or an object and a value),
  and unfolded where it is used otherwise.
- **Universals** (``h(X) : c(X)``, and the complements above) are *tree walks*: the
  translator states a balanced tree over each list (``TREE_FANOUT`` children a node); a
  universal holds at a leaf when its body holds for that object, at a node when it holds
  at every child and for the state when it holds at the root: about ``log4(n) + 2``
  rounds of Pellet's rules for a list of n objects, where a walk along the list takes n.
- **Disjunction**: one rule per disjunct of the body's disjunctive normal form.
- **The rules' encoding** (held alternatives, fired rules, failed preconditions,
  conflicts, hold) is the one of ``knowledge.compiler.asp``, read back the same way.

:func:`encode` returns the :class:`Encoding`: the SWRL rules, the relations they use, the
outputs the readback reads and the manifest the translator states facts from;
:func:`serialize` builds the ontology with owlready2 and writes RDF/XML.
"""

from __future__ import annotations

import io
import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

from knowledge.compiler import asp
from knowledge.compiler.model import (
    ConflictPlan,
    RulePlan,
    TaskModel,
    body_globals,
    conditional_locals,
    is_anonymous,
    positive_binders,
)
from knowledge.rules import (
    COMPLEMENT,
    Atom,
    Comparison,
    Conditional,
    Const,
    Element,
    Literal,
    Var,
    variables,
)
from knowledge.types import TaskFileError

#: children of a node of the translator's trees over each list
TREE_FANOUT = 4
#: most SWRL rules the compiler emits for one condition (its disjunctive normal form)
MAX_DISJUNCTS = 256
_BUILTINS = {
    "<": "lessThan",
    "<=": "lessThanOrEqual",
    ">": "greaterThan",
    ">=": "greaterThanOrEqual",
    "=": "equal",
    "!=": "notEqual",
}


# ------------------------------------------------------------------------ formulas
@dataclass(frozen=True)
class Ind:
    """A variable that stands for an individual (an object, a tree node), not a value."""

    name: str


Term = Var | Const | Ind


@dataclass(frozen=True)
class A:
    """An atom over an encoded relation."""

    pred: str
    args: tuple[Term, ...] = ()


@dataclass(frozen=True)
class B:
    """A builtin comparison of two terms."""

    op: str
    left: Term
    right: Term


@dataclass(frozen=True)
class And:
    parts: tuple = ()


@dataclass(frozen=True)
class Or:
    parts: tuple = ()


Formula = A | B | And | Or


def dnf(formula: Formula, functional: frozenset[str] = frozenset()) -> list[tuple]:
    """The disjuncts of ``formula``, each a tuple of atoms and builtins, without those
    that contradict themselves (see :func:`_contradicts`)."""
    if isinstance(formula, A | B):
        return [(formula,)]
    if isinstance(formula, Or):
        return [d for part in formula.parts for d in dnf(part, functional)]
    result: list[tuple] = [()]
    for part in formula.parts:
        result = [tuple(dict.fromkeys(a + b)) for a in result for b in dnf(part, functional)]
        result = [d for d in result if not _contradicts(d, functional)]
        if len(result) > MAX_DISJUNCTS:
            raise OverflowError
    return result


def _contradicts(conjunction: tuple, functional: frozenset[str]) -> bool:
    """A fact and its complement, a builtin and its complement, or two values of a fact
    that has one (a field of the last action, the gripper...)."""
    atoms = set(conjunction)
    values: dict[str, set] = {}
    for a in atoms:
        if isinstance(a, B):
            if B(COMPLEMENT[a.op], a.left, a.right) in atoms:
                return True
            continue
        complements = (
            A(f"co_{a.pred}", a.args),
            A(f"co__{a.pred}", a.args),
            A(co_fact_name(a.pred, (True,) * len(a.args)), a.args),
        )
        if any(c in atoms for c in complements):
            return True
        if a.pred in functional and len(a.args) == 1 and isinstance(a.args[0], Const):
            values.setdefault(a.pred, set()).add(a.args[0])
            if len(values[a.pred]) > 1:
                return True
    return False


def _substitute(t, mapping: dict[str, Var | Const]):
    return mapping.get(t.name, t) if isinstance(t, Var) else t


def substitute(element: Element, mapping: dict) -> Element:
    if isinstance(element, Literal):
        atom = element.atom
        return Literal(
            Atom(atom.pred, tuple(_substitute(t, mapping) for t in atom.args)), element.positive
        )
    if isinstance(element, Comparison):
        return Comparison(
            element.op,
            tuple(_substitute(t, mapping) for t in element.left),
            tuple(_substitute(t, mapping) for t in element.right),
        )
    return Conditional(
        substitute(element.head, mapping), tuple(substitute(c, mapping) for c in element.condition)
    )


def simplify(elements: Sequence[Element], keep: set[str]) -> tuple[tuple[Element, ...], dict]:
    """``V = constant`` and ``V = W`` comparisons applied as substitutions (never of the
    variables in ``keep``, whose values the caller reports)."""
    mapping: dict = {}
    rest = list(elements)
    changed = True
    while changed:
        changed = False
        for e in rest:
            if not (isinstance(e, Comparison) and e.op == "=" and len(e.left) == 1):
                continue
            left, right = e.left[0], e.right[0]
            if isinstance(left, Var) and left.name not in keep and not is_anonymous(left.name):
                old, new = left.name, right
            elif isinstance(right, Var) and right.name not in keep and not is_anonymous(right.name):
                old, new = right.name, left
            else:
                continue
            rest.remove(e)
            rest = [substitute(x, {old: new}) for x in rest]
            mapping = {k: _substitute(v, {old: new}) for k, v in mapping.items()}
            mapping[old] = new
            changed = True
            break
    return tuple(rest), mapping


def negate(e: Literal | Comparison) -> Literal | Comparison:
    if isinstance(e, Literal):
        return Literal(e.atom, not e.positive)
    return Comparison(COMPLEMENT[e.op], e.left, e.right)


def compare(e: Comparison) -> Formula:
    """A comparison of tuples as builtins (lexicographic)."""
    pairs = list(zip(e.left, e.right, strict=True))
    if len(pairs) == 1:
        return B(e.op, *pairs[0])
    if e.op in ("=", "!="):
        parts = tuple(B(e.op, a, b) for a, b in pairs)
        return And(parts) if e.op == "=" else Or(parts)
    strict = {"<=": "<", ">=": ">"}.get(e.op, e.op)
    options = []
    for i, (a, b) in enumerate(pairs):
        op = e.op if i == len(pairs) - 1 else strict
        options.append(And((*[B("=", x, y) for x, y in pairs[:i]], B(op, a, b))))
    return Or(tuple(options))


def free_values(formula: Formula) -> set[str]:
    """The value variables of a formula."""
    if isinstance(formula, A):
        return {t.name for t in formula.args if isinstance(t, Var)}
    if isinstance(formula, B):
        return {t.name for t in (formula.left, formula.right) if isinstance(t, Var)}
    return set().union(*(free_values(p) for p in formula.parts)) if formula.parts else set()


def co_fact_name(pred: str, mask: Sequence[bool]) -> str:
    return f"co__{pred}__{''.join('1' if m else '0' for m in mask)}"


# ------------------------------------------------------------------------ relations
@dataclass(frozen=True)
class Relation:
    """How a relation is stated in OWL.

    ``kind``: ``state`` (arity 0: a class of the state; 1: a data property of the
    state), ``item`` (arity 2: a data property of the object of list ``part`` whose key
    is the first argument), ``list`` (an item of a list of references: its index and
    value), ``node`` (a class or data property of an individual: tree nodes, objects),
    ``link`` (an object property: state or node to individual) or ``split`` (an output
    of 3 or more values: a class of the state and one data property per argument).
    """

    name: str
    arity: int
    kind: str
    part: str | None = None
    ints: tuple[bool, ...] = ()


@dataclass
class Manifest:
    """What the translator states for an observation (see ``knowledge.owl.facts``)."""

    facts: set[str] = field(default_factory=set)  # vocabulary predicates the rules read
    complements: set[tuple[str, tuple[bool, ...]]] = field(default_factory=set)
    field_complements: set[tuple[str, str]] = field(default_factory=set)  # tuple fact, field
    absent: set[str] = field(default_factory=set)  # tuple facts: "none holds"
    items: set[str] = field(default_factory=set)  # list parts whose objects are individuals
    trees: set[str] = field(default_factory=set)  # list parts with a tree over their objects
    structure: set[str] = field(default_factory=set)  # the constraints' internal facts
    constants: set[str] = field(default_factory=set)  # identifiers the rules name
    #: (complement, value position) -> what the rules bind there: ("keys", list part),
    #: ("value", constant) or ("any",); the translator states a complement only for those
    #: values (a position no rule binds to a list's keys gets the whole universe)
    domains: dict[tuple[str, int], set[tuple]] = field(default_factory=dict)


@dataclass
class Encoding:
    relations: dict[str, Relation]
    rules: list[tuple[str, str]]  # (label, SWRL rule)
    manifest: Manifest
    outputs: dict[str, tuple]  # relation -> (Derived field, key), as asp._Program.readers


# ------------------------------------------------------------------------- compiler
class _Compiler:
    def __init__(self, model: TaskModel) -> None:
        self.model = model
        self.v = model.vocabulary
        self.relations: dict[str, Relation] = {}
        self.rules: list[tuple[str, str]] = []
        self.manifest = Manifest()
        self.outputs: dict[str, tuple] = {}
        self.fresh = itertools.count(1)
        self.walks = itertools.count(1)
        self.materialized: dict[str, str | None] = {}
        self.var_part: dict[str, str] = {}
        self.functional: set[str] = set()  # state relations with at most one value
        self.walks_done: dict[tuple, Formula] = {}
        self.complement_facts: set[str] = set()  # the translator's co__<fact>__<mask>
        self.label = ""
        self.line: int | None = None
        for name, part in self.v.parts.items():
            if part.kind == "list":
                self.relation(f"{name}__key", 2, "node")
                self.relation(f"{name}__index", 2, "node", ints=(False, True))
                self.relation(f"_root_{name}", 1, "link")
                self.relation(f"_empty_{name}", 0, "state")
            elif part.kind == "refs":
                self.relation(f"{name}__index", 2, "node", ints=(False, True))
                self.relation(f"{name}__value", 2, "node")
        for arity in range(1, TREE_FANOUT + 1):
            self.relation(f"_TreeNode{arity}", 1, "node")
            self.relation(f"_child{arity}", 2, "link")

    def fail(self, reason: str) -> TaskFileError:
        return TaskFileError(
            self.model.source.path, self.line, f"{self.label}: {reason} (SWRL cannot express this)"
        )

    def relation(
        self, name: str, arity: int, kind: str, part: str | None = None, ints=()
    ) -> Relation:
        return self.relations.setdefault(
            name, Relation(name, arity, kind, part, tuple(ints) or (False,) * arity)
        )

    # -- what is known about predicates and variables -------------------------------
    def sort_of(self, pred: str, index: int):
        p = self.v.predicates.get(pred)
        if p is not None:
            return p.sorts[index], p.parts[index]
        sort = self.model.defined[pred].sorts[index]
        return (sort.base, sort.part) if sort is not None else ("id", None)

    def learn(self, elements: Sequence[Element]) -> None:
        """Remember which list's keys the variables of ``elements`` are."""
        for e in elements:
            literals = [e] if isinstance(e, Literal) else []
            if isinstance(e, Conditional):
                literals = [c for c in (e.head, *e.condition) if isinstance(c, Literal)]
            for lit in literals:
                for i, t in enumerate(lit.atom.args):
                    part = self.sort_of(lit.atom.pred, i)[1]
                    if isinstance(t, Var) and part is not None:
                        self.var_part.setdefault(t.name, part)

    def shape(self, arity: int, first_part: str | None) -> str | None:
        if arity <= 1:
            return "state"
        if arity == 2 and first_part is not None:
            return "item"
        return None

    def note_constants(self, terms) -> None:
        self.manifest.constants.update(
            t.value for t in terms if isinstance(t, Const) and isinstance(t.value, str)
        )

    # -- atoms ------------------------------------------------------------------------
    def positive(self, atom: Atom) -> Formula:
        self.note_constants(atom.args)
        if atom.pred not in self.v.predicates:
            relation = self.materialize(atom.pred)
            if relation is not None:
                return A(relation, atom.args)
            return Or(
                tuple(
                    self.definition(d, atom.args, set())
                    for d in self.model.defined[atom.pred].definitions
                )
            )
        p = self.v.predicates[atom.pred]
        self.manifest.facts.add(atom.pred)
        if p.origin == "tuple":  # a record's fields, one data property each
            names = dict(self.v.parts[p.part].tuples)[atom.pred]
            parts = []
            for name, term in zip(names, atom.args, strict=True):
                relation = self.relation(f"{atom.pred}__{name}", 1, "state")
                self.functional.add(relation.name)
                parts.append(A(relation.name, (term,)))
            return And(tuple(parts))
        if p.functional and p.arity == 1:
            self.functional.add(atom.pred)
        if p.origin == "list":
            self.relation(atom.pred, 2, "list", p.part)
        elif p.arity <= 1:
            self.relation(atom.pred, p.arity, "state", ints=tuple(s == "int" for s in p.sorts))
        else:
            self.manifest.items.add(p.parts[0])
            self.relation(atom.pred, 2, "item", p.parts[0], tuple(s == "int" for s in p.sorts))
        return A(atom.pred, atom.args)

    def renamed(self, d, args: Sequence) -> tuple[Element, ...]:
        """A definition's body with its head bound to ``args`` and its locals renamed."""
        mapping: dict = {}
        extra: list[Element] = []
        for head, arg in zip(d.head.args, args, strict=True):
            if isinstance(head, Const) and head == arg:
                continue
            if isinstance(head, Var) and head.name not in mapping:
                mapping[head.name] = arg
            else:  # a constant in the head, or a variable repeated
                extra.append(Comparison("=", (_substitute(head, mapping),), (arg,)))
        names = set().union(set(), *(variables(e) for e in d.body.elements)) - set(mapping)
        for name in sorted(names):
            mapping[name] = Var(
                f"{'_' if is_anonymous(name) else ''}L{next(self.fresh)}{name.lstrip('_')}"
            )
        body = tuple(substitute(e, mapping) for e in d.body.elements) + tuple(extra)
        self.learn(body)
        return body

    def definition(self, d, args: Sequence, bound: set[str]) -> Formula:
        bound = bound | {t.name for t in args if isinstance(t, Var)}
        return self.conjunction(self.renamed(d, args), bound, keep=bound)

    def head_terms(self, pred: str, arity: int) -> tuple[Var, ...]:
        terms = tuple(Var(f"H{next(self.fresh)}") for _ in range(arity))
        for i, t in enumerate(terms):
            part = self.sort_of(pred, i)[1]
            if part is not None:
                self.var_part[t.name] = part
        return terms

    def materialize(self, pred: str) -> str | None:
        """The relation of defined predicate ``pred`` (its rules emitted once), or None
        when it cannot be stated; it is then unfolded where it is used."""
        if pred in self.materialized:
            return self.materialized[pred]
        defined = self.model.defined[pred]
        first = self.sort_of(pred, 0)[1] if defined.arity else None
        kind = self.shape(defined.arity, first)
        self.materialized[pred] = None if kind is None else pred
        if kind is None:
            return None
        ints = tuple(self.sort_of(pred, i)[0] == "int" for i in range(defined.arity))
        self.relation(pred, defined.arity, kind, first if kind == "item" else None, ints)
        saved = self.label, self.line
        for d in defined.definitions:
            self.label, self.line = f"define {pred}", d.line
            # the head as written (a constant stays one), its variables renamed apart
            head = self.head_terms(pred, defined.arity)
            head = tuple(
                t if isinstance(t, Const) else h for t, h in zip(d.head.args, head, strict=True)
            )
            self.emit(A(pred, head), self.definition(d, head, set()))
        self.label, self.line = saved
        return pred

    def complement(self, pred: str) -> str | None:
        """The relation ``co_<pred>``: the defined predicate does not hold (or None)."""
        name = f"co_{pred}"
        if name in self.materialized:
            return self.materialized[name]
        defined = self.model.defined[pred]
        first = self.sort_of(pred, 0)[1] if defined.arity else None
        kind = self.shape(defined.arity, first)
        head = self.head_terms(pred, defined.arity)
        guard = self.guard(head)
        self.materialized[name] = None if kind is None or guard is None else name
        if self.materialized[name] is None:
            return None
        ints = tuple(self.sort_of(pred, i)[0] == "int" for i in range(defined.arity))
        self.relation(name, defined.arity, kind, first if kind == "item" else None, ints)
        bound = {t.name for t in head}
        saved = self.label, self.line
        self.label, self.line = f"define not {pred}", defined.line
        formula = And(
            tuple(self.neg_exists(self.renamed(d, head), bound) for d in defined.definitions)
        )
        self.emit(A(name, head), And((guard, formula)))
        self.label, self.line = saved
        return name

    def guard(self, terms: Sequence[Var]) -> Formula | None:
        """Atoms binding each value variable to the key of an object of its list."""
        atoms = []
        for t in terms:
            part = self.var_part.get(t.name)
            if part is None:
                return None
            self.manifest.items.add(part)
            atoms.append(A(f"{part}__key", (Ind(f"g{next(self.fresh)}"), t)))
        return And(tuple(atoms))

    # -- bodies -------------------------------------------------------------------------
    def conjunction(
        self, elements: Sequence[Element], bound: set[str], keep: set[str] = frozenset()
    ) -> Formula:
        """All ``elements`` hold (``bound`` variables are given)."""
        elements, _ = simplify(elements, keep | bound)
        self.learn(elements)
        own = positive_binders(e for e in elements if not isinstance(e, Conditional)) | bound
        globals_ = body_globals(elements) | bound
        parts = []
        for e in elements:
            if isinstance(e, Literal):
                parts.append(self.positive(e.atom) if e.positive else self.neg_literal(e.atom, own))
            elif isinstance(e, Comparison):
                self.note_constants(e.left + e.right)
                parts.append(compare(e))
            else:
                locals_ = sorted(conditional_locals(e, globals_))
                parts.append(self.forall(locals_, (*e.condition, e.head), own, implication=True))
        return And(tuple(parts))

    def neg_element(self, e: Element, bound: set[str]) -> Formula:
        if isinstance(e, Literal):
            return self.neg_literal(e.atom, bound) if e.positive else self.positive(e.atom)
        if isinstance(e, Comparison):
            self.note_constants(e.left + e.right)
            return compare(negate(e))
        # not (head : condition): some binding of its own variables with the condition, not the head
        return self.conjunction((*e.condition, negate(e.head)), bound)

    def neg_literal(self, atom: Atom, bound: set[str]) -> Formula:
        """``not atom``: no binding of its unbound variables makes it hold."""
        if atom.pred in self.v.predicates:
            return self.co_fact(atom, bound)
        if all(not isinstance(t, Var) or t.name in bound for t in atom.args):
            relation = self.complement(atom.pred)
            if relation is not None:
                return A(relation, atom.args)
        return And(
            tuple(
                self.neg_exists(self.renamed(d, atom.args), bound)
                for d in self.model.defined[atom.pred].definitions
            )
        )

    def co_fact(self, atom: Atom, bound: set[str]) -> Formula:
        """The translator's complement of a vocabulary fact, its unbound arguments projected."""
        p = self.v.predicates[atom.pred]
        mask = tuple(isinstance(t, Const) or t.name in bound for t in atom.args)
        given = tuple(t for t, m in zip(atom.args, mask, strict=True) if m)
        self.note_constants(given)
        for index, m in enumerate(mask):
            if m and p.sorts[index] == "int":
                raise self.fail(
                    f"`not {atom}` gives a number: only identifiers and enums have complements"
                )
        if p.origin == "tuple":
            names = dict(self.v.parts[p.part].tuples)[atom.pred]
            if not any(mask):
                self.manifest.absent.add(atom.pred)
                return A(self.relation(f"co__{atom.pred}", 0, "state").name)
            parts = []
            for name, term, m in zip(names, atom.args, mask, strict=True):
                if m:
                    self.manifest.field_complements.add((atom.pred, name))
                    parts.append(
                        A(self.relation(f"co__{atom.pred}__{name}", 1, "state").name, (term,))
                    )
            return Or(tuple(parts))
        self.manifest.complements.add((atom.pred, mask))
        name = co_fact_name(atom.pred, mask)
        self.complement_facts.add(name)
        if len(given) <= 1:
            self.relation(name, len(given), "state")
        else:
            first = p.parts[mask.index(True)]
            if first is None or len(given) > 2:
                raise self.fail(f"`not {atom}` relates values without an object")
            self.manifest.items.add(first)
            self.relation(name, 2, "item", first)
        return A(name, given)

    def neg_exists(self, elements: Sequence[Element], bound: set[str]) -> Formula:
        """Not (some binding of the unbound variables makes all ``elements`` hold)."""
        elements, _ = simplify(elements, bound)
        self.learn(elements)
        # `_` in a negative literal is local to it ("for no value")
        inside_negation = {
            n
            for e in elements
            if isinstance(e, Literal) and not e.positive
            for n in variables(e)
            if is_anonymous(n)
        }
        # a conditional's own variables are bound inside it, never by this existential
        globals_ = body_globals(elements) | bound
        conditional_own = set().union(
            set(),
            *(conditional_locals(e, globals_) for e in elements if isinstance(e, Conditional)),
        )
        free = (
            set().union(set(), *(variables(e) for e in elements))
            - bound
            - inside_negation
            - conditional_own
        )
        if not free:
            return Or(tuple(self.neg_element(e, bound) for e in elements))
        independent = [e for e in elements if not (variables(e) & free)]
        dependent = [e for e in elements if variables(e) & free]
        if independent:
            return Or(
                (
                    *[self.neg_element(e, bound) for e in independent],
                    self.neg_exists(dependent, bound),
                )
            )
        # a fact whose free variables appear nowhere else: its complement, projected
        for e in dependent:
            if isinstance(e, Literal) and e.positive and e.atom.pred in self.v.predicates:
                own = variables(e) & free
                rest = [o for o in dependent if o is not e]
                if all(not (own & variables(o)) for o in rest):
                    if not rest:
                        return self.co_fact(e.atom, bound)
                    return Or((self.co_fact(e.atom, bound), self.neg_exists(rest, bound)))
        # a functional fact that fixes free variables from the bound ones
        for e in dependent:
            fixed = self.fixes(e, bound, free)
            if fixed:
                rest = [o for o in dependent if o is not e]
                inner = And((self.positive(e.atom), self.neg_exists(rest, bound | fixed)))
                fact = self.v.predicates.get(e.atom.pred)
                if fact is not None and fact.total:
                    return inner
                return Or((self.neg_literal(e.atom, bound), inner))
        # otherwise: for every value of one free variable that names an object (a key of a
        # list), the rest with it given
        candidates = [n for n in sorted(free) if n in self.var_part]
        if not candidates:
            raise self.fail(
                f"variables {', '.join(sorted(free))} range over no list (no fact names them as keys)"
            )
        z = candidates[0]
        inner = self.neg_exists(dependent, bound | {z})
        probes = sorted((free_values(inner) - {z}) & bound)
        return self.tree_walk(z, self.var_part[z], inner, probes)

    def fixes(self, e: Element, bound: set[str], free: set[str]) -> set[str]:
        """The free variables that functional fact ``e`` determines from the bound ones."""
        if not (isinstance(e, Literal) and e.positive):
            return set()
        defined = self.model.defined.get(e.atom.pred)
        if defined is not None:  # declared `functional`: the last argument by the others
            names = [t.name if isinstance(t, Var) else None for t in e.atom.args]
            if defined.functional and names[-1] in free and all(n not in free for n in names[:-1]):
                return {names[-1]}
            return set()
        if e.atom.pred not in self.v.predicates:
            return set()
        p = self.v.predicates[e.atom.pred]
        names = [t.name if isinstance(t, Var) else None for t in e.atom.args]
        if p.origin in ("tuple", "flag") or (
            p.origin == "field" and self.v.parts[p.part].kind == "record"
        ):
            return {n for n in names if n in free}  # a record's fields: one value each
        if (
            p.functional
            and p.arity >= 2
            and all(n not in free for n in names[:-1])
            and names[-1] in free
        ):
            return {names[-1]}
        if p.origin == "list":  # a list of references without repeats: index <-> value
            index, value = names
            if value is not None and value not in free and index in free:
                return {index}
        return set()

    # -- universals ----------------------------------------------------------------------
    def forall(
        self,
        locals_: Sequence[str],
        elements: Sequence[Element],
        bound: set[str],
        implication: bool,
    ) -> Formula:
        """For every binding of ``locals_``, not all of ``elements`` hold -- or, with
        ``implication``, the last holds when the others do."""
        if not locals_:
            if implication:
                *condition, head = elements
                head_formula = self.conjunction((head,), bound, keep=bound)
                return Or((*[self.neg_element(c, bound) for c in condition], head_formula))
            return Or(tuple(self.neg_element(c, bound) for c in elements))
        z, *rest = locals_
        part = self.var_part.get(z)
        if part is None:
            raise self.fail(f"variable {z} ranges over no list (no fact names it as a key)")
        inner = self.forall(rest, elements, bound | {z}, implication)
        probes = sorted((free_values(inner) - {z}) & bound)
        return self.tree_walk(z, part, inner, probes)

    def tree_walk(self, z: str, part: str, body: Formula, probes: list[str]) -> Formula:
        if len(probes) > 1:
            raise self.fail(
                f"a universal over {part} depends on {len(probes)} variables ({', '.join(probes)}); one at most"
            )
        # the same universal (up to the names of its variables) is walked once
        canonical = _rename(body, {z: "Z", **{p: f"P{i}" for i, p in enumerate(probes)}})
        known = self.walks_done.get((part, canonical))
        if known is not None:
            return A(known.pred, tuple(Var(p) for p in probes))
        k = next(self.walks)
        up = self.relation(f"_up{k}", 1 + len(probes), "node").name
        result = self.relation(f"_all{k}", len(probes), "state").name
        self.manifest.items.add(part)
        self.manifest.trees.add(part)
        probe = tuple(Var(p) for p in probes)
        leaf = Ind(f"leaf{k}")
        for conjunction in self.disjuncts(body):
            atoms = (A(f"{part}__key", (leaf, Var(z))), *conjunction)
            self.rule(atoms + self.probe_guard(atoms, probes), (A(up, (leaf, *probe)),))
        for arity in range(1, TREE_FANOUT + 1):
            node = Ind("node")
            children = [Ind(f"child{i}") for i in range(1, arity + 1)]
            atoms = [A(f"_TreeNode{arity}", (node,))]
            atoms += [A(f"_child{i}", (node, c)) for i, c in enumerate(children, start=1)]
            atoms += [A(up, (c, *probe)) for c in children]
            self.rule(tuple(atoms), (A(up, (node, *probe)),))
        root = Ind("root")
        self.rule((A(f"_root_{part}", (root,)), A(up, (root, *probe))), (A(result, probe),))
        empty = (A(f"_empty_{part}"),)
        self.rule(empty + self.probe_guard(empty, probes), (A(result, probe),))
        self.walks_done[(part, canonical)] = A(result, probe)
        return A(result, probe)

    def probe_guard(self, atoms: Sequence, probes: list[str]) -> tuple:
        if not probes or probes[0] in _value_atoms(atoms):
            return ()
        guard = self.guard([Var(probes[0])])
        if guard is None:
            raise self.fail(
                f"variable {probes[0]} of a universal is not the key of a list's object"
            )
        return guard.parts

    # -- emission ---------------------------------------------------------------------
    def disjuncts(self, formula: Formula) -> list[tuple]:
        try:
            return dnf(formula, frozenset(self.functional))
        except OverflowError:
            raise self.fail(f"more than {MAX_DISJUNCTS} SWRL rules for one condition") from None

    def emit(self, head: A | Sequence[A], body: Formula) -> None:
        heads = (head,) if isinstance(head, A) else tuple(head)
        for conjunction in self.disjuncts(body):
            self.rule(conjunction, heads)

    def rule(self, body: Sequence, heads: Sequence[A]) -> None:
        unified = self.unify(body, heads)
        if unified is None:
            return  # two different constants equal: the rule never fires
        body, heads = unified
        bound = _value_atoms(body) | {
            t.name for a in body if isinstance(a, A) for t in a.args if isinstance(t, Ind)
        }
        used = {t.name for a in heads for t in a.args if isinstance(t, Var | Ind)}
        used |= {
            t.name
            for a in body
            if isinstance(a, B)
            for t in (a.left, a.right)
            if isinstance(t, Var)
        }
        if used - bound:  # Pellet would silently ignore the rule
            raise AssertionError(f"{self.label}: not DL-safe, unbound {sorted(used - bound)}")
        self.note_domains(body)
        self.rules.append((self.label, render(self.relations, body, heads)))

    def unify(self, body: Sequence, heads: Sequence[A]) -> tuple[tuple, tuple] | None:
        """``body`` and ``heads`` with each ``equal`` builtin of a variable and an
        identifier (or of two identifier variables) applied as a substitution: Pellet
        matches a rule's atoms in its Rete network, but a builtin only afterwards, one
        binding of the other atoms at a time (``equal(?N, "x")`` after every value of
        ``last__name``). None when the rule equates two different constants."""
        ints = {
            t.name
            for a in body
            if isinstance(a, A)
            for t, is_int in zip(a.args, self.relations[a.pred].ints, strict=False)
            if isinstance(t, Var) and is_int
        }

        def identifier(t) -> bool:
            return isinstance(t, Const) and isinstance(t.value, str)

        body, heads = tuple(body), tuple(heads)
        while True:
            for e in body:
                if not (isinstance(e, B) and e.op == "="):
                    continue
                left, right = e.left, e.right
                if isinstance(right, Var) and not isinstance(left, Var):
                    left, right = right, left
                if identifier(left) and identifier(right):
                    if left != right:
                        return None
                    mapping = {}
                elif isinstance(left, Var) and (
                    identifier(right)
                    or (isinstance(right, Var) and not {left.name, right.name} & ints)
                ):
                    mapping = {left.name: right}
                else:
                    continue
                rest = tuple(x for x in body if x is not e)
                body = tuple(dict.fromkeys(_rename_terms(x, mapping) for x in rest))
                heads = tuple(_rename_terms(h, mapping) for h in heads)
                break
            else:
                return body, heads

    def note_domains(self, body: Sequence) -> None:
        """For each translator's complement in ``body``, what the rule binds its value
        positions to (see ``Manifest.domains``): a constant, or the keys of a list when
        another atom of the body makes the variable an object's key."""
        keys: dict[str, str] = {}  # variable -> the list part whose key it is
        for a in body:
            if not isinstance(a, A):
                continue
            relation = self.relations[a.pred]
            if relation.kind == "node" and a.pred.endswith("__key") and isinstance(a.args[1], Var):
                keys.setdefault(a.args[1].name, a.pred[: -len("__key")])
            elif relation.kind == "item" and isinstance(a.args[0], Var):
                keys.setdefault(a.args[0].name, relation.part)
            elif relation.kind == "state" and len(a.args) == 1 and isinstance(a.args[0], Var):
                fact = self.v.predicates.get(a.pred)
                if fact is not None and fact.origin == "member":  # ring(C): a key of rings
                    keys.setdefault(a.args[0].name, fact.part)
        for a in body:
            if not isinstance(a, A) or a.pred not in self.complement_facts:
                continue
            first = 1 if self.relations[a.pred].kind == "item" else 0
            for position, t in enumerate(a.args[first:], start=first):
                if isinstance(t, Const):
                    entry = ("value", t.value)
                else:
                    entry = ("keys", keys[t.name]) if t.name in keys else ("any",)
                self.manifest.domains.setdefault((a.pred, position), set()).add(entry)

    def output(
        self, name: str, names: Sequence[str], field_key: tuple, ints: dict[str, bool] | None = None
    ) -> A:
        """An output of the readback over variables ``names``: its head atom."""
        ints = ints or {}
        first = self.var_part.get(names[0]) if names else None
        kind = self.shape(len(names), first) or "split"
        self.relation(
            name,
            len(names),
            kind,
            first if kind == "item" else None,
            tuple(ints.get(n, False) for n in names),
        )
        if kind == "item":
            self.manifest.items.add(first)
        if kind == "split":
            for i, n in enumerate(names):
                self.relation(f"{name}__{i}", 1, "state", None, (ints.get(n, False),))
        self.outputs[name] = field_key
        return A(name, tuple(Var(n) for n in names))


def _rename(formula: Formula, names: dict[str, str]) -> Formula:
    return _rename_terms(formula, {old: Var(new) for old, new in names.items()})


def _rename_terms(formula: Formula, mapping: dict[str, Term]) -> Formula:
    """``formula`` with variables replaced by the terms ``mapping`` gives them."""

    def term(t):
        return mapping.get(t.name, t) if isinstance(t, Var) else t

    if isinstance(formula, A):
        return A(formula.pred, tuple(map(term, formula.args)))
    if isinstance(formula, B):
        return B(formula.op, term(formula.left), term(formula.right))
    return type(formula)(tuple(_rename_terms(p, mapping) for p in formula.parts))


def _value_atoms(atoms: Sequence) -> set[str]:
    """Value variables that non-builtin atoms bind."""
    return {t.name for a in atoms if isinstance(a, A) for t in a.args if isinstance(t, Var)}


# ---------------------------------------------------------------------------- rendering
def render(relations: dict[str, Relation], body: Sequence, heads: Sequence[A]) -> str:
    """One SWRL rule in owlready2's syntax; each object is found by its key once."""
    items: dict[tuple[str, object], str] = {}
    keys: list[str] = []
    counter = itertools.count(1)
    uses_state = False

    def term(t) -> str:
        if isinstance(t, Ind):
            return f"?i_{t.name}"
        if isinstance(t, Var):
            return f"?v_{t.name}"
        return str(t.value) if isinstance(t.value, int) else f'"{t.value}"'

    def item(part: str, key) -> str:
        if (part, key) not in items:
            items[(part, key)] = name = f"?o{next(counter)}"
            keys.append(f"{part}__key({name}, {term(key)})")
        return items[(part, key)]

    def atom(a: A, in_head: bool) -> list[str]:
        nonlocal uses_state
        relation = relations[a.pred]
        if relation.kind == "node":
            if a.pred.endswith("__key") and isinstance(a.args[0], Ind):
                items.setdefault((a.pred[: -len("__key")], a.args[1]), term(a.args[0]))
            return [f"{a.pred}({', '.join(map(term, a.args))})"]
        if relation.kind == "link":
            if len(a.args) == 1:
                uses_state = True
                return [f"{a.pred}(?s, {term(a.args[0])})"]
            return [f"{a.pred}({term(a.args[0])}, {term(a.args[1])})"]
        if relation.kind == "list":
            q = f"?o{next(counter)}"
            index, value = a.args
            return [
                f"{relation.part}__index({q}, {term(index)})",
                f"{relation.part}__value({q}, {term(value)})",
            ]
        if relation.kind == "item":
            return [f"{a.pred}({item(relation.part, a.args[0])}, {term(a.args[1])})"]
        uses_state = True
        if relation.kind == "split":
            if not in_head:
                raise ValueError(f"output {a.pred} is read back, never used in a condition")
            return [f"{a.pred}(?s)"] + [
                f"{a.pred}__{i}(?s, {term(t)})" for i, t in enumerate(a.args)
            ]
        if relation.arity == 0:
            return [f"{a.pred}(?s)"]
        return [f"{a.pred}(?s, {term(a.args[0])})"]

    parts: list[str] = []
    for a in body:  # objects first found by a leaf or a guard keep that individual
        if isinstance(a, A) and a.pred.endswith("__key") and isinstance(a.args[0], Ind):
            items.setdefault((a.pred[: -len("__key")], a.args[1]), term(a.args[0]))
    for a in body:
        if isinstance(a, B):
            parts.append(f"{_BUILTINS[a.op]}({term(a.left)}, {term(a.right)})")
        else:
            parts += atom(a, False)
    head_parts = [text for a in heads for text in atom(a, True)]
    prefix = ["State(?s)"] if uses_state else []
    return ", ".join([*prefix, *keys, *parts]) + " -> " + ", ".join(head_parts)


# --------------------------------------------------------------------- the encoding
def _renamed_alternative(c: _Compiler, plan: RulePlan, alt) -> tuple[Element, ...]:
    """An alternative's conditions with its own variables renamed apart."""
    shared = set(plan.variables)
    names = set().union(set(), *(variables(e) for e in alt.body.elements)) - shared
    mapping = {
        n: Var(f"{'_' if is_anonymous(n) else ''}A{next(c.fresh)}{n.lstrip('_')}")
        for n in sorted(names)
    }
    return tuple(substitute(e, mapping) for e in alt.body.elements)


def _items(c: _Compiler, plan: RulePlan, upto: int) -> Formula:
    """Preconditions 1..upto hold (each through one of its alternatives, with the
    variables the earlier ones bind given)."""
    keep = set(plan.variables)
    return And(
        tuple(
            Or(
                tuple(
                    c.conjunction(
                        _renamed_alternative(c, plan, alt), set(item.bound_before), keep=keep
                    )
                    for alt in item.alternatives
                )
            )
            for item in plan.items[:upto]
        )
    )


def _encode_rule(c: _Compiler, plan: RulePlan) -> None:
    blocked = c.relation(f"_blocked_{plan.name}", 0, "state").name
    for item in plan.items:
        c.label = f"rule {plan.name}, precondition {item.index}"
        for a, alt in enumerate(item.alternatives):
            c.line = alt.line
            names = item.held_vars[a]
            head = c.output(
                asp.held_name(plan, item, a),
                names,
                ("held", (plan.index, item.index, a)),
                _int_vars(c, alt.body.elements),
            )
            body = c.conjunction(
                alt.body.elements,
                set(item.bound_before) if item.in_context[a] else set(),
                keep=set(names),
            )
            if item.in_context[a]:  # where the earlier preconditions bind its variables
                body = And((_items(c, plan, item.index - 1), body))
            c.emit(head, body)
    c.label, c.line = f"rule {plan.name} fires", plan.rule.line
    ints = {
        n: True
        for item in plan.items
        for alt in item.alternatives
        for n in _int_vars(c, alt.body.elements)
    }
    fired = c.output(asp.fired_name(plan), plan.variables, ("fired", plan.index), ints)
    c.emit(fired, _items(c, plan, len(plan.items)))
    for item in plan.items:
        c.label, c.line = f"rule {plan.name}, precondition {item.index} fails", item.line
        before = set(item.bound_before)
        prefix = _items(c, plan, item.index - 1)
        if item.witness:
            (conditional,) = item.alternatives[0].body.elements
            failing = c.conjunction((*conditional.condition, negate(conditional.head)), before)
        else:
            parts = []
            for a, alt in enumerate(item.alternatives):
                formula = c.neg_exists(_renamed_alternative(c, plan, alt), before)
                if len(item.alternatives) > 1:
                    formula = _named(
                        c, f"_not_{plan.name}_{item.index}_{a}", formula, prefix, before
                    )
                parts.append(formula)
            failing = And(tuple(parts))
        head = c.output(
            asp.fail_name(plan, item.index),
            (*item.bound_before, *item.witness),
            ("failed", (plan.index, item.index)),
            ints,
        )
        c.emit((head, A(blocked)), And((prefix, failing)))


def _named(c: _Compiler, name: str, formula: Formula, context: Formula, bound: set[str]) -> Formula:
    """``formula`` as a relation of its own (derived where ``context`` holds), so that a
    conjunction of disjunctions stays a few rules; the formula itself when it cannot be."""
    if len(c.disjuncts(formula)) <= 1:
        return formula
    names = sorted(free_values(formula) & bound)
    first = c.var_part.get(names[0]) if names else None
    kind = c.shape(len(names), first)
    if kind is None:
        return formula
    c.relation(name, len(names), kind, first if kind == "item" else None)
    head = A(name, tuple(Var(n) for n in names))
    c.emit(head, And((context, formula)))
    return head


def _int_vars(c: _Compiler, elements) -> dict[str, bool]:
    found = {}
    for e in elements:
        literals = [e] if isinstance(e, Literal) else []
        if isinstance(e, Conditional):
            literals = [x for x in (e.head, *e.condition) if isinstance(x, Literal)]
        for lit in literals:
            for i, t in enumerate(lit.atom.args):
                if isinstance(t, Var) and c.sort_of(lit.atom.pred, i)[0] == "int":
                    found[t.name] = True
    return found


def _member(c: _Compiler, part: str) -> str:
    c.manifest.structure.add(f"member:{part}")
    return c.relation(f"_member_{part}", 1, "state").name


def _co_member(c: _Compiler, part: str) -> str:
    c.manifest.structure.add(f"co_member:{part}")
    return c.relation(f"co___member_{part}", 1, "state").name


def _constraint(c: _Compiler, plan: ConflictPlan) -> Formula:
    k = plan.constraint
    key, value, i, j = Var("key"), Var("value"), Var("I"), Var("J")  # the template's names
    x, y = Ind("x"), Ind("y")
    if k.kind == "duplicate":
        c.manifest.items.add(k.part)
        return And(
            (
                A(f"{k.part}__key", (x, key)),
                A(f"{k.part}__key", (y, key)),
                A(f"{k.part}__index", (x, i)),
                A(f"{k.part}__index", (y, j)),
                B("<", i, j),
            )
        )
    if k.kind in ("unknown", "unknown_item") and k.field is not None:
        part = c.v.parts[k.part]
        val = f"_val_{k.part}_{k.field}"
        c.manifest.structure.add(f"val:{k.part}:{k.field}")
        if part.kind == "record":
            c.relation(val, 1, "state")
            return And((A(val, (value,)), A(_co_member(c, k.to), (value,))))
        c.manifest.items.add(k.part)
        c.relation(val, 2, "item", k.part)
        c.var_part["key"] = k.part
        return And((A(val, (key, value)), A(_co_member(c, k.to), (value,))))
    if k.kind == "unknown":  # a list of references
        c.manifest.structure.add(f"values:{k.part}")
        return And((A(f"{k.part}__value", (x, value)), A(_co_member(c, k.to), (value,))))
    if k.kind == "repeated":
        c.manifest.structure.add(f"values:{k.part}")
        return And(
            (
                A(f"{k.part}__value", (x, value)),
                A(f"{k.part}__value", (y, value)),
                A(f"{k.part}__index", (x, i)),
                A(f"{k.part}__index", (y, j)),
                B("<", i, j),
            )
        )
    if k.kind == "repeated_item":
        again = f"_again_{k.part}_{k.field}"
        c.manifest.items.add(k.part)
        c.manifest.structure.add(f"again:{k.part}:{k.field}")
        c.relation(again, 2, "item", k.part)
        c.var_part["key"] = k.part
        return A(again, (key, value))
    if k.kind == "omitted":
        c.manifest.structure.update({f"given:{k.part}", f"co_listed:{k.part}"})
        given = c.relation(f"_given_{k.part}", 0, "state").name
        listed = c.relation(f"co___listed_{k.part}", 1, "state").name
        return And((A(given), A(_member(c, k.to), (key,)), A(listed, (key,))))
    if k.kind == "nonempty":
        c.manifest.structure.add(f"co_has:{k.part}:{k.field}")
        has = c.relation(f"co___has_{k.part}_{k.field}", 1, "state").name
        return And((A(_member(c, k.part), (key,)), A(has, (key,))))
    # exact: the list's keys are exactly the declared ones
    c.manifest.constants.update(k.keys)
    other = And((A(_member(c, k.part), (key,)), *[B("!=", key, Const(name)) for name in k.keys]))
    return Or((other, *[A(_co_member(c, k.part), (Const(name),)) for name in k.keys]))


def encode(model: TaskModel) -> Encoding:
    """Compile ``model`` to SWRL (see the module docstring).

    Raises
    ------
    TaskFileError
        for a condition SWRL cannot express, naming the rule source's line.
    """
    c = _Compiler(model)
    for plan in model.conflicts:
        c.label, c.line = f"conflict {plan.template!r}", plan.line
        for name in plan.variables:  # what a variable ranges over is this conflict's own
            c.var_part.pop(name, None)
        body = (
            _constraint(c, plan)
            if plan.constraint
            else c.conjunction(plan.body.elements, set(), keep=set(plan.variables))
        )
        head = c.output(asp.conflict_name(plan), plan.variables, ("conflicts", plan.key))
        c.emit(head, body)
    for plan in model.rules:
        _encode_rule(c, plan)
    c.label, c.line = "no rule fired", None
    c.emit(
        c.output("_hold", (), ("hold", None)),
        And(tuple(A(f"_blocked_{p.name}") for p in model.rules)),
    )
    if model.order:
        c.label = f"order {model.order}"
        relation = c.materialize(model.order)
        if relation is None or c.relations[relation].kind != "item":
            raise c.fail(f"the order {model.order}(C, D) must relate objects of one list")
        c.outputs[relation] = ("order", None)
    return Encoding(c.relations, c.rules, c.manifest, c.outputs)


# ------------------------------------------------------------------------- ontology
#: The upper classes of Ginesi et al.'s Fig. 2 that the generated ontology keeps.
UPPER_CLASSES = {
    "State": "A snapshot of the task: what perception and the robot report at one time.",
    "Action": "Something the robot does.",
    "Object": "A physical thing of the scene.",
    "MathematicalOrComputationalThing": "Abstract values: list items, tree nodes.",
}


def ontology(model: TaskModel, encoding: Encoding | None = None):
    """The task's ontology in a fresh owlready2 World (TBox and SWRL rules)."""
    import owlready2 as owl

    encoding = encoding or encode(model)
    v = model.vocabulary
    world = owl.World()
    onto = world.get_ontology(v.ontology)
    with onto:
        onto.metadata.comment.append(
            f"{v.title}: the task model of surgkb generated from rules.kb and vocabulary.toml "
            f"(task {v.name} {v.version}); rules as DL-safe SWRL. Do not edit."
        )
        classes = {}
        for name, comment in UPPER_CLASSES.items():
            classes[name] = owl.types.new_class(name, (owl.Thing,))
            classes[name].comment.append(comment)
        owl.AllDisjoint(list(classes.values()))
        for action in v.actions.values():
            cls = owl.types.new_class(action.cls or _camel(action.name), (classes["Action"],))
            cls.comment.append(action.doc or action.name)
        for part in v.parts.values():
            if part.kind in ("record", "list"):
                cls = owl.types.new_class(part.cls or _camel(part.name), (classes["Object"],))
                cls.comment.append(part.doc or part.name)
            elif part.kind == "refs":
                owl.types.new_class(
                    f"{_camel(part.name)}Item", (classes["MathematicalOrComputationalThing"],)
                )
        _export_vocabulary(owl, onto, model, classes)
        node = owl.types.new_class("_TreeNode", (classes["MathematicalOrComputationalThing"],))
        node.comment.append("A node of the tree over a list that the universals walk.")
        for relation in encoding.relations.values():
            if onto[relation.name] is not None:
                continue  # declared above
            if relation.name.startswith("_TreeNode"):
                owl.types.new_class(relation.name, (node,))
            elif relation.kind == "link":
                owl.types.new_class(relation.name, (owl.ObjectProperty,))
            elif (
                relation.arity == 0
                or (relation.kind == "node" and relation.arity == 1)
                or relation.kind == "split"
            ):
                owl.types.new_class(relation.name, (owl.Thing,))
            else:
                prop = owl.types.new_class(relation.name, (owl.DataProperty,))
                prop.range = [int if relation.ints[-1] else str]
        for i, (label, text) in enumerate(encoding.rules):
            imp = owl.Imp()
            imp.set_as_rule(text)
            imp.label.append(f"{label} #{i + 1}")
    return onto


#: Terms of the ontology for episodes written as RDF (the service's trace export), which
#: the rules do not use: a state's objects, its last and next action, an action's rule.
EXPORT_OBJECT_PROPERTIES = {
    "hasObject": "an object the state observes",
    "hasLastAction": "what ran last",
    "hasNextAction": "the action decided for the state",
    "ofRule": "the rule that decided an action",
}


def _export_vocabulary(owl, onto, model: TaskModel, classes: dict) -> None:
    rule_class = owl.types.new_class("Rule", (classes["MathematicalOrComputationalThing"],))
    rule_class.comment.append("A rule of the task's rule source (rules.kb), or hold.")
    for name, comment in EXPORT_OBJECT_PROPERTIES.items():
        owl.types.new_class(name, (owl.ObjectProperty,)).comment.append(comment)
    for plan in model.rules:
        rule_class(plan.name, label=[plan.rule.title])
    rule_class("hold", label=["no rule applies: hold"])
    v = model.vocabulary
    for pred in v.predicates.values():  # every fact, whether the rules read it or not
        if pred.origin == "tuple" or onto[pred.name] is not None:
            continue
        if pred.arity == 0:  # a class of the state, as the rules read it
            owl.types.new_class(pred.name, (classes["State"],))
        else:
            prop = owl.types.new_class(pred.name, (owl.DataProperty,))
            prop.range = [int if pred.sorts[-1] == "int" else str]
    for part in v.parts.values():
        if part.kind == "list" and onto[f"{part.name}__key"] is None:
            owl.types.new_class(f"{part.name}__key", (owl.DataProperty,)).range = [str]


def _camel(name: str) -> str:
    return "".join(word.capitalize() for word in name.split("_"))


def serialize(model: TaskModel) -> bytes:
    """The task's ontology as RDF/XML."""
    buffer = io.BytesIO()
    ontology(model).save(buffer, format="rdfxml")
    return buffer.getvalue()
