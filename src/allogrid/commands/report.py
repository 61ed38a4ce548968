"""Table I, Fig. 3 and Fig. 4 (and what the paper lacks) from the evaluation outputs."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--metrics", default="results/metrics")
    parser.add_argument("--predictions", default="results/predictions")
    parser.add_argument("--data", default="resources/sequences")
    parser.add_argument("--out", default="results")


def run(args: argparse.Namespace) -> int:
    raise NotImplementedError
