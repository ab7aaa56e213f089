"""Reading the inferred decision back from a reasoned model (either mode).

A *model* answers three questions about the individuals of one reasoned
observation: ``types(individual)``, ``objects(individual, property)`` and
``values(individual, property)``. This module turns the answers into the
conflict list or the :class:`~knowledge.types.Decision`; it decides nothing.
"""

from __future__ import annotations

from typing import Protocol

from knowledge.owl.facts import NEXT_ACTION, STATE, Translation
from knowledge.owl.vocabulary import (
    ACTION_CLASSES,
    BRANCHES,
    CONFLICTS,
    FAILED_PRECONDITIONS,
    RULE_NAMES,
    RULES,
)
from knowledge.types import Decision, Observation


class Model(Protocol):
    def types(self, individual: str) -> set[str]: ...

    def objects(self, individual: str, prop: str) -> set[str]: ...

    def values(self, individual: str, prop: str) -> list: ...


class OntologyError(RuntimeError):
    """The reasoner's conclusions break an invariant of the task model (a bug in the model)."""


_ACTION_OF_CLASS = {cls: action for action, cls in ACTION_CLASSES.items()}


def conflicts(model: Model) -> tuple[str, ...]:
    """The derived conflicts in words, deduplicated and sorted."""
    texts = set()
    for kind in model.objects(STATE, "hasConflict"):
        prop, template = CONFLICTS[kind]
        texts.update(template.format(color=color) for color in model.values(STATE, prop))
    return tuple(sorted(texts))


def _one(found: set[str], what: str) -> str | None:
    if len(found) > 1:
        raise OntologyError(f"the task ontology derived several {what}: {sorted(found)}")
    return next(iter(found), None)


def ring_order(model: Model, translation: Translation) -> tuple[str, ...]:
    """The R1 order: rings sorted by how many rings ``precedes`` them."""
    predecessors = dict.fromkeys(translation.rings, 0)
    for ring in translation.rings:
        for later in model.objects(ring, "precedes"):
            predecessors[later] += 1
    ranked = sorted(translation.rings, key=lambda ring: predecessors[ring])
    return tuple(translation.rings[ring] for ring in ranked)


def decision(
    model: Model, translation: Translation, observation: Observation, backend: str
) -> Decision:
    """The decided action of a consistent observation (``elapsed_ms`` left at 0)."""
    branch = _one(model.objects(NEXT_ACTION, "firedBranch"), "rule branches")
    if branch is None:
        raise OntologyError("no rule branch was derived for the observation")
    rule_individual, templates = BRANCHES[branch]
    classes = model.types(NEXT_ACTION) & set(_ACTION_OF_CLASS)
    action_class = _one(classes, "action classes")
    if action_class is None:
        raise OntologyError(f"rule branch {branch} derived no action class")
    rule = RULE_NAMES[rule_individual]

    ring_individual = _one(model.objects(NEXT_ACTION, "actsOnRing"), "rings")
    peg_individual = _one(model.objects(NEXT_ACTION, "hasTargetPeg"), "pegs")
    target_individual = _one(model.objects(NEXT_ACTION, "hasTarget"), "targets")
    radii = model.values(NEXT_ACTION, "hasObstacleRadius")
    ring = translation.rings.get(ring_individual) if ring_individual else None
    order = ring_order(model, translation) if rule == "R2" else None

    if rule == "hold":
        unplaced = ", ".join(translation.rings[r] for r in model.objects(STATE, "hasNextRing"))
        because = _failed_preconditions(model, unplaced)
    else:
        last = observation.last_action
        fields = {
            "ring": ring or "",
            "last_ring": (last.ring if last is not None else None) or "",
            "order": ", ".join(order or ()),
        }
        because = tuple(t.format(**fields) for t in templates)
    return Decision(
        action=_ACTION_OF_CLASS[action_class],
        ring=ring,
        peg=translation.pegs.get(peg_individual) if peg_individual else None,
        target=translation.points[target_individual] if target_individual else None,
        obstacle_radius=radii[0] if radii else None,
        rule=rule,
        because=because,
        backend=backend,
        order=order,
    )


def _failed_preconditions(model: Model, unplaced: str) -> tuple[str, ...]:
    """For hold: rule by rule, the first precondition that failed."""
    by_rule: dict[str, str] = {}
    for reason in model.objects(STATE, "hasFailedPrecondition"):
        rule_individual, text = FAILED_PRECONDITIONS[reason]
        if rule_individual in by_rule:
            raise OntologyError(f"rule {rule_individual} has two first failed preconditions")
        by_rule[rule_individual] = text
    return tuple(
        f"{RULE_NAMES[r]}: {by_rule[r].format(unplaced=unplaced)}" for r in RULES if r in by_rule
    )
