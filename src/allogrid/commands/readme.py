"""Put a run's Table I and findings (results/table.md) into the README's results section."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", default="results/table.md", help="the report's Table I and findings")
    parser.add_argument("--readme", default="README.md")


def run(args: argparse.Namespace) -> int:
    from allogrid.report.readme import update

    update(args.readme, args.table)
    return 0
