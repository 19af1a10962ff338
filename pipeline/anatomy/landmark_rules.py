"""The eight landmarks placed on the repaired bones by anatomical rules (stage 05).

A mesh carries no anatomical labels, so the rules first find the anatomical
directions from the bones themselves, in a way that holds for a human or a
guinea-pig chain of either ear, with the malleus and incus as two meshes or
fused as one (``mic``), and whatever the mesh's own axes:

* **medial m**: the footplate normal of :func:`pipeline.anatomy.frame.stapes_frame`,
  from the stapes head into the vestibule (model +y); the footplate is the
  stapes end away from the stapes head, where the stapes meets the incus
  (:func:`stapes_head`, :mod:`pipeline.anatomy.chain`);
* **umbo (KH7)**: the manubrium tip, the malleus vertex farthest from the
  incudomallear joint (the malleus vertices nearest the incus). The second,
  independent estimate is the malleus end of the MIC's principal axis of
  least moment of inertia (the end reaching farther from the MIC's centre of
  mass); the distance between the two is the rule's quality figure. A fused
  MIC has no joint: the long-axis end is the rule, the MIC vertex farthest
  from its centre of mass the second estimate;
* **superior s**: from the umbo towards the MIC's centre of mass, made
  perpendicular to m;
* **posterior p**: +-(s x m), signed so that the incudo-stapedial joint lies
  posterior of the umbo (the incus's long process descends behind the
  manubrium). Where the bones are separate, the incus's centroid lying
  posterior of the malleus's is checked too.

The ear side then follows from the chirality of the chain
(:func:`pipeline.anatomy.chain.chain_chirality`), checked against the
handedness of (anterior, medial, superior) of the points
(:mod:`pipeline.anatomy.earside`).

Rules (heights are along s from the footplate centre; a *section extreme*
is the outermost point of the bone's exact cross-section by a plane, so it
lies on the surface):

=====  ====================================================================
KAS    incudo-stapedial joint: the incus (MIC) vertices within
       :data:`CONTACT_FRACTION` of its length of the stapes are the contact patch; KAS is the
       midpoint of the two bones' surface points closest to the patch's
       centroid. Without contact (a gap), the midpoint of the closest pair,
       and the gap is reported.
KAR    lig. annulare: the footplate centre, moved onto the stapes surface.
KH7    umbo: the malleus vertex farthest from the incudomallear joint
       (fused MIC: the end of its least-inertia axis).
KH5    lig. mallei anterius: the section extreme along -p (anterior) at the
       height of the lateral process LP (the malleus's most lateral vertex,
       the root of the manubrium).
KH4    m. tensor tympani: the section extreme along +m (medial) at LP's height.
KH6    lig. mallei laterale: the section extreme along -m (lateral) at the
       neck, the smallest section between LP's height and the largest
       section above it (the head).
KA1    lig. incudis posterius: the incus (MIC) vertex farthest posterior
       (along +p): the tip of the short process.
KS2    m. stapedius: the stapes section extreme along +p at its neck, the
       smallest section between the crura's junction and the head.
=====  ====================================================================

Every point has a second estimate by another route (:func:`second_estimates`,
``place(...)["estimates"]``; compared in :mod:`pipeline.anatomy.agreement`):
KH4, KH5, KH6 and KS2 are the same features found in the *second
directions* (:func:`second_directions`: medial the stapes' head -> far-end
axis, superior from the second umbo estimate, posterior signed by the
stapes-side contact centre) on vertex slabs (:func:`band_points`) instead of
exact sections, the necks as the narrowest slab (:func:`band_spread_mm`)
instead of the smallest section area; KA1's is the incus vertex farthest from
both its joints (the incudomallear contact and the stapes head; a fused MIC,
with no joint between its bones: its most posterior vertex in the second
directions).

No rule refuses a specimen: each point comes with a quality figure
(:func:`place`, ``quality``) and a one-line warning where the rule is
unsure; the thresholds below are the limits past which the rule's premise is
doubtful (a gap at the joint, no clear neck, a footplate that is not flat,
two estimates of the umbo that disagree, a lever ratio far from the
species').
"""

import numpy as np
from scipy.spatial import cKDTree

from . import chain, earside, frame, landmarks
from ..mesh import massprops, triangles
from ..mesh.distance import closest_points_on_mesh

LABELS = landmarks.LABELS

# Lengths are fractions of a bone's length (its largest point distance), so the
# rules treat a guinea-pig chain as a scaled human one; the human values they
# were chosen at are given.
#: Incus vertices within this fraction of the incus's length of the stapes form
#: the joint's contact patch (0.1 mm on a 6.8 mm human incus).
CONTACT_FRACTION = 0.015
#: Cross-sections are sampled every this fraction of the bone's length (0.05 mm on
#: an 8.9 mm malleus, 0.02 mm on a 3.9 mm stapes).
SECTION_FRACTION = 0.005
#: The stapes head is searched in the top quarter of the stapes' rise.
HEAD_QUARTER = 0.75
#: The vertex slabs of the second estimates are this fraction of the bone's length thick, or its mean
#: edge where that is larger (twice the sections' step: 0.09 mm on an 8.9 mm malleus).
BAND_FRACTION = 0.01

