"""What the Snakemake rules need beyond file names: the parameter values a job depends on.

A rule's ``params: declared=...`` is Snakemake's rerun trigger for parameters: a change to
any value in it reruns the job. The keys are the same dotted names as the stage's
``params:`` list in dvc.yaml (tests/test_workflow_agree.py checks it), so both tools rerun a
job for exactly the same edits of params.yaml. Keys that only decide how fast or where a
job runs (threads, device choice) are in no list: see ``RUN_ONLY``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from typing import Any

from allogrid.params import input_sizes, model_epochs

# Keys no stage declares because they change no output. Every other leaf key of params.yaml
# is declared by some stage (tests/test_workflow_agree.py checks that none is forgotten).
RUN_ONLY = frozenset({
    "grids.device",            # the same torch code on either; where it runs, not what it gives
    "train.device",
    "train.threads",
    "train.channels_last",     # a memory layout: the same values, weights equal to float rounding (as threads)
    "train.checkpoint_steps",  # resume is exact (tests/test_train_resume.py): only how much a kill loses
    "evaluate.device",
})


def check_params_files(paths: Iterable[str]) -> None:
    """Read the params file and the profiles the workflow is given, merged in order as
    Snakemake merges them, and validate the result (the Snakefile's first act), so that a
    YAML error or a wrong value is refused with the file, the line or the key, as the
    `allogrid` commands refuse it, before Snakemake's own parser meets it."""
    from allogrid.params import load

    load(list(dict.fromkeys(str(p) for p in paths)))


def resolved_params(configfiles: Iterable[str]) -> dict[str, Any]:
    """What the commands read from params.yaml and each --configfile: the workflow's config.
    Snakemake's own merge knows no ``extends`` (allogrid.params.EXTENDS): with
    `--configfile params/paper-smoke.yaml` it would miss every key of paper.yaml."""
    from allogrid.params import load

    return load(list(dict.fromkeys(["params.yaml", *(str(p) for p in configfiles)])))


def params_files(configfiles: Iterable[str]) -> list[str]:
    """The `--params {params.file:q}` words of every job: params.yaml, then each
    --configfile in order (`params.yaml --params params/x.yaml`), so that the commands
    merge what Snakemake merged."""
    from allogrid.params import params_argv

    files = list(dict.fromkeys(["params.yaml", *(str(p) for p in configfiles)]))
    return [files[0], *params_argv(files[1:])]


def lookup(params: dict[str, Any], dotted: str) -> Any:
    """The value of ``a.b.c`` in ``params``; KeyError names the whole key."""
    node = params
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            raise KeyError(f"params has no key {dotted!r}")
        node = node[part]
    return node


def network_source(params: dict[str, Any], net: str) -> str:
    """The file of the module that registers network ``net`` (``models.<net>.module``, else
    ``allogrid.models.<net>``), relative to the working directory where it lies under it or
    the working directory holds the same module's file (_copy_in_working_directory): a
    dependency of that network's trainings in both tools, so that editing one network's file
    retrains that network only. Found without importing the module itself (no torch)."""
    import importlib.util
    import os
    import sys

    from allogrid.errors import AllogridError

    block = params["models"].get(net, {})
    module = block.get("module") or f"allogrid.models.{net}"
    if os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())  # as allogrid.models.registry.import_modules finds it
    try:
        spec, error = importlib.util.find_spec(module), None
    except (ImportError, ValueError) as exc:  # a parent package that is missing or fails to import
        spec, error = None, f"{type(exc).__name__}: {exc}"
    if spec is None or not spec.origin or not os.path.isfile(spec.origin):
        if "module" not in block:
            raise AllogridError(f"train.nets names {net!r}, but there is no file src/allogrid/models/{net}.py: a "
                                f"network outside the package names its module in models.{net}.module")
        why = error or f"no file {module.replace('.', '/')}.py under {os.getcwd()} or an installed package"
        raise AllogridError(f"train.nets names {net!r}, whose module models.{net}.module = {module!r} cannot be "
                            f"imported ({why}); expected a module under the project folder or an installed one")
    path = os.path.relpath(spec.origin)
    if not path.startswith(".."):
        return path
    return _copy_in_working_directory(module, spec.origin) or spec.origin


