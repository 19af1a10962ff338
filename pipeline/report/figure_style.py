"""The shared setup of every figure: a bare Agg figure, matplotlib's default style, reproducible PNG bytes.

Everything draws on a bare :class:`matplotlib.figure.Figure` with the Agg
canvas, never through pyplot: no screen is needed, no global backend is
switched under the caller, and no figure is left open. Each figure is drawn
in matplotlib's default style (whatever ``matplotlibrc`` the user has) with
fixed sizes and dpi, and a PNG carries no "Software" metadata, so the same
inputs give the same bytes. Files are written to a temporary name in the
same folder and renamed into place (:func:`pipeline.core.files.write_bytes_atomic`).

Also the small label helpers the figures share (:func:`short_number`, :func:`length_scale`).
"""

import io
import math
from pathlib import Path

from ..core.files import write_bytes_atomic
from ..core.units import UNITS_PER_M

#: Sizes (inches) and resolutions (dpi) of the figures; fixed so files are reproducible.
BODE_SIZE_IN, BODE_DPI = (6.4, 8.0), 100
TIME_SIZE_IN, TIME_DPI = (6.4, 4.0), 100
FIT_PANEL_HEIGHT_IN, FIT_WIDTH_IN, FIT_DPI = 2.6, 6.4, 100
ANIMATION_SIZE_IN, ANIMATION_DPI = (5.0, 5.0), 80

#: Metadata of every PNG: no software version, so the bytes do not change with matplotlib.
PNG_METADATA = {"Software": None}


def new_figure(size_in, dpi):
    """A pyplot-free figure on the Agg canvas."""
    # lazy: matplotlib (docs/design.md, Import costs)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=size_in, dpi=dpi)
    FigureCanvasAgg(figure)
    return figure


def default_style():
    """Matplotlib's default style, so a user's matplotlibrc cannot change the bytes."""
    import matplotlib.style  # lazy: matplotlib (docs/design.md, Import costs)

    return matplotlib.style.context("default")


def save_png(figure, path, dpi):
    """Render ``figure`` to PNG bytes and write them atomically."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi, metadata=PNG_METADATA)
    write_bytes_atomic(path, buffer.getvalue())
    return Path(path)


def short_number(value, digits=2):
    """``23456.0`` -> ``"2.3e4"``; numbers between 0.01 and 1000 stay plain (``"15"``, ``"0.42"``).

    Parameters
    ----------
    value : float
    digits : int
        Significant digits.
    """
    value = float(value)
    if value == 0.0 or not math.isfinite(value):
        return f"{value:g}"
    if 1e-2 <= abs(value) < 1e3:
        return f"{value:.{digits}g}"
    mantissa, exponent = f"{value:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def length_scale(largest_m):
    """Unit prefix for plotting lengths of size ``largest_m``: (factor, unit name).

    ``values * factor`` are in that unit; the unit keeps the numbers between
    about 0.1 and 1000.
    """
    for unit, factor in UNITS_PER_M[:-1]:
        if largest_m * factor >= 0.1:
            return factor, unit
    unit, factor = UNITS_PER_M[-1]
    return factor, unit