# Thresholds of the warnings (the quality figures they judge are in the docstring of place).
#: A joint gap beyond this (mm) means incus and stapes do not touch in the meshes.
JOINT_GAP_WARN_FRACTION = 0.015
#: The two umbo estimates further apart than this fraction of the malleus length disagree.
UMBO_DISAGREE_FRACTION = 0.1
#: A neck whose section is more than this fraction of the head's is no clear neck.
NECK_RATIO_WARN = 0.95
#: Footplate faces off their fitted plane by more than this fraction of the plate's length (RMS): not flat.
FOOTPLATE_RMS_WARN = 0.06
#: A lever ratio outside this factor of the species' reference is implausible for the species.
LEVER_FACTOR = 2.0
#: The species' reference lever ratio for that test (sourced in species_data; see validation rows).
LEVER_REFERENCE = {"human": 1.3, "guinea-pig": 2.045}


# --- geometry kernels ---------------------------------------------------------------------


def section_segments(vertices, faces, normal, offset):
    """The cross-section of a mesh by the plane ``x . normal = offset``, as segments.

    Each cut triangle gives one segment, oriented by ``normal x face normal``
    so that, for a closed outward-wound mesh, all segments run the same way
    round the section.

    Returns
    -------
    a, b : (k, 3) float
        Segment starts and ends; every point lies on the mesh surface.
    """
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces)]
    side = tri @ normal - offset
    # A corner exactly on the plane counts as above it, so every cut triangle
    # has its corners split 1 : 2 and exactly two crossing edges.
    below = side < 0
    cut = below.any(axis=1) & ~below.all(axis=1)
    tri, side, below = tri[cut], side[cut], below[cut]
    ends, valid = [], []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        crossing = below[:, i] != below[:, j]
        t = side[:, i] / np.where(crossing, side[:, i] - side[:, j], 1.0)
        ends.append(tri[:, i] + t[:, None] * (tri[:, j] - tri[:, i]))
        valid.append(crossing)
    ends, valid = np.stack(ends, axis=1), np.stack(valid, axis=1)
    order = np.argsort(~valid, axis=1, kind="stable")[:, :2]
    a = np.take_along_axis(ends, order[:, :1, None], axis=1)[:, 0]
    b = np.take_along_axis(ends, order[:, 1:2, None], axis=1)[:, 0]
    face_normal = triangles.cross(tri)
    forward = np.einsum("ij,ij->i", b - a, np.cross(normal, face_normal)) >= 0
    return np.where(forward[:, None], a, b), np.where(forward[:, None], b, a)


def section_area(vertices, faces, normal, offset):
    """Area (mm^2) of the cross-section of a closed mesh by the plane ``x . normal = offset`` (holes subtract)."""
    a, b = section_segments(vertices, faces, normal, offset)
    return abs(0.5 * float((np.cross(a, b) @ normal).sum()))


def section_extreme(vertices, faces, direction, normal, offset):
    """The outermost point along ``direction`` of the section ``x . normal = offset``, or None if the plane misses."""
    a, b = section_segments(vertices, faces, normal, offset)
    if len(a) == 0:
        return None
    points = np.concatenate([a, b])
    return points[np.argmax(points @ direction)]


def section_components(vertices, faces, normal, offset):
    """The section ``x . normal = offset`` split into its separate contours: list of (a, b) segment arrays.

    Two bones cut by one plane (a fused malleus-incus at the height of the
    incus's long process) give separate contours; segments whose ends
    coincide (neighbouring faces cut the same edge) belong to one contour.
    """
    # lazy: scipy.sparse (docs/design.md, Import costs)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    a, b = section_segments(vertices, faces, normal, offset)
    k = len(a)
    if k == 0:
        return []
    ends = np.concatenate([a, b])
    scale = float(np.ptp(ends, axis=0).max()) or 1.0
    pairs = cKDTree(ends).query_pairs(1e-9 * scale, output_type="ndarray")
    rows = np.concatenate([np.arange(k), pairs[:, 0]]) if len(pairs) else np.arange(k)
    cols = np.concatenate([np.arange(k) + k, pairs[:, 1]]) if len(pairs) else np.arange(k) + k
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * k, 2 * k))
    _, label = connected_components(graph, directed=False)
    segment_label = label[:k]
    return [(a[segment_label == c], b[segment_label == c]) for c in np.unique(segment_label)]


def contour_area(a, b, normal):
    """Area enclosed by a contour's oriented segments (shoelace)."""
    return abs(0.5 * float((np.cross(a, b) @ normal).sum()))


def nearest_contour(vertices, faces, normal, offset, near_mm):
    """The contour of the section nearest to a point (the manubrium's, near the line through the umbo), or None."""
    contours = section_components(vertices, faces, normal, offset)
    if not contours:
        return None
    return min(contours, key=lambda c: np.linalg.norm(np.concatenate(c) - near_mm, axis=1).min())


def section_profile(vertices, faces, normal, offsets):
    """Cross-section areas (n,) of a closed mesh at the plane offsets (n,) along ``normal``."""
    return np.array([section_area(vertices, faces, normal, t) for t in offsets])


