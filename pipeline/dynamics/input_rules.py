"""The model input's rules for names, keys and numbers, shared by the assembly and the excitation.

Each refuses with a ``ValueError`` in its own terms ("excitation amplitude
must be a number, got 'loud'"); the edge names the file (docs/design.md,
"Errors: the edge and the kernels").
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Iterable

    import numpy.typing as npt

#: The moving bodies of the chain, in the order of their coordinates; a force acts on one of them.
BODIES = ("MIC", "stapes")


def require_keys(mapping: dict, keys: Iterable[str], what: str) -> None:
    """A ValueError naming the keys of ``keys`` that ``mapping`` lacks."""
    missing = [key for key in keys if key not in mapping]
    if missing:
        raise ValueError(f"{what}: missing key(s) {', '.join(repr(k) for k in missing)}")


#: Largest magnitude of any number of a model input (SI). An ossicle model's largest numbers are
#: stiffnesses of about 1e3 N/m; beyond 1e12 a number is a unit mix-up, and products of two such
#: numbers (assembly, eigenproblems) would overflow.
MAX_MAGNITUDE = 1e12


def _plain_numbers(value: object):
    """True when ``value`` is a number or (nested) lists of numbers: no booleans, strings or nulls."""
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float, np.integer, np.floating)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf"
    if isinstance(value, (list, tuple)):
        return all(_plain_numbers(v) for v in value)
    return False


def finite_array(value: object, what: str, shape: tuple[int, ...] | None = None) -> npt.NDArray[np.float64]:
    """``value`` as a float array; a ValueError unless finite numbers (of ``shape``) within :data:`MAX_MAGNITUDE`."""
    if not _plain_numbers(value):
        # Strings, nulls and booleans are no numbers of a model (numpy would take True for 1).
        raise ValueError(f"{what} must be numbers, got {short(value)}")
    try:
        array = np.asarray(value, dtype=np.float64)
    except (ValueError, OverflowError):  # a ragged list, an integer beyond float
        raise ValueError(f"{what} must be numbers of one shape, got {short(value)}") from None
    if shape is not None and array.shape != shape:
        expected = "a number" if shape == () else f"shape {shape_text(shape)}"
        raise ValueError(f"{what} must be {expected}, got shape {shape_text(array.shape)}")
    if not np.isfinite(array).all():
        raise ValueError(f"{what} has a number that is not finite (NaN or infinity)")
    if array.size and np.abs(array).max() > MAX_MAGNITUDE:
        raise ValueError(
            f"{what} has a number beyond {MAX_MAGNITUDE:g} ({np.abs(array).max():g}): "
            "not a middle-ear model in SI units"
        )
    return array


def name(value: object, what: str) -> str:
    """A name given in the model input: a non-empty string."""
    if not isinstance(value, str) or not value:
        raise ValueError(f"{what} must be a non-empty name, got {short(value)}")
    return value


def shape_text(shape: tuple[int, ...]) -> str:
    """A shape as text: ``3x3``, or ``() (a single number)``."""
    return "x".join(str(n) for n in shape) if shape else "() (a single number)"


def short(value: object, limit: int = 60) -> str:
    """``repr(value)``, cut to ``limit`` characters."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
