"""Progress in a job log: whole lines every few percent, never a carriage return."""

from __future__ import annotations

import io
import itertools
import logging
import re
import sys

import pytest

from allogrid.progress import STEP_PERCENT, LineProgress, TqdmLoggingHandler, progress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture(autouse=True)
def shown(monkeypatch):
    monkeypatch.delenv("ALLOGRID_NO_PROGRESS", raising=False)


def percentages(text: str) -> list[int]:
    return [int(m) for m in re.findall(r"^(?:\w+: )?\s*(\d+)% \(", text, flags=re.M)]


def test_a_log_gets_a_line_every_step_and_no_carriage_return():
    log = io.StringIO()
    assert list(progress(range(200), file=log, desc="grids", unit="frame", mininterval=0, miniters=1)) == list(range(200))
    text = log.getvalue()
    assert "\r" not in text
    assert percentages(text) == list(range(0, 101, STEP_PERCENT))
    assert text.count("\n") == len(text.splitlines()) == 100 // STEP_PERCENT + 1


def test_at_tqdms_own_pace_the_lines_rise_and_end_at_100():
    log = io.StringIO()
    bar = progress(total=1000, file=log, desc="sequences")
    for _ in range(1000):
        bar.update()
    bar.close()
    text = log.getvalue()
    seen = percentages(text)
    assert "\r" not in text and seen[-1] == 100 and seen == sorted(set(seen))
    assert all(b - a >= STEP_PERCENT for a, b in itertools.pairwise(seen))


def test_a_resumed_bar_and_one_without_a_total():
    log = io.StringIO()
    bar = progress(total=10, initial=4, file=log, desc="train", mininterval=0, miniters=1)
    for _ in range(6):
        bar.update()
    bar.close()
    assert percentages(log.getvalue()) == [40, 50, 60, 70, 80, 90, 100]
    log = io.StringIO()
    bar = progress(file=log, desc="data", mininterval=0, miniters=1)
    bar.update(3)
    bar.close()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and lines[0].startswith("data: 0") and lines[-1].startswith("data: 3")


def test_log_records_between_lines_clear_nothing(monkeypatch):
    log = io.StringIO()
    monkeypatch.setattr(sys, "stderr", log)
    logger = logging.getLogger("allogrid.test_progress")
    handler = TqdmLoggingHandler()
    logger.addHandler(handler)
    try:
        bar = progress(total=4, desc="evaluate", mininterval=0, miniters=1)
        assert isinstance(bar, LineProgress)
        for i in range(4):
            logger.warning("record %d", i)
            bar.update()
        bar.close()
    finally:
        logger.removeHandler(handler)
    text = log.getvalue()
    assert "\r" not in text and "record 3" in text and percentages(text)[-1] == 100


def test_a_terminal_gets_tqdms_bar_and_the_switch_silences_both(monkeypatch):
    screen = Terminal()
    bar = progress(range(3), file=screen, mininterval=0)
    assert not isinstance(bar, LineProgress)
    list(bar)
    assert "\r" in screen.getvalue()
    # disable=None is tqdm's "off where not a terminal": here a log gets its lines
    log = io.StringIO()
    list(progress(range(3), file=log, mininterval=0, disable=None))
    assert percentages(log.getvalue())[-1] == 100
    monkeypatch.setenv("ALLOGRID_NO_PROGRESS", "1")
    for file in (io.StringIO(), Terminal()):
        list(progress(range(3), file=file, mininterval=0))
        list(progress(range(3), file=file, mininterval=0, disable=False))
        assert file.getvalue() == ""


def test_a_total_that_was_an_estimate_ends_at_100():
    """The grids stage's frame count is known before it runs, but a total that came out low
    must not end a log on tqdm's "?" for an unknown total."""
    log = io.StringIO()
    bar = progress(total=2, file=log, desc="grids", mininterval=0, miniters=1)
    bar.update(3)
    bar.close()
    assert log.getvalue().splitlines()[-1].startswith("grids: 100% (3/3")
