"""Shared fixtures."""

from __future__ import annotations

import os
import signal

os.environ.setdefault("ALLOGRID_NO_PROGRESS", "1")

# A suite started in the background of a non-interactive shell (`make test &`, some CI
# runners) inherits SIGINT ignored, and an ignored signal stays ignored in every process it
# starts: the Snakemake and `allogrid` children would shrug off the Ctrl-C that the
# interruption tests send, and run on. Give them the default back.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_collection_modifyitems(config, items):
    """The end-to-end runs (marked slow) first. `make test` spreads the test files over three
    pytest-xdist workers, each file whole on one worker and in this order (`-n 3 --dist
    loadfile --no-loadscope-reorder`): started first, the SLURM, DVC, end-to-end and kill
    files run side by side and beside the many short ones instead of after them. The last
    three share one uninterrupted run (micro_project.reference_run), which the first of
    them to ask makes and the others wait for; without xdist the order changes nothing."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
