"""A task's vocabulary: what its observations hold, and the facts the rules read from them.

``vocabulary.toml`` of a task package (see ``knowledge/tasks/peg_and_ring``) declares
the observation's *parts* (a record such as the robot, lists of objects such as rings,
an optional list of references such as the sequence, a flag, a point), each part's
fields, and the ``fact`` each field gives the rules. From it come, with no task-specific
code anywhere else:

- the strict parser of Observation JSON (:meth:`Vocabulary.parse`: every schema problem
  at once, with its field path) and the typed, frozen records of a parsed observation;
- the JSON Schema of the observation (the service's pydantic model is built from it);
- the predicates of the rules (:attr:`Vocabulary.predicates`): each with its arguments'
  sorts and how it is read off an observation (:meth:`Vocabulary.facts`);
- the *integrity constraints* that the vocabulary itself implies (a key listed twice, a
  reference naming nothing, a sequence that is not a permutation), compiled into conflict
  rules of both reasoners;
- measures (squared xy distances in integer mm^2) and points (targets of gestures).

Identifiers (keys, references, ids) match ``^[a-z][a-z0-9_]{0,31}$`` so that a value can
never become rule text; coordinates are metres with magnitude at most 10.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from knowledge.types import InvalidObservation, Observation, TaskFileError, to_millimetres

IDENTIFIER = re.compile(r"^[a-z][a-z0-9_]{0,31}$")
#: Largest accepted coordinate magnitude (metres); keeps squared millimetre distances in 32 bits.
MAX_COORDINATE = 10.0
#: Most entries of any list of an observation.
MAX_ITEMS = 64
#: Statuses of an executed action, shared by every task (the worker's vocabulary).
STATUSES = ("running", "done", "failed")

FIELD_TYPES = ("bool", "enum", "id", "ref", "refs", "point", "length", "action")
PART_KINDS = ("record", "list", "refs", "bool", "point")

Vector = tuple[float, float, float]


@dataclass(frozen=True)
class Field:
    """One field of a record or list item.

    ``type``: bool | enum (``values``) | id (an identifier) | ref (the key of an item of
    part ``to``) | refs (a list of such keys) | point (3 metres) | length (metres > 0) |
    action (the name of one of the task's executed actions). ``fact`` names the predicate
    the rules read (none for points and lengths); ``default`` fills an optional field
    left null (another field's name, or a number). ``required_for`` lists the actions for
    which a field of the last action must be set (and is null for the others).
    """

    name: str
    type: str
    doc: str = ""
    values: tuple[str, ...] = ()
    to: str | None = None
    optional: bool = False
    default: str | float | None = None
    fact: str | None = None
    required_for: tuple[str, ...] | None = None
    unknown: str | None = None
    repeated: str | None = None  # a list of references that names one twice (a conflict)


@dataclass(frozen=True)
class Part:
    """A top-level member of the observation (see the module docstring)."""

    name: str
    kind: str
    doc: str = ""
    optional: bool = False
    cls: str | None = None
    fields: tuple[Field, ...] = ()
    key: str | None = None
    fact: str | None = None
    #: record facts over several fields: name -> field names, e.g. last(name, status)
    tuples: tuple[tuple[str, tuple[str, ...]], ...] = ()
    to: str | None = None
    given: str | None = None
    duplicate: str | None = None
    unknown: str | None = None
    repeated: str | None = None
    omitted: str | None = None
    #: fixed keys of a list (e.g. exactly the arms left and right), checked as conflicts
    keys: tuple[str, ...] | None = None
    exact: str | None = None
    nonempty: str | None = None

    def field(self, name: str) -> Field:
        return next(f for f in self.fields if f.name == name)


@dataclass(frozen=True)
class Measure:
    """``fact(Key, D)``: squared xy distance of each item's point ``field`` to ``to``
    (a constant xy point or a point part), both rounded to whole millimetres (halves
    to even), in integer mm^2."""

    name: str
    of: str
    field: str
    to: tuple[float, float] | str


@dataclass(frozen=True)
class Point:
    """A place a decision may target: an item's point field, raised by lengths."""

    name: str
    of: str | None  # None: a top-level point part
    field: str
    raise_by: tuple[str | float, ...] = ()


@dataclass(frozen=True)
class Action:
    name: str
    params: tuple[str, ...]
    doc: str = ""
    cls: str | None = None
    #: the task's last action: a session whose latest decision it is has ended
    final: bool = False


@dataclass(frozen=True)
class Param:
    """A field of the Decision naming an object: the key of an item of list part ``to``."""

    name: str
    to: str
    doc: str = ""


@dataclass(frozen=True)
class Predicate:
    """A predicate the rules may use, read off the observation.

    ``sorts``: per argument ``"id"``, ``"int"`` or ``"enum"``; ``parts``: per argument the
    list part whose keys it names (None otherwise); ``values``: per argument the finite
    domain of an enum. ``origin`` says where the facts come from (see
    :meth:`Vocabulary.facts`); ``functional``: the last argument is determined by the
    others (at most one value); ``total``: ... and always present.
    """

    name: str
    sorts: tuple[str, ...]
    parts: tuple[str | None, ...]
    values: tuple[tuple[str, ...] | None, ...]
    origin: str
    part: str
    field: str | None = None
    functional: bool = False
    total: bool = False

    @property
    def arity(self) -> int:
        return len(self.sorts)


@dataclass(frozen=True)
class Constraint:
    """An integrity constraint the vocabulary implies; ``template`` names the conflict."""

    kind: str  # duplicate | unknown | unknown_item | repeated | repeated_item | omitted | exact | nonempty
    part: str
    template: str
    field: str | None = None
    to: str | None = None
    keys: tuple[str, ...] = ()


@dataclass
class Vocabulary:
    """A task's vocabulary, loaded from its ``vocabulary.toml``."""

    name: str
    version: str
    title: str
    description: str
    ontology: str
    parts: dict[str, Part]
    actions: dict[str, Action]
    params: dict[str, Param]
    measures: dict[str, Measure]
    points: dict[str, Point]
    path: Path | None = None
    #: a fact whose count grows as the task progresses (a session's retry budget resets)
    progress_fact: str | None = None
    predicates: dict[str, Predicate] = field(default_factory=dict)
    constraints: list[Constraint] = field(default_factory=list)
    records: dict[str, type] = field(default_factory=dict)
    observation_class: type | None = None

    # -- parsing -------------------------------------------------------------------
    def parse(self, data: Any) -> Observation:
        """The observation ``data`` (JSON) as typed records, checked strictly.

        Raises
        ------
        InvalidObservation
            listing every schema problem, with dotted/indexed field paths.
        """
        reader = _Reader(self)
        values = reader.observation(data)
        if reader.errors:
            raise InvalidObservation(reader.errors)
        observation = self.observation_class(**values)
        object.__setattr__(observation, "_parsed", True)
        return observation

    def to_json(self, observation: Observation) -> dict:
        """The observation's JSON (defaults filled in); ``parse(to_json(o)) == o``."""
        data: dict[str, Any] = {}
        for part in self.parts.values():
            value = getattr(observation, part.name)
            if value is None:
                data[part.name] = None
            elif part.kind == "record":
                data[part.name] = _record_json(part, value)
            elif part.kind == "list":
                data[part.name] = [_record_json(part, item) for item in value]
            elif part.kind in ("refs", "point"):
                data[part.name] = list(value)
            else:
                data[part.name] = value
        return data

    # -- facts ------------------------------------------------------------------------
    def facts(
        self, observation: Observation, only: Collection[str] | None = None
    ) -> Iterator[tuple[str, tuple]]:
        """The observation's facts as ``(predicate, arguments)``; bools read ``true``/``false``.

        Every predicate of :attr:`predicates` is read here and nowhere else; a key that
        appears twice gives its facts twice (the duplicate is a conflict). ``only``: the
        names of the predicates to read (None: all).
        """
        for pred in self.predicates.values():
            if only is None or pred.name in only:
                yield from ((pred.name, args) for args in self._facts_of(pred, observation))

    def _facts_of(self, pred: Predicate, obs: Observation) -> Iterator[tuple]:
        part = self.parts[pred.part]
        value = getattr(obs, part.name)
        if pred.origin == "given":
            if value is not None:
                yield ()
            return
        if value is None:
            return
        if pred.origin == "member":
            yield from ((getattr(item, part.key),) for item in value)
        elif pred.origin == "measure":
            measure = self.measures[pred.name]
            tx, ty = self._measure_origin(measure, obs)
            for item in value:
                x, y, _ = to_millimetres(getattr(item, measure.field))
                yield (getattr(item, part.key), (x - tx) ** 2 + (y - ty) ** 2)
        elif pred.origin == "list":
            yield from ((k, ref) for k, ref in enumerate(value))
        elif pred.origin == "flag":
            yield (_symbol(value),)
        elif pred.origin == "tuple":
            names = dict(part.tuples)[pred.name]
            yield tuple(_symbol(getattr(value, n)) for n in names)
        elif part.kind == "record":
            yield from _field_facts(part.field(pred.field), getattr(value, pred.field), ())
        else:  # a field of each list item
            f = part.field(pred.field)
            for item in value:
                yield from _field_facts(f, getattr(item, pred.field), (getattr(item, part.key),))

    def structure_facts(
        self, observation: Observation, parts: Collection[str] | None = None
    ) -> Iterator[tuple[str, tuple]]:
        """The facts the vocabulary's own constraints read: each list item's key by index
        (``_key_P(I, K)``), the values of constrained references (``_val_P_F``) and
        whether an optional list is given (``_given_P``). ``parts``: the names of the
        parts to read (None: all); the facts of a part depend on that part alone."""
        for part in self.parts.values():
            if parts is not None and part.name not in parts:
                continue
            value = getattr(observation, part.name)
            if part.kind == "list" and value is not None:
                yield from (
                    (f"_key_{part.name}", (i, getattr(item, part.key)))
                    for i, item in enumerate(value)
                )
        emitted = set()
        for c in self.constraints:
            if c.kind in ("duplicate", "exact") or (parts is not None and c.part not in parts):
                continue
            if c.kind == "repeated_item":
                for _, key, ref in self.listed_again(observation, c.part, c.field):
                    yield (f"_again_{c.part}_{c.field}", (key, ref))
                continue
            name = f"_val_{c.part}" + (f"_{c.field}" if c.field else "")
            if name in emitted:
                continue
            emitted.add(name)
            part = self.parts[c.part]
            value = getattr(observation, part.name)
            if value is None:
                continue
            if part.kind == "refs":
                yield from ((name, (i, ref)) for i, ref in enumerate(value))
                yield (f"_given_{part.name}", ())
            elif part.kind == "record":
                ref = getattr(value, c.field)
                if ref is not None:
                    yield (name, (ref,))
            else:
                for item in value:
                    refs = getattr(item, c.field)
                    refs = (refs,) if isinstance(refs, str) else refs or ()
                    yield from ((name, (getattr(item, part.key), ref)) for ref in refs)

    def listed_again(self, observation: Observation, part: str, field: str) -> list[tuple]:
        """``(index, key, ref)`` of each reference that an item's list ``field`` names more
        than once. A fact of the encoding, like an item's key, so the programs never ground
        pairs of list positions (which made the repeated-reach check of a four-peg task
        120,000 ground rules)."""
        found = []
        for i, item in enumerate(getattr(observation, part) or ()):
            refs = list(getattr(item, field) or ())
            key = getattr(item, self.parts[part].key)
            found += [(i, key, ref) for ref in dict.fromkeys(refs) if refs.count(ref) > 1]
        return found

    def _measure_origin(self, measure: Measure, obs: Observation) -> tuple[int, int]:
        if isinstance(measure.to, str):
            x, y, _ = to_millimetres(getattr(obs, measure.to))
            return x, y
        x, y = to_millimetres(measure.to)
        return x, y

    def universe(self, observation: Observation, facts=None, structure_facts=None) -> list[str]:
        """Every identifier the observation mentions (keys, references, ids), sorted.

        ``facts``, ``structure_facts``: the observation's :meth:`facts` and
        :meth:`structure_facts`, when the caller has them already.
        """
        found = set()
        ids = {
            name: [i for i, s in enumerate(p.sorts) if s == "id"]
            for name, p in self.predicates.items()
        }
        for pred, args in self.facts(observation) if facts is None else facts:
            found.update(args[i] for i in ids[pred])
        if structure_facts is None:
            structure_facts = self.structure_facts(observation)
        for _, args in structure_facts:
            found.update(a for a in args if isinstance(a, str))
        return sorted(found)

    # -- points -----------------------------------------------------------------------
    def point(self, name: str, observation: Observation, key: str | None) -> Vector:
        """The coordinates of point ``name`` (of the item with ``key``) in ``observation``."""
        point = self.points[name]
        if point.of is None:
            x, y, z = getattr(observation, point.field)
        else:
            part = self.parts[point.of]
            item = next(i for i in getattr(observation, part.name) if getattr(i, part.key) == key)
            x, y, z = getattr(item, point.field)
            for amount in point.raise_by:
                if isinstance(amount, str):  # a length field, its default when not measured
                    value = getattr(item, amount)
                    amount = float(part.field(amount).default) if value is None else value
                z += amount
        return (x, y, z)

    # -- schema -----------------------------------------------------------------------
    def json_schema(self) -> dict:
        """JSON Schema (draft 2020-12) of the observation, as the parser checks it."""
        properties: dict[str, Any] = {"task": {"const": self.name, "description": "this task"}}
        required = []
        for part in self.parts.values():
            schema = _part_schema(self, part)
            if part.optional:
                schema = {"anyOf": [schema, {"type": "null"}]}
            properties[part.name] = schema
            if not part.optional:
                required.append(part.name)
        return {
            "title": f"{self.title} observation",
            "type": "object",
            "properties": properties,
            "required": required,
            "additionalProperties": False,
        }

    def executed_actions(self) -> tuple[str, ...]:
        return tuple(self.actions)

    def decision_actions(self) -> tuple[str, ...]:
        """The actions a decision can name: the declared ones and ``hold``, every task's own
        answer when no rule applies (never declared)."""
        return (*self.actions, "hold")

    @property
    def final_action(self) -> str:
        """The action that ends the task (declared ``final = true``)."""
        return next(a.name for a in self.actions.values() if a.final)

    @property
    def sequence(self) -> str | None:
        """The part that lists an order to follow (a list of references), if any."""
        return next((name for name, p in self.parts.items() if p.kind == "refs"), None)

    @property
    def last_action(self) -> Part | None:
        """The record of what ran last (the record with an action field), if any."""
        return next(
            (
                p
                for p in self.parts.values()
                if p.kind == "record" and any(f.type == "action" for f in p.fields)
            ),
            None,
        )

    def progress(self, observation: Observation) -> int:
        """How many facts of the task's ``progress`` predicate hold (0 without one)."""
        if self.progress_fact is None:
            return 0
        return sum(1 for _ in self._facts_of(self.predicates[self.progress_fact], observation))


# ----------------------------------------------------------------------- reading JSON
class _Reader:
    """Collects every schema error while reading one observation."""

    def __init__(self, vocabulary: Vocabulary) -> None:
        self.v = vocabulary
        self.errors: list[dict[str, str]] = []

    def error(self, path: str, message: str) -> None:
        self.errors.append({"field": path, "message": message})

    def observation(self, data: Any) -> dict[str, Any]:
        parts = self.v.parts
        required = {n for n, p in parts.items() if not p.optional}
        if not self.mapping(data, "", required, set(parts) - required | {"task"}):
            return {}
        if "task" in data and data["task"] != self.v.name:
            self.error("task", f"must be {self.v.name!r}, got {data['task']!r}")
        values = {}
        for name, part in parts.items():
            raw = data.get(name)
            values[name] = None if raw is None else self.part(part, raw, name)
        return values

    def part(self, part: Part, value: Any, path: str) -> Any:
        if part.kind == "record":
            return self.record(part, value, path)
        if part.kind == "list":
            items = self.array(value, path)
            if items is None:
                return None
            return tuple(self.record(part, item, f"{path}[{i}]") for i, item in enumerate(items))
        if part.kind == "refs":
            items = self.array(value, path)
            if items is None:
                return None
            return tuple(self.identifier(v, f"{path}[{i}]") for i, v in enumerate(items))
        if part.kind == "point":
            return self.vector(value, path)
        return self.boolean(value, path)

    def record(self, part: Part, value: Any, path: str) -> Any:
        required = {f.name for f in part.fields if not f.optional}
        optional = {f.name for f in part.fields if f.optional}
        if not self.mapping(value, path, required, optional):
            return None
        values = {}
        for f in part.fields:
            raw = value.get(f.name)
            values[f.name] = None if raw is None else self.value(f, raw, f"{path}.{f.name}")
        for f in part.fields:  # another field's value by default (a number: see point())
            if values[f.name] is None and isinstance(f.default, str):
                values[f.name] = values[f.default]
        self.required_for(part, values, path)
        return self.v.records[part.name](**values)

    def required_for(self, part: Part, values: dict, path: str) -> None:
        name = next(
            (v for f, v in zip(part.fields, values.values(), strict=True) if f.type == "action"),
            None,
        )
        if name is None:
            return
        for f in part.fields:
            if f.required_for is None or f.name not in values:
                continue
            if name in f.required_for and values[f.name] is None:
                if f"{path}.{f.name}" not in {e["field"] for e in self.errors}:
                    self.error(f"{path}.{f.name}", f"is required for {name}")
            elif name not in f.required_for and values[f.name] is not None:
                self.error(f"{path}.{f.name}", f"must be null for {name}")

    def value(self, f: Field, raw: Any, path: str) -> Any:
        if f.type == "bool":
            return self.boolean(raw, path)
        if f.type == "enum":
            return self.choice(raw, path, f.values)
        if f.type == "action":
            return self.choice(raw, path, self.v.executed_actions())
        if f.type in ("id", "ref"):
            return self.identifier(raw, path)
        if f.type == "refs":
            items = self.array(raw, path)
            if items is None:
                return None
            return tuple(self.identifier(v, f"{path}[{i}]") for i, v in enumerate(items))
        if f.type == "point":
            return self.vector(raw, path)
        number = self.number(raw, path)
        if number is not None and number <= 0.0:
            self.error(path, f"must be positive, got {number!r}")
            return None
        return number

    def mapping(self, value: Any, path: str, required: set[str], optional: set[str]) -> bool:
        if not isinstance(value, Mapping):
            self.error(path, f"must be an object, got {_kind(value)}")
            return False
        for key in value:
            if key not in required and key not in optional:
                self.error(_join(path, str(key)), "unknown field")
        for key in sorted(required):
            if key not in value:
                self.error(_join(path, key), "is required")
        return True

    def boolean(self, value: Any, path: str) -> bool | None:
        if not isinstance(value, bool):
            self.error(path, f"must be a boolean, got {_kind(value)}")
            return None
        return value

    def identifier(self, value: Any, path: str) -> str | None:
        if not isinstance(value, str):
            self.error(path, f"must be a string, got {_kind(value)}")
            return None
        if not IDENTIFIER.fullmatch(value):
            self.error(path, f"must match {IDENTIFIER.pattern}, got {value!r}")
            return None
        return str(value)  # a str subclass (numpy.str_) is stored as the plain string

    def choice(self, value: Any, path: str, choices: Sequence[str]) -> str | None:
        if not isinstance(value, str) or value not in choices:
            self.error(path, f"must be one of {list(choices)}, got {value!r}")
            return None
        return str(value)

    def number(self, value: Any, path: str) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.error(path, f"must be a number, got {_kind(value)}")
            return None
        number = float(value)
        if not math.isfinite(number) or abs(number) > MAX_COORDINATE:
            self.error(
                path, f"must be finite with magnitude at most {MAX_COORDINATE}, got {value!r}"
            )
            return None
        return number

    def vector(self, value: Any, path: str) -> Vector | None:
        if not isinstance(value, list | tuple) or len(value) != 3:
            self.error(path, "must be a list of 3 numbers")
            return None
        numbers = [self.number(v, f"{path}[{i}]") for i, v in enumerate(value)]
        if any(n is None for n in numbers):
            return None
        return (numbers[0], numbers[1], numbers[2])

    def array(self, value: Any, path: str) -> list | None:
        if not isinstance(value, list | tuple):
            self.error(path, f"must be a list, got {_kind(value)}")
            return None
        if len(value) > MAX_ITEMS:
            self.error(path, f"at most {MAX_ITEMS} entries allowed, got {len(value)}")
            return None
        return list(value)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    return {int: "number", float: "number", str: "string", list: "list", dict: "object"}.get(
        type(value), type(value).__name__
    )


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _symbol(value: Any) -> Any:
    """A JSON value as a fact argument: bools as the constants ``true``/``false``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return value


def _field_facts(f: Field, value: Any, key: tuple) -> Iterator[tuple]:
    if value is None:
        return
    if f.type == "bool":
        if value:
            yield key
    elif f.type == "refs":
        yield from ((*key, ref) for ref in value)
    else:
        yield (*key, value)


def _record_json(part: Part, record: Any) -> dict:
    data = {}
    for f in part.fields:
        value = getattr(record, f.name)
        data[f.name] = list(value) if isinstance(value, tuple) else value
    return data


# ----------------------------------------------------------------------------- schema
_ID_SCHEMA = {"type": "string", "pattern": IDENTIFIER.pattern}
_POINT_SCHEMA = {
    "type": "array",
    "items": {"type": "number", "minimum": -MAX_COORDINATE, "maximum": MAX_COORDINATE},
    "minItems": 3,
    "maxItems": 3,
    "description": "metres in the robot base frame",
}


def _field_schema(vocabulary: Vocabulary, f: Field) -> dict:
    if f.type == "bool":
        schema: dict[str, Any] = {"type": "boolean"}
    elif f.type == "enum":
        schema = {"enum": list(f.values)}
    elif f.type == "action":
        schema = {"enum": list(vocabulary.executed_actions())}
    elif f.type in ("id", "ref"):
        schema = dict(_ID_SCHEMA)
    elif f.type == "refs":
        schema = {"type": "array", "items": _ID_SCHEMA, "maxItems": MAX_ITEMS}
    elif f.type == "point":
        schema = dict(_POINT_SCHEMA)
    else:
        schema = {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_COORDINATE}
    if f.doc:
        schema["description"] = f.doc
    if f.optional:
        schema = {"anyOf": [schema, {"type": "null"}], **({"description": f.doc} if f.doc else {})}
    return schema


def _record_schema(vocabulary: Vocabulary, part: Part) -> dict:
    return {
        "type": "object",
        "properties": {f.name: _field_schema(vocabulary, f) for f in part.fields},
        "required": [f.name for f in part.fields if not f.optional],
        "additionalProperties": False,
    }


def _part_schema(vocabulary: Vocabulary, part: Part) -> dict:
    if part.kind == "record":
        schema = _record_schema(vocabulary, part)
    elif part.kind == "list":
        schema = {
            "type": "array",
            "items": _record_schema(vocabulary, part),
            "maxItems": MAX_ITEMS,
        }
    elif part.kind == "refs":
        schema = {"type": "array", "items": _ID_SCHEMA, "maxItems": MAX_ITEMS}
    elif part.kind == "point":
        schema = dict(_POINT_SCHEMA)
    else:
        schema = {"type": "boolean"}
    if part.doc:
        schema["description"] = part.doc
    return schema


# ---------------------------------------------------------------------------- loading
class _Toml:
    """A parsed TOML file that can say on which line a key path is defined."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.text = path.read_text(encoding="utf-8")
        try:
            self.data = tomllib.loads(self.text)
        except tomllib.TOMLDecodeError as exc:
            line = re.search(r"line (\d+)", str(exc))
            raise TaskFileError(path, int(line.group(1)) if line else None, str(exc)) from None

    def line_of(self, *keys: str) -> int | None:
        """The line that defines the last of ``keys`` (best effort: its table or key)."""
        lines = self.text.splitlines()
        for depth in range(len(keys), 0, -1):
            dotted = ".".join(keys[:depth])
            last = keys[depth - 1]
            for i, line in enumerate(lines, start=1):
                stripped = line.strip()
                if stripped.startswith(f"[{dotted}]") or stripped.startswith(f"[[{dotted}]]"):
                    return i
                if re.match(rf"^(fields\.)?{re.escape(last)}\s*=", stripped):
                    return i
        return None

    def fail(self, message: str, *keys: str) -> TaskFileError:
        return TaskFileError(self.path, self.line_of(*keys), message)


def _expect(toml: _Toml, table: Any, keys: tuple[str, ...], allowed: set[str]) -> dict:
    if not isinstance(table, dict):
        raise toml.fail(f"[{'.'.join(keys)}] must be a table", *keys)
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise toml.fail(
            f"[{'.'.join(keys)}]: unknown key {unknown[0]!r} (allowed: {sorted(allowed)})",
            *keys,
            unknown[0],
        )
    return table


def _identifier(toml: _Toml, value: Any, *keys: str) -> str:
    if not isinstance(value, str) or not IDENTIFIER.fullmatch(value):
        raise toml.fail(f"{'.'.join(keys)} must be an identifier, got {value!r}", *keys)
    return value


_FIELD_KEYS = {
    "type",
    "doc",
    "values",
    "to",
    "optional",
    "default",
    "fact",
    "required_for",
    "unknown",
    "repeated",
    "executed",
}
_PART_KEYS = {
    "kind",
    "doc",
    "optional",
    "class",
    "fields",
    "key",
    "fact",
    "facts",
    "to",
    "given",
    "duplicate",
    "unknown",
    "repeated",
    "omitted",
    "keys",
    "exact",
    "nonempty",
}


def _load_field(toml: _Toml, part: str, name: str, raw: Any) -> Field:
    keys = ("observation", part, "fields", name)
    raw = _expect(toml, raw, keys, _FIELD_KEYS)
    kind = raw.get("type")
    if kind not in FIELD_TYPES:
        raise toml.fail(
            f"field {part}.{name}: type must be one of {FIELD_TYPES}, got {kind!r}", *keys
        )
    values = tuple(raw.get("values", ()))
    if kind == "enum":
        if not values:
            raise toml.fail(f"field {part}.{name}: an enum needs `values`", *keys)
        for value in values:
            _identifier(toml, value, *keys, "values")
    required_for = raw.get("required_for")
    return Field(
        name=_identifier(toml, name, *keys),
        type=kind,
        doc=str(raw.get("doc", "")),
        values=values,
        to=raw.get("to"),
        optional=bool(raw.get("optional", False)),
        default=raw.get("default"),
        fact=None if raw.get("fact") is None else _identifier(toml, raw["fact"], *keys, "fact"),
        required_for=None if required_for is None else tuple(required_for),
        unknown=raw.get("unknown"),
        repeated=raw.get("repeated"),
    )


def _load_part(toml: _Toml, name: str, raw: Any) -> Part:
    keys = ("observation", name)
    raw = _expect(toml, raw, keys, _PART_KEYS)
    kind = raw.get("kind")
    if kind not in PART_KINDS:
        raise toml.fail(f"part {name}: kind must be one of {PART_KINDS}, got {kind!r}", *keys)
    fields = tuple(_load_field(toml, name, n, f) for n, f in raw.get("fields", {}).items())
    if kind in ("record", "list") and not fields:
        raise toml.fail(f"part {name}: a {kind} needs fields", *keys)
    key = raw.get("key")
    if kind == "list" and (key is None or key not in {f.name for f in fields}):
        raise toml.fail(f"part {name}: a list needs `key`, the name of one of its fields", *keys)
    tuples = tuple((fact, tuple(names)) for fact, names in raw.get("facts", {}).items())
    for fact, names in tuples:
        _identifier(toml, fact, *keys, "facts")
        missing = [n for n in names if n not in {f.name for f in fields}]
        if missing:
            raise toml.fail(f"part {name}: facts.{fact} names unknown field {missing[0]!r}", *keys)
    return Part(
        name=_identifier(toml, name, *keys),
        kind=kind,
        doc=str(raw.get("doc", "")),
        optional=bool(raw.get("optional", False)),
        cls=raw.get("class"),
        fields=fields,
        key=key,
        fact=raw.get("fact"),
        tuples=tuples,
        to=raw.get("to"),
        given=raw.get("given"),
        duplicate=raw.get("duplicate"),
        unknown=raw.get("unknown"),
        repeated=raw.get("repeated"),
        omitted=raw.get("omitted"),
        keys=None if raw.get("keys") is None else tuple(raw["keys"]),
        exact=raw.get("exact"),
        nonempty=raw.get("nonempty"),
    )


def load_vocabulary(path: str | Path) -> Vocabulary:
    """Read and check a ``vocabulary.toml``.

    Raises
    ------
    TaskFileError
        naming the file, the line and what is wrong.
    """
    toml = _Toml(Path(path))
    data = _expect(
        toml, toml.data, (), {"task", "observation", "measures", "points", "actions", "decision"}
    )
    task = _expect(
        toml,
        data.get("task", {}),
        ("task",),
        {"name", "version", "title", "description", "ontology", "progress"},
    )
    if "name" not in task:
        raise toml.fail("[task] needs a name", "task")
    parts = {
        name: _load_part(toml, name, raw)
        for name, raw in _expect(
            toml, data.get("observation", {}), ("observation",), set(data.get("observation", {}))
        ).items()
    }
    if not parts:
        raise toml.fail("[observation] declares no parts", "observation")
    actions = {}
    for name, raw in data.get("actions", {}).items():
        raw = _expect(toml, raw, ("actions", name), {"params", "doc", "class", "final"})
        if not isinstance(raw.get("final", False), bool):
            raise toml.fail(f"action {name}: `final` must be true or false", "actions", name)
        actions[_identifier(toml, name, "actions", name)] = Action(
            name,
            tuple(raw.get("params", ())),
            str(raw.get("doc", "")),
            raw.get("class"),
            raw.get("final", False),
        )
    if not actions:
        raise toml.fail("[actions] declares no actions", "actions")
    finals = [a.name for a in actions.values() if a.final]
    if len(finals) != 1:
        raise toml.fail(
            f"[actions] must mark exactly one action `final = true` (the task's last), got {finals}",
            "actions",
        )
    if "hold" in actions:
        raise toml.fail(
            "`hold` is every task's own action (no rule applies): do not declare it",
            "actions",
            "hold",
        )
    decision = _expect(toml, data.get("decision", {}), ("decision",), {"params"})
    params = {}
    for name, raw in decision.get("params", {}).items():
        raw = _expect(toml, raw, ("decision", "params", name), {"to", "doc"})
        params[_identifier(toml, name, "decision", name)] = Param(
            name, raw.get("to"), str(raw.get("doc", ""))
        )
    measures = {}
    for name, raw in data.get("measures", {}).items():
        raw = _expect(toml, raw, ("measures", name), {"of", "field", "to"})
        to = raw.get("to")
        measures[_identifier(toml, name, "measures", name)] = Measure(
            name,
            raw.get("of"),
            raw.get("field"),
            to if isinstance(to, str) else tuple(to or (0.0, 0.0)),
        )
    points = {}
    for name, raw in data.get("points", {}).items():
        raw = _expect(toml, raw, ("points", name), {"of", "field", "raise"})
        points[_identifier(toml, name, "points", name)] = Point(
            name,
            raw.get("of"),
            raw.get("field", name),
            tuple(float(v) if isinstance(v, int | float) else v for v in raw.get("raise", ())),
        )
    vocabulary = Vocabulary(
        name=_identifier(toml, task["name"], "task", "name"),
        version=str(task.get("version", "0")),
        title=str(task.get("title", task["name"])),
        description=str(task.get("description", "")),
        ontology=str(task.get("ontology", f"http://surgkb.org/ontology/{task['name']}.owl")),
        parts=parts,
        actions=actions,
        params=params,
        measures=measures,
        points=points,
        path=toml.path,
        progress_fact=task.get("progress"),
    )
    _check_references(toml, vocabulary)
    vocabulary.predicates = _predicates(toml, vocabulary)
    if (
        vocabulary.progress_fact is not None
        and vocabulary.progress_fact not in vocabulary.predicates
    ):
        raise toml.fail(
            f"[task] progress names no fact: {vocabulary.progress_fact!r}", "task", "progress"
        )
    vocabulary.constraints = _constraints(vocabulary)
    _make_records(vocabulary)
    return vocabulary


def _check_references(toml: _Toml, v: Vocabulary) -> None:
    lists = {n for n, p in v.parts.items() if p.kind == "list"}
    for part in v.parts.values():
        if part.kind == "refs" and part.to not in lists:
            raise toml.fail(
                f"part {part.name}: `to` must name a list part, got {part.to!r}",
                "observation",
                part.name,
            )
        for f in part.fields:
            if f.type in ("ref", "refs") and f.to not in lists:
                raise toml.fail(
                    f"field {part.name}.{f.name}: `to` must name a list part, got {f.to!r}",
                    "observation",
                    part.name,
                    "fields",
                    f.name,
                )
            if isinstance(f.default, str) and f.default not in {g.name for g in part.fields}:
                raise toml.fail(
                    f"field {part.name}.{f.name}: default names unknown field {f.default!r}",
                    "observation",
                    part.name,
                    "fields",
                    f.name,
                )
            for action in f.required_for or ():
                if action not in v.actions:
                    raise toml.fail(
                        f"field {part.name}.{f.name}: required_for names unknown action {action!r}",
                        "observation",
                        part.name,
                        "fields",
                        f.name,
                    )
    for action in v.actions.values():
        for param in action.params:
            if param not in v.params:
                raise toml.fail(
                    f"action {action.name}: unknown decision param {param!r} (declare it in [decision.params])",
                    "actions",
                    action.name,
                )
    for param in v.params.values():
        if param.to not in lists:
            raise toml.fail(
                f"decision param {param.name}: `to` must name a list part, got {param.to!r}",
                "decision",
                param.name,
            )
    for m in v.measures.values():
        part = v.parts.get(m.of)
        if (
            part is None
            or part.kind != "list"
            or m.field not in {f.name for f in part.fields if f.type == "point"}
        ):
            raise toml.fail(
                f"measure {m.name}: `of` must be a list part and `field` one of its points",
                "measures",
                m.name,
            )
        if isinstance(m.to, str) and (m.to not in v.parts or v.parts[m.to].kind != "point"):
            raise toml.fail(
                f"measure {m.name}: `to` must be [x, y] or a point part, got {m.to!r}",
                "measures",
                m.name,
            )
    for p in v.points.values():
        if p.of is None:
            if p.field not in v.parts or v.parts[p.field].kind != "point":
                raise toml.fail(
                    f"point {p.name}: without `of`, `field` must name a point part",
                    "points",
                    p.name,
                )
            continue
        part = v.parts.get(p.of)
        names = {f.name: f for f in part.fields} if part else {}
        if (
            part is None
            or part.kind != "list"
            or names.get(p.field) is None
            or names[p.field].type != "point"
        ):
            raise toml.fail(
                f"point {p.name}: `of` must be a list part and `field` one of its points",
                "points",
                p.name,
            )
        for amount in p.raise_by:
            if isinstance(amount, str) and (amount not in names or names[amount].type != "length"):
                raise toml.fail(
                    f"point {p.name}: `raise` names {amount!r}, not a length field",
                    "points",
                    p.name,
                )


def _sort_of(v: Vocabulary, f: Field) -> tuple[str, str | None, tuple[str, ...] | None]:
    if f.type == "bool":
        return ("enum", None, ("true", "false"))
    if f.type == "enum":
        return ("enum", None, f.values)
    if f.type == "action":
        return ("enum", None, v.executed_actions())
    return ("id", f.to, None)


def _predicates(toml: _Toml, v: Vocabulary) -> dict[str, Predicate]:
    found: dict[str, Predicate] = {}

    def add(pred: Predicate, *keys: str) -> None:
        if pred.name in found:
            raise toml.fail(f"fact {pred.name!r} is declared twice", *keys)
        found[pred.name] = pred

    for part in v.parts.values():
        keys = ("observation", part.name)
        if part.kind == "list":
            if part.fact:
                add(
                    Predicate(part.fact, ("id",), (part.name,), (None,), "member", part.name), *keys
                )
            for f in part.fields:
                if f.fact is None:
                    continue
                if f.type in ("point", "length"):
                    raise toml.fail(
                        f"field {part.name}.{f.name}: a {f.type} gives no fact",
                        *keys,
                        "fields",
                        f.name,
                    )
                if f.type == "bool":
                    pred = Predicate(
                        f.fact, ("id",), (part.name,), (None,), "field", part.name, f.name
                    )
                else:
                    sort, to, values = _sort_of(v, f)
                    pred = Predicate(
                        f.fact,
                        ("id", sort),
                        (part.name, to),
                        (None, values),
                        "field",
                        part.name,
                        f.name,
                        functional=f.type != "refs",
                        total=not f.optional and f.type != "refs",
                    )
                add(pred, *keys, "fields", f.name)
        elif part.kind == "record":
            for f in part.fields:
                if f.fact is None:
                    continue
                if f.type == "bool":
                    pred = Predicate(f.fact, (), (), (), "field", part.name, f.name)
                else:
                    sort, to, values = _sort_of(v, f)
                    pred = Predicate(
                        f.fact,
                        (sort,),
                        (to,),
                        (values,),
                        "field",
                        part.name,
                        f.name,
                        functional=f.type != "refs",
                        total=not (f.optional or part.optional) and f.type != "refs",
                    )
                add(pred, *keys, "fields", f.name)
            for fact, names in part.tuples:
                sorts = [_sort_of(v, part.field(n)) for n in names]
                add(
                    Predicate(
                        fact,
                        tuple(s[0] for s in sorts),
                        tuple(s[1] for s in sorts),
                        tuple(s[2] for s in sorts),
                        "tuple",
                        part.name,
                        functional=True,
                        total=not part.optional,
                    ),
                    *keys,
                )
        elif part.kind == "refs":
            if part.fact:
                add(
                    Predicate(
                        part.fact,
                        ("int", "id"),
                        (None, part.to),
                        (None, None),
                        "list",
                        part.name,
                        functional=True,
                    ),
                    *keys,
                )
            if part.given:
                add(Predicate(part.given, (), (), (), "given", part.name), *keys)
        elif part.kind == "bool" and part.fact:
            add(
                Predicate(
                    part.fact,
                    ("enum",),
                    (None,),
                    (("true", "false"),),
                    "flag",
                    part.name,
                    functional=True,
                    total=not part.optional,
                ),
                *keys,
            )
    for m in v.measures.values():
        add(
            Predicate(
                m.name,
                ("id", "int"),
                (m.of, None),
                (None, None),
                "measure",
                m.of,
                functional=True,
                total=True,
            ),
            "measures",
            m.name,
        )
    return found


def _constraints(v: Vocabulary) -> list[Constraint]:
    found = []
    for part in v.parts.values():
        if part.kind == "list":
            if part.duplicate:
                found.append(Constraint("duplicate", part.name, part.duplicate, part.key))
            if part.keys is not None and part.exact:
                found.append(Constraint("exact", part.name, part.exact, part.key, keys=part.keys))
            for f in part.fields:
                if f.type in ("ref", "refs") and f.unknown:
                    found.append(Constraint("unknown_item", part.name, f.unknown, f.name, f.to))
                if f.type == "refs" and f.repeated:
                    found.append(Constraint("repeated_item", part.name, f.repeated, f.name, f.to))
                if f.type == "refs" and part.nonempty:
                    found.append(Constraint("nonempty", part.name, part.nonempty, f.name))
        elif part.kind == "record":
            for f in part.fields:
                if f.type in ("ref", "refs") and f.unknown:
                    found.append(Constraint("unknown", part.name, f.unknown, f.name, f.to))
        elif part.kind == "refs":
            if part.unknown:
                found.append(Constraint("unknown", part.name, part.unknown, None, part.to))
            if part.repeated:
                found.append(Constraint("repeated", part.name, part.repeated, None, part.to))
            if part.omitted:
                found.append(Constraint("omitted", part.name, part.omitted, None, part.to))
    return found


def _class_name(name: str) -> str:
    return "".join(word.capitalize() for word in name.split("_"))


def _make_records(v: Vocabulary) -> None:
    """The frozen dataclasses of a parsed observation: one per record/list part."""
    for part in v.parts.values():
        if part.kind in ("record", "list"):
            v.records[part.name] = dataclasses.make_dataclass(
                part.cls or _class_name(part.name),
                [(f.name, Any) for f in part.fields],
                frozen=True,
                namespace={"__module__": f"knowledge.tasks.{v.name}"},
            )
    v.observation_class = dataclasses.make_dataclass(
        f"{_class_name(v.name)}Observation",
        [(name, Any, dataclasses.field(default=None)) for name in v.parts],
        bases=(Observation,),
        frozen=True,
        namespace={"task": v.name, "__module__": f"knowledge.tasks.{v.name}"},
    )
