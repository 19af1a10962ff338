"""What a command shows besides its result: progress bars and details, only with ``--verbose``.

A command prints one line on stdout when it succeeds (what it wrote, the
headline figure; :mod:`pipeline.report.stage_lines`) and, with ``--json``,
exactly one JSON document instead. Everything else is behind ``--verbose``
(:func:`set_verbose`): the details of a stage (:func:`info`, one line each on
stderr) and the progress bars of the slow loops (:func:`steps`: the bones of
stage 04, the Table 4.2 cores of stage 05, the mode animations of stage 07),
which also need stderr to be a terminal and no ``--quiet``. Warnings
(:func:`pipeline.core.errors.warn`) are not chatter: they always show, one line
each on stderr. Piped and logged runs, ``--json`` output and the tests see no
extra bytes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import sys
from tqdm import tqdm

if TYPE_CHECKING:
    from collections.abc import Iterable
    from typing import TextIO, TypeVar

    T = TypeVar("T")

_quiet = False
_verbose = False


def set_quiet(quiet: bool = True) -> None:
    """Silence every progress bar (the CLI's ``--quiet``; wins over ``--verbose``)."""
    global _quiet
    _quiet = bool(quiet)


def set_verbose(verbose: bool = True) -> None:
    """Show the details and, on a terminal, the progress bars (the CLI's ``--verbose``)."""
    global _verbose
    _verbose = bool(verbose)


def verbose() -> bool:
    """True under ``--verbose``."""
    return _verbose


def info(text: str) -> None:
    """One line of detail on stderr, under ``--verbose`` only."""
    if _verbose:
        print(text, file=sys.stderr)


def enabled(stream: TextIO | None = None) -> bool:
    """True when bars are shown: ``--verbose``, stderr is a terminal and not ``--quiet``."""
    stream = sys.stderr if stream is None else stream
    return _verbose and not _quiet and hasattr(stream, "isatty") and stream.isatty()


def steps(iterable: Iterable[T], description: str, total: int | None = None) -> Iterable[T]:
    """``iterable``, with a progress bar named ``description`` where :func:`enabled`."""
    if not enabled():
        return iterable
    return tqdm(iterable, desc=description, total=total, file=sys.stderr, leave=False, unit="step", dynamic_ncols=True)
