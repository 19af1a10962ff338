"""Exact mass properties of a closed triangle mesh of uniform density.

Each face (a, b, c), taken with a reference point o, spans the signed
tetrahedron (o, a, b, c) with ``det = a . (b x c)`` (coordinates relative to
o). Summing over the faces of a closed, consistently wound surface gives the
solid's integrals exactly (divergence theorem; Tonon 2004, Eberly 2002):

    volume          V = sum det / 6
    first moment    S = sum det (a + b + c) / 24
    second moment   J = sum det (a a^T + b b^T + c c^T + s s^T) / 120,  s = a + b + c

with ``J = int r r^T dV``. The inertia tensor about the centre of mass c is
``I = rho (tr(J_c) 1 - J_c)`` with ``J_c = J - V d d^T``, ``d = S / V``.
The reference point is the mean vertex, so that the parallel-axis shift
subtracts numbers of the size of the body, not of its distance from the
origin of the file's coordinates.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core.errors import warn
from ..core import rigidbody
from ..core.rigidbody import inertia_from_second_moment
from . import topology, triangles, winding

if TYPE_CHECKING:
    import os

    import numpy.typing as npt

_CHUNK_FACES = 1 << 20


def volume_integrals(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, origin: npt.ArrayLike
) -> tuple[float, npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Volume, first and second moments of the solid bounded by a closed mesh.

    Parameters
    ----------
    vertices : (m, 3) float
        Coordinates, any length unit L.
    faces : (n, 3) int
        Counter-clockwise seen from outside for a positive volume.
    origin : (3,) float
        Reference point o.

    Returns
    -------
    volume : float
        L^3, signed (negative for an inside-out mesh).
    first_moment : (3,) float
        ``int (r - o) dV``, L^4.
    second_moment : (3, 3) float
        ``int (r - o)(r - o)^T dV``, L^5.
    """
    return _integrals(vertices, faces, origin)[:3]


def _integrals(vertices: npt.ArrayLike, faces: npt.ArrayLike, origin: npt.ArrayLike, with_area: bool = False):
    """:func:`volume_integrals` and, with ``with_area``, the surface area (else None) from one gather of the corners.

    The area is that of :func:`surface_area`, the same numbers: the corners
    are gathered unshifted, their cross products taken, and only then moved
    to ``origin`` for the integrals (the same subtraction as shifting the
    vertices first). Together they cost 0.27 s on 1M faces against 0.39 s
    apart.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if not with_area:
        vertices = vertices - origin
    volume6, first24, second120, area = 0.0, np.zeros(3), np.zeros((3, 3)), 0.0
    for start in range(0, len(faces), _CHUNK_FACES):
        if with_area:
            corners = vertices[faces[start : start + _CHUNK_FACES]]
            area += triangles.area(corners, sum=True)
            a, b, c = (corners[:, k] - origin for k in range(3))
        else:
            a, b, c = (vertices[faces[start : start + _CHUNK_FACES, k]] for k in range(3))
        det = np.einsum("ij,ij->i", a, np.cross(b, c))
        s = a + b + c
        volume6 += det.sum()
        first24 += det @ s
        weight = det[:, None]
        second120 += (a * weight).T @ a + (b * weight).T @ b + (c * weight).T @ c + (s * weight).T @ s
    return volume6 / 6.0, first24 / 24.0, second120 / 120.0, (area if with_area else None)


def principal_axes(inertia: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Principal moments (ascending) and axes of a symmetric tensor.

    Returns
    -------
    moments : (3,) float
    axes : (3, 3) float
        ``axes[k]`` is the unit axis of ``moments[k]``; each axis has its
        largest component positive and the third is ``axes[0] x axes[1]``, so
        the frame is right-handed and the result deterministic.
    """
    moments, vectors = np.linalg.eigh(0.5 * (inertia + np.transpose(inertia)))
    axes = vectors.T.copy()
    for k in range(2):
        if axes[k, np.argmax(np.abs(axes[k]))] < 0:
            axes[k] = -axes[k]
    axes[2] = np.cross(axes[0], axes[1])
    return moments, axes


