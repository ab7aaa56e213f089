"""A session's trace as RDF (Turtle): the episode as individuals of its task's ontology.

Each answered observation becomes a ``task:State`` with the observation's facts as the
task ontology states them to Pellet (its data properties; each object of a list an
individual of its class, linked by ``task:hasObject``, with its key), the last action
and, as ``task:hasNextAction``, the action decided -- typed with the task's action class
and linked to the rule individual that chose it (``task:ofRule``). What the ontology has
no terms for (the episode, the step order, timing, places, parameters) uses the small
``svc:`` vocabulary below. The export loads next to the ontology and answers SPARQL such
as "which rule chose each action".
"""

from __future__ import annotations

from collections.abc import Iterable

from rdflib import RDF, RDFS, XSD, Graph, Literal, Namespace, URIRef

from knowledge.tasks import Task
from knowledge.types import Observation, to_millimetres
from service.store import SessionRecord, TraceEntry

TURTLE_MEDIA_TYPE = "text/turtle"

#: Terms of the service's own: an episode, its steps in order, timing, places.
SERVICE = Namespace("http://surgkb.org/ontology/service#")


def trace_to_turtle(task: Task, session: SessionRecord, entries: Iterable[TraceEntry]) -> str:
    """The Turtle document of ``session`` and its trace ``entries`` (in order)."""
    return trace_graph(task, session, entries).serialize(format="turtle")


def _camel(name: str) -> str:
    return "".join(word.capitalize() for word in name.split("_"))


def trace_graph(task: Task, session: SessionRecord, entries: Iterable[TraceEntry]) -> Graph:
    """The RDF graph of ``session``'s episode."""
    ontology = Namespace(task.vocabulary.ontology + "#")
    local = Namespace(f"urn:surgkb:session:{session.id}/")
    graph = Graph()
    graph.bind("task", ontology)
    graph.bind("svc", SERVICE)
    graph.bind("ep", local)
    episode = local.episode
    graph.add((episode, RDF.type, SERVICE.Episode))
    graph.add((episode, SERVICE.backend, Literal(session.backend)))
    graph.add((episode, SERVICE.task, Literal(session.task)))
    graph.add((episode, SERVICE.createdAt, Literal(session.created_at, datatype=XSD.dateTime)))
    for k, key in enumerate(session.ring_order or ()):
        item = local[f"order_{k}"]
        graph.add((episode, SERVICE.hasOrderItem, item))
        graph.add((item, SERVICE.key, Literal(key)))
        graph.add((item, SERVICE.listIndex, Literal(k)))
    previous: URIRef | None = None
    for entry in entries:
        state = local[f"state_{entry.position}"]
        graph.add((episode, SERVICE.hasState, state))
        graph.add((state, SERVICE.position, Literal(entry.position)))
        graph.add((state, SERVICE.recordedAt, Literal(entry.recorded_at, datatype=XSD.dateTime)))
        if previous is not None:
            graph.add((previous, SERVICE.nextState, state))
        previous = state
        _add_state(graph, ontology, local, task, state, entry)
    return graph


def _add_state(graph, ontology, local, task: Task, state: URIRef, entry: TraceEntry) -> None:
    v, n = task.vocabulary, entry.position
    observation = Observation.from_json(entry.observation, task=task.name)
    graph.add((state, RDF.type, ontology.State))
    objects: dict[tuple[str, str], URIRef] = {}
    for part in v.parts.values():
        if part.kind != "list":
            continue
        for item in getattr(observation, part.name) or ():
            key = getattr(item, part.key)
            node = objects[(part.name, key)] = local[f"{part.name}_{key}_{n}"]
            graph.add((state, ontology.hasObject, node))
            graph.add((node, RDF.type, ontology[part.cls or _camel(part.name)]))
            graph.add((node, ontology[f"{part.name}__key"], Literal(key)))
            for f in part.fields:
                if f.type == "point":
                    _add_point(
                        graph, node, f.name, URIRef(f"{node}_{f.name}"), getattr(item, f.name)
                    )
    for pred, args in v.facts(observation):
        p = v.predicates[pred]
        if p.origin == "tuple":
            continue  # the last action, below
        if p.arity == 0:  # a class of the state, as the task ontology has it
            graph.add((state, RDF.type, ontology[pred]))
        elif p.arity == 1:
            graph.add((state, ontology[pred], Literal(args[0])))
        elif p.parts[0] is not None and (p.parts[0], args[0]) in objects:
            graph.add((objects[(p.parts[0], args[0])], ontology[pred], Literal(args[1])))
        else:  # a list of references: its items in order
            item = local[f"{pred}_{n}_{args[0]}"]
            graph.add((state, SERVICE[pred], item))
            graph.add((item, SERVICE.listIndex, Literal(args[0])))
            graph.add((item, SERVICE.key, Literal(args[1])))
    part = v.last_action
    last = None if part is None else getattr(observation, part.name)
    if last is not None:
        node = local[f"last_action_{n}"]
        graph.add((state, ontology.hasLastAction, node))
        for f in part.fields:
            value = getattr(last, f.name)
            if f.type == "action":
                graph.add((node, RDF.type, ontology[v.actions[value].cls or _camel(value)]))
            elif value is not None:
                graph.add((node, SERVICE[f.name], Literal(value)))
    _add_decision(graph, ontology, local, task, state, entry)


def _add_decision(graph, ontology, local, task: Task, state: URIRef, entry: TraceEntry) -> None:
    decision, n = entry.decision, entry.position
    action = local[f"next_action_{n}"]
    graph.add((state, ontology.hasNextAction, action))
    name = decision["action"]
    known = task.vocabulary.actions.get(name)
    cls = ontology[known.cls or _camel(name)] if known is not None else SERVICE.Hold
    graph.add((action, RDF.type, cls))
    graph.add((action, ontology.ofRule, ontology[decision.get("rule") or "hold"]))
    for param in task.vocabulary.params:
        if decision.get(param) is not None:
            graph.add((action, SERVICE[param], Literal(decision[param])))
    if decision.get("target") is not None:
        _add_point(graph, action, "target", URIRef(f"{action}_target"), decision["target"])
    if decision.get("obstacle_radius") is not None:
        radius = Literal(str(decision["obstacle_radius"]), datatype=XSD.decimal)
        graph.add((action, SERVICE.obstacleRadius, radius))
    for reason in decision.get("because", []):
        graph.add((action, RDFS.comment, Literal(reason)))
    graph.add((action, SERVICE.elapsedMs, Literal(decision["elapsed_ms"], datatype=XSD.double)))


def _add_point(graph: Graph, owner: URIRef, name: str, node: URIRef, point) -> None:
    """A place in integer millimetres of the robot base frame (``svc:Point``)."""
    graph.add((owner, SERVICE[name], node))
    graph.add((node, RDF.type, SERVICE.Point))
    x, y, z = to_millimetres(point)
    graph.add((node, SERVICE.xInMillimetres, Literal(x)))
    graph.add((node, SERVICE.yInMillimetres, Literal(y)))
    graph.add((node, SERVICE.zInMillimetres, Literal(z)))
