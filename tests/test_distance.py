"""pipeline/mesh/distance.py (libigl's AABB tree) against two brute-force kernels and a closed form."""

import numpy as np

from conftest import box
from distance_oracle import brute_closest, brute_distances
from pipeline.mesh import distance


def test_tree_distances_and_closest_points_equal_every_triangle_tested():
    # Random triangles, and points near them, far from them and on them: the
    # tree's answer, the triangle-frame kernel and Ericson's Voronoi regions
    # answer the same question three ways (measured agreement: 4e-16).
    rng = np.random.default_rng(20261215)
    tri = rng.normal(size=(400, 3, 3))
    points = np.concatenate([rng.normal(size=(200, 3)), 5 * rng.normal(size=(100, 3)), tri[:100].mean(axis=1)])
    vertices, faces = tri.reshape(-1, 3), np.arange(3 * len(tri)).reshape(-1, 3)
    expected = brute_distances(points, vertices, faces)
    reference_points, reference = brute_closest(points, vertices, faces)
    np.testing.assert_allclose(reference, expected, rtol=0, atol=1e-12)
    closest, found = distance.closest_points_on_mesh(points, vertices, faces)
    np.testing.assert_allclose(found, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(closest - points, axis=1), found, rtol=0, atol=1e-12)
    np.testing.assert_allclose(closest, reference_points, rtol=0, atol=1e-9)
    np.testing.assert_allclose(distance.surface_distances(vertices, faces, points), expected, rtol=0, atol=1e-12)
    assert found[-100:].max() < 1e-12  # a centroid lies on its triangle


def test_distance_to_a_box_in_closed_form():
    vertices, faces = box((2.0, 4.0, 6.0))  # centred: faces at x = +-1, y = +-2, z = +-3
    points = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 5.0, 0.0], [3.0, 5.0, 7.0], [0.5, 0.0, 0.0]])
    expected = [1.0, 2.0, np.hypot(2.0, 3.0), np.sqrt(4 + 9 + 16), 0.5]
    closest, found = distance.closest_points_on_mesh(points, vertices, faces)
    np.testing.assert_allclose(found, expected, rtol=1e-14)
    np.testing.assert_allclose(distance.surface_distances(vertices, faces, points), expected, rtol=1e-14)
    np.testing.assert_allclose(closest[3], [1.0, 2.0, 3.0], rtol=1e-14)
    single_point, single = distance.closest_points_on_mesh(points[3], vertices, faces)
    assert single_point.shape == (3,) and np.ndim(single) == 0 and single == found[3]
