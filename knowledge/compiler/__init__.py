"""The task compiler: a package's ``rules.kb`` and ``vocabulary.toml`` to its artefacts.

``task.lp`` (clingo, :mod:`knowledge.compiler.asp`) and ``task.owl`` (OWL 2 + SWRL for
Pellet, :mod:`knowledge.compiler.owl`) are generated from the checked model
(:mod:`knowledge.compiler.model`) and checked in; :func:`stale` names those that differ
from what the sources generate (``surgkb task compile --check``).
"""

from __future__ import annotations

from pathlib import Path

from knowledge.compiler import asp, owl
from knowledge.compiler.model import TaskModel, load_model

ARTEFACTS = ("task.lp", "task.owl")


def artefacts(model: TaskModel) -> dict[str, bytes]:
    """The generated files of ``model``: name -> contents."""
    return {"task.lp": asp.program(model).encode("utf-8"), "task.owl": owl.serialize(model)}


def stale(folder: str | Path) -> list[Path]:
    """The artefacts of the package in ``folder`` that are missing or out of date.

    Raises
    ------
    TaskFileError
        when the sources do not compile (file, line, reason).
    """
    folder = Path(folder)
    generated = artefacts(load_model(folder))
    return [
        folder / name
        for name, data in generated.items()
        if not (folder / name).is_file() or (folder / name).read_bytes() != data
    ]


def write(folder: str | Path) -> list[Path]:
    """Write the artefacts of the package in ``folder``; returns the files it changed."""
    folder = Path(folder)
    changed = []
    for name, data in artefacts(load_model(folder)).items():
        path = folder / name
        if not path.is_file() or path.read_bytes() != data:
            path.write_bytes(data)
            changed.append(path)
    return changed
