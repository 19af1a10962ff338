"""Stage 05 inertia: the bodies of the model in the model frame, and the seed's Tables 4.1-4.3.

Bodies (seed section 4.2): the MIC, malleus and incus as one rigid body
(:func:`combine_bodies`, the parallel-axis theorem; or ``mic`` where the
specimen has the two as one mesh), and the stapes. Each is the two-density
body of stage 04 (``combined``: cortical shell at rho_c plus trabecular core
at rho_t), expressed in the model frame of :mod:`pipeline.anatomy.frame`: centre of
mass in model coordinates, inertia about the centre of mass in model axes.
Every tensor written passes the rigid-body validity test.

Anatomical directions (Tables 4.1 and 4.2) come from the model frame, not from
landmarks: x, the footplate's long axis, is taken as anterior-posterior (AP);
y, the piston direction, as lateral-medial (LM); z as superior-inferior (SI).
Each principal axis of a bone is assigned to the model axis it is closest to
(the one-to-one assignment of largest total |cos|), and the angles are
written beside, so a reader sees how well the bone's axes line up.

Table 4.2 needs the cores at the thickness fractions of simulations a-d
(5 % and 10 %); densities enter linearly. The core of stage 04 is used at its
fraction (10 % by default); the others (5 %) are needed only as volume
integrals, which :func:`pipeline.mesh.layers.core_integrals` extrapolates to
h -> 0 from two coarse grids (h = cbrt(V)/100, stage 04's grid, and 2h):
within 3e-5 of converged, where the former single grid at t/10 (8 times
stage 04's voxels, 1.1-1.5 GB and 20-30 s a bone) was within 1.2e-4; a few
seconds a bone.

File wrapper :func:`run` writes (:func:`run_specimen` calls it on a specimen's folders) ``frame.json``, ``bodies.json``
(mg/mm and SI), and ``table_4_1``, ``table_4_2``, ``table_4_3`` as CSV and
Markdown, ``layer_splits.json`` (:func:`layer_splits`: the volume integrals of
every bone and of its core at a few thickness fractions, for the uncertainty
stage, :mod:`pipeline.inference.uncertainty`), with ``manifest.json``.
"""

import itertools
from pathlib import Path

import numpy as np
import pandas as pd

from ..core import files, progress, seed
from ..anatomy import frame
from ..mesh import massprops
from ..dynamics.bodies import anatomical_moments, model_bodies, record_in_frame, to_si
from ..core.errors import UserError, warn
from ..mesh.distance import closest_points_on_mesh
from ..mesh.layer_splits import SPLIT_FRACTIONS, layer_splits
from ..mesh.stl import load_mesh

STAGE = "05_inertia"

# --- tables -------------------------------------------------------------------------


def table_4_1(records_model):
    """Rows of Table 4.1 for malleus and incus: ours beside the seed's literature means."""
    printed = seed.table_4_1("as-printed")
    corrected = seed.table_4_1("corrected")
    rows = []
    for bone in ("malleus", "incus"):
        if bone not in records_model:
            continue
        body = records_model[bone]
        moments = anatomical_moments(body)
        density = body["mass_mg"] / body["volume_mm3"]
        angle = moments["angle_deg"]
        quantities = [("mass_mg", body["mass_mg"], printed[bone]["mass_mg"]["mean"], None, None),
                      ("mean_density_mg_mm3", density, printed[bone]["density_mg_mm3"]["mean"], None, None)]
        for direction in ("AP", "SI", "LM"):
            quantities.append((f"moment_{direction}_mg_mm2", moments[direction],
                               printed[bone]["moment_mg_mm2"]["mean"][direction], None, angle[direction]))
        for direction in ("AP", "SI", "LM"):
            as_printed = printed[bone]["relative"]["mean"][direction]
            fixed = corrected[bone]["relative"]["mean"][direction]
            quantities.append((f"relative_{direction}", moments[direction] / moments["SI"], as_printed,
                               fixed if fixed != as_printed else None, angle[direction]))
        for name, ours, mean, fixed, axis_angle in quantities:
            reference = mean if fixed is None else fixed
            rows.append({
                "bone": bone, "quantity": name, "ours": ours, "seed_mean_as_printed": mean,
                "seed_mean_corrected": fixed, "relative_error": ours / reference - 1,
                "axis_angle_deg": axis_angle,
                "note": f"seed OCR defect: printed {mean} is {fixed} (docs/design.md)" if fixed is not None else "",
            })
    return pd.DataFrame(rows)


