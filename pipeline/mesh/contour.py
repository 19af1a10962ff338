"""A closed, outward 2-manifold mesh from a voxel field: marching cubes of its level 0, checked.

The field comes from :func:`pipeline.mesh.distance_field.distance_field`,
whose values are never within ``SNAP_VOXELS * h`` of 0: the vertices are
recomputed in float64 on their grid edges, and a contour that is not a closed
2-manifold (a tie in Lewiner's face test) is made again on a jittered field.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import manifold, massprops, topology
from .distance_field import SNAP_VOXELS, bounding_box
from skimage import measure

if TYPE_CHECKING:
    import numpy.typing as npt

#: Marching cubes runs again on a slightly jittered field (:func:`jitter`)
#: when its surface is not a closed 2-manifold; this many runs in all.
CONTOUR_ATTEMPTS = 3


def contour(
    field: npt.ArrayLike, origin_mm: npt.ArrayLike, voxel_mm: float
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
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
    positive = bounding_box(field > 0)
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
    on_edge = np.flatnonzero(np.sort(fraction, axis=1)[:, 1] < 0.5 * SNAP_VOXELS)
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
    vertices = np.asarray(origin_mm, dtype=np.float64) + (position + low) * voxel_mm
    vertices = vertices.astype(np.float32).astype(np.float64)
    volume, _, _ = massprops.volume_integrals(vertices, faces, vertices.mean(axis=0))
    if volume < 0:
        faces = faces[:, ::-1].copy()
    return vertices, faces


def solid_problem(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> str | None:
    """None for a closed, consistently wound 2-manifold without pinched vertices that manifold3d accepts, else what is wrong."""
    n = len(vertices)
    table = topology.EdgeTable(faces, n)
    open_edges = int((table.uses == 1).sum())
    bad = len(topology.nonmanifold_edges(faces, n, table))
    flipped = topology.misoriented_edges(faces, n, table)
    pinched = int((topology.vertex_fans(faces, n) > 1).sum())
    status = manifold.status(vertices, faces)
    if open_edges or bad or flipped or pinched or status != manifold.ACCEPTED:
        return (
            f"{open_edges} open, {bad} non-manifold, {flipped} misoriented edges, {pinched} pinched vertices; "
            f"manifold3d {status}"
        )
    return None


def jitter(field: npt.ArrayLike, attempt: int) -> npt.NDArray[np.floating]:
    """The field times 1 + u 2**-20 (u uniform in [0, 1), fixed seed): same signs, ties broken.

    Lewiner's marching cubes decides an ambiguous face from the sign of
    ``f00 f11 - f01 f10``; an exact 0 there (a symmetric configuration) can
    give duplicate or non-manifold faces (scikit-image issue 8109).
    """
    rng = np.random.default_rng(attempt)
    return field * (1.0 + rng.random(field.shape) * 2.0**-20)


def closed_contour(
    field: npt.ArrayLike, origin_mm: npt.ArrayLike, voxel_mm: float
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], int]:
    """:func:`contour` of the field, again on a :func:`jitter` of it until it is a closed 2-manifold.

    Returns
    -------
    vertices_mm : (m, 3) float64
    faces : (n, 3) int64
        Closed, outward, 2-manifold, accepted by manifold3d; empty (0 rows)
        where the field is nowhere positive.
    attempts : int
        Contours made (at most :data:`CONTOUR_ATTEMPTS`).

    Raises
    ------
    RuntimeError
        No attempt gave a closed 2-manifold (a bug: it should not happen).
    """
    for attempt in range(CONTOUR_ATTEMPTS):
        vertices, faces = contour(field if attempt == 0 else jitter(field, attempt), origin_mm, voxel_mm)
        problem = solid_problem(vertices, faces) if len(faces) else None
        if problem is None:
            return vertices, faces, attempt + 1
    raise RuntimeError(f"the core contour is not a closed 2-manifold ({problem})")
