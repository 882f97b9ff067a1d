"""Progress of long work: a bar on a terminal, log records otherwise.

Library code never prints. It reports through :mod:`logging` (each module's
``logging.getLogger(__name__)``) and wraps its long loops (fleet days, diagnosis candidates,
multi-start fits) in :func:`progress`. The command line decides what is shown: ``pam`` sets
the ``pam_casadi``, ``identification``, ``mpc`` and ``pam_app`` loggers to INFO (``--verbose``:
DEBUG, ``--quiet``: WARNING). A Python user sees nothing until they configure logging, e.g.
``logging.basicConfig(level=logging.INFO)``.
"""
from __future__ import annotations

import logging
import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

_log = logging.getLogger(__name__)


def _on_terminal() -> bool:
    """Whether standard error is an interactive terminal (where a bar can redraw)."""
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):  # replaced or closed stream
        return False


def shows_bar(logger: logging.Logger | None = None) -> bool:
    """Whether :func:`progress` draws a bar for ``logger`` (enabled for INFO, standard error
    a terminal) rather than logging records."""
    return (logger or _log).isEnabledFor(logging.INFO) and _on_terminal()


def progress(iterable: Iterable[T], *, total: int | None = None, desc: str = "",
             logger: logging.Logger | None = None, unit: str = "it") -> Iterator[T]:
    """Yield the items of ``iterable`` while showing how far the loop has come.

    On a terminal, and when ``logger`` is enabled for INFO, a :mod:`tqdm` bar on standard
    error; otherwise one INFO record per tenth of the loop (every item when ``total`` is
    unknown or below ten), so a log file shows progress without a bar's redraws.

    Parameters
    ----------
    iterable : iterable
        The loop's items.
    total : int, optional
        Number of items; ``len(iterable)`` when it has one.
    desc : str
        What the loop does, e.g. ``"candidate fits"``.
    logger : logging.Logger, optional
        Logger whose level decides whether progress shows; this module's by default.
    unit : str
        Name of one item on the bar.

    Yields
    ------
    object
        The items of ``iterable``, unchanged and in order.
    """
    log = logger or _log
    if total is None:
        try:
            # an iterable need not be Sized: the TypeError below is the check
            total = len(iterable)  # type: ignore[arg-type]
        except TypeError:
            total = None
    if not log.isEnabledFor(logging.INFO):
        yield from iterable
        return
    if shows_bar(log):
        from tqdm import tqdm

        yield from tqdm(iterable, total=total, desc=desc or None, unit=unit, leave=False,
                        file=sys.stderr, dynamic_ncols=True)
        return
    every = 1 if not total or total < 10 else max(1, total // 10)
    k = 0
    for k, item in enumerate(iterable, start=1):
        yield item
        if k % every == 0 or k == total:
            log.info("%s: %d/%s %s", desc or "progress", k, total if total else "?", unit)