def _copy_in_working_directory(module: str, origin: str) -> str | None:
    """The same module's file in this project folder (under ``src/`` or at its top), where
    the import found it in another: a DVC experiment run with ``--temp`` or ``--queue`` runs in
    a copy of the project under ``.dvc/tmp/exps/``, while an editable install (``make env``)
    imports from the project itself. Without this, every network's file would be an absolute
    path outside the copy, workflow/scenes.yaml would not match, and the `scenes` stage would
    refuse every such experiment that reruns it. None where the folder holds no such file."""
    import os
    from pathlib import Path

    depth = module.count(".") + 1 + (Path(origin).name == "__init__.py")
    tail = Path(*Path(origin).parts[-depth:])
    for root in ("src", "."):
        candidate = Path(root) / tail
        if candidate.is_file():
            return os.path.normpath(candidate)
    return None


# The code each stage runs, declared in both tools so that an edit of it reruns the same
# stages: DVC lists these paths as deps (by content hash), Snakemake the files under them as
# inputs (by time stamp, `stage_code`). Each stage declares its command, its own package and
# every module of the others that it imports (tests/test_stage_code.py follows the imports and
# fails on one left out), but not the plumbing of UNDECLARED_CODE. A network's own file is its
# trainings' and evaluations' dep besides these (network_source).
# tests/test_workflow_agree.py checks that dvc.yaml says the same.
_A = "src/allogrid/"
# which scenes are train and test, from the parameters or nuScenes' tables
_SCENE_LISTS = [_A + "scenes.py", *(_A + f"data/{m}.py" for m in (
    "devkit", "frame_clock", "invariants", "points", "quaternions", "scene_record", "tables"))]
# a scene's records, sweeps and truth, as a grid job reads them
_SCENE_READING = [*_SCENE_LISTS, *(_A + f"data/{m}.py" for m in ("records", "splits", "synth/truth"))]
# a sequences folder and the arrays in it, as the trainings and evaluations read them
_SEQUENCE_READING = [_A + "npy.py", _A + "sequences/files.py"]
# what every trained network shares: its base class, the residual head's extrapolation, the
# registry, the ConvLSTM cell and the prediction loop
_NETWORK_SHARED = [_A + f"models/{m}.py" for m in ("base", "baselines", "convlstm", "predict", "registry")]
STAGE_CODE = {
    "scenes": [_A + "commands/scenes.py", _A + "dvc_vars.py", *_SCENE_LISTS],
    "data": [_A + "commands/data.py", _A + "data", _A + "scenes.py"],
    "lpips_weights": [_A + "commands/lpips_weights.py", _A + "metrics", _A + "data/download.py",
                      _A + "torch_files.py"],
    "grids": [_A + "commands/grids.py", _A + "grids", *_SCENE_READING, _A + "npy.py"],
    "grids_figure": [_A + "commands/grids_figure.py", _A + "grids", _A + "npy.py"],
    "grid_accuracy": [_A + "commands/grid_accuracy.py", _A + "commands/grids.py", _A + "grids", *_SCENE_READING,
                      _A + "npy.py", _A + "sequences/windows.py"],
    "sequences": [_A + "commands/sequences.py", _A + "sequences", _A + "grids/storage.py", *_SCENE_LISTS,
                  _A + "npy.py"],
    "train": [_A + "commands/train.py", *_NETWORK_SHARED, _A + "training", _A + "metrics/masking.py",
              *_SEQUENCE_READING, _A + "torch_files.py"],
    "evaluate": [_A + "commands/evaluate.py", _A + "metrics", *_NETWORK_SHARED, *_SEQUENCE_READING,
                 _A + "report/selection.py", _A + "torch_files.py"],
    "evaluate_baseline": [_A + "commands/evaluate.py", _A + "metrics", *(_A + f"models/{m}.py" for m in (
        "baselines", "predict", "registry")), *_SEQUENCE_READING, _A + "report/selection.py", _A + "torch_files.py"],
    "report": [_A + "commands/report.py", _A + "report", _A + "metrics/bootstrap.py", _A + "metrics/names.py",
               _A + "models/registry.py", *_SEQUENCE_READING],
}
# The plumbing that no stage declares: how a command starts, parses, checks, logs, shows
# progress and writes atomically, not what it computes. An edit of it reruns nothing in
# either tool; force what it should rerun (`snakemake -R RULE`, `dvc repro -f STAGE`).
UNDECLARED_CODE = [_A + f for f in (
    "__init__.py", "cli.py", "commands/__init__.py", "commands/arguments.py", "params.py", "workflow.py",
    "atomic.py", "errors.py", "progress.py", "writable.py", "jsonfile.py", "values.py", "startup.py",
    "devices.py")]


