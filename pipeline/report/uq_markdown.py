"""The uncertainty stage in words: ``uq.md``, and the check report's lines about the 95 % intervals.

:func:`markdown` writes ``uq.md`` from the ``uq.json`` document;
:func:`frequency_interval_text`, :func:`lever_interval_text` and
:func:`report_lines` put the intervals of
:func:`pipeline.stages.uq.report_intervals` into stage 07's report.
"""

from ..inference import uncertainty
from .markdown import number as markdown_number
from .uq_plots import TOP_INPUTS


def frequency_interval_text(intervals):
    """``" (95 %: 560-650, 700-780, 1300-1600)"`` for the check report's frequency line, or ``""``."""
    if not intervals:
        return ""
    return (
        " (95 %: " + ", ".join(uncertainty.interval_text(intervals["quantiles"][f"f{k}_hz"]) for k in (1, 2, 3)) + ")"
    )


def lever_interval_text(intervals):
    """``" (95 %: 2.01-2.08)"`` for the lever-ratio line, or ``""``."""
    if not intervals:
        return ""
    return f" (95 %: {uncertainty.interval_text(intervals['quantiles']['lever_ratio'], 4)})"


def report_lines(intervals):
    """A short paragraph for the check report: where the intervals come from and what moves f1 most."""
    if not intervals:
        return []
    top = "; ".join(f"{t['input']} (S1 {t['S1']:.2f}, ST {t['ST']:.2f})" for t in intervals["top_f1"])
    shares = ", ".join(f"{label} {share:.0%}" for label, share in intervals["mode_1_types"].items())
    return [
        "## Uncertainty",
        "",
        f"95 % intervals (2.5-97.5 % quantiles of {intervals['samples']} Monte-Carlo samples of the uncertainty "
        f"budget of `uq.md`, beside `{intervals['file']}`). Most influential inputs of f1 (Sobol "
        f"total index): {top}. Mode 1 over the samples: {shares}.",
        "",
    ]


def markdown(document, title):
    """``uq.md``: the budget with its sources, the quantiles, mode-1 types, Sobol indices, the method."""
    lines = [
        f"# {title}",
        "",
        f"{document['samples']} Monte-Carlo samples (quantiles, bands, mode-1 types); Saltelli's scheme with N = "
        f"{document['sobol_base']}, {document['sobol_evaluations']} evaluations (Sobol indices); seed "
        f"{document['seed']}.",
        "",
        "## Budget",
        "",
        "| input | distribution | source |",
        "|---|---|---|",
    ]
    for entry in document["budget"]:
        name, _, dist = entry["spec"].partition(":")
        lines.append(f"| {name} | {dist} | {entry['source']} |")
    lines += [
        "",
        "## Quantiles",
        "",
        "| output | unit | 2.5 % | 50 % | 97.5 % | not finite |",
        "|---|---|---|---|---|---|",
    ]
    for name, entry in document["quantiles"].items():
        lines.append(
            f"| {name} | {document['units'][name]} | {markdown_number(entry['2.5'])} | {markdown_number(entry['50'])} | "
            f"{markdown_number(entry['97.5'])} | {entry['n_not_finite']} |"
        )
    lines += [
        "",
        f"Samples whose first three w^2 are not all real and positive: {document['not_real_first_three']}.",
        "",
        "## Mode 1",
        "",
        "| type | share |",
        "|---|---|",
    ]
    lines += [f"| {label} | {share:.3f} |" for label, share in document["mode_1_types"].items()]
    lines += [
        "",
        "## Sobol indices",
        "",
        "First-order S1 and total ST with their 95 % bootstrap half-widths; the inputs of largest ST.",
        "",
    ]
    lines += _sobol_lines(document["sobol"])
    lines += _interpolation_lines(document.get("thickness_interpolation"))
    lines += ["## Method", ""] + [f"- {key}: {text}" for key, text in document["method"].items()]
    lines += [
        "",
        "![histograms](uq_histograms.png)",
        "",
        "![Sobol indices](uq_sobol.png)",
        "",
        "![response band](uq_band.png)",
        "",
    ]
    return "\n".join(lines)


def _sobol_lines(sobol):
    """One table per output: the inputs of largest ST with S1, ST and their half-widths."""
    lines = []
    for output, indices in sobol.items():
        lines += [f"### {output}", ""]
        if indices is None:
            lines += ["Not computed: a sample gave no finite value.", ""]
            continue
        lines += ["| input | S1 | +- | ST | +- |", "|---|---|---|---|---|"]
        for name, entry in uncertainty.ranked(indices, TOP_INPUTS):
            lines.append(
                f"| {name} | {entry['S1']:.3f} | {entry['S1_conf']:.3f} | {entry['ST']:.3f} | {entry['ST_conf']:.3f} |"
            )
        lines.append("")
    return lines


def _interpolation_lines(interpolation):
    """The thickness-fraction interpolation's check against a split (none: no section)."""
    if not interpolation:
        return []
    freq = interpolation.get("frequencies", {})
    return [
        "## Thickness-fraction interpolation",
        "",
        f"Core integrals quadratic in f through the nodes {', '.join(f'{f:g}' for f in interpolation['nodes'])}"
        f" (f = 0: the whole bone). Against a split at f = {interpolation['check_fraction']:g} (grid "
        f"{interpolation['check_grid']}, not a node): largest relative difference of mass, centre and "
        f"principal moments {interpolation['largest']:.2g}"
        + (f"; of f1-f3 {freq['largest_relative']:.2g}" if freq else "")
        + ".",
        "",
    ]
