"""The model frame of docs/design.md (seed section 4.1), found from the stapes and the incus, or from hand landmarks.

y is the piston direction: the normal of the footplate, pointing from the
stapes head to the footplate (into the vestibule); x is the long axis of the
footplate; z = x cross y; the origin is the footplate centre (landmark KAR).

From the meshes (:func:`stapes_frame`): the stapes head is where the stapes
meets the incus, the footplate the stapes end away from it
(:mod:`pipeline.anatomy.chain`); the head -> far-end direction is the
piston axis' first estimate. The footplate's vestibular surface is then the
largest flat end face **within** :data:`CONE_DEGREES` of that direction (for
candidate directions d of a Fibonacci grid inside the cone, the area of the
faces whose normal lies within :data:`FLAT_DEGREES` of d and which lie within
:data:`PLATE_DEPTH_FRACTION` of the stapes' length of the bone's extreme
along d), refined by fitting a plane to those faces. The plane's normal is y:
the fit refines the direction, it never chooses the end (on real stapes the
largest flat face at an end is often the flat side of the crura ring, 90
degrees off). Where no plate is found inside the cone, y is the head ->
far-end direction and the frame says so. The footplate centre is the
area-weighted centroid of the plate's faces, and x its principal long axis in
the plane, with its sign chosen so that the largest component of x in the
mesh axes is positive (a mesh carries no anterior/posterior label). The
landmark KH5 decides the sense (:func:`orient_by_landmarks`);
:func:`model_frame` is the two together.

From hand landmarks (:func:`hand_frame`): origin KAR, y from KAS (the
stapes head at the incudostapedial joint) to KAR, x the anterior direction
KA1 -> KH5 made perpendicular to y: the points fully set the frame, so
moving KAR, KAS, KH5 or KA1 in 3D Slicer moves it (docs/landmarks.md).

A frame is returned as ``origin_mm`` (3,) and ``rotation`` (3, 3) whose rows
are x, y, z in mesh coordinates, so ``model = (mesh - origin) @ rotation.T``.
"""

import numpy as np

from ..core.errors import InputError
from ..mesh import triangles as mesh_triangles
from .landmarks import bone_length_mm
from . import chain

#: Faces within this angle of a direction count as facing it (wide enough for
#: the stair steps of a CT surface, whose facets tilt up to 35 degrees).
FLAT_DEGREES = 40.0

#: Depth of the footplate's vestibular surface below the stapes' extreme, as a
#: fraction of the stapes' length (its largest point distance): 0.25 mm on the
#: 3.8 mm human stapes it was chosen on.
PLATE_DEPTH_FRACTION = 0.066

#: Directions of the Fibonacci grid of the footplate search (2.4 degrees apart at most; about 270 inside the cone).
N_DIRECTIONS = 4000

#: The footplate plane is searched, and its fitted normal accepted, within this
#: angle of the head -> far-end axis (the piston axis' first estimate): the
#: stapes' long axis and its footplate normal differ by a few degrees in a
#: human ear, the flat side of the crura ring by 90.
CONE_DEGREES = 30.0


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
    return (mesh_triangles.normals(crosses=crosses), mesh_triangles.area(crosses=crosses), mesh_triangles.centroid(tri))


def smoothed_normals(vertices_mm, faces, iterations=10):
    """Face normals of a Taubin-smoothed copy (trimesh): the stair steps of a CT
    surface tilt its facets' normals up to 55 degrees from the surface's, which
    would hide a tilted footplate from any cone of directions; the smoothing
    (volume-preserving, a few voxels wide) only chooses faces, all positions
    used in fits are the mesh's own."""
    import trimesh  # lazy: trimesh (docs/design.md, Import costs)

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
    return PLATE_DEPTH_FRACTION * bone_length_mm(vertices_mm)


