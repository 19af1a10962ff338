"""The two point-to-surface kernels of pipeline/mesh/distance.py against each other and a closed form."""

import numpy as np
import pytest

from conftest import box
from pipeline.mesh import distance


def test_closest_point_distance_equals_the_distance_kernel():
    # Random triangles, and points near them, far from them and on them: the
    # closest point's distance (Ericson's Voronoi regions) and the triangle-frame
    # kernel answer the same question two ways.
    rng = np.random.default_rng(20261215)
    tri = rng.normal(size=(400, 3, 3))
    points = np.concatenate([rng.normal(size=(200, 3)), 5 * rng.normal(size=(100, 3)),
                             tri[:100].mean(axis=1)])
    squared = np.array([distance.point_triangle_distance2(np.repeat(p[None], len(tri), axis=0),
                                                         distance.triangle_table(tri)).min() for p in points])
    vertices, faces = tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3)
    closest, found = distance.closest_points_on_mesh(points, vertices, faces)
    np.testing.assert_allclose(found, np.sqrt(squared), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(closest - points, axis=1), found, rtol=0, atol=1e-12)
    assert found[-100:].max() < 1e-12  # a centroid lies on its triangle


def test_distance_to_a_box_in_closed_form():
    vertices, faces = box((2.0, 4.0, 6.0))  # centred: faces at x = +-1, y = +-2, z = +-3
    points = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 5.0, 0.0], [3.0, 5.0, 7.0], [0.5, 0.0, 0.0]])
    expected = [1.0, 2.0, np.hypot(2.0, 3.0), np.sqrt(4 + 9 + 16), 0.5]
    closest, found = distance.closest_points_on_mesh(points, vertices, faces)
    np.testing.assert_allclose(found, expected, rtol=1e-14)
    np.testing.assert_allclose(distance.surface_distances(vertices, faces, points)[0], expected, rtol=1e-14)
    np.testing.assert_allclose(closest[3], [1.0, 2.0, 3.0], rtol=1e-14)
