"""The README's results section is a run's results/table.md, and the docs' results page's
tables its results/plots/horizons.md, spliced in by `allogrid readme`, which names the run
by its commit (12 hex digits), a commit of the checkout's history: no git tag is needed."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from allogrid import cli
from allogrid.errors import AllogridError
from allogrid.report.readme import BEGIN, END, HORIZONS, markers, splice

ROOT = Path(__file__).resolve().parents[1]


def _git(cwd, *args) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


@pytest.fixture
def run(tmp_path):
    """A git checkout whose HEAD wrote a table and a horizons file: (folder, commit, args)."""
    h_begin, h_end = markers(HORIZONS)
    (tmp_path / "README.md").write_text(f"# x\n\nintro\n\n{BEGIN}\n\nold numbers\n\n{END}\n\nrest\n")
    (tmp_path / "results.md").write_text(f"# Results\n\n{h_begin}\n\nold horizons\n\n{h_end}\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", "README.md", "results.md")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-q", "-m", "run")
    commit = _git(tmp_path, "rev-parse", "--short", "HEAD")
    _write_run(tmp_path, commit)
    args = ["readme", "--table", str(tmp_path / "table.md"), "--readme", str(tmp_path / "README.md"),
            "--horizons", str(tmp_path / "horizons.md"), "--results-page", str(tmp_path / "results.md")]
    return tmp_path, commit, args


def _write_run(folder: Path, commit: str, horizons_commit: str | None = None) -> None:
    (folder / "table.md").write_text(f"Dataset: synth; profile: default; commit: {commit}; test sequences: 24\n\n"
                                     "**Allo-centric grid**\n\n| a | b |\n")
    (folder / "horizons.md").write_text(f"Dataset: synth; profile: default; commit: {horizons_commit or commit}; "
                                        "test sequences: 24.\n\n| h | 0.5 s |\n")


def test_the_sections_between_the_markers_are_the_runs_text(run):
    folder, commit, args = run
    assert cli.main(args) == 0
    readme, page = (folder / "README.md").read_text(), (folder / "results.md").read_text()
    assert "old numbers" not in readme and "| a | b |" in readme
    assert "old horizons" not in page and "| h | 0.5 s |" in page
    assert readme.startswith("# x\n\nintro\n") and readme.endswith("\n\nrest\n")
    # the run is named by its commit, written with 12 hex digits whatever length its files carry
    long = _git(folder, "rev-parse", "--short=12", "HEAD")
    assert len(commit) < 12 and long.startswith(commit)
    for text in (readme, page):
        assert f"commit: {long};" in text and "tag" not in text
    # twice gives the same files
    assert cli.main(args) == 0
    assert (folder / "README.md").read_text() == readme and (folder / "results.md").read_text() == page


@pytest.mark.parametrize("case, message", [
    ("unknown commit", "not in the history of this checkout's HEAD"),
    ("other branch", "not in the history of this checkout's HEAD"),
    ("dirty", "run of a committed tree"),
    ("outside git", "run of a committed tree"),
    ("no commit", "names no commit"),
    ("two runs", "different runs"),
    ("no markers", "must hold the markers"),
])
def test_what_names_no_committed_run_of_this_history_is_refused_and_nothing_is_written(run, capsys, case, message):
    folder, commit, args = run
    if case == "unknown commit":
        _write_run(folder, "0123456789ab")
    elif case == "other branch":  # a commit the checkout has but its branch does not reach
        _git(folder, "checkout", "-q", "-b", "side")
        _git(folder, "-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-q", "--allow-empty", "-m", "s")
        side = _git(folder, "rev-parse", "--short", "HEAD")
        _git(folder, "checkout", "-q", "-")
        _write_run(folder, side)
    elif case == "dirty":
        _write_run(folder, commit + "+dirty")
    elif case == "outside git":
        _write_run(folder, "unknown")
    elif case == "no commit":
        (folder / "table.md").write_text("| a | b |\n")
    elif case == "two runs":
        _git(folder, "-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-q", "--allow-empty", "-m", "2")
        _write_run(folder, commit, horizons_commit=_git(folder, "rev-parse", "--short", "HEAD"))
    elif case == "no markers":
        (folder / "results.md").write_text("# Results without markers\n")
    before = {name: (folder / name).read_text() for name in ("README.md", "results.md")}
    assert cli.main(args) == 2
    assert message in capsys.readouterr().err
    assert {name: (folder / name).read_text() for name in before} == before  # nothing written


def test_a_readme_without_the_markers_is_refused():
    with pytest.raises(AllogridError, match="markers"):
        splice("# no markers\n", "table")
    with pytest.raises(AllogridError, match="markers"):
        splice(f"{END}\n{BEGIN}\n", "table")


def test_the_projects_pages_have_their_sections():
    text = (ROOT / "README.md").read_text()
    assert text.count(BEGIN) == 1 and text.count(END) == 1
    page = (ROOT / "docs" / "results.md").read_text()
    h_begin, h_end = markers(HORIZONS)
    assert page.count(h_begin) == 1 and page.count(h_end) == 1