def footplate_normal(vertices_mm, faces, normals, depth_mm, around, n_refine=16, cone_degrees=None):
    """Unit normal of the footplate's vestibular surface (from the head to the footplate) and its faces.

    The first guess, the direction of the largest end face among the
    directions within ``cone_degrees`` (:data:`CONE_DEGREES`) of ``around``
    (the head -> footplate direction), is refined by a plane fitted to the
    positions of the footplate faces (the normal of least area second
    moment), not by their normals: the normals of a stair-stepped CT surface
    cluster on the voxel axes and diagonals whatever the plate's tilt, its
    positions do not. The refinement is a fixed-point iteration on the set of
    faces; where it cycles between sets (seen on a real stapes: two sets
    whose fitted normals differ by 0.11 degrees, each selecting the other),
    the plane is fitted to the union of the cycle's sets, so the answer does
    not depend on where the iteration entered the cycle, i.e. on how the mesh
    lies in its axes.

    Returns
    -------
    direction : (3,) float
        The fitted normal, or ``around`` where no plate was found or the fit
        left the cone.
    plate : (n_faces,) bool
        The faces the direction was fitted to (none when it was not).
    """
    cone = CONE_DEGREES if cone_degrees is None else cone_degrees
    around = np.asarray(around, dtype=float) / np.linalg.norm(around)
    vertices = np.asarray(vertices_mm, dtype=float)
    faces = np.asarray(faces)
    _, areas, centroids = face_normals_areas(vertices, faces)
    start = _largest_end_face(vertices, normals, areas, centroids, depth_mm, around, cone)

    def fitted_normal(mask, towards):
        _, _, scatter = area_moments(vertices[faces[mask]])
        _, vectors = np.linalg.eigh(scatter)
        return vectors[:, 0] if vectors[:, 0] @ towards > 0 else -vectors[:, 0]

    def step(mask):
        return footplate_faces(vertices, faces, fitted_normal(mask, start), normals, depth_mm)

    plate = settle(footplate_faces(vertices, faces, start, normals, depth_mm), step, n_refine)
    if not plate.any():
        return around, plate
    direction = fitted_normal(plate, start)
    if direction @ around < np.cos(np.radians(cone)):
        return around, np.zeros(len(faces), dtype=bool)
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
            cycle = seen[seen.index(key) :]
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
        d = directions[start : start + chunk].T
        top = (vertices @ d).max(axis=0)
        on_end = ((normals @ d) > cosine) & ((centroids @ d) > top - depth_mm)
        scores[start : start + chunk] = areas @ on_end
    return scores


def _largest_end_face(vertices, normals, areas, centroids, depth_mm, around, cone_degrees):
    """The direction d of the :data:`N_DIRECTIONS` grid within ``cone_degrees`` of ``around`` whose end face is largest.

    ``around`` itself is scored too, so the cone is never empty. The end
    faces near the far end of the stapes are the footplate's; the cone keeps
    the flat sides of the crura ring and a flat head (90 degrees off) out.
    """
    fine = fibonacci_directions()
    inside = fine[fine @ around >= np.cos(np.radians(cone_degrees))]
    candidates = np.concatenate([around[None, :], inside])
    scores = end_face_scores(vertices, normals, areas, centroids, depth_mm, candidates)
    return candidates[int(np.argmax(scores))]


