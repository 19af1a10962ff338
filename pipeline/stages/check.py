"""Stage 07 check: modes, responses, figures and the check report of a specimen.

The report has three sections, each row with its value, reference, tolerance,
source and status:

*Physical validation* (counted in the headline)
    the model against measurements of the specimen's species, like with
    like, the tolerance being the measurement's own spread
    (:mod:`pipeline.report.validation`). ``pass`` inside the tolerance, ``fail``
    outside, ``warn`` when the model cannot give the quantity the way it was
    measured, ``info`` (never counted) where the source publishes no spread
    or is a model's statement, ``n/a`` where the specimen has nothing to
    measure. Beside them, never counted (with passive elements they cannot
    fail) but flagged in the headline when they do: the physics every model
    obeys, K and D passive, the chain and the isolated stapes statically
    stable, every pole decaying.
*Numerical consistency* (``pass`` / ``fail``)
    the solvers checked against each other and against conservation laws:
    the time response against the frequency response, eigenpair residuals,
    the balance of power in steady state, and the mirror image of the model
    giving the same frequencies.
*Seed integrity* (``consistent`` / ``defect``; never the tool's pass or fail)
    what the seed's tables are: the data file against the printed Table
    4.6, the rigid-body test of Table 4.3, the passivity of its matrices,
    the stability of its stapes, the Table 4.7 amplitude.

First, right after the headline, the assumptions that drive the numbers, each
with its source (:mod:`pipeline.report.assumptions`: parameter set, ear,
densities, membrane and footplate areas, cochlear load, excitation, readings;
``report.json`` ``assumptions``). Beside the sections: the specimen's bodies,
the readings (each damaged seed entry with the model it gives as printed) and
the element passivity table.

The rows come from :mod:`pipeline.report.validation`,
:mod:`pipeline.report.consistency` and :mod:`pipeline.report.seed_integrity`
(:mod:`pipeline.report.check_rows`: a row, the hold-out rows, the tally), the
mode-1 sentence from :mod:`pipeline.report.mode_1`, ``report.md`` from
:mod:`pipeline.report.check_markdown`; this module reads the stage folders,
assembles ``report.json`` and writes the files.

Exit status of ``python -m pipeline check``: 1 when a numerical-consistency
row fails (the report is written first); with ``--strict`` also when a
counted physical row fails; else 0.
"""

from pathlib import Path

import numpy as np

from ..dynamics import assembly, bodies, stability
from ..dynamics.modes import undamped_modes
from ..dynamics.response import frequency_response, output_rows, time_response
from ..dynamics.summary import modal_summary
from ..core import files, species, units
from ..report import validation
from ..report.assumptions import assumptions
from ..report.check_markdown import report_markdown
from ..report.check_rows import SECTIONS, counts, hold_out_rows
from ..report.headline import headline
from ..report.consistency import numerical_rows
from ..report.mode_1 import mode_1_explanation
from ..report.seed_integrity import seed_rows
from ..core.errors import UserError, blame

STAGE = "07_check"


# --- readings ----------------------------------------------------------------------------------------


def reading_results(model_dir, variants):
    """Per reading: the model it gives as printed (first three frequencies, mode 1, passive, stable)."""
    results = {}
    for name, entry in variants.items():
        result = dict(entry)
        if entry.get("file"):
            document = files.read_json(model_dir / entry["file"])
            # readings.json names its own folder's file; the report names it as every path: from the out-root
            result["file"] = files.recorded_path(model_dir / entry["file"])
            assembled = assembly.assemble(document)
            summary = modal_summary(assembled["M"], assembled["D"], assembled["K"], document)
            credibility = stability.chain_credibility(document, assembled)
            oscillatory = validation.oscillatory_modes(summary)
            result["as_printed"] = {
                "first_three_frequencies_hz": summary["undamped_frequencies_hz"][:3],
                "mode_1": oscillatory[0]["classification"]["label"] if oscillatory else None,
                "not_passive": credibility["not_passive"],
                "isolated_stapes_stable": credibility["static_stability"]["isolated_stapes"]["stable"],
                "chain_stable": credibility["static_stability"]["chain"]["stable"],
                "mic_gyration_mm": bodies.gyration_reach(document),
            }
        results[name] = result
    return results


