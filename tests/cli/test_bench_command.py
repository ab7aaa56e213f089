"""The one benchmark entry: tables, README regeneration, unknown areas."""

from __future__ import annotations

import pytest

from surgkb.cli import main
from surgkb.commands.bench import (
    README_END,
    README_START,
    machine_description,
    markdown_table,
    replace_readme_section,
)


def test_markdown_table_has_a_header_and_one_line_per_row():
    table = markdown_table(
        [{"backend": "asp", "p50_ms": 0.51234}, {"backend": "owl", "p50_ms": 12.0}]
    )
    lines = table.strip().splitlines()
    assert lines[0] == "| backend | p50_ms |"
    assert lines[2] == "| asp | 0.512 |"
    assert len(lines) == 4


def test_readme_section_is_replaced_between_the_markers_only(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\n{README_START}\nold table\n{README_END}\n\nafter\n")
    replace_readme_section(readme, "| a |\n|---|\n| 1 |\n", "surgkb bench motion")
    text = readme.read_text()
    assert "old table" not in text
    assert "| 1 |" in text and "surgkb bench motion" in text
    assert text.startswith("# title\n\n") and text.endswith(f"{README_END}\n\nafter\n")


def test_a_readme_without_markers_is_refused_and_left_unchanged(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("# no markers\n")
    with pytest.raises(ValueError, match="bench:start"):
        replace_readme_section(readme, "table", "surgkb bench")
    assert readme.read_text() == "# no markers\n"


def test_unknown_area_exits_2_naming_it(capsys, tmp_path):
    assert main(["bench", "telepathy", "--out", str(tmp_path)]) == 2
    assert "telepathy" in capsys.readouterr().err


def test_machine_description_names_cores_and_versions():
    machine = machine_description()
    assert machine["cores"] >= 1
    assert machine["libraries"]["numpy"]
