"""Each stage declares the code it runs: every module of ``src/allogrid`` that its command
imports, directly or through others, at module level or inside a function, is in its
declared code (``allogrid.workflow.STAGE_CODE``), is plumbing (``UNDECLARED_CODE``), is a
network's own file (a training's and an evaluation's dep of its own) or is a package's
``__init__.py`` that holds only its docstring.

The imports are read from the sources (``ast``), not from a run: a module imported on one
branch only counts too, as it should (an edit of it can change what that branch computes).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

from allogrid.models import registry
from allogrid.workflow import STAGE_CODE, UNDECLARED_CODE, code_files

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
# the rule (stage) -> the command module it runs
COMMAND = {stage: stage for stage in STAGE_CODE} | {"evaluate_baseline": "evaluate"}
# the package's networks (each in models/<name>.py): each its trainings' own dep
NETWORKS = tuple(registry.names(trainable=True))


def module_file(name: str) -> Path | None:
    path = SRC / (name.replace(".", "/") + ".py")
    if path.is_file():
        return path
    path = SRC / name.replace(".", "/") / "__init__.py"
    return path if path.is_file() else None


def imported(name: str) -> set[str]:
    """The allogrid modules ``name`` imports anywhere in its source (and their packages)."""
    path = module_file(name)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            found |= {base} | {f"{base}.{a.name}" for a in node.names}  # a name may be a module
    modules = set()
    for m in found:
        if m.startswith("allogrid") and module_file(m) is not None:
            parts = m.split(".")
            modules |= {".".join(parts[:k]) for k in range(1, len(parts) + 1)}
    return modules


def closure(roots: list[str]) -> set[Path]:
    seen, todo = set(), list(roots)
    while todo:
        name = todo.pop()
        if name not in seen:
            seen.add(name)
            todo += imported(name)
    return {module_file(m).relative_to(ROOT) for m in seen}


def only_a_docstring(path: Path) -> bool:
    body = ast.parse((ROOT / path).read_text()).body
    return all(isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant) or
               isinstance(n, ast.ImportFrom) and n.module == "__future__" for n in body)


@pytest.mark.parametrize("stage", sorted(STAGE_CODE))
def test_a_stage_declares_every_module_it_runs(stage):
    roots = [f"allogrid.commands.{COMMAND[stage]}"]
    if stage in ("train", "evaluate"):
        roots += [f"allogrid.models.{net}" for net in NETWORKS]
    declared = {Path(f) for f in code_files(STAGE_CODE[stage], str(ROOT))}
    allowed = declared | {Path(f) for f in UNDECLARED_CODE}
    allowed |= {Path(f"src/allogrid/models/{net}.py") for net in NETWORKS} if stage in ("train", "evaluate") else set()
    missing = sorted(str(p) for p in closure(roots) - allowed if not (p.name == "__init__.py" and only_a_docstring(p)))
    assert missing == [], f"{stage} runs {missing}: declare them in allogrid.workflow.STAGE_CODE (and dvc.yaml)"


def test_the_plumbing_is_no_stage_code_and_every_path_exists():
    declared = {f for paths in STAGE_CODE.values() for f in code_files(paths, str(ROOT))}
    assert not declared & set(UNDECLARED_CODE)
    for path in [*UNDECLARED_CODE, *(p for paths in STAGE_CODE.values() for p in paths)]:
        assert (ROOT / path).exists(), path


def test_the_check_sees_an_import_inside_a_function(tmp_path, monkeypatch):
    """A module imported only inside a function counts (the grids stage imports torch and its
    readers late, to start fast)."""
    package = tmp_path / "src" / "allogrid"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text('"""x"""\n')
    (package / "a.py").write_text("def f():\n    from allogrid import b\n    return b\n")
    (package / "b.py").write_text("from allogrid.c import value\n")
    (package / "c.py").write_text("value = 1\n")
    this = sys.modules[__name__]
    monkeypatch.setattr(this, "SRC", tmp_path / "src")
    monkeypatch.setattr(this, "ROOT", tmp_path)
    assert closure(["allogrid.a"]) == {Path("src/allogrid") / n for n in ("__init__.py", "a.py", "b.py", "c.py")}
