"""The model frame of docs/design.md (seed section 4.1), found from the stapes mesh.

y is the piston direction: the normal of the footplate, pointing from the
stapes head to the footplate (into the vestibule); x is the long axis of the
footplate; z = x cross y; the origin is the footplate centre (landmark KAR).

Without landmarks the footplate is found as the largest flat face of the
stapes at one of its ends: for candidate directions d on a Fibonacci sphere,
the area of the faces whose normal lies within :data:`FLAT_DEGREES` of d and
which lie within :data:`PLATE_DEPTH_FRACTION` of the stapes' length of the
bone's extreme along d (a fraction, so that a guinea-pig stapes of 1.4 mm is
treated as a human one of 3.5 mm); the
best d is then refined by fitting a plane to those faces (the vestibular
surface of the footplate). The stapes head lies at
the other end, so that normal points from the head to the footplate: it is
y. The footplate centre is the area-weighted centroid of those faces, and x
its principal long axis in the plane, with its sign chosen so that the
largest component of x in the mesh axes is positive (a mesh carries no
anterior/posterior label): that is :func:`stapes_frame`. The landmark KH5
decides the sense (:func:`orient_by_landmarks`); :func:`model_frame` is the two
together, the model frame stage 05 writes.

A frame is returned as ``origin_mm`` (3,) and ``rotation`` (3, 3) whose rows
are x, y, z in mesh coordinates, so ``model = (mesh - origin) @ rotation.T``.
"""

import numpy as np

from ..core.errors import UserError
from ..mesh import triangles as mesh_triangles

#: Faces within this angle of a direction count as facing it (wide enough for
#: the stair steps of a CT surface, whose facets tilt up to 35 degrees).
FLAT_DEGREES = 40.0

#: Depth of the footplate's vestibular surface below the stapes' extreme, as a
#: fraction of the stapes' length (its largest point distance): 0.25 mm on the
#: 3.8 mm human stapes it was chosen on.
PLATE_DEPTH_FRACTION = 0.066

#: Directions of the fine Fibonacci grid of the footplate search (2.4 degrees apart at most).
N_DIRECTIONS = 4000

#: The coarse grid scored first (:func:`_largest_end_face`), the share of its
#: best score that makes a coarse direction a candidate, and the radius of
#: the fine grid's search around each candidate (beyond the coarse grid's
#: covering radius of 7.7 degrees).
N_COARSE = 400
CANDIDATE_FRACTION = 0.7
REFINE_DEGREES = 12.0


def fibonacci_directions(n=N_DIRECTIONS):
    """(n, 3) unit vectors spread evenly over the sphere (deterministic)."""
    i = np.arange(n) + 0.5
    polar = np.arccos(1 - 2 * i / n)
    azimuth = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], axis=1)


def face_normals_areas(vertices, faces):
    """Unit normals (n, 3), areas (n,) and centroids (n, 3) of the faces."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    crosses = mesh_triangles.cross(tri)
    return (mesh_triangles.normals(crosses=crosses), mesh_triangles.area(crosses=crosses),
            mesh_triangles.centroid(tri))


def smoothed_normals(vertices_mm, faces, iterations=10):
    """Face normals of a Taubin-smoothed copy (trimesh): the stair steps of a CT
    surface tilt its facets' normals up to 55 degrees from the surface's, which
    would hide a tilted footplate from any cone of directions; the smoothing
    (volume-preserving, a few voxels wide) only chooses faces, all positions
    used in fits are the mesh's own."""
    import trimesh

    mesh = trimesh.Trimesh(np.array(vertices_mm, dtype=float), np.asarray(faces), process=False)
    trimesh.smoothing.filter_taubin(mesh, iterations=iterations)
    return face_normals_areas(mesh.vertices, faces)[0]


def footplate_faces(vertices_mm, faces, direction, normals, depth_mm):
    """Mask of the faces of the flat end face that looks along ``direction``.

    ``normals`` (n, 3) are the faces' unit normals used for choosing (see
    :func:`smoothed_normals`); ``depth_mm`` the slab below the extreme.
    """
    _, _, centroids = face_normals_areas(vertices_mm, faces)
    height = centroids @ direction
    top = np.asarray(vertices_mm) @ direction
    facing = normals @ direction > np.cos(np.radians(FLAT_DEGREES))
    return facing & (height > top.max() - depth_mm)


def plate_depth_mm(vertices_mm):
    """The footplate slab's depth for this stapes: :data:`PLATE_DEPTH_FRACTION` of its length."""
    from .landmarks import bone_length_mm

    return PLATE_DEPTH_FRACTION * bone_length_mm(vertices_mm)