def stapes_frame(vertices_mm, faces, head_mm, path=None):
    """Model frame from a stapes mesh and its head (the incudostapedial joint).

    Parameters
    ----------
    vertices_mm, faces : array_like
        The stapes mesh (mm).
    head_mm : (3,) array_like
        The stapes head: where it meets the incus
        (:func:`pipeline.anatomy.chain.contact_centre`).
    path : optional
        Named in errors.

    Returns
    -------
    origin_mm : (3,) float
        Footplate centre.
    rotation : (3, 3) float
        Rows x, y, z (unit, right-handed) in mesh coordinates.
    info : dict
        ``footplate_area_mm2``, ``footplate_length_mm`` and ``_width_mm``
        (extents along x and z), ``plane_rms_mm`` (RMS distance of the
        plate's faces from the fitted plane: how flat it is), ``method``,
        and the independent estimates: ``head_mm``, ``far_centroid_mm`` (the
        far-end slab's centroid), ``axis_head_to_far`` (unit),
        ``plate_normal_found`` (False: y is the head -> far direction),
        ``piston_axis_estimates_deg`` (plate normal to head -> far),
        ``footplate_centre_estimates_mm`` (plate centroid to the far-end
        centroid, perpendicular to y), ``x_line_estimates_deg`` (the plate's
        long axis to the far-end slab's, as lines), ``far_end_last_step_deg``.
    """
    vertices = np.asarray(vertices_mm, dtype=float)
    faces = np.asarray(faces)
    length = bone_length_mm(vertices)
    head = np.asarray(head_mm, dtype=float)
    far_centre, axis, slab, last_step = chain.far_end(vertices, faces, head, length)
    normals = smoothed_normals(vertices, faces)
    y, plate = footplate_normal(vertices, faces, normals, plate_depth_mm(vertices), axis)
    found = bool(plate.any())
    if not found:
        plate = slab  # the far end stands in for the plate: its centre and long axis, y the head -> far axis
    if not plate.any():
        raise InputError(path, "no footplate found at the stapes end away from the incus")
    area, origin, scatter = area_moments(vertices[faces[plate]])
    if not found:
        # The slab's centroid lies inside the plate; its vestibular face is the slab's extreme along y.
        origin = origin + ((vertices - origin) @ y).max() * y
    in_plane = scatter - np.outer(scatter @ y, y) - np.outer(y, y @ scatter)
    _, vectors = np.linalg.eigh(in_plane)
    x = vectors[:, -1] - (vectors[:, -1] @ y) * y
    x /= np.linalg.norm(x)
    if x[np.argmax(np.abs(x))] < 0:
        x = -x
    z = np.cross(x, y)
    rotation = np.stack([x, y, z])
    plate_vertices = vertices[np.unique(faces[plate])] - origin
    # RMS distance of the plate's faces from their fitted plane: sqrt(least area moment / area).
    plane_rms = float(np.sqrt(max(np.linalg.eigvalsh(scatter)[0], 0.0) / area))
    apart = far_centre - origin
    slab_x = chain.in_plane_long_axis(vertices, faces, slab, y)
    info = {
        "method": (
            "footplate at the stapes end away from the incus; its plane within "
            f"{CONE_DEGREES:g} degrees of the head -> far-end axis"
            if found
            else "footplate at the stapes end away from the incus; no flat plate within "
            f"{CONE_DEGREES:g} degrees of the head -> far-end axis: y is that axis"
        ),
        "footplate_area_mm2": float(area) if found else None,
        "plane_rms_mm": plane_rms if found else None,
        "footplate_length_mm": float(np.ptp(plate_vertices @ x)),
        "footplate_width_mm": float(np.ptp(plate_vertices @ z)),
        "plate_normal_found": found,
        "head_mm": head.tolist(),
        "far_centroid_mm": far_centre.tolist(),
        "axis_head_to_far": axis.tolist(),
        "piston_axis_estimates_deg": float(np.degrees(np.arccos(np.clip(y @ axis, -1, 1)))),
        "footplate_centre_estimates_mm": float(np.linalg.norm(apart - (apart @ y) * y)),
        "x_line_estimates_deg": float(np.degrees(np.arccos(np.clip(abs(slab_x @ x), -1, 1)))),
        "far_end_last_step_deg": float(last_step),
    }
    return origin, rotation, info


def to_model(points_mm, origin_mm, rotation):
    """Mesh coordinates (..., 3) to model coordinates."""
    return (np.asarray(points_mm) - origin_mm) @ np.asarray(rotation).T


def bone_lengths_mm(vertices_mm, origin_mm, rotation):
    """Bone -> length (mm) as the anatomists measure it.

    Malleus and incus: the total length, the largest distance between two
    points of the bone (:func:`pipeline.anatomy.landmarks.bone_length_mm`). Stapes: its height, from the
    footplate plane (the model frame's y = 0) to the head, which is what a
    stapes' "length" is.

    Parameters
    ----------
    vertices_mm : dict
        Bone -> (n, 3) float, mesh coordinates, mm.
    origin_mm : (3,) float
    rotation : (3, 3) float
        The model frame (:func:`to_model`).

    Returns
    -------
    dict
        Bone -> float, mm.
    """
    lengths = {}
    for bone, vertices in vertices_mm.items():
        if bone == "stapes":
            lengths[bone] = float(-to_model(vertices, origin_mm, rotation)[:, 1].min())
        else:
            lengths[bone] = bone_length_mm(vertices)
    return lengths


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


