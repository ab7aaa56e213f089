"""What the OWL compiler emits to keep Pellet's work small: equalities applied as
substitutions, complements stated only for the values the rules bind."""

from __future__ import annotations

import re

import numpy as np
import pytest

from knowledge.compiler.owl import A, B, Ind, _Compiler, encode
from knowledge.owl import facts
from knowledge.rules import Const, Var
from knowledge.tasks import get_task

TASKS = ("peg_and_ring", "ring_transfer")
#: ``equal`` of a variable and an identifier, in a rule body
EQUAL_IDENTIFIER = re.compile(r'(?<![A-Za-z])equal\((\?\w+, "[^"]*"|"[^"]*", \?\w+)\)')


@pytest.mark.parametrize("name", TASKS)
def test_no_rule_tests_a_variable_against_an_identifier(name):
    """Such a test is a constant in the atom that binds the variable (Pellet matches atoms
    in its Rete network, builtins one binding at a time afterwards)."""
    rules = encode(get_task(name).model).rules
    found = [text for _, text in rules if EQUAL_IDENTIFIER.search(text.split(" -> ")[0])]
    assert found == []


def test_unify_substitutes_identifiers_and_drops_contradictions():
    c = _Compiler(get_task("ring_transfer").model)
    n, m, o, p = Var("N"), Var("M"), Ind("o"), Ind("p")
    body = (A("rings__key", (o, n)), B("=", n, Const("red")), A("arms__key", (p, m)))
    new_body, heads = c.unify(body, (A("arms__key", (p, n)),))
    assert new_body == (A("rings__key", (o, Const("red"))), A("arms__key", (p, m)))
    assert heads == (A("arms__key", (p, Const("red"))),)
    clash = (A("rings__key", (o, n)), B("=", n, Const("red")), B("=", n, Const("blue")))
    assert c.unify(clash, ()) is None


@pytest.mark.parametrize(("name", "size"), [("peg_and_ring", 3), ("ring_transfer", 4)])
def test_complements_range_over_the_values_the_rules_bind(name, size):
    """Each complement is stated for exactly the combinations of its domain the fact does
    not hold for; a domain the rules bind to a list's keys is those keys, not every
    identifier of the observation."""
    task = get_task(name)
    encoding = encode(task.model)
    v = task.model.vocabulary
    manifest = encoding.manifest
    narrowed = 0
    for observation in task.module("space").sample(np.random.default_rng(5), size, 20):
        translation = facts.translate(task.model, encoding, observation)
        stated: dict[str, set] = {}  # complement -> the values stated at its value position
        for fact in translation.facts:
            if fact[0] == "data" and fact[2].startswith("co__"):
                stated.setdefault(fact[2], set()).add(fact[3])
        universe = set(v.universe(observation)) | manifest.constants
        for (relation, _), bound in manifest.domains.items():
            if ("any",) in bound:
                continue
            allowed = {value for kind, value in bound if kind == "value"}
            for kind, part in bound:
                if kind == "keys":
                    items = getattr(observation, part) or ()
                    allowed |= {getattr(item, v.parts[part].key) for item in items}
            assert stated.get(relation, set()) <= allowed, relation
            narrowed += len(allowed) < len(universe)
    assert narrowed > 0