def footplate_normal(vertices_mm, faces, normals, depth_mm, n_refine=16):
    """Unit normal of the footplate's vestibular surface (from the head to the footplate) and its faces.

    The first guess, the direction of the largest end face, is refined by a
    plane fitted to the positions of the footplate faces (the normal of least
    area second moment), not by their normals: the normals of a stair-stepped
    CT surface cluster on the voxel axes and diagonals whatever the plate's
    tilt, its positions do not. The refinement is a fixed-point iteration on
    the set of faces; where it cycles between sets (seen on a real stapes: two
    sets whose fitted normals differ by 0.11 degrees, each selecting the
    other), the plane is fitted to the union of the cycle's sets, so the
    answer does not depend on where the iteration entered the cycle, i.e. on
    how the mesh lies in its axes.

    Returns
    -------
    direction : (3,) float
    plate : (n_faces,) bool
        The faces the direction was fitted to.
    """
    vertices = np.asarray(vertices_mm, dtype=float)
    faces = np.asarray(faces)
    _, areas, centroids = face_normals_areas(vertices, faces)
    direction = _largest_end_face(vertices, normals, areas, centroids, depth_mm)

    def fitted_normal(mask, towards):
        _, _, scatter = area_moments(vertices[faces[mask]])
        _, vectors = np.linalg.eigh(scatter)
        return vectors[:, 0] if vectors[:, 0] @ towards > 0 else -vectors[:, 0]

    start = direction

    def step(mask):
        return footplate_faces(vertices, faces, fitted_normal(mask, start), normals, depth_mm)

    plate = settle(footplate_faces(vertices, faces, start, normals, depth_mm), step, n_refine)
    if plate.any():
        direction = fitted_normal(plate, start)
    return direction, plate


def settle(first, step, n_max):
    """The set a fixed-point iteration on boolean masks settles to: its fixed point, or the union of its cycle.

    Parameters
    ----------
    first : (n,) bool
    step : callable
        Mask -> next mask.
    n_max : int
        Steps at most; the last mask is returned if nothing repeats by then.

    Returns
    -------
    (n,) bool
        ``first, step(first), ...`` until a mask repeats: that mask when it
        is a fixed point, else the union of the masks of the cycle, which is
        the same whichever of them the iteration met first.
    """
    seen = []
    mask = np.asarray(first, dtype=bool)
    for _ in range(n_max):
        if not mask.any():
            return mask
        key = mask.tobytes()
        if key in seen:
            cycle = seen[seen.index(key):]
            return np.logical_or.reduce([np.frombuffer(member, dtype=bool) for member in cycle])
        seen.append(key)
        mask = np.asarray(step(mask), dtype=bool)
    return mask


def area_moments(triangles):
    """Area, centroid and central second moment ``int (x - c)(x - c)^T dA`` of triangles (k, 3, 3).

    Exact for the flat triangles: ``int x x^T dA = A/12 (sum v v^T + s s^T)``
    with s the sum of the corners.
    """
    area = mesh_triangles.area(triangles)
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    total = area.sum()
    centroid = area @ (a + b + c) / (3 * total)
    a, b, c = a - centroid, b - centroid, c - centroid
    s = a + b + c
    weight = area[:, None] / 12
    second = (a * weight).T @ a + (b * weight).T @ b + (c * weight).T @ c + (s * weight).T @ s
    return total, centroid, second


def end_face_scores(vertices, normals, areas, centroids, depth_mm, directions, chunk=256):
    """Area (mm^2) of the end face along each direction (k, 3): faces facing it within the slab at the extreme."""
    cosine = np.cos(np.radians(FLAT_DEGREES))
    scores = np.empty(len(directions))
    for start in range(0, len(directions), chunk):
        d = directions[start:start + chunk].T
        top = (vertices @ d).max(axis=0)
        on_end = ((normals @ d) > cosine) & ((centroids @ d) > top - depth_mm)
        scores[start:start + chunk] = areas @ on_end
    return scores


def _largest_end_face(vertices, normals, areas, centroids, depth_mm):
    """The direction d of the :data:`N_DIRECTIONS` grid whose end face is largest, searched coarse to fine.

    All :data:`N_COARSE` directions of a coarse Fibonacci grid are scored;
    then only the directions of the fine grid within :data:`REFINE_DEGREES`
    of a coarse one that scores at least :data:`CANDIDATE_FRACTION` of the
    best. The fine grid's best direction lies within the coarse grid's
    covering radius (7.7 degrees for 400) of some coarse direction; that one
    is a candidate unless the score drops by more than 30 % over those few
    degrees, which on the stapes meshes measured it never came near: of the
    coarse directions within 12 degrees of the fine optimum, the best scored
    the coarse maximum, on the OpenEar stapes, its CT-like copy (50k faces)
    and the synthetic stapes of the tests (smooth and stair-stepped), each in
    6 random poses (mirrored in half), and every pose gave the frame of the
    full search bit for bit (``benchmarks/bench_frame.py``). About 700
    directions are scored instead of 4,000: 5-6 times faster (3.7 s -> 0.6 s on
    the 50k-face CT-like stapes).
    """
    coarse = fibonacci_directions(N_COARSE)
    coarse_scores = end_face_scores(vertices, normals, areas, centroids, depth_mm, coarse)
    candidates = coarse[coarse_scores >= CANDIDATE_FRACTION * coarse_scores.max()]
    fine = fibonacci_directions()
    near = np.flatnonzero((fine @ candidates.T).max(axis=1) >= np.cos(np.radians(REFINE_DEGREES)))
    scores = end_face_scores(vertices, normals, areas, centroids, depth_mm, fine[near])
    return fine[near[np.argmax(scores)]]


