"""A session's trace as RDF (Turtle): the episode as individuals of the task ontology.

Each answered observation becomes a ``task:State`` with the scene it observed
(end-effector, gripper, rings, pegs, sequence, last action) and, as its
``task:hasNextAction``, the action decided, typed with the action classes of
``knowledge/model/peg_and_ring.owl`` and linked to the rule individual that
chose it. Positions are ``task:Position`` individuals in integer millimetres,
as in the ontology. What the ontology has no terms for (the episode, the step
order, timing) uses the small ``svc:`` vocabulary below. The export loads next
to the ontology and answers SPARQL such as "which rule chose each action".
"""

from __future__ import annotations

from collections.abc import Iterable

from rdflib import RDF, RDFS, XSD, Graph, Literal, Namespace, URIRef

from knowledge.owl.vocabulary import ACTION_CLASSES, NAMESPACE, RULE_NAMES
from knowledge.types import to_millimetres
from service.store import SessionRecord, TraceEntry

TURTLE_MEDIA_TYPE = "text/turtle"

#: The task ontology's namespace.
TASK = Namespace(NAMESPACE)
#: Terms of the service's own: an episode, its steps in order, timing.
SERVICE = Namespace("http://surgkb.org/ontology/service#")

_RULE_INDIVIDUALS = {rule: individual for individual, rule in RULE_NAMES.items()}


def trace_to_turtle(session: SessionRecord, entries: Iterable[TraceEntry]) -> str:
    """The Turtle document of ``session`` and its trace ``entries`` (in order)."""
    return trace_graph(session, entries).serialize(format="turtle")


def trace_graph(session: SessionRecord, entries: Iterable[TraceEntry]) -> Graph:
    """The RDF graph of ``session``'s episode."""
    local = Namespace(f"urn:surgkb:session:{session.id}/")
    graph = Graph()
    graph.bind("task", TASK)
    graph.bind("svc", SERVICE)
    graph.bind("ep", local)
    episode = local.episode
    graph.add((episode, RDF.type, SERVICE.Episode))
    graph.add((episode, SERVICE.backend, Literal(session.backend)))
    graph.add((episode, SERVICE.createdAt, Literal(session.created_at, datatype=XSD.dateTime)))
    for k, color in enumerate(session.ring_order or ()):
        item = local[f"order_{k}"]
        graph.add((episode, SERVICE.hasRingOrderItem, item))
        graph.add((item, RDF.type, TASK.SequenceItem))
        graph.add((item, TASK.hasColorID, Literal(color)))
        graph.add((item, TASK.hasListIndex, Literal(k)))
    previous: URIRef | None = None
    for entry in entries:
        state = local[f"state_{entry.position}"]
        graph.add((episode, SERVICE.hasState, state))
        graph.add((state, SERVICE.position, Literal(entry.position)))
        graph.add((state, SERVICE.recordedAt, Literal(entry.recorded_at, datatype=XSD.dateTime)))
        if previous is not None:
            graph.add((previous, SERVICE.nextState, state))
        previous = state
        _add_state(graph, local, state, entry)
    return graph


