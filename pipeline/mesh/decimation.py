"""Quadric-error decimation to a target face count, and what it did to a bone.

The kernel :func:`decimate` calls fast-simplification (the Garland-Heckbert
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
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import massprops, topology
import fast_simplification

if TYPE_CHECKING:
    import numpy.typing as npt

#: fast-simplification aggressiveness; see the module docstring for the measurements.
AGGRESSIVENESS = 3.0

#: How far the face count may land from the target (fraction).
TOLERANCE = 0.05


def decimate(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    target_faces: int,
    aggressiveness: float = AGGRESSIVENESS,
    tolerance: float = TOLERANCE,
    max_passes: int = 6,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], list[int]]:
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
    vertices_mm = np.asarray(vertices_mm, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    passes = []
    while len(faces) > target_faces * (1 + tolerance) and len(passes) < max_passes:
        before = len(faces)
        vertices_mm, faces = fast_simplification.simplify(
            vertices_mm,
            faces.astype(np.int32),
            target_count=int(target_faces),
            agg=aggressiveness,
            preserve_border=True,
        )
        faces = np.asarray(faces, dtype=np.int64)
        passes.append(len(faces))
        if len(faces) >= before:
            break  # nothing left to collapse without touching the boundary
    vertices_mm, faces = topology.remove_unused_vertices(vertices_mm, faces)
    return vertices_mm, faces, passes


def decimate_report(
    vertices_in: npt.ArrayLike,
    faces_in: npt.ArrayLike,
    vertices_out: npt.ArrayLike,
    faces_out: npt.ArrayLike,
    target_faces: int,
    passes: list[int],
) -> dict:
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
