"""Progress of the long stages on a terminal (tqdm), and nothing at all when output is not one.

A stage wraps its slow loop (the bones of stage 04, the Table 4.2 cores of
stage 05, the figures of stage 07, ...) in :func:`steps`. The bar goes to
stderr, and only when stderr is a terminal and ``--quiet`` was not given
(:func:`set_quiet`), so piped and logged runs, ``--json`` output and the
tests see no extra bytes.
"""

import sys

_quiet = False


def set_quiet(quiet=True):
    """Silence every progress bar (the CLI's ``--quiet``)."""
    global _quiet
    _quiet = bool(quiet)


def enabled(stream=None):
    """True when bars are shown: stderr is a terminal and not ``--quiet``."""
    stream = sys.stderr if stream is None else stream
    return not _quiet and hasattr(stream, "isatty") and stream.isatty()


def steps(iterable, description, total=None):
    """``iterable``, with a progress bar named ``description`` where :func:`enabled`."""
    if not enabled():
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, desc=description, total=total, file=sys.stderr, leave=False, unit="step",
                dynamic_ncols=True)
