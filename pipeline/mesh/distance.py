"""Exact (unsigned) distance from points to a triangle mesh, and the closest surface points.

One kernel: libigl's AABB tree (``igl.AABB``, C++, both cores), built once
per mesh by :class:`SurfaceDistance`. It replaced the project's own
vectorized tree of oriented boxes: on the 51,048-face malleus of
openear-alpha-ct, 300,000 points within 0.3 mm of the surface took 12.5 s
with that tree and 2.5 s with libigl, both exact to 2.3e-15 mm of each other
(``benchmarks/bench_layers.py``). Lengths in mm (any consistent unit works).

The brute-force kernels that check it (every triangle tested, two
independent formulas) are ``tests/distance_oracle.py``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import igl
import numpy as np

if TYPE_CHECKING:
    import numpy.typing as npt


class SurfaceDistance:
    """Distances from points to one triangle mesh, through an AABB tree built once.

    Parameters
    ----------
    vertices_mm : (m, 3) float
    faces : (n, 3) int
        At least one triangle.
    """

    def __init__(self, vertices_mm: npt.ArrayLike, faces: npt.ArrayLike) -> None:
        self.vertices = np.ascontiguousarray(vertices_mm, dtype=np.float64)
        self.faces = np.ascontiguousarray(faces, dtype=np.int64)
        if self.faces.ndim != 2 or len(self.faces) == 0:
            raise ValueError("a distance to a mesh needs at least one triangle")
        self.tree = igl.AABB()
        self.tree.init(self.vertices, self.faces)
        #: Points queried so far (the cost).
        self.queries = 0

    def closest(self, points_mm: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Closest surface points (q, 3) mm and their distances (q,) mm of points (q, 3) mm."""
        points = np.ascontiguousarray(np.reshape(points_mm, (-1, 3)), dtype=np.float64)
        self.queries += len(points)
        if not len(points):
            return np.zeros((0, 3)), np.zeros(0)
        squared, _, closest = self.tree.squared_distance(self.vertices, self.faces, points)
        return np.asarray(closest, dtype=np.float64).reshape(-1, 3), np.sqrt(np.asarray(squared, dtype=np.float64))

    def __call__(self, points_mm: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Distances (q,) in mm of points (q, 3) in mm."""
        return self.closest(points_mm)[1]


def surface_distances(
    vertices_mm: npt.ArrayLike, faces: npt.ArrayLike, points_mm: npt.ArrayLike
) -> npt.NDArray[np.float64]:
    """Exact distance (q,) mm from each point (q, 3) to a triangle mesh (see :class:`SurfaceDistance`)."""
    return SurfaceDistance(vertices_mm, faces)(points_mm)


def closest_points_on_mesh(
    points: npt.ArrayLike, vertices: npt.ArrayLike, faces: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Closest surface points of a triangle mesh and their distances (exact).

    Parameters
    ----------
    points : (k, 3) or (3,) float
    vertices : (m, 3) float
    faces : (n, 3) int

    Returns
    -------
    closest : (k, 3) or (3,) float64
    distance : (k,) or () float64
    """
    single = np.ndim(points) == 1
    closest, distance = SurfaceDistance(vertices, faces).closest(points)
    return (closest[0], distance[0]) if single else (closest, distance)
