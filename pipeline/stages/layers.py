"""Stage 04 layers: cortical shell and trabecular core of a bone (seed eq. 4.2).

Seed eq. 4.2 sets the cortical thickness ``t = f * cbrt(V)`` (f = 0.10 by
default, mm with mm^3). The trabecular core is every point of the bone at
least t from its surface; the cortical shell is the bone minus the core.
Both are written as closed meshes, and the two-density mass properties
(cortical 2.8, trabecular 1.5 mg/mm^3 by default, seed Table 4.2) come from
exact polyhedral integrals: the shell's are the bone's less the core's, the
combined body's ``rho_c * shell + rho_t * core``
(:func:`two_density_record`).

The core (:func:`core_mesh`)
----------------------------
On a grid of spacing h (default t/10):

1. inside/outside of every voxel centre by the exact parity voxelizer
   (:func:`pipeline.mesh.voxels.voxelize`);
2. a cheap bound of the distance d to the surface: the Euclidean distance
   transform from the outside voxels and the voxels nearest to samples of
   the surface (spacing <= h), e: ``e - 1.44 h <= d <= e + 0.87 h``, which
   settles the sign of ``d - t`` away from a band 2.3 h wide;
3. the exact point-to-triangle distance (:class:`SurfaceDistance`, a tree of
   oriented boxes walked for all points at once) where that sign is open,
   then at every other corner of every cell whose corners differ in sign:
   marching cubes reads nothing else, so its surface is the one of a fully
   exact field (``tests/test_layers.py`` checks it). Elsewhere ``+-2h``;
4. marching cubes (scikit-image, Lewiner) of ``d - t`` at 0, vertices
   recomputed in float64 on their grid edges, outward; values kept 1e-3 h
   from 0 so that no two vertices merge in the float32 of an STL file; the
   result is checked (every edge used twice and consistently, no pinched
   vertex, manifold3d NoError) and, should a tie of Lewiner's face test have
   produced duplicate faces, contoured again on a field jittered by 2**-20.

Measured (``benchmarks/bench_layers.py``, 2 cores). Relative errors of the
core volume, the shell mass and the combined mass (2.8/1.5); on a 20,480-face
icosphere (R = 1, f = 0.10, t = 0.161 mm) against the exact layers of the
polyhedron (its face planes moved in by t); on the CT-like malleus of the
benchmark (51,052 faces, t = 0.260 mm) against this method extrapolated to
h = 0 (a run at t/14 confirms the h^2 law: 0.53 of the t/10 error, 0.51
expected):

===========================  =======  =========  =========  =========
sphere                       time s   core       shell      combined
===========================  =======  =========  =========  =========
exact band, h = t/10         1.5      -2.2e-4    +3.1e-4    +8.2e-5
exact band, h = t/20         6.8      -5.5e-5    +7.9e-5    +2.1e-5
plain voxel EDT, h = t/10    0.4      -2.1e-2    +3.1e-2    +8.0e-3
plain voxel EDT, h = t/20    4.1      -1.1e-2    +1.6e-2    +4.3e-3
manifold3d level_set, t/10   4.6      -3.5e-4    +5.0e-4    +1.3e-4
===========================  =======  =========  =========  =========

===========================  =======  =========  =========  =========
CT-like malleus, 51k faces   time s   core       shell      combined
===========================  =======  =========  =========  =========
exact band, h = t/10         3.9      -5.8e-4    +4.4e-4    +1.4e-4
exact band, h = t/20         20       -1.4e-4    +1.1e-4    +3.6e-5
plain voxel EDT, h = t/10    1.4      -1.8e-2    +1.3e-2    +4.4e-3
plain voxel EDT, h = t/20    13.7     -7.3e-3    +5.5e-3    +1.8e-3
===========================  =======  =========  =========  =========

The plain distance transform of the voxel mask (the distance to the nearest
outside voxel centre, less h/2) is biased by 1-2 % on the core and converges
only like h; the exact band converges like h^2 and is 30 to 100 times more
accurate at the same h, for 3 to 4 times the time. ``level_set`` (marching
tetrahedra on a body-centred grid, here on the same field interpolated
trilinearly in a Python callback) is 1.6 times less accurate with 1.8 times
the triangles and costs more than the whole band method. h = t/10 keeps the
combined mass and moments within 2e-4 of converged at 4 s for a 50k-face
bone; t/20 buys a factor 4 for 5 times the time and 4 times the triangles.
The exact search was also tried as a cKDTree over triangle centroids with
centroid-sphere bounds (about 180 exact tests a point on the CT-like
malleus, whose decimated stair steps defeat plane bounds; 28 s) and as a
tree of axis-aligned boxes (7.6 s a bone): the oriented boxes, thin along
the surface's normal, prune best (4.5 s a bone; 12 exact tests a point on
the malleus, 1.1 on the sphere).

At f = 0.05 the grid h = t/10 has 8 times the voxels and the band 4 times
the points: about 20 s and 1.5 GB per OpenEar bone, and cores of 0.7-0.8 M
triangles. Stage 05, which needs such cores only as volume integrals for
Table 4.2, extrapolates them from two coarser grids instead
(:func:`core_integrals`: 4-5 s a bone, 4 times more accurate).

File wrapper: :func:`run` (``<bone>_core.stl``, ``<bone>_shell.stl``,
``report.json``, ``manifest.json``); :func:`run_specimen` reads stage 03.
"""

from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ..core import files, progress
from ..mesh import massprops, topology, voxels
from ..core.errors import UserError, warn
from ..mesh.stl import load_mesh, write_stl

STAGE = "04_layers"

#: Defaults of ``[layers]`` in specimen.toml (seed section 4.2, Table 4.2 case c).
DEFAULTS = {"thickness_fraction": 0.10, "cortical_density_mg_mm3": 2.8, "trabecular_density_mg_mm3": 1.5}

