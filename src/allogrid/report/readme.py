"""The README's results section, taken from a run's ``results/table.md``.

The section between the two markers below is what ``allogrid report`` wrote for the run,
Table I and the findings it generated, word for word: nobody types its numbers.
``make readme`` splices it in after a default run (with the figures).
"""

from __future__ import annotations

from pathlib import Path

from allogrid.atomic import write_text_atomic
from allogrid.errors import AllogridError

BEGIN = "<!-- begin: results/table.md of the release run (make readme); not edited by hand -->"
END = "<!-- end: results/table.md -->"


def splice(readme: str, table_md: str) -> str:
    """``readme`` with the text between ``BEGIN`` and ``END`` replaced by ``table_md``."""
    if readme.count(BEGIN) != 1 or readme.count(END) != 1 or readme.index(BEGIN) > readme.index(END):
        raise AllogridError(f"the README must hold the markers {BEGIN!r} and {END!r} once each, in that order")
    head, rest = readme.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n\n{table_md.strip()}\n\n{END}{tail}"


def update(readme_path: str | Path, table_path: str | Path) -> None:
    table_path, readme_path = Path(table_path), Path(readme_path)
    if not table_path.is_file():
        raise AllogridError(f"{table_path} is missing: run the study first (make reproduce)")
    write_text_atomic(readme_path, splice(readme_path.read_text(), table_path.read_text()))
