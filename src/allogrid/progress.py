"""Progress bars that logging does not tear: log records go through ``tqdm.write``."""

from __future__ import annotations

import logging
import os
import sys

from tqdm.auto import tqdm


class TqdmLoggingHandler(logging.Handler):
    def emit(self, record: logging.LogRecord) -> None:
        try:
            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # logging must never raise
            self.handleError(record)


def progress(iterable=None, **kwargs):
    """A tqdm bar on stderr; silent when ALLOGRID_NO_PROGRESS is set (tests, CI logs)."""
    kwargs.setdefault("disable", bool(os.environ.get("ALLOGRID_NO_PROGRESS")))
    kwargs.setdefault("file", sys.stderr)
    kwargs.setdefault("dynamic_ncols", True)
    return tqdm(iterable, **kwargs)
