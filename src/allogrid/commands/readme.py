"""Put a run's Table I in short into the README, and its full Table I with the findings
(results/table.md) and its metrics per horizon (results/plots/horizons.md) into the docs'
results page."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--table", default="results/table.md", help="the report's Table I and findings")
    parser.add_argument("--readme", default="README.md", help="the page that shows Table I in short")
    parser.add_argument("--horizons", default="results/plots/horizons.md", help="the report's metrics per horizon")
    parser.add_argument("--results-page", default="docs/results.md", help="the page that shows the full Table I, the findings and the metrics per horizon")


def run(args: argparse.Namespace) -> int:
    from allogrid.report.readme import update

    update(args.readme, args.results_page, args.table, args.horizons)
    return 0
