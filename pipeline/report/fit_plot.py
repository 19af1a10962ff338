"""The fit plot of the fit stage: targets against the initial and the identified model, as a PNG.

Drawn with the shared setup of :mod:`pipeline.report.figure_style`.
"""

import numpy as np

from .figure_style import FIT_DPI, FIT_PANEL_HEIGHT_IN, FIT_WIDTH_IN, default_style, new_figure, save_png


def fit_plot(path, curves, points, scalars, title):
    """Targets against the initial and the identified model, as a PNG: one panel per response, one for scalars.

    Parameters
    ----------
    path : str or os.PathLike
    curves : dict
        Quantity -> {``unit``, ``frequencies_hz`` (n,), ``initial`` (n,)
        complex, ``identified`` (n,) complex}: the models' responses.
    points : list of dict
        Measured responses: ``quantity``, ``frequency_hz``, ``value``,
        ``sd`` (drawn as +- 2 SD in ln: ``value exp(+-2 sd/value)``),
        ``used_for`` (``fit``: filled, ``hold-out``: open).
    scalars : list of dict
        ``label``, ``measured``, ``sd``, ``initial``, ``identified``, ``used_for``:
        drawn as model / measured with the +- 2 SD band.
    title : str
    """
    n_panels = len(curves) + (1 if scalars else 0)
    with default_style():
        figure = new_figure((FIT_WIDTH_IN, FIT_PANEL_HEIGHT_IN * max(n_panels, 1)), FIT_DPI)
        panels = list(figure.subplots(max(n_panels, 1), 1, squeeze=False)[:, 0])
        for axes, (quantity, curve) in zip(panels, curves.items()):
            f = np.asarray(curve["frequencies_hz"], dtype=float)
            axes.loglog(f, np.abs(curve["initial"]), color="0.55", linestyle="--", label="initial model")
            axes.loglog(f, np.abs(curve["identified"]), color="C0", label="identified model")
            for used_for, marker in (("fit", "o"), ("hold-out", "s")):
                chosen = [p for p in points if p["quantity"] == quantity and p["used_for"] == used_for]
                if not chosen:
                    continue
                values = np.array([p["value"] for p in chosen])
                spread = np.exp(2 * np.array([p["sd"] / p["value"] for p in chosen]))
                axes.errorbar(
                    [p["frequency_hz"] for p in chosen],
                    values,
                    yerr=[values - values / spread, values * spread - values],
                    fmt=marker,
                    color="black",
                    markerfacecolor="black" if used_for == "fit" else "white",
                    markersize=4,
                    capsize=3,
                    linewidth=0.8,
                    label=f"target ({used_for}), +- 2 SD",
                )
            axes.set_ylabel(f"{quantity}\n({curve['unit']})", fontsize=7)
            axes.set_xlabel("frequency (Hz)", fontsize=7)
            axes.grid(True, which="both", alpha=0.3)
            axes.legend(fontsize=6)
        if scalars:
            axes = panels[-1]
            x = np.arange(len(scalars))
            band = np.exp(2 * np.array([s["sd"] / s["measured"] for s in scalars]))
            axes.errorbar(
                x,
                np.ones(len(scalars)),
                yerr=[1 - 1 / band, band - 1],
                fmt="none",
                color="black",
                capsize=4,
                linewidth=0.8,
                label="target +- 2 SD",
            )
            axes.plot(x, [s["initial"] / s["measured"] for s in scalars], "x", color="0.55", label="initial model")
            axes.plot(x, [s["identified"] / s["measured"] for s in scalars], "o", color="C0", label="identified model")
            axes.set_yscale("log")
            axes.set_xticks(
                x, [s["label"] + ("\n(hold-out)" if s["used_for"] == "hold-out" else "") for s in scalars], fontsize=6
            )
            axes.set_ylabel("model / measured\n(ratio, dimensionless)", fontsize=7)
            axes.grid(True, which="both", alpha=0.3)
            axes.legend(fontsize=6)
        panels[0].set_title(title, fontsize=9)
        figure.tight_layout()
        return save_png(figure, path, FIT_DPI)