# --- the stage ---------------------------------------------------------------------------------


def analyze(model_input, model_document):
    """Modes, frequency response (2000 points, per pascal on the specimen's effective TM area) and time response."""
    M, D, K, h = (np.asarray(model_document[k], dtype=float) for k in ("M", "D", "K", "h"))
    summary = modal_summary(M, D, K, model_input)
    outputs = output_rows(model_input)
    response = frequency_response(M, D, K, h, outputs=outputs, tm_area_m2=validation.per_pascal(model_input))
    steady = time_response(M, D, K, h, model_document["excitation"]["frequency_Hz"], outputs=outputs)
    return summary, response, steady


def bone_lengths(stage_root):
    """Bone -> length (mm) of the repaired meshes of stage 03 as the anatomists measure it, or None without meshes.

    Malleus and incus: the total length, the largest distance between two
    points of the bone. Stapes: its height, from the footplate plane (the
    model frame's y = 0) to the head, which is what a stapes' "length" is.
    """
    from ..anatomy import frame
    from ..anatomy.landmarks import bone_length_mm
    from ..mesh.stl import load_mesh

    repair_dir = stage_root / "03_repair"
    frame_path = stage_root / "05_inertia" / "frame.json"
    if not (repair_dir / "manifest.json").is_file() or not frame_path.is_file():
        return None
    model_frame = files.read_json(frame_path)
    lengths = {}
    for path in sorted(repair_dir.glob("*.stl")):
        vertices = load_mesh(path, "mm")[0]
        if path.stem == "stapes":
            model = frame.to_model(vertices, np.asarray(model_frame["origin_mm"]),
                                   np.asarray(model_frame["rotation_rows_xyz_in_mesh"]))
            lengths[path.stem] = float(-model[:, 1].min())
        else:
            lengths[path.stem] = bone_length_mm(vertices)
    return lengths