def require_closed(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> None:
    """Raise a ``ValueError`` unless the mesh bounds a solid (no holes, 2-manifold)."""
    n = len(vertices)
    table = topology.EdgeTable(faces, n)
    open_edges = int((table.uses == 1).sum())
    if open_edges:
        loops = len(topology.boundary_loops(faces, n, table))
        raise ValueError(f"mesh is not closed ({open_edges} boundary edges in {loops} holes): run repair first")
    bad = len(topology.nonmanifold_edges(faces, n, table))
    if bad:
        raise ValueError(f"mesh is not a 2-manifold ({bad} edges shared by more than two faces): run repair first")
    flipped = topology.misoriented_edges(faces, n, table)
    if flipped:
        raise ValueError(f"mesh winding is inconsistent ({flipped} edges): run repair first")


def mass_properties(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    density_mg_mm3: float = 1.0,
    path: os.PathLike | str | None = None,
    check_closed: bool = True,
) -> dict:
    """Mass-properties record of a homogeneous closed mesh (docs/design.md).

    Parameters
    ----------
    vertices_mm : (m, 3) float
        Coordinates in mm.
    faces : (n, 3) int
    density_mg_mm3 : float
        Density in mg/mm^3 (= g/cm^3).
    path : str, optional
        Named in warnings.
    check_closed : bool
        Verify first that the mesh is closed, 2-manifold and consistently wound.

    Returns
    -------
    dict
        ``volume_mm3``, ``mass_mg``, ``center_of_mass_mm`` (3),
        ``inertia_mg_mm2`` (3x3, about the centre of mass, mesh axes),
        ``principal_moments_mg_mm2`` (ascending), ``principal_axes``
        (3 unit vectors in the same order), ``density_mg_mm3``.
        An inside-out mesh gives the same positive record and a warning.
    """
    if not density_mg_mm3 > 0:
        raise ValueError(f"density must be positive, got {density_mg_mm3} mg/mm^3")
    vertices_mm = np.asarray(vertices_mm, dtype=np.float64)
    if check_closed:
        require_closed(vertices_mm, faces)
    origin = vertices_mm[topology.used_vertices(faces, len(vertices_mm))].mean(axis=0)
    volume, first, second = volume_integrals(vertices_mm, faces, origin)
    sign = 1.0
    if volume < 0:
        warn("mesh is wound inside-out (negative signed volume); its mirror winding is used", path)
        volume, first, second, sign = -volume, -first, -second, -1.0
    _warn_opposite_components(vertices_mm, faces, origin, sign, path, refuse=check_closed)
    if not volume > 0:
        raise ValueError("mesh encloses no volume")
    return record_from_integrals((volume, first, second), origin, density_mg_mm3, vertices_mm)


def closed_mass_properties(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    density_mg_mm3: float,
    closed: bool,
    path: os.PathLike | str | None = None,
) -> dict | None:
    """:func:`mass_properties` of a mesh known to be closed (unchecked), None for one that is not (stage 01)."""
    return mass_properties(vertices_mm, faces, density_mg_mm3, path=path, check_closed=False) if closed else None


def _warn_opposite_components(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    origin: npt.ArrayLike,
    sign: float,
    path: os.PathLike | str | None,
    refuse: bool = False,
):
    """Tell a cavity from a piece whose volume would be wrong, by the winding number.

    A piece inside an odd number of others (:func:`pipeline.mesh.winding.enclosing_components`) wound
    opposite to the whole mesh is a cavity and passes without a word. Two cases give a wrong volume, and
    are refused (``refuse``) or warned of: a separate piece wound inside out (subtracted), and a piece
    inside another wound the same way, as bone (counted twice).
    """
    n_components, labels = topology.face_components(faces, len(vertices_mm))
    if n_components < 2:
        return
    faces = np.asarray(faces)
    boxes = winding.component_boxes(vertices_mm, faces, labels)
    for k in range(n_components):
        part = faces[labels == k]
        volume = volume_integrals(vertices_mm, part, origin)[0] * sign
        nested = len(winding.enclosing_components(vertices_mm, faces, labels, k, boxes=boxes)) % 2 == 1
        if (volume < 0) == nested:
            continue
        point = np.asarray(vertices_mm)[part[0, 0]].round(4).tolist()
        what = (
            f"is a separate piece wound inside out: its {-volume:.4g} mm^3 would be subtracted"
            if volume < 0
            else f"lies inside another piece and is wound the same way: its {volume:.4g} mm^3 would be counted twice"
        )
        message = f"component {k} ({len(part)} faces, near {point} mm) {what}; run repair, which makes one solid"
        if refuse:
            raise ValueError(message)
        warn(message, path)


def extent_from(vertices_mm: npt.ArrayLike, center_mm: npt.ArrayLike) -> float:
    """Largest distance (mm) from the centre of mass to a vertex: an upper bound of any radius of gyration."""
    return float(np.linalg.norm(np.asarray(vertices_mm) - center_mm, axis=1).max())


def record_from_moments(
    volume_mm3: float,
    mass_mg: float,
    center_of_mass_mm: npt.ArrayLike,
    second_moment_mg_mm2: npt.ArrayLike,
    density_mg_mm3: float | dict,
    extent_mm: float | None = None,
) -> dict:
    """Build the mass-properties record from the central second-moment tensor of the mass.

    Parameters
    ----------
    volume_mm3 : float
    mass_mg : float
    center_of_mass_mm : (3,) float
    second_moment_mg_mm2 : (3, 3) float
        ``int (r - c)(r - c)^T dm`` about the centre of mass.
    density_mg_mm3 : float or dict
        A number, or a dict of named densities for a layered body.
    extent_mm : float, optional
        Size bound for the radius-of-gyration test.
    """
    mass_mg = float(mass_mg)
    inertia = inertia_from_second_moment(second_moment_mg_mm2)
    inertia = 0.5 * (inertia + inertia.T)
    rigidbody.require_valid(inertia, mass=mass_mg, extent=extent_mm, what="computed inertia tensor")
    moments, axes = principal_axes(inertia)
    return {
        "volume_mm3": float(volume_mm3),
        "mass_mg": mass_mg,
        "center_of_mass_mm": np.asarray(center_of_mass_mm, dtype=float).tolist(),
        "inertia_mg_mm2": inertia.tolist(),
        "principal_moments_mg_mm2": moments.tolist(),
        "principal_axes": axes.tolist(),
        "density_mg_mm3": density_mg_mm3,
    }


def record_from_integrals(
    integrals: tuple,
    origin_mm: npt.ArrayLike,
    density_mg_mm3: float | dict,
    vertices_mm: npt.ArrayLike,
    volume_mm3: float | None = None,
) -> dict:
    """Mass-properties record of a solid from its integrals about a reference point.

    The one path from integrals to a record: the centre of mass, the shift of
    the second moment to it (parallel axes) and :func:`record_from_moments`.

    Parameters
    ----------
    integrals : tuple
        ``(zeroth, first, second)``: a float, (3,) and (3, 3) float, about
        ``origin_mm``. With one density (a number), the volume integrals of
        :func:`volume_integrals` (mm^3, mm^4, mm^5), weighted by the density
        here. With named densities (a dict: a layered body), the mass
        integrals ``int dm``, ``int (r - o) dm``, ``int (r - o)(r - o)^T dm``
        (mg, mg*mm, mg*mm^2).
    origin_mm : (3,) float
        The reference point o, mm.
    density_mg_mm3 : float or dict
        mg/mm^3; a dict names the densities of a layered body.
    vertices_mm : (m, 3) float
        The surface, mm: its farthest vertex from the centre of mass bounds
        the radius-of-gyration test (:func:`extent_from`).
    volume_mm3 : float, optional
        The solid's volume, needed with named densities.

    Returns
    -------
    dict
        The record of :func:`record_from_moments`.
    """
    zeroth, first, second = integrals
    offset = first / zeroth
    center = origin_mm + offset
    central = second - zeroth * np.outer(offset, offset)
    if isinstance(density_mg_mm3, dict):
        volume, mass = volume_mm3, zeroth
    else:
        volume, mass, central = zeroth, density_mg_mm3 * zeroth, density_mg_mm3 * central
    return record_from_moments(
        volume, mass, center, central, density_mg_mm3, extent_mm=extent_from(vertices_mm, center)
    )


def two_density_integrals(
    bone: tuple, core: tuple, cortical_density: float | npt.ArrayLike, trabecular_density: float | npt.ArrayLike
) -> tuple:
    """Volume integrals of a bone of two densities: ``rho_c (bone - core) + rho_t core``.

    The one place the two densities are combined (stage 04's records, Table
    4.2's simulations, the uncertainty stage's batched bodies): mass, first
    and second moments are linear in the densities once shell and core are
    split, written as ``rho_c bone - (rho_c - rho_t) core``.

    Parameters
    ----------
    bone, core : tuple of (volume, first, second)
        :func:`volume_integrals` of the whole bone and of its core about one
        point (mm^3, mm^4, mm^5), or stacks of them with leading sample axes.
    cortical_density, trabecular_density : float or array
        rho_c, rho_t (mg/mm^3), broadcast against each integral.

    Returns
    -------
    tuple of (mass, first, second)
        mg, mg*mm, mg*mm^2.
    """
    return tuple(
        cortical_density * whole - (cortical_density - trabecular_density) * part for whole, part in zip(bone, core)
    )


def two_density_record(
    bone_v: npt.ArrayLike,
    bone_f: npt.ArrayLike,
    core_v: npt.ArrayLike,
    core_f: npt.ArrayLike,
    thickness_mm: float,
    cortical_density_mg_mm3: float,
    trabecular_density_mg_mm3: float,
    path: os.PathLike | str | None = None,
) -> dict:
    """Mass properties of a bone made of a cortical shell and a trabecular core.

    The integrals are linear in the solid: the shell's are the bone's less the
    core's (exact, since the core lies inside the bone), and the two-density
    body's are ``rho_c * shell + rho_t * core``. All are taken about one
    reference point (the bone's mean vertex) before the shift to each centre
    of mass.

    Parameters
    ----------
    bone_v : (m, 3) float
    bone_f : (n, 3) int
        Closed bone surface, mm.
    core_v : (k, 3) float
    core_f : (l, 3) int
        Closed, outward core surface inside it (may be empty), mm.
    thickness_mm : float
    cortical_density_mg_mm3, trabecular_density_mg_mm3 : float
        rho_c, rho_t, mg/mm^3.
    path : str, optional
        Named in warnings.

    Returns
    -------
    dict
        ``thickness_mm``; ``cortical`` (the shell at rho_c), ``trabecular``
        (the core at rho_t, None when the core is empty) and ``combined``
        (the whole bone, density ``{"cortical": rho_c, "trabecular": rho_t}``,
        also with ``thickness_mm``): mass-properties records of
        :func:`record_from_moments`, inertia about each
        one's centre of mass in the mesh axes, mg*mm^2. With an empty core
        the combined record has the cortical one's numbers.
    """
    rho_c, rho_t = float(cortical_density_mg_mm3), float(trabecular_density_mg_mm3)
    bone_v = np.asarray(bone_v, dtype=np.float64)
    origin = bone_v[topology.used_vertices(bone_f, len(bone_v))].mean(axis=0)
    bone = volume_integrals(bone_v, bone_f, origin)
    if bone[0] < 0:
        warn("mesh is wound inside-out (negative signed volume); its mirror winding is used", path)
        bone = tuple(-x for x in bone)
    if not bone[0] > 0:
        raise ValueError("mesh encloses no volume")
    density = {"cortical": rho_c, "trabecular": rho_t}
    if len(core_f) == 0:
        cortical = record_from_integrals(bone, origin, rho_c, bone_v)
        combined = {**cortical, "density_mg_mm3": density, "thickness_mm": float(thickness_mm)}
        return {"thickness_mm": float(thickness_mm), "cortical": cortical, "trabecular": None, "combined": combined}
    core_v = np.asarray(core_v, dtype=np.float64)
    core = volume_integrals(core_v, core_f, origin)
    if not 0 < core[0] < bone[0]:
        raise RuntimeError(f"core volume {core[0]:.6g} mm^3 is not inside the bone's {bone[0]:.6g} mm^3")
    shell = tuple(b - c for b, c in zip(bone, core))
    cortical = record_from_integrals(shell, origin, rho_c, bone_v)
    trabecular = record_from_integrals(core, origin, rho_t, core_v)
    combined = record_from_integrals(
        two_density_integrals(bone, core, rho_c, rho_t), origin, density, bone_v, volume_mm3=bone[0]
    )
    combined["thickness_mm"] = float(thickness_mm)
    return {"thickness_mm": float(thickness_mm), "cortical": cortical, "trabecular": trabecular, "combined": combined}


def surface_area(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> float:
    """Total area of the faces (L^2)."""
    return triangles.area(np.asarray(vertices, dtype=np.float64)[np.asarray(faces)], sum=True)


def shape_measures(vertices_mm: npt.ArrayLike, faces: npt.ArrayLike, origin_mm: npt.ArrayLike) -> dict:
    """Volume, area and unit-density principal moments, also of a mesh with holes.

    For an open mesh the divergence-theorem integrals depend on the reference
    point (each hole is closed by the cone from it), so two versions of one
    mesh, before and after a stage, are compared with the same ``origin_mm``;
    for a closed mesh the numbers are exact and independent of it.

    Returns
    -------
    dict
        ``volume_mm3``, ``area_mm2``, ``principal_moments_mm5`` (ascending;
        the inertia of the solid at density 1, mg*mm^2 per mg/mm^3).
    """
    volume, first, second, area = _integrals(vertices_mm, faces, origin_mm, with_area=True)
    sign = 1.0 if volume >= 0 else -1.0
    volume, first, second = sign * volume, sign * first, sign * second
    central = second - np.outer(first, first) / volume if volume > 0 else second
    moments = np.linalg.eigvalsh(inertia_from_second_moment(central))
    return {
        "volume_mm3": float(volume),
        "area_mm2": area,
        "principal_moments_mm5": moments.tolist(),
    }


def relative_change(before: dict, after: dict) -> dict:
    """Relative change (after / before - 1) of the numbers of two :func:`shape_measures`."""
    change = {}
    for key, value in before.items():
        value, later = np.asarray(value, dtype=float), np.asarray(after[key], dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = later / value - 1.0
        # A measure that was 0 (a flat mesh has no volume) has no relative change: null, not NaN.
        change[key] = (
            (None if not np.isfinite(ratio) else float(ratio))
            if ratio.ndim == 0
            else [None if not np.isfinite(r) else float(r) for r in ratio]
        )
    return change
