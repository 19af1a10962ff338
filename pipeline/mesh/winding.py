"""Generalized winding number of a triangle mesh about points: 1 inside, 0 outside.

The sum of the signed solid angles of the faces seen from a point over 4 pi
(Van Oosterom and Strackee 1983): robust to small holes and defects, where a
parity test is not.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import numpy.typing as npt


def winding_numbers(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, points: npt.ArrayLike, chunk: int = 1 << 18
) -> npt.NDArray[np.float64]:
    """Generalized winding number of a closed mesh about each point.

    The sum of the signed solid angles of the faces seen from the point over
    4 pi (Van Oosterom and Strackee 1983): 1 inside an outward-wound closed
    surface, 0 outside, about the open fraction in between near a hole.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (n, 3) int
    points : (k, 3) float

    Returns
    -------
    (k,) float64
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    points = np.atleast_2d(np.asarray(points, dtype=np.float64))
    total = np.zeros(len(points))
    step = max(1, chunk // max(len(points), 1))
    for start in range(0, len(faces), step):
        tri = vertices[faces[start : start + step]]
        # One (points, faces) array per coordinate of each arm: the norms, dot
        # and triple products as plain element-wise arithmetic, 3 times
        # faster than reductions along a trailing axis of length 3; chunks of
        # 2**18 (point, face) pairs keep the temporaries in the cache (2**22
        # took 1.6 times as long). 20,000 points on 1,280 faces, 2 busy cores: 11-13 s -> 2.7-3.1 s.
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = (
            [tri[None, :, k, i] - points[:, i, None] for i in range(3)] for k in range(3)
        )
        la, lb, lc = (np.sqrt(x * x + y * y + z * z) for x, y, z in ((ax, ay, az), (bx, by, bz), (cx, cy, cz)))
        det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        denominator = (
            la * lb * lc
            + (ax * bx + ay * by + az * bz) * lc
            + (bx * cx + by * cy + bz * cz) * la
            + (cx * ax + cy * ay + cz * az) * lb
        )
        total += 2 * np.arctan2(det, denominator).sum(axis=1)
    return total / (4 * np.pi)


#: Vertices of a component at which its nesting is probed (evenly spaced through its vertex list).
NESTING_PROBES = 16


def component_boxes(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, labels: npt.ArrayLike
) -> dict[int, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]:
    """Per component label, the (low, high) corners (3,) of its vertices' bounding box."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    boxes = {}
    for j in np.unique(labels):
        corners = vertices[np.unique(faces[labels == j])]
        boxes[int(j)] = (corners.min(axis=0), corners.max(axis=0))
    return boxes


def enclosing_components(
    vertices: npt.ArrayLike,
    faces: npt.ArrayLike,
    labels: npt.ArrayLike,
    k: int,
    probes: int = NESTING_PROBES,
    boxes: dict | None = None,
) -> list[int]:
    """The other components of a mesh that enclose component ``k``, decided by the winding number.

    Component ``k`` lies inside component ``j`` when ``|w_j|`` (the winding number of ``j``'s
    closed surface, either orientation) exceeds 1/2 at most of ``probes`` vertices of ``k``:
    a median, so that a piece touching or overlapping ``j`` (some vertices in, some out) is
    decided by where most of it lies.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (n, 3) int
    labels : (n,) int
        Connected-component label of each face (:func:`pipeline.mesh.topology.face_components`).
    k : int
        The component asked about.
    probes : int
        Vertices of ``k`` probed.
    boxes : dict, optional
        :func:`component_boxes` of the mesh, computed once by a caller that asks about every component.

    Returns
    -------
    list of int
        Labels of the enclosing components, ascending.
    """
    faces = np.asarray(faces)
    vertices = np.asarray(vertices, dtype=np.float64)
    boxes = component_boxes(vertices, faces, labels) if boxes is None else boxes
    own = np.unique(faces[labels == k])
    points = vertices[own[np.linspace(0, len(own) - 1, min(probes, len(own))).astype(int)]]
    middle = 0.5 * (boxes[k][0] + boxes[k][1])
    enclosing = []
    for j, (low, high) in boxes.items():
        # Only a piece whose box holds the middle of k's can enclose it: the winding numbers are skipped for the
        # rest (a CT surface's hundreds of noise islands cost a box test each, not 16 solid angles per face).
        if j == k or not (low <= middle).all() or not (high >= middle).all():
            continue
        if np.median(np.abs(winding_numbers(vertices, faces[labels == j], points))) > 0.5:
            enclosing.append(j)
    return enclosing
