"""Stage 07 check: modes, responses, figures and the check report of a specimen.

This module reads stage 06's folder (and stages 03, 04, 05, ``fit/`` and
``uq/`` where the specimen has them), calls the kernels and writes
``report.json``, ``report.md`` and the figures. What the report holds (its
three sections, the assumptions, the bodies, the readings):
:mod:`pipeline.report.check_document`; the figures:
:mod:`pipeline.report.check_figures`.

Exit status of ``python -m pipeline check``: 1 when a numerical-consistency
row fails (the report is written first); with ``--strict`` also when a
counted physical row fails; else 0.
"""

from pathlib import Path

import numpy as np

from ..dynamics import assembly
from ..anatomy import frame
from ..core import files
from ..report import check_document, check_figures, credibility
from ..report.check_markdown import report_markdown
from ..core.errors import UserError, blame
from ..mesh.stl import load_mesh
from . import uq
from ..report.drawing import load_bone_geometry
from ..report.ellipsoids import inertia_ellipsoids

STAGE = "07_check"


# --- reading the stage folders ------------------------------------------------------------------


def read_model(model_dir, specimen):
    """Stage 06's model input, model, lever ratio and reading variants (``readings.json``).

    Raises
    ------
    UserError
        Stage 06 missing or stale, or made by an older version of the pipeline.
    """
    files.require_stage(model_dir, "model", specimen.root)
    model_input = files.read_json(model_dir / "model_input.json")
    model_document = files.read_json(model_dir / "model.json")
    lever = files.read_json(model_dir / "lever_ratio.json")
    if not (model_dir / "readings.json").is_file() or not {"acoustics", "ear", "readings"} <= set(model_input):
        raise UserError(
            model_dir,
            f"made by an older version of the pipeline: re-run `python -m pipeline model --specimen {specimen.root}`",
        )
    return model_input, model_document, lever, files.read_json(model_dir / "readings.json")


def read_bodies(stage_root, model_input):
    """Stage 05's bone records (None without stage 05) and stage 04's parameters (None unless they made the bodies)."""
    inertia_dir = stage_root / "05_inertia"
    bones = files.read_json(inertia_dir / "bodies.json")["bones"] if (inertia_dir / "manifest.json").is_file() else None
    layers_manifest = stage_root / "04_layers" / "manifest.json"
    layer_settings = (
        files.read_json(layers_manifest)["parameters"]
        if bones is not None and not model_input["provenance"].get("bodies_from_seed") and layers_manifest.is_file()
        else None
    )
    return bones, layer_settings


def reading_results(model_dir, variants):
    """Per reading: the model it gives as printed (:func:`pipeline.report.check_document.as_printed`)."""
    results = {}
    for name, entry in variants.items():
        result = dict(entry)
        if entry.get("file"):
            document = files.read_json(model_dir / entry["file"])
            # readings.json names its own folder's file; the report names it as every path: from the out-root
            result["file"] = files.recorded_path(model_dir / entry["file"])
            result["as_printed"] = check_document.reading_as_printed(document)
        results[name] = result
    return results


def annular_as_printed(model_dir, model_input, variants):
    """The model input with the annular ligament as printed (the seed-integrity rows' subject), or None."""
    annular = variants.get("annular_KRYg", {})
    return (
        model_input
        if annular.get("used") == "as-printed"
        else files.read_json(model_dir / annular["file"])
        if annular.get("file")
        else None
    )


def read_identification(model_dir):
    """Stage 06's ``fit/fit.json`` (with its model's first three frequencies) and (model input, assembled) of it.

    (None, None) without an identification.
    """
    if not (model_dir / "fit" / "fit.json").is_file():
        return None, None
    identification = files.read_json(model_dir / "fit" / "fit.json")
    identified_input = files.read_json(model_dir / "fit" / "model_input.json")
    with blame(model_dir / "fit"):
        identified = assembly.assemble(identified_input)
    identification["first_three_frequencies_hz"] = check_document.first_three_undamped(identified)
    return identification, (identified_input, identified)


def bone_lengths(stage_root):
    """:func:`pipeline.anatomy.frame.bone_lengths_mm` of stage 03's meshes in stage 05's frame, or None."""
    repair_dir = stage_root / "03_repair"
    frame_path = stage_root / "05_inertia" / "frame.json"
    if not (repair_dir / "manifest.json").is_file() or not frame_path.is_file():
        return None
    model_frame = files.read_json(frame_path)
    vertices = {path.stem: load_mesh(path, "mm")[0] for path in sorted(repair_dir.glob("*.stl"))}
    return frame.bone_lengths_mm(
        vertices, np.asarray(model_frame["origin_mm"]), np.asarray(model_frame["rotation_rows_xyz_in_mesh"])
    )


