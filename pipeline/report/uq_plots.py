"""Figures of the uncertainty stage: ``uq_histograms.png``, ``uq_sobol.png``, ``uq_band.png``.

Drawn from the ``uq.json`` document (:func:`pipeline.inference.uncertainty.run`)
with :mod:`pipeline.report.figure_style`; the file wrapper is
:mod:`pipeline.stages.uq`.
"""

import numpy as np

from ..inference import uncertainty
from .figure_style import default_style, new_figure, save_png

#: Outputs drawn as histograms and shown with intervals in the check report.
HEADLINE = ("f1_hz", "f2_hz", "f3_hz", "lever_ratio")
#: Outputs whose Sobol indices are drawn.
SOBOL_DRAWN = ("f1_hz", "umbo_velocity_1khz_db", "footplate_velocity_1khz_db")
#: Inputs shown per output in the Sobol figure and tables.
TOP_INPUTS = 8
HIST_SIZE_IN, SOBOL_SIZE_IN, BAND_SIZE_IN, DPI = (6.4, 4.8), (6.4, 7.2), (6.4, 4.0), 100


def histograms(path, document, title):
    """Histograms of the Monte-Carlo samples of f1-f3 and the lever ratio (``uq.json`` ``histograms``), quantiles marked."""
    with default_style():
        figure = new_figure(HIST_SIZE_IN, DPI)
        panels = figure.subplots(2, 2).ravel()
        for axes, name in zip(panels, HEADLINE):
            hist = document["histograms"][name]
            edges = np.asarray(hist["edges"])
            axes.stairs(hist["counts"], edges, fill=True, color="C0", alpha=0.6)
            for key, style, label in (("2.5", "--", "2.5 % and 97.5 %"), ("50", "-", "median"), ("97.5", "--", None)):
                value = document["quantiles"][name][key]
                if value is not None:
                    axes.axvline(value, color="black", linestyle=style, linewidth=0.8, label=label)
            axes.set_xlabel(f"{name} ({document['units'][name]})", fontsize=7)
            axes.set_ylabel("Monte-Carlo samples", fontsize=7)
            axes.tick_params(labelsize=6)
        panels[0].legend(fontsize=6, loc="upper right")  # the same lines in every panel
        panels[0].set_title(title, fontsize=9, loc="left")
        figure.tight_layout()
        return save_png(figure, path, DPI)


def sobol_bars(path, document, title):
    """S1 and ST (with their 95 % bootstrap half-widths) of the top inputs of f1 and the 1 kHz responses."""
    with default_style():
        figure = new_figure(SOBOL_SIZE_IN, DPI)
        panels = figure.subplots(len(SOBOL_DRAWN), 1)
        for axes, output in zip(panels, SOBOL_DRAWN):
            indices = document["sobol"].get(output)
            if not indices:
                axes.set_axis_off()
                continue
            top = uncertainty.ranked(indices, TOP_INPUTS)
            y = np.arange(len(top))
            axes.barh(
                y - 0.2,
                [e["S1"] for _, e in top],
                0.4,
                xerr=[e["S1_conf"] for _, e in top],
                label="S1 (first order)",
                color="C0",
                error_kw={"linewidth": 0.6},
            )
            axes.barh(
                y + 0.2,
                [e["ST"] for _, e in top],
                0.4,
                xerr=[e["ST_conf"] for _, e in top],
                label="ST (total)",
                color="C1",
                error_kw={"linewidth": 0.6},
            )
            axes.set_yticks(y, [name for name, _ in top], fontsize=6)
            axes.invert_yaxis()
            axes.set_xlim(-0.05, 1.05)
            axes.set_xlabel("Sobol index (dimensionless)", fontsize=7)
            axes.set_title(output, fontsize=8)
            axes.tick_params(labelsize=6)
            axes.grid(True, axis="x", alpha=0.3)
            axes.legend(fontsize=6, loc="lower right")
        figure.suptitle(title, fontsize=9)
        figure.tight_layout()
        return save_png(figure, path, DPI)


def band_plot(path, document, title):
    """Median and 95 % band of the umbo's and the footplate's velocity magnitude against frequency."""
    with default_style():
        figure = new_figure(BAND_SIZE_IN, DPI)
        axes = figure.subplots()
        for k, (name, band) in enumerate(document["bands"].items()):
            f = np.asarray(band["frequencies_hz"])
            axes.fill_between(
                f,
                band["2.5"],
                band["97.5"],
                color=f"C{k}",
                alpha=0.25,
                linewidth=0,
                label=f"{name.replace('_', ' ')}: 95 % band",
            )
            axes.loglog(f, band["50"], color=f"C{k}", label=f"{name.replace('_', ' ')}: median")
        band_units = sorted({band["unit"] for band in document["bands"].values()})
        axes.set_xlabel("frequency (Hz)")
        axes.set_ylabel(f"velocity magnitude ({', '.join(band_units)})")
        axes.grid(True, which="both", alpha=0.3)
        axes.legend(fontsize=7)
        axes.set_title(title, fontsize=9)
        figure.tight_layout()
        return save_png(figure, path, DPI)


def check_intervals(document, recorded):
    """Stage 07's block of a ``uq.json`` document (``recorded``: its path as the report names it).

    ``quantiles`` of f1-f3 and the lever ratio (and the footplate peak where
    there is one), ``top_f1`` (the three inputs of largest total index: name,
    S1, ST), ``mode_1_types``, ``samples``, ``file``.
    """
    top = [
        {"input": name, "S1": entry["S1"], "ST": entry["ST"]}
        for name, entry in uncertainty.ranked(document["sobol"].get("f1_hz"))
    ]
    names = [*HEADLINE, *(["footplate_peak_hz"] if "footplate_peak_hz" in document["quantiles"] else [])]
    return {
        "quantiles": {name: document["quantiles"][name] for name in names},
        "top_f1": top,
        "mode_1_types": document["mode_1_types"],
        "samples": document["samples"],
        "file": recorded,
    }
