"""sim/ reaches the reasoning service only over HTTP: it imports neither service/ nor surgkb/."""

from __future__ import annotations

import ast
from pathlib import Path

import sim

FORBIDDEN = {"service", "surgkb"}


def _imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


def test_the_simulation_takes_a_service_url_and_never_imports_the_service():
    package = Path(sim.__file__).parent
    for path in sorted(package.rglob("*.py")):
        if path.name == "bench.py":
            continue  # the benchmark starts its own service (surgkb.launcher), like a command
        assert not _imported_roots(path) & FORBIDDEN, f"{path.name} imports the service"