@files.specimen_run  # paths recorded relative to out_root (docs/design.md, "Paths in the outputs")
def run_specimen(specimen, out_root="outputs"):
    """Stage 07 for a specimen; returns the report document."""
    stage_root = Path(out_root) / specimen.name
    model_dir = stage_root / "06_model"
    files.require_stage(model_dir, "model", specimen.root)
    model_input = files.read_json(model_dir / "model_input.json")
    model_document = files.read_json(model_dir / "model.json")
    lever = files.read_json(model_dir / "lever_ratio.json")
    if not (model_dir / "readings.json").is_file() or not {"acoustics", "ear", "readings"} <= set(model_input):
        raise UserError(model_dir, "made by an older version of the pipeline: re-run "
                                   f"`python -m pipeline model --specimen {specimen.root}`")
    variants = files.read_json(model_dir / "readings.json")
    summary, response, steady = analyze(model_input, model_document)
    inertia_dir = stage_root / "05_inertia"
    bones = files.read_json(inertia_dir / "bodies.json")["bones"] if (inertia_dir / "manifest.json").is_file() else None
    layers_manifest = stage_root / "04_layers" / "manifest.json"
    layer_settings = (files.read_json(layers_manifest)["parameters"]
                      if bones is not None and not model_input["provenance"].get("bodies_from_seed")
                      and layers_manifest.is_file() else None)
    species_name = model_input["provenance"]["species"]
    needs_lengths = bones is not None and any(r["quantity"] == "bone_length_mm" for r in species.validation_rows(species_name))
    context = {"model_input": model_input, "model_document": model_document, "response": response,
               "summary": summary, "bones": bones, "bone_lengths_mm": bone_lengths(stage_root) if needs_lengths else None}
    credibility = stability.chain_credibility(model_input, model_document)
    credibility.update(specimen_verdict(stage_root, species_name, bones, context["bone_lengths_mm"], lever["ratio"],
                                        model_input))
    physical = [{**r, "section": "physical validation"} for r in
                validation.validation_rows(species_name, context)
                + validation.credibility_rows(credibility)]
    readings = reading_results(model_dir, variants)
    annular = variants.get("annular_KRYg", {})
    annular_as_printed = (model_input if annular.get("used") == "as-printed" else
                          files.read_json(model_dir / annular["file"]) if annular.get("file") else None)
    identification = files.read_json(model_dir / "fit" / "fit.json") if (model_dir / "fit" / "fit.json").is_file() else None
    identified_model = None  # (model input, assembled) of stage 06's identified model
    if identification is not None:
        identified_input = files.read_json(model_dir / "fit" / "model_input.json")
        with blame(model_dir / "fit"):
            identified = assembly.assemble(identified_input)
        identified_model = (identified_input, identified)
        identification["first_three_frequencies_hz"] = [float(f) for f in undamped_modes(
            identified["M"], identified["K"])["frequencies_hz"][:3]]
    physical += hold_out_rows(identification)
    rows = physical + numerical_rows(model_input, model_document, steady) + seed_rows(annular_as_printed)
    expects_hinge = any(r["quantity"] == "mode_1_type" and r.get("expect") == "piston+hinge"
                        for r in species.validation_rows(species_name))
    explanation = mode_1_explanation(model_input, model_document, summary) if expects_hinge else None
    oscillatory = validation.oscillatory_modes(summary)
    overdamped = [m for m in summary["modes"] if m["kind"] != "oscillatory"]
    document = {
        "specimen": specimen.name, "species": model_input["provenance"]["species"],
        "assumptions": assumptions(model_input, variants, layer_settings),
        "rows": rows,
        "counts": {section: counts(rows, section) for section in SECTIONS[:2]},
        "numerical_failures": counts(rows, "numerical consistency")["fail"],
        "physical_failures": counts(rows, "physical validation")["fail"],
        "first_three_frequencies_hz": summary["undamped_frequencies_hz"][:3],
        "headline": headline(response, summary, model_input, np.asarray(model_document["M"], dtype=float)),
        "lever_ratio": lever["ratio"],
        "mode_1": oscillatory[0]["classification"]["label"] if oscillatory else None,
        "mode_1_explanation": explanation,
        "damping_ratios": [m["damping_ratio"] for m in oscillatory[:3]],
        "overdamped_decay_rates_1_s": [-m["pole_1_s"][0] for m in overdamped],
        "ear": model_input["ear"], "readings": readings, "acoustics": model_input["acoustics"],
        "cochlear_load": model_input["cochlear_load"], "excitation": model_document["excitation"],
        "parameters": model_input["provenance"]["parameters"],
        "landmarks": model_input["provenance"].get("landmarks_source",
                                                   {"kind": "file", "file": model_input["provenance"].get("landmarks"),
                                                    "warnings": []}),
        "credibility": credibility, "modes": summary,
        "bodies": _bodies_table(model_input, bones),
        "identification": identification,
        "hold_out_counts": {status: sum(r.get("kind") == "hold-out" and r["status"] == status for r in rows)
                            for status in ("pass", "fail")},
    }
    from . import uq

    document["frame_agreement"] = frame_agreement(stage_root)
    document["uq"] = uq.report_intervals(stage_root)  # None without a current uq stage
    figure_list = [("Frequency response", "bode.png"), ("Time response", "time_response.png")]
    figure_list += [(f"Mode {k}", f"mode_{k}.gif") for k in range(1, min(3, len(oscillatory)) + 1)]
    references = _reference_points(physical, model_input)

    def write(tmp):
        _figures(tmp, specimen, stage_root, model_input, response, steady, summary, references, identification,
                 identified_model)
        files.write_json_atomic(tmp / "report.json", document)
        files.write_text_atomic(tmp / "report.md", report_markdown(document, figure_list))

    files.write_stage(stage_root / STAGE, STAGE, [model_dir / "model_input.json", model_dir / "model.json",
                                                   model_dir / "readings.json"]
                      + ([layers_manifest] if layer_settings is not None else [])
                      + ([model_dir / "fit" / "fit.json"] if identification is not None else [])
                      + ([stage_root / "uq" / "uq.json"] if document["uq"] is not None else [])
                      + ([stage_root / "05_inertia" / "landmarks.json"] if document["frame_agreement"] else []),
                      {"frequency_points": len(response["frequencies_hz"])}, write)
    return document


