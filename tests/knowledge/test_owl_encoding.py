"""What the OWL compiler emits to keep Pellet's work small: complements stated only for
the values the rules bind."""

from __future__ import annotations

import numpy as np
import pytest

from knowledge.compiler.owl import encode
from knowledge.owl import facts
from knowledge.tasks import get_task


@pytest.mark.parametrize(("name", "size"), [("peg_and_ring", 3), ("ring_transfer", 4)])
def test_complements_range_over_the_values_the_rules_bind(name, size):
    """Each complement is stated for exactly the combinations of its domain the fact does
    not hold for; a domain the rules bind to a list's keys is those keys, not every
    identifier of the observation."""
    task = get_task(name)
    encoding = encode(task.model)
    v = task.model.vocabulary
    manifest = encoding.manifest
    narrowed = 0
    for observation in task.module("space").sample(np.random.default_rng(5), size, 20):
        translation = facts.translate(task.model, encoding, observation)
        stated: dict[str, set] = {}  # complement -> the values stated at its value position
        for fact in translation.facts:
            if fact[0] == "data" and fact[2].startswith("co__"):
                stated.setdefault(fact[2], set()).add(fact[3])
        universe = set(v.universe(observation)) | manifest.constants
        for (relation, _), bound in manifest.domains.items():
            if ("any",) in bound:
                continue
            allowed = {value for kind, value in bound if kind == "value"}
            for kind, part in bound:
                if kind == "keys":
                    items = getattr(observation, part) or ()
                    allowed |= {getattr(item, v.parts[part].key) for item in items}
            assert stated.get(relation, set()) <= allowed, relation
            narrowed += len(allowed) < len(universe)
    assert narrowed > 0