#: Default voxel edge h = t / VOXELS_PER_THICKNESS (see the module docstring).
VOXELS_PER_THICKNESS = 10

#: Largest grid accepted (voxels): the distance field needs about 18 bytes
#: per voxel at its peak (the int32 feature transform, a few bool grids, the
#: float32 field), 3.6 GB at this size.
MAX_VOXELS = 200_000_000

#: Distance values are kept at least this many voxels away from the level t,
#: so that no marching-cubes vertex lies within 1e-3 h of a grid node: the
#: vertices stay distinct after rounding to float32 (STL), which would
#: otherwise merge them and pinch the surface. Moves the surface by < 1e-3 h.
_SNAP_VOXELS = 1e-3

#: Points per batch of the tree walk are this / 64: a point meets up to a few
#: hundred nodes, so a batch holds a few million (point, node) pairs.
_CHUNK_PAIRS = 1 << 20

#: Marching cubes runs again on a slightly jittered field (:func:`_jitter`)
#: when its surface is not a closed 2-manifold; this many runs in all.
_CONTOUR_ATTEMPTS = 3

_SQRT3 = float(np.sqrt(3.0))


# --- thickness ---------------------------------------------------------------------


def cortical_thickness_mm(volume_mm3, thickness_fraction):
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


# --- exact point-to-mesh distance ----------------------------------------------------


