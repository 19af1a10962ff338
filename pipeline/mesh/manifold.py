"""The manifold3d ``Manifold`` of a triangle mesh, and a mesh from one.

manifold3d takes its arrays in its own types (float64 vertices, uint64
faces, contiguous) and hands out read-only views; these two functions are
the one place that converts, both ways.
"""

import numpy as np


def from_mesh(vertices, faces):
    """manifold3d ``Manifold`` of a mesh, not checked: its ``status()`` tells whether manifold3d accepts it.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (n, 3) int

    Returns
    -------
    manifold3d.Manifold
    """
    import manifold3d

    return manifold3d.Manifold(manifold3d.Mesh64(
        vert_properties=np.ascontiguousarray(vertices, dtype=np.float64),
        tri_verts=np.ascontiguousarray(faces, dtype=np.uint64),
    ))


def to_mesh(solid):
    """Vertices (m, 3) float64 and faces (n, 3) int64 of a manifold3d ``Manifold``, as writable copies.

    Copies: manifold3d hands out read-only views, which it refuses as input.
    """
    out = solid.to_mesh64()
    return np.array(out.vert_properties[:, :3], dtype=np.float64), np.array(out.tri_verts, dtype=np.int64)
