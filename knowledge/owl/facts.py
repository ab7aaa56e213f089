"""An observation as OWL individuals and property values, and the derived ones read back.

Both modes of the OWL backend state exactly these facts (``cold`` as owlready2
individuals, ``warm`` as OWLAPI axioms). Python only *translates*: every conclusion
(order, next object, decision, conflicts) is derived by the task's SWRL rules. What the
translation states besides the observed values, all read off the observation without
reasoning about it, is what the compiler's manifest (``knowledge.compiler.owl``) asks
for:

- the objects of the lists the rules look into, as individuals with their key and their
  index in the list, and a balanced tree over each list the rules quantify over;
- explicit complements of observed facts over the observation's finite vocabulary
  (``co__on_peg__1: blue`` -- ring blue is not on its peg; ``co__last``: no last action;
  ``co__member_rings: pink`` -- no ring is pink), which SWRL cannot conclude from absence;
- measures (squared xy distances in integer mm^2), and the internal facts the
  vocabulary's own constraints read.

Individual names never contain observation text: identifiers only appear as string
literals, so none can become part of an IRI or of a rule.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Protocol

from knowledge.compiler.model import Derived, TaskModel
from knowledge.compiler.owl import TREE_FANOUT, Encoding, co_fact_name
from knowledge.types import Observation

STATE = "obs_state"

#: ("type", individual, class) | ("object", subject, property, individual)
#: | ("data", subject, property, str | int)
Fact = tuple


@dataclass
class Translation:
    """The facts of one observation, and which object each individual is."""

    facts: list[Fact] = field(default_factory=list)
    #: individual -> (list part, key)
    objects: dict[str, tuple[str, str]] = field(default_factory=dict)

    def type(self, individual: str, cls: str) -> None:
        self.facts.append(("type", individual, cls))

    def link(self, subject: str, prop: str, target: str) -> None:
        self.facts.append(("object", subject, prop, target))

    def value(self, subject: str, prop: str, value: str | int) -> None:
        self.facts.append(("data", subject, prop, value))

    def individuals(self, part: str, key) -> list[str]:
        return [i for i, (p, k) in self.objects.items() if p == part and k == key]


def translate(model: TaskModel, encoding: Encoding, observation: Observation) -> Translation:
    """The individuals and property values stating ``observation`` (see the module docstring)."""
    v, manifest, relations = model.vocabulary, encoding.manifest, encoding.relations
    t = Translation()
    t.type(STATE, "State")
    universe = sorted(set(v.universe(observation)) | manifest.constants)
    by_part: dict[str, list[str]] = {}
    for name in sorted(manifest.items | manifest.trees):
        part = v.parts[name]
        names = by_part[name] = []
        for i, item in enumerate(getattr(observation, name) or ()):
            individual = f"obs_{name}_{i}"
            key = getattr(item, part.key)
            names.append(individual)
            t.objects[individual] = (name, key)
            t.type(individual, part.cls or name)
            t.value(individual, f"{name}__key", key)
            t.value(individual, f"{name}__index", i)
        if name in manifest.trees:
            _tree(t, name, names)
    for name, part in v.parts.items():
        if part.kind != "refs" or not _uses_list(encoding, name):
            continue
        for i, ref in enumerate(getattr(observation, name) or ()):
            individual = f"obs_{name}_{i}"
            t.type(individual, f"{''.join(w.capitalize() for w in name.split('_'))}Item")
            t.value(individual, f"{name}__index", i)
            t.value(individual, f"{name}__value", ref)
    facts = {pred: list(v._facts_of(v.predicates[pred], observation)) for pred in v.predicates}
    for pred in sorted(manifest.facts):
        p = v.predicates[pred]
        if p.origin == "list":
            continue  # the list's items carry index and value
        if p.origin == "tuple":
            names = dict(v.parts[p.part].tuples)[pred]
            for args in facts[pred]:
                for field_name, value in zip(names, args, strict=True):
                    t.value(STATE, f"{pred}__{field_name}", value)
            continue
        for args in facts[pred]:
            _state(t, relations[pred], pred, args)
    for pred, mask in sorted(manifest.complements):
        p = v.predicates[pred]
        name = co_fact_name(pred, mask)
        relation = relations[name]
        positions = [i for i, m in enumerate(mask) if m]
        actual = {tuple(args[i] for i in positions) for args in facts[pred]}
        domains = []
        for n, i in enumerate(positions):
            if relation.kind == "item" and n == 0:
                domains.append(
                    sorted({k for _, k in (t.objects[x] for x in by_part[relation.part])})
                )
            else:
                domains.append(list(p.values[i]) if p.values[i] is not None else universe)
        for combo in itertools.product(*domains):
            if combo not in actual:
                _state(t, relation, name, combo)
    for pred, field_name in sorted(manifest.field_complements):
        p = v.predicates[pred]
        index = dict(v.parts[p.part].tuples)[pred].index(field_name)
        domain = list(p.values[index]) if p.values[index] is not None else universe
        actual = {args[index] for args in facts[pred]}
        for value in domain:
            if value not in actual:
                t.value(STATE, f"co__{pred}__{field_name}", value)
    for pred in sorted(manifest.absent):
        if not facts[pred]:
            t.type(STATE, f"co__{pred}")
    _structure(t, model, manifest.structure, observation, universe)
    return t


def _uses_list(encoding: Encoding, part: str) -> bool:
    return any(r.kind == "list" and r.part == part for r in encoding.relations.values()) or any(
        s in encoding.manifest.structure for s in (f"values:{part}",)
    )


def _state(t: Translation, relation, name: str, args: tuple) -> None:
    if relation.kind == "item":
        for individual in t.individuals(relation.part, args[0]):
            t.value(individual, name, args[1])
    elif relation.arity == 0:
        t.type(STATE, name)
    else:
        t.value(STATE, name, args[0])


def _tree(t: Translation, part: str, leaves: list[str]) -> None:
    """A balanced tree over ``leaves`` (``TREE_FANOUT`` children a node); its root is
    linked from the state, an empty list is a class of the state."""
    if not leaves:
        t.type(STATE, f"_empty_{part}")
        return
    level, depth = leaves, 0
    while len(level) > 1:
        parents = []
        for j in range(0, len(level), TREE_FANOUT):
            children = level[j : j + TREE_FANOUT]
            node = f"obs_{part}_node_{depth}_{j // TREE_FANOUT}"
            t.type(node, f"_TreeNode{len(children)}")
            for i, child in enumerate(children, start=1):
                t.link(node, f"_child{i}", child)
            parents.append(node)
        level, depth = parents, depth + 1
    t.link(STATE, f"_root_{part}", level[0])


def _structure(
    t: Translation, model: TaskModel, wanted: Iterable[str], obs: Observation, universe: list[str]
) -> None:
    """The internal facts of the vocabulary's constraints (see ``compiler.owl._constraint``)."""
    v = model.vocabulary
    for entry in sorted(wanted):
        kind, part_name, *rest = entry.split(":")
        part = v.parts[part_name]
        value = getattr(obs, part_name)
        if kind == "member":
            for item in value or ():
                t.value(STATE, f"_member_{part_name}", getattr(item, part.key))
        elif kind == "co_member":
            keys = {getattr(item, part.key) for item in value or ()}
            for other in universe:
                if other not in keys:
                    t.value(STATE, f"co___member_{part_name}", other)
        elif kind == "val":
            (field_name,) = rest
            name = f"_val_{part_name}_{field_name}"
            if part.kind == "record":
                ref = None if value is None else getattr(value, field_name)
                if ref is not None:
                    t.value(STATE, name, ref)
                continue
            for i, item in enumerate(value or ()):
                refs = getattr(item, field_name)
                for ref in (refs,) if isinstance(refs, str) else refs or ():
                    t.value(f"obs_{part_name}_{i}", name, ref)
        elif kind == "given":
            if value is not None:
                t.type(STATE, f"_given_{part_name}")
        elif kind == "co_listed":
            listed = set(value or ())
            for other in universe:
                if other not in listed:
                    t.value(STATE, f"co___listed_{part_name}", other)
        elif kind == "again":  # a reference an item's list names more than once
            (field_name,) = rest
            for i, _, ref in v.listed_again(obs, part_name, field_name):
                t.value(f"obs_{part_name}_{i}", f"_again_{part_name}_{field_name}", ref)
        elif kind == "co_has":
            (field_name,) = rest
            for item in value or ():
                if not getattr(item, field_name):
                    t.value(STATE, f"co___has_{part_name}_{field_name}", getattr(item, part.key))


