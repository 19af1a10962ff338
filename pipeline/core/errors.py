"""User-facing errors and warnings.

A :class:`UserError` is the user's input at fault: the CLI prints its one-line
message (naming the file) to stderr and exits with status 2, without a
traceback. Anything else escaping a command is a bug of the tool (status 1).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import sys

if TYPE_CHECKING:
    import os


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
    """Print a one-line warning to stderr (never to stdout, which carries --json)."""
    text = message if path is None else f"{path}: {message}"
    print(f"warning: {text}", file=sys.stderr)
