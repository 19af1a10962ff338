"""A CT-like surface of a closed bone mesh: voxelize, marching cubes, damage.

The OpenEar meshes of ``raw_ct/openear-alpha/`` are smooth, decimated,
closed surfaces. What a micro-CT segmentation exported from 3D Slicer looks
like is different, and the later stages (repair, decimation, mass
properties) must cope with it: a stair-stepped marching-cubes surface of a
binary mask with hundreds of thousands of triangles, holes where thin bone
fell below the threshold, and tiny detached islands of noise. This module
makes such a surface, deterministically, from a closed source mesh:

1. :func:`voxelize` samples the solid at the voxel centres of a regular
   grid with an exact parity (ray-crossing) test, column by column; the
   volume of the mask (count times ``h**3``) is an unbiased estimate of the
   solid's.
2. :func:`make_well_composed` adds the few voxels that remove diagonal-only
   contacts from the mask, so that
3. :func:`surface_from_voxels` (marching cubes at level 0.5, no smoothing)
   gives a closed, consistently and outwardly wound 2-manifold.
4. :func:`punch_holes` removes round and ragged patches on the distal
   manubrium (the thin end of the malleus), one boundary loop per hole.
5. :func:`add_fragments` appends a few closed voxel blobs near the bone.

Steps 1 to 3 are the shared voxel kernels of :mod:`pipeline.mesh.voxels`,
run together by :func:`bone_surface`. The file wrapper that does all of it
for every bone of a specimen is :mod:`pipeline.stages.sample_ct`.
Units are mm throughout; ``h`` is the voxel edge.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from . import massprops, topology, triangles, winding
from .voxels import GRID_OFFSET, make_well_composed, surface_from_voxels, voxelize

if TYPE_CHECKING:
    import numpy.typing as npt
    from collections.abc import Callable, Iterable


# --- mesh helpers -------------------------------------------------------------------


def face_geometry(
    vertices: npt.ArrayLike, faces: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Centroids (n, 3), unit normals (n, 3) and areas (n,) of the faces."""
    tri = np.asarray(vertices, dtype=np.float64)[faces]
    crosses = triangles.cross(tri)
    return triangles.centroid(tri), triangles.normals(crosses=crosses), triangles.area(crosses=crosses)


def long_axis(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> dict:
    """Long axis of a bone and which end of it is the thinner.

    The axis is the first principal direction of the surface (face centroids
    weighted by area). Along it the bone is cut in thirds; the end third whose
    surface lies closer to the axis (smaller RMS distance) is the thinner end:
    for a malleus the manubrium, the handle, against the head.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (n, 3) int

    Returns
    -------
    dict
        ``center_mm`` (3), ``axis`` (3, unit, pointing from the thick to the
        thin end), ``length_mm``, ``start_mm`` (axial coordinate of the thick
        end, from the centre), ``rms_radius_mm`` (thick third, thin third).
    """
    centroids, _, areas = face_geometry(vertices, faces)
    weight = areas / areas.sum()
    center = weight @ centroids
    offset = centroids - center
    _, vectors = np.linalg.eigh((offset * weight[:, None]).T @ offset)
    axis = vectors[:, -1]
    axial = offset @ axis
    radial = np.linalg.norm(offset - np.outer(axial, axis), axis=1)
    low, high = axial.min(), axial.max()
    third = (high - low) / 3
    rms = [
        np.sqrt(np.average(radial[sel] ** 2, weights=areas[sel])) for sel in (axial < low + third, axial > high - third)
    ]
    if rms[0] < rms[1]:
        axis, low, high, rms = -axis, -high, -low, rms[::-1]
    return {
        "center_mm": center,
        "axis": axis,
        "length_mm": float(high - low),
        "start_mm": float(low),
        "rms_radius_mm": [float(r) for r in rms],
    }


# --- 1-3. the bone's surface --------------------------------------------------------


def bone_surface(
    vertices_mm: npt.ArrayLike, faces: npt.ArrayLike, voxel_mm: float
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], dict]:
    """Voxelize a closed bone and surface it by marching cubes.

    Returns
    -------
    vertices_mm : (m, 3) float64
    faces : (n, 3) int64
    record : dict
        ``grid_shape``, ``origin_mm``, ``voxels`` (inside, after
        :func:`make_well_composed`), ``voxels_added_well_composed``,
        ``voxel_volume_mm3`` (voxels times h**3), ``surface_volume_mm3``,
        ``surface_faces``, ``surface_vertices``.
    """
    occupancy, origin = voxelize(vertices_mm, faces, voxel_mm)
    mask, added = make_well_composed(occupancy)
    del occupancy
    surface_vertices, surface_faces = surface_from_voxels(mask, origin, voxel_mm)
    volume, _, _ = massprops.volume_integrals(surface_vertices, surface_faces, surface_vertices.mean(axis=0))
    record = {
        "grid_shape": list(mask.shape),
        "origin_mm": origin.tolist(),
        "voxels": int(mask.sum()),
        "voxels_added_well_composed": int(added),
        "voxel_volume_mm3": float(mask.sum() * voxel_mm**3),
        "surface_volume_mm3": float(volume),
        "surface_faces": int(len(surface_faces)),
        "surface_vertices": int(len(surface_vertices)),
    }
    return surface_vertices, surface_faces, record


