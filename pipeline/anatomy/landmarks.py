"""Landmarks of the force elements (seed Table 4.4): what they are, and the geometry measured on them.

The eight points of docs/design.md, "Landmarks and force elements":

====  ================================  ==========  ================
KH4   musculus tensor tympani           malleus     MIC - ground
KH5   lig. mallei anterius              malleus     MIC - ground
KH6   lig. mallei laterale              malleus     MIC - ground
KA1   lig. incudis posterius            incus       MIC - ground
KAS   incudo-stapedial joint            incus       MIC - stapes
KS2   musculus stapedius                stapes      stapes - ground
KAR   lig. annulare (footplate centre)  stapes      stapes - ground
KH7   umbo (tympanic membrane)          malleus     MIC - ground
====  ================================  ==========  ================

Reading and writing them as 3D Slicer markups is :mod:`pipeline.anatomy.markups`.
"""

import math

import numpy as np

#: The eight landmark labels, in the fixed order files are written in.
LABELS = ("KH4", "KH5", "KH6", "KA1", "KAS", "KS2", "KAR", "KH7")

#: What each landmark stands for (seed Table 4.4; KH7 of figure 4.9).
ELEMENT_OF_LABEL = {
    "KH4": "musculus tensor tympani attachment",
    "KH5": "lig. mallei anterius attachment",
    "KH6": "lig. mallei laterale attachment",
    "KA1": "lig. incudis posterius attachment",
    "KAS": "incudo-stapedial joint",
    "KS2": "musculus stapedius attachment",
    "KAR": "lig. annulare (footplate centre)",
    "KH7": "umbo (tympanic membrane, excitation point)",
}

#: The bone a landmark sits on. KAS, the joint, counts as the incus's (the
#: incus tip of the lever ratio); it also touches the stapes head.
BONE_OF_LABEL = {
    "KH4": "malleus", "KH5": "malleus", "KH6": "malleus", "KH7": "malleus",
    "KA1": "incus", "KAS": "incus",
    "KS2": "stapes", "KAR": "stapes",
}


# --------------------------------------------------------------------------- geometry


def point_line_distance(points, a, b):
    """Distance of points from the infinite line through ``a`` and ``b``.

    Parameters
    ----------
    points : (..., 3) float
    a, b : (3,) float
        Two distinct points of the line.

    Returns
    -------
    (...) float
        In the units of the input.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    direction = b - a
    length = np.linalg.norm(direction)
    if not length > 0:
        raise ValueError("the line's two points coincide")
    return np.linalg.norm(np.cross(np.asarray(points, dtype=np.float64) - a, direction / length), axis=-1)


def lever_arms(landmarks, axis_from="KH5", axis_to="KA1", umbo="KH7", incus_tip="KAS"):
    """The lever arms L1 and L2 about the MIC hinge: distances of the umbo and the incus tip from the hinge line.

    The one computation of the ossicular lever (seed figure 4.6) behind
    :func:`lever_ratio` and :func:`pipeline.dynamics.assembly.lever_ratio`
    (which checks its markers first).

    Parameters
    ----------
    landmarks : dict
        Name -> (3,) position, any one length unit.
    axis_from, axis_to : str
        Two distinct points of the hinge line (seed: KH5 and KA1).
    umbo, incus_tip : str
        The points whose distances from the line are L1 and L2 (seed: KH7 and KAS).

    Returns
    -------
    (float, float)
        L1 and L2, perpendicular to the line, in 3D, in the units of the input.
    """
    a, b = landmarks[axis_from], landmarks[axis_to]
    return float(point_line_distance(landmarks[umbo], a, b)), float(point_line_distance(landmarks[incus_tip], a, b))


def lever_ratio(landmarks):
    """Ossicular lever ratio L1/L2 about the MIC hinge axis KH5-KA1.

    L1 is the distance of the umbo KH7 from the line through KH5 and KA1, L2
    that of the incus tip KAS (seed figure 4.6); both perpendicular to the
    axis, in 3D (:func:`lever_arms`).

    Parameters
    ----------
    landmarks : dict
        With KH5, KA1, KH7 and KAS, (3,) each, any one length unit.

    Returns
    -------
    dict
        ``L1_mm``, ``L2_mm`` (units of the input; mm for landmark files) and
        ``ratio`` = L1/L2.
    """
    l1, l2 = lever_arms(landmarks)
    return {"L1_mm": l1, "L2_mm": l2, "ratio": l1 / l2 if l2 > 0 else math.inf}


def bone_length_mm(vertices_mm):
    """Length of a bone: the diameter of its vertex set (largest distance between two vertices).

    The diameter is the longest straight extent whatever the bone's
    orientation; it is at least the extent along the first principal axis
    (equal for a straight bone). Computed exactly over the convex-hull
    vertices, where the two farthest points always lie.

    Parameters
    ----------
    vertices_mm : (n, 3) float

    Returns
    -------
    float
        In the units of the input (mm).
    """
    from scipy.spatial import ConvexHull, QhullError

    vertices = np.asarray(vertices_mm, dtype=np.float64)
    try:
        vertices = vertices[ConvexHull(vertices).vertices]
    except (QhullError, ValueError):  # flat or tiny sets: every point is a candidate
        pass
    # Chunks of rows keep the pairwise temporaries small on a hull of thousands of vertices.
    largest = 0.0
    for start in range(0, len(vertices), 512):
        block = vertices[start:start + 512]
        squared = ((block[:, None, :] - vertices[None, :, :]) ** 2).sum(axis=-1)
        largest = max(largest, float(squared.max(initial=0.0)))
    return float(np.sqrt(largest))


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
