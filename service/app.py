"""The FastAPI application: ``create_app(settings=None)``.

Every decision runs under the per-decision deadline (``service.reasoning``): a
slow Pellet decision on its backend's own thread, which ``/v1/decide`` and
``/v1/compare`` await, so it never blocks the event loop; a clingo decision
(about a millisecond) inline, on the event loop itself. The session routes
(plain ``def``, on FastAPI's thread pool, because they also use SQLite) wait
for either.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib import metadata

from fastapi import Depends, FastAPI
from fastapi.openapi.utils import get_openapi
from starlette.concurrency import run_in_threadpool
from starlette.routing import compile_path

from knowledge.tasks import installed_tasks
from knowledge.types import DEFAULT_TASK
from service.deps import Decider, require_token
from service.metrics import Metrics
from service.middleware import RequestMiddleware
from service.observations import TaskModels
from service.problems import install_problem_handlers, move_problem_schemas, problem_responses
from service.reasoning import Reasoners
from service.routers import backends, decisions, health, sessions, tasks
from service.settings import Settings
from service.store import Store

DESCRIPTION = """\
Task-level reasoning for surgical training tasks (peg-and-ring, and every task package
installed: `GET /v1/tasks`): post the observed facts, get the next action and the rule
that chose it, from an OWL 2 + SWRL (Pellet) or an ASP (clingo) backend. Sessions keep an
episode's order, retry budget and trace.

Every error is an RFC 9457 `application/problem+json` body. When `SURGKB_TOKEN`
is set, `/v1/*` needs `Authorization: Bearer <token>`.
"""


def _version() -> str:
    try:
        return metadata.version("surgkb")
    except metadata.PackageNotFoundError:
        return "0"


def create_app(settings: Settings | None = None, *, reasoners: Reasoners | None = None) -> FastAPI:
    """Build the service.

    Parameters
    ----------
    settings : Settings, optional
        Default: read from the environment (``SURGKB_*``).
    reasoners : Reasoners, optional
        Backends to use instead of building the configured ones (tests share one
        warm JVM this way); the app then neither starts nor closes them.
    """
    settings = settings or Settings()
    owns_reasoners = reasoners is None
    if reasoners is None:
        reasoners = Reasoners(
            settings.backends,
            settings.decision_timeout,
            inline=settings.inline_backends,
            options=settings.backend_options,
        )
    store = Store(settings.db_path)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if owns_reasoners:
            await run_in_threadpool(reasoners.start)
        try:
            yield
        finally:
            if owns_reasoners:
                await run_in_threadpool(reasoners.close)
            store.close()

    app = FastAPI(
        title="surgkb",
        version=_version(),
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.reasoners = reasoners
    app.state.store = store
    app.state.metrics = Metrics()
    app.state.task_models = TaskModels(installed_tasks())
    app.state.decider = Decider(reasoners, app.state.metrics)
    install_problem_handlers(app)
    route_templates: dict = {}
    app.add_middleware(
        RequestMiddleware,
        max_body_bytes=settings.max_body_bytes,
        metrics=app.state.metrics,
        route_templates=route_templates,
    )

    guarded = settings.token is not None
    # Routes match in the order they are included: the decisions, the hot path, first.
    for module in (decisions, sessions, backends, tasks):
        app.include_router(
            module.router,
            prefix="/v1",
            dependencies=[Depends(require_token)] if guarded else [],
            responses=problem_responses(401) if guarded else {},
        )
        route_templates.update({id(route): "/v1" + route.path for route in module.router.routes})
    app.include_router(health.router)
    route_templates.update({id(route): route.path for route in health.router.routes})

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
            )
            move_problem_schemas(schema)
            document_observations(schema, app.state.task_models)
            # Document only the backends this instance serves.
            components = schema.get("components", {}).get("schemas", {})
            if "BackendName" in components:
                components["BackendName"]["enum"] = list(reasoners.names)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

    def allowed_methods(path: str) -> list[str]:
        """The documented methods of the path template ``path`` matches (405's Allow)."""
        for template, operations in app.openapi()["paths"].items():
            if compile_path(template)[0].match(path):
                return sorted(method.upper() for method in operations)
        return []

    app.state.allowed_methods = allowed_methods
    return app


def document_observations(schema: dict, models: TaskModels) -> None:
    """Put each installed task's observation schema where requests carry observations.

    ``POST /v1/decide`` and ``/v1/compare`` take one of the bodies ``{"task": T,
    "observation": <T's observation>}`` (``task`` may be left out for peg_and_ring), a
    session's observation is one of the tasks' (its session's, checked by the route), and
    a trace item holds the observation as it was decided.
    """
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    refs = {}
    for name, model in models.models.items():
        found = model.model_json_schema(ref_template="#/components/schemas/{model}")
        components.update(found.pop("$defs", {}))
        components[model.__name__] = found
        refs[name] = {"$ref": f"#/components/schemas/{model.__name__}"}
    any_observation = {"oneOf": list(refs.values())} if len(refs) > 1 else next(iter(refs.values()))
    for body in ("DecideIn", "CompareIn"):
        base = components.get(body)
        if base is None:
            continue
        variants = []
        for name, ref in refs.items():
            properties = {**base["properties"], "task": {"const": name}, "observation": ref}
            required = ["observation", *[r for r in base.get("required", []) if r != "observation"]]
            if name != DEFAULT_TASK:
                required.append("task")
            variants.append(
                {
                    "type": "object",
                    "properties": properties,
                    "required": required,
                    "additionalProperties": False,
                }
            )
        components[body] = {"title": body, "oneOf": variants} if len(variants) > 1 else variants[0]
    if "TraceItem" in components:
        components["TraceItem"]["properties"]["observation"] = {
            **any_observation,
            "description": "as the reasoner saw it",
        }
    for path in schema.get("paths", {}).values():
        post = path.get("post", {})
        if post.get("operationId", "").startswith("post_observation"):
            post["requestBody"]["content"]["application/json"]["schema"] = any_observation
