"""Anatomy of the whole chain that holds on real segmentations: joints, stapes axis, umbo, ear side.

A bone mesh carries no labels, and a flat face is no anatomy: on real
stapes (cone-beam CT, coarse VTK surfaces) the largest flat face at an end is
often the flat side of the crura ring, 90 degrees off the footplate. What
does not change from a micro-CT at 0.02 mm to a clinical CT at 0.25 mm, or
between a smooth and a stair-stepped surface, is how the bones touch:

* the **stapes head** is where the stapes meets the incus' lenticular
  process (:func:`contact_centre`); the **footplate** is the stapes end away
  from it (:func:`far_end`): the stapes' surface in the slab of
  :data:`FAR_SLAB_FRACTION` of its length at its far end along the
  head -> far direction, found by a fixed-point iteration from the stapes'
  centroid. Head -> far-end centroid is the piston axis' first estimate;
  a footplate plane fitted within a cone round it refines the normal
  (:mod:`pipeline.anatomy.frame`), it never chooses it;
* the **umbo** is the manubrium tip: the malleus point farthest from the
  incudomallear joint (the malleus-incus contact, :func:`umbo_far_from_joint`).
  The manubrium is the malleus' longest reach from the joint (6-7 mm in a
  human; the anterior process 3-4 mm);
* the **ear side** is the chirality of the chain (:func:`chain_chirality`).

Units are mm; points and directions are in the meshes' (right-handed)
coordinates.
"""

import numpy as np
from scipy.spatial import cKDTree

from ..mesh import triangles as mesh_triangles

#: Stapes (or malleus) vertices within the closest approach plus this
#: fraction of the bone's length (plus the bone's mean edge) of the other bone form
#: the joint's contact region: 0.2 mm on a 3.4 mm human stapes, about the
#: radius of the head's articular facet.
CONTACT_FRACTION = 0.06

#: Depth of the far-end slab of the stapes, as a fraction of its length
#: (1.0 mm on a 3.4 mm stapes): deep enough to hold the whole footplate
#: (0.3 mm thick, 3 mm long) when the head -> far direction is off by up to
#: about 25 degrees, so the slab's centroid is not pulled towards one end
#: of the plate (a thin slab would be, and the iteration would drift: on a
#: 3 mm plate a 0.3 mm slab has a fixed point 17 degrees off).
FAR_SLAB_FRACTION = 0.3

#: Iterations of the far-end fixed point (it settles in 3-5 on the meshes tried).
FAR_ITERATIONS = 12

#: |normalized triple product| below which the chain's chirality is unsure
#: (1 for three orthogonal directions; 0.25 is about 15 degrees from coplanar).
CHIRALITY_MARGIN = 0.25


def unit(vector):
    """The unit vector along ``vector`` (3,); ValueError for a zero vector."""
    vector = np.asarray(vector, dtype=np.float64)
    length = np.linalg.norm(vector)
    if not length > 0:
        raise ValueError("a direction between two coinciding points")
    return vector / length


def angle_deg(a, b, line=False):
    """Angle (degrees) between two directions (3,); ``line``: between the lines (0-90, sense ignored)."""
    cosine = float(unit(a) @ unit(b))
    return float(np.degrees(np.arccos(np.clip(abs(cosine) if line else cosine, -1.0, 1.0))))


def mean_edge_mm(vertices, faces):
    """Mean edge length (mm) of a mesh: its resolution, which tolerances scale with."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    return float(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).mean())


def surface_centroid(vertices, faces, mask=None):
    """Area-weighted centroid (3,) of the faces (all, or those of ``mask``): independent of how densely a region is meshed."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    area = mesh_triangles.area(tri)
    centres = mesh_triangles.centroid(tri)
    if mask is not None:
        area, centres = area[mask], centres[mask]
    return area @ centres / area.sum()


