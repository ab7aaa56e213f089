"""The generated ontology: fresh, parseable by rdflib and owlready2, DL-safe, measured."""

from __future__ import annotations

import owlready2
import pytest
import rdflib
from pegring import TASK

from knowledge.compiler import owl as compile_owl
from knowledge.compiler import stale
from knowledge.owl.metrics import PAPER_METRICS, metrics_table, ontology_metrics
from knowledge.owl.warm import PelletSession

IRI = TASK.vocabulary.ontology
UPPER_CLASSES = (
    "State",
    "Action",
    "Object",
    "MathematicalOrComputationalThing",
    "Ring",
    "Peg",
    "MoveAndGrasp",
)


@pytest.fixture(scope="module")
def world():
    w = owlready2.World()
    w.get_ontology(TASK.owl_path.resolve().as_uri()).load()
    yield w
    w.close()


def test_checked_in_artefacts_are_what_the_compiler_writes():
    assert stale(TASK.folder) == [], "run: surgkb task compile knowledge/tasks/peg_and_ring"


def test_rdflib_parses_the_ontology_with_its_upper_classes():
    graph = rdflib.Graph()
    graph.parse(str(TASK.owl_path), format="xml")
    assert (rdflib.URIRef(IRI), rdflib.RDF.type, rdflib.OWL.Ontology) in graph
    for name in UPPER_CLASSES:
        assert (rdflib.URIRef(f"{IRI}#{name}"), rdflib.RDF.type, rdflib.OWL.Class) in graph


def test_owlready2_loads_classes_properties_and_rules(world):
    onto = world.get_ontology(IRI)
    assert issubclass(onto.Ring, onto.Object) and issubclass(onto.MoveAndGrasp, onto.Action)
    assert onto.rings__key in world.data_properties()
    assert len(list(world.rules())) == ontology_metrics(TASK.owl_path)["swrl_rules"] > 100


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
    metrics = ontology_metrics(TASK.owl_path)
    with capsys.disabled():
        print("\ntask ontology metrics (surgkb | paper):\n" + metrics_table(TASK.owl_path))
    assert set(PAPER_METRICS) <= set(metrics)
    session = PelletSession(TASK.owl_path, IRI + "#")
    try:
        ontology = session.ontology
        assert metrics["logical_axioms"] == ontology.getLogicalAxiomCount()
        assert metrics["data_properties"] == ontology.getDataPropertiesInSignature().size()
    finally:
        session.close()


def test_the_compiler_emits_tree_walks_not_chains():
    encoding = compile_owl.encode(TASK.model)
    labels = [label for label, _ in encoding.rules]
    assert any("R4, precondition 3" in label for label in labels)
    assert "rings" in encoding.manifest.trees
