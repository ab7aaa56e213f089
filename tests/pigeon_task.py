"""A copy of peg-and-ring whose program needs a search clasp does not end in minutes.

With a ring named pigeon and the gripper closed, ``pigeons.lp`` puts 13 pigeons into 12
holes; with the gripper open, or without the pigeon ring, it decides as peg-and-ring.
The copy is installed as task ``pigeon_task`` while the context lasts.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from knowledge.compiler import write
from knowledge.tasks import add_task_dir, get_task, reload_tasks

PIGEONS = Path(__file__).parent / "knowledge" / "pigeons.lp"


@contextmanager
def pigeon_task(tmp_path: Path) -> Iterator[str]:
    folder = tmp_path / "pigeon_task"
    shutil.copytree(
        get_task("peg_and_ring").folder, folder, ignore=shutil.ignore_patterns("__pycache__")
    )
    vocabulary = folder / "vocabulary.toml"
    vocabulary.write_text(
        vocabulary.read_text().replace('name = "peg_and_ring"', 'name = "pigeon_task"')
    )
    write(folder)
    (folder / "task.lp").write_text((folder / "task.lp").read_text() + PIGEONS.read_text())
    add_task_dir(folder)
    try:
        yield "pigeon_task"
    finally:
        reload_tasks()


def with_pigeon(observation: dict) -> dict:
    """The observation with a pigeon ring and its peg added."""
    return {
        **observation,
        "rings": [
            *observation["rings"],
            {"color": "pigeon", "position": [0.5, 0.2, 0.01], "on_peg": False},
        ],
        "pegs": [*observation["pegs"], {"color": "pigeon", "position": [0.6, 0.2, 0.0]}],
    }
