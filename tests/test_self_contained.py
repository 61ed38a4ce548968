"""The repository stands alone and stays readable: no tracked file cites a file outside it,
no function in ``src/`` is longer than a maintainer can hold in mind (80 lines), no file
names an issue of a tracker the clone does not have, and the pages' links resolve (their
commits: ``tests/test_doc_references.py``)."""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
MAX_FUNCTION_LINES = 80
PAGES = ["README.md", "CHANGELOG.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]


def _tracked_files() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    return [ROOT / name for name in out.decode().split("\0") if name]


def _tracked_lines():
    """(file, line number, line) of every tracked text file but this one."""
    this = Path(__file__).resolve()
    for path in _tracked_files():
        if path.resolve() == this or not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue  # a binary file (a figure)
        for i, line in enumerate(text.splitlines(), 1):
            yield path.relative_to(ROOT), i, line


def test_no_tracked_file_cites_a_file_outside_the_repository():
    outside = re.compile(r"DESIGN\.md|STYLE\.md|\.\./shared/")
    offenders = [f"{path}:{i}" for path, i, line in _tracked_lines() if outside.search(line)]
    assert not offenders, f"cites a file outside the repository: {offenders}"


def test_no_function_in_src_is_over_80_lines():
    long = []
    for path in sorted((ROOT / "src").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_no_tracked_file_names_an_issue_of_a_tracker():
    """The tracker the work came from is not in the repository: say what the goal was."""
    issue = re.compile(r"\b[Ii]ssues? \d+")
    hits = [f"{path}:{i}" for path, i, line in _tracked_lines() if issue.search(line)]
    assert not hits, f"refers to issue numbers of a tracker that is not in the repository: {hits}"


def test_readme_is_at_most_200_lines():
    assert len((ROOT / "README.md").read_text(encoding="utf-8").splitlines()) <= 200


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    in_code = False
    for line in page.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            in_code = not in_code
        if in_code or not re.match(r"#{1,6} ", line):
            continue
        slug = _slug(line.lstrip("#"))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def test_every_link_between_the_pages_resolves():
    """A relative link names a file of the repository, and its #anchor a heading there; a link
    whose text is a page's file name leads to that page."""
    link = re.compile(r"\[([^\]]*)\]\(([^)\s]+)\)")
    broken = []
    for page in PAGES:
        path = ROOT / page
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for text, target in link.findall(line):
                if re.match(r"[a-z]+:", target):
                    continue  # a web address
                file, _, anchor = target.partition("#")
                dest = (path.parent / file).resolve() if file else path
                named = re.fullmatch(r"`?((?:docs/)?[\w-]+\.md)`?", text)
                if not dest.exists():
                    broken.append(f"{page}:{i} {target} (no such file)")
                elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                    broken.append(f"{page}:{i} {target} (no such heading)")
                elif named and Path(named.group(1)).name != dest.name:
                    broken.append(f"{page}:{i} [{text}]({target}) (the text names another page)")
    assert not broken, f"broken links: {broken}"


def test_every_page_a_doc_or_a_comment_names_exists():
    """``docs/<page>.md`` named in prose, in params.yaml's comments, a parameter overlay's
    (``params/``) or a Snakemake profile's (``profiles/``, ``workflow/profiles/``) is a page."""
    named = re.compile(r"\bdocs/([\w-]+\.md)")
    sources = [*PAGES, "params.yaml", *sorted(str(p.relative_to(ROOT)) for folder in ("params", "profiles", "workflow/profiles")
                                              for p in (ROOT / folder).rglob("*.yaml"))]
    assert any(s.startswith("params/") for s in sources)  # the overlays are read
    missing = [f"{source}:{i} docs/{name}" for source in sources
               for i, line in enumerate((ROOT / source).read_text(encoding="utf-8").splitlines(), 1)
               for name in named.findall(line) if not (ROOT / "docs" / name).is_file()]
    assert not missing, f"names a page that does not exist: {missing}"
