"""The uncertainty stage's files: ``uq.json``, ``uq.md`` and the figures (the kernel is :mod:`pipeline.inference.uncertainty`).

Where it runs
-------------
For a specimen the UQ is its own folder of the stage tree,
``outputs/<name>/uq/``, between stage 06 (whose ``model_input.json`` it
perturbs, and whose ``fit/`` gives the identified parameter's spread) and
stage 07 (whose report shows the 95 % intervals beside f1-f3 and the lever
ratio, :func:`report_intervals`). ``make all`` runs it with the
specimen's ``[uq]`` (default: the documented default budget,
:func:`pipeline.inference.uncertainty.default_budget`, 2,000 Monte-Carlo samples for the
quantiles and Saltelli's N = 256 for the Sobol indices, seed 20261215): a few
seconds a specimen. Its own folder keeps ``[uq]`` changes from re-running
the fit, and lets :mod:`pipeline.cohort` run its sample chunks as tasks of
their own.

On files: ``python -m pipeline uq --input MODEL_INPUT.json --vary SPEC ...
-o OUT_DIR`` (no layer splits, so no densities or thickness), or
``--specimen raw_ct/<name> [--vary SPEC ...] -o OUT_DIR`` (the specimen's
model input and splits; without ``--vary`` its ``[uq]`` budget).

Writes ``uq.json`` (:func:`pipeline.inference.uncertainty.document` plus the budget with its
sources and where the model came from), ``uq.md``, ``uq_histograms.png``,
``uq_sobol.png``, ``uq_band.png``, for a specimen with meshes
``layer_splits.json`` (stage 05's splits completed by
:func:`pipeline.mesh.layer_splits.complete_layer_splits`: the stapes at 5 % and the
check split at 7.5 %, about 6 s) and ``manifest.json``; a stage folder is
built aside and swapped in whole (:func:`pipeline.core.files.write_stage`).
"""

from pathlib import Path

import numpy as np

from ..core import files
from ..inference import uncertainty
from ..core.errors import UserError
from ..report.markdown import number as markdown_number

STAGE = "uq"

#: Outputs drawn as histograms and shown with intervals in the check report.
HEADLINE = ("f1_hz", "f2_hz", "f3_hz", "lever_ratio")
#: Outputs whose Sobol indices are drawn.
SOBOL_DRAWN = ("f1_hz", "umbo_velocity_1khz_db", "footplate_velocity_1khz_db")
#: Inputs shown per output in the Sobol figure and tables.
TOP_INPUTS = 8
HIST_SIZE_IN, SOBOL_SIZE_IN, BAND_SIZE_IN, DPI = (6.4, 4.8), (6.4, 7.2), (6.4, 4.0), 100


# --- settings ------------------------------------------------------------------------------


def specimen_settings(specimen):
    """``[uq]`` of a specimen, checked: ``run``, ``default_budget``, ``vary``, ``samples``, ``sobol_base``, ``seed``."""
    settings = dict(specimen.section("uq"))
    source = specimen.toml_path
    check_counts(settings["samples"], settings["sobol_base"], settings["seed"], source, prefix="[uq] ")
    vary = settings["vary"]
    if not isinstance(vary, list) or not all(isinstance(v, str) and v for v in vary):
        raise UserError(source, f"[uq] vary must be a list of SPEC strings, got {vary!r}")
    if not settings["default_budget"] and not vary and settings["run"]:
        raise UserError(source, "[uq] default_budget = false with no vary: nothing to vary (or set run = false)")
    return settings


def check_counts(samples, sobol_base, seed_value, source, prefix="--"):
    """Sample counts and seed: integers, Saltelli's N a power of 2, the seed positive."""
    def integer(value):
        return isinstance(value, int) and not isinstance(value, bool)

    if not integer(samples) or not 100 <= samples <= 10_000_000:
        raise UserError(source, f"{prefix}samples must be an integer from 100 to 10000000, got {samples!r}")
    if not integer(sobol_base) or sobol_base < 16 or sobol_base & (sobol_base - 1):
        raise UserError(source, f"{prefix}sobol_base must be a power of 2 from 16, got {sobol_base!r}")
    if not integer(seed_value) or not seed_value > 0:
        raise UserError(source, f"{prefix}seed must be a positive integer, got {seed_value!r}")


def budget_with_overrides(default, vary):
    """The default budget's entries, each replaced by a ``vary`` SPEC of the same name, then the other SPECs."""
    given = {spec.split(":")[0]: spec for spec in vary}
    budget = []
    for entry in default:
        name = entry["spec"].split(":")[0]
        if name in given:
            budget.append({"spec": given.pop(name), "source": "given ([uq] vary / --vary)"})
        else:
            budget.append(entry)
    budget += [{"spec": spec, "source": "given ([uq] vary / --vary)"} for spec in given.values()]
    return budget


