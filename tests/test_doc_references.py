"""Every git reference in the user-facing pages resolves in a fresh clone of the branch.

Only a branch reaches a clone: git tags stay behind in the repository they were made in, and
so does a commit of another branch. A page that names an old result names the commit of the
branch that reproduces it (``git checkout COMMIT && make reproduce``); this test fails on a
hex word that is not a commit in the history of HEAD, and on a tag-like name."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
PAGES = ["README.md", "CHANGELOG.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md")),
         # the comments of the files a user edits or reads beside the docs say where figures come from
         "params.yaml", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "params").glob("*.yaml")),
         *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "workflow").glob("*.yaml"))]
# a word of 7 to 40 hex digits with a letter and a digit in it: what an abbreviated commit looks
# like; one that runs into "…" is an excerpt of a checksum (sha256 `a286e44c…fc693b`), not a commit
HEXWORD = re.compile(r"(?<![\w…])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}(?![\w…])")
# a name with a date in it, the way runs were tagged (release-run-2026-12-21b), or a git tag command
TAG_LIKE = re.compile(r"\b[a-z][a-z0-9]*(?:-[a-z0-9]+)*-(?:\d{4}|YYYY)-(?:\d\d|MM)-(?:\d\d|DD)[a-z]?\b|\bgit tag\b")
# a page that tells the history may say that tags were once used; it may not name one
HISTORY = "CHANGELOG.md"


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)


def _history() -> None:
    """Skip where there is no full git history to check against (a tarball, a shallow clone)."""
    if shutil.which("git") is None or _git("rev-parse", "--git-dir").returncode != 0:
        pytest.skip("not a git checkout: no history to check the pages' commits against")
    if _git("rev-parse", "--is-shallow-repository").stdout.strip() == "true":
        pytest.skip("a shallow clone: old commits are missing by design")


def _words(pattern: re.Pattern, pages=PAGES):
    for page in pages:
        for i, line in enumerate((ROOT / page).read_text(encoding="utf-8").splitlines(), 1):
            for found in pattern.finditer(line):
                yield f"{page}:{i}", found.group(0)


def test_every_commit_a_page_names_is_in_the_history_of_head():
    _history()
    missing, elsewhere = [], []
    for where, word in _words(HEXWORD):
        if _git("cat-file", "-e", f"{word}^{{commit}}").returncode != 0:
            missing.append(f"{where} {word}")
        elif _git("merge-base", "--is-ancestor", word, "HEAD").returncode != 0:
            elsewhere.append(f"{where} {word}")
    assert not missing, f"hex words that are no commit of this repository (name a commit of the branch): {missing}"
    assert not elsewhere, f"commits that the branch does not reach (a clone lacks them): {elsewhere}"


def test_no_page_names_a_git_tag():
    """Tags do not travel with a clone: a run is named by its commit."""
    hits = [f"{where} {word}" for where, word in _words(TAG_LIKE)
            if not (where.startswith(HISTORY) and word == "git tag")]
    assert not hits, f"tag-like names (name the commit instead, git rev-parse TAG^{{commit}}): {hits}"


def test_the_check_tells_commits_from_other_hex_words():
    line = "at `73f0e9e33846`, sha256 `a286e44c…fc693b`, 0.9964, c0ffee, deadbeefcafe, run_5cbded5c"
    assert HEXWORD.findall(line) == ["73f0e9e33846"]
    assert TAG_LIKE.findall("tag `release-run-2026-12-21b`, the 2026-12-25 entry, release-run-YYYY-MM-DD") == [
        "release-run-2026-12-21b", "release-run-YYYY-MM-DD"]
