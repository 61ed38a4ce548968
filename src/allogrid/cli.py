"""The ``allogrid`` command line: one subcommand per pipeline stage.

Snakemake rules and DVC stages call these subcommands and nothing else. Each subcommand
lives in ``allogrid.commands.<name>`` and exposes ``add_arguments(parser)`` and
``run(args)``; heavy imports (torch, nuscenes) happen inside ``run`` so that ``--help`` and
parameter validation stay fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

from allogrid import __version__
from allogrid.errors import AllogridError
from allogrid.params import ParamsFiles

# subcommand -> module under allogrid.commands; adding a stage is one line here.
COMMANDS: dict[str, str] = {
    "data": "data",
    "synth": "synth",
    "grids": "grids",
    "grid-accuracy": "grid_accuracy",
    "grids-figure": "grids_figure",
    "download": "download",
    "scenes": "scenes",
    "sequences": "sequences",
    "train": "train",
    "lpips-weights": "lpips_weights",
    "evaluate": "evaluate",
    "predict": "predict",
    "report": "report",
    "reproduce": "reproduce",
    "profile": "profile",
    "check-network": "check_network",
    "readme": "readme",
    # analyses of a finished run (allogrid.analysis): they print, and the workflow runs none
    "error-budget": "error_budget",
    "train-fit": "train_fit",
    "extrapolation-spread": "extrapolation_spread",
    "ablate": "ablate",
}

log = logging.getLogger("allogrid")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="allogrid", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}",
                        help="print the installed package's version and exit")
    sub = parser.add_subparsers(dest="command", required=True, metavar="STAGE")
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(f"allogrid.commands.{module_name}")
        doc = (module.__doc__ or "").strip()
        p = sub.add_parser(name, help=doc.splitlines()[0] if doc else None, description=doc)
        p.add_argument("--params", action="append", type=str,
                       help="params file (default: params.yaml); given again, a profile merged over it")
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def configure_logging(verbose: bool) -> None:
    from allogrid.progress import TqdmLoggingHandler

    handler = TqdmLoggingHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s", "%H:%M:%S"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(logging.DEBUG if verbose else logging.INFO)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.params = ParamsFiles(args.params or ["params.yaml"])
    configure_logging(args.verbose)
    try:
        result = args._run(args)
    except AllogridError as exc:
        print(f"allogrid {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"allogrid {args.command}: interrupted", file=sys.stderr)
        return 130
    code = int(result or 0)
    if code == 0 and os.environ.get("DVC_STAGE"):
        # a stage of `dvc repro`: record it for Snakemake too (allogrid.workflow.record_in_snakemake)
        from allogrid.workflow import record_in_snakemake, snakemake_target

        target = snakemake_target(args.command, args)
        if target is not None:
            record_in_snakemake(target)
    return code


if __name__ == "__main__":
    sys.exit(main())
