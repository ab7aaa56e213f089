"""Every error leaves the service as one RFC 9457 ``application/problem+json`` body.

``ProblemError`` is raised by the routes; the handlers registered by
``install_problem_handlers`` turn it, FastAPI's validation errors, Starlette's
HTTP errors and the knowledge layer's exceptions into a ``Problem``.
``problem_responses`` documents the same shapes, with examples, in OpenAPI.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from knowledge.types import (
    BackendUnavailable,
    DecisionTimeout,
    InconsistentObservation,
    InvalidObservation,
)
from service.logs import current_request_id
from service.observations import public_location

logger = logging.getLogger(__name__)

PROBLEM_MEDIA_TYPE = "application/problem+json"
_TYPE_PREFIX = "urn:surgkb:problem:"
INVALID_REQUEST = _TYPE_PREFIX + "invalid-request"
INCONSISTENT_OBSERVATION = _TYPE_PREFIX + "inconsistent-observation"
DECISION_TIMEOUT = _TYPE_PREFIX + "decision-timeout"
BACKEND_UNAVAILABLE = _TYPE_PREFIX + "backend-unavailable"
NOT_READY = _TYPE_PREFIX + "not-ready"


class FieldError(BaseModel):
    """One schema-level problem of the request, at a dotted/indexed field path."""

    field: str = Field(examples=["observation.rings[0].color"])
    message: str = Field(examples=["String should match pattern '^[a-z][a-z0-9_]{0,31}$'"])


class Problem(BaseModel):
    """RFC 9457 problem details, with the extension members this service uses."""

    model_config = ConfigDict(extra="allow")

    type: str = Field("about:blank", description="URI naming the kind of problem")
    title: str = Field(description="short summary of the kind of problem")
    status: int = Field(ge=400, le=599, description="the HTTP status code")
    detail: str | None = Field(None, description="explanation of this occurrence")
    instance: str | None = Field(None, description="the request path of this occurrence")
    request_id: str | None = Field(None, description="the X-Request-ID of the request")
    errors: list[FieldError] | None = Field(None, description="fields that failed validation")
    conflicts: list[str] | None = Field(None, description="facts of the observation in conflict")
    hint: str | None = Field(None, description="how to fix a missing dependency")


class ProblemError(Exception):
    """An error the service answers with a problem body.

    Parameters
    ----------
    status : int
        HTTP status code.
    detail : str
        What went wrong in this request.
    type_ : str
        Problem type URI; ``about:blank`` means "see the status code".
    headers : mapping, optional
        Extra response headers (``Retry-After``, ``WWW-Authenticate``, ...).
    **extensions
        Extension members (``errors``, ``conflicts``, ``hint``).
    """

    def __init__(
        self,
        status: int,
        detail: str,
        *,
        type_: str = "about:blank",
        title: str | None = None,
        headers: dict[str, str] | None = None,
        **extensions: Any,
    ) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail
        self.type = type_
        self.title = title or HTTPStatus(status).phrase
        self.headers = headers or {}
        self.extensions = extensions


def field_path(location: Sequence[str | int]) -> str:
    """``("observation", "items", 0, "id")`` -> ``"observation.items[0].id"``."""
    path = ""
    for part in location:
        if isinstance(part, int):
            path += f"[{part}]"
        else:
            path += f".{part}" if path else str(part)
    return path


def invalid_request(
    errors: Iterable[dict], detail: str = "the request is not valid"
) -> ProblemError:
    """A 422 problem listing ``errors`` as ``[{"field", "message"}]``."""
    return ProblemError(
        422, detail, type_=INVALID_REQUEST, title="Invalid request", errors=list(errors)
    )


def retry_after(seconds: float) -> dict[str, str]:
    """A ``Retry-After`` header of at least one whole second."""
    return {"Retry-After": str(max(1, math.ceil(seconds)))}


def problem_from_knowledge(exc: Exception, *, timeout: float = 1.0) -> ProblemError:
    """The problem for an exception raised by the knowledge layer."""
    if isinstance(exc, InconsistentObservation):
        return ProblemError(
            422,
            "the observation states facts that cannot all hold",
            type_=INCONSISTENT_OBSERVATION,
            title="Inconsistent observation",
            conflicts=list(exc.conflicts),
        )
    if isinstance(exc, InvalidObservation):
        return invalid_request(exc.errors, "the observation is not valid")
    if isinstance(exc, DecisionTimeout):
        return ProblemError(
            503,
            str(exc) or "the reasoner did not decide within the deadline",
            type_=DECISION_TIMEOUT,
            title="Decision timed out",
            headers=retry_after(timeout),
        )
    if isinstance(exc, BackendUnavailable):
        return ProblemError(
            503,
            str(exc),
            type_=BACKEND_UNAVAILABLE,
            title="Backend unavailable",
            headers=retry_after(30),
            hint=exc.hint or None,
        )
    raise TypeError(f"exc must be a knowledge-layer error, got {type(exc).__name__}")


def problem_response(instance: str, problem: ProblemError) -> JSONResponse:
    """Render ``problem`` (which happened at path ``instance``) as problem+json."""
    body = Problem(
        type=problem.type,
        title=problem.title,
        status=problem.status,
        detail=problem.detail,
        instance=instance,
        request_id=current_request_id(),
        **problem.extensions,
    )
    return JSONResponse(
        body.model_dump(exclude_none=True),
        status_code=problem.status,
        headers=problem.headers,
        media_type=PROBLEM_MEDIA_TYPE,
    )


def install_problem_handlers(app: FastAPI) -> None:
    """Register the handlers that make every error a problem body."""

    async def on_problem(request: Request, exc: ProblemError) -> JSONResponse:
        return problem_response(request.url.path, exc)

    async def on_validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = []
        for error in exc.errors():
            location = public_location(error.get("loc", ()))
            if location[:1] == ["body"]:
                location = location[1:]
            if error.get("type") == "json_invalid":
                location = ["body"]
            errors.append({"field": field_path(location) or "body", "message": error["msg"]})
        return problem_response(request.url.path, invalid_request(errors))

    async def on_http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        phrase = HTTPStatus(exc.status_code).phrase
        detail = exc.detail if exc.detail and exc.detail != phrase else None
        headers = dict(exc.headers or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(request.app.state.allowed_methods(request.url.path))
        problem = ProblemError(exc.status_code, detail or phrase, headers=headers)
        return problem_response(request.url.path, problem)

    async def on_knowledge(request: Request, exc: Exception) -> JSONResponse:
        timeout = request.app.state.settings.decision_timeout
        return problem_response(request.url.path, problem_from_knowledge(exc, timeout=timeout))

    async def on_unexpected(request: Request, exc: Exception) -> JSONResponse:
        logger.exception("unexpected error on %s %s", request.method, request.url.path)
        problem = ProblemError(500, "unexpected error in the service; see its logs")
        return problem_response(request.url.path, problem)

    app.add_exception_handler(ProblemError, on_problem)
    app.add_exception_handler(RequestValidationError, on_validation)
    app.add_exception_handler(StarletteHTTPException, on_http)
    for kind in (InconsistentObservation, InvalidObservation, DecisionTimeout, BackendUnavailable):
        app.add_exception_handler(kind, on_knowledge)
    app.add_exception_handler(Exception, on_unexpected)


_EXAMPLES: dict[int, dict[str, dict]] = {
    400: {
        "unparseable body": {
            "type": "about:blank",
            "title": "Bad Request",
            "status": 400,
            "detail": "There was an error parsing the body",
            "instance": "/v1/decide",
        }
    },
    401: {
        "missing token": {
            "type": "about:blank",
            "title": "Unauthorized",
            "status": 401,
            "detail": "this endpoint needs 'Authorization: Bearer <token>'",
            "instance": "/v1/decide",
        }
    },
    404: {
        "unknown session": {
            "type": "about:blank",
            "title": "Not Found",
            "status": 404,
            "detail": "no session 6f1c2a",
            "instance": "/v1/sessions/6f1c2a",
        }
    },
    413: {
        "body too large": {
            "type": "about:blank",
            "title": "Content Too Large",
            "status": 413,
            "detail": "request body over 1048576 bytes",
            "instance": "/v1/decide",
        }
    },
    422: {
        "invalid field": {
            "type": INVALID_REQUEST,
            "title": "Invalid request",
            "status": 422,
            "detail": "the request is not valid",
            "instance": "/v1/decide",
            "errors": [
                {
                    "field": "observation.rings[0].color",
                    "message": "String should match pattern '^[a-z][a-z0-9_]{0,31}$'",
                }
            ],
        },
        "inconsistent observation": {
            "type": INCONSISTENT_OBSERVATION,
            "title": "Inconsistent observation",
            "status": 422,
            "detail": "the observation states facts that cannot all hold",
            "instance": "/v1/decide",
            "conflicts": ["ring red is on_peg and tracked in the gripper"],
        },
    },
    503: {
        "decision timed out": {
            "type": DECISION_TIMEOUT,
            "title": "Decision timed out",
            "status": 503,
            "detail": "backend owl did not decide within 2.0 s",
            "instance": "/v1/decide",
        },
        "backend unavailable": {
            "type": BACKEND_UNAVAILABLE,
            "title": "Backend unavailable",
            "status": 503,
            "detail": "backend owl is unavailable: Java not found",
            "instance": "/v1/decide",
            "hint": "pip install 'surgkb[owl]'",
        },
    },
}

_DESCRIPTIONS = {
    400: "The body could not be parsed (e.g. not UTF-8).",
    401: "Missing or wrong bearer token (only when SURGKB_TOKEN is set).",
    404: "No such resource.",
    413: "Request body larger than SURGKB_MAX_BODY_BYTES (1 MiB).",
    422: "Invalid request (`errors` names the fields) or inconsistent observation "
    "(`conflicts` names the facts).",
    503: "The decision missed its deadline (SURGKB_DECISION_TIMEOUT) or the backend is "
    "unavailable; retry after `Retry-After` seconds.",
}

_HEADERS = {
    401: {"WWW-Authenticate": {"description": "`Bearer`", "schema": {"type": "string"}}},
    503: {"Retry-After": {"description": "seconds to wait", "schema": {"type": "string"}}},
}


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for ``statuses``, with problem examples."""
    return {status: {"model": Problem, **problem_entry(status)} for status in statuses}


