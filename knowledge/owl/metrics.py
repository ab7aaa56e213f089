"""Size of the task ontology, counted from its RDF graph (rdflib), next to the paper's.

``ontology_metrics()`` counts what Protégé reports as the ontology metrics:
logical axioms (class/property axioms, assertions about the ontology's own
individuals, and SWRL rules), classes, object properties, data properties; the
paper's ontology had 113 logical axioms, 40 classes, 14 object properties and 17
data properties. ``classification_time_ms()`` times Pellet classifying it in the
warm JVM (the paper: 258 ms on a 3.5 GHz Xeon).
"""

from __future__ import annotations

from pathlib import Path

PAPER_METRICS = {
    "logical_axioms": 113,
    "classes": 40,
    "object_properties": 14,
    "data_properties": 17,
}
PAPER_CLASSIFICATION_MS = 258.0

_SWRL_IMP = "http://www.w3.org/2003/11/swrl#Imp"
_CHARACTERISTICS = (
    "FunctionalProperty",
    "InverseFunctionalProperty",
    "TransitiveProperty",
    "SymmetricProperty",
    "AsymmetricProperty",
    "ReflexiveProperty",
    "IrreflexiveProperty",
)


def ontology_metrics(path: Path | str) -> dict[str, int]:
    """Counts of the ontology at ``path`` (RDF/XML), as Protégé's metrics view reports them.

    Returns
    -------
    dict
        ``logical_axioms``, ``classes``, ``object_properties``, ``data_properties``,
        ``individuals``, ``swrl_rules``.
    """
    import rdflib
    from rdflib.namespace import OWL, RDF, RDFS

    graph = rdflib.Graph()
    graph.parse(str(path), format="xml")

    def named(subjects) -> set:
        return {s for s in subjects if isinstance(s, rdflib.URIRef)}

    classes = named(graph.subjects(RDF.type, OWL.Class)) - {OWL.Thing}
    object_properties = named(graph.subjects(RDF.type, OWL.ObjectProperty))
    data_properties = named(graph.subjects(RDF.type, OWL.DatatypeProperty))
    individuals = named(graph.subjects(RDF.type, OWL.NamedIndividual))
    rules = set(graph.subjects(RDF.type, rdflib.URIRef(_SWRL_IMP)))

    properties = object_properties | data_properties
    axioms = 0
    # class axioms between named classes or to restrictions
    axioms += sum(1 for s, _, _ in graph.triples((None, RDFS.subClassOf, None)) if s in classes)
    axioms += len(list(graph.triples((None, OWL.equivalentClass, None))))
    axioms += len(list(graph.triples((None, OWL.disjointWith, None))))
    axioms += len(list(graph.subjects(RDF.type, OWL.AllDisjointClasses)))
    # property axioms
    for predicate in (RDFS.subPropertyOf, RDFS.domain, RDFS.range):
        axioms += sum(1 for s, _, _ in graph.triples((None, predicate, None)) if s in properties)
    # one InverseObjectProperties axiom per pair, however many directions are written
    axioms += len({frozenset((s, o)) for s, _, o in graph.triples((None, OWL.inverseOf, None))})
    for characteristic in _CHARACTERISTICS:
        axioms += sum(1 for s in graph.subjects(RDF.type, OWL[characteristic]) if s in properties)
    # assertions about the ontology's own individuals (not annotations)
    for s, p, o in graph.triples((None, None, None)):
        if s not in individuals:
            continue
        if (p == RDF.type and o != OWL.NamedIndividual) or p in properties:
            axioms += 1
    axioms += len(list(graph.subjects(RDF.type, OWL.AllDifferent)))
    axioms += len(rules)
    return {
        "logical_axioms": axioms,
        "classes": len(classes),
        "object_properties": len(object_properties),
        "data_properties": len(data_properties),
        "individuals": len(individuals),
        "swrl_rules": len(rules),
    }


def metrics_table(path: Path | str) -> str:
    """The metrics next to the paper's, as a small markdown table."""
    ours = ontology_metrics(path)
    lines = ["| metric | surgkb | paper |", "|---|---|---|"]
    for key, value in ours.items():
        lines.append(f"| {key.replace('_', ' ')} | {value} | {PAPER_METRICS.get(key, '')} |")
    return "\n".join(lines)


def classification_time_ms(path: Path | str, namespace: str, repeats: int = 5) -> float:
    """Median wall time (ms) of a fresh Pellet reasoner classifying the ontology (warm JVM).

    One classification first warms the JVM's JIT up and is not counted.
    """
    from knowledge.owl.warm import PelletSession

    if repeats < 1:
        raise ValueError(f"repeats must be at least 1, got {repeats}")
    session = PelletSession(Path(path), namespace)
    try:
        session.classification_ms()
        samples = sorted(session.classification_ms() for _ in range(repeats))
    finally:
        session.close()
    return samples[len(samples) // 2]
