"""The warm route: Pellet's OWLAPI reasoner in this process's JVM (JPype).

The task ontology is loaded once into an OWLAPI manager with a buffering Pellet
reasoner. A decision replaces the previous observation's axioms by its own (only
the difference crosses into Java), lets Pellet apply the SWRL rules (``flush``)
and reads the inferred values. Only the translation's facts cross into Java, as
OWLAPI objects built by the data factory; the axioms are cached by fact. A decision's
deadline is Pellet's own timeout (``PelletSession._stop_at``).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

from knowledge.owl.facts import Fact
from knowledge.owl.jvm import PELLET_FACTORY, start_jvm
from knowledge.types import DecisionTimeout, seconds_left

logger = logging.getLogger(__name__)
T = TypeVar("T")


class PelletSession:
    """One ontology and its Pellet reasoner inside the process-wide JVM.

    Not thread-safe: the backend serialises calls.

    Parameters
    ----------
    path : Path
        the task ontology (RDF/XML).
    namespace : str
        its IRI followed by ``#``: the prefix of every entity and individual.
    """

    def __init__(self, path: Path, namespace: str):
        jpype = start_jvm()
        self._jpype = jpype
        self._j_file = jpype.JClass("java.io.File")
        self._j_iri = jpype.JClass("org.semanticweb.owlapi.model.IRI")
        self._j_hashset = jpype.JClass("java.util.HashSet")
        aterms = jpype.JClass("org.mindswap.pellet.utils.ATermUtils")
        self._term = aterms.makeTermAppl
        self._is_primitive = aterms.isPrimitive
        self._j_factory = jpype.JClass(PELLET_FACTORY).getInstance()
        self.namespace = namespace
        manager_class = jpype.JClass("org.semanticweb.owlapi.apibinding.OWLManager")
        # What Pellet raises when its main timer's timeout passes (the OWLAPI wraps its own).
        self._timeout_errors = (
            jpype.JClass("org.semanticweb.owlapi.reasoner.TimeOutException"),
            jpype.JClass("org.mindswap.pellet.exceptions.TimeoutException"),
        )
        self._manager = manager_class.createOWLOntologyManager()
        self._data = self._manager.getOWLDataFactory()
        self.path = Path(path)
        self.ontology = self._manager.loadOntologyFromOntologyDocument(self._j_file(str(path)))
        self._task_axioms = int(self.ontology.getAxiomCount())
        self._entities: dict[tuple[str, str], object] = {}
        self._literals: dict[tuple[type, object], object] = {}
        self._axioms: dict[Fact, object] = {}
        self._stated: dict[Fact, None] = {}
        self._reasoner = None
        self._new_reasoner()

    # -- lifecycle -------------------------------------------------------------
    def _new_reasoner(self) -> None:
        if self._reasoner is not None:
            self._reasoner.dispose()
        self._reasoner = self._j_factory.createReasoner(self.ontology)

    def reset(self) -> None:
        """A fresh reasoner over the ontology (after a timeout left the old one halfway)."""
        self._new_reasoner()

    def close(self) -> None:
        if self._reasoner is not None:
            self._reasoner.dispose()
            self._reasoner = None

    def classification_ms(self) -> float:
        """Wall time of a fresh Pellet reasoner classifying the task ontology (ms)."""
        self.clear()
        inference = self._jpype.JClass("org.semanticweb.owlapi.reasoner.InferenceType")
        start = time.perf_counter()
        reasoner = self._j_factory.createNonBufferingReasoner(self.ontology)
        try:
            reasoner.precomputeInferences(inference.CLASS_HIERARCHY)
            return (time.perf_counter() - start) * 1000.0
        finally:
            reasoner.dispose()

    def timers(self) -> dict[str, tuple[float, int]]:
        """Pellet's own timers of this reasoner since it was made: name -> (total ms, calls).

        ``complete`` is the tableau completion of consistency checks, ``rule-reteRun`` one
        pass of the SWRL rules' Rete network (one per round of rule applications).
        """
        return {
            str(t.getName()): (float(t.getTotal()), int(t.getCount()))
            for t in self._reasoner.getKB().timers.getTimers()
        }

    def axiom_count(self) -> int:
        """Axioms of the task model as loaded (without any observation's facts)."""
        return self._task_axioms

    # -- one decision ----------------------------------------------------------
    def run(
        self,
        facts: Iterable[Fact],
        read: Callable[[PelletModel], T],
        deadline: float | None = None,
    ) -> T:
        """State exactly ``facts`` as the ABox, reason, and return ``read(model)``.

        The previous decision's axioms that are not among ``facts`` are removed and
        the missing ones added (consecutive observations share most facts, and every
        OWLAPI change costs Pellet work); afterwards the ontology holds the task model
        plus these facts and nothing else, whatever the previous decision stated.

        Raises
        ------
        DecisionTimeout
            when Pellet stopped at ``deadline`` (a ``time.monotonic()`` instant); its
            reasoner is then rebuilt.
        """
        wanted = dict.fromkeys(facts)
        stale = self._j_hashset()
        for fact in self._stated.keys() - wanted.keys():
            stale.add(self._axiom(fact))
        fresh = self._j_hashset()
        for fact in wanted.keys() - self._stated.keys():
            fresh.add(self._axiom(fact))
        try:
            self._manager.removeAxioms(self.ontology, stale)
            self._manager.addAxioms(self.ontology, fresh)
        except Exception:
            # whatever got in, take every fact we ever stated out again
            every = self._j_hashset(stale)
            every.addAll(fresh)
            for fact in self._stated:
                every.add(self._axiom(fact))
            self._manager.removeAxioms(self.ontology, every)
            self._stated = {}
            raise
        self._stated = wanted
        try:
            self._stop_at(deadline)
            self._reasoner.flush()
            return read(PelletModel(self))
        except self._timeout_errors as exc:
            # Pellet stopped halfway: the next decision starts from a fresh reasoner.
            self.reset()
            raise DecisionTimeout("Pellet stopped at the decision's deadline") from exc

    def _stop_at(self, deadline: float | None) -> None:
        """Have Pellet stop by itself at ``deadline`` (``time.monotonic()``; None: never).

        Pellet checks its main timer's timeout at each step of the tableau and of the
        rules (``Timer.check``), so the timer, restarted now with the time left as its
        timeout (whole ms), ends the reasoning from within. A ``threading.Timer`` calling
        the reasoner's ``interrupt()`` stops Pellet about as promptly (measured, 24 rings
        on a loaded machine: 0.6-1.4 s after the call for deadlines of 0.05-0.5 s either
        way, as Pellet checks only between its steps), but it costs a thread per
        decision, and an interrupt that fires just after the reasoning ended stays
        pending on the reasoner and would stop the next decision; the timeout is set
        anew for every decision.

        Raises
        ------
        DecisionTimeout
            when the deadline has passed already (Pellet does not start).
        """
        timer = self._reasoner.getKB().timers.mainTimer
        left = seconds_left(deadline)
        if left is None:
            timer.setTimeout(0)  # Timer.NO_TIMEOUT
            return
        timer.restart()
        timer.setTimeout(max(1, math.ceil(1e3 * left)))

    def clear(self) -> None:
        """Remove the last decision's facts: the ontology is the bare task model again."""
        self.run((), lambda model: None)

    # -- building OWLAPI objects -------------------------------------------------
    def entity(self, kind: str, name: str):
        key = (kind, name)
        entity = self._entities.get(key)
        if entity is None:
            iri = self._j_iri.create(self.namespace + name)
            make = {
                "class": self._data.getOWLClass,
                "object": self._data.getOWLObjectProperty,
                "data": self._data.getOWLDataProperty,
                "individual": self._data.getOWLNamedIndividual,
            }[kind]
            entity = make(iri)
            self._entities[key] = entity
        return entity

    def _literal(self, value: bool | int | str):
        key = (type(value), value)
        literal = self._literals.get(key)
        if literal is None:
            if isinstance(value, bool):
                literal = self._data.getOWLLiteral(self._jpype.JBoolean(value))
            elif isinstance(value, int):
                literal = self._data.getOWLLiteral(self._jpype.JInt(value))
            else:
                literal = self._data.getOWLLiteral(self._jpype.JString(value))
            self._literals[key] = literal
        return literal

    def _axiom(self, fact: Fact):
        axiom = self._axioms.get(fact)
        if axiom is None:
            kind, subject, *rest = fact
            individual = self.entity("individual", subject)
            if kind == "type":
                axiom = self._data.getOWLClassAssertionAxiom(
                    self.entity("class", rest[0]), individual
                )
            elif kind == "object":
                axiom = self._data.getOWLObjectPropertyAssertionAxiom(
                    self.entity("object", rest[0]), individual, self.entity("individual", rest[1])
                )
            else:
                axiom = self._data.getOWLDataPropertyAssertionAxiom(
                    self.entity("data", rest[0]), individual, self._literal(rest[1])
                )
            self._axioms[fact] = axiom
        return axiom


def _local_name(entity) -> str:
    return str(entity.getIRI().toString()).rsplit("#", 1)[-1]


def _python_value(literal) -> bool | int | float | str:
    if literal.isBoolean():
        return bool(literal.parseBoolean())
    if literal.isInteger():
        return int(literal.parseInteger())
    text = str(literal.getLiteral())
    datatype = str(literal.getDatatype().getIRI().toString())
    if datatype.endswith(("#decimal", "#double", "#float")):
        return float(text)
    return text


class PelletModel:
    """What Pellet inferred for the facts of one :meth:`PelletSession.run`."""

    def __init__(self, session: PelletSession):
        self._session = session
        self._reasoner = session._reasoner

    def is_consistent(self) -> bool:
        return bool(self._reasoner.isConsistent())

    def types(self, individual: str) -> set[str]:
        """The named classes in the individual's label of Pellet's completion graph.

        ``PelletReasoner.getTypes`` answers from the realization computed before the
        previous decision's axioms were removed, so it would leak that decision's
        classes; the completion graph is rebuilt by every consistency check. The task
        ontology has no disjunctions, so the label holds exactly the entailed classes.
        """
        session = self._session
        node = (
            self._reasoner.getKB()
            .getABox()
            .getIndividual(session._term(session.namespace + individual))
        )
        if node is None:
            return set()
        return {
            str(t.getName()).rsplit("#", 1)[-1] for t in node.getTypes() if session._is_primitive(t)
        }

    def objects(self, individual: str, prop: str) -> set[str]:
        found = self._reasoner.getObjectPropertyValues(
            self._session.entity("individual", individual), self._session.entity("object", prop)
        )
        return {_local_name(i) for i in found.getFlattened()}

    def values(self, individual: str, prop: str) -> list:
        found = self._reasoner.getDataPropertyValues(
            self._session.entity("individual", individual), self._session.entity("data", prop)
        )
        return sorted(_python_value(v) for v in found)
