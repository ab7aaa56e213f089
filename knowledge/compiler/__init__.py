"""The task compiler: a package's ``rules.kb`` and ``vocabulary.toml`` to its artefacts.

``task.lp`` (clingo, :mod:`knowledge.compiler.asp`) and ``task.owl`` (OWL 2 + SWRL for
Pellet, :mod:`knowledge.compiler.owl`) are generated from the checked model
(:mod:`knowledge.compiler.model`) and checked in; :func:`stale` names those that differ
from what the sources generate (``surgkb task compile --check``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from knowledge.compiler import asp, owl
from knowledge.compiler.model import TaskModel, load_model

ARTEFACTS = ("task.lp", "task.owl")
SOURCES = ("vocabulary.toml", "rules.kb")


def source_digest(folder: str | Path) -> str:
    """The SHA-256 of the package's sources, which each artefact records in its header."""
    digest = hashlib.sha256()
    for name in SOURCES:
        digest.update((Path(folder) / name).read_bytes())
    return digest.hexdigest()


def _stamp(digest: str) -> str:
    return f"generated from sources sha256 {digest}"


def artefacts(model: TaskModel, folder: str | Path) -> dict[str, bytes]:
    """The generated files of ``model`` (compiled from the package in ``folder``):
    name -> contents, each stamped with the digest of the sources."""
    stamp = _stamp(source_digest(folder))
    ontology = owl.serialize(model)
    declaration, _, rest = ontology.partition(b"\n")  # the XML declaration stays first
    return {
        "task.lp": f"% {stamp}\n{asp.program(model)}".encode(),
        "task.owl": declaration + f"\n<!-- {stamp} -->\n".encode() + rest,
    }


def unstamped(folder: str | Path) -> list[Path]:
    """The artefacts of the package in ``folder`` that are missing or were generated from
    other sources than its current ones: a cheap check (no compiling) for loading a task;
    :func:`stale` also finds artefacts an older compiler wrote."""
    folder = Path(folder)
    stamp = _stamp(source_digest(folder)).encode()
    found = []
    for name in ARTEFACTS:
        path = folder / name
        if not path.is_file():
            found.append(path)
            continue
        with path.open("rb") as file:
            if stamp not in file.read(512):
                found.append(path)
    return found


def stale(folder: str | Path) -> list[Path]:
    """The artefacts of the package in ``folder`` that are missing or out of date.

    Raises
    ------
    TaskFileError
        when the sources do not compile (file, line, reason).
    """
    folder = Path(folder)
    generated = artefacts(load_model(folder), folder)
    return [
        folder / name
        for name, data in generated.items()
        if not (folder / name).is_file() or (folder / name).read_bytes() != data
    ]


def write(folder: str | Path) -> list[Path]:
    """Write the artefacts of the package in ``folder``; returns the files it changed."""
    folder = Path(folder)
    changed = []
    for name, data in artefacts(load_model(folder), folder).items():
        path = folder / name
        if not path.is_file() or path.read_bytes() != data:
            path.write_bytes(data)
            changed.append(path)
    return changed
