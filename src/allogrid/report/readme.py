"""The README's results section, taken from a run's ``results/table.md``, and the docs' results
page's tables, taken from its ``results/plots/horizons.md``.

The section between two markers is what ``allogrid report`` wrote for the run, word for
word (Table I and the findings it generated; the metrics per horizon): nobody types its
numbers. ``make readme`` splices both in after a default run (with the figures). The run is
named by its commit, checked to be in the history of HEAD: only a branch reaches a clone
(git tags do not travel with it), so a commit of the branch is what ``git checkout COMMIT``
can rerun anywhere.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from allogrid.atomic import write_text_atomic
from allogrid.errors import AllogridError

TABLE = "results/table.md"
HORIZONS = "results/plots/horizons.md"


def markers(label: str) -> tuple[str, str]:
    """The comments that enclose the section copied from the run's file ``label``."""
    return (f"<!-- begin: {label} of the release run (make readme); not edited by hand -->",
            f"<!-- end: {label} -->")


BEGIN, END = markers(TABLE)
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


def update(sections: list[tuple[str | Path, str | Path, str]]) -> None:
    """Copy each ``(page, run file, label)`` section into its page. Every file is read and
    every page composed before any is written, and all must come from one run (one commit)."""
    composed, commits = [], set()
    for page, source, label in sections:
        page, source = Path(page), Path(source)
        if not source.is_file():
            raise AllogridError(f"{source} is missing: run the study first (make reproduce)")
        if not page.is_file():
            raise AllogridError(f"{page} is missing: expected the page that holds the markers of {label}")
        text = source.read_text()
        found = COMMIT.search(text)
        commits.add(found.group(1) if found else None)
        composed.append((page, splice(page.read_text(), name_commit(text, cwd=page.resolve().parent),
                                      label, str(page))))
    if len(commits) > 1:
        raise AllogridError(f"the files come from different runs (commits {', '.join(sorted(map(str, commits)))}): "
                            "copy the files of one run")
    for page, text in composed:
        write_text_atomic(page, text)
