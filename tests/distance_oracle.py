"""Brute-force point-to-triangle kernels: the oracles of pipeline/mesh/distance.py (libigl's AABB tree).

Two independent formulas, every triangle tested (no spatial index):

* :func:`point_triangle_distance2`: the triangle moved to its plane frame
  (:func:`triangle_table`), then a few multiply-adds and three clamped edge
  projections;
* :func:`closest_on_triangles`: Ericson's Voronoi regions (*Real-Time
  Collision Detection*, 5.1.5), the closest point itself.

They were the project's own kernels before libigl replaced them (the
replacement and its speed: docs/dependencies.md); here they check it.
"""

import numpy as np

from pipeline.mesh import triangles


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
    return np.column_stack(
        [
            u,
            -np.einsum("ij,ij->i", u, a),
            v,
            -np.einsum("ij,ij->i", v, a),
            w,
            -np.einsum("ij,ij->i", w, a),
            bx,
            cx,
            cy,
            inverse(bx),
            inverse(cx**2 + cy**2),
            inverse((cx - bx) ** 2 + cy**2),
        ]
    )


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


def brute_distances(points, vertices, faces):
    """Exact distance (k,) from each point (k, 3) to the nearest of all triangles (plane-frame kernel)."""
    table = triangle_table(np.asarray(vertices, dtype=np.float64)[np.asarray(faces)])
    return np.array(
        [
            np.sqrt(point_triangle_distance2(np.repeat(p[None], len(table), 0), table).min())
            for p in np.atleast_2d(points)
        ]
    )


def brute_closest(points, vertices, faces):
    """Closest surface points (k, 3) and distances (k,) over all triangles (Voronoi regions)."""
    query = np.atleast_2d(np.asarray(points, dtype=np.float64))
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    candidate = closest_on_triangles(query[:, None, :], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2])
    distance = np.linalg.norm(candidate - query[:, None, :], axis=-1)
    index = distance.argmin(axis=1)
    rows = np.arange(len(query))
    return candidate[rows, index], distance[rows, index]


def closest_on_triangles(p, a, b, c):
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
        result = np.where(
            ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0))[..., None], b + (c - b) * t_bc[..., None], result
        )
    result = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, result)
    result = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, result)
    result = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, result)
    return result


def _dot(u, v):
    return np.einsum("...i,...i->...", u, v)
