"""One seam for the task reasoners: the ``ReasoningBackend`` protocol and its registry.

``create_backend("asp")`` or ``create_backend("owl", mode="warm")`` imports the
backend's module only then, so a missing optional dependency (clingo, owlready2,
JPype) turns into :class:`~knowledge.types.BackendUnavailable` with the install
hint, and never breaks the other backend.
"""

from __future__ import annotations

import importlib
from typing import Protocol, runtime_checkable

from knowledge.types import BackendUnavailable, Decision, Observation


@runtime_checkable
class ReasoningBackend(Protocol):
    """A task-level reasoner over plain values, for every installed task.

    ``decide`` takes the observation of any installed task (``observation.task``) and
    enforces its own deadline (an absolute ``time.monotonic()`` instant, None for no
    limit): it raises ``DecisionTimeout`` once the deadline passed and stays usable.
    """

    name: str
    mode: str

    def decide(self, observation: Observation, *, deadline: float | None = None) -> Decision:
        """The next action; raises ``InconsistentObservation`` naming the conflicts."""
        ...

    def check(self, observation: Observation) -> tuple[str, ...]:
        """The conflicting facts of the observation; empty when it is consistent."""
        ...

    def info(self) -> dict:
        """``{"name", "mode", "version", ...}``."""
        ...

    def close(self) -> None:
        """Release the backend's resources."""
        ...


#: name -> ("module:Class", install hint). Imported lazily by :func:`create_backend`.
BACKENDS: dict[str, tuple[str, str]] = {
    "asp": ("knowledge.asp.backend:AspBackend", "pip install 'surgkb[asp]'"),
    "owl": ("knowledge.owl.backend:OwlBackend", "pip install 'surgkb[owl]'"),
}


def backend_class(name: str) -> type:
    """Import and return the class registered under ``name``.

    Raises
    ------
    ValueError
        for an unknown ``name``.
    BackendUnavailable
        when the backend or one of its dependencies cannot be imported.
    """
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {sorted(BACKENDS)}, got {name!r}")
    target, hint = BACKENDS[name]
    module_name, class_name = target.split(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        missing = getattr(exc, "name", None) or str(exc)
        raise BackendUnavailable(
            f"backend {name!r} is unavailable: cannot import {missing}", hint
        ) from exc
    return getattr(module, class_name)


def create_backend(name: str, **options) -> ReasoningBackend:
    """Build the backend registered under ``name`` (e.g. ``mode="warm"|"cold"``).

    Raises
    ------
    ValueError
        for an unknown ``name`` or option value.
    BackendUnavailable
        with the install hint when a dependency is missing.
    """
    return backend_class(name)(**options)