# --------------------------------------------------------------------------- readback
class Model(Protocol):
    """What a reasoned model answers about one observation's individuals."""

    def types(self, individual: str) -> set[str]: ...

    def values(self, individual: str, prop: str) -> list: ...


def derived(encoding: Encoding, translation: Translation, model: Model) -> Derived:
    """The reasoner's conclusions (the encoding's outputs) as :class:`Derived`."""
    result = Derived()
    state_types = model.types(STATE)
    for name, (field_name, key) in encoding.outputs.items():
        relation = encoding.relations[name]
        if relation.kind == "item":
            tuples = {
                (k, value)
                for individual, (part, k) in translation.objects.items()
                if part == relation.part
                for value in model.values(individual, name)
            }
        elif relation.kind == "split":
            columns = [model.values(STATE, f"{name}__{i}") for i in range(relation.arity)]
            tuples = set(itertools.product(*columns)) if name in state_types else set()
        elif relation.arity == 0:
            tuples = {()} if name in state_types else set()
        else:
            tuples = {(value,) for value in model.values(STATE, name)}
        if not tuples:
            continue
        if field_name == "hold":
            result.hold = True
        elif field_name == "order":
            result.order |= tuples
        else:
            getattr(result, field_name).setdefault(key, set()).update(tuples)
    return result
