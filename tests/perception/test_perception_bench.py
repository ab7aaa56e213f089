"""The benchmark runs and reports in the shape `surgkb bench` prints (no timing asserted)."""

from __future__ import annotations

import sys

from perception import bench


def test_quick_benchmark_reports_every_stage_and_says_what_open3d_did():
    result = bench.run(quick=True)
    rows = result["rows"]
    assert all(row.keys() == rows[0].keys() for row in rows)
    names = [row["what"] for row in rows]
    for stage in ("color", "cloud", "plane", "voxels", "clusters", "rings", "tracking"):
        assert f"stage: {stage}" in names
    assert "pipeline per frame (pegs cached)" in names
    assert any(name.startswith("render") for name in names)
    assert "6..6 of 6 objects" in result["notes"][0]
    compared = any(name.startswith("plane: Open3D") for name in names)
    assert compared or any("Open3D not compared" in note for note in result["notes"])


def test_without_open3d_the_notes_say_so(monkeypatch):
    monkeypatch.setitem(sys.modules, "open3d", None)  # `import open3d` fails
    rows, notes = bench._open3d_rows([], bench.Perceiver().config)
    assert rows == [] and "Open3D not compared" in notes[0] and "libusb-1.0-0" in notes[0]