def _triangle_table(tri):
    """Per-triangle constants of :func:`_point_triangle_distance2`.

    Each triangle gets an orthonormal frame with the origin at a corner and
    the first axis along its longest edge, so that it becomes the plane
    triangle (0, 0), (bx, 0), (cx, cy) with bx > 0 and cy >= 0.

    Parameters
    ----------
    tri : (n, 3, 3) float
        Triangles, mm.

    Returns
    -------
    (n, 18) float64
        Rows ``u, -u.a, v, -v.a, w, -w.a`` (the affine map to frame
        coordinates x, y, z; w the unit normal) then ``bx, cx, cy, 1/bx,
        1/|c|^2, 1/|c - b|^2`` (0 where a length is 0).
    """
    # Rotate the corners so that a -> b is the longest edge.
    length = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)  # edge k runs k -> k+1
    first = np.argmax(length, axis=1)
    rows = np.arange(len(tri))[:, None]
    a, b, c = (tri[rows, (first[:, None] + k) % 3][:, 0] for k in range(3))
    ab = b - a
    bx = np.linalg.norm(ab, axis=1)
    u = np.divide(ab, bx[:, None], out=np.zeros_like(ab), where=bx[:, None] > 0)
    u[bx == 0] = (1.0, 0.0, 0.0)
    normal = np.cross(ab, c - a)
    size = np.linalg.norm(normal, axis=1)
    w = np.divide(normal, size[:, None], out=np.zeros_like(normal), where=size[:, None] > 0)
    # A degenerate triangle (collinear corners) gets any normal to u: it is
    # then a segment, which the edge distances measure exactly.
    flat = size == 0
    if flat.any():
        helper = np.where(np.abs(u[flat, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        w[flat] = np.cross(u[flat], helper)
        w[flat] /= np.linalg.norm(w[flat], axis=1)[:, None]
    v = np.cross(w, u)
    cx = np.einsum("ij,ij->i", c - a, u)
    cy = np.einsum("ij,ij->i", c - a, v)
    inverse = lambda x: np.divide(1.0, x, out=np.zeros_like(x), where=x > 0)  # noqa: E731
    return np.column_stack([
        u, -np.einsum("ij,ij->i", u, a), v, -np.einsum("ij,ij->i", v, a), w, -np.einsum("ij,ij->i", w, a),
        bx, cx, cy, inverse(bx), inverse(cx**2 + cy**2), inverse((cx - bx) ** 2 + cy**2),
    ])


def _point_triangle_distance2(points, table):
    """Squared distance from each point to its triangle (pairs, vectorized).

    In the triangle's frame the point is (x, y, z): the squared distance is
    z^2 plus the squared distance of (x, y) from the plane triangle, which is
    0 inside it and otherwise the least over its three edges.

    Parameters
    ----------
    points : (k, 3) float
    table : (k, 18) float
        Rows of :func:`_triangle_table`, one per point.

    Returns
    -------
    (k,) float64
        mm^2.
    """
    px, py, pz = points[:, 0], points[:, 1], points[:, 2]
    x = table[:, 0] * px + table[:, 1] * py + table[:, 2] * pz + table[:, 3]
    y = table[:, 4] * px + table[:, 5] * py + table[:, 6] * pz + table[:, 7]
    z = table[:, 8] * px + table[:, 9] * py + table[:, 10] * pz + table[:, 11]
    bx, cx, cy = table[:, 12], table[:, 13], table[:, 14]
    # Edge a-b on the x axis.
    dx = x - np.clip(x * table[:, 15], 0.0, 1.0) * bx
    best = dx * dx + y * y
    # Edge a-c.
    s = np.clip((x * cx + y * cy) * table[:, 16], 0.0, 1.0)
    dx, dy = x - s * cx, y - s * cy
    np.minimum(best, dx * dx + dy * dy, out=best)
    # Edge b-c.
    ex, wx = cx - bx, x - bx
    s = np.clip((wx * ex + y * cy) * table[:, 17], 0.0, 1.0)
    dx, dy = wx - s * ex, y - s * cy
    np.minimum(best, dx * dx + dy * dy, out=best)
    # Inside (counter-clockwise: left of all three edges): in-plane distance 0.
    inside = (y >= 0) & (ex * y - cy * wx >= 0) & (cy * x - cx * y >= 0)
    best[inside] = 0.0
    return best + z * z


def _oriented_box_tree(tri, leaf_size=2):
    """A balanced binary tree of oriented boxes over triangles (median splits).

    Level L has 2**L nodes; node j covers the triangles ``order[starts[j] :
    starts[j + 1]]`` with ``starts = (arange(2**L + 1) * n) // 2**L``; its
    children are the two halves of that range sorted along the node's major
    axis. Each node's box is aligned with the principal axes of its
    triangles' corners, so a patch of surface gets a box thin along its
    normal: much tighter than an axis-aligned box for a tilted patch seen
    from a point at distance t, which is what prunes the search.

    Parameters
    ----------
    tri : (n, 3, 3) float
        Triangles, mm.
    leaf_size : int
        Largest number of triangles in a leaf.

    Returns
    -------
    order : (n,) int64
        Triangles in leaf order.
    levels : list of (m, 15) float64
        Per level, root first (the last holds the leaves), per node: the
        rows of the frame R (9; box coordinates ``q = R p - R c``), ``-R c``
        (3) and the half extents (3).
    """
    n = len(tri)
    order = np.arange(n)
    depth = int(np.ceil(np.log2(max(n / leaf_size, 1))))
    corner_sum = tri.sum(axis=1)
    corner_outer = np.einsum("tki,tkj->tij", tri, tri)
    centroid = tri.mean(axis=1)
    levels = []
    for level in range(depth + 1):
        starts = (np.arange(2**level + 1) * n) // 2**level
        count = 3.0 * np.diff(starts)
        mean = np.add.reduceat(corner_sum[order], starts[:-1]) / count[:, None]
        scatter = np.add.reduceat(corner_outer[order], starts[:-1]) / count[:, None, None]
        covariance = scatter - np.einsum("mi,mj->mij", mean, mean)
        _, axes = np.linalg.eigh(covariance)  # columns, ascending
        frame = np.transpose(axes, (0, 2, 1))  # rows: minor, middle, major axis
        node = np.repeat(np.arange(2**level), np.diff(starts))
        local = np.einsum("tij,tkj->tki", frame[node], tri[order])  # (n, 3 corners, 3)
        low = np.minimum.reduceat(local.min(axis=1), starts[:-1])
        high = np.maximum.reduceat(local.max(axis=1), starts[:-1])
        centre_local = 0.5 * (low + high)
        levels.append(np.column_stack([frame.reshape(-1, 9), -centre_local, 0.5 * (high - low)]))
        if level == depth:
            break
        key = np.einsum("ti,ti->t", centroid[order], frame[node, 2])
        order = order[np.lexsort((key, node))]
    return order, levels


def _oriented_box_distance2(points, boxes):
    """Squared distance (k,) from points (k, 3) to oriented boxes (k, 15) of :func:`_oriented_box_tree`; 0 inside."""
    px, py, pz = points[:, 0:1], points[:, 1:2], points[:, 2:3]
    q = boxes[:, 0:9:3] * px + boxes[:, 1:9:3] * py + boxes[:, 2:9:3] * pz + boxes[:, 9:12]
    gap = np.maximum(np.abs(q) - boxes[:, 12:15], 0.0)
    return np.einsum("ij,ij->i", gap, gap)


class SurfaceDistance:
    """Exact (unsigned) distance from points to a triangle mesh.

    The triangles are put in a tree of oriented boxes
    (:func:`_oriented_box_tree`). For a batch of points the tree is walked
    level by level for all of them at once (numpy): a (point, node) pair
    survives when the node's box is nearer than an upper bound of the point's
    distance, the exact distance to the triangle of the nearest triangle
    centroid (a cKDTree query). The triangles of the surviving leaves are
    tested exactly (:func:`_point_triangle_distance2`) unless their plane is
    already farther. No point of a triangle is nearer than its box or its
    plane, so nothing that could be nearest is skipped: the result is the
    exact distance (to rounding).

    Parameters
    ----------
    vertices_mm : (m, 3) float
    faces : (n, 3) int
    """

    def __init__(self, vertices_mm, faces):
        tri = np.asarray(vertices_mm, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
        self.table = _triangle_table(tri)
        self.order, self.levels = _oriented_box_tree(tri)
        leaves = len(self.levels[-1])
        self.leaf_starts = (np.arange(leaves + 1) * len(tri)) // leaves
        self.tree = cKDTree(tri.mean(axis=1))
        #: Exact point-triangle distances evaluated so far (the cost).
        self.tests = 0

    def __call__(self, points_mm):
        """Distances (q,) in mm of points (q, 3) in mm."""
        points_mm = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(points_mm))
        step = max(1, _CHUNK_PAIRS // 64)
        for start in range(0, len(points_mm), step):
            out[start : start + step] = self._distances(points_mm[start : start + step])
        return out

    def _distances(self, points):
        _, nearest = self.tree.query(points, k=1, workers=-1)
        best2 = _point_triangle_distance2(points, self.table[nearest])
        self.tests += len(points)
        pair_point = np.arange(len(points))
        pair_node = np.zeros(len(points), dtype=np.int64)
        for level, boxes in enumerate(self.levels):
            near = _oriented_box_distance2(points[pair_point], boxes[pair_node]) < best2[pair_point]
            pair_point, pair_node = pair_point[near], pair_node[near]
            if level + 1 < len(self.levels):
                pair_point = np.repeat(pair_point, 2)
                pair_node = (2 * pair_node[:, None] + np.array([0, 1])).ravel()
        # Leaves to triangles: leaf j holds order[starts[j] : starts[j + 1]].
        starts = self.leaf_starts
        count = starts[pair_node + 1] - starts[pair_node]
        pair_point = np.repeat(pair_point, count)
        within = np.arange(len(pair_point)) - np.repeat(np.cumsum(count) - count, count)
        triangle = self.order[np.repeat(starts[pair_node], count) + within]
        point = points[pair_point]
        rows = self.table[triangle]
        plane = rows[:, 8] * point[:, 0] + rows[:, 9] * point[:, 1] + rows[:, 10] * point[:, 2] + rows[:, 11]
        near = plane * plane < best2[pair_point]
        d2 = _point_triangle_distance2(point[near], rows[near])
        self.tests += len(d2)
        np.minimum.at(best2, pair_point[near], d2)
        return np.sqrt(best2)


def surface_distances(vertices_mm, faces, points_mm):
    """Exact distance (q,) mm from each point (q, 3) to a triangle mesh, and the exact tests done.

    See :class:`SurfaceDistance`.
    """
    distance = SurfaceDistance(vertices_mm, faces)
    return distance(points_mm), distance.tests


# --- the distance field and the core ---------------------------------------------------


def _surface_marks(vertices_mm, faces, origin_mm, voxel_mm, shape):
    """Voxels whose centre is the nearest to some sample point of the surface.

    Each triangle is sampled on a barycentric grid of spacing at most h, so
    every surface point lies within h / sqrt(3) of a sample and every sample
    within h sqrt(3) / 2 of its voxel's centre.

    Returns
    -------
    (nx, ny, nz) bool
    """
    tri = np.asarray(vertices_mm, dtype=np.float64)[faces]
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    steps = np.maximum(np.ceil(longest / voxel_mm), 1).astype(np.int64)
    marks = np.zeros(shape, dtype=bool)
    for n in np.unique(steps):
        which = np.flatnonzero(steps == n)
        i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = i + j <= n
        weights = np.column_stack([n - i[keep] - j[keep], i[keep], j[keep]]) / n
        for start in range(0, len(which), max(1, (1 << 22) // len(weights))):
            chunk = which[start : start + max(1, (1 << 22) // len(weights))]
            points = np.einsum("sk,tkd->tsd", weights, tri[chunk]).reshape(-1, 3)
            index = np.rint((points - origin_mm) / voxel_mm).astype(np.int64)
            marks[index[:, 0], index[:, 1], index[:, 2]] = True
    return marks


def distance_field(vertices_mm, faces, thickness_mm, voxel_mm, exact=True, surface=None):
    """``d - t`` on a voxel grid, exact where marching cubes uses it, clamped elsewhere.

    ``d`` is the distance from a voxel centre inside the bone to the surface.
    Inside/outside comes from the exact parity voxelizer
    (:func:`pipeline.mesh.voxels.voxelize`). A Euclidean distance transform ``e``
    from the outside voxels and the voxels nearest to samples of the surface
    (:func:`_surface_marks`) bounds d cheaply:
    ``e - h/sqrt(3) - h sqrt(3)/2 <= d <= e + h sqrt(3)/2``. In two passes:

    1. d is computed exactly (:class:`SurfaceDistance`) where these bounds
       leave the sign of ``d - t`` open; elsewhere the field is ``+-2h`` with
       the sign they guarantee. Now every sign is known.
    2. Marching cubes interpolates along the edges of the cells whose
       corners differ in sign (and decides Lewiner's ambiguous cases from
       their corner values), so d is computed exactly at the corners of
       those cells that pass 1 left out.

    The field at every corner of every cell that the surface crosses is then
    exact, and marching cubes gives what a fully exact field would.

    Parameters
    ----------
    vertices_mm : (m, 3) float
        A closed mesh.
    faces : (n, 3) int
    thickness_mm : float
        Level t, mm.
    voxel_mm : float
        Grid spacing h, mm.
    exact : bool
        False: no exact distances, ``d`` is the plain transform of the
        inside mask (distance to the nearest outside voxel centre) less h/2
        (the comparison of the module docstring).
    surface : SurfaceDistance, optional
        The exact distance of this mesh, when the caller has built it already
        (:func:`core_integrals` runs two grids on one mesh).

    Returns
    -------
    field : (nx, ny, nz) float32
        ``d - t`` (mm), positive in the core, never within
        ``_SNAP_VOXELS * h`` of 0 (:func:`_snap`).
    origin_mm : (3,) float64
        Centre of voxel [0, 0, 0].
    stats : dict
        ``grid_shape``, ``exact_voxels`` (exact distances computed, by
        pass), ``triangle_tests`` (exact point-triangle distances evaluated).
    """
    h, t = float(voxel_mm), float(thickness_mm)
    inside, origin = voxels.voxelize(vertices_mm, faces, h)
    stats = {"grid_shape": list(inside.shape), "exact_voxels": [0, 0], "triangle_tests": 0}
    if not exact:
        field = ndimage.distance_transform_edt(inside, sampling=h) - 0.5 * h - t
        field[~inside] = -2 * h
        return _snap(field, h).astype(np.float32), origin, stats
    # Seeds: the outside and the marked voxels. Their distance is only
    # compared with two levels, plane by plane: no float grid is made.
    free = inside & ~_surface_marks(vertices_mm, faces, origin, h, inside.shape)
    above, below = h / _SQRT3 + h * _SQRT3 / 2, h * _SQRT3 / 2
    core, open_sign = _seed_distance_at_least(free, h, (t + above, t - below))
    del free
    open_sign &= ~core
    open_sign &= inside
    del inside
    # float32: 6e-8 relative on values of size h moves a vertex by ~1e-9 mm.
    field = np.full(core.shape, -2 * h, dtype=np.float32)
    field[core] = 2 * h
    distance = SurfaceDistance(vertices_mm, faces) if surface is None else surface
    tests_before = distance.tests
    cells = np.argwhere(open_sign)
    field[open_sign] = _snap(distance(origin + cells * h) - t, h)
    stats["exact_voxels"][0] = int(len(cells))
    # Pass 2 on the box around the core and the open voxels (views into field).
    core |= open_sign
    region = _bounding_box(core)
    del core
    if region is not None:
        low, high = region[0], np.minimum(region[1] + 2, field.shape)  # one layer beyond, each side
        low = np.maximum(low - 1, 0)
        box = tuple(slice(a, b) for a, b in zip(low, high))
        needed = crossed_cell_corners(field[box] > 0)
        needed &= ~open_sign[box]
        cells = np.argwhere(needed) + low
        field[tuple(cells.T)] = _snap(distance(origin + cells * h) - t, h)
        stats["exact_voxels"][1] = int(len(cells))
    stats["triangle_tests"] = int(distance.tests - tests_before)
    return field, origin, stats


def _seed_distance_at_least(free, voxel_mm, levels_mm):
    """Masks of the voxels whose centre is at least each level from the nearest seed centre.

    The seeds are the False voxels of ``free``. scipy's Euclidean feature
    transform gives the nearest seed of every voxel (12 bytes a voxel); the
    squared distances are then compared plane by plane in integer voxel
    units, instead of scipy's own distance output, which passes through
    about 36 bytes a voxel of temporaries.

    Parameters
    ----------
    free : (nx, ny, nz) bool
        Not a seed; at least one voxel is a seed.
    voxel_mm : float
    levels_mm : sequence of float

    Returns
    -------
    list of (nx, ny, nz) bool
        One mask per level.
    """
    nearest = ndimage.distance_transform_edt(free, return_distances=False, return_indices=True)
    masks = [np.empty(free.shape, dtype=bool) for _ in levels_mm]
    squared = [(level / voxel_mm) ** 2 for level in levels_mm]
    j = np.arange(free.shape[1], dtype=np.int64)[:, None]
    k = np.arange(free.shape[2], dtype=np.int64)[None, :]
    for i in range(free.shape[0]):
        d2 = (nearest[0, i] - i).astype(np.int64) ** 2 + (nearest[1, i] - j) ** 2 + (nearest[2, i] - k) ** 2
        for mask, level2 in zip(masks, squared):
            mask[i] = d2 >= level2
    return masks


def _bounding_box(mask):
    """(low, high) inclusive voxel indices of the True voxels of a 3-D mask, or None when there are none."""
    spans = []
    for axis in range(3):
        hit = np.flatnonzero(mask.any(axis=tuple(k for k in range(3) if k != axis)))
        if not len(hit):
            return None
        spans.append((hit[0], hit[-1]))
    return np.array([s[0] for s in spans]), np.array([s[1] for s in spans])


def crossed_cell_corners(positive):
    """Grid points that are a corner of a cell the level crosses (sign changes among its 8 corners).

    These are the values marching cubes reads, so they are the ones that must be exact.
    """
    corners = [(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    any_positive = np.zeros(tuple(n - 1 for n in positive.shape), dtype=bool)
    all_positive = np.ones_like(any_positive)
    for corner in corners:
        any_positive |= voxels._corner_view(positive, corner)
        all_positive &= voxels._corner_view(positive, corner)
    crossed = any_positive & ~all_positive
    needed = np.zeros_like(positive)
    for corner in corners:
        voxels._corner_view(needed, corner)[...] |= crossed
    return needed


def _snap(field, voxel_mm):
    """Keep every value at least ``_SNAP_VOXELS * h`` from the level 0, keeping its sign (0 counts as core)."""
    eps = _SNAP_VOXELS * voxel_mm
    return np.where(field >= 0, np.maximum(field, eps), np.minimum(field, -eps))


def _contour(field, origin_mm, voxel_mm):
    """Marching cubes of ``field`` at level 0: closed, outward, vertices in float64.

    skimage works in float32; its vertices are only used to find the grid
    edge each lies on, and the crossing is recomputed in float64 from the
    field (every value is at least 1e-3 h from 0, so the edge is never in
    doubt), then rounded to float32 as STL stores it.

    Returns
    -------
    vertices_mm : (m, 3) float64
    faces : (n, 3) int64
    """
    from skimage import measure  # here: importing skimage takes a while

    positive = _bounding_box(field > 0)
    if positive is None:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    # The core lies >= t inside the bone, far from the grid border: crop to it
    # with one layer of negative values around, which closes the surface.
    low = positive[0] - 1
    high = positive[1] + 2
    crop = field[low[0] : high[0], low[1] : high[1], low[2] : high[2]]
    scaled = (crop / voxel_mm).astype(np.float32)
    index, faces, _, _ = measure.marching_cubes(scaled, level=0.0, allow_degenerate=True)
    faces = faces.astype(np.int64)
    position = index.astype(np.float64)
    fraction = np.abs(position - np.round(position))
    # A vertex on a grid edge has two integral coordinates; Lewiner's tables
    # also put a few vertices inside a cell (ambiguous cases), which keep
    # skimage's position.
    on_edge = np.flatnonzero(np.sort(fraction, axis=1)[:, 1] < 0.5 * _SNAP_VOXELS)
    axis = np.argmax(fraction[on_edge], axis=1)
    node = np.round(position[on_edge]).astype(np.int64)
    node[np.arange(len(on_edge)), axis] = np.floor(position[on_edge, axis]).astype(np.int64)
    step = np.zeros_like(node)
    step[np.arange(len(on_edge)), axis] = 1
    f0 = crop[tuple(node.T)].astype(np.float64)
    f1 = crop[tuple((node + step).T)].astype(np.float64)
    exact = node.astype(np.float64)
    exact[np.arange(len(on_edge)), axis] += f0 / (f0 - f1)
    position[on_edge] = exact
    vertices = (np.asarray(origin_mm, dtype=np.float64) + (position + low) * voxel_mm)
    vertices = vertices.astype(np.float32).astype(np.float64)
    volume, _, _ = massprops.volume_integrals(vertices, faces, vertices.mean(axis=0))
    if volume < 0:
        faces = faces[:, ::-1].copy()
    return vertices, faces


def _manifold(vertices, faces):
    """manifold3d ``Manifold`` of a mesh (not checked)."""
    import manifold3d

    return manifold3d.Manifold(manifold3d.Mesh64(
        vert_properties=np.ascontiguousarray(vertices, dtype=np.float64),
        tri_verts=np.ascontiguousarray(faces, dtype=np.uint64),
    ))


def _solid_problem(vertices, faces):
    """None for a closed, consistently wound 2-manifold without pinched vertices that manifold3d accepts, else what is wrong."""
    import manifold3d


    n = len(vertices)
    table = topology.EdgeTable(faces, n)
    open_edges = int((table.uses == 1).sum())
    bad = len(topology.nonmanifold_edges(faces, n, table))
    flipped = topology.misoriented_edges(faces, n, table)
    pinched = int((topology.vertex_fans(faces, n) > 1).sum())
    status = _manifold(vertices, faces).status()
    if open_edges or bad or flipped or pinched or status != manifold3d.Error.NoError:
        return (f"{open_edges} open, {bad} non-manifold, {flipped} misoriented edges, {pinched} pinched vertices; "
                f"manifold3d {status.name}")
    return None


def _jitter(field, attempt):
    """The field times 1 + u 2**-20 (u uniform in [0, 1), fixed seed): same signs, ties broken.

    Lewiner's marching cubes decides an ambiguous face from the sign of
    ``f00 f11 - f01 f10``; an exact 0 there (a symmetric configuration) can
    give duplicate or non-manifold faces (scikit-image issue 8109).
    """
    rng = np.random.default_rng(attempt)
    return field * (1.0 + rng.random(field.shape) * 2.0**-20)


def core_mesh(vertices_mm, faces, thickness_mm, voxel_mm=None):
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
        ``triangle_tests``, ``faces``, ``vertices``, ``contour_attempts``,
        ``pieces``, ``volume_mm3``, ``empty``, ``manifold3d_status`` (None
        when empty).

    Raises
    ------
    RuntimeError
        The contour is not a closed 2-manifold (a bug: it should not happen).
    """
    return _core_mesh(vertices_mm, faces, thickness_mm, voxel_mm)


def _core_mesh(vertices_mm, faces, thickness_mm, voxel_mm=None, exact=True, surface=None):
    """:func:`core_mesh`, with the exact distances optional (``exact=False``: the comparison of the module
    docstring) and a :class:`SurfaceDistance` of the mesh that may be given (``surface``)."""
    t = float(thickness_mm)
    h = t / VOXELS_PER_THICKNESS if voxel_mm is None else float(voxel_mm)
    field, origin, stats = distance_field(vertices_mm, faces, t, h, exact=exact, surface=surface)
    for attempt in range(_CONTOUR_ATTEMPTS):
        core_vertices, core_faces = _contour(field if attempt == 0 else _jitter(field, attempt), origin, h)
        problem = _solid_problem(core_vertices, core_faces) if len(core_faces) else None
        if problem is None:
            break
    else:
        raise RuntimeError(f"the core contour is not a closed 2-manifold ({problem})")
    del field
    info = {"voxel_mm": h, **stats, "faces": int(len(core_faces)), "vertices": int(len(core_vertices)),
            "contour_attempts": attempt + 1}
    if not len(core_faces):
        return core_vertices, core_faces, {**info, "pieces": 0, "volume_mm3": 0.0, "empty": True,
                                           "manifold3d_status": None}
    pieces, _ = topology.face_components(core_faces, len(core_vertices))
    volume, _, _ = massprops.volume_integrals(core_vertices, core_faces, core_vertices.mean(axis=0))
    return core_vertices, core_faces, {**info, "pieces": int(pieces), "volume_mm3": float(volume),
                                       "empty": False, "manifold3d_status": "NoError"}


#: The grids of :func:`core_integrals` have h = this * cbrt(V) and 2h: stage
#: 04's default grid (t/10 at f = 0.10) whatever the thickness fraction.
CORE_INTEGRALS_VOXEL_FRACTION = 0.01

#: :func:`core_integrals` extrapolates only when the two grids' core volumes
#: differ by less than this fraction (measured: 0.12 % on the OpenEar bones at
#: f = 0.05); farther apart the grids are not in the h^2 regime and the finer
#: one is used alone.
_RICHARDSON_MAX_CHANGE = 0.01


def core_integrals(vertices_mm, faces, thickness_mm, origin_mm, voxel_mm=None):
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


def shell_mesh(bone_v, bone_f, core_v, core_f):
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
    RuntimeError
        manifold3d refuses an input or the result.
    """
    import manifold3d

    bone_v = np.array(bone_v, dtype=np.float64)
    bone_f = np.array(bone_f, dtype=np.int64)
    if len(core_f) == 0:
        return bone_v, bone_f
    bone, core = _manifold(bone_v, bone_f), _manifold(core_v, core_f)
    for name, solid in (("bone", bone), ("core", core)):
        if solid.status() != manifold3d.Error.NoError:
            raise RuntimeError(f"manifold3d refuses the {name} mesh: {solid.status().name}")
    shell = bone - core
    if shell.status() != manifold3d.Error.NoError:
        raise RuntimeError(f"manifold3d difference failed: {shell.status().name}")
    out = shell.to_mesh64()
    # Copies: manifold3d hands out read-only views.
    return np.array(out.vert_properties[:, :3], dtype=np.float64), np.array(out.tri_verts, dtype=np.int64)


# --- mass properties -------------------------------------------------------------------


def _layer_record(volume, first, second, density, origin, vertices):
    """Record of one homogeneous layer from its integrals about ``origin`` (mm^3, mm^4, mm^5)."""
    offset = first / volume
    center = origin + offset
    central = second - volume * np.outer(offset, offset)
    return massprops.record_from_moments(volume, density * volume, center, density * central, density,
                                         extent_mm=massprops.extent_from(vertices, center))


def two_density_record(bone_v, bone_f, core_v, core_f, thickness_mm, cortical_density_mg_mm3,
                       trabecular_density_mg_mm3, path=None):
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
        Named in warnings and errors.

    Returns
    -------
    dict
        ``thickness_mm``; ``cortical`` (the shell at rho_c), ``trabecular``
        (the core at rho_t, None when the core is empty) and ``combined``
        (the whole bone, density ``{"cortical": rho_c, "trabecular": rho_t}``,
        also with ``thickness_mm``): mass-properties records of
        :func:`pipeline.mesh.massprops.record_from_moments`, inertia about each
        one's centre of mass in the mesh axes, mg*mm^2. With an empty core
        the combined record has the cortical one's numbers.
    """
    rho_c, rho_t = float(cortical_density_mg_mm3), float(trabecular_density_mg_mm3)
    bone_v = np.asarray(bone_v, dtype=np.float64)
    origin = bone_v[topology.used_vertices(bone_f, len(bone_v))].mean(axis=0)
    bone = massprops.volume_integrals(bone_v, bone_f, origin)
    if bone[0] < 0:
        warn("mesh is wound inside-out (negative signed volume); its mirror winding is used", path)
        bone = tuple(-x for x in bone)
    if not bone[0] > 0:
        raise UserError(path, "mesh encloses no volume")
    density = {"cortical": rho_c, "trabecular": rho_t}
    if len(core_f) == 0:
        cortical = _layer_record(*bone, rho_c, origin, bone_v)
        combined = {**cortical, "density_mg_mm3": density, "thickness_mm": float(thickness_mm)}
        return {"thickness_mm": float(thickness_mm), "cortical": cortical, "trabecular": None, "combined": combined}
    core_v = np.asarray(core_v, dtype=np.float64)
    core = massprops.volume_integrals(core_v, core_f, origin)
    if not 0 < core[0] < bone[0]:
        raise RuntimeError(f"core volume {core[0]:.6g} mm^3 is not inside the bone's {bone[0]:.6g} mm^3")
    shell = tuple(b - c for b, c in zip(bone, core))
    cortical = _layer_record(*shell, rho_c, origin, bone_v)
    trabecular = _layer_record(*core, rho_t, origin, core_v)
    mass = rho_c * shell[0] + rho_t * core[0]
    first = rho_c * shell[1] + rho_t * core[1]
    second = rho_c * shell[2] + rho_t * core[2]
    offset = first / mass
    center = origin + offset
    combined = massprops.record_from_moments(
        bone[0], mass, center, second - mass * np.outer(offset, offset), density,
        extent_mm=massprops.extent_from(bone_v, center))
    combined["thickness_mm"] = float(thickness_mm)
    return {"thickness_mm": float(thickness_mm), "cortical": cortical, "trabecular": trabecular,
            "combined": combined}


# --- the public edge -------------------------------------------------------------------


def _number(value, option):
    """``value`` as a finite float, or a UserError naming ``option``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = float("nan")
    if isinstance(value, bool) or not np.isfinite(number):
        raise UserError(option, f"must be a number, got {value!r}")
    return number


def check_settings(thickness_fraction, cortical_density_mg_mm3, trabecular_density_mg_mm3, voxel_mm=None):
    """Validate the layer settings; warn when the core is denser than the shell.

    Returns
    -------
    tuple
        The four settings as floats (``voxel_mm`` may stay None).

    Raises
    ------
    UserError
        A thickness fraction outside (0, 0.5), a density or voxel size that
        is not positive.
    """
    f = _number(thickness_fraction, "--thickness-fraction")
    if not 0 < f < 0.5:
        raise UserError("--thickness-fraction", f"must lie strictly between 0 and 0.5 (seed eq. 4.2: t = f cbrt(V)), got {f:g}")
    rho_c = _number(cortical_density_mg_mm3, "--cortical-density")
    rho_t = _number(trabecular_density_mg_mm3, "--trabecular-density")
    for option, rho in (("--cortical-density", rho_c), ("--trabecular-density", rho_t)):
        if not rho > 0:
            raise UserError(option, f"density must be positive, got {rho:g} mg/mm^3")
    if rho_t > rho_c:
        warn(f"trabecular density {rho_t:g} mg/mm^3 is above the cortical {rho_c:g} mg/mm^3 "
             "(porous bone is usually the lighter)")
    if voxel_mm is not None:
        voxel_mm = _number(voxel_mm, "--voxel-mm")
        if not voxel_mm > 0:
            raise UserError("--voxel-mm", f"voxel size must be positive, got {voxel_mm:g} mm")
    return f, rho_c, rho_t, voxel_mm


def layer_bone(vertices_mm, faces, thickness_fraction=0.10, cortical_density_mg_mm3=2.8,
               trabecular_density_mg_mm3=1.5, voxel_mm=None, path=None):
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
        :func:`two_density_record`).

    Raises
    ------
    UserError
        Bad settings, a mesh that is not closed ("run repair first"), a grid
        too large for memory.
    """
    settings = check_settings(thickness_fraction, cortical_density_mg_mm3, trabecular_density_mg_mm3, voxel_mm)
    return _layer_bone(vertices_mm, faces, *settings, path=path)


def _layer_bone(vertices_mm, faces, f, rho_c, rho_t, voxel_mm, path=None):
    """:func:`layer_bone` with settings already checked (:func:`check_settings`)."""
    vertices_mm = np.asarray(vertices_mm, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    massprops.require_closed(vertices_mm, faces, path)
    volume, _, _ = massprops.volume_integrals(vertices_mm, faces, vertices_mm[faces[0, 0]])
    if volume < 0:
        warn("mesh is wound inside-out (negative signed volume); its mirror winding is used", path)
        faces = faces[:, ::-1].copy()
        volume = -volume
    if not volume > 0:
        raise UserError(path, "mesh encloses no volume")
    t = cortical_thickness_mm(volume, f)
    h = t / VOXELS_PER_THICKNESS if voxel_mm is None else voxel_mm
    if h > t / VOXELS_PER_THICKNESS * (1 + 1e-9):
        warn(f"voxel {h:g} mm is coarser than t/{VOXELS_PER_THICKNESS} = {t / VOXELS_PER_THICKNESS:.3g} mm: "
             "the core's errors grow like h^2", path)
    _, shape = voxels.grid_for(vertices_mm, h)
    if np.prod(shape, dtype=np.float64) > MAX_VOXELS:
        raise UserError(path, f"voxel {h:.3g} mm gives a grid of {shape[0]}x{shape[1]}x{shape[2]} voxels "
                              f"(more than {MAX_VOXELS:.0e}): choose a larger --voxel-mm or --thickness-fraction")
    core_v, core_f, info = core_mesh(vertices_mm, faces, t, h)
    shell_v, shell_f = shell_mesh(vertices_mm, faces, core_v, core_f)
    record = two_density_record(vertices_mm, faces, core_v, core_f, t, rho_c, rho_t, path=path)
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


# --- file wrapper ----------------------------------------------------------------------


UNITS = {"length": "mm", "mass": "mg", "density": "mg/mm^3", "inertia": "mg*mm^2"}


def run(bone_paths, out_dir, thickness_fraction=0.10, cortical_density_mg_mm3=2.8,
        trabecular_density_mg_mm3=1.5, voxel_mm=None, extra_inputs=()):
    """Layer bones (closed STL in mm, stage 03) into ``out_dir``, atomically with a manifest.

    Writes ``<bone>_core.stl`` (not when the core is empty) and
    ``<bone>_shell.stl`` (binary STL, mm) for every bone, ``report.json`` and
    ``manifest.json`` (stage ``04_layers``).

    Parameters
    ----------
    bone_paths : dict
        Bone name -> STL path (mm).
    out_dir : path
    thickness_fraction, cortical_density_mg_mm3, trabecular_density_mg_mm3, voxel_mm
        See :func:`layer_bone`; the same for every bone.
    extra_inputs : sequence of path
        Further inputs for the manifest (specimen.toml).

    Returns
    -------
    dict
        The document written to ``report.json``: ``units`` and ``bones``
        (bone -> ``source``, ``core_stl`` (file name or None), ``shell_stl``
        and the report of :func:`layer_bone`).
    """
    f, rho_c, rho_t, voxel_mm = check_settings(thickness_fraction, cortical_density_mg_mm3,
                                               trabecular_density_mg_mm3, voxel_mm)
    meshes, reports = {}, {}
    for bone, path in progress.steps(bone_paths.items(), "layers", total=len(bone_paths)):
        vertices_mm, faces, _ = load_mesh(path, "mm")
        shown = files.display_path(path)
        core_v, core_f, shell_v, shell_f, report = _layer_bone(
            vertices_mm, faces, f, rho_c, rho_t, voxel_mm, path=shown)
        meshes[bone] = (core_v, core_f, shell_v, shell_f)
        # An STL without triangles is no valid mesh file (pipeline.mesh.stl refuses
        # one): an empty core gets no file and ``core_stl`` null.
        reports[bone] = {"source": shown, "core_stl": f"{bone}_core.stl" if len(core_f) else None,
                         "shell_stl": f"{bone}_shell.stl", **report}
    document = {"units": UNITS, "bones": reports}

    def write(tmp):
        for bone, (core_v, core_f, shell_v, shell_f) in meshes.items():
            if len(core_f):
                write_stl(tmp / f"{bone}_core.stl", core_v, core_f, header=f"{bone} trabecular core, mm")
            write_stl(tmp / f"{bone}_shell.stl", shell_v, shell_f, header=f"{bone} cortical shell, mm")
        files.write_json_atomic(tmp / "report.json", document)

    parameters = {"thickness_fraction": f, "cortical_density_mg_mm3": rho_c, "trabecular_density_mg_mm3": rho_t,
                  "voxel_mm": voxel_mm, "voxels_per_thickness": VOXELS_PER_THICKNESS}
    files.write_stage(out_dir, STAGE, [*extra_inputs, *bone_paths.values()], parameters, write)
    return document


def run_specimen(specimen, out_root="outputs", **overrides):
    """Stage 04 for a specimen: the bones of ``03_repair`` into ``04_layers``.

    Settings come from ``[layers]`` of specimen.toml (``thickness_fraction``,
    ``cortical_density_mg_mm3``, ``trabecular_density_mg_mm3``; the defaults
    of :data:`DEFAULTS` where absent); ``overrides`` with those names or
    ``voxel_mm`` replace them unless None.
    """
    known = {*DEFAULTS, "voxel_mm"}
    unknown = set(overrides) - known
    if unknown:
        raise TypeError(f"unknown layer settings: {', '.join(sorted(unknown))}")
    stage_root = Path(out_root) / specimen.name
    bone_paths = files.stage_bones(stage_root / "03_repair", "repair", specimen.root)
    try:
        section = specimen.section("layers")
    except KeyError:  # a specimen.py whose DEFAULTS have no [layers] yet
        section = {}
    settings = {**DEFAULTS, "voxel_mm": None, **section}
    settings.update({k: v for k, v in overrides.items() if v is not None})
    return run(bone_paths, stage_root / STAGE, extra_inputs=[specimen.toml_path], **settings)
