"""The time-response plot of the check stage: displacements against time, as a PNG.

Drawn with the shared setup of :mod:`pipeline.report.figure_style`.
"""

import numpy as np

from ..core import units
from .figure_style import TIME_DPI, TIME_SIZE_IN, default_style, length_scale, new_figure, save_png


def time_plot(path, t_s, series, title, steady=None):
    """Displacements against time, optionally with their steady-state amplitudes dashed, as a PNG.

    Parameters
    ----------
    path : str or os.PathLike
        The PNG to write (atomically).
    t_s : (n,) array_like
        Time, s (drawn in ms).
    series : dict
        Legend text -> (n,) displacement, m, e.g. ``"umbo"``, ``"stapes footplate"``.
    title : str
    steady : dict, optional
        Legend text of ``series`` -> steady-state amplitude, m (a complex
        phasor counts by its modulus); drawn as dashed lines at +- the
        amplitude in the colour of its series.

    Returns
    -------
    pathlib.Path
    """
    t = np.asarray(t_s, dtype=np.float64)
    arrays = {name: np.asarray(values, dtype=np.float64) for name, values in series.items()}
    amplitudes = {name: float(np.abs(value)) for name, value in (steady or {}).items()}
    largest = max([np.abs(a).max(initial=0.0) for a in arrays.values()] + list(amplitudes.values()) + [0.0])
    # One unit for all curves (nm for a middle ear at 0.7 uN), so the axis reads plainly.
    factor, unit = length_scale(largest) if largest > 0 else (1.0, "m")
    with default_style():
        figure = new_figure(TIME_SIZE_IN, TIME_DPI)
        axes = figure.subplots()
        for name, values in arrays.items():
            if values.shape != t.shape:
                raise ValueError(f"series {name!r} has shape {values.shape}, the time {t.shape}")
            (line,) = axes.plot(units.s_to_ms(t), values * factor, linewidth=0.8, label=name)
            if name in amplitudes:
                for sign in (1.0, -1.0):
                    axes.axhline(
                        sign * amplitudes[name] * factor,
                        color=line.get_color(),
                        linestyle="--",
                        linewidth=0.8,
                        label=f"{name}: steady amplitude" if sign > 0 else None,
                    )
        unknown = sorted(set(amplitudes) - set(arrays))
        if unknown:
            raise ValueError(f"steady amplitude given for {', '.join(unknown)}, which are not in series")
        axes.set_xlabel("time (ms)")
        axes.set_ylabel(f"displacement ({unit})")
        axes.grid(True, alpha=0.3)
        if largest > 0:
            # Head room above the curves for the legend, which would hide a dense oscillation.
            axes.set_ylim(-1.1 * largest * factor, 1.6 * largest * factor)
        axes.legend(fontsize=7, loc="upper left", ncol=2)
        axes.set_title(title, fontsize=10)
        figure.tight_layout()
        return save_png(figure, path, TIME_DPI)