def table_4_2(bone_meshes, frame_of_model, core_integrals):
    """Rows of Table 4.2: simulations a-d for malleus and incus.

    Parameters
    ----------
    bone_meshes : dict
        Bone -> (vertices_mm, faces) of the repaired bones, mesh axes.
    frame_of_model : (origin_mm, rotation)
    core_integrals : callable
        ``core_integrals(bone, thickness_fraction)`` -> (volume, first, second)
        of the trabecular core about the bone's reference point (see
        :func:`simulation_body`).
    """
    printed = seed.table_4_2("as-printed")
    corrected = seed.table_4_2("corrected")
    rows = []
    cases = [(bone, name, sim) for bone in ("malleus", "incus") if bone in bone_meshes
             for name, sim in printed["simulations"].items()]
    for bone, name, sim in progress.steps(cases, "Table 4.2 simulations", total=len(cases)):
        body = simulation_body(bone_meshes[bone], sim, lambda f: core_integrals(bone, f), frame_of_model)
        moments = anatomical_moments(body)
        row = {"bone": bone, "simulation": name,
               "densities_mg_mm3": f"{sim['cortical_density_mg_mm3']}/{sim['trabecular_density_mg_mm3']}",
               "thickness_fraction": sim["thickness_fraction"], "mass_mg": body["mass_mg"]}
        for direction in ("AP", "SI", "LM"):
            row[f"moment_{direction}_mg_mm2"] = moments[direction]
        for direction in ("AP", "SI", "LM"):
            row[f"relative_{direction}"] = moments[direction] / moments["SI"]
            row[f"seed_relative_{direction}"] = printed["relative"][bone][direction][name]
        fixed = corrected["relative"][bone]["SI"][name]
        row["note"] = ("seed OCR defect: SI printed 11 is 1 (docs/design.md)"
                       if fixed != printed["relative"][bone]["SI"][name] else "")
        rows.append(row)
    return pd.DataFrame(rows)


def simulation_body(mesh, simulation, core_integrals, frame_of_model):
    """The two-density body of one Table 4.2 simulation, in the model frame."""
    vertices, faces = mesh
    origin = vertices.mean(axis=0)
    bone = massprops.volume_integrals(vertices, faces, origin)
    rho_c = simulation["cortical_density_mg_mm3"]
    rho_t = simulation["trabecular_density_mg_mm3"]
    if simulation["thickness_fraction"] > 0:
        core = core_integrals(simulation["thickness_fraction"])
    else:
        core = (0.0, np.zeros(3), np.zeros((3, 3)))
    record = massprops.record_from_integrals(massprops.two_density_integrals(bone, core, rho_c, rho_t), origin, {"cortical": rho_c, "trabecular": rho_t},
                                             vertices, volume_mm3=bone[0])
    return record_in_frame(record, *frame_of_model)


def table_4_3(bodies_model):
    """Rows of Table 4.3: MIC and stapes, mass in kg and the tensor in kg*m^2 about the centre of gravity."""
    rows = []
    printed = seed.load_table("table_4_3")
    for name, body in bodies_model.items():
        si = to_si(body)
        inertia = np.asarray(si["inertia_kg_m2"])
        entries = [("mass_kg", si["mass_kg"])]
        entries += [(f"I{a}{b}_kg_m2", inertia[i, j]) for (i, a), (j, b) in
                    itertools.combinations_with_replacement(enumerate("xyz"), 2)]
        for quantity, value in entries:
            key = "mass_kg" if quantity == "mass_kg" else quantity.split("_")[0]
            rows.append({"body": name, "quantity": quantity, "ours": float(value),
                         "seed_gp_as_printed": printed[name][key]})
    return pd.DataFrame(rows)


