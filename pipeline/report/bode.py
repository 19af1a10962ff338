"""The Bode plot of the check stage: magnitudes and phases of complex frequency responses, as a PNG.

Drawn with the shared setup of :mod:`pipeline.report.figure_style`.
"""

import numpy as np

from ..dynamics.response import unwrapped_phase_deg
from .figure_style import BODE_DPI, BODE_SIZE_IN, default_style, new_figure, save_png


def bode_plot(path, frequencies_hz, responses, title, references=None):
    """Magnitudes (log-log, one panel per unit) and phases (degrees, semilog-x) of complex responses, as a PNG.

    Parameters
    ----------
    path : str or os.PathLike
        The PNG to write (atomically: temporary name in the same folder, then rename).
    frequencies_hz : (n,) array_like
        Hz, positive.
    responses : dict
        Unit -> {legend text -> (n,) complex array}: responses in one unit
        share a magnitude panel whose axis is labelled with that unit (e.g.
        ``"m/(s*Pa)"`` for velocity per pascal, ``"m/N"`` for displacement
        per newton); no axis mixes units. The last panel holds the phases
        of the first unit's responses against the excitation (``sin(w t)``,
        see :mod:`pipeline.dynamics.response`), unwrapped along the frequency (the
        others differ from them by a fixed 90 degrees or none).
    title : str
    references : list of dict, optional
        Measured points drawn on the panel of their ``unit``:
        ``frequency_hz``, ``value``, ``low``, ``high`` (the tolerance band,
        drawn as an error bar), ``unit``, ``label``.

    Returns
    -------
    pathlib.Path
    """
    frequencies = np.asarray(frequencies_hz, dtype=np.float64)
    references = list(references or [])
    unknown = sorted({r["unit"] for r in references} - set(responses))
    if unknown:
        raise ValueError(f"reference points in unit(s) {', '.join(unknown)} have no panel")
    with default_style():
        figure = new_figure(BODE_SIZE_IN, BODE_DPI)
        panels = figure.subplots(len(responses) + 1, 1, sharex=True, squeeze=False)[:, 0]
        phase_axes = panels[-1]
        for panel, (axes, (unit, curves)) in enumerate(zip(panels, responses.items())):
            for name, response in curves.items():
                response = np.asarray(response, dtype=np.complex128)
                if response.shape != frequencies.shape:
                    raise ValueError(
                        f"response {name!r} has shape {response.shape}, the frequencies {frequencies.shape}"
                    )
                (line,) = axes.loglog(frequencies, np.abs(response), label=name)
                if panel == 0:
                    phase_axes.semilogx(frequencies, unwrapped_phase_deg(response), color=line.get_color(), label=name)
            for point in (r for r in references if r["unit"] == unit):
                value = float(point["value"])
                axes.errorbar(
                    [point["frequency_hz"]],
                    [value],
                    yerr=[[value - float(point["low"])], [float(point["high"]) - value]],
                    fmt="o",
                    color="black",
                    markersize=3,
                    capsize=3,
                    linewidth=0.8,
                    label=point["label"],
                )
            axes.set_ylabel(f"magnitude ({unit})", fontsize=8)
            axes.grid(True, which="both", alpha=0.3)
            axes.legend(fontsize=6)
        panels[0].set_title(title, fontsize=10)
        phase_axes.set_ylabel(f"phase of the {next(iter(responses))} responses (deg)", fontsize=8)
        phase_axes.set_xlabel("frequency (Hz)")
        phase_axes.grid(True, which="both", alpha=0.3)
        figure.tight_layout()
        return save_png(figure, path, BODE_DPI)
