"""The memory and run time each job asks a cluster for: measured per profile, in one table."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
TABLE = yaml.safe_load((ROOT / "workflow" / "resources.yaml").read_text())


def rules() -> set[str]:
    return {m for f in (ROOT / "workflow" / "rules").glob("*.smk")
            for m in re.findall(r"^rule (\w+):", f.read_text(), flags=re.M)}


def test_every_rule_has_a_measured_need_in_every_profile():
    profiles = [p.stem for p in (ROOT / "params").glob("*.yaml")] + ["default"]
    for profile in profiles:
        # a profile file's own name, as the report names it
        name = yaml.safe_load((ROOT / "params" / f"{profile}.yaml").read_text())["report"]["profile"] \
            if profile != "default" else "default"
        assert name in TABLE, f"workflow/resources.yaml has no entry for the {name!r} profile"
    for profile, needs in TABLE.items():
        assert set(needs) == rules(), profile
        for rule, need in needs.items():
            assert set(need) == {"mem_mb", "runtime"}, (profile, rule)
            assert all(isinstance(v, int) and v > 0 for v in need.values()), (profile, rule, need)


def test_the_paper_profile_asks_more_where_it_measured_more():
    # the two rows a cluster killed before they were measured: the data stage and a grid job
    assert TABLE["paper"]["data"]["mem_mb"] > TABLE["default"]["data"]["mem_mb"]
    assert TABLE["paper"]["grids"]["mem_mb"] > TABLE["default"]["grids"]["mem_mb"]


def test_snakemake_gives_each_job_the_measured_need():
    out = subprocess.run(["snakemake", "-n", "--forceall", "--cores", "1", "results/grid_accuracy.json"],
                         cwd=ROOT, capture_output=True, text=True, check=True).stdout
    grids = TABLE["default"]["grids"]
    assert f"mem_mb={grids['mem_mb']}" in out and f"runtime={grids['runtime']}" in out


def test_the_rules_that_download_run_where_snakemake_runs():
    """A cluster's compute nodes usually have no internet: the data stage (nuScenes'
    archives) and lpips_weights (the weights' sdist) are local rules, every other rule a
    cluster job; the SLURM profile sets no resources that a local rule would ignore."""
    script = (
        "from pathlib import Path\n"
        "from snakemake.api import SnakemakeApi\n"
        "from snakemake.settings.types import OutputSettings, ResourceSettings\n"
        "with SnakemakeApi(OutputSettings(quiet={'all'})) as api:\n"
        "    wf = api.workflow(resource_settings=ResourceSettings(cores=1), snakefile=Path('Snakefile'),"
        " workdir=Path('.'))._workflow\n"
        "    print(' '.join(sorted(wf._localrules)))\n"
    )
    out = subprocess.run(["python", "-c", script], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert out.split() == ["data", "lpips_weights", "scenes"]  # and the second-long check of DVC's lists
    slurm = yaml.safe_load((ROOT / "workflow" / "profiles" / "slurm" / "config.yaml").read_text())
    for key in ("set-resources", "set-threads"):
        assert not set(slurm.get(key, {})) & {"data", "lpips_weights"}, key
