"""perception/ uses numpy, scipy and OpenCV only (DESIGN.md), never the simulator."""

from __future__ import annotations

import ast
from pathlib import Path

import perception

ALLOWED = {"numpy", "scipy", "cv2", "perception"}


def _imported_roots(path: Path) -> set[str]:
    roots = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


def test_the_pipeline_imports_only_numpy_scipy_and_opencv():
    package = Path(perception.__file__).parent
    stdlib = {
        "__future__",
        "collections",
        "dataclasses",
        "logging",
        "math",
        "pathlib",
        "re",
        "time",
    }
    for path in sorted(package.glob("*.py")):
        if path.name == "bench.py":
            continue  # the benchmark renders frames with sim.scene (and may import Open3D)
        foreign = _imported_roots(path) - ALLOWED - stdlib
        assert not foreign, f"{path.name} imports {sorted(foreign)}"