def extreme(vertices, direction):
    """The vertex of largest ``vertex . direction``."""
    vertices = np.asarray(vertices, dtype=float)
    return vertices[np.argmax(vertices @ direction)].copy()


def band_points(vertices, faces, normal, offset, half_mm, near_mm=None, heights=None):
    """Mesh vertices in the slab ``|x . normal - offset| <= half_mm``, of the band component nearest a point.

    The band is the faces reaching into the slab; its components are joined
    through shared vertices (the mesh's own connectivity, not a distance), so
    a fused MIC's incus, cut by the same slab, is a separate component. A
    second route to a section's points: mesh vertices, not the exact
    crossings of :func:`section_segments`.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (k, 3) int
    normal : (3,) float
        Unit.
    offset, half_mm : float
        The slab's mid-plane and half thickness (mm).
    near_mm : (3,) float, optional
        The component kept is the one with a vertex nearest this point; None
        keeps every component.
    heights : tuple, optional
        :func:`band_heights` of the mesh along ``normal``, when the caller
        cuts many slabs of one mesh.

    Returns
    -------
    (j, 3) float or None
        The kept component's vertices in the slab (all its vertices if none
        lies in it); None when no face reaches the slab.
    """
    # lazy: scipy.sparse (docs/design.md, Import costs)
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces)
    height, low, high = band_heights(vertices, faces, normal) if heights is None else heights
    reach = (low <= offset + half_mm) & (high >= offset - half_mm)
    if not reach.any():
        return None
    used, local = np.unique(faces[reach], return_inverse=True)
    points, inside = vertices[used], np.abs(height[used] - offset) <= half_mm
    if near_mm is not None:
        local = local.reshape(-1, 3)
        rows, cols = np.concatenate([local[:, 0], local[:, 1]]), np.concatenate([local[:, 1], local[:, 2]])
        graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(used), len(used)))
        _, label = connected_components(graph, directed=False)
        kept = label == label[np.argmin(np.linalg.norm(points - near_mm, axis=1))]
        points, inside = points[kept], inside[kept]
    return points[inside] if inside.any() else points


def band_heights(vertices, faces, normal):
    """Heights along ``normal`` (mm) of the vertices (n,), and the lowest and highest corner of each face (k,)."""
    height = np.asarray(vertices, dtype=float) @ normal
    face_height = height[np.asarray(faces)]
    return height, face_height.min(axis=1), face_height.max(axis=1)


def band_spread_mm(points, normal):
    """RMS distance (mm) of points from their centroid, in the plane of ``normal``: a section's width."""
    centred = points - points.mean(axis=0)
    centred = centred - np.outer(centred @ normal, normal)
    return float(np.sqrt((centred**2).sum(axis=1).mean()))


def closest_surface_pairs(points, vertices, faces, within_mm):
    """Exact distances (k,) of ``points`` to a mesh where they are within ``within_mm`` of it, else inf.

    A k-d tree of the mesh's vertices prunes both sides: a point farther than
    ``within_mm`` plus the longest edge from every vertex is farther than
    ``within_mm`` from the surface, and only the faces with a corner that
    near some kept point can be the closest to it.
    """
    points = np.asarray(points, dtype=float)
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces)
    tri = vertices[faces]
    longest = float(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max())
    reach = within_mm + longest
    near, _ = cKDTree(vertices).query(points, distance_upper_bound=reach)
    distance = np.full(len(points), np.inf)
    candidates = np.flatnonzero(np.isfinite(near))
    if candidates.size:
        close_vertices = np.zeros(len(vertices), dtype=bool)
        for found in cKDTree(points[candidates]).query_ball_tree(cKDTree(vertices), reach):
            close_vertices[found] = True
        local = close_vertices[faces].any(axis=1)
        _, exact = closest_points_on_mesh(points[candidates], vertices, faces[local])
        distance[candidates] = exact
    return distance


def closest_pair(vertices_a, vertices_b):
    """The closest vertex pair of two point sets: (point of a, point of b, distance)."""
    distance, index = cKDTree(vertices_b).query(vertices_a)
    k = int(np.argmin(distance))
    return vertices_a[k], vertices_b[index[k]], float(distance[k])


def unit(vector):
    return np.asarray(vector, dtype=float) / np.linalg.norm(vector)


# --- anatomy ------------------------------------------------------------------------------


def stapes_head(meshes):
    """The stapes head: the centroid of the stapes vertices nearest the incus (or the fused MIC), and the gap.

    Returns
    -------
    head_mm : (3,) float
    gap_mm : float
        The closest approach of the two bones' vertices.
    """
    fused = "mic" in meshes
    sv, sf = meshes["stapes"]
    iv = meshes["mic" if fused else "incus"][0]
    head, gap, _ = chain.contact_centre(sv, sf, iv, landmarks.bone_length_mm(sv))
    return head, gap


