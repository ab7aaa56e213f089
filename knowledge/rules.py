"""A task's rule source (``rules.kb``): the rule list a domain expert reads, parsed.

The file holds four kinds of statement (``%`` starts a comment):

``define head :- body.``
    a named condition (clingo syntax); several ``define`` s of one head are alternatives.
``functional pred.``
    the last argument of defined ``pred`` is determined by the others (the ring's target
    peg): the OWL compiler may then split a negated existential on it.
``order pred.``
    the derived relation ``pred(C, D)`` ("C comes before D") that a decision reports as
    its order (``Decision.order``) and that a sentence's ``{order}`` renders.
``conflict "template" :- body.``
    an inconsistent observation: the sentence names the facts (``{C}``: a variable).
``rule NAME "title": action(param=Var, ...) [target point(Var) | target point] [radius R] [with order]``
    followed by its preconditions, one per ``if`` or ``after`` line, in the order ``hold``
    checks them; ``or`` lines add alternatives to the precondition above; after a condition
    come the sentences that explain it when it holds (and ``with order`` when the decision
    reports the order if it is this alternative that explains it), and an ``else`` line
    gives the sentence ``hold`` reports when the precondition fails. ``after`` marks the
    precondition about what ran last, which a decision's ``because`` explains first.

Conditions are clingo rule bodies: literals over the vocabulary's facts and the defined
conditions, ``not``, comparisons (tuples compare lexicographically), pools
``N = (a; b)`` (one alternative per value) and conditional literals ``h(X) : c(X)``
("for every X with c(X), h(X)"). They are parsed with clingo's own parser into the plain
terms of this module; the compilers (``knowledge.compiler``) check and translate them.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path

from clingo import SymbolType
from clingo import ast as clingo_ast

from knowledge.types import TaskFileError


# --------------------------------------------------------------------------- terms
@dataclass(frozen=True)
class Var:
    name: str

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class Const:
    """A constant: an identifier (``str``) or an integer."""

    value: str | int

    def __str__(self) -> str:
        return str(self.value)


Term = Var | Const


@dataclass(frozen=True)
class Atom:
    pred: str
    args: tuple[Term, ...] = ()

    def __str__(self) -> str:
        return f"{self.pred}({','.join(map(str, self.args))})" if self.args else self.pred


@dataclass(frozen=True)
class Literal:
    atom: Atom
    positive: bool = True

    def __str__(self) -> str:
        return str(self.atom) if self.positive else f"not {self.atom}"


#: comparison operators and their complements
COMPLEMENT = {"<": ">=", ">=": "<", ">": "<=", "<=": ">", "=": "!=", "!=": "="}


@dataclass(frozen=True)
class Comparison:
    """``left op right``; tuples (more than one term a side) compare lexicographically."""

    op: str
    left: tuple[Term, ...]
    right: tuple[Term, ...]

    def __str__(self) -> str:
        def side(terms):
            return str(terms[0]) if len(terms) == 1 else f"({','.join(map(str, terms))})"

        return f"{side(self.left)} {self.op} {side(self.right)}"


@dataclass(frozen=True)
class Conditional:
    """``head : condition``: for every binding of the condition's own variables, head."""

    head: Literal | Comparison
    condition: tuple[Literal | Comparison, ...]

    def __str__(self) -> str:
        return f"{self.head} : {', '.join(map(str, self.condition))}"


Element = Literal | Comparison | Conditional


def variables(element: Element | Atom | Term) -> set[str]:
    """The variable names in ``element``."""
    if isinstance(element, Var):
        return {element.name}
    if isinstance(element, Const):
        return set()
    if isinstance(element, Atom):
        return set().union(*(variables(t) for t in element.args))
    if isinstance(element, Literal):
        return variables(element.atom)
    if isinstance(element, Comparison):
        return set().union(*(variables(t) for t in element.left + element.right))
    return variables(element.head).union(*(variables(c) for c in element.condition))


# ------------------------------------------------------------------------ statements
@dataclass(frozen=True)
class Body:
    elements: tuple[Element, ...]
    line: int

    def __str__(self) -> str:
        return ", ".join(map(str, self.elements))


@dataclass(frozen=True)
class Definition:
    head: Atom
    body: Body
    line: int


@dataclass(frozen=True)
class ConflictRule:
    template: str
    body: Body
    line: int


@dataclass(frozen=True)
class Alternative:
    body: Body
    sentences: tuple[str, ...]
    line: int
    order: bool = False  # the decision reports the order when this alternative explains it


@dataclass(frozen=True)
class Precondition:
    event: bool
    alternatives: tuple[Alternative, ...]
    failed: str
    line: int


@dataclass(frozen=True)
class DecisionSpec:
    action: str
    params: tuple[tuple[str, Term], ...]
    target: tuple[str, Term | None] | None = None
    radius: float | None = None
    order: bool = False