def code_files(paths: Iterable[str], root: str = ".") -> list[str]:
    """The files under ``paths`` (files or folders, relative to ``root``) that DVC hashes for
    them: every file but Python's byte-code caches (.dvcignore leaves those out too)."""
    import os

    files = []
    for path in paths:
        full = os.path.join(root, path)
        if os.path.isfile(full):
            files.append(path)
            continue
        for folder, dirs, names in os.walk(full):
            dirs[:] = sorted(d for d in dirs if d != "__pycache__")
            rel = os.path.relpath(folder, root)
            files += [os.path.join(rel, n) for n in sorted(names) if not n.endswith(".pyc")]
    return files


def stage_code(stage: str, root: str = ".") -> list[str]:
    """A rule's code inputs for Snakemake: the files of ``STAGE_CODE[stage]``."""
    return code_files(STAGE_CODE[stage], root)


# Training time per sequence of each network, relative (fp32, one thread, the default
# profile's configuration: 1.00, 0.53 and 0.67 s, `benchmarks/bench_models.py --amp fp32
# --threads 1`, 2026-12-15). A scheduling hint only: it changes no result.
TRAIN_COST_HINT = {"prednet": 1.0, "predrnn": 0.53, "lmc": 0.67}


def training_priority(params: dict[str, Any], net: str) -> float:
    """Snakemake priority of a training: its expected length (epochs x the net's cost per
    sequence), so that the longest trainings start first and the last one to finish does not
    run alone on an otherwise idle machine (longest-processing-time-first scheduling). A net
    without a hint (a user's own) starts first: its length is unknown, and started last it
    could run alone for longest."""
    if net not in TRAIN_COST_HINT:
        return max(training_priority(params, known) for known in TRAIN_COST_HINT)
    return round(float(model_epochs(params, net)) * TRAIN_COST_HINT[net], 3)


# Lists whose order changes no output: a job that declares one reruns when its members
# change, not when they are reordered. The report orders its rows itself (Table I's order,
# allogrid.report.paper.table_order). DVC compares lists in order, so its report stage reads
# the same set from workflow/scenes.yaml (`nets`, written by `allogrid scenes --write`).
ORDER_FREE = frozenset({"train.nets"})


# Values a job declares that no single key holds: the set of input sizes the sequences stage
# writes (every models.<net>.input_size: a network added at an existing size changes none of
# the sequences). DVC reads the same value from workflow/scenes.yaml.
DERIVED = {"input_sizes": input_sizes}


def declared_value(params: dict[str, Any], key: str) -> Any:
    """The value of ``key`` as a job declares it: sorted and without repeats if order-free."""
    if key in DERIVED:
        return DERIVED[key](params)
    value = lookup(params, key)
    return sorted(set(value)) if key in ORDER_FREE else value


def declared_values(params: dict[str, Any], keys: Iterable[str]) -> str:
    """The values of ``keys`` as one JSON string keyed by dotted name (a Snakemake param)."""
    return json.dumps({key: declared_value(params, key) for key in keys}, sort_keys=True)


