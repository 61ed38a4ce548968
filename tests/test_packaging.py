"""The package is what pyproject.toml says it is: every module imports with the declared
runtime dependencies alone, every command-line option says what it is for, and
``allogrid --version`` gives the installed version."""

from __future__ import annotations

import argparse
import ast
import importlib.metadata as md
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from allogrid.cli import build_parser

ROOT = Path(__file__).parents[1]
SRC = ROOT / "src"
PACKAGE = SRC / "allogrid"


def _declared_runtime() -> set[str]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    return {canonicalize_name(Requirement(dep).name) for dep in project["dependencies"]}


def _literal_module(call: ast.Call) -> str | None:
    """The module a ``find_spec("x")`` or ``import_module("x")`` call names, if a literal."""
    name = call.func.attr if isinstance(call.func, ast.Attribute) else getattr(call.func, "id", None)
    if name in ("find_spec", "import_module") and call.args and isinstance(call.args[0], ast.Constant) \
            and isinstance(call.args[0].value, str) and not call.args[0].value.startswith("."):
        return call.args[0].value
    return None


def top_level_imports(root: Path) -> dict[str, list[str]]:
    """Every absolute import under ``root`` (deferred ones inside functions too, and modules
    looked up by a literal name), as top-level module -> the files that name it."""
    found: dict[str, list[str]] = {}
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Call) and _literal_module(node):
                names = [_literal_module(node)]
            else:
                continue
            for name in names:
                found.setdefault(name.split(".")[0], []).append(str(path.relative_to(root.parent)))
    return found


def undeclared_imports(root: Path, own: str, declared: set[str]) -> dict[str, str]:
    """Top-level modules imported under ``root`` that are neither the standard library, the
    package ``own`` itself, nor provided by a declared distribution: module -> why."""
    providers = md.packages_distributions()
    bad = {}
    for module, files in top_level_imports(root).items():
        if module == own or module in sys.stdlib_module_names:
            continue
        dists = {canonicalize_name(d) for d in providers.get(module, [])}
        if not dists:
            bad[module] = f"no installed distribution provides it ({files[0]})"
        elif not dists & declared:
            bad[module] = f"from {sorted(dists)}, not in pyproject.toml's dependencies ({files[0]})"
    return bad


def runtime_closure(declared: set[str]) -> set[str]:
    """The declared distributions and everything they require (no extras), as installed."""
    env = {**default_environment(), "extra": ""}
    todo, seen = list(declared), set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            requires = md.requires(name) or []
        except md.PackageNotFoundError:
            continue  # declared but not installed here (lpips's torchvision): nothing to allow
        for text in requires:
            req = Requirement(text)
            if req.marker is None or req.marker.evaluate(env):
                todo.append(canonicalize_name(req.name))
    return seen


def test_every_import_in_src_is_a_declared_runtime_dependency():
    bad = undeclared_imports(PACKAGE, "allogrid", _declared_runtime())
    assert not bad, f"imports that pyproject.toml's dependencies do not provide: {bad}"


def test_an_undeclared_import_is_found(tmp_path):
    """The check above can fail: a module that imports yaml without declaring PyYAML."""
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "mod.py").write_text("import os\n\ndef f():\n    import yaml\n    from pkg import mod\n")
    (pkg / "spec.py").write_text("import importlib.util\nimportlib.util.find_spec('psutil')\n")
    bad = undeclared_imports(pkg, "pkg", {"numpy"})
    assert set(bad) == {"yaml", "psutil"}, bad
    assert not undeclared_imports(pkg, "pkg", {"pyyaml", "psutil"})


# Run in a fresh interpreter: a finder first on sys.meta_path refuses every top-level module
# that an installed distribution provides unless that distribution is allowed, then every
# module of the package is imported.
_IMPORT_ALL = r"""
import importlib, importlib.abc, importlib.metadata as md, json, pkgutil, sys
from packaging.utils import canonicalize_name
allowed = set(json.loads(sys.argv[1]))
providers = md.packages_distributions()
class Undeclared(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        dists = {canonicalize_name(d) for d in providers.get(top, [])}
        if dists and top != "allogrid" and not dists & allowed:
            raise ModuleNotFoundError(f"{name}: from {sorted(dists)}, not a declared runtime dependency", name=name)
        return None
sys.meta_path.insert(0, Undeclared())
import allogrid
names = [m.name for m in pkgutil.walk_packages(allogrid.__path__, "allogrid.")]
for name in names:
    importlib.import_module(name)
print(json.dumps(names))
"""


def _run_guarded(script: str, allowed: set[str]) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    return subprocess.run([sys.executable, "-c", script, json.dumps(sorted(allowed | {"allogrid"}))],
                          capture_output=True, text=True, timeout=600, env=env)


def test_every_module_imports_with_only_the_declared_dependencies():
    out = _run_guarded(_IMPORT_ALL, runtime_closure(_declared_runtime()))
    assert out.returncode == 0, out.stderr[-3000:]
    files = {".".join(p.relative_to(SRC).with_suffix("").parts).removesuffix(".__init__")
             for p in PACKAGE.rglob("*.py")} - {"allogrid"}
    assert set(json.loads(out.stdout.splitlines()[-1])) == files  # every module, none skipped


def test_the_import_guard_refuses_an_undeclared_distribution():
    """The subprocess's guard can fail: with PyYAML left out of what it allows, importing the
    package's params module (which imports yaml) is refused."""
    script = _IMPORT_ALL.replace("import allogrid\n", "import allogrid\nimport allogrid.params\n", 1)
    out = _run_guarded(script, runtime_closure(_declared_runtime() - {"pyyaml"}) - {"pyyaml"})
    assert out.returncode != 0 and "not a declared runtime dependency" in out.stderr, out.stderr[-2000:]


def _options(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    """(subcommand path, option) of every argument in the parser tree."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _options(sub, (*path, name))
        elif not isinstance(action, argparse._HelpAction):
            yield path, action


def test_every_option_of_every_command_has_help_text():
    options = list(_options(build_parser()))
    assert len(options) > 50  # the walk reached the subcommands
    bare = [f"allogrid {' '.join(path)} {'/'.join(a.option_strings) or a.dest}"
            for path, a in options if not (a.help and a.help.strip())]
    assert not bare, f"options without help text: {bare}"


def test_version_is_the_installed_packages():
    try:
        installed = md.version("allogrid")
    except md.PackageNotFoundError:
        pytest.skip("allogrid is not installed (only on sys.path)")
    out = subprocess.run([sys.executable, "-m", "allogrid.cli", "--version"], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(SRC)})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"allogrid {installed}"
