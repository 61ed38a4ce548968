"""Put a run's Table I and findings (results/table.md) into the README's results section, and
its metrics per horizon (results/plots/horizons.md) into the docs' results page."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", default="results/table.md", help="the report's Table I and findings")
    parser.add_argument("--readme", default="README.md", help="the README whose results section is replaced")
    parser.add_argument("--horizons", default="results/plots/horizons.md", help="the report's metrics per horizon")
    parser.add_argument("--results-page", default="docs/results.md", help="the page that shows them")
    parser.add_argument("--tag", default=None,
                        help="the git tag that names the run (default: the tag on the table's commit)")


def run(args: argparse.Namespace) -> int:
    from allogrid.report.readme import HORIZONS, TABLE, update

    update([(args.readme, args.table, TABLE), (args.results_page, args.horizons, HORIZONS)], args.tag)
    return 0
