"""The README's results section is a run's results/table.md, spliced in by `allogrid readme`."""

from __future__ import annotations

from pathlib import Path

import pytest

from allogrid import cli
from allogrid.errors import AllogridError
from allogrid.report.readme import BEGIN, END, splice

ROOT = Path(__file__).resolve().parents[1]


def test_the_section_between_the_markers_is_the_tables_text(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nintro\n\n{BEGIN}\n\nold numbers\n\n{END}\n\nrest\n")
    table = tmp_path / "table.md"
    table.write_text("**Allo-centric grid**\n\n| a | b |\n")
    assert cli.main(["readme", "--table", str(table), "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert "old numbers" not in text and "| a | b |" in text
    assert text.startswith("# x\n\nintro\n") and text.endswith("\n\nrest\n")
    # twice gives the same file
    assert cli.main(["readme", "--table", str(table), "--readme", str(readme)]) == 0
    assert readme.read_text() == text


def test_a_readme_without_the_markers_is_refused():
    with pytest.raises(AllogridError, match="markers"):
        splice("# no markers\n", "table")
    with pytest.raises(AllogridError, match="markers"):
        splice(f"{END}\n{BEGIN}\n", "table")


def test_the_projects_readme_has_its_section():
    text = (ROOT / "README.md").read_text()
    assert text.count(BEGIN) == 1 and text.count(END) == 1