def leaf_keys(params: dict[str, Any], prefix: str = "") -> list[str]:
    """Every dotted key of ``params`` whose value is not a mapping."""
    keys = []
    for name, value in params.items():
        dotted = f"{prefix}{name}"
        if isinstance(value, dict) and value:
            keys += leaf_keys(value, dotted + ".")
        else:
            keys.append(dotted)
    return keys


# --- `allogrid reproduce`: a run that the same command continues after any interruption ---
#
# Snakemake leaves its lock (.snakemake/locks) behind when it is killed, and refuses the next
# run until `snakemake --unlock`, because it cannot tell a dead run from a live one. This run
# can: it holds an flock on RUN_LOCK for as long as it lives (the kernel drops it when the
# process dies, SIGKILL included) and leaves RUN_MARKER while its Snakemake runs. So when a
# later run gets the flock and finds the marker, the Snakemake that wrote the lock is dead,
# and the lock is removed with Snakemake's own `--unlock`. A lock without the marker belongs
# to a Snakemake started some other way, live or dead: that is left to the user.
# Jobs the kill interrupted are rerun by `rerun-incomplete` in profiles/default/config.yaml.

RUN_LOCK = ".snakemake/allogrid-run.lock"
RUN_MARKER = ".snakemake/allogrid-run.running"


def reproduce(snakemake_args: list[str], workdir: str = ".", snakemake: str = "snakemake") -> int:
    """Run ``snakemake *snakemake_args`` in ``workdir``, first clearing the lock of a killed run."""
    import fcntl
    import logging
    import os
    import subprocess
    from pathlib import Path

    from allogrid.errors import AllogridError

    log = logging.getLogger(__name__)
    root = Path(workdir)
    (root / ".snakemake").mkdir(exist_ok=True)
    marker = root / RUN_MARKER
    with open(root / RUN_LOCK, "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise AllogridError(f"another `allogrid reproduce` (make reproduce) is running in {root.resolve()}; "
                                "wait for it to end") from None
        if marker.exists():
            log.warning("the previous run (pid %s) was interrupted: removing its Snakemake lock",
                        marker.read_text().strip() or "?")
            subprocess.run([snakemake, "--unlock"], cwd=root, check=True, stdout=subprocess.DEVNULL)
        marker.write_text(f"{os.getpid()}\n")
        code = subprocess.run([snakemake, *snakemake_args], cwd=root).returncode
        if code >= 0:  # Snakemake ended by itself and removed its lock; killed, it did not
            marker.unlink()
        return code


# --- one state for both tools: record a complete Snakemake run in DVC's dvc.lock ----------

def whole_dag(dag_settings, params_file: list[str]) -> bool:
    """Whether a Snakemake run built the whole DAG (default target) on params.yaml alone."""
    targets = set(dag_settings.targets) - {"all"}
    return not targets and not dag_settings.until and not dag_settings.omit_from and params_file == ["params.yaml"]


def record_in_dvc(workdir: str = ".", dvc: str = "dvc") -> bool:
    """`dvc commit` every stage, so that `dvc status` sees what Snakemake made as up to date.

    Called by the Snakefile's onsuccess handler only after a run of the whole DAG on
    params.yaml (the file dvc.yaml reads): every output then exists and is current with
    its inputs, parameters and code, which is exactly what `dvc commit` records. Nothing is
    recomputed; DVC hashes the outputs and caches those it caches. Returns whether it did.

    Skipped where the caller says dvc.lock is already current (``ALLOGRID_DVC_LOCK_CURRENT``
    set, as record_in_snakemake does for its `snakemake --touch` after a DVC stage): the commit
    would hash every output again to write the same lock (on a micro project after `dvc repro`,
    the touch takes 19-19.5 s with the commit and 4-5 s without, on a 2-core machine).
    """
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    root = Path(workdir)
    if os.environ.get("ALLOGRID_DVC_LOCK_CURRENT") or not (root / ".dvc").is_dir() or shutil.which(dvc) is None:
        return False
    check = subprocess.run(["allogrid", "scenes", "--check", "workflow/scenes.yaml"], cwd=root,
                           capture_output=True, text=True)
    if check.returncode != 0:
        print(f"dvc.lock not updated: {check.stderr.strip()}", file=sys.stderr)
        return False
    # DVC replaces each cached output by a copy (or link) of its cache entry: same bytes,
    # new mtime, which would look to Snakemake like updated inputs. Keep the old times.
    times = _mtimes(root)
    subprocess.run([dvc, "commit", "--force", "--quiet"], cwd=root, check=True)
    for path, (atime, mtime) in times.items():
        try:
            if path.stat().st_mtime_ns != mtime:
                os.utime(path, ns=(atime, mtime), follow_symlinks=False)
        except FileNotFoundError:
            pass
    print("recorded this run's outputs in dvc.lock (dvc commit): `dvc status` sees them as up to date",
          file=sys.stderr)
    return True