# --- the specimen's context ------------------------------------------------------------------


def specimen_context(specimen, out_root="outputs"):
    """What the UQ of a specimen reads: its model input, fit, layer splits, landmark distances, and their paths."""
    stage_root = Path(out_root) / specimen.name
    model_dir = stage_root / "06_model"
    files.require_stage(model_dir, "model", specimen.root)
    inputs = [specimen.toml_path, model_dir / "model_input.json"]
    model_input = files.read_json(model_dir / "model_input.json")
    fit_path = model_dir / "fit" / "fit.json"
    fit_result = files.read_json(fit_path) if fit_path.is_file() else None
    if fit_result is not None:
        inputs.append(fit_path)
    splits_path = stage_root / "05_inertia" / "layer_splits.json"
    splits = None
    if model_input.get("provenance", {}).get("bodies_from_seed") is False and (stage_root / "05_inertia").is_dir():
        if not splits_path.is_file():
            raise UserError(stage_root / "05_inertia", "no layer_splits.json (made by an older version): re-run "
                                                       f"`python -m pipeline inertia --specimen {specimen.root}`")
        from ..mesh.layer_splits import complete_layer_splits
        from ..mesh.stl import load_mesh

        inputs += [splits_path, stage_root / "05_inertia" / "frame.json",
                   *sorted((stage_root / "03_repair").glob("*.stl"))]
        # The splits stage 05 did not make (the stapes at 5 %) and the check split, on a coarse grid.
        recorded = files.read_json(splits_path)
        meshes = {bone: load_mesh(stage_root / "03_repair" / f"{bone}.stl", "mm")[:2] for bone in recorded["bones"]}
        splits = complete_layer_splits(recorded, meshes, files.read_json(stage_root / "05_inertia" / "frame.json"))
    landmarks_path = stage_root / "05_inertia" / "landmarks.json"
    distances = None
    if landmarks_path.is_file():
        record = files.read_json(landmarks_path)
        if record["source"]["kind"] == "hand-placed":
            distances = record["distance_to_rules_mm"]
            inputs.append(landmarks_path)
    return {"model_input": model_input, "fit": fit_result, "splits": splits, "landmark_distances_mm": distances,
            "inputs": inputs, "model_input_path": model_dir / "model_input.json"}


def specimen_budget(context, vary=(), default_budget=True):
    """The budget of a specimen: its default budget with ``vary`` over it, or ``vary`` alone."""
    default = (uncertainty.default_budget(context["model_input"], context["splits"], context["fit"],
                                 context["landmark_distances_mm"]) if default_budget else [])
    return budget_with_overrides(default, list(vary))


# --- a run and its files ------------------------------------------------------------------------


def compute(model_input, budget, splits=None, samples=2000, sobol_base=256, seed_value=20261215, source=None,
            map_chunks=None):
    """The ``uq.json`` document of a model input and a budget (``spec`` and ``source`` per entry)."""
    inputs = uncertainty.parse_specs([entry["spec"] for entry in budget], model_input, splits, source)
    evaluator = uncertainty.Evaluator(model_input, inputs, splits, source=source)
    document = uncertainty.run(evaluator, samples, sobol_base, seed_value, map_chunks=map_chunks)
    document["budget"] = [dict(entry) for entry in budget]
    return document


def write_files(directory, document, title, splits=None):
    """``uq.json``, ``uq.md``, the three figures (and the completed ``layer_splits.json``) into an existing folder."""
    directory = Path(directory)
    if splits is not None:
        files.write_json_atomic(directory / "layer_splits.json", splits)
    files.write_json_atomic(directory / "uq.json", document)
    files.write_text_atomic(directory / "uq.md", markdown(document, title))
    histograms(directory / "uq_histograms.png", document, title)
    sobol_bars(directory / "uq_sobol.png", document, title)
    band_plot(directory / "uq_band.png", document, title)


def run_files(out_dir, model_input, budget, splits=None, samples=2000, sobol_base=256, seed_value=20261215,
              inputs=(), title="Uncertainty", provenance=None, source=None, map_chunks=None):
    """Compute and write a UQ folder (built aside, with a manifest). Returns the document."""
    document = compute(model_input, budget, splits, samples, sobol_base, seed_value, source, map_chunks)
    document["model"] = provenance or {}
    files.write_stage(out_dir, STAGE, list(inputs),
                      {"budget": [entry["spec"] for entry in budget], "samples": samples, "sobol_base": sobol_base,
                       "seed": seed_value},
                      lambda tmp: write_files(tmp, document, title, splits))
    return document