def markdown(table, title):
    """A small Markdown rendering of a table (numbers to 4 significant digits)."""
    def cell(value):
        if value is None or (isinstance(value, float) and np.isnan(value)):
            return ""
        if isinstance(value, float):
            return f"{value:.4g}"
        return str(value)

    header = "| " + " | ".join(table.columns) + " |"
    rule = "|" + "---|" * len(table.columns)
    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join([f"# {title}", "", header, rule, *body, ""])


# --- file wrapper ---------------------------------------------------------------------


def run(repair_dir, layers_dir, out_dir, voxels_per_thickness=None, landmarks_path=None, extra_inputs=(),
        species="human", title=None):
    """Stage 05 from the repaired bones (stage 03) and their layers (stage 04).

    ``voxels_per_thickness`` sets the finer of the two grids of the Table 4.2
    cores that stage 04 did not make, h = t / voxels_per_thickness (default
    that of :func:`pipeline.mesh.layers.core_integrals`, cbrt(V)/100, i.e. t/5 at 5 %).
    ``landmarks_path``: a hand-placed landmarks file (mesh coordinates); without
    it the landmarks are placed by the rules of :mod:`pipeline.anatomy.landmark_rules`.
    Either way they decide the sign of x (towards KH5) and are written, with
    their quality figures and pictures for review, into ``out_dir``.

    Returns
    -------
    dict
        The contents of ``bodies.json``.
    """
    from ..anatomy import landmark_rules, landmarks, markups
    from ..mesh import layers
    from ..report import landmark_pictures

    repair_dir, layers_dir = Path(repair_dir), Path(layers_dir)
    layer_report = files.read_json(layers_dir / "report.json")["bones"]
    meshes = {bone: load_mesh(repair_dir / f"{bone}.stl", "mm")[:2] for bone in layer_report}
    if "stapes" not in meshes:
        raise UserError(repair_dir, "no stapes mesh: the model frame is taken from the stapes")
    if "mic" not in meshes and not {"malleus", "incus"} <= set(meshes):
        raise UserError(repair_dir, "the MIC needs malleus and incus meshes, or mic")
    origin, rotation, frame_info = frame.stapes_frame(*meshes["stapes"], path=repair_dir / "stapes.stl")
    placed = landmark_rules.place(meshes, species, stapes_frame=(origin, rotation, frame_info))
    if landmarks_path is not None:
        points = markups.read_landmarks(landmarks_path)
        markups.require_labels(points, landmarks.LABELS, landmarks_path)
        source = {"kind": "hand-placed", "file": files.display_path(landmarks_path)}
    else:
        points = placed["points"]
        source = {"kind": "placed by rules", "rules": "pipeline/anatomy/landmark_rules.py"}
    landmark_document = landmark_record(points, placed, meshes, source)
    where = files.display_path(Path(out_dir) / "landmarks.json")
    for line in landmark_document["warnings"]:
        warn(line, where)
    rotation = frame.orient_by_landmarks(rotation, origin, points["KH5"])
    frame_info["x_sign"] = "x towards KH5 (anterior) of the landmarks"
    records = {bone: record_in_frame(entry["combined"], origin, rotation) for bone, entry in layer_report.items()}
    bodies = model_bodies(records, repair_dir)
    cache = {}

    def core_integrals(bone, fraction):
        if (bone, fraction) not in cache:
            vertices, faces = meshes[bone]
            if np.isclose(layer_report[bone]["thickness_fraction"], fraction, rtol=0, atol=1e-12):
                core_file = layer_report[bone].get("core_stl")  # stage 04 made it; None when empty
                core_v, core_f = (load_mesh(layers_dir / core_file, "mm")[:2] if core_file
                                  else (np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)))
                cache[bone, fraction] = (massprops.volume_integrals(core_v, core_f, vertices.mean(axis=0))
                                         if len(core_f) else (0.0, np.zeros(3), np.zeros((3, 3))))
            else:
                volume = massprops.volume_integrals(vertices, faces, vertices.mean(axis=0))[0]
                thickness = layers.cortical_thickness_mm(volume, fraction)
                voxel_mm = None if voxels_per_thickness is None else thickness / voxels_per_thickness
                cache[bone, fraction] = layers.core_integrals(vertices, faces, thickness, vertices.mean(axis=0),
                                                              voxel_mm)
        return cache[bone, fraction]

    tables = {
        "table_4_1": (table_4_1(records), "Table 4.1 layout: human malleus and incus against the seed's literature means"),
        "table_4_2": (table_4_2(meshes, (origin, rotation), core_integrals), "Table 4.2 layout: simulations a-d"),
        "table_4_3": (table_4_3(bodies), "Table 4.3 layout: MIC and stapes in the model frame, SI"),
    }
    document = {
        "frame": {"origin_mm": origin.tolist(), "rotation_rows_xyz_in_mesh": rotation.tolist(),
                  "model_from_mesh": "model = (mesh - origin_mm) @ rotation.T", **frame_info},
        "anatomy_from_model_axes": {"AP": "x", "LM": "y", "SI": "z"},
        "bones": records,
        "bodies": bodies,
        "bodies_si": {name: to_si(body) for name, body in bodies.items()},
        "units": {"bones": "mg, mm, mg*mm^2", "bodies_si": "kg, m, kg*m^2"},
    }

    picture_frame = {**placed["directions"], "origin_mm": placed["origin_mm"]}
    splits = layer_splits(meshes, layer_report, (origin, rotation), core_integrals)

    def write(tmp):
        files.write_json_atomic(tmp / "layer_splits.json", splits)
        files.write_json_atomic(tmp / "bodies.json", document)
        files.write_json_atomic(tmp / "frame.json", document["frame"])
        markups.write_markups(tmp / "landmarks.mrk.json", points, description=_markups_description(source),
                                descriptions={label: f"{landmarks.ELEMENT_OF_LABEL[label]}; rule: "
                                              f"{landmark_rules.RULES[label]}" for label in landmarks.LABELS}
                                if source["kind"] == "placed by rules" else None,
                                name=f"{title or 'specimen'} landmarks")
        files.write_json_atomic(tmp / "landmarks.json", landmark_document)
        landmark_pictures.draw(meshes, points, picture_frame, tmp, title=title or "specimen")
        for name, (table, heading) in tables.items():
            files.write_text_atomic(tmp / f"{name}.csv", table.to_csv(index=False))
            files.write_text_atomic(tmp / f"{name}.md", markdown(table, heading))

    inputs = [*extra_inputs, *([landmarks_path] if landmarks_path else []), layers_dir / "report.json",
              *(repair_dir / f"{b}.stl" for b in meshes),
              *(layers_dir / f"{b}_core.stl" for b in meshes if (layers_dir / f"{b}_core.stl").exists())]
    parameters = {"table_4_2_fractions": [0.05, 0.10], "voxels_per_thickness": voxels_per_thickness,
                  "table_4_2_cores": "stage 04's core at its fraction; others extrapolated from grids h and 2h "
                                     "(pipeline.mesh.layers.core_integrals)",
                  "layer_splits": {"fractions": list(SPLIT_FRACTIONS)}}
    files.write_stage(out_dir, STAGE, inputs, parameters, write)
    return document


