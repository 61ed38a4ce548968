"""The README's results section, taken from a run's ``results/table.md``.

The section between the two markers below is what ``allogrid report`` wrote for the run,
Table I and the findings it generated, word for word: nobody types its numbers.
``make readme`` splices it in after a default run (with the figures). The README names the
run by a git tag instead of the commit hash the table carries: a tag says what the run was
and stays valid when history is rewritten, and ``git checkout TAG`` reruns it.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from allogrid.atomic import write_text_atomic
from allogrid.errors import AllogridError

BEGIN = "<!-- begin: results/table.md of the release run (make readme); not edited by hand -->"
END = "<!-- end: results/table.md -->"
COMMIT = re.compile(r"\bcommit: ([^;\s]+);")


def splice(readme: str, table_md: str) -> str:
    """``readme`` with the text between ``BEGIN`` and ``END`` replaced by ``table_md``."""
    if readme.count(BEGIN) != 1 or readme.count(END) != 1 or readme.index(BEGIN) > readme.index(END):
        raise AllogridError(f"the README must hold the markers {BEGIN!r} and {END!r} once each, in that order")
    head, rest = readme.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n\n{table_md.strip()}\n\n{END}{tail}"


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


def update(readme_path: str | Path, table_path: str | Path, tag: str | None = None) -> None:
    table_path, readme_path = Path(table_path), Path(readme_path)
    if not table_path.is_file():
        raise AllogridError(f"{table_path} is missing: run the study first (make reproduce)")
    table_md = name_by_tag(table_path.read_text(), tag, cwd=readme_path.resolve().parent)
    write_text_atomic(readme_path, splice(readme_path.read_text(), table_md))
