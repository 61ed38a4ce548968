"""List the scenes of a run (from the parameters alone), or keep workflow/scenes.yaml in step.

DVC's ``foreach`` stages are planned from workflow/scenes.yaml (allogrid.dvc_vars): the
scenes, the trainings with each network's file, the input sizes, the set of networks.
``--sync`` is DVC's first stage (and the same rule in Snakemake): when params.yaml no longer
matches the file, it rewrites the file and stops the run before any other stage, because
DVC planned that run from the old lists; the same command run again plans from the new ones.
"""

from __future__ import annotations

import sys
from pathlib import Path

# what the `scenes` stage writes when the vars file is in step: always the same bytes, so
# that its rerun after an unrelated edit reruns nothing after it
IN_STEP = "workflow/scenes.yaml lists the scenes, networks, frames and input sizes of params.yaml\n"


def add_arguments(parser) -> None:
    parser.add_argument("--split", default="all", choices=["train", "test", "all"],
                        help="which split's scene names to print (default: all)")
    parser.add_argument("--write", type=Path, help="write the DVC vars file (e.g. workflow/scenes.yaml)")
    parser.add_argument("--check", type=Path, help="fail if this vars file is out of date, changing nothing")
    parser.add_argument("--sync", type=Path,
                        help="the workflow's `scenes` stage: rewrite this vars file if it is out of date and then "
                             "fail, naming what changed (the run was planned from the old file); with --out")
    parser.add_argument("--out", type=Path, help="with --sync: the stamp written when the vars file is in step")


def run(args) -> int:
    from allogrid import dvc_vars
    from allogrid import params as P
    from allogrid.atomic import write_text_atomic
    from allogrid.errors import AllogridError
    from allogrid.scenes import scene_names
    from allogrid.writable import check_outputs

    params = P.load(args.params)
    if args.sync and not args.out:
        raise AllogridError("--sync needs --out: the stamp file the stage writes when the vars file is in step")
    check_outputs(files=[args.write, args.sync, args.out])
    # every network's module resolved (a missing one named) whatever the command is asked
    text = dvc_vars.render(params)
    if args.check:
        current = args.check.read_text() if args.check.is_file() else ""
        if current != text:
            raise AllogridError(
                f"{args.check} does not list the scenes and networks of {args.params}: run `allogrid scenes --write {args.check}`"
            )
        return 0
    if args.sync:
        changed = dvc_vars.sync(params, args.sync)
        if changed:
            raise AllogridError(f"{args.sync} was out of step with {args.params} ({'; '.join(changed)}); "
                                + _what_next(args.sync))
        write_text_atomic(args.out, IN_STEP)
        return 0
    if args.write:
        write_text_atomic(args.write, text)
        return 0
    sys.stdout.write("\n".join(scene_names(params, args.split)) + "\n")
    return 0


# where `dvc exp run --temp` and `dvc exp run --queue` run an experiment: a copy of the
# project, dropped when the run ends, the rewritten vars file with it
DVC_EXPERIMENT_COPIES = Path(".dvc", "tmp", "exps")


def _what_next(vars_file: Path) -> str:
    """After the vars file was rewritten: how the user gets DVC to plan from it."""
    if str(DVC_EXPERIMENT_COPIES) in str(Path.cwd()):
        return (f"DVC planned this experiment from the old file and ran nothing else, and its copy of the project, "
                f"the rewritten file with it, is dropped (`dvc exp run --temp` or `--queue`): set the value in "
                f"params.yaml, run `allogrid scenes --write {vars_file}` (or `make scenes`), then run or queue the "
                "experiment without -S, or run it in the workspace (plain `dvc exp run -S ...`, twice)")
    return ("it is rewritten now. DVC planned this run from the old file and ran nothing else: run the same "
            "command again (`dvc repro`; after `dvc exp run -S ...`, the same `dvc exp run -S ...` or "
            "`dvc exp run` again)")
