"""Table I in short, for the README's first screen: per network and baseline and per grid,
the MSE, its ratio to the base, SSIM and LPIPS, each beside the paper's value, read from the
Table I that ``allogrid report`` wrote (``results/table.md``).

It is derived from the run's own Markdown so that the README shows the same numbers as the
full table, to the digit, and needs no file the release run did not write. Intervals are
dropped except for the ratio to the base, which decides what a network learnt."""

from __future__ import annotations

import re

from allogrid.errors import AllogridError
from allogrid.report.paper import FRAME_NAMES
from allogrid.report.table import COLUMNS, NA, VS_TITLE

SHOWN = ("mse", "vs_base", "ssim", "lpips")  # the columns kept, in this order
TITLE = re.compile(r"^\*\*(.+)\*\*$")


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def frame_tables(table_md: str) -> list[tuple[str, list[str], list[list[str]]]]:
    """(frame, column titles, rows) of each of Table I's per-grid tables: a bold line naming
    the grid (``FRAME_NAMES``), then a Markdown table whose first column is "Network"."""
    frames = {title: frame for frame, title in FRAME_NAMES.items()}
    lines, out = table_md.splitlines(), []
    for i, line in enumerate(lines):
        found = TITLE.match(line.strip())
        if not found or found.group(1) not in frames:
            continue
        rest = [row for row in lines[i + 1:] if row.strip()]  # the table follows the title
        table = []
        for row in rest:
            if not row.startswith("|"):
                break
            table.append(row)
        if len(table) > 2 and _cells(table[0])[:1] == ["Network"]:
            out.append((frames[found.group(1)], _cells(table[0]), [_cells(r) for r in table[2:]]))
    return out


def _positions(titles: list[str]) -> dict[str, tuple[int, int | None]]:
    """Each shown metric's column and that of the paper's value after it (None: no paper column)."""
    wanted = {metric: title for metric, title, _, _ in COLUMNS if metric in SHOWN} | {"vs_base": VS_TITLE}
    where = {}
    for metric, title in wanted.items():
        if title not in titles:
            raise AllogridError(f"Table I has no column {title!r} (columns: {', '.join(titles)}): "
                                "was it written by allogrid report?")
        k = titles.index(title)
        where[metric] = (k, k + 1 if k + 1 < len(titles) and titles[k + 1] == "paper" else None)
    return where


def _value(row: list[str], column: int, paper: int | None, keep_interval: bool) -> str:
    shown = row[column] if keep_interval else row[column].split(" [")[0]
    if paper is None or row[paper] == NA:
        return shown
    return f"{shown} ({row[paper]})"


def short_table(table_md: str, full_link: str) -> str:
    """The first line of ``table_md`` (data, profile, commit), one table of every row of both
    grids with the shown columns, the paragraph that explains the rows' marks, and a link to
    the full table at ``full_link``."""
    tables = frame_tables(table_md)
    if not tables:
        raise AllogridError("the table holds no per-grid table ('**Allo-centric grid**' then '| Network | ...'): "
                            "was it written by allogrid report?")
    # the first line without the intervals' description: here only the ratio keeps one
    head = "; ".join(clause.split(", [")[0] for clause in table_md.strip().splitlines()[0].split("; "))
    lines = [head, "", "| Model | grid | " + " | ".join(_title(m) for m in SHOWN) + " |",
             "|---|---|" + "---:|" * len(SHOWN)]
    for frame, titles, rows in tables:
        where = _positions(titles)
        for row in rows:
            lines.append(f"| {row[0]} | {frame} | " + " | ".join(
                _value(row, *where[m], keep_interval=m == "vs_base") for m in SHOWN) + " |")
    marks = [p for p in re.split(r"\n\s*\n", table_md) if p.lstrip().startswith(("‡", "¶", "hybrid:"))]
    lines += ["", "In parentheses: the paper's value (nuScenes). " + " ".join(p.strip() for p in marks),
              "", f"Every column with its interval, the allo − ego pairs and the findings: [{full_link.split('#')[0]}]"
              f"({full_link})."]
    return "\n".join(lines)


def _title(metric: str) -> str:
    return VS_TITLE if metric == "vs_base" else next(title for m, title, _, _ in COLUMNS if m == metric)