def landmark_record(points, placed, meshes, source):
    """``landmarks.json``: where the points come from, their quality figures, the warnings, the rules' points beside.

    Parameters
    ----------
    points : dict
        The landmarks used (mesh coordinates, mm).
    placed : dict
        :func:`pipeline.anatomy.landmark_rules.place` of the same meshes.
    meshes : dict
        Bone -> (vertices_mm, faces).
    source : dict
        ``kind`` ("hand-placed" or "placed by rules") and the file or rules.
    """
    from ..anatomy import earside, landmarks

    fused = "mic" in meshes
    bone_of = {label: ("mic" if fused and bone in ("malleus", "incus") else bone)
               for label, bone in landmarks.BONE_OF_LABEL.items()}
    if source["kind"] == "placed by rules":
        quality, warnings = placed["quality"], list(placed["warnings"])
    else:
        quality, warnings = {}, []
        for label, point in points.items():
            _, distance = closest_points_on_mesh(point, *meshes[bone_of[label]])
            quality[label] = {"distance_to_surface_mm": float(distance)}
            if distance > 0.2:
                warnings.append(f"{label}: the hand-placed point is {distance:.2f} mm off the {bone_of[label]}'s surface")
    try:
        side = earside.side_from_landmarks(points)
    except UserError as error:
        raise UserError(source.get("file") if isinstance(source, dict) else None, error.message) from None
    return {
        "source": source,
        "units": "mm, mesh coordinates (LPS)",
        "points_mm": {label: np.asarray(p, dtype=float).tolist() for label, p in points.items()},
        "quality": quality,
        "warnings": warnings,
        "rules_points_mm": {label: p.tolist() for label, p in placed["points"].items()},
        "distance_to_rules_mm": {label: float(np.linalg.norm(np.asarray(points[label]) - placed["points"][label]))
                                 for label in landmarks.LABELS},
        "lever_ratio": landmarks.lever_ratio(points),
        "side": side,
        "directions": {name: v.tolist() for name, v in placed["directions"].items()},
        "levels_mm": placed["levels"],
        "rules": placed["rules"],
    }