# --- 4. holes -----------------------------------------------------------------------


class _Surface:
    """Per-face geometry and adjacency of a mesh, shared by the hole and fragment searches."""

    def __init__(self, vertices: npt.ArrayLike, faces: npt.ArrayLike) -> None:
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.centroids, self.normals, self.areas = face_geometry(self.vertices, self.faces)
        self.tree = cKDTree(self.centroids)
        lengths = np.linalg.norm(self.vertices[self.faces] - self.vertices[np.roll(self.faces, 1, axis=1)], axis=2)
        #: Median edge length, mm: the unit of the gaps between holes.
        self.edge = float(np.median(lengths))

    @property
    def adjacency(self):
        if not hasattr(self, "_adjacency"):
            self._adjacency = topology.face_adjacency(self.faces, len(self.vertices))
        return self._adjacency

    def near(self, center: npt.ArrayLike, radius: float):
        """Sorted indices of the faces whose centroids lie within ``radius`` of ``center``."""
        return np.sort(np.asarray(self.tree.query_ball_point(center, radius), dtype=np.int64))

    def mean_normal(self, center: npt.ArrayLike, radius: float):
        """Unit area-weighted mean normal of the faces near ``center``."""
        near = self.near(center, radius)
        total = self.areas[near] @ self.normals[near]
        return total / np.linalg.norm(total)