def skipped_files(out_dir, reason, inputs=()):
    """A UQ folder that says why there is no UQ ([uq] run = false)."""
    files.write_stage(out_dir, STAGE, list(inputs), {"run": False},
                      lambda tmp: files.write_json_atomic(tmp / "uq.json", {"skipped": reason}))


def run_specimen(specimen, out_root="outputs", map_chunks=None):
    """The UQ stage of a specimen: ``outputs/<name>/uq/`` from its ``[uq]``. Returns the document."""
    settings = specimen_settings(specimen)
    out_dir = Path(out_root) / specimen.name / STAGE
    context = specimen_context(specimen, out_root)
    if not settings["run"]:
        skipped_files(out_dir, "[uq] run = false", context["inputs"])
        return {"skipped": "[uq] run = false"}
    budget = specimen_budget(context, settings["vary"], settings["default_budget"])
    provenance = {"specimen": specimen.name, "model_input": files.display_path(context["model_input_path"]),
                  "model_input_sha256": files.sha256_file(context["model_input_path"])}
    return run_files(out_dir, context["model_input"], budget, context["splits"], settings["samples"],
                     settings["sobol_base"], settings["seed"], context["inputs"], f"Uncertainty: {specimen.name}",
                     provenance, source=specimen.toml_path, map_chunks=map_chunks)


# --- the check report's hook ---------------------------------------------------------------------


def report_intervals(stage_root):
    """The 95 % intervals for stage 07, or None (no UQ folder, UQ skipped, or made from another model input).

    Returns
    -------
    dict or None
        ``quantiles`` of f1-f3 and the lever ratio, ``top_f1`` (the three
        inputs of largest total index: name, S1, ST), ``mode_1_types``,
        ``samples``, ``file``.
    """
    stage_root = Path(stage_root)
    path = stage_root / STAGE / "uq.json"
    model_input = stage_root / "06_model" / "model_input.json"
    if not (stage_root / STAGE / "manifest.json").is_file() or not model_input.is_file():
        return None
    document = files.read_json(path)
    if "skipped" in document or document.get("model", {}).get("model_input_sha256") != files.sha256_file(model_input):
        return None
    top = [{"input": name, "S1": entry["S1"], "ST": entry["ST"]}
           for name, entry in uncertainty.ranked(document["sobol"].get("f1_hz"))]
    return {"quantiles": {name: document["quantiles"][name] for name in HEADLINE}, "top_f1": top,
            "mode_1_types": document["mode_1_types"], "samples": document["samples"],
            "file": files.display_path(path)}


def frequency_interval_text(intervals):
    """``" (95 %: 560-650, 700-780, 1300-1600)"`` for the check report's frequency line, or ``""``."""
    if not intervals:
        return ""
    return " (95 %: " + ", ".join(uncertainty.interval_text(intervals["quantiles"][f"f{k}_hz"]) for k in (1, 2, 3)) + ")"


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
    return ["## Uncertainty", "",
            f"95 % intervals (2.5-97.5 % quantiles of {intervals['samples']} Monte-Carlo samples of the uncertainty "
            f"budget of `uq.md`, beside `{intervals['file']}`). Most influential inputs of f1 (Sobol "
            f"total index): {top}. Mode 1 over the samples: {shares}.", ""]


# --- markdown -----------------------------------------------------------------------------------


def markdown(document, title):
    """``uq.md``: the budget with its sources, the quantiles, mode-1 types, Sobol indices, the method."""
    lines = [f"# {title}", "",
             f"{document['samples']} Monte-Carlo samples (quantiles, bands, mode-1 types); Saltelli's scheme with N = "
             f"{document['sobol_base']}, {document['sobol_evaluations']} evaluations (Sobol indices); seed "
             f"{document['seed']}.", "", "## Budget", "", "| input | distribution | source |", "|---|---|---|"]
    for entry in document["budget"]:
        name, _, dist = entry["spec"].partition(":")
        lines.append(f"| {name} | {dist} | {entry['source']} |")
    lines += ["", "## Quantiles", "", "| output | unit | 2.5 % | 50 % | 97.5 % | not finite |", "|---|---|---|---|---|---|"]
    for name, entry in document["quantiles"].items():
        lines.append(f"| {name} | {document['units'][name]} | {markdown_number(entry['2.5'])} | {markdown_number(entry['50'])} | "
                     f"{markdown_number(entry['97.5'])} | {entry['n_not_finite']} |")
    lines += ["", f"Samples whose first three w^2 are not all real and positive: {document['not_real_first_three']}.",
              "", "## Mode 1", "", "| type | share |", "|---|---|"]
    lines += [f"| {label} | {share:.3f} |" for label, share in document["mode_1_types"].items()]
    lines += ["", "## Sobol indices", "",
              "First-order S1 and total ST with their 95 % bootstrap half-widths; the inputs of largest ST.", ""]
    for output, indices in document["sobol"].items():
        lines += [f"### {output}", ""]
        if indices is None:
            lines += ["Not computed: a sample gave no finite value.", ""]
            continue
        lines += ["| input | S1 | +- | ST | +- |", "|---|---|---|---|---|"]
        for name, entry in uncertainty.ranked(indices, TOP_INPUTS):
            lines.append(f"| {name} | {entry['S1']:.3f} | {entry['S1_conf']:.3f} | {entry['ST']:.3f} | "
                         f"{entry['ST_conf']:.3f} |")
        lines.append("")
    interpolation = document.get("thickness_interpolation")
    if interpolation:
        freq = interpolation.get("frequencies", {})
        lines += ["## Thickness-fraction interpolation", "",
                  f"Core integrals quadratic in f through the nodes {', '.join(f'{f:g}' for f in interpolation['nodes'])}"
                  f" (f = 0: the whole bone). Against a split at f = {interpolation['check_fraction']:g} (grid "
                  f"{interpolation['check_grid']}, not a node): largest relative difference of mass, centre and "
                  f"principal moments {interpolation['largest']:.2g}"
                  + (f"; of f1-f3 {freq['largest_relative']:.2g}" if freq else "") + ".", ""]
    lines += ["## Method", ""] + [f"- {key}: {text}" for key, text in document["method"].items()]
    lines += ["", "![histograms](uq_histograms.png)", "", "![Sobol indices](uq_sobol.png)", "",
              "![response band](uq_band.png)", ""]
    return "\n".join(lines)


