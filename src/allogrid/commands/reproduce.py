"""Run the whole study with Snakemake, continuing where an interrupted run stopped.

`make reproduce` calls this. It is `snakemake --cores N` plus one thing Snakemake cannot do
alone: after a run that was killed (SIGKILL, power loss, a closed terminal), it removes that
run's stale Snakemake lock, so the same command simply continues (allogrid.workflow). Jobs
the kill cut short are rerun; everything finished is kept (outputs are written atomically).
Extra arguments after `--` go to Snakemake.
"""

from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("--cores", default="2", help="Snakemake --cores (default: %(default)s)")
    parser.add_argument("snakemake_args", nargs="*", help="further Snakemake arguments (after --)")


def run(args) -> int:
    from allogrid.workflow import reproduce

    # profiles after params.yaml go to Snakemake, which merges them over it as the jobs do
    extra = [arg for path in args.params.paths if path != "params.yaml" for arg in ("--configfile", path)]
    return reproduce(["--cores", str(args.cores), *extra, *args.snakemake_args])