def specimen_verdict(stage_root, species_name, bones, lengths_mm, lever_ratio, model_input=None):
    """``{"status", "reasons"}``: :func:`pipeline.report.credibility.specimen_reasons` from the stage folders.

    Reads stage 05's ``landmarks.json`` and stage 03's ``report.json`` (faces
    and area of each repaired bone) where they exist; a specimen without
    meshes (gp-seed) is judged on its lever ratio alone.
    """
    landmarks_path = Path(stage_root) / "05_inertia" / "landmarks.json"
    landmarks_json = files.read_json(landmarks_path) if landmarks_path.is_file() else None
    repair_report = Path(stage_root) / "03_repair" / "report.json"
    repaired = files.read_json(repair_report)["bones"] if repair_report.is_file() and lengths_mm else None
    return credibility.specimen_verdict(
        landmarks_json, species_name, bones, lengths_mm, repaired, lever_ratio, model_input
    )


def frame_agreement(stage_root):
    """Stage 05's frame and landmark estimates for the report: the frame, the disagreement block and its reasons.

    None for a specimen without stage 05 (no meshes). The reasons are
    :func:`pipeline.anatomy.agreement.frame_credibility` of ``landmarks.json``.
    """
    path = Path(stage_root) / "05_inertia" / "landmarks.json"
    if not path.is_file():
        return None
    return credibility.frame_agreement(files.read_json(path), files.recorded_path(path))


# --- the stage ---------------------------------------------------------------------------------


def physical_rows(stage_root, model_input, model_document, analysis, bones, lever_ratio):
    """The physical-validation rows (measurements, then credibility) and the credibility they rate.

    ``analysis`` is (summary, response) of :func:`pipeline.report.check_document.analyze`;
    the bone lengths are measured (:func:`bone_lengths`) only where the
    species' rows have one to compare with.
    """
    species_name = model_input["provenance"]["species"]
    needs_lengths = bones is not None and check_document.expects_quantity(species_name, "bone_length_mm")
    lengths_mm = bone_lengths(stage_root) if needs_lengths else None
    verdict = specimen_verdict(stage_root, species_name, bones, lengths_mm, lever_ratio, model_input)
    return check_document.physical_rows(model_input, model_document, analysis, bones, lengths_mm, verdict)


@files.specimen_run  # paths recorded relative to out_root (docs/design.md, "Paths in the outputs")
def run_specimen(specimen, out_root="outputs"):
    """Stage 07 for a specimen; returns the report document."""
    stage_root = Path(out_root) / specimen.name
    model_dir = stage_root / "06_model"
    model_input, model_document, lever, variants = read_model(model_dir, specimen)
    summary, response, steady = check_document.analyze(model_input, model_document)
    bones, layer_settings = read_bodies(stage_root, model_input)
    physical, credibility = physical_rows(
        stage_root, model_input, model_document, (summary, response), bones, lever["ratio"]
    )
    readings = reading_results(model_dir, variants)
    annular = annular_as_printed(model_dir, model_input, variants)
    identification, identified_model = read_identification(model_dir)
    rows = check_document.report_rows(model_input, model_document, steady, physical, identification, annular)
    explanation = check_document.mode_1_sentence(model_input, model_document, summary)
    found = {
        "variants": variants,
        "layer_settings": layer_settings,
        "lever_ratio": lever["ratio"],
        "explanation": explanation,
        "readings": readings,
        "credibility": credibility,
        "bones": bones,
        "identification": identification,
    }
    document = check_document.report_document(
        specimen.name, model_input, model_document, (summary, response), rows, found
    )

    document["frame_agreement"] = frame_agreement(stage_root)
    document["uq"] = uq.report_intervals(stage_root)  # None without a current uq stage
    references = check_figures.reference_points(model_input)

    analysis = (response, steady, summary)

    def write(tmp):
        _figures(tmp, specimen, stage_root, model_input, analysis, references, identification, identified_model)
        files.write_json_atomic(tmp / "report.json", document)
        files.write_text_atomic(tmp / "report.md", report_markdown(document, check_figures.figure_list(summary)))

    files.write_stage(
        stage_root / STAGE,
        STAGE,
        [model_dir / "model_input.json", model_dir / "model.json", model_dir / "readings.json"]
        + ([stage_root / "04_layers" / "manifest.json"] if layer_settings is not None else [])
        + ([model_dir / "fit" / "fit.json"] if identification is not None else [])
        + ([stage_root / "uq" / "uq.json"] if document["uq"] is not None else [])
        + ([stage_root / "05_inertia" / "landmarks.json"] if document["frame_agreement"] else []),
        {"frequency_points": len(response["frequencies_hz"])},
        write,
    )
    return document


def _figures(
    out_dir, specimen, stage_root, model_input, analysis, references, identification=None, identified_model=None
):
    """:func:`pipeline.report.check_figures.write_figures` on the bones of stages 03 and 05 (or the ellipsoids).

    ``analysis`` is (response, steady, summary).
    """
    frame_path = stage_root / "05_inertia" / "frame.json"
    if frame_path.is_file():
        geometry = load_bone_geometry(stage_root / "03_repair", frame_path)
    else:
        geometry = inertia_ellipsoids(model_input)
    check_figures.write_figures(
        out_dir, specimen.name, geometry, model_input, analysis, references, identification, identified_model
    )
