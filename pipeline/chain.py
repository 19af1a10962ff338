"""Stage 06 for a specimen: the ossicular chain's model input, then the linear model.

The model input of DESIGN.md (SI, model frame) is put together from

* the bodies: stage 05's MIC and stapes (``bodies.json``, ``bodies_si``), or,
  for a specimen without meshes (``[model] bodies = "table-4.3"``), the seed's
  Table 4.3 in the reading the specimen selects (``as-printed``, which the
  rigid-body test refuses, or ``second-moment``) with the centres of gravity
  given in ``[model.centers_of_mass_mm]``;
* the markers: the landmarks file, in mesh coordinates turned into the model
  frame of stage 05 (``[model] landmarks_frame = "mesh"``), or already in the
  model frame (``"model"``, as the guinea-pig estimates are); mm to m here;
* the force elements of the parameter set (:mod:`pipeline.parameters`);
* the excitation: Table 4.7, or a sound pressure level on an effective
  tympanic-membrane area.

:func:`run_specimen` writes ``model_input.json``, ``model.json`` (from
:func:`pipeline.model.assemble`) and ``lever_ratio.json`` into
``outputs/<name>/06_model/``.
"""

from pathlib import Path

import numpy as np

from . import files, frame, parameters, seed, units
from .errors import UserError

STAGE = "06_model"

#: Labels the model needs (DESIGN.md, Landmarks and force elements).
LABELS = ("KH4", "KH5", "KH6", "KA1", "KAS", "KS2", "KAR", "KH7")


def parameter_set_for(specimen):
    """``[model] parameters``; ``auto`` is Table 4.6 for guinea pigs and the human set otherwise."""
    name = specimen.section("model")["parameters"]
    if name == "auto":
        return "table-4.6" if specimen.settings["species"] == "guinea-pig" else "human-x6"
    return name


def markers_in_model_m(landmarks_mm, frame_document=None):
    """Landmarks (mm) to model-frame markers in m (through stage 05's frame when given)."""
    markers = {}
    for label in LABELS:
        point = np.asarray(landmarks_mm[label], dtype=float)
        if frame_document is not None:
            point = frame.to_model(point, np.asarray(frame_document["origin_mm"]),
                                   np.asarray(frame_document["rotation_rows_xyz_in_mesh"]))
        markers[label] = units.mm_to_m(point).tolist()
    return markers


def table_4_3_bodies(reading, centers_mm):
    """The model bodies of Table 4.3 (SI) with the given centres of gravity (mm, model frame)."""
    bodies = {}
    for name, (mass_kg, inertia_kg_m2) in seed.table_4_3(reading).items():
        if name not in centers_mm:
            raise UserError("[model.centers_of_mass_mm]", f"no centre of gravity for {name}")
        bodies[name] = {"mass": mass_kg, "center_of_mass": units.mm_to_m(centers_mm[name]).tolist(),
                        "inertia": np.asarray(inertia_kg_m2).tolist()}
    return bodies


def model_input(bodies, markers, elements, excitation, provenance):
    """The model-input document of DESIGN.md."""
    return {
        "bodies": bodies,
        "markers": markers,
        "elements": [{k: e[k] for k in ("name", "marker", "body_a", "body_b", "stiffness", "damping")}
                     for e in elements],
        "excitation": excitation,
        "provenance": provenance,
        "units": {"mass": "kg", "length": "m", "inertia": "kg*m^2", "stiffness": "SI (N/m, N*m/rad, mixed N, N/rad)",
                  "damping": "SI (N*s/m, N*m*s/rad)", "amplitude": "N", "frequency": "Hz"},
    }


def specimen_model_input(specimen, out_root="outputs", spl_db=None, tm_area_mm2=None):
    """The model input of a specimen and the files it was made from."""
    from . import landmarks as landmark_io

    settings = specimen.section("model")
    stage_root = Path(out_root) / specimen.name
    inputs = [specimen.toml_path]
    landmark_path = specimen.root / settings["landmarks"]
    points = landmark_io.read_landmarks(landmark_path)
    landmark_io.require_labels(points, LABELS, landmark_path)
    inputs.append(landmark_path)
    if settings["bodies"] == "table-4.3":
        reading = settings["table_4_3_reading"]
        if reading not in seed.TABLE_4_3_READINGS:
            raise UserError(specimen.toml_path, f"[model] table_4_3_reading must be one of {seed.TABLE_4_3_READINGS}")
        bodies = table_4_3_bodies(reading, settings["centers_of_mass_mm"])
        body_source = f"seed Table 4.3, {reading} reading; centres of gravity from specimen.toml (estimates)"
        frame_document = None
    elif settings["bodies"] == "stage-05":
        bodies_path = stage_root / "05_inertia" / "bodies.json"
        if not (stage_root / "05_inertia" / "manifest.json").is_file():
            raise UserError(stage_root / "05_inertia", f"missing: run `python -m pipeline inertia --specimen {specimen.root}` first")
        document = files.read_json(bodies_path)
        bodies = {name: {"mass": b["mass_kg"], "center_of_mass": b["center_of_mass_m"], "inertia": b["inertia_kg_m2"]}
                  for name, b in document["bodies_si"].items()}
        body_source = "stage 05 (two-density bodies from the meshes)"
        frame_document = document["frame"]
        inputs.append(bodies_path)
    else:
        raise UserError(specimen.toml_path, "[model] bodies must be 'stage-05' or 'table-4.3'")
    if settings["landmarks_frame"] == "model":
        frame_document = None
    elif settings["landmarks_frame"] != "mesh":
        raise UserError(specimen.toml_path, "[model] landmarks_frame must be 'mesh' or 'model'")
    markers = markers_in_model_m(points, frame_document)
    set_name = parameter_set_for(specimen)
    if spl_db is None and settings["excitation"] == "spl":
        spl_db, tm_area_mm2 = settings["spl_db"], settings["tm_area_mm2"]
    elif settings["excitation"] not in ("spl", "table-4.7"):
        raise UserError(specimen.toml_path, "[model] excitation must be 'table-4.7' or 'spl'")
    excitation = parameters.excitation(spl_db, tm_area_mm2)
    provenance = {"specimen": specimen.name, "species": specimen.settings["species"], "bodies": body_source,
                  "parameters": set_name, "landmarks": files.display_path(landmark_path),
                  "landmarks_frame": settings["landmarks_frame"]}
    document = model_input(bodies, markers, parameters.element_set(set_name), excitation, provenance)
    return document, inputs


def run_specimen(specimen, out_root="outputs", spl_db=None, tm_area_mm2=None):
    """Stage 06: ``model_input.json``, ``model.json`` and ``lever_ratio.json``."""
    from . import model

    document, inputs = specimen_model_input(specimen, out_root, spl_db, tm_area_mm2)
    result = model.assemble(document, source=f"{specimen.root} (model input)")
    model_document = model.model_document(document, result)
    lever = model.lever_ratio(document["markers"])
    lever_document = {**lever, "seed_model": 2.045, "typical_guinea_pig": 2.1, "typical_human": 1.3,
                      "axis": "KH5-KA1", "units": "m"}

    def write(tmp):
        files.write_json_atomic(tmp / "model_input.json", document)
        files.write_json_atomic(tmp / "model.json", model_document)
        files.write_json_atomic(tmp / "lever_ratio.json", lever_document)

    files.write_stage(Path(out_root) / specimen.name / STAGE, STAGE, inputs,
                      {"parameters": document["provenance"]["parameters"],
                       "excitation": document["excitation"]["amplitude_source"]}, write)
    return model_document
