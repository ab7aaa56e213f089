"""The installed tasks: the packages in this folder, and any folder named by
``SURGKB_TASK_DIRS`` (``os.pathsep``-separated) or :func:`add_task_dir` (``--task-dir``).

A task package is a folder holding ``vocabulary.toml`` and ``rules.kb`` (the sources),
``task.lp`` and ``task.owl`` (generated from them by ``surgkb task compile``), and the
Python modules ``checker.py`` (the hand-written oracle), ``scenarios.py`` and
``space.py`` (scripted episodes and the finite state space of its tests). A named folder
is either such a package or a folder of packages. A package that fails to load is
reported with its file, line and reason (:func:`task_errors`) and never stops the
others from loading.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import sys
import threading
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

from knowledge.compiler.model import TaskModel, load_model
from knowledge.types import DEFAULT_TASK, TaskFileError, UnknownTask
from knowledge.vocabulary import Vocabulary

logger = logging.getLogger(__name__)

BUILTIN = Path(__file__).parent
__all__ = [
    "DEFAULT_TASK",
    "Task",
    "add_task_dir",
    "get_task",
    "installed_tasks",
    "reload_tasks",
    "task_errors",
]
ENVIRONMENT = "SURGKB_TASK_DIRS"


@dataclass
class Task:
    """One loaded task package."""

    folder: Path
    model: TaskModel
    _modules: dict[str, ModuleType | None] = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return self.model.name

    @property
    def vocabulary(self) -> Vocabulary:
        return self.model.vocabulary

    @property
    def asp_path(self) -> Path:
        return self.folder / "task.lp"

    @property
    def owl_path(self) -> Path:
        return self.folder / "task.owl"

    def module(self, name: str) -> ModuleType | None:
        """The package's ``<name>.py`` (checker, scenarios, space), or None if it has none.

        The modules of a package are imported as ``surgkb_tasks.<task>.<name>``, so they
        may import each other relatively (``from . import scenarios``).
        """
        if name not in self._modules:
            path = self.folder / f"{name}.py"
            module = None
            if path.is_file():
                package = f"surgkb_tasks.{self.name}"
                if package not in sys.modules:
                    spec = importlib.util.spec_from_file_location(
                        package,
                        self.folder / "__init__.py",
                        submodule_search_locations=[str(self.folder)],
                    )
                    holder = importlib.util.module_from_spec(spec)
                    sys.modules[package] = holder
                sys.modules.setdefault("surgkb_tasks", ModuleType("surgkb_tasks"))
                module = importlib.import_module(f"{package}.{name}")
            self._modules[name] = module
        return self._modules[name]

    def info(self) -> dict:
        """Name, version, title, the number of rules and the actions."""
        v = self.vocabulary
        return {
            "name": v.name,
            "version": v.version,
            "title": v.title,
            "description": v.description,
            "rules": len(self.model.rules),
            "actions": list(v.decision_actions()),
        }


def _check_compiled(folder: Path) -> None:
    """Refuse a package whose task.lp or task.owl were not generated from its current
    sources: its backends and its readback would disagree."""
    from knowledge.compiler import unstamped

    old = unstamped(folder)
    if old:
        raise TaskFileError(
            old[0],
            None,
            f"not generated from the current sources (run surgkb task compile {folder})",
        )


class _Registry:
    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._extra: list[Path] = []
        self._tasks: dict[str, Task] | None = None
        self._errors: dict[Path, TaskFileError] = {}

    def add(self, folder: str | Path) -> None:
        with self._lock:
            self._extra.append(Path(folder))
            self._tasks = None

    def folders(self) -> list[Path]:
        named = [Path(p) for p in os.environ.get(ENVIRONMENT, "").split(os.pathsep) if p]
        found = sorted(p for p in BUILTIN.iterdir() if (p / "vocabulary.toml").is_file())
        for folder in [*named, *self._extra]:
            if (folder / "vocabulary.toml").is_file():
                found.append(folder)
            elif folder.is_dir():
                found += sorted(p for p in folder.iterdir() if (p / "vocabulary.toml").is_file())
            else:
                self._errors[folder] = TaskFileError(folder, None, "no task package here")
        return found

    def load(self) -> dict[str, Task]:
        with self._lock:
            if self._tasks is not None:
                return self._tasks
            self._errors = {}
            tasks: dict[str, Task] = {}
            for folder in self.folders():
                try:
                    task = Task(folder.resolve(), load_model(folder))
                    _check_compiled(folder)
                except TaskFileError as exc:
                    logger.error("task package %s is not served: %s", folder, exc)
                    self._errors[folder] = exc
                    continue
                if task.name in tasks:
                    self._errors[folder] = TaskFileError(
                        folder / "vocabulary.toml",
                        None,
                        f"task {task.name!r} is already installed from {tasks[task.name].folder}",
                    )
                    continue
                tasks[task.name] = task
            self._tasks = tasks
            return tasks

    def errors(self) -> dict[Path, TaskFileError]:
        self.load()
        return dict(self._errors)

    def reset(self) -> None:
        with self._lock:
            self._extra.clear()
            self._tasks = None


_registry = _Registry()


def installed_tasks() -> dict[str, Task]:
    """Every task that loaded, by name."""
    return _registry.load()


def get_task(name: str) -> Task:
    """The installed task ``name``.

    Raises
    ------
    UnknownTask
        when no installed task has that name (a package that failed to load included).
    """
    tasks = installed_tasks()
    if name not in tasks:
        raise UnknownTask(name, sorted(tasks))
    return tasks[name]


def task_errors() -> dict[Path, TaskFileError]:
    """The packages that failed to load: folder -> error (file, line, reason)."""
    return _registry.errors()


def add_task_dir(folder: str | Path) -> None:
    """Serve the task package(s) in ``folder`` too (what ``--task-dir`` does)."""
    _registry.add(folder)


def reload_tasks() -> None:
    """Forget the loaded tasks and the added folders (tests; ``SURGKB_TASK_DIRS`` changed)."""
    _registry.reset()
