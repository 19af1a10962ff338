"""Cortical shell and trabecular core of a bone (seed eq. 4.2).

Seed eq. 4.2 sets the cortical thickness ``t = f * cbrt(V)`` (f = 0.10 by
default, mm with mm^3): :func:`cortical_thickness_mm`. The trabecular core is every point of the bone at
least t from its surface; the cortical shell is the bone minus the core.
Both are written as closed meshes, and the two-density mass properties
(cortical 2.8, trabecular 1.5 mg/mm^3 by default, seed Table 4.2) come from
exact polyhedral integrals: the shell's are the bone's less the core's, the
combined body's ``rho_c * shell + rho_t * core``
(:func:`pipeline.mesh.massprops.two_density_record`).

The core (:func:`core_mesh`)
----------------------------
On a grid of spacing h (default t/10):

1. inside/outside of every voxel centre by the exact parity voxelizer
   (:func:`pipeline.mesh.voxels.voxelize`);
2. a cheap bound of the distance d to the surface: the Euclidean distance
   transform from the outside voxels and the voxels nearest to samples of
   the surface (spacing <= h), e: ``e - 1.44 h <= d <= e + 0.87 h``, which
   settles the sign of ``d - t`` away from a band 2.3 h wide;
3. the exact point-to-surface distance (:class:`SurfaceDistance`, libigl's
   AABB tree) where that sign is open,
   then at every other corner of every cell whose corners differ in sign:
   marching cubes reads nothing else, so its surface is the one of a fully
   exact field (``tests/test_layers.py`` checks it). Elsewhere ``+-2h``;
4. marching cubes (scikit-image, Lewiner) of ``d - t`` at 0, vertices
   recomputed in float64 on their grid edges, outward; values kept 1e-3 h
   from 0 so that no two vertices merge in the float32 of an STL file; the
   result is checked (every edge used twice and consistently, no pinched
   vertex, manifold3d NoError) and, should a tie of Lewiner's face test have
   produced duplicate faces, contoured again on a field jittered by 2**-20.

How accurate and how fast this is, against the exact layers of a polyhedron
and other methods, is measured in ``benchmarks/bench_layers.py`` (its
docstring holds the tables): h = t/10 keeps the combined mass and moments
within 2e-4 of converged at about 4 s for a 50k-face bone.

Modules: the exact distance :mod:`pipeline.mesh.distance`, the field
:mod:`pipeline.mesh.distance_field`, the contour :mod:`pipeline.mesh.contour`,
the records :func:`pipeline.mesh.massprops.two_density_record`; the stage
04 file wrapper is :mod:`pipeline.stages.layers`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import manifold, massprops, topology, voxels
from ..core.errors import warn
from ..core.specimen import DEFAULTS, range_violation
from .contour import closed_contour
from .distance import SurfaceDistance
from .distance_field import distance_field

if TYPE_CHECKING:
    import os

    import numpy.typing as npt

_LAYERS = DEFAULTS["layers"]

#: Default voxel edge h = t / VOXELS_PER_THICKNESS (see the module docstring).
VOXELS_PER_THICKNESS = 10

#: Largest grid accepted (voxels): the distance field needs about 18 bytes
#: per voxel at its peak (the int32 feature transform, a few bool grids, the
#: float32 field), 3.6 GB at this size.
MAX_VOXELS = 200_000_000


# --- thickness ---------------------------------------------------------------------


def cortical_thickness_mm(volume_mm3: float, thickness_fraction: float) -> float:
    """Cortical thickness of seed eq. 4.2, ``t = f * cbrt(V)``, in one consistent unit.

    Parameters
    ----------
    volume_mm3 : float
        Bone volume V, mm^3.
    thickness_fraction : float
        f (0.10 for "10 %").

    Returns
    -------
    float
        t in mm. The seed writes the volume in m^3 and the thickness in mm;
        the cube root of m^3 is in m, so taken literally the thickness would
        be 1000 times too small: the one consistent reading, mm with mm^3,
        is used.
    """
    return float(thickness_fraction) * float(np.cbrt(volume_mm3))


# --- the core and the shell -----------------------------------------------------------


def core_mesh(
    vertices_mm: npt.ArrayLike, faces: npt.ArrayLike, thickness_mm: float, voxel_mm: float | None = None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], dict]:
    """Trabecular core: every point of the bone at least t from its surface.

    Parameters
    ----------
    vertices_mm : (m, 3) float
        A closed, outward 2-manifold (stage 03 repair), mm.
    faces : (n, 3) int
    thickness_mm : float
        Cortical thickness t, mm.
    voxel_mm : float, optional
        Grid spacing h, mm; default t / :data:`VOXELS_PER_THICKNESS`.

    Returns
    -------
    core_vertices_mm : (k, 3) float64
        Float32-representable (as the STL stores them).
    core_faces : (l, 3) int64
        Closed, outward (positive volume), 2-manifold, accepted by manifold3d
        (status NoError); possibly several pieces; empty (0 rows) where the
        bone is nowhere thicker than 2t.
    info : dict
        ``voxel_mm``, ``grid_shape``, ``exact_voxels`` (exact distances
        computed in each of the two passes of :func:`distance_field`),
        ``distance_queries``, ``faces``, ``vertices``, ``contour_attempts``,
        ``pieces``, ``volume_mm3``, ``empty``, ``manifold3d_status`` (None
        when empty).

    Raises
    ------
    RuntimeError
        The contour is not a closed 2-manifold (a bug: it should not happen).
    """
    return _core_mesh(vertices_mm, faces, thickness_mm, voxel_mm)


def _core_mesh(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    thickness_mm: float,
    voxel_mm: float | None = None,
    exact: bool = True,
    surface: SurfaceDistance | None = None,
):
    """:func:`core_mesh`, with the exact distances optional (``exact=False``: the comparison of
    ``benchmarks/bench_layers.py``) and a :class:`SurfaceDistance` of the mesh that may be given (``surface``)."""
    t = float(thickness_mm)
    h = t / VOXELS_PER_THICKNESS if voxel_mm is None else float(voxel_mm)
    field, origin, stats = distance_field(vertices_mm, faces, t, h, exact=exact, surface=surface)
    core_vertices, core_faces, attempts = closed_contour(field, origin, h)
    del field
    info = {
        "voxel_mm": h,
        **stats,
        "faces": int(len(core_faces)),
        "vertices": int(len(core_vertices)),
        "contour_attempts": attempts,
    }
    if not len(core_faces):
        return (
            core_vertices,
            core_faces,
            {**info, "pieces": 0, "volume_mm3": 0.0, "empty": True, "manifold3d_status": None},
        )
    pieces, _ = topology.face_components(core_faces, len(core_vertices))
    volume, _, _ = massprops.volume_integrals(core_vertices, core_faces, core_vertices.mean(axis=0))
    return (
        core_vertices,
        core_faces,
        {**info, "pieces": int(pieces), "volume_mm3": float(volume), "empty": False, "manifold3d_status": "NoError"},
    )


#: The grids of :func:`core_integrals` have h = this * cbrt(V) and 2h: stage
#: 04's default grid (t/10 at f = 0.10) whatever the thickness fraction.
CORE_INTEGRALS_VOXEL_FRACTION = 0.01


#: :func:`core_integrals` extrapolates only when the two grids' core volumes
#: differ by less than this fraction (measured: 0.12 % on the OpenEar bones at
#: f = 0.05); farther apart the grids are not in the h^2 regime and the finer
#: one is used alone.
_RICHARDSON_MAX_CHANGE = 0.01


def core_integrals(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    thickness_mm: float,
    origin_mm: npt.ArrayLike,
    voxel_mm: float | None = None,
) -> tuple[float, npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Volume integrals of the trabecular core extrapolated to h -> 0 from the grids h and 2h.

    Stage 05 needs only the integrals of the Table 4.2 cores that stage 04
    did not make (f = 0.05), not their meshes. Their error follows the h^2
    law of the exact band so closely that Richardson's ``(4 X_h - X_2h) / 3``
    removes it: on the OpenEar malleus and incus and their CT-like copies at
    f = 0.05, the fits ``X_0 + c h^2`` through h = t10/10, t10/12, t10/14 and
    t10/20 (t10 the 10 % thickness) leave residuals of at most 5e-6 (relative),
    and against those X_0 the largest relative error of the combined mass and
    principal moments (densities 2.8/1.0, the larger of simulations a and d):

    ===================================  ===========  =========  =========
    5 % core                             time a bone  mass       moments
    ===================================  ===========  =========  =========
    one grid, h = t10/10                 3-4 s        3.0e-4     4.8e-4
    one grid, h = t10/20 (= t5/10)       23-30 s      7.5e-5     1.2e-4
    extrapolated from t10/10 and t10/5   4-5 s        <= 2.7e-5  <= 2.7e-5
    ===================================  ===========  =========  =========

    (t5/10 was stage 05's grid before: 8 times stage 04's voxels, 1.1-1.5 GB
    a bone.) At f = 0.10 the same pair (t/10 and t/5) extrapolates to within
    2e-5 on the OpenEar malleus and incus, where stage 04's single grid at t/10
    is within 2.2e-4 (2.8/1.5) and 3.1e-4 (2.8/1.0).

    Parameters
    ----------
    vertices_mm : (m, 3) float
    faces : (n, 3) int
        A closed, outward 2-manifold (stage 03), mm.
    thickness_mm : float
        Cortical thickness t, mm.
    origin_mm : (3,) float
        Reference point of the integrals.
    voxel_mm : float, optional
        The finer grid's h, mm; default :data:`CORE_INTEGRALS_VOXEL_FRACTION`
        times the cube root of the bone's volume.

    Returns
    -------
    volume : float
        mm^3.
    first : (3,) float
        ``int (x - origin) dV``, mm^4.
    second : (3, 3) float
        ``int (x - origin)(x - origin)^T dV``, mm^5. All zero for an empty
        core; the finer grid's alone when either grid's core is empty or the
        two differ by more than :data:`_RICHARDSON_MAX_CHANGE` in volume.
    """
    vertices_mm = np.asarray(vertices_mm, dtype=np.float64)
    origin_mm = np.asarray(origin_mm, dtype=np.float64)
    if voxel_mm is None:
        volume = massprops.volume_integrals(vertices_mm, faces, vertices_mm.mean(axis=0))[0]
        voxel_mm = CORE_INTEGRALS_VOXEL_FRACTION * float(np.cbrt(abs(volume)))
    empty = (0.0, np.zeros(3), np.zeros((3, 3)))
    surface = SurfaceDistance(vertices_mm, faces)  # one tree for both grids
    integrals = []
    for h in (voxel_mm, 2.0 * voxel_mm):
        core_v, core_f, _ = _core_mesh(vertices_mm, faces, thickness_mm, h, surface=surface)
        integrals.append(massprops.volume_integrals(core_v, core_f, origin_mm) if len(core_f) else empty)
    fine, coarse = integrals
    if not (fine[0] > 0 and coarse[0] > 0 and abs(fine[0] - coarse[0]) < _RICHARDSON_MAX_CHANGE * fine[0]):
        return fine
    return tuple((4.0 * a - b) / 3.0 for a, b in zip(fine, coarse))


