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


def test_the_wheel_carries_the_licence_and_every_package_data_file(tmp_path):
    """A wheel built from the project's files holds LICENSE, the licence pyproject.toml
    names, and the files its package-data patterns name, each pattern matching one at least."""
    import fnmatch
    import shutil
    import zipfile

    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert (ROOT / "LICENSE").read_text(encoding="utf-8").splitlines()[0] == f"{pyproject['project']['license']} License"
    data = pyproject["tool"]["setuptools"]["package-data"]["allogrid"]
    unmatched = [p for p in data if not [f for f in PACKAGE.rglob("*") if fnmatch.fnmatch(str(f.relative_to(PACKAGE)), p)]]
    assert not unmatched, f"package-data patterns that match no file: {unmatched}"
    # a copy, so that the build's build/ and egg-info stay out of the checkout
    project = tmp_path / "project"
    shutil.copytree(SRC, project / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(ROOT / name, project / name)
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-build-isolation", "--no-deps", "--no-index",
                          "-q", "-w", str(tmp_path / "wheel"), str(project)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    (wheel,) = (tmp_path / "wheel").glob("allogrid-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    meta = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert f"License-Expression: {pyproject['project']['license']}" in meta.splitlines()
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names), names
    for pattern in data:
        assert fnmatch.filter(names, f"allogrid/{pattern}"), f"the wheel lacks allogrid/{pattern}"


def test_the_build_backend_takes_the_licence_as_pyproject_writes_it():
    """``license = "MIT"`` (an SPDX expression, PEP 639) needs setuptools 77 or newer: the
    build-system's lower bound must not allow an older one."""
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    assert isinstance(pyproject["project"]["license"], str)
    (setuptools,) = [Requirement(r) for r in pyproject["build-system"]["requires"] if Requirement(r).name == "setuptools"]
    assert not setuptools.specifier.contains("76.9") and setuptools.specifier.contains("77.0")


# modules the tests import that no distribution is asked for: the tests' own helpers, and pip,
# the installer every environment has (tests/test_conda_env.py reads its parser)
_TEST_HELPERS = {p.stem for p in (ROOT / "tests").glob("*.py")} | {"pip"}


def test_every_import_in_the_tests_is_declared_by_the_test_and_workflow_extras():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    extras = {canonicalize_name(Requirement(d).name) for e in ("test", "workflow")
              for d in project["optional-dependencies"][e]}
    bad = {m: why for m, why in undeclared_imports(ROOT / "tests", "allogrid", _declared_runtime() | extras).items()
           if m not in _TEST_HELPERS}
    assert not bad, f"imports of the tests that pyproject.toml's test and workflow extras do not provide: {bad}"


def test_the_readme_states_the_code_and_the_data_licences():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    licence = (ROOT / "README.md").read_text(encoding="utf-8").split("## Licence", 1)[1].split("\n## ", 1)[0]
    assert f"{pyproject['project']['license']} licence" in licence and "`LICENSE`" in licence
    assert "nuScenes" in licence and "CC BY-NC-SA 4.0" in licence
