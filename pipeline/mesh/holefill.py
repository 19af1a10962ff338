"""Fill the holes of a triangle mesh as Liepa does ("Filling holes in meshes", SGP 2003).

Each boundary loop is closed by a patch built in three steps:

1. :func:`triangulate_loop`: the minimum-weight triangulation of the loop by
   dynamic programming over its sub-chains (Barequet & Sharir 1995). The
   weight is lexicographic: first the largest dihedral angle between
   neighbouring triangles, the mesh faces along the loop included, then the
   total area. Minimizing the worst angle first is what keeps the patch from
   folding over itself, and the area breaks the ties.
2. :func:`refine_patch`: split every patch triangle that is coarse compared
   with the edge lengths of the mesh around the loop at its centroid, and
   swap edges towards a Delaunay-like patch, until nothing changes; the patch
   then has the density of its surroundings.
3. :func:`fair_patch`: move the new interior vertices so that the surface is
   discretely biharmonic over them (``L^2 x = 0``) with the loop and one ring
   of the mesh around it fixed, so that the patch continues the curvature
   and the slope of the surrounding surface instead of spanning a membrane.

:func:`fill_holes` runs the three on every boundary loop of a mesh. All
functions take vertices as an (m, 3) float array (any length unit, the same
in and out) and faces as an (n, 3) integer array, and are pure: inputs are
not modified.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import sparse, spatial
from scipy.sparse import csgraph
from scipy.sparse import linalg as sparse_linalg

from . import topology, triangles
from .stl import face_normals

if TYPE_CHECKING:
    from collections.abc import Sequence

    import numpy.typing as npt

ALPHA = np.sqrt(2.0)
"""Liepa's density factor: a triangle is split when its centroid lies farther
than ``scale / ALPHA`` from each of its corners."""

# Dihedral weights are ``1 - cos(angle)`` in [0, 2]. The number of zero-area
# triangles comes first in the weight (a zero-length loop edge, as decimated
# CT meshes have, forces one; any other is worse than any fold): it enters
# the compared key as ``_PER_DEGENERATE * count + weight``.
_PER_DEGENERATE = 4.0
# Weights closer than this are equal and the area decides: the angles of a
# planar loop's triangulations are all zero up to rounding, about 1e-16.
_TIE = 1e-12
# Relative area below which a triangle counts as degenerate (as in
# topology.degenerate_faces): twice the area against the loop's size squared.
_DEGENERATE_RTOL = 1e-12

DIHEDRAL_MAX_VERTICES = 600
"""Longer loops are triangulated by area alone (see :func:`fill_holes`): the
dihedral weight takes about 1 s at 600 loop vertices, twice the area weight."""

MAX_LOOP_VERTICES = 1000
"""Default bound of :func:`fill_holes` on one loop: longer loops are refused, since the
O(k^3) triangulation, refinement and fairing of a 1000-vertex loop take about 17 s here
(a tube's rim, measured; the cost grows as k^3). Real holes are far
shorter: the 8 holes of openear-alpha-ct's malleus have at most 112 vertices. The sum of
k^3 over all loops of a mesh is bounded by its cube too, so many long loops take no longer
than one of this length (a small mesh of large loops once ran past 60 s)."""


# --- minimum-weight triangulation -------------------------------------------------


def triangulate_loop(
    vertices: npt.ArrayLike,
    loop: npt.ArrayLike,
    edge_normals: npt.ArrayLike | None = None,
    forbidden: npt.ArrayLike | None = None,
    weight: str = "dihedral",
) -> npt.NDArray[np.int64]:
    """Minimum-weight triangulation of a closed boundary loop.

    Dynamic programming over the sub-chains ``loop[i..j]``: the best
    triangulation of a sub-chain is the best over ``i < s < j`` of the
    triangle (i, s, j) joined with the best triangulations of ``[i, s]`` and
    ``[s, j]``. The weight of the triangle (i, s, j) counts its dihedral
    angles with the triangles chosen for those two sub-chains, or with the
    mesh face on the loop edge where a sub-chain is a single edge (Liepa
    2003, section 3). The inner minimization over ``s`` is one numpy
    evaluation for all sub-chains of the same length, so the Python loop runs
    k - 2 times over O(k^2) numpy work each: O(k^3) work in all.

    Parameters
    ----------
    vertices : (m, 3) float
        Coordinates, any length unit.
    loop : (k,) int
        Vertex indices of the loop, k >= 3, in the winding direction of the
        mesh's boundary half-edges: the mesh has the half-edges
        ``loop[i] -> loop[i + 1]`` (as :func:`topology.boundary_loops` returns).
    edge_normals : (k, 3) float, optional
        Unit normal of the mesh face using the loop edge ``loop[i] ->
        loop[i + 1]`` (the last one closes the loop); a zero row where there
        is none. Without it only the angles inside the patch count.
    forbidden : (q, 2) int, optional
        Vertex pairs already joined by a mesh edge that is not a loop edge:
        a chord along one would make that edge non-manifold, so none is used.
    weight : {"dihedral", "area"}
        ``"dihedral"``: the largest dihedral angle, then the total area
        (Liepa's weight). ``"area"``: the total area alone (zero-area
        triangles still avoided first), about twice as fast but blind to
        folds (used for very long loops).

    Returns
    -------
    (k - 2, 3) int64
        Faces (vertex indices). Each uses every loop edge it contains in the
        direction opposite to the mesh's boundary half-edge, so the patch is
        wound consistently with the mesh around it.

    Raises
    ------
    ValueError
        When ``forbidden`` leaves no triangulation, or when the loop spans
        no area (its vertices are collinear or coincide: a degenerate loop).

    Notes
    -----
    Zero-area triangles (``2 * area <= 1e-12 * d**2``, d the loop's
    bounding-box diagonal) are avoided before all else, but taken where the
    loop forces them (a zero-length loop edge); their undefined normal does
    not count in the dihedral angles.

    Like Liepa's, the recurrence compares a triangle with the triangles
    chosen for its sub-chains only, not with every sub-triangulation, so it
    is a heuristic for the lexicographic optimum rather than exact (neither
    the largest angle nor "largest angle, then area" decomposes over
    sub-chains): on random non-planar 9-vertex loops, brute force over all
    429 triangulations finds a smaller largest angle in about a third of
    the cases.
    """
    loop = np.asarray(loop, dtype=np.int64)
    k = len(loop)
    if k < 3:
        raise ValueError(f"a loop needs at least 3 vertices, got {k}")
    points = np.asarray(vertices, dtype=np.float64)[loop]
    normals = np.zeros((k, 3)) if edge_normals is None else np.asarray(edge_normals, dtype=np.float64)
    split, worst, area = _triangulation_table(points, normals, _blocked_chords(loop, forbidden), weight)
    if not np.isfinite(worst):
        raise ValueError("every triangulation of the loop uses an existing mesh edge as a chord")
    if not 2.0 * area > _DEGENERATE_RTOL * np.linalg.norm(np.ptp(points, axis=0)) ** 2:
        raise ValueError("the loop spans no area (collinear or coincident vertices)")
    return loop[_faces_from_splits(split)]


def _blocked_chords(loop: npt.ArrayLike, forbidden: npt.ArrayLike | None):
    """Mask (k, k) of position pairs (i < j) joined by a forbidden edge."""
    k = len(loop)
    blocked = np.zeros((k, k), dtype=bool)
    if forbidden is None or len(forbidden) == 0:
        return blocked
    forbidden = np.asarray(forbidden, dtype=np.int64).reshape(-1, 2)
    # Position of each vertex in the loop (-1 off the loop), via a sorted search.
    order = np.argsort(loop)
    where = np.searchsorted(loop[order], forbidden)
    where = np.minimum(where, k - 1)
    found = loop[order][where] == forbidden
    both = found.all(axis=1)
    ends = np.sort(order[where[both]], axis=1)
    blocked[ends[:, 0], ends[:, 1]] = True
    return blocked


def _triangulation_table(
    points: npt.NDArray[np.float64],
    edge_normals: npt.NDArray[np.float64] | None,
    blocked: npt.NDArray[np.bool_],
    weight: str,
):
    """Dynamic-programming tables of :func:`triangulate_loop`.

    Parameters
    ----------
    points : (k, 3) float
        Loop vertices in order.
    edge_normals : (k, 3) float
        Unit normals of the mesh faces on the loop edges (zero where none).
    blocked : (k, k) bool
        Chords that may not be used.
    weight : {"dihedral", "area"}

    Returns
    -------
    split : (k, k) int64
        ``split[i, j]``: the apex s of the triangle (i, s, j) on chord (i, j).
    worst : float
        ``1 - cos`` of the largest dihedral angle of the chosen
        triangulation (0 for the area weight), inf if none exists.
    area : float
        Its total area.

    Notes
    -----
    Tables over chords (i, j), i < j, hold the best triangulation of
    ``loop[i..j]``: its worst dihedral weight, area and number of zero-area
    triangles, and the normal of its triangle on the chord (which the
    triangle across the chord is compared with). A chord that is a loop
    edge carries the mesh face's normal. All chords of one length ``gap``
    are decided at once: their candidates ``s = i + 1 + t`` read
    ``table[i, s]`` and ``table[s, j]`` through strided views, the second
    from a transposed copy so that both views run along memory (see
    :class:`_ChordTable`). The inner loop thus copies nothing and runs as a
    few dozen elementwise numpy passes.
    """
    if weight not in ("dihedral", "area"):
        raise ValueError(f"weight must be 'dihedral' or 'area', got {weight!r}")
    k = len(points)
    dihedral = weight == "dihedral"
    worst, area, count, normal, known = _initial_tables(k, edge_normals, dihedral)
    split = np.full((k, k), -1, dtype=np.int64)
    closing = edge_normals[-1]
    closing_known = float(np.linalg.norm(closing) > 0)
    px, py, pz = np.ascontiguousarray(points.T)
    tiny = _DEGENERATE_RTOL * np.linalg.norm(np.ptp(points, axis=0)) ** 2
    any_degenerate = False
    for gap in range(2, k):
        rows = k - gap
        i = np.arange(rows)
        j = i + gap
        # The triangle (j, s, i): this order runs opposite to the loop on
        # the loop edges, so its right-hand normal points the mesh's way.
        # cross = (p_s - p_j) x (p_i - p_j).
        ux, uy, uz = (_window(c, rows, gap) - c[j, None] for c in (px, py, pz))
        vx, vy, vz = ((c[i] - c[j])[:, None] for c in (px, py, pz))
        cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        doubled = np.sqrt(cx * cx + cy * cy + cz * cz)
        degenerate = doubled <= tiny
        area_left, area_right = area.bands(gap)
        candidate_area = area_left + area_right + 0.5 * doubled
        worst_left, worst_right = worst.bands(gap)
        candidate = np.maximum(worst_left, worst_right)
        if dihedral:
            cx, cy, cz = _fold_into(
                candidate,
                (cx, cy, cz),
                doubled,
                tiny,
                normal,
                known,
                gap,
                (closing, closing_known) if gap == k - 1 else None,
            )
        any_degenerate = any_degenerate or bool(degenerate.any())
        if any_degenerate:
            # Rare (zero-length or collinear loop edges), so counted only
            # once met. A degenerate triangle has no angle to count.
            count_left, count_right = count.bands(gap)
            candidate_count = count_left + count_right + degenerate
            candidate = np.where(degenerate, np.maximum(worst_left, worst_right), candidate)
            key = _PER_DEGENERATE * candidate_count + candidate
        else:
            key = candidate
        lowest = key.min(axis=1, keepdims=True)
        best = np.argmin(np.where(key <= lowest + _TIE, candidate_area, np.inf), axis=1)
        chosen_worst = candidate[i, best]
        chosen_area = candidate_area[i, best]
        if gap < k - 1:
            # A blocked chord may not be the base of any triangle above it.
            cut = blocked[i, j]
            chosen_worst[cut] = np.inf
            chosen_area[cut] = np.inf
        worst.put(i, j, chosen_worst)
        area.put(i, j, chosen_area)
        if any_degenerate:
            count.put(i, j, candidate_count[i, best])
        split[i, j] = i + 1 + best
        if dihedral:
            flat = ~degenerate[i, best]
            for c, component in enumerate((cx, cy, cz)):
                normal[c].put(i, j, component[i, best] * flat)
            known.put(i, j, flat)
    return split, float(worst.table[0, k - 1]), float(area.table[0, k - 1])


def _initial_tables(k: int, edge_normals: npt.NDArray[np.float64] | None, dihedral: bool):
    """The chord tables of :func:`_triangulation_table` (worst, area, count, normal, known), the loop edges filled in."""
    worst = _ChordTable(k, np.inf)
    area = _ChordTable(k, np.inf)
    count = _ChordTable(k, 0.0)
    # Normal components, and 1 where the normal is known (0 for a missing
    # mesh face or a degenerate triangle, whose zero normal then gives
    # ``known - cos = 0``: no constraint).
    normal = [_ChordTable(k if dihedral else 1, 0.0) for _ in range(3)]
    known = _ChordTable(k if dihedral else 1, 0.0)
    first = np.arange(k - 1)
    worst.put(first, first + 1, 0.0)
    area.put(first, first + 1, 0.0)
    if dihedral:
        for c in range(3):
            normal[c].put(first, first + 1, edge_normals[:-1, c])
        known.put(first, first + 1, np.linalg.norm(edge_normals[:-1], axis=1) > 0)
    return worst, area, count, normal, known


def _fold_into(
    candidate: npt.NDArray[np.float64],
    cross: tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]],
    doubled: npt.NDArray[np.float64],
    tiny: float,
    normal: Sequence[_ChordTable],
    known: _ChordTable,
    gap: int,
    closing: tuple[npt.NDArray[np.float64], float] | None = None,
):
    """Raise ``candidate`` in place to each triangle's worst fold (1 - cos) with its two neighbours' triangles.

    ``cross`` are the components of the candidates' doubled-area normals, ``doubled`` their lengths;
    ``closing`` (the closing edge's mesh normal and whether it is known) for the top triangle, which also
    borders the mesh across that edge. Returns the unit normals (zero for a degenerate triangle).
    """
    inverse = 1.0 / np.maximum(doubled, max(tiny, 1e-300))
    cx, cy, cz = (c * inverse for c in cross)
    bands = [table.bands(gap) for table in (*normal, known)]
    for side in (0, 1):
        nx, ny, nz, is_known = (band[side] for band in bands)
        fold = is_known - (cx * nx + cy * ny + cz * nz)
        np.maximum(candidate, fold, out=candidate)
    if closing is not None:
        edge_normal, edge_known = closing
        fold = edge_known - (cx * edge_normal[0] + cy * edge_normal[1] + cz * edge_normal[2])
        np.maximum(candidate, fold, out=candidate)
    return cx, cy, cz


class _ChordTable:
    """A (k, k) table over chords kept with its transpose, read as bands of candidates.

    ``bands(gap)`` gives the views (k - gap, gap - 1) ``left[i, t] =
    table[i, s]`` and ``right[i, t] = table[s, i + gap]``, ``s = i + 1 + t``:
    the right one is read from the transpose, where it runs along a row.
    """

    def __init__(self, k: int, fill: float) -> None:
        self.table = np.full((k, k), fill, dtype=np.float64)
        self.transpose = np.full((k, k), fill, dtype=np.float64)

    def put(self, i: int | npt.ArrayLike, j: int | npt.ArrayLike, values: float | npt.ArrayLike):
        self.table[i, j] = values
        self.transpose[j, i] = values

    def bands(self, gap: int):
        k = len(self.table)
        row, col = self.table.strides
        shape = (k - gap, gap - 1)
        left = np.lib.stride_tricks.as_strided(self.table[:, 1:], shape, (row + col, col), writeable=False)
        # right[i, t] = transpose[i + gap, i + 1 + t]
        right = np.lib.stride_tricks.as_strided(self.transpose[gap:, 1:], shape, (row + col, col), writeable=False)
        return left, right


def _window(values: np.ndarray, rows: int, gap: int):
    """View (rows, gap - 1) of a 1-d array: ``[i, t] = values[i + 1 + t]``."""
    step = values.strides[0]
    return np.lib.stride_tricks.as_strided(values[1:], (rows, gap - 1), (step, step), writeable=False)


def _faces_from_splits(split: np.ndarray):
    """Faces (k - 2, 3) of loop positions from the apex table, top chord (0, k - 1) first."""
    k = len(split)
    faces, chords = [], [(0, k - 1)]
    while chords:
        i, j = chords.pop()
        s = int(split[i, j])
        faces.append((j, s, i))
        if s - i > 1:
            chords.append((i, s))
        if j - s > 1:
            chords.append((s, j))
    return np.array(faces, dtype=np.int64)


# --- mesh look-ups ---------------------------------------------------------------


def unique_edges(faces: npt.ArrayLike, n_vertices: int) -> npt.NDArray[np.int64]:
    """Undirected edges (e, 2) of a mesh, each once, lower index first."""
    half = topology.directed_edges(faces)
    keys = np.unique(topology.edge_keys(half, n_vertices))
    return np.stack([keys // n_vertices, keys % n_vertices], axis=1)


def vertex_scale(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, edges: npt.ArrayLike | None = None
) -> npt.NDArray[np.float64]:
    """Liepa's scale attribute: mean length of the edges at each vertex (m,), 0 if unused.

    ``edges``, the mesh's :func:`unique_edges` if already at hand.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    edges = unique_edges(faces, len(vertices)) if edges is None else edges
    length = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    total = np.bincount(edges.ravel(), weights=np.repeat(length, 2), minlength=len(vertices))
    count = np.bincount(edges.ravel(), minlength=len(vertices))
    return np.divide(total, count, out=np.zeros(len(vertices)), where=count > 0)


def loop_edge_faces(
    faces: npt.ArrayLike, n_vertices: int, loops: Sequence[npt.ArrayLike]
) -> list[npt.NDArray[np.int64]]:
    """The face using each loop edge ``loop[i] -> loop[i + 1]`` as a half-edge.

    Parameters
    ----------
    faces : (n, 3) int
    n_vertices : int
    loops : list of (k,) int

    Returns
    -------
    list of (k,) int64
        Face index per loop edge, -1 where no face has that half-edge (the
        loop runs against the mesh's winding there, or is not a boundary).
        Where several faces have it (a non-manifold edge), one of them.
    """
    half = topology.directed_edges(faces)
    keys = half[:, 0] * np.int64(n_vertices) + half[:, 1]
    order = np.argsort(keys, kind="stable")
    sorted_keys = keys[order]
    result = []
    for loop in loops:
        loop = np.asarray(loop, dtype=np.int64)
        wanted = loop * np.int64(n_vertices) + np.roll(loop, -1)
        where = np.minimum(np.searchsorted(sorted_keys, wanted), len(keys) - 1)
        found = sorted_keys[where] == wanted if len(keys) else np.zeros(len(loop), dtype=bool)
        result.append(np.where(found, order[where] // 3, -1).astype(np.int64))
    return result


def chords_among(edges: npt.ArrayLike, loop: npt.ArrayLike, n_vertices: int) -> npt.NDArray[np.int64]:
    """Edges (q, 2) with both ends on ``loop`` that are not loop edges: chords a patch must avoid."""
    loop = np.asarray(loop, dtype=np.int64)
    on_loop = np.zeros(n_vertices, dtype=bool)
    on_loop[loop] = True
    inside = edges[on_loop[edges[:, 0]] & on_loop[edges[:, 1]]]
    sides = np.stack([loop, np.roll(loop, -1)], axis=1)
    is_side = np.isin(topology.edge_keys(inside, n_vertices), topology.edge_keys(sides, n_vertices))
    return inside[~is_side]


# --- refinement ----------------------------------------------------------------------


def refine_patch(
    vertices: npt.ArrayLike,
    patch_faces: npt.ArrayLike,
    scale: npt.ArrayLike,
    alpha: float = ALPHA,
    fixed_edges: npt.ArrayLike | None = None,
    max_rounds: int = 30,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Liepa's refinement: split coarse patch triangles and relax edges until stable.

    A patch triangle (a, b, c) with centroid x and ``s_x = mean(s_a, s_b,
    s_c)`` is split into (a, b, x), (b, c, x), (c, a, x) when for every
    corner v ``alpha * |x - v| > s_x`` and ``alpha * |x - v| > s_v``. The new
    vertex takes the scale ``s_x``. After each round of splits every
    interior patch edge is relaxed by :func:`relax_edges`. Rounds repeat
    until no triangle is split, so that the patch's edge lengths approach the
    scale of the loop vertices, i.e. the edge lengths of the mesh around it.

    Parameters
    ----------
    vertices : (m, 3) float
        Coordinates of the mesh (and patch) vertices.
    patch_faces : (p, 3) int
        The patch triangles, indices into ``vertices``.
    scale : (m,) float
        Scale attribute (a length) of each vertex; only those of patch
        vertices are read. See :func:`vertex_scale`.
    alpha : float
        Density factor; sqrt(2) in Liepa's paper.
    fixed_edges : (q, 2) int, optional
        Edges outside the patch between patch vertices (mesh edges between
        loop vertices), which an edge swap must not create.
    max_rounds : int
        Bound on the split-and-relax rounds (each shrinks the triangles by
        about sqrt(3), so 30 rounds cover any practical size ratio).

    Returns
    -------
    vertices : (m + t, 3) float64
        The input vertices followed by the t new centroid vertices.
    patch_faces : (p + 2t, 3) int64
    scale : (m + t,) float64
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(patch_faces, dtype=np.int64)
    scale = np.asarray(scale, dtype=np.float64)
    fixed = _edge_array(fixed_edges)
    faces = relax_edges(vertices, faces, fixed)
    for _ in range(max_rounds):
        coarse = coarse_faces(vertices, faces, scale, alpha)
        if not coarse.any():
            break
        centroids = vertices[faces[coarse]].mean(axis=1)
        centroid_scale = scale[faces[coarse]].mean(axis=1)
        faces = split_faces(faces, coarse, len(vertices) + np.arange(len(centroids)))
        vertices = np.concatenate([vertices, centroids])
        scale = np.concatenate([scale, centroid_scale])
        faces = relax_edges(vertices, faces, fixed)
    return vertices, faces, scale


def _edge_array(edges: npt.ArrayLike | None):
    """Edges as an (q, 2) int64 array, (0, 2) for None."""
    return np.zeros((0, 2), dtype=np.int64) if edges is None else np.asarray(edges, dtype=np.int64).reshape(-1, 2)


def coarse_faces(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, scale: npt.ArrayLike, alpha: float = ALPHA
) -> npt.NDArray[np.bool_]:
    """Mask (p,) of Liepa's split test: the centroid is far, relative to the scales, from every corner.

    A sliver (see :func:`sliver_faces`; on a zero-length loop edge) is never
    split: its parts would be slivers too, with a free vertex in each.
    """
    corners = vertices[faces]
    centroid = corners.mean(axis=1, keepdims=True)
    reach = alpha * np.linalg.norm(centroid - corners, axis=2)
    corner_scale = scale[faces]
    centroid_scale = corner_scale.mean(axis=1, keepdims=True)
    far = ((reach > centroid_scale) & (reach > corner_scale)).all(axis=1)
    return far & ~sliver_faces(vertices, faces)


def sliver_faces(vertices: npt.ArrayLike, faces: npt.ArrayLike, sine: float = 1e-8) -> npt.NDArray[np.bool_]:
    """Mask (n,) of faces with an angle whose sine is at most ``sine`` (zero-area faces included).

    Their angles are rounding noise, so neither a Delaunay test nor a
    cotangent weight means anything on them.
    """
    corners = np.asarray(vertices, dtype=np.float64)[faces]
    sides = corners[:, [1, 2, 0]] - corners
    lengths = np.linalg.norm(sides, axis=2)
    doubled = 2.0 * triangles.area(corners)
    # The smallest angle faces the shortest side: its sine is twice the
    # area over the product of the two longer sides.
    longer = np.sort(lengths, axis=1)[:, 1:].prod(axis=1)
    return ~(doubled > sine * longer)


def split_faces(faces: npt.ArrayLike, mask: npt.ArrayLike, centres: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Replace each masked face (a, b, c) by (a, b, x), (b, c, x), (c, a, x), x its entry of ``centres``."""
    chosen = faces[mask]
    x = np.asarray(centres, dtype=np.int64)
    fans = np.stack(
        [
            np.stack([chosen[:, 0], chosen[:, 1], x], 1),
            np.stack([chosen[:, 1], chosen[:, 2], x], 1),
            np.stack([chosen[:, 2], chosen[:, 0], x], 1),
        ],
        axis=1,
    ).reshape(-1, 3)
    return np.concatenate([faces[~mask], fans])


def relax_edges(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, fixed_edges: npt.ArrayLike | None = None, max_sweeps: int = 100
) -> npt.NDArray[np.int64]:
    """Swap interior edges of a patch until no opposite vertex lies inside a circumsphere.

    The edge (a, b) of the triangles (a, b, c) and (b, a, d) is swapped for
    (c, d) when d lies inside the circumsphere of (a, b, c) (the sphere with
    the triangle's circumcircle as a great circle; Liepa 2003, section 4)
    and the angles at c and d sum to more than pi; in the plane both are
    the Delaunay test, off it the second keeps a swap from being undone.
    Each sweep swaps, all at once,
    a set of violating edges no two of which share a triangle (an edge is
    taken when it is the worst violator of both its triangles), and never
    creates an edge that already exists.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (p, 3) int
        The patch; edges used once (the loop) are never swapped.
    fixed_edges : (q, 2) int, optional
        Further existing edges that a swap must not create.
    max_sweeps : int
        Bound on the sweeps, a safeguard: off the plane, termination is not
        proven (no swap is ever undone, but longer cycles are not ruled out).

    Returns
    -------
    (p, 3) int64
        The relaxed faces, wound as the input.
    """
    faces = np.array(faces, dtype=np.int64)
    fixed = _edge_array(fixed_edges)
    n = int(max(faces.max(initial=-1), fixed.max(initial=-1))) + 1
    for _ in range(max_sweeps):
        swap = _swaps(vertices, faces, fixed, n)
        if swap is None:
            break
        f1, f2, a, b, c, d = swap
        # (a, b, c) + (b, a, d) -> (c, a, d) + (d, b, c): the quad's
        # outer half-edges keep their direction, so the winding is kept.
        faces[f1] = np.stack([c, a, d], axis=1)
        faces[f2] = np.stack([d, b, c], axis=1)
    return faces


def _swaps(vertices: npt.NDArray[np.float64], faces: npt.NDArray[np.int64], fixed: npt.NDArray[np.int64], n: int):
    """One sweep's independent set of edge swaps, or None: (f1, f2, a, b, c, d) arrays."""
    half = topology.directed_edges(faces)
    opposite = faces[:, [2, 0, 1]].ravel()
    keys = half[:, 0] * n + half[:, 1]
    order = np.argsort(keys)
    twin_keys = half[:, 1] * n + half[:, 0]
    where = np.minimum(np.searchsorted(keys[order], twin_keys), len(keys) - 1)
    has_twin = keys[order][where] == twin_keys
    edge = np.flatnonzero(has_twin & (half[:, 0] < half[:, 1]))
    if not len(edge):
        return None
    twin = order[where[edge]]
    a, b = half[edge, 0], half[edge, 1]
    c, d = opposite[edge], opposite[twin]
    centre, radius = circumsphere(vertices[a], vertices[b], vertices[c])
    # Relative margin: cocircular quads (a regular grid) are left alone
    # instead of being swapped back and forth.
    violation = 1.0 - np.linalg.norm(vertices[d] - centre, axis=1) / radius
    # Slivers are left as they are: they only arise on a zero-length loop
    # edge, which every triangle on it shares, so a swap would not end them.
    sliver = sliver_faces(vertices, faces)
    violation[sliver[edge // 3] | sliver[twin // 3] | ~np.isfinite(radius)] = -np.inf
    # The sphere test is one-sided: off the plane, the swapped edge can fail
    # it too and the swap be undone on the next sweep, forever. Requiring
    # also that the angles opposite the edge sum to more than pi (the same
    # test in the plane) forbids that: the four corner angles of a skew
    # quadrilateral sum to less than 2 pi, so the new edge's sum is below pi.
    opposite_angles = _angle(vertices[a], vertices[c], vertices[b]) + _angle(vertices[a], vertices[d], vertices[b])
    existing = np.unique(np.concatenate([topology.edge_keys(half, n), topology.edge_keys(fixed, n)]))
    new_keys = topology.edge_keys(np.stack([c, d], axis=1), n)
    ok = (violation > 1e-9) & (opposite_angles > np.pi + 1e-9) & (c != d) & ~np.isin(new_keys, existing)
    candidates = np.flatnonzero(ok)
    if not len(candidates):
        return None
    # Independent set: rank the candidates by violation (unique ranks) and
    # take those that are the top-ranked candidate of both their faces.
    f1, f2 = edge[candidates] // 3, twin[candidates] // 3
    rank = np.empty(len(candidates), dtype=np.int64)
    rank[np.argsort(violation[candidates], kind="stable")] = np.arange(len(candidates))
    top = np.full(len(faces), -1, dtype=np.int64)
    np.maximum.at(top, f1, rank)
    np.maximum.at(top, f2, rank)
    take = (top[f1] == rank) & (top[f2] == rank)
    # Two swaps may not create the same new edge.
    _, first = np.unique(new_keys[candidates[take]], return_index=True)
    chosen = candidates[np.flatnonzero(take)[first]]
    f1, f2 = edge[chosen] // 3, twin[chosen] // 3
    return f1, f2, a[chosen], b[chosen], c[chosen], d[chosen]


def _angle(a: npt.NDArray[np.float64], apex: npt.NDArray[np.float64], b: npt.NDArray[np.float64]):
    """Angle (t,) at ``apex`` between the directions to ``a`` and ``b``, rad."""
    u, v = a - apex, b - apex
    return np.arctan2(np.linalg.norm(np.cross(u, v), axis=1), np.einsum("ij,ij->i", u, v))


def circumsphere(
    a: npt.ArrayLike, b: npt.ArrayLike, c: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Centre (t, 3) and radius (t,) of the smallest sphere through each triangle's corners (inf if degenerate)."""
    u, v = b - a, c - a
    w = np.cross(u, v)
    ww = np.einsum("ij,ij->i", w, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = (
            np.einsum("ij,ij->i", u, u)[:, None] * np.cross(v, w)
            + np.einsum("ij,ij->i", v, v)[:, None] * np.cross(w, u)
        ) / (2.0 * ww[:, None])
        radius = np.linalg.norm(offset, axis=1)
    radius = np.where(ww > 0, radius, np.inf)
    return a + np.nan_to_num(offset), radius


# --- fairing ---------------------------------------------------------------------------


def fair_patch(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, free: npt.ArrayLike, weights: str = "cotangent", rounds: int = 3
) -> npt.NDArray[np.float64]:
    """Move the free vertices so that the mesh is biharmonic over them.

    Solves ``(L^2 x)_i = 0`` for every free vertex i with scipy.sparse, all
    other vertices fixed, with ``L`` the discrete Laplacian of
    :func:`laplacian`. The rows of ``L^2`` at the free vertices reach two
    edges out: the loop and one ring of the mesh around it are the fixed
    boundary condition, and they fix both the position and the slope of the
    patch at its rim, so that the patch bulges with the surface around it (a
    plain Laplacian, ``L x = 0``, spans a minimal, flat membrane). The
    cotangent operator depends on the shape it fairs and the patch starts
    flat, so the first solve uses Liepa's scale-dependent umbrella and each
    further one the cotangent operator of the previous result.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (n, 3) int
        The whole mesh, patch included (only the faces within two rings of
        the free vertices are read).
    free : (f,) int
        Vertices to move: the patch's interior vertices.
    weights : {"cotangent", "uniform", "scale"}
        See :func:`laplacian`.
    rounds : int
        Cotangent solves after the first one (ignored for the other weights,
        which do not depend on the geometry: one solve).

    Returns
    -------
    (m, 3) float64
        A copy of ``vertices`` with the free vertices moved.
    """
    vertices = np.array(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    free = np.unique(np.asarray(free, dtype=np.int64))
    if not len(free):
        return vertices
    local_faces, local_vertices = _two_rings(faces, len(vertices), free)
    renumber = np.full(len(vertices), -1, dtype=np.int64)
    renumber[local_vertices] = np.arange(len(local_vertices))
    # Coincident vertices (a zero-length edge of a decimated mesh) each see
    # half a star, like a boundary vertex, and their Laplacians would push
    # the patch away: the operator is built on the welded mesh.
    group = _coincident_groups(vertices[local_vertices], renumber[local_faces])
    tri = group[renumber[local_faces]]
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 2] != tri[:, 0])]
    n_groups = int(group.max()) + 1
    _, representative = np.unique(group, return_index=True)  # first member of each group
    is_free = np.ones(n_groups, dtype=bool)
    is_free[group[~np.isin(local_vertices, free)]] = False
    moving, fixed = np.flatnonzero(is_free), np.flatnonzero(~is_free)
    members = np.flatnonzero(is_free[group])
    # The cotangent operator is only as good as the geometry it is taken
    # from, and the patch starts flat: the first solve uses the
    # geometry-free scale weights, the next ones the cotangents of the
    # previous result.
    plan = [weights] if weights != "cotangent" else ["scale"] + ["cotangent"] * max(1, rounds)
    for kind in plan:
        points = vertices[local_vertices[representative]]
        operator = laplacian(points, tri, kind)
        rows = operator[moving] @ operator
        rhs = -(rows[:, fixed] @ points[fixed])
        solution = np.asarray(sparse_linalg.spsolve(rows[:, moving].tocsc(), rhs)).reshape(-1, 3)
        slot = np.full(n_groups, -1, dtype=np.int64)
        slot[moving] = np.arange(len(moving))
        vertices[local_vertices[members]] = solution[slot[group[members]]]
    return vertices


def _coincident_groups(points: npt.NDArray[np.float64], faces: npt.NDArray[np.int64], relative: float = 1e-6):
    """Group label (v,) of each vertex, one per cluster of vertices closer than ``relative`` times the mean edge."""
    edges = topology.directed_edges(faces)
    mean_edge = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1).mean() if len(edges) else 0.0
    pairs = spatial.cKDTree(points).query_pairs(relative * mean_edge, output_type="ndarray")
    n = len(points)
    graph = sparse.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = csgraph.connected_components(graph, directed=False)
    return labels.astype(np.int64)


def _two_rings(faces: npt.NDArray[np.int64], n_vertices: int, free: npt.ArrayLike):
    """Faces at the free vertices or their neighbours, and the vertices (sorted) they use."""
    near = np.zeros(n_vertices, dtype=bool)
    near[free] = True
    touching = near[faces].any(axis=1)
    near[faces[touching].ravel()] = True
    local_faces = faces[near[faces].any(axis=1)]
    return local_faces, np.unique(local_faces)


def laplacian(points: npt.ArrayLike, faces: npt.ArrayLike, weights: str = "cotangent") -> sparse.csr_matrix:
    """Sparse discrete Laplacian (v, v) of a mesh, rows summing to zero.

    Parameters
    ----------
    points : (v, 3) float
    faces : (n, 3) int
    weights : {"cotangent", "uniform", "scale"}
        ``"cotangent"``: the Laplace-Beltrami operator ``A^-1 (W - D)`` with
        cotangent weights ``W`` (bounded as :func:`_half_cotangents` says;
        a negative sum, from two obtuse opposite angles, is dropped so the
        operator stays well posed) and ``A`` the barycentric vertex areas;
        it reproduces the curvature of a smooth surface best. ``"uniform"``: the umbrella ``D^-1 W - I``, ``W = 1``
        on every edge. ``"scale"``: the same with ``W = 1 / length``
        (Liepa's scale-dependent umbrella). ``D`` is the diagonal of the
        row sums of ``W``.
    """
    half = topology.directed_edges(faces)
    n = len(points)
    if weights == "cotangent":
        w = _half_cotangents(points, faces)
    elif weights == "uniform":
        w = np.ones(len(half))
    elif weights == "scale":
        w = 1.0 / np.maximum(np.linalg.norm(points[half[:, 0]] - points[half[:, 1]], axis=1), 1e-300)
    else:
        raise ValueError(f"weights must be 'cotangent', 'uniform' or 'scale', got {weights!r}")
    # Both directions of every half-edge, so that W is symmetric; the two
    # faces of an interior edge add their halves.
    rows = np.concatenate([half[:, 0], half[:, 1]])
    cols = np.concatenate([half[:, 1], half[:, 0]])
    matrix = sparse.coo_matrix((np.concatenate([w, w]), (rows, cols)), shape=(n, n)).tocsr()
    matrix.sum_duplicates()
    matrix.data = np.maximum(matrix.data, 0.0)
    if weights == "cotangent" and matrix.nnz:
        # A vertex whose faces are all slivers would have an empty row and
        # make the system singular: every edge keeps a small uniform weight.
        matrix.data += 1e-6 * matrix.data.mean()
    total = np.asarray(matrix.sum(axis=1)).ravel()
    if weights == "cotangent":
        area = np.bincount(faces.ravel(), weights=np.repeat(face_areas(points, faces) / 3.0, 3), minlength=n)
        scale = 1.0 / np.maximum(area, 1e-12 * area.mean() + 1e-300)
    else:
        scale = np.divide(1.0, total, out=np.zeros(n), where=total > 0)
    return (sparse.diags(scale) @ (matrix - sparse.diags(total))).tocsr()


def _half_cotangents(points: npt.NDArray[np.float64], faces: npt.NDArray[np.int64]):
    """Half the cotangent of the angle opposite each half-edge (3n,), in directed_edges order.

    An acute angle below 11.3 degrees counts as 11.3 degrees (cotangent at
    most 5): the needles of a decimated CT mesh, next to a loop, would
    otherwise tie the patch to the mesh's local noise at the rim (faired
    vertices then fly off by many hole sizes). Obtuse angles keep their
    (negative) cotangent down to -1e4. A sliver (see :func:`sliver_faces`:
    a zero-length edge) gets zero: the fairing treats it as a slit.
    """
    a, b, c = points[faces[:, 0]], points[faces[:, 1]], points[faces[:, 2]]
    corner = np.stack([c, a, b], axis=1)  # opposite (a, b), (b, c), (c, a)
    to_start = np.stack([a, b, c], axis=1) - corner
    to_end = np.stack([b, c, a], axis=1) - corner
    sine = np.linalg.norm(np.cross(to_start, to_end), axis=2)
    cosine = np.einsum("ijk,ijk->ij", to_start, to_end)
    lengths = np.linalg.norm(to_start, axis=2) * np.linalg.norm(to_end, axis=2)
    cotangent = np.minimum(cosine / np.maximum(sine, np.maximum(1e-4 * lengths, 1e-300)), 5.0)
    cotangent[sliver_faces(points, faces)] = 0.0
    return 0.5 * cotangent.ravel()


# --- the whole job ------------------------------------------------------------------------


def fill_holes(
    vertices: npt.ArrayLike,
    faces: npt.ArrayLike,
    loops: Sequence[npt.ArrayLike] | None = None,
    max_loop_vertices: int = MAX_LOOP_VERTICES,
    refine: bool = True,
    fair: bool = True,
    alpha: float = ALPHA,
    weights: str = "cotangent",
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], dict]:
    """Fill every boundary loop of a mesh with a triangulated, refined, faired patch.

    Parameters
    ----------
    vertices : (m, 3) float
        Coordinates, any length unit.
    faces : (n, 3) int
    loops : list of (k,) int, optional
        The loops to fill, each in the winding direction of the boundary
        half-edges; by default :func:`topology.boundary_loops` (all holes).
    max_loop_vertices : int
        Longer loops are refused. Loops longer than
        ``DIHEDRAL_MAX_VERTICES`` are triangulated by area alone before
        refinement and fairing, because the dihedral weight's cost (about
        twice the area weight's) grows as k^3.
    refine, fair : bool
        Run :func:`refine_patch` and :func:`fair_patch` (both on by
        default); off gives the bare triangulations.
    alpha : float
        Density factor of :func:`refine_patch`.
    weights : str
        Laplacian weights of :func:`fair_patch`.

    Returns
    -------
    vertices : (m + t, 3) float64
        The input vertices followed by the new patch vertices, loop by loop.
    faces : (n + a, 3) int64
        The input faces followed by the patch faces, loop by loop.
    report : dict
        ``holes`` (loops filled), ``faces_added``, ``vertices_added``,
        ``patch_area`` (sum over the patches, in the unit squared), and
        ``loops``: one dict per loop in the order filled, with ``loop`` (its
        index in ``loops``), ``loop_vertices``, ``faces_added``,
        ``vertices_added``, ``patch_area`` and ``weight`` ("dihedral" or
        "area", the triangulation weight used).

    Raises
    ------
    ValueError
        For a loop with fewer than 3 vertices, a repeated vertex (a
        self-touching loop), more than ``max_loop_vertices`` vertices, an
        edge that is not a boundary half-edge of the mesh in the loop's
        direction, or no non-degenerate triangulation. The message names the
        loop's index, length and the position of its first vertex.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    n_vertices = len(vertices)
    if loops is None:
        loops = topology.boundary_loops(faces, n_vertices)
    loops = [np.asarray(loop, dtype=np.int64) for loop in loops]
    _require_all_fillable(vertices, loops, max_loop_vertices)
    edge_faces = loop_edge_faces(faces, n_vertices, loops)
    normals = face_normals(vertices, faces)
    for index, (loop, owner) in enumerate(zip(loops, edge_faces)):
        if (owner < 0).any():
            raise _loop_error(vertices, loop, index, "is not a boundary loop in the mesh's winding direction")
    edges = unique_edges(faces, n_vertices)
    scale = vertex_scale(vertices, faces, edges)
    # Chords to avoid join two vertices of one loop; only edges between loop
    # vertices can be one, of the mesh or of an earlier patch (two loops may
    # share a vertex), so those are kept aside once.
    between_loops = [_edges_among_loops(edges, loops, n_vertices)]
    new_points, patches, entries = [], [], []
    n_points = n_vertices
    for index, (loop, owner) in enumerate(zip(loops, edge_faces)):
        weight = "dihedral" if len(loop) <= DIHEDRAL_MAX_VERTICES else "area"
        chords = chords_among(np.concatenate(between_loops), loop, n_vertices)
        try:
            patch = triangulate_loop(vertices, loop, normals[owner], chords, weight)
        except ValueError as error:
            raise _loop_error(vertices, loop, index, f"cannot be filled: {error}") from None
        points = np.zeros((0, 3))
        if refine:
            # Refined on the loop's own vertices (local indices 0..k-1), so
            # the work does not grow with the size of the mesh.
            patch, points = _refine_on_loop(vertices, loop, patch, scale, alpha, chords, n_points)
        patch_edges = unique_edges(patch, n_points + len(points))
        between_loops.append(patch_edges[(patch_edges < n_vertices).all(axis=1)])
        new_points.append(points)
        patches.append(patch)
        n_points += len(points)
        entries.append(
            {
                "loop": index,
                "loop_vertices": len(loop),
                "faces_added": len(patch),
                "vertices_added": len(points),
                "weight": weight,
            }
        )
    all_points = np.concatenate([vertices, *new_points])
    out_faces = np.concatenate([faces, *patches]) if patches else faces.copy()
    if fair and n_points > n_vertices:
        all_points = fair_patch(all_points, out_faces, np.arange(n_vertices, n_points), weights)
    for entry, patch in zip(entries, patches):
        entry["patch_area"] = float(face_areas(all_points, patch).sum())
    report = {
        "holes": len(entries),
        "faces_added": int(sum(e["faces_added"] for e in entries)),
        "vertices_added": int(sum(e["vertices_added"] for e in entries)),
        "patch_area": float(sum(e["patch_area"] for e in entries)),
        "loops": entries,
    }
    return all_points, out_faces, report


def _require_all_fillable(vertices: npt.ArrayLike, loops: list[npt.NDArray[np.int64]], max_loop_vertices: int):
    """Raise the one-line ValueError for a loop that cannot be filled, or for holes that are too much work together."""
    for index, loop in enumerate(loops):
        _require_fillable(vertices, loop, index, max_loop_vertices)
    work = sum(float(len(loop)) ** 3 for loop in loops)
    if work > max_loop_vertices**3:
        raise ValueError(
            f"{len(loops)} holes of up to {max(len(loop) for loop in loops)} boundary vertices "
            f"are more work than one hole of {max_loop_vertices} (the sum of k^3 over the holes, "
            f"{work:.3g}, is over {max_loop_vertices**3:.3g}): close them in the segmentation, "
            "or decimate first"
        )


def _edges_among_loops(edges: npt.NDArray[np.int64], loops: list[npt.NDArray[np.int64]], n_vertices: int):
    """The edges (of ``edges``) whose two vertices both lie on the loops."""
    on_loops = np.zeros(n_vertices, dtype=bool)
    for loop in loops:
        on_loops[loop] = True
    return edges[on_loops[edges[:, 0]] & on_loops[edges[:, 1]]]


def _refine_on_loop(
    vertices: npt.NDArray[np.float64],
    loop: npt.NDArray[np.int64],
    patch: npt.NDArray[np.int64],
    scale: npt.NDArray[np.float64],
    alpha: float,
    chords: npt.NDArray[np.int64],
    first_new: int,
):
    """:func:`refine_patch` on a loop's vertices alone; returns the patch (global indices) and its new points."""
    k = len(loop)
    local = np.full(int(max(patch.max(), chords.max(initial=-1))) + 1, -1, dtype=np.int64)
    local[loop] = np.arange(k)
    points, local_patch, _ = refine_patch(vertices[loop], local[patch], scale[loop], alpha, local[chords])
    to_global = np.concatenate([loop, first_new + np.arange(len(points) - k)])
    return to_global[local_patch], points[k:]


def face_areas(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Area (n,) of each face, in the unit squared."""
    return triangles.area(np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)])


def _require_fillable(vertices: npt.ArrayLike, loop: npt.NDArray[np.int64], index: int, max_loop_vertices: int):
    """Raise the one-line ValueError for a loop that is too short, too long or self-touching."""
    k = len(loop)
    if k < 3:
        raise _loop_error(vertices, loop, index, "cannot be filled: a loop needs at least 3 vertices")
    if k > max_loop_vertices:
        raise _loop_error(vertices, loop, index, f"is longer than the limit of {max_loop_vertices} vertices")
    if len(np.unique(loop)) < k:
        raise _loop_error(vertices, loop, index, "touches itself (a vertex appears twice): repair the mesh first")


def _loop_error(vertices: npt.ArrayLike, loop: npt.NDArray[np.int64], index: int, what: str):
    """A ValueError naming a loop by its index, length and first vertex's position."""
    where = ""
    if len(loop):
        x, y, z = np.asarray(vertices, dtype=np.float64)[loop[0]]
        where = f" at ({x:.6g}, {y:.6g}, {z:.6g})"
    return ValueError(f"hole {index} ({len(loop)} boundary vertices{where}) {what}")
