"""The README's results section is a run's results/table.md, spliced in by `allogrid readme`."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from allogrid import cli
from allogrid.errors import AllogridError
from allogrid.report.readme import BEGIN, END, splice

ROOT = Path(__file__).resolve().parents[1]


def _git(cwd, *args) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


@pytest.fixture
def tagged_checkout(tmp_path):
    """A git checkout whose HEAD is tagged: (folder, short commit)."""
    _git(tmp_path, "init", "-q")
    (tmp_path / "README.md").write_text(f"# x\n\nintro\n\n{BEGIN}\n\nold numbers\n\n{END}\n\nrest\n")
    _git(tmp_path, "add", "README.md")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-q", "-m", "run")
    _git(tmp_path, "tag", "release-run-2026-12-21")
    return tmp_path, _git(tmp_path, "rev-parse", "--short", "HEAD")


def _table(folder: Path, commit: str) -> Path:
    table = folder / "table.md"
    table.write_text(f"Dataset: synth; profile: default; commit: {commit}; test sequences: 24\n\n"
                     "**Allo-centric grid**\n\n| a | b |\n")
    return table


def test_the_section_between_the_markers_is_the_tables_text(tagged_checkout):
    folder, commit = tagged_checkout
    readme, table = folder / "README.md", _table(folder, commit)
    assert cli.main(["readme", "--table", str(table), "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert "old numbers" not in text and "| a | b |" in text
    # the run is named by its tag, not by the hash the table carries
    assert "tag: release-run-2026-12-21;" in text and commit not in text
    assert text.startswith("# x\n\nintro\n") and text.endswith("\n\nrest\n")
    # twice gives the same file
    assert cli.main(["readme", "--table", str(table), "--readme", str(readme)]) == 0
    assert readme.read_text() == text


@pytest.mark.parametrize("case, message", [
    ("untagged", "has no git tag"),
    ("wrong tag", "does not point at the run's commit"),
    ("dirty", "committed, tagged tree"),
    ("no commit", "names no commit"),
])
def test_a_run_that_no_tag_names_is_refused(tagged_checkout, capsys, case, message):
    folder, commit = tagged_checkout
    readme = folder / "README.md"
    before = readme.read_text()
    args = []
    if case == "untagged":
        _git(folder, "tag", "-d", "release-run-2026-12-21")
    elif case == "wrong tag":
        _git(folder, "tag", "other", "HEAD")
        args = ["--tag", "elsewhere"]
    table = _table(folder, commit + "+dirty" if case == "dirty" else commit)
    if case == "no commit":
        table.write_text("| a | b |\n")
    assert cli.main(["readme", "--table", str(table), "--readme", str(readme), *args]) == 2
    assert message in capsys.readouterr().err
    assert readme.read_text() == before  # nothing written


def test_a_readme_without_the_markers_is_refused():
    with pytest.raises(AllogridError, match="markers"):
        splice("# no markers\n", "table")
    with pytest.raises(AllogridError, match="markers"):
        splice(f"{END}\n{BEGIN}\n", "table")


def test_the_projects_readme_has_its_section():
    text = (ROOT / "README.md").read_text()
    assert text.count(BEGIN) == 1 and text.count(END) == 1