def anatomical_directions(meshes, fused, stapes_frame=None):
    """Medial, superior (unit, mesh axes), the frame, the umbo and its second estimate, the chain's chirality.

    Parameters
    ----------
    meshes : dict
        ``stapes`` and either ``malleus`` + ``incus`` or ``mic``: (vertices_mm, faces).
    fused : bool
        True when the MIC is one mesh.
    stapes_frame : tuple, optional
        ``(origin_mm, rotation, info)`` of :func:`pipeline.anatomy.frame.stapes_frame`
        when the caller has it already.

    Returns
    -------
    dict
    """
    if stapes_frame is None:
        stapes_frame = frame.stapes_frame(*meshes["stapes"], stapes_head(meshes)[0])
    origin, rotation, info = stapes_frame
    head = np.asarray(info["head_mm"])
    medial = rotation[1]
    mic_parts = [meshes["mic"]] if fused else [meshes["malleus"], meshes["incus"]]
    records = [massprops.mass_properties(v, f, 1.0, check_closed=False) for v, f in mic_parts]
    mass = sum(r["mass_mg"] for r in records)
    center = sum(r["mass_mg"] * np.asarray(r["center_of_mass_mm"]) for r in records) / mass
    second = sum(
        np.asarray(r["inertia_mg_mm2"])
        + r["mass_mg"]
        * (
            (np.asarray(r["center_of_mass_mm"]) - center) @ (np.asarray(r["center_of_mass_mm"]) - center) * np.eye(3)
            - np.outer(np.asarray(r["center_of_mass_mm"]) - center, np.asarray(r["center_of_mass_mm"]) - center)
        )
        for r in records
    )
    moments, axes = np.linalg.eigh(second)
    malleus_v, malleus_f = meshes["mic" if fused else "malleus"]
    on_axis = chain.umbo_on_long_axis(malleus_v, center, axes[:, 0])
    length = landmarks.bone_length_mm(malleus_v)
    quality = {"mic_long_axis_moment_ratio": float(moments[0] / moments[1])}
    if fused:
        # No incudomallear joint to reach away from: the long-axis end, and the
        # MIC vertex farthest from its centre of mass as the second estimate.
        umbo, second_umbo = on_axis, chain.umbo_far_from_joint(malleus_v, center)
        joint_mm, posterior_mm = center, head
        quality["umbo_rule"] = "end of the MIC's least-inertia axis (fused MIC)"
        quality["umbo_second_estimate"] = "MIC vertex farthest from its centre of mass"
    else:
        joint_mm, imj_gap, _ = chain.contact_centre(malleus_v, malleus_f, meshes["incus"][0], length)
        umbo, second_umbo = chain.umbo_far_from_joint(malleus_v, joint_mm), on_axis
        posterior_mm = surface_centroid_of(meshes["incus"])
        quality["umbo_rule"] = "malleus vertex farthest from the incudomallear joint"
        quality["umbo_second_estimate"] = "malleus end of the MIC's least-inertia axis"
        quality["incudomallear_gap_mm"] = imj_gap
    quality["umbo_estimates_apart_mm"] = float(np.linalg.norm(second_umbo - umbo))
    quality["umbo_estimates_apart_fraction"] = float(np.linalg.norm(second_umbo - umbo) / length)
    superior = unit((center - umbo) - ((center - umbo) @ medial) * medial)
    chirality = chain.chain_chirality(umbo, joint_mm, posterior_mm, head, origin)
    return {
        "origin_mm": origin,
        "rotation": rotation,
        "medial": medial,
        "superior": superior,
        "umbo_mm": umbo,
        "umbo_second_mm": second_umbo,
        "mic_center_mm": center,
        "footplate": info,
        "quality": quality,
        "chirality": chirality,
        "joint_mm": joint_mm,
    }


def surface_centroid_of(mesh):
    """Area-weighted surface centroid (3,) of a (vertices, faces) mesh."""
    return chain.surface_centroid(*mesh)


def joint(incus, stapes, contact_mm):
    """The incudo-stapedial joint: the contact patch's centre on both surfaces, and its quality."""
    iv, i_f = incus
    sv, sf = stapes
    distance = closest_surface_pairs(iv, sv, sf, contact_mm)
    patch = iv[distance <= contact_mm]
    if len(patch):
        centre = patch.mean(axis=0)
        gap = float(distance[np.isfinite(distance)].min())
    else:
        a, b, gap = closest_pair(iv, sv)
        centre = 0.5 * (a + b)
    on_incus, _ = closest_points_on_mesh(centre, iv, i_f)
    on_stapes, _ = closest_points_on_mesh(centre, sv, sf)
    return 0.5 * (on_incus + on_stapes), {"joint_gap_mm": gap, "contact_patch_vertices": int(len(patch))}


