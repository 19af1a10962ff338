"""Stage 08 export: the chain for MuJoCo, for MATLAB and python-control, and as tables.

The pipeline's model (stage 06: ``model_input.json`` and ``model.json``) goes
out in the forms researchers simulate with:

* **MJCF** (``chain.xml`` and its mesh assets ``meshes/<bone>.stl``, for
  MuJoCo): :mod:`pipeline.dynamics.mjcf`, which says what it holds and what it
  approximates. Stage 08 loads every file it writes with MuJoCo
  (:func:`pipeline.dynamics.mjcf.mujoco_check`) and records the comparison in
  ``export.json``; a disagreement beyond the bounds is the tool's failure.
* **State space** (``chain.mat``, ``chain.npz``; :mod:`pipeline.dynamics.statespace`):
  ``x' = A x + B u``, ``y = C x + D u`` with ``x = [q; q']``, u the excitation
  force (N), y the umbo and footplate displacements and velocities along y,
  beside M, K, h and the damping matrix (``D_damping``: ``D`` is the
  feedthrough of ``ss(A, B, C, D)``), names and units. Written with a fixed
  MAT header and fixed zip dates, so the same model gives the same bytes.
* **Tables**: the bodies (``bodies.csv``, ``bodies.md``: mass, centre of
  mass, inertia about it in model axes, principal moments and axes) and the
  force elements (``elements.csv``: bodies, marker, attachment point, all
  stiffness and damping entries with units): :mod:`pipeline.report.tables`.

Everything is SI (docs/design.md). :func:`run_specimen` writes
``outputs/<name>/08_export/``; one kind to one file (``python -m pipeline
export KIND --input ... -o FILE``) is :mod:`pipeline.stages.export_file`.
"""

from pathlib import Path

import numpy as np

from ..dynamics import mjcf, assembly
from ..dynamics.statespace import statespace_arrays, mat_bytes, npz_bytes
from ..report import export_json
from ..report.tables import (
    bodies_columns,
    bodies_markdown,
    bodies_table,
    csv_metadata,
    elements_columns,
    elements_table,
)
from ..core import files
from ..core.errors import UserError, blame
from ..core.specimen_files import bone_files
from ..mesh.stl import load_mesh, write_stl

STAGE = "08_export"

#: The first bytes of every mesh asset the pipeline writes (its binary STL header).
MESH_ASSET_HEADER = b"middle-ear-pipeline "


# --- file wrappers ------------------------------------------------------------------------------


def read_model(model_input_path, model_path=None):
    """The model input and its assembly; with ``model_path`` (stage 06's model.json) also checked against it.

    Raises
    ------
    UserError
        A file that is missing or malformed, or a model.json whose M, D, K, h
        are not the assembly of the model input beside it.
    """
    model_input = files.read_json_input(model_input_path)
    with blame(model_input_path):
        assembled = assembly.assemble(model_input)
    if model_path is not None:
        key = export_json.first_mismatch(files.read_json_input(model_path), assembled)
        if key is not None:
            raise UserError(
                model_path,
                f"{key} is not the assembly of {files.display_path(model_input_path)}: "
                "re-run stage 06 (python -m pipeline model)",
            )
    return model_input, assembled


def bone_meshes_mm(repair_dir):
    """Bone -> (vertices_mm, faces) of a folder of repaired bones (stage 03's report, or the bone files by name)."""
    repair_dir = Path(repair_dir)
    report = repair_dir / "report.json"
    if report.is_file():
        bones = {bone: repair_dir / f"{bone}.stl" for bone in files.read_json(report)["bones"]}
    else:
        if not repair_dir.is_dir():
            raise UserError(repair_dir, "no such folder of repaired bones")
        bones = bone_files(repair_dir)
    bones = mjcf.mesh_bones(bones)
    if bones is None:
        raise UserError(repair_dir, "needs the stapes and the malleus and incus (or mic) as <bone>.stl")
    return {bone: load_mesh(path, "mm")[:2] for bone, path in bones.items()}, list(bones.values())


def read_frame(frame_path):
    """``origin_mm``, ``rotation`` of stage 05's frame.json."""
    document = files.read_json_input(frame_path)
    try:
        origin = np.asarray(document["origin_mm"], dtype=float)
        rotation = np.asarray(document["rotation_rows_xyz_in_mesh"], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise UserError(
            frame_path, "not a stage 05 frame.json (needs origin_mm and rotation_rows_xyz_in_mesh)"
        ) from None
    if (
        origin.shape != (3,)
        or rotation.shape != (3, 3)
        or not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-9)
        or not np.linalg.det(rotation) > 0
    ):
        raise UserError(frame_path, "origin_mm must be 3 numbers and rotation_rows_xyz_in_mesh a rotation matrix")
    return origin, rotation


def write_mjcf_files(folder, xml_name, model_input, assembled, title, source, meshes_model=None, meshes_from=None):
    """Write ``<folder>/<xml_name>`` and its mesh assets ``<folder>/meshes/<bone>.stl`` (model frame, m).

    Returns
    -------
    list of pathlib.Path
        The files written, the XML last.
    """
    folder = Path(folder)
    written, mesh_files = [], None
    if meshes_model:
        mesh_files = {}
        for bone, (vertices_m, faces) in meshes_model.items():
            path = folder / "meshes" / f"{bone}.stl"
            write_stl(path, vertices_m, faces, header=f"{MESH_ASSET_HEADER.decode()}{bone}, model frame, m")
            mesh_files[bone] = path.name
            written.append(path)
    header = mjcf.mjcf_header(model_input, assembled, source, meshes_from)
    text = mjcf.mjcf_text(model_input, assembled, title, meshes=mesh_files, header=header)
    files.write_text_atomic(folder / xml_name, text)
    written.append(folder / xml_name)
    return written


