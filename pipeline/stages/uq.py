"""The uncertainty stage's files: ``uq.json``, ``uq.md`` and the figures (the kernel is :mod:`pipeline.inference.uncertainty`).

Where it runs
-------------
For a specimen the UQ is its own folder of the stage tree,
``outputs/<name>/uq/``, between stage 06 (whose ``model_input.json`` it
perturbs, and whose ``fit/`` gives the identified parameter's spread) and
stage 07 (whose report shows the 95 % intervals beside f1-f3 and the lever
ratio, :func:`report_intervals`). ``make all`` runs it with the
specimen's ``[uq]`` (default: the documented default budget,
:func:`pipeline.inference.budget.default_budget`, 2,000 Monte-Carlo samples for the
quantiles and Saltelli's N = 256 for the Sobol indices, seed 20261215): a few
seconds a specimen. Its own folder keeps ``[uq]`` changes from re-running
the fit, and lets :mod:`pipeline.cohort` run its sample chunks as tasks of
their own.

On files: ``python -m pipeline uq --input MODEL_INPUT.json --vary SPEC ...
-o OUT_DIR`` (no layer splits, so no densities or thickness), or
``--specimen raw_ct/<name> [--vary SPEC ...] -o OUT_DIR`` (the specimen's
model input and splits; without ``--vary`` its ``[uq]`` budget).

Writes ``uq.json`` (:func:`pipeline.inference.uncertainty.document` plus the budget with its
sources and where the model came from), ``uq.md`` (:mod:`pipeline.report.uq_markdown`),
``uq_histograms.png``, ``uq_sobol.png``, ``uq_band.png`` (:mod:`pipeline.report.uq_plots`),
for a specimen with meshes ``layer_splits.json`` (stage 05's splits completed by
:func:`pipeline.mesh.layer_splits.complete_layer_splits`: the stapes at 5 % and the
check split at 7.5 %, about 6 s) and ``manifest.json``; a stage folder is
built aside and swapped in whole (:func:`pipeline.core.files.write_stage`).
"""

from pathlib import Path

from ..core import files
from ..inference import batched, specs, uncertainty
from ..inference.budget import specimen_budget, specimen_landmark_distances
from ..inference.specs import budget_with_overrides, check_counts  # noqa: F401 (the cli's uq.budget_with_overrides)
from ..core.errors import UserError, blame
from ..core.specimen import DEFAULTS
from ..report.uq_markdown import markdown
from ..report.uq_plots import check_intervals, histograms, sobol_bars, band_plot
from ..mesh.stl import load_mesh

UQ = DEFAULTS["uq"]  #: the sampling defaults: [uq] of specimen.toml's template, the one place they are written
STAGE = "uq"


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
            raise UserError(
                stage_root / "05_inertia",
                "no layer_splits.json (made by an older version): re-run "
                f"`python -m pipeline inertia --specimen {specimen.root}`",
            )
        # lazy: pipeline.mesh.layer_splits (docs/design.md, Import costs)
        from ..mesh.layer_splits import complete_layer_splits

        inputs += [
            splits_path,
            stage_root / "05_inertia" / "frame.json",
            *sorted((stage_root / "03_repair").glob("*.stl")),
        ]
        # The splits stage 05 did not make (the stapes at 5 %) and the check split, on a coarse grid.
        recorded = files.read_json(splits_path)
        meshes = {bone: load_mesh(stage_root / "03_repair" / f"{bone}.stl", "mm")[:2] for bone in recorded["bones"]}
        splits = complete_layer_splits(recorded, meshes, files.read_json(stage_root / "05_inertia" / "frame.json"))
    landmarks_path = stage_root / "05_inertia" / "landmarks.json"
    distances = None
    if landmarks_path.is_file():
        distances = specimen_landmark_distances(files.read_json(landmarks_path))
        inputs.append(landmarks_path)
    return {
        "model_input": model_input,
        "fit": fit_result,
        "splits": splits,
        "landmark_distances_mm": distances,
        "inputs": inputs,
        "model_input_path": model_dir / "model_input.json",
    }


# --- a run and its files ------------------------------------------------------------------------


def compute(
    model_input,
    budget,
    splits=None,
    samples=UQ["samples"],
    sobol_base=UQ["sobol_base"],
    seed_value=UQ["seed"],
    source=None,
    map_chunks=None,
):
    """The ``uq.json`` document of a model input and a budget (``spec`` and ``source`` per entry)."""
    inputs = specs.parse_specs([entry["spec"] for entry in budget], model_input, splits, source)
    with blame(source):
        evaluator = batched.Evaluator(model_input, inputs, splits)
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


def run_files(
    out_dir,
    model_input,
    budget,
    splits=None,
    samples=UQ["samples"],
    sobol_base=UQ["sobol_base"],
    seed_value=UQ["seed"],
    inputs=(),
    title="Uncertainty",
    provenance=None,
    source=None,
    map_chunks=None,
):
    """Compute and write a UQ folder (built aside, with a manifest). Returns the document."""
    document = compute(model_input, budget, splits, samples, sobol_base, seed_value, source, map_chunks)
    document["model"] = provenance or {}
    files.write_stage(
        out_dir,
        STAGE,
        list(inputs),
        {
            "budget": [entry["spec"] for entry in budget],
            "samples": samples,
            "sobol_base": sobol_base,
            "seed": seed_value,
        },
        lambda tmp: write_files(tmp, document, title, splits),
    )
    return document


def skipped_files(out_dir, reason, inputs=()):
    """A UQ folder that says why there is no UQ ([uq] run = false)."""
    files.write_stage(
        out_dir,
        STAGE,
        list(inputs),
        {"run": False},
        lambda tmp: files.write_json_atomic(tmp / "uq.json", {"skipped": reason}),
    )


@files.specimen_run  # paths recorded relative to out_root (docs/design.md, "Paths in the outputs")
def run_specimen(specimen, out_root="outputs", map_chunks=None):
    """The UQ stage of a specimen: ``outputs/<name>/uq/`` from its ``[uq]``. Returns the document."""
    settings = specimen_settings(specimen)
    out_dir = Path(out_root) / specimen.name / STAGE
    context = specimen_context(specimen, out_root)
    if not settings["run"]:
        skipped_files(out_dir, "[uq] run = false", context["inputs"])
        return {"skipped": "[uq] run = false"}
    budget = specimen_budget(context, settings["vary"], settings["default_budget"])
    provenance = {
        "specimen": specimen.name,
        "model_input": files.recorded_path(context["model_input_path"]),
        "model_input_sha256": files.sha256_file(context["model_input_path"]),
    }
    return run_files(
        out_dir,
        context["model_input"],
        budget,
        context["splits"],
        settings["samples"],
        settings["sobol_base"],
        settings["seed"],
        context["inputs"],
        f"Uncertainty: {specimen.name}",
        provenance,
        source=specimen.toml_path,
        map_chunks=map_chunks,
    )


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
    return check_intervals(document, files.recorded_path(path))