def malleus_levels(vertices, faces, origin, superior, medial, step_mm):
    """Heights (along s, from the origin) of the lateral process, the neck and the head; the contours followed.

    The malleus is followed upwards from the lateral process LP, its most
    lateral vertex: at each height the contour nearest the previous one's
    centre is the malleus's, so that a fused MIC's incus, cut by the same
    plane, does not count.

    Returns
    -------
    dict
        ``lateral_process_height_mm``, ``neck_height_mm``, ``head_height_mm``,
        ``neck_ratio`` (neck section over head section), and (not for JSON)
        ``_lp_mm`` and ``_neck_centre_mm``, points on the malleus's contours
        at those heights.
    """
    height = (vertices - origin) @ superior
    lateral_process = extreme(vertices, -medial)
    low = float((lateral_process - origin) @ superior)
    top = float(height.max())
    levels = {
        "lateral_process_height_mm": low,
        "neck_height_mm": low,
        "head_height_mm": low,
        "neck_ratio": 1.0,
        "_lp_mm": lateral_process,
        "_neck_centre_mm": lateral_process,
    }
    if not top - low > 2 * step_mm:
        return levels
    heights = np.arange(low, top, step_mm)
    base = float(origin @ superior)
    areas, centres = [], []
    near = lateral_process
    for h in heights:
        contour = nearest_contour(vertices, faces, superior, base + h, near)
        if contour is None:
            areas.append(0.0)
            centres.append(near)
            continue
        near = np.concatenate(contour).mean(axis=0)
        areas.append(contour_area(*contour, superior))
        centres.append(near)
    areas = np.array(areas)
    head = int(np.argmax(areas))
    neck = int(np.argmin(areas[: head + 1]))
    levels.update(
        neck_height_mm=float(heights[neck]),
        head_height_mm=float(heights[head]),
        neck_ratio=float(areas[neck] / areas[head]) if areas[head] > 0 else 1.0,
        _neck_centre_mm=centres[neck],
    )
    return levels


def stapes_levels(vertices, faces, origin, medial, step_mm):
    """Rises (from the footplate plane towards the head) of the head, the crura's junction and the neck."""
    rise = -(vertices - origin) @ medial
    top = float(rise.max())
    rises = np.arange(0.5 * top, top, step_mm)
    areas = section_profile(vertices, faces, medial, origin @ medial - rises)
    upper = np.flatnonzero(rises >= HEAD_QUARTER * top)
    head = int(upper[np.argmax(areas[upper])]) if upper.size else len(rises) - 1
    junction = int(np.argmax(areas[:head])) if head > 0 else 0
    neck = junction + int(np.argmin(areas[junction : head + 1]))
    return {
        "height_mm": top,
        "head_rise_mm": float(rises[head]),
        "junction_rise_mm": float(rises[junction]),
        "neck_rise_mm": float(rises[neck]),
        "neck_ratio": float(areas[neck] / areas[head]) if areas[head] > 0 else 1.0,
    }


def _section_or_extreme(vertices, faces, direction, normal, offset, near_mm=None):
    """A section extreme (of the contour nearest ``near_mm`` when given), or the bone's extreme where the plane misses it."""
    if near_mm is None:
        point = section_extreme(vertices, faces, direction, normal, offset)
    else:
        contour = nearest_contour(vertices, faces, normal, offset, near_mm)
        point = None if contour is None else np.concatenate(contour)[np.argmax(np.concatenate(contour) @ direction)]
    return (point, True) if point is not None else (extreme(vertices, direction), False)


# --- the second estimates -------------------------------------------------------------------


def second_directions(found):
    """Medial, superior, posterior (unit, mesh axes) from the second estimates of the frame and the umbo.

    Medial is the stapes' head -> far-end axis (not the footplate normal),
    superior runs from the second umbo estimate to the MIC's centre of mass
    made perpendicular to it, and posterior is +-(s x m) signed so that the
    stapes head (the stapes-side contact centre, not KAS) lies posterior of
    that umbo.

    Parameters
    ----------
    found : dict
        :func:`anatomical_directions`.

    Returns
    -------
    medial, superior, posterior : (3,) float
    """
    plate = found["footplate"]
    medial = unit(plate["axis_head_to_far"])
    umbo, center = np.asarray(found["umbo_second_mm"]), np.asarray(found["mic_center_mm"])
    superior = unit((center - umbo) - ((center - umbo) @ medial) * medial)
    posterior = unit(np.cross(superior, medial))
    if (np.asarray(plate["head_mm"]) - umbo) @ posterior < 0:
        posterior = -posterior
    return medial, superior, posterior


def band_thickness_mm(vertices, faces, length_mm):
    """Thickness (mm) of the vertex slabs of the second estimates: the mesh's mean edge, at least BAND_FRACTION of the bone's length."""
    return max(chain.mean_edge_mm(vertices, faces), BAND_FRACTION * length_mm)


def _band_or_extreme(vertices, faces, direction, normal, offset, half_mm, near_mm=None):
    """The band's extreme along ``direction`` (:func:`band_points`), or the bone's where no face reaches the slab."""
    points = band_points(vertices, faces, normal, offset, half_mm, near_mm)
    return extreme(vertices if points is None else points, direction)


def malleus_neck_by_width(vertices, faces, superior, medial, length_mm):
    """The lateral process and the neck of the malleus by the width of vertex slabs (the second route).

    LP is the most lateral vertex along ``-medial``; slabs of
    :func:`band_thickness_mm` are followed upwards from it, component by
    component (the one nearest the previous slab's centre); the head is the
    widest slab (:func:`band_spread_mm`), the neck the narrowest between LP
    and the head.

    Returns
    -------
    dict
        ``lp_mm`` (3,), ``lp_offset`` and ``neck_offset`` (mm, along
        ``superior``), ``neck_centre_mm`` (3,), ``half_mm``.
    """
    thickness = band_thickness_mm(vertices, faces, length_mm)
    lp = extreme(vertices, -medial)
    base = float(lp @ superior)
    heights = np.arange(0.0, float((vertices @ superior).max()) - base, thickness)
    widths, centres, near = [], [], lp
    along = band_heights(vertices, faces, superior)
    for h in heights:
        points = band_points(vertices, faces, superior, base + h, 0.5 * thickness, near, along)
        if points is not None:
            near = points.mean(axis=0)
        widths.append(np.nan if points is None else band_spread_mm(points, superior))
        centres.append(near)
    neck_offset, neck_centre = base, lp
    widths = np.array(widths)
    if np.isfinite(widths).any():
        head = int(np.nanargmax(widths))
        neck = int(np.nanargmin(widths[: head + 1]))
        neck_offset, neck_centre = base + float(heights[neck]), centres[neck]
    return {
        "lp_mm": lp,
        "lp_offset": base,
        "neck_offset": neck_offset,
        "neck_centre_mm": neck_centre,
        "half_mm": 0.5 * thickness,
    }


