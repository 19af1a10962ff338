"""``python -m pipeline export KIND --input model_input.json -o FILE``: one export of stage 08 to one file.

The same files as stage 08 (:mod:`pipeline.stages.export`), one kind at a
time, of any model input (stage 06's or the identified one of ``fit/``):
``mjcf`` (the XML and its mesh assets in ``meshes/`` beside it, checked by
MuJoCo before they are moved into place), ``statespace``, ``bodies``,
``elements``.
"""

import os
import shutil
from pathlib import Path

from ..dynamics import mjcf
from ..report import export_json
from ..core import files
from ..core.errors import UserError
from .export import (
    MESH_ASSET_HEADER,
    bone_meshes_mm,
    metadata_path,
    read_frame,
    read_model,
    write_bodies,
    write_elements,
    write_mjcf_files,
    write_statespace,
)


#: The single-file exports of ``python -m pipeline export KIND --input ... -o FILE``: kind -> output suffixes.
FILE_KINDS = {"mjcf": (".xml",), "statespace": (".mat", ".npz"), "bodies": (".csv", ".md"), "elements": (".csv",)}


def export_file(kind, input_path, output, model_path=None, repair_dir=None, frame_path=None, force=False):
    """One export of a model input to one file (``mjcf`` also writes its mesh assets beside it).

    Parameters
    ----------
    kind : {"mjcf", "statespace", "bodies", "elements"}
    input_path : path
        A model input (stage 06's ``model_input.json``, or the identified one of ``fit/``).
    output : path
        The file: ``.xml`` (mjcf), ``.mat`` or ``.npz`` (statespace), ``.csv`` or ``.md`` (bodies),
        ``.csv`` (elements).
    model_path : path, optional
        Its ``model.json``, checked against it (default: ``model.json`` beside the input, if there).
    repair_dir, frame_path : path, optional
        mjcf only: stage 03's folder (or any folder of ``<bone>.stl`` in mesh coordinates, mm) and stage
        05's frame.json; the bones become mesh geoms in ``meshes/`` beside the output. Without them the
        geoms are inertia-equivalent ellipsoids.
    force : bool
        Replace an existing ``output`` the pipeline did not write (:func:`pipeline.core.files.check_output_file`).

    Returns
    -------
    dict
        ``kind``, ``output``, and for mjcf ``mujoco_check`` (as in ``export.json``).
    """
    output, input_path = Path(output), Path(input_path)
    suffixes = FILE_KINDS.get(kind)
    if suffixes is None:
        raise UserError(None, f"unknown export {kind!r}; one of {', '.join(FILE_KINDS)}")
    if output.suffix.lower() not in suffixes:
        raise UserError(
            output,
            f"export {kind} writes a {' or '.join(suffixes)} file, not {output.suffix or 'a file without suffix'}",
        )
    if (repair_dir is None) != (frame_path is None):
        raise UserError(
            repair_dir or frame_path, "--meshes and --frame go together (the bones and stage 05's frame.json)"
        )
    if repair_dir is not None and kind != "mjcf":
        raise UserError(repair_dir, "--meshes and --frame are for export mjcf")
    if model_path is None and (input_path.parent / "model.json").is_file() and input_path.name == "model_input.json":
        model_path = input_path.parent / "model.json"
    files.check_output_file(output, [input_path, model_path, frame_path], force)
    if Path(output).suffix.lower() == ".csv":  # bodies and elements write their CSVW sidecar beside
        files.check_output_file(metadata_path(output), [input_path, model_path, frame_path], force)
    model_input, assembled = read_model(input_path, model_path)
    title = (model_input.get("provenance") or {}).get("specimen") or input_path.stem
    if kind == "statespace":
        write_statespace(output, model_input, assembled)
    elif kind == "bodies":
        write_bodies(output, model_input["bodies"], f"Bodies of {title}")
    elif kind == "elements":
        write_elements(output, model_input, f"Force elements of {title}")
    else:
        return _export_mjcf_file(output, input_path, model_input, assembled, title, repair_dir, frame_path)
    return {"kind": kind, "output": files.display_path(output)}


def _refuse_mesh_targets(output, bones, inputs):
    """Refuse to write ``meshes/<bone>.stl`` beside ``output`` over an input or over a file the pipeline did not write.

    The assets go to ``output.parent / "meshes"``; a target that is one of the
    inputs (``--meshes`` pointing at that very folder), or an existing file
    whose header is not the pipeline's (:data:`MESH_ASSET_HEADER`), is a
    user's mesh: one-line UserError, nothing written.
    """
    folder = Path(output).parent / "meshes"
    sources = {Path(p).resolve() for p in inputs if p is not None}
    for bone in bones:
        target = folder / f"{bone}.stl"
        if target.resolve() in sources:
            raise UserError(
                target,
                "is an input (--meshes): the model-frame mesh assets would overwrite it; give -o in another folder",
            )
        if target.is_symlink() or target.exists():
            if not target.is_file() or target.is_symlink():
                raise UserError(target, "exists and is not a regular file: it is not replaced")
            with open(target, "rb") as handle:
                head = handle.read(len(MESH_ASSET_HEADER))
            if head != MESH_ASSET_HEADER:
                raise UserError(
                    target, "exists and was not written by the pipeline: it is not replaced; give -o in another folder"
                )


def _export_mjcf_file(output, input_path, model_input, assembled, title, repair_dir, frame_path):
    """chain.xml and meshes/ beside it, built in a hidden folder, checked by MuJoCo, then moved into place."""
    meshes_model = meshes_from = None
    if repair_dir is not None:
        meshes_mm, mesh_inputs = bone_meshes_mm(repair_dir)
        _refuse_mesh_targets(output, meshes_mm, [*mesh_inputs, input_path, frame_path])
        meshes_model = mjcf.bone_meshes_in_model(meshes_mm, *read_frame(frame_path))
        meshes_from = f"meshes/<bone>.stl: the bones of {Path(repair_dir).name}/ turned into the model frame by {Path(frame_path).name}"
    output.parent.mkdir(parents=True, exist_ok=True)
    files.clean_debris(output)  # what killed runs of this export left: .chain.xml.tmp-PID of dead processes
    tmp = output.parent / f".{output.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        written = write_mjcf_files(
            tmp, output.name, model_input, assembled, title, f"{title} ({input_path.name})", meshes_model, meshes_from
        )
        check = mjcf.mujoco_check(tmp / output.name, model_input, assembled)
        mjcf.require_mujoco_agrees(check, files.display_path(output))
        for path in written:  # the meshes first, the XML that names them last
            target = output.parent / path.relative_to(tmp)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(path, target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {
        "kind": "mjcf",
        "output": files.display_path(output),
        "meshes": sorted(f"meshes/{bone}.stl" for bone in meshes_model) if meshes_model else [],
        "mujoco_check": export_json.check_document(check),
    }
