"""Shared backends for the knowledge tests: one warm instance per backend per session."""

from __future__ import annotations

import importlib

import pytest

from knowledge.backends import create_backend


def _owl_importable() -> bool:
    try:
        importlib.import_module("knowledge.owl.backend")
    except ModuleNotFoundError as exc:
        if exc.name in ("knowledge.owl", "knowledge.owl.backend"):
            return False
        raise
    return True


OWL_IMPORTABLE = _owl_importable()
BACKEND_NAMES = ["asp", "owl"]


@pytest.fixture(scope="session")
def asp_backend():
    backend = create_backend("asp")
    yield backend
    backend.close()


@pytest.fixture(scope="session")
def owl_backend():
    if not OWL_IMPORTABLE:
        pytest.skip("knowledge.owl is not importable yet")
    backend = create_backend("owl", mode="warm")
    yield backend
    backend.close()


@pytest.fixture(params=BACKEND_NAMES)
def backend(request):
    """Each registered backend in turn (warm, shared); owl skips until it is importable."""
    return request.getfixturevalue(f"{request.param}_backend")
