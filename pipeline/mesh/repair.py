"""Repair: from a CT segmentation's surface to a verified closed 2-manifold.

The steps, in the order they run, each reported with what it changed:

1. **clean** -- faces with a repeated vertex are dropped; duplicate faces (the
   same three vertices) are reduced to one, or both dropped when they face
   opposite ways (a zero-thickness double layer); collinear slivers are
   removed by flipping their longest edge, which keeps the surface closed.
2. **fragments** -- connected components smaller than
   ``min_fragment_fraction`` of the largest one's area, or less than
   :data:`MIN_BONE_EXTENT_MM` across, are CT noise islands and are removed
   (listed in the report, never silently). A file with nothing else is an error.
3. **non-manifold** -- an edge shared by more than two faces (two sheets
   touching along a voxel edge, typical of marching cubes) is unzipped by
   splitting its end vertices into one copy per fan of faces around them,
   the copies moved apart by a thousandth of their fan's size so that they
   stay apart in float32; what cannot be resolved that way is an error.
4. **winding** -- made consistent per component (trimesh), so that boundary
   loops run one way and the hole patches can follow them.
5. **holes** -- every boundary loop is filled by :mod:`pipeline.mesh.holefill`
   (minimum dihedral-angle/area triangulation after Liepa 2003, refined to the
   surrounding edge length and faired). A hole whose patch would cover a
   large part of the surface means the input is an open sheet, not a bone:
   an error.
6. **orientation** -- each closed component is turned outward, except a
   cavity: a component wound inward inside another, decided by the winding
   number (:func:`pipeline.mesh.winding.enclosing_components`), stays
   inward, so its volume stays out of the bone.
7. **manifold3d** -- components are merged by a manifold3d union, which
   resolves components that overlap or touch; the result must be a
   ``Manifold`` with status ``NoError``. Its genus is reported: real tunnels
   (the stapes' obturator foramen, genus 1) are not closed by repair, since
   only boundary loops are filled.

Kernel: :func:`repair`. Its file wrapper is stage 03,
:mod:`pipeline.stages.repair`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..core.errors import warn
from ..core.specimen import DEFAULTS, range_violation
from . import holefill, manifold, massprops, topology, triangles, winding
from .stl import merge_vertices

if TYPE_CHECKING:
    import os

    import manifold3d
    import numpy.typing as npt
    from collections.abc import Sequence

#: Components below this fraction of the largest component's area are fragments (specimen.toml's default).
MIN_FRAGMENT_FRACTION = DEFAULTS["repair"]["min_fragment_fraction"]

#: Components less than this across (mm) are fragments whatever their share.
MIN_BONE_EXTENT_MM = 0.3

#: A hole patch larger than this fraction of the mesh's area means an open sheet.
MAX_PATCH_FRACTION = 0.25

#: A closed component with volume below this times area^1.5 encloses nothing
#: (a sphere has 0.094, a stapes about 0.02, a doubled sheet 0).
MIN_VOLUME_TO_AREA15 = 1e-3


# --- 1. clean ------------------------------------------------------------------


def drop_repeated_vertex_faces(faces: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], int]:
    """Faces without a repeated vertex, and how many were dropped."""
    faces = np.asarray(faces, dtype=np.int64)
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])
    return faces[~repeated], int(repeated.sum())


def drop_duplicate_faces(faces: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], int]:
    """Reduce faces with the same three vertices.

    Copies that wind the same way are reduced to one; a group whose windings
    cancel (as many one way as the other) encloses nothing and is dropped
    whole; otherwise one face of the majority winding stays.

    Returns
    -------
    faces : (k, 3) int64
        In their original order.
    n_dropped : int
    """
    faces = np.asarray(faces, dtype=np.int64)
    ordered = np.sort(faces, axis=1)
    codes, _ = pd.factorize(pd.MultiIndex.from_arrays(ordered.T))
    # (x, y, z) is an even permutation of its sorted triple exactly when two
    # of its three cyclic steps go up.
    even = ((faces[:, 0] < faces[:, 1]).astype(int) + (faces[:, 1] < faces[:, 2]) + (faces[:, 2] < faces[:, 0])) == 2
    balance = np.bincount(codes, weights=np.where(even, 1.0, -1.0))[codes]
    majority = np.where(balance > 0, even, ~even) & (balance != 0)
    candidates = np.flatnonzero(majority)
    _, first = np.unique(codes[candidates], return_index=True)
    keep = np.zeros(len(faces), dtype=bool)
    keep[candidates[first]] = True
    return faces[keep], int(len(faces) - keep.sum())


def flip_slivers(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, rtol: float = 1e-12
) -> tuple[npt.NDArray[np.int64], int]:
    """Remove zero-area faces with three distinct vertices by flipping their longest edge.

    A sliver (a, b, c) with c on the segment ab and its neighbour (b, a, d)
    across ab become (c, a, d) and (b, c, d): the surface stays closed and
    the zero-area face is gone.

    Returns
    -------
    faces : (n, 3) int64
    n_flipped : int
    """
    faces = np.array(faces, dtype=np.int64)
    slivers = np.flatnonzero(topology.degenerate_faces(vertices, faces, rtol))
    if not len(slivers):
        return faces, 0
    half = topology.directed_edges(faces)
    owner = {(int(a), int(b)): i // 3 for i, (a, b) in enumerate(half.tolist())}
    flipped = 0
    for face in slivers.tolist():
        corners = vertices[faces[face]]
        lengths = np.linalg.norm(corners[[1, 2, 0]] - corners, axis=1)  # edge k runs k -> k+1
        k = int(np.argmax(lengths))
        a, b, c = faces[face, k], faces[face, (k + 1) % 3], faces[face, (k + 2) % 3]
        twin = owner.get((int(b), int(a)))
        if twin is None:
            continue
        d = int(np.setdiff1d(faces[twin], [a, b])[0])
        faces[face], faces[twin] = (c, a, d), (b, c, d)
        for i, (p, q) in (
            (face, (c, a)),
            (face, (a, d)),
            (face, (d, c)),
            (twin, (b, c)),
            (twin, (c, d)),
            (twin, (d, b)),
        ):
            owner[(int(p), int(q))] = i
        flipped += 1
    return faces, flipped


# --- 2. fragments --------------------------------------------------------------


def find_fragments(
    vertices_mm: npt.ArrayLike, faces: npt.ArrayLike, min_fragment_fraction: float = MIN_FRAGMENT_FRACTION
) -> tuple[npt.NDArray[np.bool_], list[dict]]:
    """Split the faces into the bone and its fragments.

    Returns
    -------
    keep : (n,) bool
        Faces of the components that stay.
    fragments : list of dict
        One record per removed component: faces, area_mm2, extent_mm, center_mm.
    """
    n_components, labels = topology.face_components(faces, len(vertices_mm))
    tri = vertices_mm[faces]
    area = triangles.area(tri)
    component_area = np.bincount(labels, weights=area, minlength=n_components)
    low = np.full((n_components, 3), np.inf)
    high = np.full((n_components, 3), -np.inf)
    points = tri.reshape(-1, 3)
    point_labels = np.repeat(labels, 3)
    for axis in range(3):
        np.minimum.at(low[:, axis], point_labels, points[:, axis])
        np.maximum.at(high[:, axis], point_labels, points[:, axis])
    extent = (high - low).max(axis=1)
    fragment = (component_area < min_fragment_fraction * component_area.max()) | (extent < MIN_BONE_EXTENT_MM)
    records = [
        {
            "faces": int((labels == k).sum()),
            "area_mm2": float(component_area[k]),
            "extent_mm": float(extent[k]),
            "center_mm": ((low[k] + high[k]) / 2).tolist(),
        }
        for k in np.flatnonzero(fragment)
    ]
    return ~fragment[labels], records


def _remove_fragments(vertices: npt.ArrayLike, faces: npt.ArrayLike, min_fragment_fraction: float):
    if not len(faces):
        raise ValueError("no faces left once the degenerate and duplicate ones are dropped: not a surface")
    keep, fragments = find_fragments(vertices, faces, min_fragment_fraction)
    if not keep.any():
        raise ValueError(
            f"only fragments: {len(fragments)} components, none at least "
            f"{MIN_BONE_EXTENT_MM} mm across; no bone to repair"
        )
    vertices, faces = topology.remove_unused_vertices(vertices, faces[keep])
    return vertices, faces, fragments


# --- 3. non-manifold -----------------------------------------------------------


def split_nonmanifold_vertices(
    vertices: npt.ArrayLike, faces: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], int]:
    """Give each fan of faces around a vertex its own copy of the vertex.

    Two faces at a vertex belong to one fan when they share an edge at that
    vertex that exactly two faces use. A regular vertex has one fan and is
    kept; the ends of an edge used by four faces (two sheets touching) get one
    copy per sheet, which leaves every such edge used twice.

    Returns
    -------
    vertices : (k, 3) float
    faces : (n, 3) int64
    n_split : int
        Vertices added.
    """
    faces = np.asarray(faces, dtype=np.int64)
    n_faces = len(faces)
    corner_label = topology.corner_fans(faces, len(vertices), manifold_edges_only=True)
    corner_vertex = faces.ravel()
    # Number the new vertices by first appearance so the result is deterministic.
    codes, uniques = pd.factorize(corner_label)
    new_vertex = np.zeros(len(uniques), dtype=np.int64)
    new_vertex[codes] = corner_vertex
    n_used = int(topology.used_vertices(faces, len(vertices)).sum())
    new_faces = codes.reshape(n_faces, 3).astype(np.int64)
    positions = _part_copies(np.asarray(vertices, dtype=np.float64), new_vertex, new_faces)
    return positions, new_faces, len(uniques) - n_used


#: Copies of a split vertex move this fraction of the way to their fan's centre.
SPLIT_SEPARATION = 1e-3


def _part_copies(
    vertices: npt.NDArray[np.float64], new_vertex: npt.NDArray[np.int64], new_faces: npt.NDArray[np.int64]
):
    """Positions of the new vertices, the copies of a split vertex moved apart.

    An STL file cannot hold two vertices at one position: read back, they
    merge and the edge is non-manifold again. So each copy moves a thousandth
    of the way towards the centroid of its own fan of faces, which separates
    the two sheets by far more than float32 rounding and changes volumes by
    about 1e-3 of a face's size, negligibly.
    """
    positions = vertices[new_vertex]
    copies = np.bincount(new_vertex, minlength=len(vertices))[new_vertex]
    split = np.flatnonzero(copies > 1)
    if not len(split):
        return positions
    centroids = positions[new_faces].mean(axis=1)
    fan_sum = np.zeros_like(positions)
    np.add.at(fan_sum, new_faces.ravel(), np.repeat(centroids, 3, axis=0))
    fan_count = np.bincount(new_faces.ravel(), minlength=len(positions))
    fan_centre = fan_sum[split] / fan_count[split, None]
    positions[split] += SPLIT_SEPARATION * (fan_centre - positions[split])
    return positions


# --- 4-6. winding, holes, orientation -------------------------------------------


def fix_winding(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], int]:
    """Consistent winding per component (trimesh's breadth-first flip); faces flipped."""
    import trimesh  # lazy: trimesh (docs/design.md, Import costs)

    mesh = trimesh.Trimesh(vertices, faces, process=False)
    trimesh.repair.fix_winding(mesh)
    new_faces = np.asarray(mesh.faces, dtype=np.int64)
    return new_faces, int((new_faces != faces).any(axis=1).sum())


def orient_by_nesting(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, path: os.PathLike | str | None = None
) -> tuple[npt.NDArray[np.int64], dict, dict]:
    """Turn each closed component outward, except a cavity, decided by the winding number.

    A component wound inward (negative signed volume, or positive in a mesh
    whose total is negative: one wound inside out as a whole) that lies inside an odd
    number of other components is a cavity, as marching cubes winds one, and
    is kept inward: its volume is not bone. One inside none (or an even number)
    is a separate piece wound inside out, and is turned outward. A component
    wound outward inside another is a piece within the solid; it stays outward
    and the union of step 7 merges it (with a warning: its winding says it is
    bone, not a cavity).

    Returns
    -------
    faces : (n, 3) int64
    report : dict
        ``components_turned_outward`` (int), ``cavities_kept`` (list of
        ``{"faces", "volume_mm3"}``), ``nested_pieces_merged`` (int).
    container : dict
        Label of each kept cavity -> label of the smallest component enclosing
        it (the labels of :func:`topology.face_components` of the returned faces).
    """
    n_components, labels = topology.face_components(faces, len(vertices))
    faces = np.array(faces, dtype=np.int64)
    volumes = np.array(
        [
            massprops.volume_integrals(vertices, faces[labels == k], vertices[faces[labels == k][0, 0]])[0]
            for k in range(n_components)
        ]
    )
    # A mesh whose signed volume is negative is wound inside out as a whole (a mirrored export): its
    # mirror winding is the one read, as mass_properties reads it, so that its cavities stay cavities.
    whole = -1.0 if volumes.sum() < 0 else 1.0
    report = {"components_turned_outward": 0, "cavities_kept": [], "nested_pieces_merged": 0}
    container = {}
    boxes = winding.component_boxes(vertices, faces, labels) if n_components > 1 else None
    for k in range(n_components):
        part = labels == k
        enclosing = winding.enclosing_components(vertices, faces, labels, k, boxes=boxes) if boxes else []
        inward = whole * volumes[k] < 0
        if inward and len(enclosing) % 2 == 1:
            container[k] = min(enclosing, key=lambda j: abs(volumes[j]))
            report["cavities_kept"].append({"faces": int(part.sum()), "volume_mm3": float(abs(volumes[k]))})
        elif len(enclosing) % 2 == 1:  # an outward piece in a cavity (even depth) is an island of bone
            report["nested_pieces_merged"] += 1
        if (volumes[k] < 0) != (inward and len(enclosing) % 2 == 1):
            faces[part] = faces[part][:, ::-1]
            report["components_turned_outward"] += int(volumes[k] < 0)
    if report["nested_pieces_merged"]:
        warn(
            f"{report['nested_pieces_merged']} piece(s) inside the bone are wound outward, as bone: merged into the "
            "solid (a cavity would be wound inward)",
            path,
        )
    return faces, report, container


# --- 7. manifold3d -------------------------------------------------------------


def to_manifold(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> manifold3d.Manifold:
    """A manifold3d ``Manifold`` of the mesh; an error names its status unless ``NoError``."""
    try:
        return manifold.from_mesh(vertices, faces, "repaired mesh")
    except manifold.ManifoldRefused as refusal:
        raise ValueError(str(refusal)) from None


def union_components(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, container: dict | None = None
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], int, int]:
    """Merge overlapping or touching components into one solid with manifold3d.

    Parameters
    ----------
    container : dict, optional
        Cavity label -> label of the component enclosing it (from
        :func:`orient_by_nesting`): each cavity goes into its container's
        ``Manifold``, so that the union keeps it hollow.

    Returns
    -------
    vertices, faces
        The union (unchanged when there is only one component).
    genus : int
        ``1 - chi / 2`` of the whole surface: a tunnel adds 1, a cavity subtracts 1.
    n_components : int
        Of the union.
    """
    container = container or {}
    n_components, labels = topology.face_components(faces, len(vertices))
    if n_components == 1 or len(container) == n_components - 1:
        solid = to_manifold(vertices, faces)
    else:
        parts = []
        for k in range(n_components):
            if k in container:
                continue
            members = np.isin(labels, [k, *[c for c, j in container.items() if j == k]])
            part_vertices, part_faces = topology.remove_unused_vertices(vertices, faces[members])
            parts.append(to_manifold(part_vertices, part_faces))
        try:
            solid = manifold.union(parts)
        except manifold.ManifoldRefused as refusal:
            raise ValueError(str(refusal)) from None
        vertices, faces = manifold.to_mesh(solid)
    return vertices, faces, int(solid.genus()), len(solid.decompose())


# --- the kernel ----------------------------------------------------------------


def as_written(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """The mesh as a binary STL stores it: float32 corners, equal corners merged."""
    triangles = np.asarray(vertices, dtype=np.float32)[np.asarray(faces, dtype=np.int64)]
    return merge_vertices(triangles)


def repair(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    min_fragment_fraction: float = MIN_FRAGMENT_FRACTION,
    path: os.PathLike | str | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], dict]:
    """Repair one bone surface to a closed, outward, verified 2-manifold.

    Parameters
    ----------
    vertices_mm : (m, 3) float
    faces : (n, 3) int
    min_fragment_fraction : float
        Components below this fraction of the largest one's area are removed.
    path : str, optional
        Named in warnings.

    Returns
    -------
    vertices_mm : (k, 3) float64
    faces : (l, 3) int64
    report : dict
        What each step changed, and the result's genus and shape measures.
    """
    violation = range_violation("repair.min_fragment_fraction", min_fragment_fraction)
    if violation is not None:
        raise ValueError(f"min_fragment_fraction {violation}, got {min_fragment_fraction}")
    topology.require_faces_within(faces)
    # Work on what the STL files hold: float32 corners, merged where equal.
    # Vertices distinct in float64 but equal in float32 (decimation makes
    # such pairs) would otherwise merge on the next read and open the mesh.
    vertices, faces = as_written(vertices_mm, faces)
    origin = vertices.mean(axis=0)
    before = massprops.shape_measures(vertices, faces, origin)
    report = {"faces_in": int(len(faces)), "vertices_in": int(len(vertices))}

    faces, report["repeated_vertex_faces_removed"] = drop_repeated_vertex_faces(faces)
    faces, report["duplicate_faces_removed"] = drop_duplicate_faces(faces)
    faces, report["slivers_flipped"] = flip_slivers(vertices, faces)
    faces, report["repeated_vertex_faces_removed_after_flips"] = drop_repeated_vertex_faces(faces)

    vertices, faces, fragments = _remove_fragments(vertices, faces, min_fragment_fraction)
    vertices, faces, report["nonmanifold_vertices_split"] = split_nonmanifold_vertices(vertices, faces)
    _require_manifold_edges(vertices, faces)
    # Unzipping can set loose what hung on a non-manifold edge (a fin, a stray face).
    vertices, faces, loose = _remove_fragments(vertices, faces, min_fragment_fraction)
    report["fragments_removed"] = fragments + loose
    faces, report["faces_flipped_for_winding"] = fix_winding(vertices, faces)

    bone_area = massprops.surface_area(vertices, faces)
    loops = topology.boundary_loops(faces, len(vertices))
    _require_sheet_free(vertices, loops, bone_area)
    vertices, faces, fill = holefill.fill_holes(vertices, faces, loops)
    holes = [
        {**{k: v for k, v in loop.items() if k != "patch_area"}, "patch_area_mm2": loop["patch_area"]}
        for loop in fill["loops"]
    ]
    for index, hole in enumerate(holes):
        if hole["patch_area_mm2"] > MAX_PATCH_FRACTION * bone_area:
            raise ValueError(
                f"boundary loop {index} ({hole['loop_vertices']} vertices) would need a patch of "
                f"{hole['patch_area_mm2']:.3g} mm^2, {hole['patch_area_mm2'] / bone_area:.0%} of "
                "the surface: an open sheet with no interior, not a bone with holes"
            )
    report["holes_filled"] = holes
    faces, orientation, container = orient_by_nesting(vertices, faces, path)
    report.update(orientation)
    _require_interior(vertices, faces)

    vertices, faces, genus, n_components = union_components(vertices, faces, container)
    written_vertices, written_faces = as_written(vertices, faces)
    if len(written_vertices) != len(vertices):
        raise ValueError(
            f"{len(vertices) - len(written_vertices)} repaired vertices coincide in float32 "
            "(the precision of STL): the mesh would not stay closed when written"
        )
    after = massprops.shape_measures(vertices, faces, origin)
    report.update(
        {
            "faces_out": int(len(faces)),
            "vertices_out": int(len(vertices)),
            "manifold3d_status": "NoError",
            "components_out": n_components,
            "genus": genus,
            "before": before,
            "after": after,
            "relative_change": massprops.relative_change(before, after),
        }
    )
    return vertices, faces, report


def _require_sheet_free(vertices: npt.ArrayLike, loops: Sequence[npt.ArrayLike], bone_area: float):
    """Refuse a loop whose vector area alone exceeds :data:`MAX_PATCH_FRACTION` of the surface, before filling it.

    Any patch spanning a loop is at least as large as the loop's vector area
    ``|sum p_i x p_(i+1)| / 2`` (its projection on the loop's mean plane), so
    such a loop is an open sheet's rim whatever the triangulation: refused
    without the O(k^3) work of filling it.
    """
    for index, loop in enumerate(loops):
        ring = np.asarray(vertices, dtype=np.float64)[loop]
        lower = 0.5 * np.linalg.norm(np.cross(ring, np.roll(ring, -1, axis=0)).sum(axis=0))
        if lower > MAX_PATCH_FRACTION * bone_area:
            raise ValueError(
                f"boundary loop {index} ({len(loop)} vertices) spans at least {lower:.3g} mm^2, "
                f"{lower / bone_area:.0%} of the surface: an open sheet with no interior, "
                "not a bone with holes"
            )


def _require_interior(vertices: npt.ArrayLike, faces: npt.ArrayLike):
    """Every component must enclose a volume; a filled open sheet does not."""
    n_components, labels = topology.face_components(faces, len(vertices))
    for k in range(n_components):
        part = faces[labels == k]
        volume = abs(massprops.volume_integrals(vertices, part, vertices[part[0, 0]])[0])  # a cavity is inward
        area = massprops.surface_area(vertices, part)
        if volume < MIN_VOLUME_TO_AREA15 * area**1.5:
            point = vertices[part[0, 0]].round(4).tolist()
            raise ValueError(
                f"a surface of {len(part)} faces near {point} mm encloses no volume "
                f"({volume:.3g} mm^3 for {area:.3g} mm^2): an open sheet, not a bone; "
                "non-manifold or open input that repair cannot resolve"
            )


def _require_manifold_edges(vertices: npt.ArrayLike, faces: npt.ArrayLike):
    table = topology.EdgeTable(faces, len(vertices))
    bad = topology.nonmanifold_edges(faces, len(vertices), table)
    if len(bad):
        point = np.asarray(vertices)[bad[0][0]].round(4).tolist()
        raise ValueError(
            f"{len(bad)} non-manifold edges cannot be resolved by splitting vertices "
            f"(an edge shared by an odd number of faces, first near {point} mm)"
        )
