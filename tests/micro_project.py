"""A throwaway copy of the project on the micro profile, for end-to-end workflow tests."""

from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]

COPY = ["Snakefile", "workflow", "dvc.yaml", ".dvcignore", "src"]


def project_env(cwd) -> dict[str, str]:
    """The environment of a command in a project copy: its own snapshot of src/ comes first,
    so that edits to the working tree during a test run cannot reach the copy's jobs (and
    the code DVC hashes is the code that runs)."""
    env = {**os.environ, "ALLOGRID_NO_PROGRESS": "1"}
    src = Path(cwd) / "src"
    if (src / "allogrid").is_dir():
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(src), env.get("PYTHONPATH")]))
    return env


def run(cmd, cwd, check=True, env_extra=None, **kw):
    env = {**project_env(cwd), **(env_extra or {})}
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, env=env, **kw)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")
    return proc


def write_profile_params(profile: str, dest: Path) -> None:
    """``dest`` = params.yaml with ``params/<profile>.yaml`` merged over it, as
    `make reproduce PROFILE=<profile>` writes it."""
    from allogrid.commands.profile import merged_profile

    merged = merged_profile(ROOT / "params.yaml", ROOT / "params" / f"{profile}.yaml", profile)
    dest.write_text(yaml.safe_dump(merged, sort_keys=False))


def make_project(dest: Path, profile: str = "micro") -> Path:
    for name in COPY:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, dest / name, symlinks=True, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(src, dest / name)
    write_profile_params(profile, dest / "params.yaml")
    shutil.copytree(ROOT / "profiles" / "default", dest / "profiles" / "default")  # Snakemake's workflow profile
    (dest / ".gitignore").write_text("/resources/\n/results/\n/logs/\n.snakemake/\n")
    run(["allogrid", "scenes", "--write", "workflow/scenes.yaml"], dest)
    run(["git", "init", "-q"], dest)
    run(["git", "config", "user.email", "ci@allogrid"], dest)
    run(["git", "config", "user.name", "ci"], dest)
    run(["dvc", "init", "-q"], dest)
    run(["dvc", "config", "core.analytics", "false"], dest)
    run(["git", "add", "-A"], dest)
    run(["git", "commit", "-qm", "micro project"], dest)
    return dest


def set_param(project: Path, dotted: str, value) -> None:
    params = yaml.safe_load((project / "params.yaml").read_text())
    node = params
    *head, last = dotted.split(".")
    for key in head:
        node = node[key]
    node[last] = value
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))


def get_param(project: Path, dotted: str):
    node = yaml.safe_load((project / "params.yaml").read_text())
    for key in dotted.split("."):
        node = node[key]
    return node


def snakemake_planned(project: Path, *targets: str, force: bool = False) -> list[str]:
    """Jobs a dry run would execute, as `rule` or `rule:wildcards` strings."""
    args = ["snakemake", "-n", "--cores", "2", *targets] + (["--forceall"] if force else [])
    out = run(args, project).stdout
    jobs = []
    for block in re.split(r"\n(?=\[[^\n]*\]\n(?:local)?rule )", out):
        m = re.search(r"^(?:local)?rule (\w+):", block, re.M)
        if not m or m.group(1) == "all":
            continue
        wc = re.search(r"^    wildcards: (.*)$", block, re.M)
        jobs.append(m.group(1) + (f":{wc.group(1)}" if wc else ""))
    return sorted(jobs)


def dvc_ran(output: str) -> list[str]:
    return sorted(set(re.findall(r"Running stage '([^']+)'", output)))


def dvc_changed(project: Path) -> list[str]:
    """Stages `dvc status` reports as changed."""
    return sorted(json.loads(run(["dvc", "status", "--json"], project).stdout or "{}"))


@contextmanager
def edited(project: Path, dotted: str, change):
    """params.yaml with ``dotted`` set to ``change(old value)`` inside the block, restored after."""
    old = get_param(project, dotted)
    set_param(project, dotted, change(old))
    try:
        yield old
    finally:
        set_param(project, dotted, old)


