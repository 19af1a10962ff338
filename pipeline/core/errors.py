"""User-facing errors and warnings.

A :class:`UserError` is the user's input at fault: the CLI prints its one-line
message (naming the file) to stderr and exits with status 2, without a
traceback. Anything else escaping a command is a bug of the tool (status 1).

Only the edge raises a UserError: the modules that read a user's file, the
command line or ``specimen.toml`` (docs/design.md, "Errors: the edge and the
kernels"). A kernel raises ``ValueError`` in its own terms; the edge names the
file it read with :func:`blame`.
"""

import sys
from contextlib import contextmanager


class UserError(Exception):
    """Bad input; ``str(error)`` is the one-line message shown to the user.

    Parameters
    ----------
    path : str or os.PathLike or None
        The file (or option) at fault, named first in the message.
    message : str
        What is wrong, in one line.
    """

    def __init__(self, path, message):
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

    def __init__(self, path, message, remedy=None):
        self.path, self.remedy = path, remedy
        super().__init__(message)


#: What the user can do about a kernel's :class:`InputError`, in the edge's terms.
REMEDIES = {
    "units": "set mesh_units in specimen.toml or --units",
    "size-check": "--no-size-check accepts it",
}


def user_message(error):
    """A kernel's ValueError as the words the user reads: its own, and the remedy of an :class:`InputError`."""
    remedy = getattr(error, "remedy", None)
    return f"{error}" + (f" ({REMEDIES[remedy]})" if remedy else "")


def as_user_error(error, path=None):
    """A kernel's ValueError as a :class:`UserError`: naming the file of an :class:`InputError`, else ``path``."""
    where = getattr(error, "path", None)
    return UserError(path if where is None else where, user_message(error))


@contextmanager
def blame(path):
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


def warn(message, path=None):
    """Print a one-line warning to stderr (never to stdout, which carries --json)."""
    text = message if path is None else f"{path}: {message}"
    print(f"warning: {text}", file=sys.stderr)
