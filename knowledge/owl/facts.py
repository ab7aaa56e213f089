"""An Observation as OWL individuals and property values (plain tuples, no reasoner).

Both modes of the OWL backend state exactly these facts: ``cold`` as owlready2
individuals, ``warm`` as OWLAPI axioms. Python only *translates* here; every
conclusion (order, next ring, decision, conflicts) is derived by the SWRL rules.
Besides the observed values, the translation states these helper facts, all
read off the observation without reasoning about it:

- closed-world booleans that SWRL cannot conclude from absence: ``isOnPeg false``,
  ``hasActionHistory false`` (no last action), ``hasTrackingReading false``
  (tracking null), ``hasGivenSequence false``;
- the listing: which ring, peg and sequence item follows which in its JSON list
  (``nextListed``, ``FirstListed``, ``LastListed``), each one's index
  (``hasListIndex``) and the list lengths (``hasNumberOfRings`` ...). The rules walk
  the lists along ``nextListed`` to check "every ring ... / no peg ..." monotonically;
- spatial facts: each ring's squared xy distance to the robot base in integer
  square millimetres, from ``knowledge.types.to_millimetres`` (the scaling both
  backends and the checker share), and one ``Position`` individual per point the
  rules may pick as a target (a ring's grasp point, a peg's release point); Python
  keeps the coordinates of each ``Position`` to fill the Decision's target. Other
  coordinates are not stated: no rule reads them, and every fact costs Pellet time.

Individual names never contain observation text: colors only appear as string
literals, so no identifier can become part of an IRI or of a rule.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

from knowledge.owl.vocabulary import ACTION_CLASSES
from knowledge.types import Observation, Vector, to_millimetres

STATE = "obs_state"
GRIPPER = "obs_gripper"
END_EFFECTOR = "obs_end_effector"
LAST_ACTION = "obs_last_action"
NEXT_ACTION = "obs_next_action"

#: ("type", individual, class) | ("object", subject, property, individual)
#: | ("data", subject, property, bool | int | str)
Fact = tuple


@dataclass
class Translation:
    """The facts of one observation and how to read individuals back.

    Attributes
    ----------
    facts : list of Fact
    rings : dict
        ring individual name -> color.
    pegs : dict
        peg individual name -> color.
    points : dict
        position individual name -> the observation's point in metres, shape (3,).
    """

    facts: list[Fact] = field(default_factory=list)
    rings: dict[str, str] = field(default_factory=dict)
    pegs: dict[str, str] = field(default_factory=dict)
    points: dict[str, Vector] = field(default_factory=dict)

    def individual(self, name: str, cls: str) -> str:
        self.facts.append(("type", name, cls))
        return name

    def link(self, subject: str, prop: str, target: str) -> None:
        self.facts.append(("object", subject, prop, target))

    def value(self, subject: str, prop: str, value: bool | int | str) -> None:
        self.facts.append(("data", subject, prop, value))

    def point(self, owner: str, prop: str, name: str, point: Vector) -> None:
        self.individual(name, "Position")
        self.link(owner, prop, name)
        self.points[name] = point

    def listing(self, names: list[str]) -> None:
        for before, after in itertools.pairwise(names):
            self.link(before, "nextListed", after)
        if names:
            self.facts.append(("type", names[0], "FirstListed"))
            self.facts.append(("type", names[-1], "LastListed"))


def translate(observation: Observation) -> Translation:
    """The individuals and property values stating ``observation``."""
    t = Translation()
    state = t.individual(STATE, "State")
    t.link(t.individual(GRIPPER, "Gripper"), "hasGripperState", observation.robot.gripper)
    t.link(state, "hasGripper", GRIPPER)
    t.link(state, "hasEndEffector", t.individual(END_EFFECTOR, "EndEffector"))
    t.value(END_EFFECTOR, "isAtStart", observation.robot.ee_at_start)
    t.link(state, "hasNextAction", t.individual(NEXT_ACTION, "Action"))

    last = observation.last_action
    t.value(state, "hasActionHistory", last is not None)
    if last is not None:
        t.link(state, "hasLastAction", t.individual(LAST_ACTION, ACTION_CLASSES[last.name]))
        t.link(LAST_ACTION, "hasExecutionStatus", last.status)
        if last.ring is not None:
            t.value(LAST_ACTION, "namesRingColor", last.ring)

    t.value(state, "hasTrackingReading", observation.tracking is not None)
    if observation.tracking is not None:
        t.value(state, "isTracking", observation.tracking)

    t.value(state, "hasNumberOfRings", len(observation.rings))
    for i, ring in enumerate(observation.rings):
        name = t.individual(f"obs_ring_{i}", "Ring")
        t.rings[name] = ring.color
        t.link(state, "hasRing", name)
        t.value(name, "hasColorID", ring.color)
        t.value(name, "isOnPeg", ring.on_peg)
        t.value(name, "hasListIndex", i)
        x, y, _ = to_millimetres(ring.position)
        t.value(name, "hasSquaredDistanceToBase", x * x + y * y)
        t.point(name, "hasGraspPoint", f"{name}_grasp_point", ring.grasp_point)

    t.listing(list(t.rings))
    t.value(state, "hasNumberOfPegs", len(observation.pegs))
    for j, peg in enumerate(observation.pegs):
        name = t.individual(f"obs_peg_{j}", "Peg")
        t.pegs[name] = peg.color
        t.link(state, "hasPeg", name)
        t.value(name, "hasColorID", peg.color)
        t.value(name, "hasListIndex", j)
        t.point(name, "hasReleasePoint", f"{name}_release_point", peg.release_point())

    t.listing(list(t.pegs))
    sequence = observation.sequence
    t.value(state, "hasGivenSequence", sequence is not None)
    t.value(state, "hasSequenceLength", 0 if sequence is None else len(sequence))
    for k, color in enumerate(sequence or ()):
        name = t.individual(f"obs_sequence_item_{k}", "SequenceItem")
        t.link(state, "hasSequenceItem", name)
        t.value(name, "hasColorID", color)
        t.value(name, "hasListIndex", k)
    t.listing([f"obs_sequence_item_{k}" for k in range(len(sequence or ()))])
    return t
