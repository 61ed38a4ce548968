"""The conda environment every rule names (`snakemake --sdm conda`) is one conda can build.

conda writes the environment file's pip list into a requirements file beside its copy of
the environment file and runs `pip install -r` on it: pip refuses options it does not take
there (``--no-deps``), and a relative path resolves from wherever Snakemake put that copy.
What pip's own parser accepts, and only names and versions, is what the list may hold."""

from __future__ import annotations

import hashlib
import re
import subprocess
import tomllib
from pathlib import Path

import yaml
from packaging.requirements import Requirement
from packaging.version import Version
from pip._internal.exceptions import RequirementsFileParseError
from pip._internal.network.session import PipSession
from pip._internal.req.req_file import parse_requirements

ROOT = Path(__file__).resolve().parents[1]
ENV = ROOT / "workflow" / "envs" / "allogrid.yaml"
POST_DEPLOY = ENV.with_suffix(".post-deploy.sh")


def _pip_list(env_file: Path) -> list[str]:
    deps = yaml.safe_load(env_file.read_text(encoding="utf-8"))["dependencies"]
    lists = [d["pip"] for d in deps if isinstance(d, dict) and "pip" in d]
    assert len(lists) == 1, f"{env_file}: expected one pip list, found {len(lists)}"
    return lists[0]


def pip_list_problems(lines: list[str], folder: Path) -> list[str]:
    """What is wrong with ``lines`` as the requirements file conda writes into ``folder``
    (one entry a line) for pip: its parse errors, options, editables, paths and URLs."""
    problems = [f"{line!r}: an option (pip takes few in a requirements file, and -r/-e paths "
                "resolve from Snakemake's copy of the environment file)" for line in lines if line.lstrip().startswith("-")]
    req_file = folder / "condaenv.requirements.txt"
    req_file.write_text("\n".join(lines) + "\n", encoding="utf-8")
    try:
        parsed = list(parse_requirements(str(req_file), session=PipSession()))
    except (RequirementsFileParseError, SystemExit) as exc:  # optparse exits on an unknown option
        return [*problems, f"pip refuses the file: {exc}"]
    for entry in parsed:
        if entry.is_editable:
            problems.append(f"{entry.requirement!r}: editable")
            continue
        try:
            req = Requirement(entry.requirement)
        except ValueError:
            problems.append(f"{entry.requirement!r}: a path or URL, not a name with a version")
            continue
        if req.url:
            problems.append(f"{entry.requirement!r}: a URL")
    return problems


def test_pip_accepts_the_pip_list_as_conda_writes_it(tmp_path):
    lines = _pip_list(ENV)
    assert lines, "the pip list is empty"
    assert pip_list_problems(lines, tmp_path) == []


def test_the_check_refuses_what_pip_or_the_copy_would_break_on(tmp_path):
    # the list this environment had: refused by pip (no such option: --no-deps), and paths
    # that only resolved because .snakemake/conda/ is two folders deep
    old = ["torch==2.13.0", "--no-deps", "-r ../../requirements/lock.txt", "-e ../.."]
    problems = pip_list_problems(old, tmp_path)
    assert any("pip refuses" in p and "--no-deps" in p for p in problems), problems
    assert sum("an option" in p for p in problems) == 3
    assert pip_list_problems(["torch==2.13.0", "./src"], tmp_path) == ["'./src': a path or URL, not a name with a version"]


def test_the_environment_names_the_current_lock():
    """Snakemake hashes only the environment file and its post-deploy script: the digest of
    the lock in the file's comment makes a new lock a new environment."""
    digest = hashlib.sha256((ROOT / "requirements" / "lock.txt").read_bytes()).hexdigest()
    found = re.findall(r"^# requirements/lock\.txt sha256: ([0-9a-f]{64})$", ENV.read_text(), flags=re.M)
    assert found == [digest], f"update {ENV.relative_to(ROOT)}'s lock digest to {digest}"


def test_the_post_deploy_script_installs_the_lock_and_the_package():
    text = POST_DEPLOY.read_text(encoding="utf-8")
    subprocess.run(["bash", "-n", str(POST_DEPLOY)], check=True)
    assert "pip install --quiet --no-deps -r requirements/lock.txt" in text
    assert "-e ." in text
    for path in re.findall(r"\b(requirements/lock\.txt|pyproject\.toml)\b", text):
        assert (ROOT / path).is_file(), path


def test_every_rule_names_this_environment():
    for rule_file in sorted((ROOT / "workflow" / "rules").glob("*.smk")):
        text = rule_file.read_text(encoding="utf-8")
        rules = re.findall(r"^rule \w+:", text, flags=re.M)
        envs = re.findall(r"^    conda:\n        \"([^\"]+)\"", text, flags=re.M)
        assert len(envs) == len(rules), f"{rule_file.name}: {len(rules)} rules, {len(envs)} conda: lines"
        assert {(rule_file.parent / e).resolve() for e in envs} <= {ENV}, rule_file.name


def test_the_environment_has_what_the_post_deploy_build_needs():
    """The post-deploy script installs the checkout with --no-build-isolation, so the build
    backend pyproject.toml names must already be in the environment, at a version its
    build-system accepts: conda-forge's pip brings setuptools only as a dependency it is
    dropping (from Python 3.13) and at no version in particular, and torch requires it only
    from Python 3.12."""
    assert "--no-build-isolation -e ." in POST_DEPLOY.read_text(encoding="utf-8")
    conda = [d for d in yaml.safe_load(ENV.read_text(encoding="utf-8"))["dependencies"] if isinstance(d, str)]
    build = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["build-system"]["requires"]
    for text in build:
        need = Requirement(text)
        specs = [Requirement(c.replace(" ", "")) for c in conda if Requirement(c.replace(" ", "")).name == need.name]
        assert specs, f"{ENV.name} lists no {need.name}, which {POST_DEPLOY.name} builds with ({text})"
        # the lowest version the environment's spec allows satisfies the build's requirement
        lows = [Version(s.version) for spec in specs for s in spec.specifier if s.operator in (">=", "==")]
        assert lows and all(need.specifier.contains(v) for v in lows), f"{specs} against {text}"