def metrics_of(project: Path) -> dict[str, dict]:
    return {p.name: json.loads(p.read_text()) for p in sorted((project / "results/metrics").glob("*.json"))}


def shared_dir(tmp_path_factory) -> Path:
    """A folder that every pytest-xdist worker of this session sees (the session's base
    temporary folder; without xdist, this process's own)."""
    base = tmp_path_factory.getbasetemp()
    return (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "micro-reference"


def reference_run(tmp_path_factory) -> tuple[Path, dict[str, dict], float | None]:
    """The micro project after one uninterrupted `snakemake --cores 2`, made once a session.

    Returns the project, the metrics of that run and its wall time (None where an earlier
    caller made it). The end-to-end tests go on working in the project, the DVC tests in a
    copy of it (copy_of_reference); the kill test, on another worker, compares its end result
    with the metrics. An flock makes the first
    caller build it and the others wait for it; a caller that finds a half-built project
    (the first one failed) builds it again.
    """
    shared = shared_dir(tmp_path_factory)
    shared.mkdir(parents=True, exist_ok=True)
    project, done = shared / "project", shared / "reference-metrics.json"
    with open(shared / "reference.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, or the process dies
        if done.is_file():
            return project, json.loads(done.read_text()), None
        shutil.rmtree(project, ignore_errors=True)
        shutil.rmtree(shared / "pristine", ignore_errors=True)
        project.mkdir()
        make_project(project)
        t0 = time.monotonic()
        run(["snakemake", "--cores", "2"], project)
        elapsed = time.monotonic() - t0
        metrics = metrics_of(project)
        # a copy that no test changes, for the files that work beside the end-to-end file
        shutil.copytree(project, shared / "pristine", symlinks=True)
        done.write_text(json.dumps(metrics))
        return project, metrics, elapsed


def copy_of_reference(tmp_path_factory, name: str) -> Path:
    """A project of one's own, as the uninterrupted reference run left it (its outputs,
    Snakemake's and DVC's records, the git history), whatever the end-to-end tests have
    changed in the reference project since. Times are kept, so both tools see it up to date."""
    reference_run(tmp_path_factory)
    dest = tmp_path_factory.mktemp(name) / "project"
    shutil.copytree(shared_dir(tmp_path_factory) / "pristine", dest, symlinks=True)
    return dest


def as_snakemake_job(stage: str) -> str:
    """DVC's stage name as micro_project.snakemake_planned names the same Snakemake job."""
    rule, _, item = stage.partition("@")
    if not item:
        return rule
    if rule == "grids" or rule == "grids_figure":
        return f"{rule}:scene={item}"
    if rule == "sequences":
        return f"{rule}:frame={item}"
    model, frame = item.rsplit("-", 1)
    key = "baseline" if rule == "evaluate_baseline" else "net"
    return f"{rule}:{key}={model}, frame={frame}"


def planned_by_snakemake(project, tmp_path, name: str, *targets: str) -> list[str]:
    """Snakemake's plan for ``project``, read in a copy (it rewrites workflow/scenes.yaml as it parses)."""
    twin = tmp_path / name
    shutil.copytree(project, twin, symlinks=True)
    return snakemake_planned(twin, *targets)


def repro_twice(project, *cmd: str) -> tuple[str, list[str]]:
    """The first run's refusal (its stderr) and the stages the second run ran."""
    first = run(list(cmd), project, check=False)
    assert first.returncode != 0, "DVC ran from lists that no longer match params.yaml"
    assert dvc_ran(first.stdout) == ["scenes"], "the check must stop the run before any other stage"
    return first.stderr, dvc_ran(run(list(cmd), project).stdout)


def assert_both_tools_done(project):
    assert snakemake_planned(project) == [], "a plain `dvc repro` must leave Snakemake nothing to do"
    assert dvc_changed(project) == []