def stapes_neck_by_width(vertices, faces, far_mm, medial, length_mm):
    """Rise (mm, from the far-end centroid towards the head along ``-medial``) of the stapes neck by slab widths.

    The head is the widest slab in the top quarter of the rise, the crura's
    junction the widest below it, the neck the narrowest between (slabs of
    :func:`band_thickness_mm`, every component: the crura count together).

    Returns
    -------
    rise_mm, half_mm : float
    """
    thickness = band_thickness_mm(vertices, faces, length_mm)
    rise = (far_mm - vertices) @ medial
    top = float(rise.max())
    rises = np.arange(0.5 * top, top, thickness)
    widths = []
    for r in rises:
        points = vertices[np.abs(rise - r) <= 0.5 * thickness]
        widths.append(band_spread_mm(points, medial) if len(points) >= 3 else np.nan)
    widths = np.array(widths)
    if not np.isfinite(widths).any():
        return top, 0.5 * thickness
    upper = np.flatnonzero((rises >= HEAD_QUARTER * top) & np.isfinite(widths))
    head = int(upper[np.nanargmax(widths[upper])]) if upper.size else int(np.nanargmax(widths))
    junction = int(np.nanargmax(widths[:head])) if head > 0 and np.isfinite(widths[:head]).any() else 0
    neck = junction + int(np.nanargmin(widths[junction : head + 1]))
    return float(rises[neck]), 0.5 * thickness


def second_estimates(meshes, found, malleus_length_mm=None, stapes_length_mm=None):
    """The second estimates of KH4, KH5, KH6, KA1 and KS2: the same features by other routes (module docstring).

    Parameters
    ----------
    meshes : dict
        As :func:`place`.
    found : dict
        :func:`anatomical_directions` of the same meshes.
    malleus_length_mm, stapes_length_mm : float, optional
        :func:`pipeline.anatomy.landmarks.bone_length_mm` of the malleus (MIC) and stapes, when known.

    Returns
    -------
    dict
        Label -> (3,) mm, mesh coordinates (vertices of the bones).
    """
    fused = "mic" in meshes
    mv, mf = meshes["mic" if fused else "malleus"]
    iv, _ = meshes["mic" if fused else "incus"]
    sv, sf = meshes["stapes"]
    m, s, p = second_directions(found)
    malleus_length_mm = landmarks.bone_length_mm(mv) if malleus_length_mm is None else malleus_length_mm
    stapes_length_mm = landmarks.bone_length_mm(sv) if stapes_length_mm is None else stapes_length_mm
    malleus = malleus_neck_by_width(mv, mf, s, m, malleus_length_mm)
    half, lp = malleus["half_mm"], malleus["lp_mm"]
    out = {
        "KH5": _band_or_extreme(mv, mf, -p, s, malleus["lp_offset"], half, lp),
        "KH4": _band_or_extreme(mv, mf, m, s, malleus["lp_offset"], half, lp),
        "KH6": _band_or_extreme(mv, mf, -m, s, malleus["neck_offset"], half, malleus["neck_centre_mm"]),
    }
    head = np.asarray(found["footplate"]["head_mm"])
    if fused:
        out["KA1"] = extreme(iv, p)
    else:
        # The short process' tip is the incus' point farthest from both its joints (no direction needed).
        reach = np.minimum(np.linalg.norm(iv - found["joint_mm"], axis=1), np.linalg.norm(iv - head, axis=1))
        out["KA1"] = iv[np.argmax(reach)].copy()
    far = np.asarray(found["footplate"]["far_centroid_mm"])
    rise, half = stapes_neck_by_width(sv, sf, far, m, stapes_length_mm)
    out["KS2"] = _band_or_extreme(sv, sf, p, -m, float(-far @ m) + rise, half)
    return out


