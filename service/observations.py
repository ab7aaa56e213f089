"""Each installed task's pydantic observation model, made from its vocabulary.

:func:`observation_model` mirrors :class:`knowledge.vocabulary.Vocabulary`'s parser in
pydantic, field by field, so the OpenAPI document says exactly what a task's
observation may hold (identifier patterns, bounds, which fields of the last action an
action needs); :class:`TaskModels` keeps one per installed task, validates a request's
observation with its task's model (errors point at fields) and converts it to the
knowledge layer's value (``to_domain``).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    StrictBool,
    ValidationError,
    WithJsonSchema,
    create_model,
)

from knowledge.tasks import Task
from knowledge.types import InvalidObservation, Observation
from knowledge.vocabulary import IDENTIFIER, MAX_COORDINATE, MAX_ITEMS, Part, Vocabulary
from knowledge.vocabulary import Field as VocabularyField

Identifier = Annotated[str, Strict(), Field(pattern=IDENTIFIER.pattern, examples=["item_1"])]
Coordinate = Annotated[
    float, Strict(), Field(ge=-MAX_COORDINATE, le=MAX_COORDINATE, allow_inf_nan=False)
]
Length = Annotated[float, Strict(), Field(gt=0, le=MAX_COORDINATE, allow_inf_nan=False)]


# Three numbers as plain `items`, which every OpenAPI tool reads (schemathesis rejects
# pydantic's `prefixItems` inside `anyOf`).
Point = Annotated[
    tuple[Coordinate, Coordinate, Coordinate],
    WithJsonSchema(
        {
            "type": "array",
            "items": {"type": "number", "minimum": -MAX_COORDINATE, "maximum": MAX_COORDINATE},
            "minItems": 3,
            "maxItems": 3,
            "description": "metres in the robot base frame",
        }
    ),
]
_FORBID = ConfigDict(extra="forbid")


def _field_type(v: Vocabulary, f: VocabularyField) -> Any:
    if f.type == "bool":
        return StrictBool
    if f.type == "enum":
        return Literal[f.values]  # type: ignore[valid-type]
    if f.type == "action":
        return Literal[v.executed_actions()]  # type: ignore[valid-type]
    if f.type in ("id", "ref"):
        return Identifier
    if f.type == "refs":
        return Annotated[list[Identifier], Field(max_length=MAX_ITEMS)]
    if f.type == "point":
        return Point
    return Length


def _fields(
    v: Vocabulary, part: Part, required: set[str] = frozenset(), forbidden: set[str] = frozenset()
) -> dict:
    fields = {}
    for f in part.fields:
        kind = _field_type(v, f)
        if f.name in forbidden:
            fields[f.name] = (None, Field(None, description=f.doc or None))
        elif f.optional and f.name not in required:
            fields[f.name] = (kind | None, Field(None, description=f.doc or None))
        else:
            fields[f.name] = (kind, Field(description=f.doc or None))
    return fields


def _class(v: Vocabulary, name: str) -> str:
    return "".join(w.capitalize() for w in f"{v.name}_{name}".split("_"))


def _record_model(v: Vocabulary, part: Part) -> Any:
    """A record's model: with fields required for some actions only, a union discriminated
    by the action's name (one variant per set of actions that need the same fields)."""
    action = next((f for f in part.fields if f.type == "action"), None)
    conditional = [f for f in part.fields if f.required_for is not None]
    if action is None or not conditional:
        return create_model(
            _class(v, part.name), __config__=_FORBID, __doc__=part.doc or None, **_fields(v, part)
        )
    groups: dict[tuple, list[str]] = {}
    for name in v.executed_actions():
        need = tuple(f.name for f in conditional if name in f.required_for)
        groups.setdefault(need, []).append(name)
    variants = []
    for i, (need, names) in enumerate(groups.items()):
        fields = _fields(v, part, set(need), {f.name for f in conditional} - set(need))
        fields[action.name] = (Literal[tuple(names)], Field(description=action.doc or None))  # type: ignore[valid-type]
        variants.append(create_model(f"{_class(v, part.name)}{i}", __config__=_FORBID, **fields))
    if len(variants) == 1:
        return variants[0]
    union = variants[0]
    for variant in variants[1:]:
        union = union | variant
    return Annotated[union, Field(discriminator=action.name)]


def observation_model(v: Vocabulary) -> type[BaseModel]:
    """The pydantic model of task ``v``'s observation JSON."""
    fields: dict[str, Any] = {
        "task": (Literal[v.name] | None, Field(None, description="this task"))
    }  # type: ignore[valid-type]
    for part in v.parts.values():
        if part.kind == "record":
            kind: Any = _record_model(v, part)
        elif part.kind == "list":
            kind = Annotated[list[_record_model(v, part)], Field(max_length=MAX_ITEMS)]
        elif part.kind == "refs":
            kind = Annotated[list[Identifier], Field(max_length=MAX_ITEMS)]
        elif part.kind == "point":
            kind = Point
        else:
            kind = StrictBool
        description = part.doc or None
        fields[part.name] = (
            (kind | None, Field(None, description=description))
            if part.optional
            else (kind, Field(description=description))
        )
    return create_model(
        f"{_class(v, 'observation')}",
        __config__=ConfigDict(extra="forbid", title=f"{v.title} observation ({v.name})"),
        __doc__=v.description or None,
        **fields,
    )


def public_location(location, tags: dict[str, set[str]] | None = None) -> list[str | int]:
    """Drop the union tags pydantic inserts in error locations: the discriminator value
    after a record whose model is a discriminated union (``last_action.end.ring``)."""
    cleaned: list[str | int] = []
    for part in location:
        if tags and cleaned and part in tags.get(cleaned[-1], ()):
            continue
        cleaned.append(part)
    return cleaned


class TaskModels:
    """The observation model of every installed task."""

    def __init__(self, tasks: dict[str, Task]) -> None:
        self.tasks = tasks
        self.models = {name: observation_model(task.vocabulary) for name, task in tasks.items()}
        #: per task, the records whose model is discriminated by the action: their tags
        self.tags = {
            name: {
                part.name: set(task.vocabulary.executed_actions())
                for part in task.vocabulary.parts.values()
                if part.kind == "record" and any(f.required_for is not None for f in part.fields)
            }
            for name, task in tasks.items()
        }

    def task(self, name: str) -> Task:
        """The installed task ``name``; a 404 problem for another."""
        from service.problems import ProblemError

        if name not in self.tasks:
            raise ProblemError(
                404, f"no task {name!r} is installed; installed: {', '.join(self.tasks)}"
            )
        return self.tasks[name]

    def to_domain(self, task: str, data: Any, prefix: tuple = ()) -> Observation:
        """``data`` validated with ``task``'s model, as the knowledge layer's Observation.

        Raises
        ------
        InvalidObservation
            with every problem at its field path (under ``prefix``).
        """
        self.task(task)
        try:
            model = self.models[task].model_validate(data)
        except ValidationError as exc:
            raise InvalidObservation(
                [
                    {
                        "field": _path((*prefix, *public_location(e["loc"], self.tags[task]))),
                        "message": e["msg"],
                    }
                    for e in exc.errors()
                ]
            ) from None
        return Observation.from_json(model.model_dump(mode="json", exclude={"task"}), task=task)


def _path(location) -> str:
    path = ""
    for part in location:
        path += f"[{part}]" if isinstance(part, int) else (f".{part}" if path else str(part))
    return path
