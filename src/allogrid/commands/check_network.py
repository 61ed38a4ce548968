"""Check a network before the workflow trains it: build, shapes, a training step.

Runs the registry's checks (allogrid.models.checks) on one registered network, inside the
package or outside it: a network outside is imported from its block's ``models.<name>.module``
in the params file, or from ``--module``. Prints each check as it passes; the first that fails
ends the command with status 2 and a message that names the check and what was expected.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", help="the registered network, as in @register_model(NAME) and train.nets")
    parser.add_argument("--module", default=None,
                        help="import this module first (e.g. extnets.tinynet, from the working directory), "
                             "for a network not yet in the params file")


def run(args: argparse.Namespace) -> int:
    import importlib
    import os
    import sys

    from allogrid.errors import AllogridError
    from allogrid.models import registry
    from allogrid.models.checks import run_checks
    from allogrid.params import load

    registry.import_modules(load(args.params))
    if args.module:
        if os.getcwd() not in sys.path:
            sys.path.append(os.getcwd())  # as registry.import_modules finds a project's module
        try:
            importlib.import_module(args.module)
        except Exception as exc:  # an ImportError, or a SyntaxError in the user's file: named, not a traceback
            raise AllogridError(f"--module: cannot import {args.module!r} ({type(exc).__name__}: {exc}); expected "
                                "a module under the working directory or an installed one") from exc
    run_checks(args.name, report=lambda line: print(f"ok  {line}", flush=True))
    print(f"network {args.name!r} passes every check")
    return 0
