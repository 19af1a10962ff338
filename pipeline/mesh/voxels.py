"""Voxel kernels shared by the stages: an exact parity voxelizer and a manifold marching-cubes surface.

:func:`voxelize` samples a closed mesh at the voxel centres of a regular
grid (:func:`grid_for`) with an exact parity (ray-crossing) test, column by
column; the count of inside voxels times ``h**3`` is an unbiased estimate of
the solid's volume. :func:`make_well_composed` removes the diagonal-only
contacts of a binary mask, so that :func:`surface_from_voxels` (marching
cubes at level 0.5, no smoothing) gives a closed, consistently and
outwardly wound 2-manifold.

Used by :mod:`pipeline.mesh.ct_like` and :mod:`pipeline.stages.sample_ct` (a
CT-like specimen), :mod:`pipeline.mesh.distance_field` and
:mod:`pipeline.mesh.layers` (the sign of the distance field of the trabecular
core) and :mod:`pipeline.mesh.segmentation` (the surface of a label). Units are
mm throughout; ``h`` is the voxel edge.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import massprops
from skimage import measure

if TYPE_CHECKING:
    import numpy.typing as npt

#: Empty voxel layers around the solid on every side of the grid.
PAD_VOXELS = 2

#: Fraction of a voxel by which the grid is shifted off the lattice of round
#: numbers, per axis. Mesh coordinates are round numbers or single-precision
#: values (dyadic rationals); voxel centres offset by these irrational-looking
#: fractions essentially never lie exactly on a vertex, an edge or a face, and
#: where one does the tie rule of :func:`_edge_sign` still counts consistently.
GRID_OFFSET = np.array([0.000414213562373, 0.000732050807569, 0.000236067977500])

#: Crossing tests (triangle, column) evaluated per chunk, to bound memory.
_CHUNK_PAIRS = 1 << 20


# --- voxelize ----------------------------------------------------------------------


def grid_for(
    vertices_mm: npt.ArrayLike, voxel_mm: float, pad: int = PAD_VOXELS
) -> tuple[npt.NDArray[np.float64], tuple[int, int, int]]:
    """Origin and shape of the voxel grid around a mesh.

    Parameters
    ----------
    vertices_mm : (m, 3) float
    voxel_mm : float
        Voxel edge h, mm.
    pad : int
        Empty voxel layers beyond the bounding box on every side.

    Returns
    -------
    origin_mm : (3,) float64
        Centre of voxel [0, 0, 0]: a multiple of h, less ``pad`` voxels, plus
        :data:`GRID_OFFSET` (so the grid depends only on the bounding box).
    shape : tuple of 3 int
    """
    low = np.asarray(vertices_mm, dtype=np.float64).min(axis=0)
    high = np.asarray(vertices_mm, dtype=np.float64).max(axis=0)
    origin = (np.floor(low / voxel_mm) - pad + GRID_OFFSET) * voxel_mm
    shape = np.ceil((high - origin) / voxel_mm).astype(np.int64) + 1 + pad
    return origin, tuple(int(n) for n in shape)


def grid_voxel_count(vertices_mm: npt.ArrayLike, voxel_mm: float, pad: int = PAD_VOXELS) -> float:
    """Voxels of :func:`grid_for`'s grid, as a float: a size check that cannot overflow (inf for a tiny voxel).

    At most one voxel more per axis than the grid's own shape (an upper bound of its product).
    """
    extent = np.ptp(np.asarray(vertices_mm, dtype=np.float64), axis=0)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        per_axis = extent / float(voxel_mm) + 2 * pad + 3
        total = float(np.prod(per_axis))
    return total if np.isfinite(total) else float("inf")


def voxelize(
    vertices_mm: npt.ArrayLike, faces: npt.ArrayLike, voxel_mm: float
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.float64]]:
    """Binary occupancy of a closed mesh at the voxel centres of a regular grid.

    A voxel is inside when its centre is: along every column of centres
    parallel to z, the surface is crossed an even number of times, and the
    centres between the first and second crossing, the third and fourth, and
    so on are inside (parity rule). Every crossing is computed exactly (up to
    rounding) from the triangles, so the count of inside voxels times ``h**3``
    is an unbiased estimate of the volume (its mean over grid shifts is the
    volume), with no systematic surface layer as in fill-after-surface
    voxelization (trimesh's ``voxelize`` then ``fill`` adds about 3.6 % on an
    ossicle at 0.02 mm).

    A column through an edge or a vertex is counted once, or not at all where
    the surface only touches it (see :func:`_edge_sign`); a centre exactly on
    a face that is not vertical is outside (crossings are compared strictly).
    Both cases need a centre exactly on the surface, which the grid offset
    :data:`GRID_OFFSET` makes as good as impossible for real meshes.

    Parameters
    ----------
    vertices_mm : (m, 3) float
        A closed mesh (any winding; parity does not need it).
    faces : (n, 3) int
    voxel_mm : float
        Voxel edge h, mm.

    Returns
    -------
    occupancy : (nx, ny, nz) bool
        ``occupancy[i, j, k]`` is the voxel centred at
        ``origin_mm + h * (i, j, k)``; at least :data:`PAD_VOXELS` empty
        layers on every side.
    origin_mm : (3,) float64
        Centre of voxel [0, 0, 0].

    Raises
    ------
    ValueError
        A column crossed an odd number of times: the mesh is not closed.
    """
    vertices_mm = np.asarray(vertices_mm, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        raise ValueError("no faces to voxelize")
    origin, shape = grid_for(vertices_mm, voxel_mm)
    nx, ny, nz = shape
    # In grid units the column (i, j) is the vertical line x = i, y = j and
    # voxel k is centred at z = k.
    grid = (vertices_mm - origin) / voxel_mm
    columns, heights = [], []
    for tri in _triangle_chunks(grid[faces]):
        column, height = _column_crossings(tri, ny)
        columns.append(column)
        heights.append(height)
    column = np.concatenate(columns)
    height = np.concatenate(heights)
    order = np.lexsort((height, column))
    column, height = column[order], height[order]
    starts = np.flatnonzero(np.r_[True, column[1:] != column[:-1]])
    counts = np.diff(np.r_[starts, len(column)])
    if (counts % 2).any():
        raise ValueError(
            f"{int((counts % 2).sum())} voxel columns cross the surface an odd number of times: mesh not closed"
        )
    # Sorted crossings pair up within each column (counts are even), so the
    # entries and exits alternate along the whole sorted array.
    enter, leave, col = height[0::2], height[1::2], column[0::2]
    first = np.floor(enter).astype(np.int64) + 1
    last = np.ceil(leave).astype(np.int64) - 1
    keep = first <= last
    first, last, col = first[keep], last[keep], col[keep]
    # A difference array along z: +1 where an inside run starts, -1 after it
    # ends; runs of one column are disjoint, so the running sum is 0 or 1.
    step = np.zeros(nx * ny * (nz + 1), dtype=np.int8)
    np.add.at(step, col * (nz + 1) + first, 1)
    np.add.at(step, col * (nz + 1) + last + 1, -1)
    occupancy = np.cumsum(step.reshape(nx, ny, nz + 1), axis=2, dtype=np.int8)[:, :, :nz] > 0
    return occupancy, origin


def _triangle_chunks(tri: npt.NDArray[np.float64]):
    """Split (n, 3, 3) triangles into runs that test about _CHUNK_PAIRS columns each."""
    pairs = np.cumsum(_column_box_sizes(tri).prod(axis=1))
    chunk = np.maximum(pairs - 1, 0) // _CHUNK_PAIRS
    bounds = np.r_[0, np.flatnonzero(np.diff(chunk)) + 1, len(tri)]
    for start, stop in zip(bounds[:-1], bounds[1:]):
        yield tri[start:stop]


def _column_box_sizes(tri: npt.NDArray[np.float64]):
    """(n, 2) numbers of columns (x, y) that the xy bounding box of each triangle covers."""
    low = np.ceil(tri[:, :, :2].min(axis=1))
    high = np.floor(tri[:, :, :2].max(axis=1))
    return np.maximum(high - low + 1, 0).astype(np.int64)


def _column_crossings(tri: npt.NDArray[np.float64], ny: int):
    """Columns that cross each triangle and the z of the crossing.

    Parameters
    ----------
    tri : (n, 3, 3) float
        Triangles in grid units (columns at integer x, y).
    ny : int
        Columns along y (column id = i * ny + j).

    Returns
    -------
    column : (c,) int64
    height : (c,) float64
        z of the crossing, grid units.
    """
    low = np.ceil(tri[:, :, :2].min(axis=1)).astype(np.int64)
    size = _column_box_sizes(tri)
    per_triangle = size.prod(axis=1)
    owner = np.repeat(np.arange(len(tri)), per_triangle)
    # Position of each (triangle, column) pair inside its triangle's box.
    offset = np.arange(len(owner)) - np.repeat(np.cumsum(per_triangle) - per_triangle, per_triangle)
    i = low[owner, 0] + offset // size[owner, 1]
    j = low[owner, 1] + offset % size[owner, 1]
    corners = tri[owner]
    point = np.stack([i, j], axis=1).astype(np.float64)
    # w[k]: twice the signed area of (point, next, next-but-one corner), the
    # barycentric weight of corner k; its sign says on which side of the edge
    # opposite corner k the column runs.
    w = np.stack(
        [_edge_sign(corners[:, (k + 1) % 3, :2], corners[:, (k + 2) % 3, :2], point) for k in range(3)], axis=1
    )
    sign = np.sign(w[:, :, 1])
    inside = (sign[:, 0] == sign[:, 1]) & (sign[:, 1] == sign[:, 2]) & (sign[:, 0] != 0)
    weight = w[inside, :, 0]
    height = (weight * corners[inside, :, 2]).sum(axis=1) / weight.sum(axis=1)
    return i[inside] * ny + j[inside], height


def _edge_sign(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], p: npt.NDArray[np.float64]):
    """Signed doubled area of (p, a, b) and its sign with a consistent tie rule.

    Parameters
    ----------
    a, b : (c, 2) float
        Edge ends (projected to xy).
    p : (c, 2) float
        Column positions.

    Returns
    -------
    (c, 2) float64
        Column 0 the value ``(b - a) x (p - a)``, column 1 its sign in
        {-1, 0, +1}, never 0 unless the edge has zero length.

    Notes
    -----
    Two triangles that share an edge must agree on which side of it a column
    passes, or a column through the edge is counted twice or not at all. So
    the value is computed with the ends in a canonical order (lexicographic
    in x, y) and negated for the other order: both triangles compute the same
    floating-point number. A column exactly on the line (value 0) is taken as
    moved by an infinitesimal (eps, eps**2), the simulation of simplicity: the
    sign is then that of ``-(b_y - a_y)`` or, for an edge parallel to x, of
    ``b_x - a_x``, so columns through edges and vertices are counted once.
    """
    swap = (a[:, 0] > b[:, 0]) | ((a[:, 0] == b[:, 0]) & (a[:, 1] > b[:, 1]))
    lo = np.where(swap[:, None], b, a)
    hi = np.where(swap[:, None], a, b)
    d = hi - lo
    value = d[:, 0] * (p[:, 1] - lo[:, 1]) - d[:, 1] * (p[:, 0] - lo[:, 0])
    tie = np.where(d[:, 1] != 0, -np.sign(d[:, 1]), np.sign(d[:, 0]))
    sign = np.where(value != 0, np.sign(value), tie)
    flip = np.where(swap, -1.0, 1.0)
    return np.stack([value * flip, sign * flip], axis=1)


# --- surface -------------------------------------------------------------------------


def make_well_composed(occupancy: npt.ArrayLike) -> tuple[npt.NDArray[np.bool_], int]:
    """Add voxels until no two voxels (or two gaps) touch only along an edge or at a corner.

    Marching cubes is ambiguous exactly where a 2x2 square of voxels around
    a lattice edge is set on one diagonal only, or a 2x2x2 block has only two
    opposite corners set (or unset). At level 0.5 on a binary mask the
    ambiguity is a tie, and skimage's Lewiner tables then give non-manifold
    edges (four triangles on one edge). A mask without these patterns is
    "well-composed" and its marching-cubes surface is a 2-manifold. Each
    pattern is removed by setting one of its unset voxels (the first in a
    fixed order), which joins what touched diagonally rather than cutting it
    apart, so thin parts stay connected; setting voxels can only add
    patterns elsewhere a finite number of times, so the loop ends. On a
    smooth solid sampled finer than its features the patterns are rare (a
    half-space has none), so the volume changes by a few voxels.

    Parameters
    ----------
    occupancy : (nx, ny, nz) bool

    Returns
    -------
    mask : (nx, ny, nz) bool
        ``occupancy`` with voxels added (a copy).
    added : int
        Number of voxels set.
    """
    mask = np.array(occupancy, dtype=bool, copy=True)
    before = int(mask.sum())
    # The first sweep covers the whole grid; each later one only the box
    # around what the sweep before it changed, grown by _SWEEP_REACH voxels:
    # a pattern left after a sweep holds a voxel that sweep set (it would
    # have been fixed otherwise), and one sweep's ten sequential fixes move
    # at most one voxel each, so the box sees every pattern the whole grid
    # would, in the same order: the same mask, bit for bit. On the
    # CT-like specimen's bones the second sweep (the one that finds nothing)
    # then costs nothing instead of 0.4 s.
    box = tuple(slice(0, n) for n in mask.shape)
    while True:
        view = mask[box]
        previous = view.copy()
        changed = False
        for axes in ((0, 1), (0, 2), (1, 2)):
            changed |= _fill_edge_contacts(view, axes)
        changed |= _fill_corner_contacts(view)
        if not changed:
            return mask, int(mask.sum()) - before
        low, high = _changed_box(previous, view)
        box = tuple(
            slice(max(b.start + lo - _SWEEP_REACH, 0), min(b.start + hi + 1 + _SWEEP_REACH, n))
            for b, lo, hi, n in zip(box, low, high, mask.shape)
        )


#: Voxels by which :func:`make_well_composed` grows the box of a sweep's
#: changes for the next sweep: one sweep makes 10 fixes in sequence (two per
#: plane orientation, four corner orientations), each within one voxel of
#: an earlier change; 12 leaves a margin.
_SWEEP_REACH = 12


def _changed_box(before: npt.NDArray[np.bool_], after: npt.NDArray[np.bool_]):
    """Inclusive (low, high) index corners of the voxels that differ between two equal-shaped masks."""
    differ = before != after
    spans = [np.flatnonzero(differ.any(axis=tuple(k for k in range(3) if k != axis))) for axis in range(3)]
    return [span[0] for span in spans], [span[-1] for span in spans]


def _corner_view(mask: npt.NDArray[np.bool_], offset: tuple[int, int, int]):
    """The view of ``mask`` shifted by ``offset`` (3 of 0/1) over all 2x2x2 block origins."""
    n = mask.shape
    return mask[tuple(slice(o, n[k] - 1 + o) for k, o in enumerate(offset))]


def _square_view(mask: npt.NDArray[np.bool_], axes: tuple[int, int], offset: tuple[int, int]):
    """The view of ``mask`` shifted by ``offset`` (2 of 0/1) along ``axes`` over all 2x2 square origins."""
    index = [slice(None)] * 3
    for axis, o in zip(axes, offset):
        index[axis] = slice(o, mask.shape[axis] - 1 + o)
    return mask[tuple(index)]


def _fill_edge_contacts(mask: npt.NDArray[np.bool_], axes: tuple[int, int]):
    """Set a voxel in every 2x2 square (in the plane of ``axes``) that is set on one diagonal only.

    Returns True if a voxel was set.
    """
    changed = False
    # Squares (a b / c d) set on the diagonal a-d get b; those set on b-c get
    # a. The second pattern is looked for after the first is fixed (the views
    # share the mask), so no square gets two voxels.
    for pair, fill in ((((0, 0), (1, 1)), (1, 0)), (((1, 0), (0, 1)), (0, 0))):
        others = [o for o in ((0, 0), (1, 0), (0, 1), (1, 1)) if o not in pair]
        lonely = _square_view(mask, axes, pair[0]) & _square_view(mask, axes, pair[1])
        lonely &= ~_square_view(mask, axes, others[0]) & ~_square_view(mask, axes, others[1])
        if lonely.any():
            _square_view(mask, axes, fill)[...] |= lonely
            changed = True
    return changed


_CORNERS = [(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)]


def _fill_corner_contacts(mask: npt.NDArray[np.bool_]):
    """Set a voxel in every 2x2x2 block whose only set (or only unset) voxels are two opposite corners."""
    count = _corner_counts(mask)
    changed = False
    for corner in _CORNERS[:4]:
        opposite = tuple(1 - o for o in corner)
        here, there = _corner_view(mask, corner), _corner_view(mask, opposite)
        lonely = (count == 2) & here & there
        gaps = (count == 6) & ~here & ~there
        if lonely.any() or gaps.any():
            # Join two lonely voxels through a face neighbour of the first; fill one of two lonely gaps.
            neighbour = (1 - corner[0], corner[1], corner[2])
            _corner_view(mask, neighbour)[...] |= lonely
            here |= gaps
            changed = True
            count = _corner_counts(mask)
    return changed


def _corner_counts(mask: npt.NDArray[np.bool_]):
    """Set voxels of every 2x2x2 block (int8), as separable pair sums: 3 additions instead of 7 and 8 casts."""
    count = mask.astype(np.int8)
    count = count[1:] + count[:-1]
    count = count[:, 1:] + count[:, :-1]
    return count[:, :, 1:] + count[:, :, :-1]


def surface_from_voxels(
    occupancy: npt.ArrayLike, origin_mm: npt.ArrayLike, voxel_mm: float
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Marching-cubes surface of a binary mask: closed, outward, stair-stepped.

    Parameters
    ----------
    occupancy : (nx, ny, nz) bool
        Voxels as returned by :func:`voxelize`; made well-composed first
        (:func:`make_well_composed`) so that the surface is a 2-manifold.
    origin_mm : (3,) float
        Centre of voxel [0, 0, 0], mm.
    voxel_mm : float
        Voxel edge h, mm.

    Returns
    -------
    vertices_mm : (m, 3) float64
        On the midpoints of lattice edges between a set and an unset voxel
        (level 0.5 of a 0/1 field, no smoothing: the stair steps are kept).
    faces : (n, 3) int64
        Counter-clockwise seen from outside (positive signed volume).
    """
    mask, _ = make_well_composed(occupancy)
    # One more empty layer, so that voxels on the border still close up.
    mask = np.pad(mask, 1)
    if not mask.any():
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    # Marching cubes in index units gives exact half-integers; scaling in
    # float64 afterwards keeps the vertices on the lattice to the last bit.
    index, faces, _, _ = measure.marching_cubes(mask.astype(np.float32), level=0.5, allow_degenerate=False)
    vertices = np.asarray(origin_mm, dtype=np.float64) + (index.astype(np.float64) - 1.0) * voxel_mm
    faces = faces.astype(np.int64)
    volume, _, _ = massprops.volume_integrals(vertices, faces, vertices.mean(axis=0))
    if volume < 0:
        faces = faces[:, ::-1].copy()
    return vertices, faces