def punch_holes(
    vertices: npt.ArrayLike,
    faces: npt.ArrayLike,
    rng: np.random.Generator,
    n_round: int = 7,
    round_diameter_mm: tuple[float, float] = (0.05, 0.3),
    ragged_diameter_mm: tuple[float, float] = (0.3, 0.5),
    region: tuple[float, float] = (0.75, 0.95),
    ragged_amplitude: float = 0.3,
    gap_edges: float = 5.0,
    max_tries: int = 400,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], list[dict]]:
    """Punch round holes and one ragged hole into the distal manubrium of a malleus.

    A hole is a connected patch of faces removed around a centre face: the
    faces reachable from it through shared edges whose centroids lie within
    the hole's radius of the centre and whose normals face the same side as
    the centre's neighbourhood (so that a hole wider than the handle is thick
    never reaches its far side). The patch is then completed to a
    topological disk (faces it encloses, and the faces around a vertex where
    the rim would touch itself, are removed too), so each hole leaves exactly
    one simple boundary loop. Vertices of different holes keep ``gap_edges``
    median edge lengths apart, so neither holes nor rims touch. Centres are
    drawn (area-weighted) among the faces whose position along the long axis
    (0 at the thick end, 1 at the thin end, see :func:`long_axis`) lies in
    ``region``: for a malleus the distal manubrium.

    Parameters
    ----------
    vertices : (m, 3) float
        A closed, consistently wound surface (a marching-cubes surface), mm.
    faces : (n, 3) int
    rng : numpy.random.Generator
    n_round : int
        Round holes, diameters uniform in ``round_diameter_mm``.
    round_diameter_mm, ragged_diameter_mm : (float, float)
        Diameter ranges, mm. The ragged hole's radius is ``d/2 * (1 + a g)``
        with ``d`` its mean diameter, ``a = ragged_amplitude`` and ``g`` a
        random smooth function of the angle about the centre (harmonics 2 to
        6, scaled to a largest magnitude of 1).
    region : (float, float)
        Range of axial positions for the centres.
    gap_edges : float
        Least distance between vertices of two holes, in median edge lengths.
    max_tries : int
        Centres drawn per hole before giving up.

    Returns
    -------
    vertices : (m, 3) float64
        Unchanged (vertices of removed faces stay, unused, so that indices
        keep their meaning).
    faces : (n - removed, 3) int64
        The remaining faces, in their original order.
    holes : list of dict
        Per hole, the ragged one first: ``kind`` ('round' or 'ragged'),
        ``center_mm`` (centroid of the centre face), ``diameter_mm`` (asked;
        the mean for the ragged hole), ``radius_range_mm``,
        ``measured_diameter_mm`` (diameter of the circle with the area of the
        removed patch projected on the plane of the hole),
        ``axial_position``, ``faces_removed``, ``boundary_loop_length``
        (edges of its boundary loop).

    Raises
    ------
    ValueError
        A hole found no room in ``max_tries`` tries (too many or too large).
    """
    surface = _Surface(vertices, faces)
    frame = long_axis(surface.vertices, surface.faces)
    position = ((surface.centroids - frame["center_mm"]) @ frame["axis"] - frame["start_mm"]) / frame["length_mm"]
    candidates = np.flatnonzero((position >= region[0]) & (position <= region[1]))
    if len(candidates) == 0:
        raise ValueError(f"no faces at axial positions {region[0]} to {region[1]}")
    probability = surface.areas[candidates] / surface.areas[candidates].sum()

    # Largest first: the ragged hole needs the most room.
    plans = [("ragged", float(rng.uniform(*ragged_diameter_mm)))]
    plans += [("round", float(d)) for d in np.sort(rng.uniform(*round_diameter_mm, size=n_round))[::-1]]
    removed = np.zeros(len(surface.faces), dtype=bool)
    taken = np.zeros((0, 3))
    holes = []
    for kind, diameter in plans:
        radius = diameter / 2
        if kind == "ragged":
            outline, values = _ragged_outline(rng)
            radii = radius * (1 + ragged_amplitude * values)
            radius_at = lambda theta, r=radius, g=outline: r * (1 + ragged_amplitude * g(theta))
        else:
            radii, radius_at = np.array([radius]), None
        for _ in range(max_tries):
            center_face = int(rng.choice(candidates, p=probability))
            hole = _carve(surface, center_face, float(radii.max()), radius_at)
            if hole is None:
                continue
            patch, rim, normal = hole
            points = surface.vertices[np.unique(surface.faces[patch])]
            if len(taken) and _distance_to(taken, points).min() < gap_edges * surface.edge:
                continue
            break
        else:
            raise ValueError(f"found no room for a {kind} hole of {diameter:.3f} mm in {max_tries} tries")
        removed[patch] = True
        taken = np.concatenate([taken, points])
        projected = float(np.abs(surface.normals[patch] @ normal) @ surface.areas[patch])
        holes.append(
            {
                "kind": kind,
                "center_mm": surface.centroids[center_face].tolist(),
                "diameter_mm": diameter,
                "radius_range_mm": [float(radii.min()), float(radii.max())],
                "measured_diameter_mm": float(2 * np.sqrt(projected / np.pi)),
                "axial_position": float(position[center_face]),
                "faces_removed": int(len(patch)),
                "boundary_loop_length": int(rim),
            }
        )
    return surface.vertices, surface.faces[~removed], holes


def _distance_to(points: npt.ArrayLike, queries: npt.ArrayLike):
    """Distance (k,) from each query point to the nearest of ``points``."""
    distance, _ = cKDTree(points).query(queries)
    return distance


def _ragged_outline(rng: np.random.Generator, harmonics: Iterable[int] = range(2, 7), samples: int = 720):
    """A random smooth periodic function g of the angle, scaled to max |g| = 1.

    Harmonic k has normal random coefficients divided by k (a smooth
    outline); the first harmonic, which would only move the centre, is left
    out.

    Returns
    -------
    g : callable
        ``g(theta)`` for an array of angles (radians).
    values : (samples,) float
        ``g`` on a regular grid of angles.
    """
    k = np.asarray(list(harmonics), dtype=np.float64)
    cos_part, sin_part = rng.normal(size=(2, len(k))) / k

    def raw(theta: npt.ArrayLike):
        angle = np.multiply.outer(np.asarray(theta, dtype=np.float64), k)
        return np.cos(angle) @ cos_part + np.sin(angle) @ sin_part

    grid = raw(np.linspace(0.0, 2 * np.pi, samples, endpoint=False))
    scale = np.abs(grid).max()
    return (lambda theta: raw(theta) / scale), grid / scale