def problem_entry(status: int) -> dict[str, Any]:
    """The OpenAPI response object of ``status`` (without its schema)."""
    entry: dict[str, Any] = {
        "description": _DESCRIPTIONS[status],
        "content": {PROBLEM_MEDIA_TYPE: {"examples": _named_examples(status)}},
    }
    if status in _HEADERS:
        entry["headers"] = _HEADERS[status]
    return entry


def _named_examples(status: int) -> dict[str, dict]:
    return {name: {"summary": name, "value": value} for name, value in _EXAMPLES[status].items()}


def move_problem_schemas(openapi: dict) -> dict:
    """Document error responses as ``application/problem+json`` only.

    FastAPI files an error response's model under ``application/json``, and
    its default 422 as ``HTTPValidationError``; the service answers every error
    with a ``Problem`` of media type problem+json, so the document says that.
    """
    for path_item in openapi.get("paths", {}).values():
        for operation in path_item.values():
            for status, response in operation.get("responses", {}).items():
                content = response.get("content", {})
                if int(status) < 400 or "application/json" not in content:
                    continue
                schema = content.pop("application/json").get("schema")
                if schema == {"$ref": "#/components/schemas/HTTPValidationError"}:
                    response.update(problem_entry(int(status)))
                    content = response["content"]
                    schema = {"$ref": "#/components/schemas/Problem"}
                content.setdefault(PROBLEM_MEDIA_TYPE, {})["schema"] = schema
    schemas = openapi.get("components", {}).get("schemas", {})
    for unused in ("HTTPValidationError", "ValidationError"):
        schemas.pop(unused, None)
    return openapi
