"""Stage 02 decimate: quadric-error decimation to a target face count.

Kernel: :func:`decimate` calls fast-simplification (the Garland-Heckbert
quadric decimator that trimesh itself uses) with the boundary kept, so the
holes of a CT segmentation reach stage 03 repair unchanged.

Parameters chosen, and why. Measured on a 2,000,000-face UV sphere
decimated to 50,000 faces (the library default loses 40 % of its volume; docs/design.md, "Measured facts"):

==============  =======  =============
aggressiveness  faces    volume change
==============  =======  =============
7 (default)     63,100   -39.5 %
4               64,074   -0.52 %
3               67,518   -0.11 %
2               84,580   -0.024 %
==============  =======  =============

and on a 1,047,356-face stair-stepped marching-cubes sphere (what a CT
export looks like) to 50,000 faces: aggressiveness 3 lands on 50,000 faces
exactly with a volume change of +5e-5 in one pass (1.8-2.7 s).

The library's default throws away 40 % of a UV sphere's volume; 3 keeps it
to 0.1 %, but may overshoot the face count on meshes of long thin triangles.
:func:`decimate` then runs further passes on its own output, each aimed at
the target, until the count lands within ``tolerance`` (5 %). Such a second
pass costs little (the mesh is a few times smaller) but is where the shape
suffers: on a 636,800-face UV sphere to 20,000 faces the first pass gives
22,770 faces at -0.16 % volume, the second 20,298 faces at -0.70 %. On
stair-stepped CT surfaces the first pass lands on target. A mesh already at
or under the target passes through unchanged.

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

import numpy as np

from ..core import files
from ..mesh import massprops, topology
from ..core.errors import UserError, warn
from ..mesh.stl import load_mesh, write_stl

STAGE = "02_decimate"

#: fast-simplification aggressiveness; see the module docstring for the measurements.
AGGRESSIVENESS = 3.0

#: How far the face count may land from the target (fraction).
TOLERANCE = 0.05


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


def decimate(vertices_mm, faces, target_faces, aggressiveness=AGGRESSIVENESS, tolerance=TOLERANCE, max_passes=6):
    """Quadric decimation to ``target_faces``, boundary edges kept.

    Parameters
    ----------
    vertices_mm : (m, 3) float
    faces : (n, 3) int
    target_faces : int
    aggressiveness : float
        fast-simplification's ``agg``; lower keeps the shape better but
        overshoots the target more, which further passes correct.
    tolerance : float
        Stop when the count is within this fraction above the target.
    max_passes : int

    Returns
    -------
    vertices_mm : (k, 3) float64
    faces : (l, 3) int64
    passes : list of int
        Face count after each pass (empty when the mesh was already small enough).
    """
    import fast_simplification

    vertices_mm = np.asarray(vertices_mm, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    passes = []
    while len(faces) > target_faces * (1 + tolerance) and len(passes) < max_passes:
        before = len(faces)
        vertices_mm, faces = fast_simplification.simplify(
            vertices_mm, faces.astype(np.int32), target_count=int(target_faces),
            agg=aggressiveness, preserve_border=True,
        )
        faces = np.asarray(faces, dtype=np.int64)
        passes.append(len(faces))
        if len(faces) >= before:
            break  # nothing left to collapse without touching the boundary
    vertices_mm, faces = topology.remove_unused_vertices(vertices_mm, faces)
    return vertices_mm, faces, passes


def decimate_report(vertices_in, faces_in, vertices_out, faces_out, target_faces, passes):
    """What decimation did to one bone: counts and relative changes of shape measures."""
    origin = vertices_in.mean(axis=0)
    before = massprops.shape_measures(vertices_in, faces_in, origin)
    after = massprops.shape_measures(vertices_out, faces_out, origin)
    n_in = len(topology.boundary_loops(faces_in, len(vertices_in)))
    n_out = len(topology.boundary_loops(faces_out, len(vertices_out)))
    return {
        "faces_in": int(len(faces_in)),
        "faces_out": int(len(faces_out)),
        "target_faces": int(target_faces),
        "off_target": float(len(faces_out) / target_faces - 1.0),
        "passes": passes,
        "aggressiveness": AGGRESSIVENESS,
        "boundary_loops_in": n_in,
        "boundary_loops_out": n_out,
        "before": before,
        "after": after,
        "relative_change": massprops.relative_change(before, after),
    }


def decimate_bone(vertices_mm, faces, target_faces, path=None):
    """Decimate one bone and report; warns when the count could not reach the target."""
    vertices_out, faces_out, passes = decimate(vertices_mm, faces, target_faces)
    report = decimate_report(vertices_mm, faces, vertices_out, faces_out, target_faces, passes)
    if report["off_target"] > TOLERANCE:
        warn(f"decimation stopped at {len(faces_out)} faces, {report['off_target']:.1%} above the "
             f"target {target_faces} (boundary edges are kept)", path)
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
        reports[bone] = {"source": files.display_path(path), **report}
    document = {"units": "mm", "bones": reports}
    return _write(out_dir, meshes, document, [*extra_inputs, *bone_paths.values()],
                  {"target_faces": target_faces, "ratio": ratio, "aggressiveness": AGGRESSIVENESS,
                   "tolerance": TOLERANCE})


def _write(out_dir, meshes, document, inputs, parameters):
    def write(tmp):
        for bone, (vertices_mm, faces) in meshes.items():
            write_stl(tmp / f"{bone}.stl", vertices_mm, faces)
        files.write_json_atomic(tmp / "report.json", document)

    files.write_stage(out_dir, STAGE, inputs, parameters, write)
    return document


def run_specimen(specimen, out_root="outputs", target_faces=None, ratio=None):
    """Stage 02 for a specimen: the bones of ``01_ingest`` into ``02_decimate``.

    ``target_faces`` or ``ratio`` override ``[decimate] target_faces`` of specimen.toml.
    """
    stage_root = Path(out_root) / specimen.name
    bone_paths = files.stage_bones(stage_root / "01_ingest", "ingest", specimen.root)
    if target_faces is None and ratio is None:
        target_faces = specimen.section("decimate")["target_faces"]
    return run(bone_paths, stage_root / STAGE, target_faces=target_faces, ratio=ratio,
               extra_inputs=[specimen.toml_path])