def _carve(
    surface: _Surface,
    center_face: int,
    reach: float,
    radius_at: Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]] | None = None,
):
    """The faces of one hole around ``center_face``, completed to a disk, or None.

    Parameters
    ----------
    surface : _Surface
    center_face : int
    reach : float
        Largest radius of the hole, mm.
    radius_at : callable, optional
        Radius (mm) as a function of the angle about the centre in the plane
        of the hole; a round hole of radius ``reach`` when None.

    Returns
    -------
    (patch, rim, normal) or None
        Face indices (sorted), edges of its boundary loop, unit normal of the
        plane of the hole; None when the patch is not a disk bounded by one
        simple loop, or reaches beyond ``reach`` plus a few edges.
    """
    faces, edge = surface.faces, surface.edge
    n_vertices = len(surface.vertices)
    center = surface.centroids[center_face]
    normal = surface.mean_normal(center, reach + 2 * edge)
    local = surface.near(center, reach + 8 * edge)
    offset = surface.centroids[local] - center
    distance = np.linalg.norm(offset, axis=1)
    limit = np.full(len(local), reach)
    if radius_at is not None:
        u = np.cross(normal, np.eye(3)[np.argmin(np.abs(normal))])
        u /= np.linalg.norm(u)
        limit = radius_at(np.arctan2(offset @ np.cross(normal, u), offset @ u))
    within = (distance < limit) & (surface.normals[local] @ normal > 0)
    within[np.searchsorted(local, center_face)] = True
    # The patch: the faces of ``within`` joined to the centre face by edges.
    chosen = local[within]
    _, labels = csgraph.connected_components(surface.adjacency[chosen][:, chosen], directed=False)
    inside = np.zeros(len(local), dtype=bool)
    inside[np.flatnonzero(within)[labels == labels[np.searchsorted(chosen, center_face)]]] = True
    # Faces of this ring are never removed: the patch must stay well inside.
    outer = distance > reach + 5 * edge
    for _ in range(100):
        keep = local[~inside]
        _, labels = csgraph.connected_components(surface.adjacency[keep][:, keep], directed=False)
        # Kept faces the patch cuts off from the outer ring are enclosed by it.
        enclosed = ~np.isin(labels, labels[outer[~inside]])
        # A rim vertex around which the kept faces form several fans is a
        # pinch (the rim touches itself): remove its whole star.
        fans = topology.vertex_fans(faces[keep[~enclosed]], n_vertices)
        rim = np.unique(faces[local[inside]])
        pinched = rim[fans[rim] > 1]
        grow = np.isin(faces[local], pinched).any(axis=1) & ~inside
        grow[np.flatnonzero(~inside)[enclosed]] = True
        if not grow.any():
            break
        inside |= grow
    else:
        return None
    if (inside & outer).any():
        return None
    patch = local[inside]
    table = topology.EdgeTable(faces[patch], n_vertices)
    loops = topology.boundary_loops(faces[patch], n_vertices, table)
    if len(loops) != 1 or topology.euler_characteristic(faces[patch], n_vertices, table) != 1:
        return None
    return patch, len(loops[0]), normal


# --- 5. fragments -------------------------------------------------------------------


