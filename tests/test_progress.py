"""Progress bars: drawn only on a terminal, never when quiet, and with true totals."""

from __future__ import annotations

import io
import logging

import pytest

from hsslam.progress import bar_wanted, progress_bar


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def hsslam_logger():
    log = logging.getLogger("hsslam")
    level = log.level
    yield log
    log.setLevel(level)


def test_a_bar_is_drawn_only_on_a_terminal(monkeypatch, hsslam_logger):
    monkeypatch.setattr("sys.stderr", io.StringIO())
    assert not bar_wanted(True)
    monkeypatch.setattr("sys.stderr", _Terminal())
    assert bar_wanted(True) and not bar_wanted(False)
    hsslam_logger.setLevel(logging.ERROR)  # hsslam -q
    assert not bar_wanted(True)


def test_a_redirected_bar_writes_nothing(monkeypatch):
    err = io.StringIO()
    monkeypatch.setattr("sys.stderr", err)
    with progress_bar(10, True, "mapping", "arrival") as bar:
        for _ in range(10):
            bar.update(1)
    assert err.getvalue() == "" and bar.disable


def test_a_bar_on_a_terminal_counts_with_no_false_total(monkeypatch, hsslam_logger):
    term = _Terminal()
    monkeypatch.setattr("sys.stderr", term)
    with progress_bar(None, True, "mapping", "arrival") as bar:
        assert not bar.disable and bar.total is None
        bar.update(7)
        bar.refresh()
        assert bar.n == 7
    shown = term.getvalue().split("\r")
    assert any(line.startswith("mapping: 7arrival [") for line in shown), shown
    assert not any("7/" in line for line in shown)  # no "n/total" with a made-up total
