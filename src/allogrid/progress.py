"""Progress a user can read, in a terminal and in a job log.

In a terminal a stage shows a tqdm bar, redrawn in place with carriage returns; log records
go through ``tqdm.write`` so that they do not tear it. Where stderr is not a terminal (a
Snakemake or SLURM job log, a pipe) a redrawn bar would leave hundreds of '\r'-joined
updates on one line, so ``progress`` writes instead a whole line every ``STEP_PERCENT``
percent and one at the end (every ``UNKNOWN_TOTAL_EVERY_S`` seconds where the total is not
known), and never a carriage return. ALLOGRID_NO_PROGRESS silences both (tests, CI logs).
"""

from __future__ import annotations

import logging
import os
import sys
import time

from tqdm.auto import tqdm
from tqdm.std import tqdm as std_tqdm

STEP_PERCENT = 5
UNKNOWN_TOTAL_EVERY_S = 30.0
LINE_FORMAT = "{percentage:3.0f}% ({n_fmt}/{total_fmt} {unit}) [{elapsed}<{remaining}, {rate_fmt}{postfix}]"


class TqdmLoggingHandler(logging.Handler):
    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # logging must never raise
            self.handleError(record)


class LineProgress(std_tqdm):
    """A tqdm whose display is whole lines: one when a ``STEP_PERCENT`` step is passed (or
    ``UNKNOWN_TOTAL_EVERY_S`` has passed, without a total) and one at the end."""

    def __init__(self, *args, **kwargs):
        self._last_step = -1
        self._last_line_t: float | None = None
        self._last_n: int | None = None
        super().__init__(*args, **kwargs)

    def _due(self) -> bool:
        if self.total:
            step = min(int(100 * self.n / self.total), 100) // STEP_PERCENT
            if step <= self._last_step:
                return False
            self._last_step = step
            return True
        now = time.monotonic()
        if self._last_line_t is not None and now - self._last_line_t < UNKNOWN_TOTAL_EVERY_S:
            return False
        self._last_line_t = now
        return True

    def _line(self) -> None:
        self._last_n = self.n
        if self.total and self.n > self.total:  # a total that was an estimate: tqdm would print "?"
            self.total = self.n
        self.fp.write(self.format_meter(**self.format_dict) + "\n")
        self.fp.flush()

    def display(self, msg=None, pos=None):
        if msg == "":  # tqdm's close (leave=False): the end's line instead of clearing the bar
            if self._last_n != self.n:
                self._line()
            return False
        if self._due():
            self._line()
        return True

    def clear(self, nolock=False):
        """Nothing to clear: a written line stays (tqdm.write calls this around a log record)."""

    def moveto(self, n):
        """Lines are not redrawn in place."""

    def close(self):
        self.leave = False  # the final line is written by display(msg="")
        super().close()


def _is_terminal(file) -> bool:
    isatty = getattr(file, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed file
        return False


def progress(iterable=None, **kwargs):
    """A tqdm bar on stderr, or lines where stderr is not a terminal (``LineProgress``);
    silent when ALLOGRID_NO_PROGRESS is set or ``disable`` is true (``None`` is not)."""
    if os.environ.get("ALLOGRID_NO_PROGRESS"):
        kwargs["disable"] = True
    elif kwargs.get("disable") is None:  # tqdm's None would mean "off where not a terminal"
        kwargs["disable"] = False
    kwargs.setdefault("file", sys.stderr)
    if _is_terminal(kwargs["file"]):
        kwargs.setdefault("dynamic_ncols", True)
        return tqdm(iterable, **kwargs)
    if kwargs.get("total") is not None or hasattr(iterable, "__len__"):
        kwargs.setdefault("bar_format", ("{desc}: " if kwargs.get("desc") else "") + LINE_FORMAT)
    return LineProgress(iterable, **kwargs)
