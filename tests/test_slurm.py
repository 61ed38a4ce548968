"""The micro profile through Snakemake's SLURM executor, on a real single-node cluster.

`.ci/slurm.sh` starts the cluster (Debian's slurm-wlm and munge on 127.0.0.1); CI runs it
before `make test` and sets ALLOGRID_REQUIRE_SLURM=1, so a missing cluster fails there
instead of skipping.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
import yaml

from micro_project import make_project, run

pytestmark = [pytest.mark.slurm, pytest.mark.slow]


def cluster_idle() -> bool:
    try:
        out = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return out.returncode == 0 and any(s.strip() in ("idle", "mix") for s in out.stdout.splitlines())


@pytest.fixture(scope="module")
def cluster():
    if not cluster_idle():
        if os.environ.get("ALLOGRID_REQUIRE_SLURM"):
            pytest.fail("no idle SLURM node: .ci/slurm.sh should have started one")
        pytest.skip("no SLURM cluster here (run .ci/slurm.sh as root to start one)")


def test_micro_profile_runs_through_the_slurm_executor(cluster, tmp_path):
    project = make_project(tmp_path)
    # every kind of job once: one network on one frame kind beside one baseline. The whole
    # micro DAG runs locally in tests/test_workflow_e2e.py; through SLURM each wave of jobs
    # costs the executor's status-check interval (it grows by 10 s while nothing finishes),
    # so the full DAG took 4-5 minutes here for nothing more that could fail.
    params = yaml.safe_load((project / "params.yaml").read_text())
    params["train"]["nets"], params["train"]["frames"] = ["predrnn"], ["allo"]
    params["evaluate"]["baselines"] = ["persistence"]
    (project / "params.yaml").write_text(yaml.safe_dump(params, sort_keys=False))
    # the CI node has 2 CPUs, ~23 GB and no GPU: shrink the profile's requests to fit it
    fit = []
    for rule in ("grids", "train", "evaluate", "evaluate_baseline"):  # data is a local rule
        fit += [f"{rule}:gpu=0", f"{rule}:mem_mb=2000", f"{rule}:cpus_per_task=1"]
    run(
        ["snakemake", "--workflow-profile", "workflow/profiles/slurm", "--jobs", "4",
         "--slurm-keep-successful-logs", "--slurm-no-account",
         "--slurm-init-seconds-before-status-checks", "1", "--seconds-between-status-checks", "2",
         "--set-resources", *fit, "--set-threads", "data=1", "train=1", "--default-resources", "mem_mb=1000", "runtime=30"],
        project, timeout=1200,
    )
    assert "PredRNN" in (project / "results/table.md").read_text()
    slurm_logs = list(Path(project, ".snakemake/slurm_logs").rglob("*"))
    assert any("rule_train" in str(p) for p in slurm_logs), "training must have run as SLURM jobs"
    assert any("rule_grids" in str(p) for p in slurm_logs), "each scene's grids must be a SLURM job"
    assert any("rule_evaluate" in str(p) for p in slurm_logs), "evaluation must have run as a SLURM job"
    assert not any("rule_data" in str(p) or "rule_lpips_weights" in str(p) for p in slurm_logs), \
        "the rules that download run where snakemake runs (workflow/rules/data.smk)"