def specimen_verdict(stage_root, species_name, bones, lengths_mm, lever_ratio, model_input=None):
    """``{"status", "reasons"}``: :func:`pipeline.report.credibility.specimen_reasons` from the stage folders.

    Reads stage 05's ``landmarks.json`` and stage 03's ``report.json`` (faces
    and area of each repaired bone) where they exist; a specimen without
    meshes (gp-seed) is judged on its lever ratio alone.
    """
    from ..report import credibility

    landmarks_path = Path(stage_root) / "05_inertia" / "landmarks.json"
    landmarks_json = files.read_json(landmarks_path) if landmarks_path.is_file() else None
    repair_report = Path(stage_root) / "03_repair" / "report.json"
    meshes = {}
    if repair_report.is_file() and lengths_mm:
        for bone, entry in files.read_json(repair_report)["bones"].items():
            if bone in lengths_mm:
                meshes[bone] = {"faces": entry["faces_out"], "area_mm2": entry["after"]["area_mm2"],
                                "length_mm": lengths_mm[bone]}
    volumes = {bone: record.get("volume_mm3") for bone, record in (bones or {}).items()}
    reasons = credibility.specimen_reasons(landmarks_json, species_name, species.validation_rows(species_name),
                                           volumes, lengths_mm, meshes, lever_ratio, model_input)
    return credibility.verdict(reasons)


def frame_agreement(stage_root):
    """Stage 05's frame and landmark estimates for the report: the frame, the disagreement block and its reasons.

    None for a specimen without stage 05 (no meshes). The reasons are
    :func:`pipeline.anatomy.agreement.frame_credibility` of ``landmarks.json``.
    """
    from ..anatomy.agreement import frame_credibility

    path = Path(stage_root) / "05_inertia" / "landmarks.json"
    if not path.is_file():
        return None
    record = files.read_json(path)
    return {"frame": record.get("frame"), "disagreement": record.get("disagreement"),
            "reasons": frame_credibility(record), "record": files.recorded_path(path)}


def _bodies_table(model_input, bones):
    """Per bone (stage 05) and per model body: mass (mg), centre of mass (mm, model frame), principal moments (mg*mm^2)."""
    table = []
    for name, record in (bones or {}).items():
        table.append({"name": name, "mass_mg": record["mass_mg"], "center_of_mass_mm": record["center_of_mass_mm"],
                      "principal_moments_mg_mm2": record["principal_moments_mg_mm2"],
                      "volume_mm3": record.get("volume_mm3")})
    for name, body in model_input["bodies"].items():
        moments = units.kg_m2_to_mg_mm2(np.linalg.eigvalsh(np.asarray(body["inertia"], dtype=float)))
        table.append({"name": f"{name} (model body)", "mass_mg": units.kg_to_mg(body["mass"]),
                      "center_of_mass_mm": units.m_to_mm(np.asarray(body["center_of_mass"])).tolist(),
                      "principal_moments_mg_mm2": moments.tolist(), "volume_mm3": None})
    return table