@dataclass(frozen=True)
class Rule:
    name: str
    title: str
    decision: DecisionSpec
    preconditions: tuple[Precondition, ...]
    line: int


@dataclass
class RuleSource:
    path: Path
    definitions: list[Definition] = field(default_factory=list)
    conflicts: list[ConflictRule] = field(default_factory=list)
    rules: list[Rule] = field(default_factory=list)
    order: tuple[str, int] | None = None  # (predicate, line)
    functional: dict[str, int] = field(default_factory=dict)  # predicate -> line

    def fail(self, line: int | None, reason: str) -> TaskFileError:
        return TaskFileError(self.path, line, reason)


PLACEHOLDER = re.compile(r"\{([A-Za-z_][A-Za-z0-9_]*)\}")
_STRING = re.compile(r'"((?:[^"\\]|\\.)*)"')
_RULE_HEAD = re.compile(r"^rule\s+([A-Za-z][A-Za-z0-9_]*)\s+\"((?:[^\"\\]|\\.)*)\"\s*:\s*(.+)$")
_DECISION = re.compile(
    r"^([a-z][a-z0-9_]*)\s*(?:\(([^)]*)\))?"
    r"(?:\s+target\s+([a-z][a-z0-9_]*)(?:\(\s*([A-Za-z_][A-Za-z0-9_]*)\s*\))?)?"
    r"(?:\s+radius\s+([0-9.]+))?"
    r"(\s+with\s+order)?\s*$"
)


def _strip_comment(line: str) -> str:
    in_string = False
    for i, char in enumerate(line):
        if char == '"' and (i == 0 or line[i - 1] != "\\"):
            in_string = not in_string
        elif char == "%" and not in_string:
            return line[:i]
    return line


def parse_rules(path: str | Path) -> RuleSource:
    """Parse a ``rules.kb`` file.

    Raises
    ------
    TaskFileError
        naming the file, the line and what is wrong (syntax only: the compilers check
        predicates, variables and what each reasoner can express).
    """
    path = Path(path)
    source = RuleSource(path)
    lines = [
        _strip_comment(text).rstrip() for text in path.read_text(encoding="utf-8").splitlines()
    ]
    number = 0
    while number < len(lines):
        text, start = lines[number].strip(), number + 1
        number += 1
        if not text:
            continue
        keyword = text.split(None, 1)[0]
        if keyword in ("define", "conflict", "order", "functional"):
            # a statement runs on until a line that ends with a full stop
            while not text.endswith(".") and number < len(lines):
                text += " " + lines[number].strip()
                number += 1
            if not text.endswith("."):
                raise source.fail(start, f"`{keyword}` statement does not end with '.'")
            _statement(source, keyword, text[len(keyword) :].strip()[:-1].strip(), start)
        elif keyword == "rule":
            block = []
            while number < len(lines) and lines[number].strip().split(None, 1)[:1] in (
                ["if"],
                ["after"],
                ["or"],
                ["else"],
            ):
                block.append((number + 1, lines[number].strip()))
                number += 1
            source.rules.append(_rule(source, text, start, block))
        else:
            raise source.fail(
                start,
                f"expected `define`, `functional`, `order`, `conflict` or `rule`, got {keyword!r}",
            )
    names = [rule.name for rule in source.rules]
    for name in names:
        if names.count(name) > 1:
            line = next(r.line for r in source.rules[::-1] if r.name == name)
            raise source.fail(line, f"rule {name} is defined twice")
    return source


def _statement(source: RuleSource, keyword: str, text: str, line: int) -> None:
    if keyword == "functional":
        if not re.fullmatch(r"[a-z][a-z0-9_]*", text):
            raise source.fail(line, f"`functional` names a predicate, got {text!r}")
        source.functional[text] = line
    elif keyword == "order":
        if not re.fullmatch(r"[a-z][a-z0-9_]*", text):
            raise source.fail(line, f"`order` names a predicate, got {text!r}")
        if source.order is not None:
            raise source.fail(line, "`order` is declared twice")
        source.order = (text, line)
    elif keyword == "conflict":
        match = re.match(r'^"((?:[^"\\]|\\.)*)"\s*:-\s*(.+)$', text)
        if match is None:
            raise source.fail(line, 'expected conflict "sentence" :- body.')
        for body in parse_body(source, match.group(2), line):
            source.conflicts.append(ConflictRule(match.group(1), body, line))
    else:
        head_text, _, body_text = text.partition(":-")
        head = _parse_head(source, head_text.strip(), line)
        for body in (
            parse_body(source, body_text.strip(), line) if body_text.strip() else [Body((), line)]
        ):
            source.definitions.append(Definition(head, body, line))