def place(meshes, species="human", stapes_frame=None):
    """The eight landmarks of a chain by the rules of the module docstring.

    Parameters
    ----------
    meshes : dict
        Bone -> (vertices_mm (n, 3), faces (k, 3)), mesh coordinates:
        ``stapes`` and ``malleus`` + ``incus``, or ``mic``.
    species : str
        For the plausibility of the lever ratio.
    stapes_frame : tuple, optional
        A precomputed :func:`pipeline.anatomy.frame.stapes_frame` of ``meshes["stapes"]``
        (with the head of :func:`stapes_head`).

    Returns
    -------
    dict
        ``points`` (label -> (3,) mm, mesh coordinates, in :data:`LABELS`
        order), ``quality`` (label -> dict of the rule's figures, with
        ``distance_to_surface_mm``), ``warnings`` (list of one-line
        str), ``directions`` (``posterior``, ``medial``, ``superior``,
        unit, mesh axes), ``side`` (:func:`pipeline.anatomy.earside.side_from_landmarks`),
        ``lever_ratio``, ``levels`` (malleus and stapes), ``rules`` (label
        -> one line), ``chirality`` (:func:`pipeline.anatomy.chain.chain_chirality`),
        ``stapes_frame`` (the one used), ``estimates`` (the second estimates:
        ``KH7``, ``KAS`` the stapes head's contact centre, ``joint_mm`` the
        incudomallear joint or, fused, the MIC's centre of mass).
    """
    fused = "mic" in meshes
    mv, mf = meshes["mic" if fused else "malleus"]
    iv, i_f = meshes["mic" if fused else "incus"]
    sv, sf = meshes["stapes"]
    found = anatomical_directions(meshes, fused, stapes_frame)
    origin, m, s = found["origin_mm"], found["medial"], found["superior"]
    incus_length = landmarks.bone_length_mm(iv) if not fused else landmarks.bone_length_mm(mv) * 0.75
    malleus_length = landmarks.bone_length_mm(mv)
    stapes_length = landmarks.bone_length_mm(sv)
    contact = CONTACT_FRACTION * incus_length
    kas, joint_quality = joint((iv, i_f), (sv, sf), contact)
    joint_quality["contact_mm"] = contact
    p, warnings = _posterior(found, kas, joint_quality, incus_length, (iv, mv), fused)
    malleus = malleus_levels(mv, mf, origin, s, m, SECTION_FRACTION * malleus_length)
    stapes = stapes_levels(sv, sf, origin, m, SECTION_FRACTION * stapes_length)
    points, in_section = _rule_points(found, kas, p, (mv, mf), iv, (sv, sf), malleus, stapes)
    for label, ok in in_section.items():
        if not ok:
            warnings.append(f"{label}: the section plane of its rule misses the bone; the bone's extreme is used")
    if malleus["neck_ratio"] > NECK_RATIO_WARN:
        warnings.append(f"KH6: no clear malleus neck (smallest section {malleus['neck_ratio']:.2f} of the head's)")
    if stapes["neck_ratio"] > NECK_RATIO_WARN:
        warnings.append(f"KS2: no clear stapes neck (smallest section {stapes['neck_ratio']:.2f} of the head's)")
    plate = found["footplate"]
    plate_rms = (plate["plane_rms_mm"] or 0.0) / max(plate["footplate_length_mm"], 1e-9)
    warnings += _footplate_warnings(plate, plate_rms)
    points = {label: points[label] for label in LABELS}
    quality = _point_quality(points, {"malleus": (mv, mf), "incus": (iv, i_f), "stapes": (sv, sf)}, p)
    quality["KAS"].update(joint_quality)
    _, to_stapes = closest_points_on_mesh(kas, sv, sf)
    quality["KAS"]["distance_to_stapes_mm"] = float(to_stapes)
    quality["KH7"].update(found["quality"])
    quality["KH6"]["neck_ratio"] = malleus["neck_ratio"]
    quality["KS2"]["neck_ratio"] = stapes["neck_ratio"]
    quality["KAR"].update(
        footplate_area_mm2=plate["footplate_area_mm2"],
        footplate_length_mm=plate["footplate_length_mm"],
        footplate_rms_fraction=float(plate_rms),
    )
    side = earside.side_from_landmarks(points)
    if side["unsure"]:
        warnings.append(f"ear side: {side['how']}")
    chirality = found["chirality"]
    lever = landmarks.lever_ratio(points)
    warnings += _lever_warnings(lever["ratio"], species)
    return {
        "points": points,
        "quality": quality,
        "warnings": warnings,
        "directions": {"posterior": p, "medial": m, "superior": s},
        "origin_mm": origin,
        "rotation": found["rotation"],
        "side": side,
        "lever_ratio": lever,
        "levels": {"malleus": malleus, "stapes": stapes},
        "fused_mic": fused,
        "rules": RULES,
        "chirality": chirality,
        "stapes_frame": (origin, found["rotation"], plate),
        "estimates": {
            "KH7": found["umbo_second_mm"],
            "KAS": np.asarray(plate["head_mm"]),
            "joint_mm": found["joint_mm"],
            **second_estimates(meshes, found, malleus_length, stapes_length),
        },
    }


