"""Narrow-band distance field of a closed mesh on a voxel grid: ``d - t``, exact where a contour of it at 0 reads it.

Used for the trabecular core of seed eq. 4.2 (:mod:`pipeline.mesh.layers`);
the method and its accuracy are in :func:`distance_field` and
``benchmarks/bench_layers.py``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import edt
import numpy as np
from scipy import ndimage

from . import voxels
from .distance import SurfaceDistance

if TYPE_CHECKING:
    import numpy.typing as npt
    from collections.abc import Iterable

#: Distance values are kept at least this many voxels away from the level t,
#: so that no marching-cubes vertex lies within 1e-3 h of a grid node: the
#: vertices stay distinct after rounding to float32 (STL), which would
#: otherwise merge them and pinch the surface. Moves the surface by < 1e-3 h.
SNAP_VOXELS = 1e-3


_SQRT3 = float(np.sqrt(3.0))


def _surface_marks(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    origin_mm: npt.ArrayLike,
    voxel_mm: float,
    shape: tuple[int, int, int],
):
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


def distance_field(
    vertices_mm: npt.ArrayLike,
    faces: npt.ArrayLike,
    thickness_mm: float,
    voxel_mm: float,
    exact: bool = True,
    surface: SurfaceDistance | None = None,
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64], dict]:
    """``d - t`` on a voxel grid, exact where marching cubes uses it, clamped elsewhere.

    ``d`` is the distance from a voxel centre inside the bone to the surface.
    Inside/outside comes from the exact parity voxelizer
    (:func:`pipeline.mesh.voxels.voxelize`). A Euclidean distance transform ``e``
    from the outside voxels and the voxels nearest to samples of the surface
    (:func:`_surface_marks`) bounds d cheaply:
    ``e - h/sqrt(3) - h sqrt(3)/2 <= d <= e + h sqrt(3)/2``. In two passes:

    1. d is computed exactly (:class:`pipeline.mesh.distance.SurfaceDistance`) where these bounds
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
        (the comparison of ``benchmarks/bench_layers.py``).
    surface : SurfaceDistance, optional
        The exact distance of this mesh, when the caller has built it already
        (:func:`pipeline.mesh.layers.core_integrals` runs two grids on one mesh).

    Returns
    -------
    field : (nx, ny, nz) float32
        ``d - t`` (mm), positive in the core, never within
        ``SNAP_VOXELS * h`` of 0 (:func:`snap`).
    origin_mm : (3,) float64
        Centre of voxel [0, 0, 0].
    stats : dict
        ``grid_shape``, ``exact_voxels`` (exact distances computed, by
        pass), ``distance_queries`` (points whose exact distance was asked).
    """
    h, t = float(voxel_mm), float(thickness_mm)
    inside, origin = voxels.voxelize(vertices_mm, faces, h)
    stats = {"grid_shape": list(inside.shape), "exact_voxels": [0, 0], "distance_queries": 0}
    if not exact:
        field = ndimage.distance_transform_edt(inside, sampling=h) - 0.5 * h - t
        field[~inside] = -2 * h
        return snap(field, h).astype(np.float32), origin, stats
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
    queries_before = distance.queries
    cells = np.argwhere(open_sign)
    field[open_sign] = snap(distance(origin + cells * h) - t, h)
    stats["exact_voxels"][0] = int(len(cells))
    # Pass 2 on the box around the core and the open voxels (views into field).
    core |= open_sign
    region = bounding_box(core)
    del core
    if region is not None:
        low, high = region[0], np.minimum(region[1] + 2, field.shape)  # one layer beyond, each side
        low = np.maximum(low - 1, 0)
        box = tuple(slice(a, b) for a, b in zip(low, high))
        needed = crossed_cell_corners(field[box] > 0)
        needed &= ~open_sign[box]
        cells = np.argwhere(needed) + low
        field[tuple(cells.T)] = snap(distance(origin + cells * h) - t, h)
        stats["exact_voxels"][1] = int(len(cells))
    stats["distance_queries"] = int(distance.queries - queries_before)
    return field, origin, stats


def _seed_distance_at_least(free: npt.NDArray[np.bool_], voxel_mm: float, levels_mm: Iterable[float]):
    """Masks of the voxels whose centre is at least each level from the nearest seed centre.

    The seeds are the False voxels of ``free``. The squared distance in voxel
    units comes from the ``edt`` package (seung-lab; exact integers in
    float32, 4 bytes a voxel): it equals scipy's
    ``distance_transform_edt`` feature transform's to the voxel and is 4.7
    times faster on the openear-alpha-ct malleus grid (328 x 146 x 135: 0.37
    s against 1.74 s).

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
    squared = edt.edtsq(np.ascontiguousarray(free), black_border=False, parallel=1)
    return [squared >= (level / voxel_mm) ** 2 for level in levels_mm]


def bounding_box(mask: npt.ArrayLike) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]] | None:
    """(low, high) inclusive voxel indices of the True voxels of a 3-D mask, or None when there are none."""
    spans = []
    for axis in range(3):
        hit = np.flatnonzero(mask.any(axis=tuple(k for k in range(3) if k != axis)))
        if not len(hit):
            return None
        spans.append((hit[0], hit[-1]))
    return np.array([s[0] for s in spans]), np.array([s[1] for s in spans])


def crossed_cell_corners(positive: npt.ArrayLike) -> npt.NDArray[np.bool_]:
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


def snap(field: npt.ArrayLike, voxel_mm: float) -> npt.NDArray[np.floating]:
    """Keep every value at least ``SNAP_VOXELS * h`` from the level 0, keeping its sign (0 counts as core)."""
    eps = SNAP_VOXELS * voxel_mm
    return np.where(field >= 0, np.maximum(field, eps), np.minimum(field, -eps))