def _rule(source: RuleSource, text: str, line: int, block: list[tuple[int, str]]) -> Rule:
    match = _RULE_HEAD.match(text)
    if match is None:
        raise source.fail(line, 'expected rule NAME "title": action(param=Var, ...)')
    name, title, decision_text = match.groups()
    decision = _decision(source, decision_text.strip(), line)
    preconditions: list[Precondition] = []
    current: dict | None = None

    def close() -> None:
        if current is None:
            return
        if current["failed"] is None:
            raise source.fail(current["line"], 'a precondition needs an `else "sentence"` line')
        preconditions.append(
            Precondition(
                current["event"], tuple(current["alternatives"]), current["failed"], current["line"]
            )
        )

    for number, line_text in block:
        keyword, _, rest = line_text.partition(" ")
        rest = rest.strip()
        if keyword in ("if", "after"):
            close()
            current = {
                "event": keyword == "after",
                "alternatives": [],
                "failed": None,
                "line": number,
            }
            current["alternatives"] += _alternatives(source, rest, number)
        elif keyword == "or":
            if current is None or current["failed"] is not None:
                raise source.fail(number, "`or` must follow a condition of the same precondition")
            current["alternatives"] += _alternatives(source, rest, number)
        else:  # else
            if current is None or current["failed"] is not None:
                raise source.fail(number, "`else` must follow a precondition's conditions")
            sentences = _STRING.findall(rest)
            if len(sentences) != 1 or _STRING.sub("", rest).strip():
                raise source.fail(number, 'expected else "sentence"')
            current["failed"] = sentences[0]
    close()
    if not preconditions:
        raise source.fail(line, f"rule {name} has no preconditions")
    if sum(p.event for p in preconditions) > 1:
        raise source.fail(line, f"rule {name} has more than one `after` precondition")
    return Rule(name, title, decision, tuple(preconditions), line)


def _alternatives(source: RuleSource, text: str, line: int) -> list[Alternative]:
    order = re.search(r"\s+with\s+order\s*$", text) is not None
    text = re.sub(r"\s+with\s+order\s*$", "", text)
    quote = text.find('"')
    body_text = text if quote < 0 else text[:quote]
    sentences = tuple(_STRING.findall(text[quote:])) if quote >= 0 else ()
    if quote >= 0 and _STRING.sub("", text[quote:]).strip():
        raise source.fail(line, "after a condition only sentences in double quotes may follow")
    if not body_text.strip():
        raise source.fail(line, "a condition is missing")
    return [
        Alternative(body, sentences, line, order)
        for body in parse_body(source, body_text.strip(), line)
    ]


def _decision(source: RuleSource, text: str, line: int) -> DecisionSpec:
    match = _DECISION.match(text)
    if match is None:
        raise source.fail(
            line,
            "expected action(param=Var, ...) [target point(Var)] [radius R] [with order], "
            f"got {text!r}",
        )
    action, params_text, target, target_arg, radius, order = match.groups()
    params = []
    for item in (params_text or "").split(","):
        if not item.strip():
            continue
        pm = re.fullmatch(r"\s*([a-z][a-z0-9_]*)\s*=\s*([A-Za-z_][A-Za-z0-9_]*)\s*", item)
        if pm is None:
            raise source.fail(line, f"a decision parameter reads param=Var, got {item.strip()!r}")
        value = pm.group(2)
        params.append((pm.group(1), Var(value) if value[0].isupper() else Const(value)))
    target_spec = None
    if target is not None:
        arg = (
            None
            if target_arg is None
            else (Var(target_arg) if target_arg[0].isupper() else Const(target_arg))
        )
        target_spec = (target, arg)
    return DecisionSpec(
        action, tuple(params), target_spec, None if radius is None else float(radius), bool(order)
    )


# ------------------------------------------------------------- clingo's parser, once
_COMPARISON = {
    clingo_ast.ComparisonOperator.Equal: "=",
    clingo_ast.ComparisonOperator.NotEqual: "!=",
    clingo_ast.ComparisonOperator.LessThan: "<",
    clingo_ast.ComparisonOperator.LessEqual: "<=",
    clingo_ast.ComparisonOperator.GreaterThan: ">",
    clingo_ast.ComparisonOperator.GreaterEqual: ">=",
}