def contact_centre(vertices, faces, other_vertices, length_mm, fraction=CONTACT_FRACTION):
    """Where a bone meets another: the centroid of its vertices nearest the other bone.

    Parameters
    ----------
    vertices, faces : (n, 3) float, (k, 3) int
        The bone (mm).
    other_vertices : (m, 3) float
        The other bone's vertices (mm).
    length_mm : float
        The bone's length; the contact region is its vertices within the
        closest approach plus ``fraction * length_mm`` plus the bone's own
        mean edge (vertex spacing: on a coarse mesh the nearest vertices lie
        up to an edge from the true contact).

    Returns
    -------
    centre : (3,) float
        The region's centroid (on or just inside the bone's surface).
    gap_mm : float
        The closest vertex-to-vertex approach (an upper bound of the gap).
    n_vertices : int
        Vertices in the region.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    distance, _ = cKDTree(np.asarray(other_vertices, dtype=np.float64)).query(vertices)
    gap = float(distance.min())
    near = distance <= gap + fraction * length_mm + mean_edge_mm(vertices, faces)
    return vertices[near].mean(axis=0), gap, int(near.sum())


def far_end(vertices, faces, head_mm, length_mm, depth_fraction=FAR_SLAB_FRACTION, n_iter=FAR_ITERATIONS):
    """The stapes end away from its head: the far-end slab, its centroid and the head -> far direction.

    Starting from the direction head -> surface centroid, the slab is the
    faces whose centroids lie within ``depth_fraction * length_mm`` of the
    bone's extreme along the direction; the direction is then head -> the
    slab's area centroid, repeated ``n_iter`` times (a fixed number: the
    answer does not depend on a convergence test).

    Returns
    -------
    centre_mm : (3,) float
        Area centroid of the far-end slab (inside the footplate: its two faces and rim).
    direction : (3,) float
        Unit, head -> ``centre_mm``.
    slab : (k,) bool
        The faces of the slab.
    last_step_deg : float
        How far the last iteration turned the direction (its convergence).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    tri = vertices[faces]
    area, centres = mesh_triangles.area(tri), mesh_triangles.centroid(tri)
    head = np.asarray(head_mm, dtype=np.float64)
    direction = unit(area @ centres / area.sum() - head)
    step = 0.0
    for _ in range(n_iter):
        height = (centres - head) @ direction
        slab = height > height.max() - depth_fraction * length_mm
        centre = area[slab] @ centres[slab] / area[slab].sum()
        new = unit(centre - head)
        step = angle_deg(new, direction)
        direction = new
    return centre, direction, slab, step


def in_plane_long_axis(vertices, faces, mask, normal):
    """The long axis (unit, sense arbitrary) of the faces of ``mask`` projected on the plane of ``normal``."""
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)[mask]]
    area, centres = mesh_triangles.area(tri), mesh_triangles.centroid(tri)
    centred = centres - area @ centres / area.sum()
    centred = centred - np.outer(centred @ normal, normal)
    _, vectors = np.linalg.eigh((centred * area[:, None]).T @ centred)
    axis = vectors[:, -1] - (vectors[:, -1] @ normal) * normal
    return unit(axis)


def umbo_far_from_joint(malleus_vertices, joint_mm):
    """The umbo as the malleus vertex farthest from the incudomallear joint (the manubrium tip)."""
    malleus_vertices = np.asarray(malleus_vertices, dtype=np.float64)
    return malleus_vertices[np.argmax(np.linalg.norm(malleus_vertices - joint_mm, axis=1))].copy()


def umbo_on_long_axis(malleus_vertices, mic_center_mm, long_axis):
    """The umbo as the malleus' extreme at the far-reaching end of the MIC's least-inertia axis.

    Of the two ends of the axis through the MIC's centre of mass, the
    manubrium's reaches farther (the head, the incus body and the joints
    cluster near the centre of mass); the umbo is the malleus vertex
    farthest along it. Independent of the joints and of the stapes.
    """
    malleus_vertices = np.asarray(malleus_vertices, dtype=np.float64)
    reach = (malleus_vertices - mic_center_mm) @ long_axis
    toward = long_axis if reach.max() >= -reach.min() else -long_axis
    return malleus_vertices[np.argmax(malleus_vertices @ toward)].copy()


def chain_chirality(umbo_mm, malleus_head_mm, posterior_mm, stapes_head_mm, footplate_mm, margin=CHIRALITY_MARGIN):
    """The ear side from the handedness of the chain.

    Three directions any chain has, from its own parts: down the manubrium
    ``u = umbo - malleus head`` (inferior), from the malleus to the incus
    ``p = posterior point - malleus head`` (posterior: the incus body and
    short process lie behind the malleus head), and the piston
    ``m = footplate - stapes head`` (medial). In a right ear (anterior a,
    medial m, superior s right-handed, docs/design.md) ``det[-s, -a, m] =
    det[a, m, s] > 0``: the normalized triple product ``det[u, p, m] /
    (|u||p||m|)`` is positive for a right ear, negative for a left one, and
    its size (1 for orthogonal directions, 0 for coplanar ones) is the
    margin. A mirror image flips its sign exactly.

    Returns
    -------
    dict
        ``side`` ("left"/"right"), ``triple_product`` (normalized, -1..1),
        ``unsure`` (|triple product| < ``margin``), ``margin``, ``how``.
    """
    u = unit(np.asarray(umbo_mm) - malleus_head_mm)
    p = unit(np.asarray(posterior_mm) - malleus_head_mm)
    m = unit(np.asarray(footplate_mm) - stapes_head_mm)
    triple = float(np.linalg.det(np.stack([u, p, m])))
    side = "right" if triple > 0 else "left"
    unsure = abs(triple) < margin
    return {
        "side": side,
        "triple_product": triple,
        "unsure": bool(unsure),
        "margin": margin,
        "how": (
            f"chain chirality det[umbo - malleus head, incus - malleus head, footplate - stapes head] = "
            f"{triple:+.2f} (normalized): {side} ear"
            + (f" (unsure: below the margin {margin:g}, the three directions are nearly coplanar)" if unsure else "")
        ),
    }
