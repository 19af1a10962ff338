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

Only the edge raises a UserError: the modules that read a user's file, the
command line or ``specimen.toml`` (docs/design.md, "Errors: the edge and the
kernels"). A kernel raises ``ValueError`` in its own terms; the edge names the
file it read with :func:`blame`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import contextlib
import logging
import sys
from contextlib import contextmanager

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


class InputError(ValueError):
    """A kernel's refusal of one of several inputs it was handed by name, in the kernel's own terms.

    Parameters
    ----------
    path : str or os.PathLike or None
        That input as the caller named it (a bone's file); None: the caller's
        :func:`blame` names it.
    message : str
        What is wrong.
    remedy : str, optional
        A key of :data:`REMEDIES`: what the user can do, which the edge says in
        its own terms (a command-line flag, a specimen.toml key).
    """

    def __init__(self, path: os.PathLike | str | None, message: str, remedy: str | None = None) -> None:
        self.path, self.remedy = path, remedy
        super().__init__(message)


#: What the user can do about a kernel's :class:`InputError`, in the edge's terms.
REMEDIES = {
    "units": "set mesh_units in specimen.toml or --units",
    "size-check": "--no-size-check accepts it",
}


def user_message(error: ValueError) -> str:
    """A kernel's ValueError as the words the user reads: its own, and the remedy of an :class:`InputError`."""
    remedy = getattr(error, "remedy", None)
    return f"{error}" + (f" ({REMEDIES[remedy]})" if remedy else "")


def as_user_error(error: ValueError, path: os.PathLike | str | None = None) -> UserError:
    """A kernel's ValueError as a :class:`UserError`: naming the file of an :class:`InputError`, else ``path``."""
    where = getattr(error, "path", None)
    return UserError(path if where is None else where, user_message(error))


@contextmanager
def blame(path: os.PathLike | str | None) -> Iterator[None]:
    """Turn a kernel's ``ValueError`` raised inside into a :class:`UserError` naming ``path`` (:func:`as_user_error`).

    Parameters
    ----------
    path : str or os.PathLike or None
        The file (or option) the kernel's input was read from.
    """
    try:
        yield
    except ValueError as error:
        raise as_user_error(error, path) from None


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
