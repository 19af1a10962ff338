"""Stage 02 decimate: quadric-error decimation to a target face count.

The kernel and its measured parameters are :mod:`pipeline.mesh.decimation`;
this module reads the bones of stage 01, decimates each
(:func:`decimate_bone`, which warns when the count cannot reach the target)
and writes them.

Cost of the stage beyond the library call (``benchmarks/bench_decimate.py``,
981k-face stair-stepped sphere to 50,000 faces, the bare call 1.8-2.1 s on
an idle machine): reading and merging the STL, the report's shape measures
and boundary loops of the input, then writing. They were 1.6-1.7 times the
bare call; where it went and what was cut: the vertex merge (two hash passes
on complex keys, 0.65 s; now per-coordinate codes packed into one int64 key,
0.4 s), the half-edge keys (a reduction along an axis of length 2, 0.2 s;
now element-wise, 0.02 s), the input's boundary loops (the hash pass of
``EdgeTable``, 0.4 s; now a sort, 0.1 s) and its area (a second gather of
every corner, 0.17 s; now taken in the volume integrals' pass, +0.06 s).
The same numbers as before, bit for bit; the stage now costs 1.3-1.45 times
the bare call.

File wrapper: :func:`run` reads the bones of stage 01 and writes, per bone, the
decimated binary STL and ``report.json`` with faces before and after, passes,
and the change of volume, surface area and principal moments against the
input (for a mesh with holes both are measured with the same reference point;
see :func:`pipeline.mesh.massprops.shape_measures`).
"""

from pathlib import Path


from ..core import arguments, files
from ..mesh.decimation import AGGRESSIVENESS, TOLERANCE, decimate, decimate_report
from ..core.errors import UserError, warn
from ..mesh.stl import load_mesh, write_stl

STAGE = "02_decimate"


def target_from(n_faces, target_faces=None, ratio=None):
    """The face count to aim at, from an absolute target or a ratio (kept fraction).

    Raises
    ------
    UserError
        Both or neither given, a target of zero or below, a ratio outside (0, 1].
    """
    if (target_faces is None) == (ratio is None):
        raise UserError("--target-faces", "give either --target-faces N or --ratio R")
    if target_faces is not None:
        if not int(target_faces) == target_faces or target_faces <= 0:
            raise UserError("--target-faces", f"target face count must be a positive integer, got {target_faces}")
        return int(target_faces)
    if not 0 < ratio <= 1:
        raise UserError("--ratio", f"ratio (fraction of faces kept) must lie in (0, 1], got {ratio}")
    return max(4, int(round(ratio * n_faces)))


def decimate_bone(vertices_mm, faces, target_faces, path=None):
    """Decimate one bone and report; warns when the count could not reach the target."""
    vertices_out, faces_out, passes = decimate(vertices_mm, faces, target_faces)
    report = decimate_report(vertices_mm, faces, vertices_out, faces_out, target_faces, passes)
    if report["off_target"] > TOLERANCE:
        warn(
            f"decimation stopped at {len(faces_out)} faces, {report['off_target']:.1%} above the "
            f"target {target_faces} (boundary edges are kept)",
            path,
        )
    return vertices_out, faces_out, report


def run(bone_paths, out_dir, target_faces=None, ratio=None, extra_inputs=()):
    """Decimate bones (STL in mm) into ``out_dir``, atomically with a manifest.

    Parameters
    ----------
    bone_paths : dict
        Bone name -> STL path (mm).
    out_dir : path
    target_faces, ratio
        See :func:`target_from`; the same for every bone.

    Returns
    -------
    dict
        The report.
    """
    meshes, reports = {}, {}
    for bone, path in bone_paths.items():
        vertices_mm, faces, _ = load_mesh(path, "mm")
        target = target_from(len(faces), target_faces, ratio)
        vertices_out, faces_out, report = decimate_bone(vertices_mm, faces, target, path)
        meshes[bone] = vertices_out, faces_out
        reports[bone] = {"source": files.recorded_path(path), **report}
    document = {"units": "mm", "bones": reports}
    return _write(
        out_dir,
        meshes,
        document,
        [*extra_inputs, *bone_paths.values()],
        {"target_faces": target_faces, "ratio": ratio, "aggressiveness": AGGRESSIVENESS, "tolerance": TOLERANCE},
    )


def _write(out_dir, meshes, document, inputs, parameters):
    def write(tmp):
        for bone, (vertices_mm, faces) in meshes.items():
            write_stl(tmp / f"{bone}.stl", vertices_mm, faces)
        files.write_json_atomic(tmp / "report.json", document)

    files.write_stage(out_dir, STAGE, inputs, parameters, write)
    return document


@files.specimen_run  # paths recorded relative to out_root (docs/design.md, "Paths in the outputs")
def run_specimen(specimen, out_root="outputs", target_faces=None, ratio=None):
    """Stage 02 for a specimen: the bones of ``01_ingest`` into ``02_decimate``.

    ``target_faces`` or ``ratio`` override ``[decimate] target_faces`` of specimen.toml.
    """
    stage_root = Path(out_root) / specimen.name
    bone_paths = files.stage_bones(stage_root / "01_ingest", "ingest", specimen.root)
    if target_faces is None and ratio is None:
        target_faces = specimen.section("decimate")["target_faces"]
    return run(
        bone_paths, stage_root / STAGE, target_faces=target_faces, ratio=ratio, extra_inputs=[specimen.toml_path]
    )


def add_arguments(parser):
    """The arguments of ``python -m pipeline decimate`` (:func:`pipeline.cli.build_parser` assembles the commands)."""
    arguments.stage_io(parser, "STL files in mm (bone name = file name without .stl)")
    parser.add_argument("--target-faces", type=int, help="faces per bone (specimen default: specimen.toml, 50000)")
    parser.add_argument("--ratio", type=float, help="fraction of the faces to keep, instead of --target-faces")