def write_statespace(path, model_input, assembled):
    """``chain.mat`` (by a ``.mat`` suffix) or ``chain.npz`` (``.npz``)."""
    arrays = statespace_arrays(model_input, assembled)
    path = Path(path)
    data = mat_bytes(arrays) if path.suffix.lower() == ".mat" else npz_bytes(arrays)
    files.write_bytes_atomic(path, data)


def metadata_path(csv_path):
    """Where CSVW processors look for a CSV's metadata: ``<name>.csv-metadata.json`` beside it."""
    return Path(csv_path).with_name(Path(csv_path).name + "-metadata.json")


def write_bodies(path, bodies, title):
    """``bodies.csv`` (and its CSVW sidecar: column meanings, units, the tensor convention) or ``bodies.md``."""
    table = bodies_table(bodies)
    if Path(path).suffix.lower() == ".csv":
        files.write_text_atomic(path, table.to_csv(index=False))
        files.write_json_atomic(metadata_path(path), csv_metadata(Path(path).name, bodies_columns(), title))
    else:
        files.write_text_atomic(path, bodies_markdown(table, title))


def write_elements(path, model_input, title="Force elements"):
    """``elements.csv`` and its CSVW sidecar."""
    files.write_text_atomic(path, elements_table(model_input).to_csv(index=False))
    files.write_json_atomic(metadata_path(path), csv_metadata(Path(path).name, elements_columns(), title))


def run(model_dir, out_dir, repair_dir=None, frame_path=None, bodies_path=None, extra_inputs=(), title="chain"):
    """Stage 08 from stage 06's folder (and, for a specimen with meshes, stages 03 and 05).

    Parameters
    ----------
    model_dir : path
        Holds ``model_input.json`` and ``model.json``.
    out_dir : path
        The stage folder to write.
    repair_dir, frame_path : path, optional
        Stage 03's folder and stage 05's frame.json: the bones as mesh geoms;
        without them the geoms are the bodies' inertia-equivalent ellipsoids.
    bodies_path : path, optional
        Stage 05's bodies.json, whose SI bodies MuJoCo's are compared with.

    Returns
    -------
    dict
        The contents of ``export.json``.
    """
    model_dir = Path(model_dir)
    input_path, model_path = model_dir / "model_input.json", model_dir / "model.json"
    model_input, assembled = read_model(input_path, model_path)
    inputs = [*extra_inputs, input_path, model_path]
    meshes_model, meshes_from = None, None
    if repair_dir is not None:
        meshes_mm, mesh_paths = bone_meshes_mm(repair_dir)
        origin, rotation = read_frame(frame_path)
        meshes_model = mjcf.bone_meshes_in_model(meshes_mm, origin, rotation)
        meshes_from = export_json.MESHES_FROM
        inputs += [frame_path, *mesh_paths]
    reference = None
    if bodies_path is not None:
        reference = export_json.reference_bodies(files.read_json(bodies_path))
        inputs.append(bodies_path)
    tendons, left_out = mjcf.element_tendons(model_input)
    timestep = export_json.model_timestep(assembled)
    bodies_from = "stage 05 bodies.json" if reference else "the model input's bodies"
    source = f"specimen {title} (stage 06 model_input.json)"
    result = {}

    def write(tmp):
        write_mjcf_files(tmp, "chain.xml", model_input, assembled, title, source, meshes_model, meshes_from)
        write_statespace(tmp / "chain.mat", model_input, assembled)
        write_statespace(tmp / "chain.npz", model_input, assembled)
        write_bodies(tmp / "bodies.csv", model_input["bodies"], f"Bodies of {title}")
        write_bodies(tmp / "bodies.md", model_input["bodies"], f"Bodies of {title}")
        write_elements(tmp / "elements.csv", model_input, f"Force elements of {title}")
        check = mjcf.mujoco_check(tmp / "chain.xml", model_input, assembled, reference)
        mjcf.require_mujoco_agrees(check, files.display_path(out_dir / "chain.xml"))
        result.update(
            export_json.export_document(model_input, assembled, tendons, left_out, timestep, check, bodies_from)
        )
        files.write_json_atomic(tmp / "export.json", result)

    files.write_stage(
        out_dir,
        STAGE,
        inputs,
        {"timestep_pole_product": mjcf.TIMESTEP_POLE_PRODUCT, "geoms": "meshes" if meshes_model else "ellipsoids"},
        write,
    )
    return result


@files.specimen_run  # paths recorded relative to out_root (docs/design.md, "Paths in the outputs")
def run_specimen(specimen, out_root="outputs"):
    """Stage 08 for a specimen: ``outputs/<name>/08_export/`` (meshes from stages 03 and 05 where it has them)."""
    stage_root = Path(out_root) / specimen.name
    model_dir = stage_root / "06_model"
    files.require_stage(model_dir, "model", specimen.root)
    repair_dir = frame_path = bodies_path = None
    if specimen.section("model")["bodies"] == "stage-05":
        for stage, command in (("03_repair", "repair"), ("05_inertia", "inertia")):
            files.require_stage(stage_root / stage, command, specimen.root)
        repair_dir = stage_root / "03_repair"
        frame_path = stage_root / "05_inertia" / "frame.json"
        bodies_path = stage_root / "05_inertia" / "bodies.json"
    return run(model_dir, stage_root / STAGE, repair_dir, frame_path, bodies_path, [specimen.toml_path], specimen.name)
