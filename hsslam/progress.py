"""Progress bars of runs, replays and sweeps (tqdm), off where they would only be noise.

A bar is drawn only when it is asked for, stderr is a terminal (a redirected log gets no
``\\r`` lines) and the ``hsslam`` logger lets warnings through (``hsslam -q`` raises it to
errors, which also silences the bar). While a bar is drawn, the ``hsslam`` logger's console
output goes through tqdm so that log lines do not break it.
"""

from __future__ import annotations

import contextlib
import logging
import sys
from collections.abc import Iterator
from typing import Any

PACKAGE_LOGGER = "hsslam"


def bar_wanted(enabled: bool) -> bool:
    """Whether a bar asked for (``enabled``) is drawn: stderr a terminal, not quiet."""
    quiet = not logging.getLogger(PACKAGE_LOGGER).isEnabledFor(logging.WARNING)
    return enabled and not quiet and _isatty(sys.stderr)


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


@contextlib.contextmanager
def progress_bar(
    total: int | None,
    enabled: bool,
    desc: str,
    unit: str,
    initial: int = 0,
    leave: bool = False,
) -> Iterator[Any]:
    """A tqdm bar over ``total`` items (``None``: a count and a rate, no false total),
    disabled as the module docstring says."""
    from tqdm import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    shown = bar_wanted(enabled)
    bar = tqdm(
        total=total,
        initial=initial,
        disable=not shown,
        desc=desc,
        unit=unit,
        leave=leave,
        dynamic_ncols=True,
    )
    redirect = (
        logging_redirect_tqdm([logging.getLogger(PACKAGE_LOGGER)])
        if shown
        else contextlib.nullcontext()
    )
    with bar, redirect:
        yield bar


__all__ = ["bar_wanted", "progress_bar"]
