"""The task ontology file: generated, parseable by rdflib and owlready2, DL-safe, measured."""

from __future__ import annotations

import owlready2
import pytest
import rdflib

from knowledge.owl import build_ontology
from knowledge.owl.metrics import PAPER_METRICS, metrics_table, ontology_metrics
from knowledge.owl.vocabulary import NAMESPACE, ONTOLOGY_IRI, ONTOLOGY_PATH
from knowledge.owl.warm import PelletSession

UPPER_CLASSES = (
    "State",
    "Action",
    "Object",
    "Ring",
    "Peg",
    "Gripper",
    "EndEffector",
    "MathematicalOrComputationalThing",
    "ExitCondition",
    "SpatialInformation",
    "Position",
    "Orientation",
    "Goal",
)
ALLEN = ("before", "meets", "overlaps", "during", "starts", "finishes", "equals")


@pytest.fixture(scope="module")
def world():
    w = owlready2.World()
    w.get_ontology(ONTOLOGY_PATH.resolve().as_uri()).load()
    yield w
    w.close()


def test_checked_in_ontology_is_what_the_generator_writes():
    assert ONTOLOGY_PATH.read_bytes() == build_ontology.serialize(), (
        "run: python -m knowledge.owl.build_ontology"
    )


def test_rdflib_parses_the_ontology_with_its_upper_classes():
    graph = rdflib.Graph()
    graph.parse(str(ONTOLOGY_PATH), format="xml")
    assert (rdflib.URIRef(ONTOLOGY_IRI), rdflib.RDF.type, rdflib.OWL.Ontology) in graph
    for name in UPPER_CLASSES:
        assert (rdflib.URIRef(NAMESPACE + name), rdflib.RDF.type, rdflib.OWL.Class) in graph
    for name in ALLEN:
        prop = rdflib.URIRef(NAMESPACE + name)
        assert (prop, rdflib.RDF.type, rdflib.OWL.ObjectProperty) in graph


def test_owlready2_loads_classes_properties_and_rules(world):
    onto = world.get_ontology(ONTOLOGY_IRI)
    assert onto.Ring is not None and issubclass(onto.Ring, onto.Object)
    assert issubclass(onto.MoveAndGrasp, onto.Action)
    assert issubclass(onto.Position, onto.SpatialInformation)
    assert onto.after.inverse_property is onto.before
    assert onto.hasColorID in world.data_properties()
    assert len(list(world.rules())) == ontology_metrics()["swrl_rules"] > 100


def _variables(atoms) -> set[str]:
    return {a.name for atom in atoms for a in atom.arguments if isinstance(a, owlready2.Variable)}


def test_every_rule_is_dl_safe_and_binds_its_builtins(world):
    """Head variables and builtin arguments are bound by the body's class/property atoms
    (Pellet silently ignores a rule that breaks this)."""
    for imp in world.rules():
        builtins = [a for a in imp.body if isinstance(a, owlready2.BuiltinAtom)]
        bound = _variables([a for a in imp.body if not isinstance(a, owlready2.BuiltinAtom)])
        assert imp.head and imp.body, imp
        assert _variables(imp.head) <= bound, str(imp)
        assert _variables(builtins) <= bound, str(imp)


def test_metrics_are_counted_from_the_graph_and_agree_with_owlapi(capsys):
    metrics = ontology_metrics()
    with capsys.disabled():
        print("\ntask ontology metrics (surgkb | paper):\n" + metrics_table())
    assert set(PAPER_METRICS) <= set(metrics)
    # OWLAPI's own count of the same file, loaded in the warm route's JVM.
    session = PelletSession()
    try:
        ontology = session.ontology
        assert metrics["logical_axioms"] == ontology.getLogicalAxiomCount()
        assert metrics["object_properties"] == ontology.getObjectPropertiesInSignature().size()
        assert metrics["data_properties"] == ontology.getDataPropertiesInSignature().size()
    finally:
        session.close()
