"""The cold route: owlready2's own ``sync_reasoner_pellet``, a JVM per decision.

This is the paper's setup. Every decision loads the task ontology into a fresh
owlready2 ``World`` (so nothing is shared between decisions), creates the
observation's individuals with owlready2, runs Pellet with property-value
inference and reads the inferred classes and values back from the World.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from knowledge.owl.facts import Fact
from knowledge.owl.jvm import configure_owlready


class InconsistentOntology(RuntimeError):
    """Pellet found the ontology with the observation's individuals inconsistent."""


class OwlreadyModel:
    """The reasoned World of one decision (see :mod:`knowledge.owl.readback`)."""

    def __init__(self, world, ontology, namespace: str):
        self._world = world
        self._onto = ontology
        self._namespace = namespace

    def _individual(self, name: str):
        individual = self._world[self._namespace + name]
        if individual is None:
            raise KeyError(f"no individual {name} in the reasoned world")
        return individual

    def types(self, individual: str) -> set[str]:
        return {c.name for c in self._individual(individual).INDIRECT_is_a if hasattr(c, "name")}

    def _values(self, individual: str, prop: str) -> list:
        python_name = self._world[self._namespace + prop].python_name
        found = getattr(self._individual(individual), python_name)
        if isinstance(found, list):
            return list(found)
        return [] if found is None else [found]

    def objects(self, individual: str, prop: str) -> set[str]:
        return {value.name for value in self._values(individual, prop)}

    def values(self, individual: str, prop: str) -> list:
        return sorted(self._values(individual, prop))


def reason(facts: Iterable[Fact], path: Path, namespace: str) -> OwlreadyModel:
    """State ``facts`` in a fresh World over the task ontology and run Pellet on it.

    Raises
    ------
    InconsistentOntology
        when Pellet reports the ABox inconsistent.
    """
    import owlready2

    configure_owlready()
    world = owlready2.World()
    onto = world.get_ontology(Path(path).resolve().as_uri()).load()
    with onto:
        individuals: dict[str, object] = {}
        deferred = []
        for fact in facts:
            if fact[0] == "type":
                _, name, cls = fact
                if name in individuals:
                    individuals[name].is_a.append(onto[cls])
                else:
                    individuals[name] = onto[cls](name, namespace=onto)
            else:
                deferred.append(fact)
        for kind, subject, prop, value in deferred:
            target = (individuals.get(value) or onto[value]) if kind == "object" else value
            prop_entity = onto[prop]
            owner = individuals[subject]
            if owlready2.FunctionalProperty in prop_entity.is_a:
                setattr(owner, prop_entity.python_name, target)
            else:
                getattr(owner, prop_entity.python_name).append(target)
        try:
            owlready2.sync_reasoner_pellet(
                world, infer_property_values=True, infer_data_property_values=True, debug=0
            )
        except owlready2.OwlReadyInconsistentOntologyError as exc:
            raise InconsistentOntology(str(exc)) from exc
    return OwlreadyModel(world, onto, namespace)
