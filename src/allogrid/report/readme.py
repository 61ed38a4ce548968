"""The README's results section, taken from a run's ``results/table.md``, and the docs' results
page's tables, taken from its ``results/plots/horizons.md``.

The section between two markers is what ``allogrid report`` wrote for the run, word for
word (Table I and the findings it generated; the metrics per horizon): nobody types its
numbers. ``make readme`` splices both in after a default run (with the figures). The README names the
run by a git tag instead of the commit hash the table carries: a tag says what the run was
and stays valid when history is rewritten, and ``git checkout TAG`` reruns it.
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


def tags_of(commit: str, cwd: str | Path = ".") -> list[str]:
    """The git tags that point at ``commit`` (none outside git or for an unknown commit)."""
    try:
        out = subprocess.run(["git", "tag", "--points-at", commit], cwd=cwd, capture_output=True, text=True,
                             check=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return []
    return sorted(out.split())


def name_by_tag(table_md: str, tag: str | None = None, cwd: str | Path = ".") -> str:
    """``table_md`` with its ``commit: HASH`` replaced by ``tag: NAME`` of a tag on that commit."""
    found = COMMIT.search(table_md)
    if found is None:
        raise AllogridError("the table names no commit (its first line has no 'commit: ...;'): "
                            "was it written by allogrid report?")
    commit = found.group(1)
    if commit.endswith("+dirty") or commit == "unknown":
        raise AllogridError(f"the run's commit is {commit!r}: the README shows a run of a committed, "
                            "tagged tree (rerun it from a clean checkout)")
    tags = tags_of(commit, cwd)
    if tag is None:
        if not tags:
            raise AllogridError(f"commit {commit} of the run has no git tag: tag it "
                                f"(git tag release-run-YYYY-MM-DD {commit}) or pass --tag")
        tag = tags[-1]
    elif tag not in tags:
        raise AllogridError(f"tag {tag!r} does not point at the run's commit {commit} "
                            f"(tags there: {', '.join(tags) or 'none'})")
    return table_md[:found.start()] + f"tag: {tag};" + table_md[found.end():]


def update(sections: list[tuple[str | Path, str | Path, str]], tag: str | None = None) -> None:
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
        composed.append((page, splice(page.read_text(), name_by_tag(text, tag, cwd=page.resolve().parent),
                                      label, str(page))))
    if len(commits) > 1:
        raise AllogridError(f"the files come from different runs (commits {', '.join(sorted(map(str, commits)))}): "
                            "copy the files of one run")
    for page, text in composed:
        write_text_atomic(page, text)