# --- figures --------------------------------------------------------------------------------------


def histograms(path, document, title):
    """Histograms of the Monte-Carlo samples of f1-f3 and the lever ratio (``uq.json`` ``histograms``), quantiles marked."""
    from ..report.figure_style import default_style, new_figure, save_png

    with default_style():
        figure = new_figure(HIST_SIZE_IN, DPI)
        panels = figure.subplots(2, 2).ravel()
        for axes, name in zip(panels, HEADLINE):
            hist = document["histograms"][name]
            edges = np.asarray(hist["edges"])
            axes.stairs(hist["counts"], edges, fill=True, color="C0", alpha=0.6)
            for key, style in (("2.5", "--"), ("50", "-"), ("97.5", "--")):
                value = document["quantiles"][name][key]
                if value is not None:
                    axes.axvline(value, color="black", linestyle=style, linewidth=0.8)
            axes.set_xlabel(f"{name} ({document['units'][name]})", fontsize=7)
            axes.tick_params(labelsize=6)
        panels[0].set_title(title, fontsize=9, loc="left")
        figure.tight_layout()
        return save_png(figure, path, DPI)


def sobol_bars(path, document, title):
    """S1 and ST (with their 95 % bootstrap half-widths) of the top inputs of f1 and the 1 kHz responses."""
    from ..report.figure_style import default_style, new_figure, save_png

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
            axes.barh(y - 0.2, [e["S1"] for _, e in top], 0.4, xerr=[e["S1_conf"] for _, e in top], label="S1",
                      color="C0", error_kw={"linewidth": 0.6})
            axes.barh(y + 0.2, [e["ST"] for _, e in top], 0.4, xerr=[e["ST_conf"] for _, e in top], label="ST",
                      color="C1", error_kw={"linewidth": 0.6})
            axes.set_yticks(y, [name for name, _ in top], fontsize=6)
            axes.invert_yaxis()
            axes.set_xlim(-0.05, 1.05)
            axes.set_title(output, fontsize=8)
            axes.tick_params(labelsize=6)
            axes.grid(True, axis="x", alpha=0.3)
            axes.legend(fontsize=6, loc="lower right")
        figure.suptitle(title, fontsize=9)
        figure.tight_layout()
        return save_png(figure, path, DPI)


def band_plot(path, document, title):
    """Median and 95 % band of the umbo's and the footplate's velocity magnitude against frequency."""
    from ..report.figure_style import default_style, new_figure, save_png

    with default_style():
        figure = new_figure(BAND_SIZE_IN, DPI)
        axes = figure.subplots()
        for k, (name, band) in enumerate(document["bands"].items()):
            f = np.asarray(band["frequencies_hz"])
            axes.fill_between(f, band["2.5"], band["97.5"], color=f"C{k}", alpha=0.25, linewidth=0)
            axes.loglog(f, band["50"], color=f"C{k}", label=f"{name.replace('_', ' ')} ({band['unit']}): median, 95 %")
        axes.set_xlabel("frequency (Hz)")
        axes.set_ylabel("velocity magnitude")
        axes.grid(True, which="both", alpha=0.3)
        axes.legend(fontsize=7)
        axes.set_title(title, fontsize=9)
        figure.tight_layout()
        return save_png(figure, path, DPI)
