"""User-facing errors and warnings.

A :class:`UserError` is the user's input at fault: the CLI prints its one-line
message (naming the file) to stderr and exits with status 2, without a
traceback. Anything else escaping a command is a bug of the tool (status 1).

A warning (:func:`warn`) is a record of the standard library's ``logging``, on
the logger ``pipeline`` (:data:`LOGGER`), level WARNING, its file in the
record's ``path``. A library user silences, filters or captures it the
standard way (``logging.getLogger("pipeline").setLevel(logging.ERROR)``,
pytest's ``caplog``); the command line shows it (:func:`warnings_to_stderr`)
as one line ``warning: <file>: <message>`` on stderr, never on stdout, which
carries ``--json``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import contextlib
import logging
import sys

if TYPE_CHECKING:
    import os
    from collections.abc import Iterator

#: The name of the logger of every warning of the pipeline.
LOGGER = "pipeline"


class UserError(Exception):
    """Bad input; ``str(error)`` is the one-line message shown to the user.

    Parameters
    ----------
    path : str or os.PathLike or None
        The file (or option) at fault, named first in the message.
    message : str
        What is wrong, in one line.
    """


    def __init__(self, path: os.PathLike | str | None, message: str) -> None:
        self.path = None if path is None else str(path)
        self.message = " ".join(str(message).split())
        super().__init__(self.message if self.path is None else f"{self.path}: {self.message}")


def warn(message: str, path: os.PathLike | str | None = None) -> None:
    """Log a one-line warning on the ``pipeline`` logger: ``<path>: <message>``, the file also as ``record.path``."""
    text = message if path is None else f"{path}: {message}"
    logging.getLogger(LOGGER).warning(text, extra={"path": None if path is None else str(path)})


class _StderrHandler(logging.Handler):
    """``warning: <text>`` on the ``sys.stderr`` of the moment (a test's or the fuzz campaign's redirection)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            print(f"warning: {record.getMessage()}", file=sys.stderr)
        except Exception:  # logging's rule: a handler does not raise
            self.handleError(record)


@contextlib.contextmanager
def warnings_to_stderr() -> Iterator[None]:
    """While the block runs, the pipeline's warnings are one line each on stderr, and nowhere else.

    The command line's setting (:func:`pipeline.cli.main`, a cohort's stage
    task): level WARNING whatever the root logger's, not passed on to the root
    logger's handlers (a line once, not twice); the logger is restored after.
    Inside another such block (a cohort run by the command line) it adds nothing.
    """
    logger = logging.getLogger(LOGGER)
    if any(isinstance(handler, _StderrHandler) for handler in logger.handlers):
        yield
        return
    handler = _StderrHandler()
    saved = logger.level, logger.propagate
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(saved[0])
        logger.propagate = saved[1]
