"""The ASGI middleware in front of every route: request id, body limit, access log, metrics.

A pure ASGI middleware (no ``BaseHTTPMiddleware``): it reads the request body
once, up to the limit, and answers 413 before any route runs when the body is
larger; otherwise it replays the body to the app unchanged.
"""

from __future__ import annotations

import logging
import re
import time
import uuid

from starlette.datastructures import Headers, MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.logs import reset_request_id, set_request_id
from service.metrics import Metrics
from service.problems import ProblemError, problem_response

access_log = logging.getLogger("service.access")

_REQUEST_ID = re.compile(r"^[A-Za-z0-9._-]{1,64}$")
REQUEST_ID_HEADER = "X-Request-ID"


class BodyTooLarge(Exception):
    """The request body exceeds the limit."""


class RequestMiddleware:
    """Request id, body limit, one JSON access-log line and metrics per request.

    Parameters
    ----------
    app : ASGI app
    max_body_bytes : int
        Larger request bodies are answered with a 413 problem.
    metrics : Metrics
        Where answered requests are counted.
    route_templates : dict
        ``id(route)`` -> the route's full path template (the metrics' ``route`` label);
        requests that match no route are labelled ``unmatched``.
    """

    def __init__(
        self, app: ASGIApp, *, max_body_bytes: int, metrics: Metrics, route_templates: dict
    ) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.metrics = metrics
        self.route_templates = route_templates

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        incoming = headers.get(REQUEST_ID_HEADER, "")
        request_id = incoming if _REQUEST_ID.fullmatch(incoming) else uuid.uuid4().hex
        token = set_request_id(request_id)
        started = time.perf_counter()
        status = 500

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                MutableHeaders(scope=message)[REQUEST_ID_HEADER] = request_id
            await send(message)

        try:
            try:
                body = await self._read_body(headers, receive)
            except BodyTooLarge:
                problem = ProblemError(
                    413,
                    f"request body over {self.max_body_bytes} bytes",
                    title="Content Too Large",
                )
                response = problem_response(scope["path"], problem)
                await response(scope, receive, send_with_id)
                return
            await self.app(scope, _replay(body, receive), send_with_id)
        finally:
            seconds = time.perf_counter() - started
            template = self.route_templates.get(id(scope.get("route")), "unmatched")
            self.metrics.observe_request(scope["method"], template, status, seconds)
            if access_log.isEnabledFor(logging.INFO):
                access_log.info(
                    "request",
                    extra={
                        "method": scope["method"],
                        "path": scope["path"],
                        "route": template,
                        "status": status,
                        "duration_ms": round(1e3 * seconds, 3),
                        "client": (scope.get("client") or ("", 0))[0],
                    },
                )
            reset_request_id(token)

    async def _read_body(self, headers: Headers, receive: Receive) -> bytes:
        declared = headers.get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_body_bytes:
            raise BodyTooLarge
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                break
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_body_bytes:
                raise BodyTooLarge
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        return b"".join(chunks)


def _replay(body: bytes, receive: Receive) -> Receive:
    """A ``receive`` that yields ``body`` once, then defers to the real one."""
    sent = False

    async def replay() -> Message:
        nonlocal sent
        if sent:
            return await receive()
        sent = True
        return {"type": "http.request", "body": body, "more_body": False}

    return replay