def _posterior(found, kas, joint_quality, incus_length, centroid_vertices, fused):
    """The posterior unit direction (towards KAS from the umbo) and the joint's, the side's and the umbo's warnings.

    ``centroid_vertices``: the incus's and the malleus's vertices (mm).
    """
    iv, mv = centroid_vertices
    m, s = found["medial"], found["superior"]
    warnings = []
    if joint_quality["joint_gap_mm"] > JOINT_GAP_WARN_FRACTION * incus_length:
        warnings.append(
            f"KAS: incus and stapes are {joint_quality['joint_gap_mm']:.3f} mm apart (more than "
            f"{JOINT_GAP_WARN_FRACTION * incus_length:.3f} mm): the joint is placed between their "
            "closest points"
        )
    umbo = found["umbo_mm"]
    p = unit(np.cross(s, m))
    if (kas - umbo) @ p < 0:
        p = -p
    if not fused and (iv.mean(axis=0) - mv.mean(axis=0)) @ p < 0:
        warnings.append(
            "posterior: the incus's centroid is anterior of the malleus's, against the "
            "incudo-stapedial joint's side; the joint's side was kept"
        )
    if found["quality"]["umbo_estimates_apart_fraction"] > UMBO_DISAGREE_FRACTION:
        warnings.append(
            f"KH7: the umbo by the rule ({found['quality']['umbo_rule']}) and by its second estimate "
            f"({found['quality']['umbo_second_estimate']}) are "
            f"{found['quality']['umbo_estimates_apart_mm']:.2f} mm apart"
        )
    return p, warnings


def _rule_points(found, kas, p, malleus_mesh, iv, stapes_mesh, malleus, stapes):
    """The eight points by their rules (in rule order) and, per sectioned label, whether its section met the bone.

    Pops the malleus levels' ``_lp_mm`` and ``_neck_centre_mm``.
    """
    mv, mf = malleus_mesh
    sv, sf = stapes_mesh
    origin, m, s = found["origin_mm"], found["medial"], found["superior"]
    lp_offset = origin @ s + malleus["lateral_process_height_mm"]
    neck_offset = origin @ s + malleus["neck_height_mm"]

    lp, neck_centre = malleus.pop("_lp_mm"), malleus.pop("_neck_centre_mm")
    points, in_section = {}, {}
    points["KH7"] = found["umbo_mm"]
    points["KH5"], in_section["KH5"] = _section_or_extreme(mv, mf, -p, s, lp_offset, lp)
    points["KH4"], in_section["KH4"] = _section_or_extreme(mv, mf, m, s, lp_offset, lp)
    points["KH6"], in_section["KH6"] = _section_or_extreme(mv, mf, -m, s, neck_offset, neck_centre)
    points["KA1"] = extreme(iv, p)
    points["KAS"] = kas
    points["KS2"], in_section["KS2"] = _section_or_extreme(sv, sf, p, m, origin @ m - stapes["neck_rise_mm"])
    points["KAR"], _ = closest_points_on_mesh(origin, sv, sf)
    return points, in_section


def _lever_warnings(ratio, species):
    """A warning when the lever ratio lies more than :data:`LEVER_FACTOR` from its species' reference."""
    reference = LEVER_REFERENCE.get(species)
    if reference is None or reference / LEVER_FACTOR <= ratio <= reference * LEVER_FACTOR:
        return []
    return [
        f"lever ratio L1/L2 = {ratio:.2f} is outside {reference / LEVER_FACTOR:.2f}-"
        f"{reference * LEVER_FACTOR:.2f}, a factor {LEVER_FACTOR:g} either side of the {species} "
        f"reference {reference:g}: check KH5, KA1, KH7 and KAS"
    ]


def _footplate_warnings(plate, plate_rms):
    """KAR's warnings: no flat footplate found, or one whose faces lie far off their plane (``plate_rms``)."""
    warnings = []
    if not plate["plate_normal_found"]:
        warnings.append(
            f"KAR: no flat footplate within {frame.CONE_DEGREES:g} degrees of the stapes' head -> far-end "
            "axis; the piston axis is that axis"
        )
    if plate_rms > FOOTPLATE_RMS_WARN:
        warnings.append(
            f"KAR: the footplate is not flat (faces {plate['plane_rms_mm']:.3f} mm RMS off their plane, "
            f"{plate_rms:.2f} of its length)"
        )
    return warnings


def _point_quality(points, bones, posterior):
    """Per label its distance to its bone's surface (mm); KA1 posterior of KAS and KH5 anterior of the umbo (mm).

    ``bones``: ``malleus``, ``incus``, ``stapes`` -> (vertices_mm, faces); ``posterior``: the unit direction.
    """
    quality = {}
    for label in LABELS:
        _, distance = closest_points_on_mesh(points[label], *bones[landmarks.BONE_OF_LABEL[label]])
        quality[label] = {"distance_to_surface_mm": float(distance)}
    quality["KA1"]["posterior_of_kas_mm"] = float((points["KA1"] - points["KAS"]) @ posterior)
    quality["KH5"]["anterior_of_umbo_mm"] = float((points["KH7"] - points["KH5"]) @ posterior)
    return quality


#: One line per rule, for the markups file's point descriptions.
RULES = {
    "KH7": "malleus point farthest from the incudomallear joint (the manubrium tip)",
    "KH5": "most anterior malleus point of the section at the lateral process's height",
    "KH6": "most lateral malleus point of the section at the neck",
    "KH4": "most medial malleus point of the section at the lateral process's height",
    "KA1": "most posterior incus point (tip of the short process)",
    "KAS": "midpoint of incus and stapes surface points at the centre of their contact "
    f"(within {CONTACT_FRACTION:g} of the incus's length)",
    "KS2": "most posterior stapes point of the section at the stapes neck",
    "KAR": "footplate centre of the stapes frame, on the stapes surface",
}