def shell_mesh(
    bone_v: npt.ArrayLike, bone_f: npt.ArrayLike, core_v: npt.ArrayLike, core_f: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Cortical shell: the bone minus its core, by a manifold3d boolean difference.

    Parameters
    ----------
    bone_v : (m, 3) float
    bone_f : (n, 3) int
        Closed, outward bone surface, mm.
    core_v : (k, 3) float
    core_f : (l, 3) int
        Its core (:func:`core_mesh`); may be empty.

    Returns
    -------
    shell_vertices_mm : (p, 3) float64
    shell_faces : (q, 3) int64
        Closed (the outer surface and, wound inward, the core's). With an
        empty core, the bone itself (copies).

    Raises
    ------
    manifold.ManifoldRefused
        A ``ValueError``: manifold3d refuses an input or the result.
    """
    bone_v = np.array(bone_v, dtype=np.float64)
    bone_f = np.array(bone_f, dtype=np.int64)
    if len(core_f) == 0:
        return bone_v, bone_f
    bone = manifold.from_mesh(bone_v, bone_f, "bone mesh")
    core = manifold.from_mesh(core_v, core_f, "core mesh")
    return manifold.to_mesh(manifold.difference(bone, core))


# --- the settings --------------------------------------------------------------------


def _number(value: object, name: str):
    """``value`` as a finite float, or a ValueError naming the setting ``name``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if isinstance(value, bool) or not np.isfinite(number):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return number


def check_settings(
    thickness_fraction: float,
    cortical_density_mg_mm3: float,
    trabecular_density_mg_mm3: float,
    voxel_mm: float | None = None,
) -> tuple[float, float, float, float | None]:
    """Validate the layer settings; warn when the core is denser than the shell.

    The intervals are those of ``specimen.toml`` and the command line, from the
    one table :data:`pipeline.core.specimen.RANGES` (``[layers]``).

    Returns
    -------
    tuple
        The four settings as floats (``voxel_mm`` may stay None).

    Raises
    ------
    ValueError
        A thickness fraction outside (0, 0.5) (seed eq. 4.2: t = f cbrt(V)), a
        density outside (0, 30] mg/mm^3, a voxel size that is not positive.
    """
    given = {
        "thickness_fraction": thickness_fraction,
        "cortical_density_mg_mm3": cortical_density_mg_mm3,
        "trabecular_density_mg_mm3": trabecular_density_mg_mm3,
    }
    for name, value in given.items():
        given[name] = _number(value, name)
        violation = range_violation(f"layers.{name}", given[name])
        if violation is not None:
            raise ValueError(f"{name} {violation}, got {value!r}")
    f, rho_c, rho_t = given.values()
    if rho_t > rho_c:
        warn(
            f"trabecular density {rho_t:g} mg/mm^3 is above the cortical {rho_c:g} mg/mm^3 "
            "(porous bone is usually the lighter)"
        )
    if voxel_mm is not None:
        voxel_mm = _number(voxel_mm, "voxel_mm")
        if not voxel_mm > 0:
            raise ValueError(f"voxel size must be positive, got {voxel_mm:g} mm")
    return f, rho_c, rho_t, voxel_mm


def layer_bone(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    thickness_fraction: float = _LAYERS["thickness_fraction"],
    cortical_density_mg_mm3: float = _LAYERS["cortical_density_mg_mm3"],
    trabecular_density_mg_mm3: float = _LAYERS["trabecular_density_mg_mm3"],
    voxel_mm: float | None = None,
    path: os.PathLike | str | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.int64], dict]:
    """Cortical shell, trabecular core and two-density mass properties of one bone.

    Parameters
    ----------
    vertices_mm : (m, 3) float
    faces : (n, 3) int
        A closed 2-manifold (stage 03 repair), mm.
    thickness_fraction : float
        f of seed eq. 4.2, in (0, 0.5).
    cortical_density_mg_mm3, trabecular_density_mg_mm3 : float
        Positive; a trabecular density above the cortical one is warned of.
    voxel_mm : float, optional
        Grid spacing h; default t / :data:`VOXELS_PER_THICKNESS`. Coarser
        than t/10 is warned of.
    path : str, optional
        Named in warnings and errors.

    Returns
    -------
    core_vertices_mm, core_faces, shell_vertices_mm, shell_faces : arrays
        See :func:`core_mesh` and :func:`shell_mesh`.
    report : dict
        ``thickness_fraction``, ``thickness_mm``, ``voxel_mm``,
        ``core_pieces``, ``core_volume_fraction``, ``core_faces``,
        ``shell_faces``, ``cortical``, ``trabecular``, ``combined`` (see
        :func:`pipeline.mesh.massprops.two_density_record`).

    Raises
    ------
    ValueError
        Bad settings, a mesh that is not closed ("run repair first"), a grid
        too large for memory.
    """
    settings = check_settings(thickness_fraction, cortical_density_mg_mm3, trabecular_density_mg_mm3, voxel_mm)
    return layer_bone_checked(vertices_mm, faces, *settings, path=path)


#: Two pieces whose common volume is within this fraction of the smaller one's are disjoint (or nested).
_OVERLAP_RTOL = 1e-6


def _require_disjoint_pieces(vertices_mm: npt.ArrayLike, faces: npt.ArrayLike):
    """Refuse pieces that overlap, or nest wound the same way: the parity voxelizer would take the overlap for a void.

    Disjoint pieces and cavities (a piece inside another, wound the other way,
    as repair leaves them) are read right by the parity of crossings; two
    spheres that overlap are not (issue 21: "no trabecular core" for a bone
    10 t thick). Pairs are tested by manifold3d's intersection volume, where
    their bounding boxes meet.
    """
    n_components, labels = topology.face_components(faces, len(vertices_mm))
    if n_components < 2:
        return
    pieces, boxes = [], []
    for k in range(n_components):
        part = faces[labels == k]
        volume = massprops.volume_integrals(vertices_mm, part, vertices_mm[part[0, 0]])[0]
        part_v, part_f = topology.remove_unused_vertices(vertices_mm, part if volume > 0 else part[:, ::-1])
        boxes.append((part_v.min(axis=0), part_v.max(axis=0)))
        pieces.append((np.sign(volume), abs(volume), manifold.from_mesh(part_v, part_f, f"piece {k}")))
    depth = np.zeros(n_components, dtype=int)  # how many pieces enclose each piece
    for k in range(n_components):
        for j in range(k + 1, n_components):
            if (boxes[k][1] < boxes[j][0]).any() or (boxes[j][1] < boxes[k][0]).any():
                continue
            common = manifold.intersection(pieces[k][2], pieces[j][2]).volume()
            smaller = min(pieces[k][1], pieces[j][1])
            if common <= _OVERLAP_RTOL * smaller:
                continue
            if common < (1 - _OVERLAP_RTOL) * smaller:
                raise ValueError(
                    f"pieces {k} and {j} of the mesh overlap ({common:.4g} mm^3 in common): "
                    "run repair first, which merges them into one solid"
                )
            depth[k if pieces[k][1] < pieces[j][1] else j] += 1
    whole = np.sign(sum(sign * volume for sign, volume, _ in pieces))
    for k in range(n_components):
        if pieces[k][0] * whole != (1 if depth[k] % 2 == 0 else -1):
            raise ValueError(
                f"piece {k} lies inside {depth[k]} other(s) and is wound "
                f"{'outward' if pieces[k][0] * whole > 0 else 'inward'}, which makes it "
                f"{'bone inside bone' if depth[k] % 2 else 'a void outside the bone'}: "
                "run repair first"
            )


def layer_bone_checked(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    f: float,
    rho_c: float,
    rho_t: float,
    voxel_mm: float | None,
    path: os.PathLike | str | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.int64], dict]:
    """:func:`layer_bone` with settings already checked (:func:`check_settings`)."""
    vertices_mm = np.asarray(vertices_mm, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    topology.require_faces_within(faces)
    massprops.require_closed(vertices_mm, faces)
    _require_disjoint_pieces(vertices_mm, faces)
    volume, _, _ = massprops.volume_integrals(vertices_mm, faces, vertices_mm[faces[0, 0]])
    if volume < 0:
        warn("mesh is wound inside-out (negative signed volume); its mirror winding is used", path)
        faces = faces[:, ::-1].copy()
        volume = -volume
    if not volume > 0:
        raise ValueError("mesh encloses no volume")
    t = cortical_thickness_mm(volume, f)
    h = t / VOXELS_PER_THICKNESS if voxel_mm is None else voxel_mm
    if h > t / VOXELS_PER_THICKNESS * (1 + 1e-9):
        warn(
            f"voxel {h:g} mm is coarser than t/{VOXELS_PER_THICKNESS} = {t / VOXELS_PER_THICKNESS:.3g} mm: "
            "the core's errors grow like h^2",
            path,
        )
    count = voxels.grid_voxel_count(vertices_mm, h)
    if count > MAX_VOXELS:
        raise ValueError(
            f"voxel {h:.3g} mm gives a grid of about {count:.3g} voxels "
            f"(more than {MAX_VOXELS:.0e}): choose a larger voxel size or thickness fraction"
        )
    core_v, core_f, info = core_mesh(vertices_mm, faces, t, h)
    try:
        shell_v, shell_f = shell_mesh(vertices_mm, faces, core_v, core_f)
    except manifold.ManifoldRefused as refusal:
        raise ValueError(f"{refusal}: the cortical shell cannot be cut") from None
    record = massprops.two_density_record(vertices_mm, faces, core_v, core_f, t, rho_c, rho_t, path=path)
    report = {
        "thickness_fraction": f,
        "thickness_mm": t,
        "voxel_mm": h,
        "core_pieces": info["pieces"],
        "core_volume_fraction": info["volume_mm3"] / volume,
        "core_faces": int(len(core_f)),
        "shell_faces": int(len(shell_f)),
        "cortical": record["cortical"],
        "trabecular": record["trabecular"],
        "combined": record["combined"],
    }
    if info["empty"]:
        warn(f"no trabecular core: the bone is nowhere thicker than 2t = {2 * t:.3g} mm; all cortical", path)
    return core_v, core_f, shell_v, shell_f, report