def _reference_points(physical, model_input):
    """Measured stapes velocities of the validation rows, for the Bode plot (m/s/Pa)."""
    points = []
    area = model_input["acoustics"].get("footplate_area_mm2")
    for measured in species.validation_rows(model_input["provenance"]["species"]):
        if measured["tolerance"] != "db":
            continue
        f = measured["frequency_hz"]
        if measured["quantity"] == "stapes_velocity_per_pa":
            value = measured["mean"]
        elif measured["quantity"] == "stapes_volume_displacement_per_pa" and area:
            value = 2 * np.pi * f * measured["mean"] / units.mm2_to_m2(area)
        else:
            continue
        factor = 10 ** (measured["spread_db"] / 20)
        points.append({"frequency_hz": f, "value": value, "low": value / factor, "high": value * factor,
                       "unit": "m/(s*Pa)", "label": "stapes, " + species.short_citation(measured["source"])})
    return points


def _target_points(identification, model_input):
    """The fit's and hold-out's velocity targets as Bode references (m/s/Pa), measured +- their spread.

    A footplate volume velocity is drawn over the model's one footplate area
    (the area the model multiplies by), so the point and the curve compare
    like with like.
    """
    points = []
    area = model_input["acoustics"].get("footplate_area_mm2")
    for target in identification["targets"] + identification["hold_out"]:
        quantity, f = target["quantity"], target["frequency_hz"]
        if f is None or target["target"].endswith("(phase)"):
            continue
        scale = 1.0
        if quantity == "footplate_volume_velocity_per_pa" and area:
            scale = 1.0 / units.mm2_to_m2(area)
        elif quantity not in ("footplate_velocity_per_pa", "umbo_velocity_per_pa"):
            continue
        value, sd = target["measured"] * scale, target["sd"] * scale
        spread = "derived spread" if target.get("sd_kind") == "derived" else "SD"
        points.append({"frequency_hz": f, "value": value, "low": max(value - 2 * sd, value * 1e-3),
                       "high": value + 2 * sd, "unit": "m/(s*Pa)",
                       "label": f"{target['used_for']} target at {f:g} Hz +- 2 {spread}"})
    return points


def _figures(out_dir, specimen, stage_root, model_input, response, steady, summary, references, identification=None,
             identified_model=None):
    from ..report.animation import modes_animations
    from ..report.bode import bode_plot
    from ..report.drawing import load_bone_geometry
    from ..report.ellipsoids import inertia_ellipsoids
    from ..report.time_plot import time_plot

    frequencies = np.asarray(response["frequencies_hz"])
    outputs = response["outputs"]
    curves = {
        "m/(s*Pa)": {f"{name} velocity per pascal on the eardrum": np.asarray(o["velocity_per_Pa"]["value"])
                     for name, o in outputs.items()},
        "m/N": {f"{name} displacement per newton at the umbo": np.asarray(o["displacement_per_N"]["value"])
                for name, o in outputs.items()},
    }
    if identified_model is not None:
        identified_input, identified = identified_model
        fitted = frequency_response(identified["M"], identified["D"], identified["K"], identified["h"], frequencies,
                                    outputs=output_rows(identified_input),
                                    tm_area_m2=validation.per_pascal(identified_input))["outputs"]
        curves["m/(s*Pa)"].update({f"{name} velocity per pascal, identified model": np.asarray(o["velocity_per_Pa"]["value"])
                                   for name, o in fitted.items()})
        references = references + _target_points(identification, model_input)
    bode_plot(out_dir / "bode.png", frequencies, curves, f"{specimen.name}: frequency response (along y)",
                      references)
    q = np.asarray(steady["q"])
    series = {name: q @ row_vector for name, row_vector in output_rows(model_input).items()}
    time_plot(out_dir / "time_response.png", np.asarray(steady["t_s"]), series,
                      f"{specimen.name}: harmonic force switched on at t = 0",
                      steady={name: o["steady_amplitude_m"] for name, o in steady["outputs"].items()})
    frame_path = stage_root / "05_inertia" / "frame.json"
    if frame_path.is_file():
        geometry = load_bone_geometry(stage_root / "03_repair", frame_path)
    else:
        geometry = inertia_ellipsoids(model_input)
    modes_animations(out_dir, geometry, model_input, validation.oscillatory_modes(summary), n=3)
