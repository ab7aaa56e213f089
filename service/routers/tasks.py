"""``GET /v1/tasks`` and ``GET /v1/tasks/{task}``: the installed tasks."""

from __future__ import annotations

from fastapi import APIRouter

from service.deps import TaskModelsDep
from service.problems import problem_responses
from service.schemas import TaskOut, TaskSummary

router = APIRouter(prefix="/tasks", tags=["tasks"])


@router.get("", summary="The installed tasks")
def list_tasks(models: TaskModelsDep) -> list[TaskSummary]:
    """Name, version, the number of rules and the actions of each installed task."""
    return [TaskSummary(**task.info()) for task in models.tasks.values()]


@router.get(
    "/{task}",
    summary="One task: its observation schema, actions and rules",
    responses=problem_responses(404),
)
def get_task(task: str, models: TaskModelsDep) -> TaskOut:
    """The JSON Schema its observations must match, its actions, the Decision's parameters
    and its rule source as written (rules.kb)."""
    found = models.task(task)
    vocabulary = found.vocabulary
    return TaskOut(
        **found.info(),
        observation_schema=models.models[task].model_json_schema(),
        parameters={name: param.to for name, param in vocabulary.params.items()},
        rules_text=found.model.source.path.read_text(encoding="utf-8"),
    )