# The other way: a stage that DVC ran (DVC_STAGE is set in its environment) is recorded for
# Snakemake when it ends, so that after a plain `dvc repro` Snakemake has nothing to do
# either. `snakemake --touch TARGET` records the job that makes TARGET (and any job before
# it that Snakemake would rerun) as done, with this run's parameters, without running it.
# The commands DVC's stages run; each one's --out names its Snakemake job, or, where --out
# is a folder, the file in it named here does.
STAGE_COMMANDS = frozenset({"scenes", "data", "lpips-weights", "grids", "grids-figure", "grid-accuracy",
                            "sequences", "train", "evaluate", "report"})
FILE_IN_OUT_FOLDER = {"train": "model.pt", "report": "table.md"}


def snakemake_target(command: str, args) -> str | None:
    """The output that names this command's Snakemake job, or None for commands no stage runs."""
    import os

    out = getattr(args, "out", None)
    if command not in STAGE_COMMANDS or out is None:
        return None
    name = FILE_IN_OUT_FOLDER.get(command)
    return os.path.join(str(out), name) if name else str(out)


def record_in_snakemake(target: str, workdir: str = ".", snakemake: str = "snakemake") -> bool:
    """`snakemake --touch TARGET`, after a stage that DVC ran. A failure (no Snakefile here,
    no snakemake, a Snakemake run holding the lock) is reported and changes nothing: the
    stage's own outputs are complete either way. Returns whether it recorded the job."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    if not (Path(workdir) / "Snakefile").is_file() or shutil.which(snakemake) is None:
        return False
    env = {**os.environ, "ALLOGRID_DVC_LOCK_CURRENT": "1"}  # DVC writes its own lock for this stage
    proc = subprocess.run([snakemake, "--touch", "--cores", "1", "--quiet", "all", "--", target], cwd=workdir,
                          env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
        print(f"Snakemake's records not updated for {target} (`snakemake --touch` failed: {' / '.join(tail)}); "
              "`snakemake --touch --cores 1` records them later", file=sys.stderr)
        return False
    return True


def _mtimes(root) -> dict:
    """(atime, mtime) in ns of every file and folder under the workspace, but tool state."""
    import os
    from pathlib import Path

    skip = {".git", ".dvc", ".snakemake"}
    times = {}
    for folder, dirs, files in os.walk(root):
        dirs[:] = [d for d in dirs if d not in skip]
        for name in [*dirs, *files, "."]:
            path = Path(folder) / name
            st = path.stat(follow_symlinks=False)
            times[path] = (st.st_atime_ns, st.st_mtime_ns)
    return times


def measured_resources(path: str, params: dict[str, Any]) -> dict[str, dict[str, int]]:
    """Each rule's ``mem_mb`` and ``runtime`` [min] for this run's profile (``report.profile``)
    from the measured table at ``path`` (workflow/resources.yaml, which says how they were
    measured); a profile the table does not name gets the paper's, its largest."""
    import yaml

    with open(path) as f:
        table = yaml.safe_load(f)
    return table.get(params["report"]["profile"], table["paper"])