def model_frame(stapes_vertices_mm, stapes_faces, kh5_mm, head_mm=None, path=None, stapes=None):
    """The model frame, complete: :func:`stapes_frame` with x turned towards KH5 (:func:`orient_by_landmarks`).

    The mesh gives the origin, y and the line of x; the landmark KH5 (lig.
    mallei anterius) gives the sense of x: origin -> KH5 has x > 0.

    Parameters
    ----------
    stapes_vertices_mm, stapes_faces : array_like
        The stapes mesh (mm).
    kh5_mm : (3,) array_like
        KH5 in mesh coordinates.
    head_mm : (3,) array_like, optional
        The stapes head (:func:`stapes_frame`); needed unless ``stapes`` is given.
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
    origin, rotation, info = (
        stapes if stapes is not None else stapes_frame(stapes_vertices_mm, stapes_faces, head_mm, path)
    )
    return origin, orient_by_landmarks(rotation, origin, kh5_mm), {**info, "x_sign": X_SIGN}


#: The points that set a frame from landmarks (``[frame]`` of specimen.toml may name others):
#: the origin, the piston axis y (from the first point to the second) and the
#: anterior direction x is made from (first to second, then perpendicular to y).
HAND_FRAME_POINTS = {"origin": "KAR", "piston": ("KAS", "KAR"), "anterior": ("KA1", "KH5")}


def hand_frame(points_mm, origin="KAR", piston=("KAS", "KAR"), anterior=("KA1", "KH5"), source=None):
    """The model frame set fully by landmarks.

    origin = ``points[origin]`` (the footplate centre KAR); y = unit(points
    piston[1] - points piston[0]) (from the stapes head at the joint KAS into
    the vestibule through KAR: medial); x = the direction anterior[0] ->
    anterior[1] (the hinge KA1 -> KH5: anterior) minus its part along y,
    made unit; z = x cross y. The hinge rather than KAR -> KH5: the
    anterior ligament sits 2-3 mm above the footplate, so KAR -> KH5 leans
    superior by tens of degrees, while the hinge runs nearly horizontally
    anterior-posterior, as the footplate's long axis does.

    Parameters
    ----------
    points_mm : dict
        Label -> (3,) mm, any right-handed coordinates.
    origin : str
    piston, anterior : (str, str)
        Labels of ``points_mm``.
    source : optional
        Named in the error.

    Returns
    -------
    origin_mm : (3,) float
    rotation : (3, 3) float
        Rows x, y, z.
    info : dict
        ``method`` (one line) and the points used.

    Raises
    ------
    InputError
        A label missing, the piston's two points coinciding, or the anterior
        direction (nearly) along the piston axis (within 10 degrees).
    """
    names = [origin, *piston, *anterior]
    missing = [label for label in names if label not in points_mm]
    if missing:
        raise InputError(source, f"the frame needs landmarks {', '.join(missing)}")
    p = {label: np.asarray(points_mm[label], dtype=float) for label in names}
    y = p[piston[1]] - p[piston[0]]
    if not np.linalg.norm(y) > 1e-9:
        raise InputError(source, f"the frame's piston axis {piston[0]} -> {piston[1]}: the two points coincide")
    y = y / np.linalg.norm(y)
    a = p[anterior[1]] - p[anterior[0]]
    x = a - (a @ y) * y
    if not np.linalg.norm(x) > np.sin(np.radians(10.0)) * np.linalg.norm(a) or not np.linalg.norm(a) > 0:
        raise InputError(
            source,
            f"the frame's anterior direction {anterior[0]} -> {anterior[1]} runs (nearly) "
            f"along the piston axis {piston[0]} -> {piston[1]}: no x can be made from it",
        )
    x = x / np.linalg.norm(x)
    rotation = np.stack([x, y, np.cross(x, y)])
    method = (
        f"from landmarks: origin {origin}, y {piston[0]} -> {piston[1]}, "
        f"x {anterior[0]} -> {anterior[1]} perpendicular to y"
    )
    return (
        p[origin].copy(),
        rotation,
        {"method": method, "origin": origin, "piston": list(piston), "anterior": list(anterior)},
    )


def frame_difference(frame_a, frame_b):
    """How far two frames (origin_mm, rotation) lie apart: origin (mm), y and x (degrees; x as lines)."""
    (oa, ra), (ob, rb) = frame_a[:2], frame_b[:2]
    cos_y = float(np.clip(np.asarray(ra)[1] @ np.asarray(rb)[1], -1, 1))
    cos_x = float(np.clip(abs(np.asarray(ra)[0] @ np.asarray(rb)[0]), -1, 1))
    return {
        "origin_mm": float(np.linalg.norm(np.asarray(oa) - ob)),
        "y_deg": float(np.degrees(np.arccos(cos_y))),
        "x_deg": float(np.degrees(np.arccos(cos_x))),
    }