class _Converter:
    """clingo AST -> the plain terms above; anonymous variables get fresh names."""

    def __init__(self, source: RuleSource, line: int) -> None:
        self.source = source
        self.line = line
        self.fresh = itertools.count(1)

    def fail(self, reason: str) -> TaskFileError:
        return self.source.fail(self.line, reason)

    def term(self, node) -> Term | tuple[Term, ...]:
        kind = node.ast_type
        if kind == clingo_ast.ASTType.Variable:
            return Var(f"_{next(self.fresh)}") if node.name == "_" else Var(node.name)
        if kind == clingo_ast.ASTType.SymbolicTerm:
            symbol = node.symbol
            if symbol.type == SymbolType.Number:
                return Const(symbol.number)
            if symbol.type == SymbolType.Function and not symbol.arguments and symbol.name:
                return Const(symbol.name)
            raise self.fail(f"only identifiers, integers and variables are terms, got {symbol}")
        if (
            kind == clingo_ast.ASTType.UnaryOperation
            and node.operator_type == clingo_ast.UnaryOperator.Minus
        ):
            inner = self.term(node.argument)
            if isinstance(inner, Const) and isinstance(inner.value, int):
                return Const(-inner.value)
        if kind == clingo_ast.ASTType.Function:
            if node.name == "" and node.arguments:
                return tuple(self.term(a) for a in node.arguments)
            if not node.arguments and not node.external:
                return Const(node.name)
        raise self.fail(f"unsupported term {node} (no arithmetic or function terms)")

    def scalar(self, node) -> Term:
        value = self.term(node)
        if isinstance(value, tuple):
            raise self.fail(f"a tuple {node} is only allowed in a comparison")
        return value

    def atom(self, node) -> Atom:
        symbol = node.symbol if node.ast_type == clingo_ast.ASTType.SymbolicAtom else node
        if symbol.ast_type == clingo_ast.ASTType.Function and not symbol.external and symbol.name:
            return Atom(symbol.name, tuple(self.scalar(a) for a in symbol.arguments))
        raise self.fail(f"expected an atom such as pred(X, y), got {node}")

    def literal(self, node) -> Literal | Comparison:
        if node.sign == clingo_ast.Sign.DoubleNegation:
            raise self.fail("double negation `not not` is not supported")
        atom = node.atom
        if atom.ast_type == clingo_ast.ASTType.Comparison:
            if node.sign != clingo_ast.Sign.NoSign or len(atom.guards) != 1:
                raise self.fail(f"write a comparison without `not`, one operator: {node}")
            guard = atom.guards[0]
            left, right = self.term(atom.term), self.term(guard.term)
            left = left if isinstance(left, tuple) else (left,)
            right = right if isinstance(right, tuple) else (right,)
            if len(left) != len(right):
                raise self.fail(f"tuples of different length compared: {node}")
            return Comparison(_COMPARISON[guard.comparison], left, right)
        if atom.ast_type == clingo_ast.ASTType.BooleanConstant:
            raise self.fail("#true/#false are not supported in conditions")
        return Literal(self.atom(atom), node.sign == clingo_ast.Sign.NoSign)

    def element(self, node) -> Element:
        if node.ast_type == clingo_ast.ASTType.ConditionalLiteral:
            head = self.literal(node.literal)
            condition = tuple(self.literal(c) for c in node.condition)
            if not condition:
                return head
            return Conditional(head, condition)
        if node.ast_type == clingo_ast.ASTType.Literal:
            return self.literal(node)
        raise self.fail(f"unsupported condition {node} (aggregates are not supported)")


def _clingo_rules(source: RuleSource, text: str, line: int) -> list:
    messages: list[str] = []
    statements: list = []
    try:
        clingo_ast.parse_string(
            text, statements.append, logger=lambda code, msg: messages.append(msg)
        )
    except RuntimeError:
        detail = messages[-1] if messages else "syntax error"
        detail = re.sub(r"^<string>:\d+:(\d+)(-\d+)?:\s*", r"column \1: ", detail.strip())
        raise source.fail(line, detail.replace("\n", " ")) from None
    rules = [s for s in statements if s.ast_type == clingo_ast.ASTType.Rule]
    if len(rules) != 1:
        raise source.fail(line, "expected one condition")
    return rules[0].unpool(other=True, condition=True)


def parse_body(source: RuleSource, text: str, line: int) -> list[Body]:
    """A clingo rule body as one :class:`Body` per alternative its pools describe."""
    bodies = []
    for rule in _clingo_rules(source, f"__h :- {text}.", line):
        converter = _Converter(source, line)
        bodies.append(Body(tuple(converter.element(e) for e in rule.body), line))
    return bodies


def _parse_head(source: RuleSource, text: str, line: int) -> Atom:
    (rule,) = _clingo_rules(source, f"{text}.", line)
    head = rule.head
    if head.ast_type != clingo_ast.ASTType.Literal or head.sign != clingo_ast.Sign.NoSign:
        raise source.fail(line, f"a definition's head is one atom, got {text!r}")
    atom = _Converter(source, line).atom(head.atom)
    if not re.fullmatch(r"[a-z][a-z0-9_]*", atom.pred):
        raise source.fail(line, f"defined names are lower-case identifiers, got {atom.pred!r}")
    return atom


def placeholders(template: str) -> list[str]:
    """The ``{Name}`` placeholders of a sentence template."""
    return PLACEHOLDER.findall(template)
