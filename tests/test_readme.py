"""The README's Table I in short, and the docs' results page's full Table I, findings and
metrics per horizon, are a run's results/table.md and results/plots/horizons.md, spliced in
by `allogrid readme`, which names the run by its commit (12 hex digits), a commit of the
checkout's history: no git tag is needed."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

from allogrid import cli
from allogrid.errors import AllogridError
from allogrid.report.readme import BEGIN, END, FULL_TABLE_ANCHOR, HORIZONS, TABLE, markers, splice
from allogrid.report.table import COLUMNS, VS_TITLE
from allogrid.report.table_short import short_table

ROOT = Path(__file__).resolve().parents[1]
# Table I's column titles as the report writes them
TITLES = ["Network"] + [t for metric, title, _, paper in COLUMNS
                        for t in ([title] + (["paper"] if paper is not None else [])
                                  + ([VS_TITLE] if metric == "mse" else []))]


def _git(cwd, *args) -> str:
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, check=True).stdout.strip()


def _row(name: str, mse: str, paper: str, vs: str) -> str:
    cells = [name, f"{mse} [0.100, 0.200]", paper, vs, "0.906 [0.887, 0.928]", "0.888",
             "0.050 [0.035, 0.062]", "0.172", "0.496 [0.440, 0.557]", "0.680 [0.597, 0.763]",
             "0.312 [0.290, 0.335]", "0.420 [0.380, 0.466]", "0.515 [0.470, 0.560]", "n/a", "n/a"]
    assert len(cells) == len(TITLES)
    return "| " + " | ".join(cells) + " |"


def _grid(title: str, mse: str) -> str:
    head = "| " + " | ".join(TITLES) + " |\n|" + "|".join(["---"] + ["---:"] * (len(TITLES) - 1)) + "|"
    return (f"**{title}**\n\n{head}\n" + _row("PredNet ‡", mse, "0.905", "0.9964 [0.9854, 1.0082]") + "\n"
            + _row("Persistence (baseline)", "0.114", "n/a", "n/a") + "\n")


def _table_md(commit: str) -> str:
    """A Table I as the report writes it: the run's line, a table per grid, notes, findings."""
    return (f"Dataset: synth; profile: default; commit: {commit}; test sequences: 24; averages over the 2.5 s "
            "horizon, [95% bootstrap CI over test sequences]; paper: Asghar et al.\n\n"
            + _grid("Allo-centric grid", "0.114") + "\n" + _grid("Ego-centric grid", "0.427")
            + "\n‡ residual head: a mark's note.\n\n**Findings** the findings paragraph\n\n"
            "| Model | Δ MSE x10^-2 |\n|---|---:|\n| PredNet | -0.313 |\n")


@pytest.fixture
def run(tmp_path):
    """A git checkout whose HEAD wrote a table and a horizons file: (folder, commit, args)."""
    t_begin, t_end = markers(TABLE)
    h_begin, h_end = markers(HORIZONS)
    (tmp_path / "docs").mkdir()
    (tmp_path / "README.md").write_text(f"# x\n\nintro\n\n{BEGIN}\n\nold numbers\n\n{END}\n\nrest\n")
    (tmp_path / "docs" / "results.md").write_text(
        f"# Results\n\n{t_begin}\n\nold table\n\n{t_end}\n\n{h_begin}\n\nold horizons\n\n{h_end}\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", "README.md", "docs/results.md")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-q", "-m", "run")
    commit = _git(tmp_path, "rev-parse", "--short", "HEAD")
    _write_run(tmp_path, commit)
    args = ["readme", "--table", str(tmp_path / "table.md"), "--readme", str(tmp_path / "README.md"),
            "--horizons", str(tmp_path / "horizons.md"), "--results-page", str(tmp_path / "docs" / "results.md")]
    return tmp_path, commit, args


def _write_run(folder: Path, commit: str, horizons_commit: str | None = None) -> None:
    (folder / "table.md").write_text(_table_md(commit))
    (folder / "horizons.md").write_text(f"Dataset: synth; profile: default; commit: {horizons_commit or commit}; "
                                        "test sequences: 24.\n\n| h | 0.5 s |\n")