def _add_state(graph: Graph, local: Namespace, state: URIRef, entry: TraceEntry) -> None:
    observation, n = entry.observation, entry.position
    graph.add((state, RDF.type, TASK.State))
    end_effector, gripper = local[f"end_effector_{n}"], local[f"gripper_{n}"]
    graph.add((state, TASK.hasEndEffector, end_effector))
    graph.add((end_effector, RDF.type, TASK.EndEffector))
    graph.add((end_effector, TASK.isAtStart, Literal(observation["robot"]["ee_at_start"])))
    graph.add((state, TASK.hasGripper, gripper))
    graph.add((gripper, RDF.type, TASK.Gripper))
    graph.add((gripper, TASK.hasGripperState, TASK[observation["robot"]["gripper"]]))
    for ring in observation["rings"]:
        node = _ring(local, ring["color"], n)
        graph.add((state, TASK.hasRing, node))
        graph.add((node, RDF.type, TASK.Ring))
        graph.add((node, TASK.hasColorID, Literal(ring["color"])))
        graph.add((node, TASK.isOnPeg, Literal(ring["on_peg"])))
        _add_position(graph, node, TASK.hasPosition, URIRef(f"{node}_position"), ring["position"])
        _add_position(graph, node, TASK.hasGraspPoint, URIRef(f"{node}_grasp"), ring["grasp_point"])
    for peg in observation["pegs"]:
        node = _peg(local, peg["color"], n)
        graph.add((state, TASK.hasPeg, node))
        graph.add((node, RDF.type, TASK.Peg))
        graph.add((node, TASK.hasColorID, Literal(peg["color"])))
        _add_position(graph, node, TASK.hasPosition, URIRef(f"{node}_position"), peg["position"])
    for k, color in enumerate(observation.get("sequence") or ()):
        item = local[f"sequence_{n}_{k}"]
        graph.add((state, TASK.hasSequenceItem, item))
        graph.add((item, RDF.type, TASK.SequenceItem))
        graph.add((item, TASK.hasColorID, Literal(color)))
        graph.add((item, TASK.hasListIndex, Literal(k)))
    if observation.get("tracking") is not None:
        graph.add((state, TASK.isTracking, Literal(observation["tracking"])))
    last = observation.get("last_action")
    if last is not None:
        node = local[f"last_action_{n}"]
        graph.add((state, TASK.hasLastAction, node))
        graph.add((node, RDF.type, TASK[ACTION_CLASSES[last["name"]]]))
        graph.add((node, TASK.hasExecutionStatus, TASK[last["status"]]))
        if last.get("ring") is not None:
            graph.add((node, TASK.actsOnRing, _ring(local, last["ring"], n)))
    _add_decision(graph, local, state, entry)


def _add_decision(graph: Graph, local: Namespace, state: URIRef, entry: TraceEntry) -> None:
    decision, n = entry.decision, entry.position
    action = local[f"next_action_{n}"]
    graph.add((state, TASK.hasNextAction, action))
    graph.add((action, RDF.type, TASK[ACTION_CLASSES[decision["action"]]]))
    rule = _RULE_INDIVIDUALS.get(decision.get("rule") or "hold")
    if rule is not None:
        graph.add((action, TASK.ofRule, TASK[rule]))
    if decision.get("ring") is not None:
        graph.add((action, TASK.actsOnRing, _ring(local, decision["ring"], n)))
    if decision.get("peg") is not None:
        graph.add((action, TASK.hasTargetPeg, _peg(local, decision["peg"], n)))
    if decision.get("target") is not None:
        _add_position(graph, action, TASK.hasTarget, URIRef(f"{action}_target"), decision["target"])
    if decision.get("obstacle_radius") is not None:
        radius = Literal(str(decision["obstacle_radius"]), datatype=XSD.decimal)
        graph.add((action, TASK.hasObstacleRadius, radius))
    for reason in decision.get("because", []):
        graph.add((action, RDFS.comment, Literal(reason)))
    graph.add((action, SERVICE.elapsedMs, Literal(decision["elapsed_ms"], datatype=XSD.double)))


def _ring(local: Namespace, color: str, n: int) -> URIRef:
    return local[f"ring_{color}_{n}"]


def _peg(local: Namespace, color: str, n: int) -> URIRef:
    return local[f"peg_{color}_{n}"]


def _add_position(
    graph: Graph, owner: URIRef, link: URIRef, node: URIRef, point: list[float]
) -> None:
    graph.add((owner, link, node))
    graph.add((node, RDF.type, TASK.Position))
    x, y, z = to_millimetres(point)
    graph.add((node, TASK.hasXInMillimetres, Literal(x)))
    graph.add((node, TASK.hasYInMillimetres, Literal(y)))
    graph.add((node, TASK.hasZInMillimetres, Literal(z)))
