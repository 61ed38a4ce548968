"""The README's Table I in short, and the docs' results page's full Table I, findings and
metrics per horizon, taken from a run's ``results/table.md`` and ``results/plots/horizons.md``.

The sections between two markers are what ``allogrid report`` wrote for the run, word for
word (Table I and the findings it generated; the metrics per horizon), or in the README
the columns of Table I that fit its first screen (``table_short``): nobody types their
numbers. ``make readme`` splices them in after a default run (with the figures). The run is
named by its commit, checked to be in the history of HEAD: only a branch reaches a clone
(git tags do not travel with it), so a commit of the branch is what ``git checkout COMMIT``
can rerun anywhere.
"""

from __future__ import annotations

import os
import re
import subprocess
from pathlib import Path

from allogrid.atomic import write_text_atomic
from allogrid.errors import AllogridError
from allogrid.report.table_short import short_table

TABLE = "results/table.md"
HORIZONS = "results/plots/horizons.md"
SHORT = "results/table.md (in short)"  # the README's label: Table I's main columns
# the results page's heading above the full Table I, which the README's short one links to
FULL_TABLE_ANCHOR = "table-i-of-the-release-run"


def markers(label: str) -> tuple[str, str]:
    """The comments that enclose the section copied from the run's file ``label``."""
    return (f"<!-- begin: {label} of the release run (make readme); not edited by hand -->",
            f"<!-- end: {label} -->")


BEGIN, END = markers(SHORT)
COMMIT = re.compile(r"\bcommit: ([^;\s]+);")


def splice(readme: str, table_md: str, label: str = TABLE, page: str = "the README") -> str:
    """``readme`` with the text between the markers of ``label`` replaced by ``table_md``."""
    begin, end = markers(label)
    if readme.count(begin) != 1 or readme.count(end) != 1 or readme.index(begin) > readme.index(end):
        raise AllogridError(f"{page} must hold the markers {begin!r} and {end!r} once each, in that order")
    head, rest = readme.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n\n{table_md.strip()}\n\n{end}{tail}"


def resolve_commit(commit: str, cwd: str | Path = ".") -> str:
    """``commit`` as the 12-digit short hash of a commit in the history of ``cwd``'s HEAD;
    refused when it is dirty, unknown, or not a commit a clone of this branch has."""
    if commit.endswith("+dirty") or commit == "unknown":
        raise AllogridError(f"the run's commit is {commit!r}: the README shows a run of a committed tree "
                            "(commit, then rerun it from a clean checkout)")

    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10)

    try:
        found = git("rev-parse", "--verify", "--quiet", "--short=12", f"{commit}^{{commit}}")
        reachable = found.returncode == 0 and git("merge-base", "--is-ancestor", commit, "HEAD").returncode == 0
    except (OSError, subprocess.SubprocessError) as e:
        raise AllogridError(f"cannot ask git about the run's commit {commit} ({e}): run make readme in "
                            "the git checkout the run was made in") from e
    if not reachable:
        raise AllogridError(f"the run's commit {commit} is not in the history of this checkout's HEAD: "
                            "copy the files of a run of this branch (a clone of it could not check that commit out)")
    return found.stdout.strip()


def name_commit(table_md: str, cwd: str | Path = ".") -> str:
    """``table_md`` with its ``commit: HASH`` checked and written as the 12-digit short hash."""
    found = COMMIT.search(table_md)
    if found is None:
        raise AllogridError("the table names no commit (its first line has no 'commit: ...;'): "
                            "was it written by allogrid report?")
    return table_md[:found.start()] + f"commit: {resolve_commit(found.group(1), cwd)};" + table_md[found.end():]


def _run_file(source: Path) -> str:
    if not source.is_file():
        raise AllogridError(f"{source} is missing: run the study first (make reproduce)")
    return source.read_text()


def update(readme: str | Path, results_page: str | Path, table: str | Path, horizons: str | Path) -> None:
    """Splice the run's Table I in short into ``readme``, and its full Table I with the
    findings and its metrics per horizon into ``results_page``. Every file is read and both
    pages composed before either is written, and the two files must come from one run."""
    readme, results_page = Path(readme), Path(results_page)
    texts = [_run_file(Path(table)), _run_file(Path(horizons))]
    for page, labels in ((readme, SHORT), (results_page, f"{TABLE} and {HORIZONS}")):
        if not page.is_file():
            raise AllogridError(f"{page} is missing: expected the page that holds the markers of {labels}")
    commits = {found.group(1) if found else None for found in map(COMMIT.search, texts)}
    if len(commits) > 1:
        raise AllogridError(f"the files come from different runs (commits {', '.join(sorted(map(str, commits)))}): "
                            "copy the files of one run")
    table_md, horizons_md = (name_commit(text, cwd=readme.resolve().parent) for text in texts)
    link = Path(os.path.relpath(results_page.resolve(), readme.resolve().parent)).as_posix()
    short = splice(readme.read_text(), short_table(table_md, f"{link}#{FULL_TABLE_ANCHOR}"), SHORT, str(readme))
    full = splice(splice(results_page.read_text(), table_md, TABLE, str(results_page)),
                  horizons_md, HORIZONS, str(results_page))
    write_text_atomic(readme, short)
    write_text_atomic(results_page, full)
