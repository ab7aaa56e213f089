"""A session's trace as RDF (Turtle): the episode as individuals of the task ontology.

Each answered observation becomes a step with the scene it observed (robot,
rings, pegs) and the action decided, typed with the classes of
``knowledge/model/peg_and_ring.owl``; the individuals live under the
session's own ``urn:surgkb:session:<id>/`` namespace, so the export loads next
to the ontology and answers SPARQL such as "which rule chose each action".
"""

from __future__ import annotations

from collections.abc import Iterable

from rdflib import RDF, RDFS, XSD, Graph, Literal, Namespace, URIRef

from service.store import SessionRecord, TraceEntry

TURTLE_MEDIA_TYPE = "text/turtle"

#: The task ontology's namespace (knowledge/model/peg_and_ring.owl).
TASK = Namespace("http://surgkb.org/ontology/peg_and_ring#")

# Decision action -> ontology class of the action individual.
_ACTION_CLASSES = {
    "move_to_start": TASK.MoveToStart,
    "move_and_grasp": TASK.MoveAndGrasp,
    "carry_and_leave": TASK.CarryAndLeave,
    "drop": TASK.Drop,
    "end": TASK.End,
    "hold": TASK.Hold,
}


def trace_to_turtle(session: SessionRecord, entries: Iterable[TraceEntry]) -> str:
    """The Turtle document of ``session`` and its trace ``entries`` (in order)."""
    return trace_graph(session, entries).serialize(format="turtle")


def trace_graph(session: SessionRecord, entries: Iterable[TraceEntry]) -> Graph:
    """The RDF graph of ``session``'s episode."""
    local = Namespace(f"urn:surgkb:session:{session.id}/")
    graph = Graph()
    graph.bind("task", TASK)
    graph.bind("ep", local)
    episode = local.episode
    graph.add((episode, RDF.type, TASK.Episode))
    graph.add((episode, TASK.backend, Literal(session.backend)))
    graph.add((episode, TASK.createdAt, Literal(session.created_at, datatype=XSD.dateTime)))
    if session.ring_order is not None:
        graph.add((episode, TASK.ringOrder, Literal(" ".join(session.ring_order))))
    previous: URIRef | None = None
    for entry in entries:
        step = local[f"step{entry.position}"]
        graph.add((step, RDF.type, TASK.Step))
        graph.add((episode, TASK.hasStep, step))
        graph.add((step, TASK.position, Literal(entry.position, datatype=XSD.integer)))
        graph.add((step, TASK.recordedAt, Literal(entry.recorded_at, datatype=XSD.dateTime)))
        if previous is not None:
            graph.add((previous, TASK.nextStep, step))
        previous = step
        _add_scene(graph, local, step, entry)
        _add_decision(graph, local, step, entry)
    return graph


def _add_scene(graph: Graph, local: Namespace, step: URIRef, entry: TraceEntry) -> None:
    observation = entry.observation
    n = entry.position
    robot = local[f"robot{n}"]
    graph.add((robot, RDF.type, TASK.Robot))
    graph.add((step, TASK.hasRobot, robot))
    graph.add((robot, TASK.eeAtStart, Literal(observation["robot"]["ee_at_start"])))
    graph.add((robot, TASK.gripper, Literal(observation["robot"]["gripper"])))
    for ring in observation["rings"]:
        node = local[f"ring_{ring['color']}{n}"]
        graph.add((node, RDF.type, TASK.Ring))
        graph.add((step, TASK.hasRing, node))
        graph.add((node, TASK.hasColor, Literal(ring["color"])))
        graph.add((node, TASK.onPeg, Literal(ring["on_peg"])))
        _add_point(graph, node, "position", ring["position"])
        _add_point(graph, node, "grasp", ring["grasp_point"])
    for peg in observation["pegs"]:
        node = local[f"peg_{peg['color']}{n}"]
        graph.add((node, RDF.type, TASK.Peg))
        graph.add((step, TASK.hasPeg, node))
        graph.add((node, TASK.hasColor, Literal(peg["color"])))
        _add_point(graph, node, "position", peg["position"])
    last = observation.get("last_action")
    if last is not None:
        node = local[f"last{n}"]
        graph.add((node, RDF.type, _ACTION_CLASSES[last["name"]]))
        graph.add((step, TASK.lastAction, node))
        graph.add((node, TASK.status, Literal(last["status"])))
        if last.get("ring") is not None:
            graph.add((node, TASK.actsOn, local[f"ring_{last['ring']}{n}"]))
    if observation.get("tracking") is not None:
        graph.add((step, TASK.tracking, Literal(observation["tracking"])))


def _add_decision(graph: Graph, local: Namespace, step: URIRef, entry: TraceEntry) -> None:
    decision = entry.decision
    n = entry.position
    action = local[f"action{n}"]
    graph.add((action, RDF.type, _ACTION_CLASSES[decision["action"]]))
    graph.add((step, TASK.decided, action))
    if decision.get("rule") is not None:
        graph.add((action, TASK.byRule, Literal(decision["rule"])))
    if decision.get("ring") is not None:
        graph.add((action, TASK.actsOn, local[f"ring_{decision['ring']}{n}"]))
    if decision.get("peg") is not None:
        graph.add((action, TASK.towards, local[f"peg_{decision['peg']}{n}"]))
    if decision.get("target") is not None:
        _add_point(graph, action, "target", decision["target"])
    if decision.get("obstacle_radius") is not None:
        graph.add(
            (action, TASK.obstacleRadius, Literal(decision["obstacle_radius"], datatype=XSD.double))
        )
    for reason in decision.get("because", []):
        graph.add((action, RDFS.comment, Literal(reason)))
    graph.add((action, TASK.elapsedMs, Literal(decision["elapsed_ms"], datatype=XSD.double)))


def _add_point(graph: Graph, node: URIRef, name: str, point: list[float]) -> None:
    for axis, value in zip("xyz", point, strict=True):
        graph.add((node, TASK[f"{name}{axis.upper()}"], Literal(value, datatype=XSD.double)))