def test_the_readme_gets_table_i_in_short_and_the_page_the_whole_run(run):
    folder, commit, args = run
    assert cli.main(args) == 0
    readme, page = (folder / "README.md").read_text(), (folder / "docs" / "results.md").read_text()
    assert "old" not in readme and "old" not in page
    assert readme.startswith("# x\n\nintro\n") and readme.endswith("\n\nrest\n")
    # the README: every row of both grids, the paper's value in parentheses, intervals only
    # on the ratio to the base, the mark's note, a link to the full table; no findings
    assert "| PredNet ‡ | ego | 0.427 (0.905) |" in readme
    assert "| PredNet ‡ | allo | 0.114 (0.905) | 0.9964 [0.9854, 1.0082] | 0.906 (0.888) | 0.050 (0.172) |" in readme
    assert "| Persistence (baseline) | ego | 0.114 | n/a | 0.906 (0.888) | 0.050 (0.172) |" in readme
    assert "‡ residual head: a mark's note." in readme and "[0.100, 0.200]" not in readme
    assert f"(docs/results.md#{FULL_TABLE_ANCHOR})" in readme
    assert "findings paragraph" not in readme and "0.496" not in readme and "Δ MSE" not in readme
    # the page: the run's table and findings word for word, and the horizons
    assert "findings paragraph" in page and "| PredNet | -0.313 |" in page and "[0.100, 0.200]" in page
    assert "| h | 0.5 s |" in page
    # the run is named by its commit, written with 12 hex digits whatever length its files carry
    long = _git(folder, "rev-parse", "--short=12", "HEAD")
    assert len(commit) < 12 and long.startswith(commit)
    for text in (readme, page):
        assert f"commit: {long};" in text and "tag" not in text
    # twice gives the same files
    assert cli.main(args) == 0
    assert (folder / "README.md").read_text() == readme and (folder / "docs" / "results.md").read_text() == page


@pytest.mark.parametrize("case, message", [
    ("unknown commit", "not in the history of this checkout's HEAD"),
    ("other branch", "not in the history of this checkout's HEAD"),
    ("dirty", "run of a committed tree"),
    ("outside git", "run of a committed tree"),
    ("no commit", "names no commit"),
    ("no grid tables", "no per-grid table"),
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
        (folder / "horizons.md").write_text("| h | 0.5 s |\n")
    elif case == "no grid tables":
        (folder / "table.md").write_text(f"Dataset: synth; commit: {commit}; test sequences: 24\n\n| a | b |\n")
    elif case == "two runs":
        _git(folder, "-c", "user.name=t", "-c", "user.email=t@example.org", "commit", "-q", "--allow-empty", "-m", "2")
        _write_run(folder, commit, horizons_commit=_git(folder, "rev-parse", "--short", "HEAD"))
    elif case == "no markers":
        (folder / "docs" / "results.md").write_text("# Results without markers\n")
    pages = [folder / "README.md", folder / "docs" / "results.md"]
    before = {page: page.read_text() for page in pages}
    assert cli.main(args) == 2
    assert message in capsys.readouterr().err
    assert {page: page.read_text() for page in pages} == before  # nothing written


def test_a_readme_without_the_markers_is_refused():
    with pytest.raises(AllogridError, match="markers"):
        splice("# no markers\n", "table")
    with pytest.raises(AllogridError, match="markers"):
        splice(f"{END}\n{BEGIN}\n", "table")


def _section(text: str, label: str) -> str:
    begin, end = markers(label)
    return text.split(begin, 1)[1].split(end, 1)[0].strip()


def test_the_projects_pages_have_their_sections_and_the_readme_is_the_pages_table_in_short():
    readme = (ROOT / "README.md").read_text()
    page = (ROOT / "docs" / "results.md").read_text()
    for text, labels in ((readme, [TABLE + " (in short)"]), (page, [TABLE, HORIZONS])):
        for label in labels:
            begin, end = markers(label)
            assert text.count(begin) == 1 and text.count(end) == 1
    link = os.path.relpath(ROOT / "docs" / "results.md", ROOT)
    assert _section(readme, TABLE + " (in short)") == short_table(_section(page, TABLE), f"{link}#{FULL_TABLE_ANCHOR}")


def test_the_pages_say_what_reproduces_on_another_machine_and_the_readme_points_there():
    """docs/results.md states which outputs are byte-equal across machines and how far the
    trainings' rows moved in a measured rerun, naming the commit it reran; the README says so
    in a sentence that links that section (the link test checks that the heading exists)."""
    import re

    page = (ROOT / "docs" / "results.md").read_text(encoding="utf-8")
    heading = "## What reproduces on another machine"
    assert page.count(heading) == 1
    section = page.split(heading, 1)[1].split("\n## ", 1)[0]
    for output in ("resources/grids/", "resources/sequences/", "baselines", "trainings"):
        assert output in section, output
    assert re.search(r"`[0-9a-f]{12}`", section), "the rerun's commit is named"
    assert re.search(r"0\.\d+ against[^.]*0\.\d+", section), "the measured difference is given"
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "(docs/results.md#what-reproduces-on-another-machine)" in readme
