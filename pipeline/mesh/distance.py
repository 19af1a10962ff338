"""Exact (unsigned) distance from points to a triangle mesh.

:func:`point_triangle_distance2` is the one point-to-triangle kernel: each
triangle is moved to a plane frame once (:func:`triangle_table`), then the
squared distance of a point is a few multiply-adds and three clamped edge
projections. :class:`SurfaceDistance` prunes the (point, triangle) pairs with
a tree of oriented boxes (:func:`_oriented_box_tree`), so that a point meets
about a dozen triangles on a CT-like bone (``benchmarks/bench_layers.py``).
Lengths in mm (any consistent unit works).

:func:`closest_points_on_mesh` answers the other question, where on the
surface the nearest point is (Ericson's Voronoi regions, every triangle
tested): for the few landmark points of :mod:`pipeline.anatomy`, which need
the point itself. The two are checked against each other
(``tests/test_distance.py``: the distance of the closest point equals the
kernel's to 1e-12 of the size).
"""

import numpy as np
from scipy.spatial import cKDTree

from . import triangles

#: Points per batch of the tree walk are this / 64: a point meets up to a few
#: hundred nodes, so a batch holds a few million (point, node) pairs.
_CHUNK_PAIRS = 1 << 20


def triangle_table(tri):
    """Per-triangle constants of :func:`point_triangle_distance2`.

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
    w = triangles.normals(np.stack([a, b, c], axis=1))
    # A degenerate triangle (collinear corners) gets any normal to u: it is
    # then a segment, which the edge distances measure exactly.
    flat = ~w.any(axis=1)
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


def point_triangle_distance2(points, table):
    """Squared distance from each point to its triangle (pairs, vectorized).

    In the triangle's frame the point is (x, y, z): the squared distance is
    z^2 plus the squared distance of (x, y) from the plane triangle, which is
    0 inside it and otherwise the least over its three edges.

    Parameters
    ----------
    points : (k, 3) float
    table : (k, 18) float
        Rows of :func:`triangle_table`, one per point.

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
    tested exactly (:func:`point_triangle_distance2`) unless their plane is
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
        self.table = triangle_table(tri)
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
        best2 = point_triangle_distance2(points, self.table[nearest])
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
        d2 = point_triangle_distance2(point[near], rows[near])
        self.tests += len(d2)
        np.minimum.at(best2, pair_point[near], d2)
        return np.sqrt(best2)


def surface_distances(vertices_mm, faces, points_mm):
    """Exact distance (q,) mm from each point (q, 3) to a triangle mesh, and the exact tests done.

    See :class:`SurfaceDistance`.
    """
    distance = SurfaceDistance(vertices_mm, faces)
    return distance(points_mm), distance.tests


def closest_points_on_mesh(points, vertices, faces, pairs_per_chunk=1 << 20):
    """Closest surface points of a triangle mesh and their distances (exact, brute force).

    Every triangle is tested (Ericson, *Real-Time Collision Detection*,
    5.1.5), which is fast enough for a few points on meshes of ~1e5 faces and
    needs no spatial index.

    Parameters
    ----------
    points : (k, 3) or (3,) float
    vertices : (m, 3) float
    faces : (n, 3) int
    pairs_per_chunk : int
        Point-triangle pairs evaluated at once (memory about 200 bytes each).

    Returns
    -------
    closest : (k, 3) or (3,) float64
    distance : (k,) or () float64
    """
    query = np.asarray(points, dtype=np.float64)
    single = query.ndim == 1
    query = np.atleast_2d(query)
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    best = np.full(len(query), np.inf)
    closest = np.zeros_like(query)
    # Chunks of triangles keep the (points x triangles) temporaries near
    # pairs_per_chunk entries whatever the number of points.
    chunk = max(1, pairs_per_chunk // len(query))
    for start in range(0, len(tri), chunk):
        part = tri[start:start + chunk]
        candidate = _closest_on_triangles(query[:, None, :], part[None, :, 0], part[None, :, 1], part[None, :, 2])
        distance = np.linalg.norm(candidate - query[:, None, :], axis=-1)
        index = distance.argmin(axis=1)
        rows = np.arange(len(query))
        better = distance[rows, index] < best
        best[better] = distance[rows, index][better]
        closest[better] = candidate[rows, index][better]
    return (closest[0], best[0]) if single else (closest, best)


def _closest_on_triangles(p, a, b, c):
    """Closest points on triangles (a, b, c) to p, broadcast over leading axes (Voronoi regions)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        result = a + ab * v[..., None] + ac * w[..., None]  # interior
        # Edges (checked before vertices, which override them).
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        result = np.where(((vc <= 0) & (d1 >= 0) & (d3 <= 0))[..., None], a + ab * t_ab[..., None], result)
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        result = np.where(((vb <= 0) & (d2 >= 0) & (d6 <= 0))[..., None], a + ac * t_ac[..., None], result)
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
        result = np.where(((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0))[..., None], b + (c - b) * t_bc[..., None], result)
    result = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, result)
    result = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, result)
    result = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, result)
    return result


def _dot(u, v):
    return np.einsum("...i,...i->...", u, v)