def add_fragments(
    vertices: npt.ArrayLike,
    faces: npt.ArrayLike,
    rng: np.random.Generator,
    voxel_mm: float,
    n: int = 4,
    origin_mm: npt.ArrayLike | None = None,
    gap_mm: tuple[float, float] = (0.1, 0.3),
    voxels: tuple[int, int] = (3, 10),
    max_tries: int = 200,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], list[dict]]:
    """Append a few small detached voxel blobs near a bone, as CT noise.

    Each fragment is a face-connected blob of a few voxels on the bone's
    voxel lattice, grown at random from one voxel, surfaced like the bone
    (:func:`surface_from_voxels`) and placed outside the bone along the
    normal of a random surface point (area-weighted), so that the gap
    between it and the bone (least distance between their vertices) lies in
    ``gap_mm``. Fragments keep at least ``gap_mm[0]`` from each other.

    Parameters
    ----------
    vertices : (m, 3) float
        The bone surface, mm (closed or with small holes).
    faces : (n, 3) int
    rng : numpy.random.Generator
    voxel_mm : float
        Voxel edge h, mm.
    n : int
        Number of fragments.
    origin_mm : (3,) float, optional
        Centre of voxel [0, 0, 0] of the bone's grid, to put the blobs on the
        same lattice; by default the lattice of
        :func:`pipeline.mesh.voxels.grid_for`.
    gap_mm : (float, float)
        Range of the gap to the bone, mm.
    voxels : (int, int)
        Range of the number of voxels grown per blob (inclusive); the blob
        may gain a voxel or two where :func:`make_well_composed` joins
        diagonal contacts.
    max_tries : int
        Placements tried per fragment before giving up.

    Returns
    -------
    vertices : (m + k, 3) float64
        The bone's vertices followed by the fragments'.
    faces : (n + j, 3) int64
    fragments : list of dict
        ``center_mm`` (centre of the blob's voxels), ``voxels``, ``faces``,
        ``vertices``, ``volume_mm3`` (enclosed by its surface),
        ``gap_mm`` (least vertex distance to the bone).

    Raises
    ------
    ValueError
        A fragment found no place in ``max_tries`` tries.
    """
    surface = _Surface(vertices, faces)
    origin = GRID_OFFSET * voxel_mm if origin_mm is None else np.asarray(origin_mm, dtype=np.float64)
    used = np.unique(surface.faces)
    bone_tree = cKDTree(surface.vertices[used])
    probability = surface.areas / surface.areas.sum()
    all_vertices, all_faces = [surface.vertices], [surface.faces]
    count = len(surface.vertices)
    placed = np.zeros((0, 3))
    fragments = []
    for _ in range(n):
        for _ in range(max_tries):
            blob = _grow_blob(rng, int(rng.integers(voxels[0], voxels[1] + 1)))
            mask, _ = make_well_composed(np.pad(blob, 1))
            cells = np.argwhere(mask)
            extent = np.linalg.norm(cells.max(axis=0) - cells.min(axis=0) + 1) * voxel_mm / 2
            face = int(rng.choice(len(surface.faces), p=probability))
            center = surface.centroids[face]
            normal = surface.mean_normal(center, 0.1 + 2 * surface.edge)
            gap = rng.uniform(*gap_mm)
            target = center + normal * (gap + extent)
            # Snap the blob's centre voxel onto the lattice near the target.
            corner = np.round((target - origin) / voxel_mm).astype(np.int64) - np.round(cells.mean(axis=0)).astype(
                np.int64
            )
            blob_vertices, blob_faces = surface_from_voxels(mask, origin + corner * voxel_mm, voxel_mm)
            distance, _ = bone_tree.query(blob_vertices)
            if not gap_mm[0] <= distance.min() <= gap_mm[1]:
                continue
            if len(placed) and _distance_to(placed, blob_vertices).min() < gap_mm[0]:
                continue
            middle = origin + (corner + cells.mean(axis=0)) * voxel_mm
            # Outside the bone, not in a pocket of it.
            if abs(winding.winding_numbers(surface.vertices, surface.faces, middle)[0]) > 0.25:
                continue
            break
        else:
            raise ValueError(f"found no place for fragment {len(fragments) + 1} in {max_tries} tries")
        volume, _, _ = massprops.volume_integrals(blob_vertices, blob_faces, middle)
        all_vertices.append(blob_vertices)
        all_faces.append(blob_faces + count)
        count += len(blob_vertices)
        placed = np.concatenate([placed, blob_vertices])
        fragments.append(
            {
                "center_mm": middle.tolist(),
                "voxels": int(len(cells)),
                "faces": int(len(blob_faces)),
                "vertices": int(len(blob_vertices)),
                "volume_mm3": float(volume),
                "gap_mm": float(distance.min()),
            }
        )
    return np.concatenate(all_vertices), np.concatenate(all_faces), fragments


def _grow_blob(rng: np.random.Generator, size: int):
    """A face-connected set of ``size`` voxels grown at random from one, as a tight bool box."""
    steps = np.concatenate([np.eye(3, dtype=np.int64), -np.eye(3, dtype=np.int64)])
    cells = [np.zeros(3, dtype=np.int64)]
    seen = {(0, 0, 0)}
    while len(cells) < size:
        cell = cells[int(rng.integers(len(cells)))] + steps[int(rng.integers(6))]
        if tuple(cell) not in seen:
            seen.add(tuple(cell))
            cells.append(cell)
    cells = np.array(cells)
    cells -= cells.min(axis=0)
    mask = np.zeros(cells.max(axis=0) + 1, dtype=bool)
    mask[tuple(cells.T)] = True
    return mask