def stapes_frame(vertices_mm, faces, path=None):
    """Model frame from a stapes mesh.

    Returns
    -------
    origin_mm : (3,) float
        Footplate centre.
    rotation : (3, 3) float
        Rows x, y, z (unit, right-handed) in mesh coordinates.
    info : dict
        ``footplate_area_mm2``, ``footplate_length_mm`` and ``_width_mm``
        (extents along x and z), ``plane_rms_mm`` (RMS distance of the
        plate's faces from the fitted plane: how flat it is), ``method``.
    """
    normals = smoothed_normals(vertices_mm, faces)
    y, plate = footplate_normal(vertices_mm, faces, normals, plate_depth_mm(vertices_mm))
    if not plate.any():
        raise UserError(path, "no flat footplate surface found on the stapes mesh")
    area, origin, scatter = area_moments(np.asarray(vertices_mm, dtype=float)[np.asarray(faces)[plate]])
    in_plane = scatter - np.outer(scatter @ y, y) - np.outer(y, y @ scatter)
    _, vectors = np.linalg.eigh(in_plane)
    x = vectors[:, -1] - (vectors[:, -1] @ y) * y
    x /= np.linalg.norm(x)
    if x[np.argmax(np.abs(x))] < 0:
        x = -x
    z = np.cross(x, y)
    rotation = np.stack([x, y, z])
    plate_vertices = np.asarray(vertices_mm)[np.unique(np.asarray(faces)[plate])] - origin
    # RMS distance of the plate's faces from their fitted plane: sqrt(least area moment / area).
    plane_rms = float(np.sqrt(max(np.linalg.eigvalsh(scatter)[0], 0.0) / area))
    info = {
        "method": "footplate from the stapes mesh (largest flat end face)",
        "footplate_area_mm2": float(area),
        "plane_rms_mm": plane_rms,
        "footplate_length_mm": float(np.ptp(plate_vertices @ x)),
        "footplate_width_mm": float(np.ptp(plate_vertices @ z)),
    }
    return origin, rotation, info


def to_model(points_mm, origin_mm, rotation):
    """Mesh coordinates (..., 3) to model coordinates."""
    return (np.asarray(points_mm) - origin_mm) @ np.asarray(rotation).T


def tensor_to_model(tensor, rotation):
    """A 3x3 tensor from mesh axes to model axes: R T R^T."""
    rotation = np.asarray(rotation)
    return rotation @ np.asarray(tensor) @ rotation.T


def orient_by_landmarks(rotation, origin_mm, anterior_point_mm):
    """Turn x (and z with it) to point anterior: towards the lig. mallei anterius KH5.

    The footplate's long axis runs anterior-posterior; a mesh alone cannot
    tell which end is which, the landmark can. y is kept, so the frame stays
    right-handed.
    """
    rotation = np.array(rotation, dtype=float)
    if (np.asarray(anterior_point_mm) - origin_mm) @ rotation[0] < 0:
        rotation[0], rotation[2] = -rotation[0], -rotation[2]
    return rotation


#: How :func:`model_frame` chose the sign of x (``frame.json``'s ``x_sign``).
X_SIGN = "x towards KH5 (anterior) of the landmarks"


def model_frame(stapes_vertices_mm, stapes_faces, kh5_mm, path=None, stapes=None):
    """The model frame, complete: :func:`stapes_frame` with x turned towards KH5 (:func:`orient_by_landmarks`).

    The mesh gives the origin, y and the line of x; the landmark KH5 (lig.
    mallei anterius) gives the sense of x: origin -> KH5 has x > 0.

    Parameters
    ----------
    stapes_vertices_mm, stapes_faces : array_like
        The stapes mesh (mm).
    kh5_mm : (3,) array_like
        KH5 in mesh coordinates.
    path : optional
        Named in the error when the stapes has no footplate.
    stapes : tuple, optional
        A :func:`stapes_frame` of the same mesh already found (stage 05 needs
        it before the landmarks are placed), so it is not found twice.

    Returns
    -------
    origin_mm : (3,) float
    rotation : (3, 3) float
        Rows x, y, z in mesh coordinates.
    info : dict
        That of :func:`stapes_frame`, with ``x_sign`` (:data:`X_SIGN`).
    """
    origin, rotation, info = stapes if stapes is not None else stapes_frame(stapes_vertices_mm, stapes_faces, path)
    return origin, orient_by_landmarks(rotation, origin, kh5_mm), {**info, "x_sign": X_SIGN}
