"""``GET /v1/backends``: what each served reasoner is."""

from __future__ import annotations

from fastapi import APIRouter

from service.deps import ReasonersDep
from service.schemas import BackendInfo

router = APIRouter(prefix="/backends", tags=["backends"])


@router.get("", summary="The served reasoning backends", response_model_exclude_none=True)
def list_backends(reasoners: ReasonersDep) -> list[BackendInfo]:
    """Name, version and mode of each backend; `available: false` with the reason otherwise."""
    return [BackendInfo(**info) for info in reasoners.describe()]
