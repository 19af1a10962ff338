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

from ..core import seed

#: The eight landmark labels, in the fixed order files are written in.
LABELS = seed.LANDMARK_LABELS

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
    "KH4": "malleus",
    "KH5": "malleus",
    "KH6": "malleus",
    "KH7": "malleus",
    "KA1": "incus",
    "KAS": "incus",
    "KS2": "stapes",
    "KAR": "stapes",
}


# --------------------------------------------------------------------------- geometry


def point_line_distance(points, a, b):
    """Distance of points from the infinite line through ``a`` and ``b``.

    Parameters
    ----------
    points : (..., 3) float
    a, b : (3,) or (..., 3) float
        Two distinct points of the line (one line, or one per leading index).

    Returns
    -------
    (...) float
        In the units of the input.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    direction = b - a
    # One line: the vector norm (its bits are the lever arms'); a stack: per row.
    length = np.linalg.norm(direction) if direction.ndim == 1 else np.linalg.norm(direction, axis=-1, keepdims=True)
    if not np.all(length > 0):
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
    from scipy.spatial import ConvexHull, QhullError  # lazy: scipy.spatial (docs/design.md, Import costs)

    vertices = np.asarray(vertices_mm, dtype=np.float64)
    try:
        vertices = vertices[ConvexHull(vertices).vertices]
    except (QhullError, ValueError):  # flat or tiny sets: every point is a candidate
        pass
    # Chunks of rows keep each pairwise temporary at about 2 million distances (48 MB), whatever the hull's size
    # (a fixed 512 rows against a hull of a 5.2M-face scan's noise asked for a 30 GiB block; issue 21).
    largest = 0.0
    rows = max(1, 2_000_000 // max(len(vertices), 1))
    for start in range(0, len(vertices), rows):
        block = vertices[start : start + rows]
        squared = ((block[:, None, :] - vertices[None, :, :]) ** 2).sum(axis=-1)
        largest = max(largest, float(squared.max(initial=0.0)))
    return float(np.sqrt(largest))