def _markups_description(source):
    if source["kind"] == "hand-placed":
        return f"Hand-placed landmarks from {source['file']} (the specimen folder's file takes precedence over the rules)"
    return ("Placed by the rules of pipeline/anatomy/landmark_rules.py on the repaired bones of stage 03, not by an anatomist; "
            "review in 3D Slicer over the STL files of outputs/<specimen>/03_repair (LPS, mm)")


def landmarks_file_for(specimen):
    """The hand-placed landmarks file of a specimen, or None when the rules place them.

    ``[model] landmarks``: ``"auto"`` (default) takes ``landmarks.mrk.json`` or
    ``landmarks.fcsv`` from the specimen folder when there is one; ``"rules"``
    always places them; any other value names a file in the folder, which
    must exist.
    """
    setting = specimen.section("model")["landmarks"]
    if setting == "rules":
        return None
    if setting == "auto":
        for name in ("landmarks.mrk.json", "landmarks.fcsv"):
            if (specimen.root / name).is_file():
                return specimen.root / name
        return None
    path = specimen.root / setting
    if not path.is_file():
        raise UserError(specimen.toml_path, f"[model] landmarks = {setting!r}: no such file in {specimen.root} "
                                            "(use 'auto' or 'rules' to have the pipeline place them)")
    return path


def run_specimen(specimen, out_root="outputs", voxels_per_thickness=None):
    """Stage 05 for a specimen: ``outputs/<name>/05_inertia/`` (``voxels_per_thickness``: see :func:`run`)."""
    stage_root = Path(out_root) / specimen.name
    for stage, command in (("03_repair", "repair"), ("04_layers", "layers")):
        files.require_stage(stage_root / stage, command, specimen.root)
    landmarks_path = landmarks_file_for(specimen)
    return run(stage_root / "03_repair", stage_root / "04_layers", stage_root / STAGE, landmarks_path=landmarks_path,
               extra_inputs=[specimen.toml_path], species=specimen.settings["species"], title=specimen.name,
               voxels_per_thickness=voxels_per_thickness)
