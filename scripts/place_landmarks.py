"""Place the eight landmarks on the OpenEar ALPHA bones by explicit geometric rules.

Run from the repository root (the output is committed; the meshes stay as they are):

    .venv/bin/python scripts/place_landmarks.py [raw_ct/openear-alpha] [docs/landmarks]

It writes ``<specimen>/landmarks.mrk.json`` (3D Slicer markups, LPS = the
meshes' own coordinates, mm) and pictures ``<pictures>/*.png``, and prints
the points, the lever ratio and the checks as JSON on stdout. The points are
the result of these rules, not of an anatomist's placement; docs/landmarks.md
shows them and says what was checked and what remains uncertain.

Anatomical directions (a mesh carries no anatomical labels; they are taken
from the bones of a human middle ear):

* medial ``m``: the footplate normal of :func:`pipeline.frame.stapes_frame`
  (model y, from the stapes head into the vestibule);
* superior ``s``: the malleus long axis (principal axis of its least moment
  of inertia, homogeneous density), signed towards the malleus head, i.e. the
  end that touches the incus, and made perpendicular to ``m``;
* posterior ``p``: ``+-(s x m)``, signed so that the incus's centroid lies
  posterior of the malleus's (the incus body sits behind the malleus head
  and its short process points backwards).

"Height" below is the coordinate along ``s`` from the footplate centre;
"rise" is the distance from the footplate plane towards the stapes head
(along -m). "Extreme along d" is the vertex of largest ``vertex . d``; a
*section extreme* at a level is the outermost point, along d, of the exact
cross-section of the bone by the plane at that level (normal ``s`` for the
malleus, ``m`` for the stapes), a point on the surface. Section areas are
sampled every 0.05 mm. Auxiliary features:

* LP, the lateral process of the malleus: the malleus's most lateral vertex
  (extreme along -m), the knob at the top of the manubrium that pushes into
  the eardrum. Its height is the *root of the manubrium*.
* malleus neck level: the height of the smallest cross-section between LP's
  height and the largest cross-section above it (the head).
* stapes head level: the rise of the largest section in the top quarter of
  the stapes; crura junction: the rise of the largest section between half
  the stapes height and the head level (where the two crura merge); stapes
  neck level: the rise of the smallest section between junction and head.

Rules:

=====  ====================================================================
KH7    umbo: the lowest malleus vertex (extreme along -s), the tip of the
       manubrium.
KH5    lig. mallei anterius: section extreme along -p (anterior) at the root
       of the manubrium: the eminence below the neck from which the anterior
       process springs (the slender process itself is not resolved by a
       125 um CT).
KH6    lig. mallei laterale: section extreme along -m (lateral) at the neck
       level: the lateral face of the neck above the lateral process, from
       which the ligament runs out to the notch of Rivinus.
KH4    m. tensor tympani: section extreme along +m (medial) at the root of
       the manubrium, where the tendon inserts on its medial face.
KA1    lig. incudis posterius: extreme along +p (most posterior) of the incus:
       the tip of the short process, in the fossa incudis.
KAS    incudo-stapedial joint: the incus vertices within 0.1 mm of the stapes
       surface are the contact patch of the lenticular process and the
       stapes head; KAS is the midpoint of the incus and stapes surface points
       closest to the patch's centroid (on both bones within 0.05 mm).
KS2    m. stapedius: section extreme along +p (posterior) at the stapes neck
       level, where the tendon inserts on the back of the neck.
KAR    lig. annulare: the footplate centre, the origin of
       :func:`pipeline.frame.stapes_frame`, moved to the closest stapes
       surface point.
=====  ====================================================================

Every point is a vertex, a section point or a closest surface point of its
bone, so it lies on the surface (KAS within 0.05 mm of both incus and
stapes); the script refuses to write if a check fails. Coordinates are
rounded to 1e-6 mm. The pictures are matplotlib 3D views (Agg, orthographic)
in the anatomical frame: red dots are visible from the eye, white ones lie
behind bone.
"""

import json
import sys
from pathlib import Path

import numpy as np

from pipeline import massprops
from pipeline.frame import stapes_frame
from pipeline.landmarks import (
    BONE_OF_LABEL, ELEMENT_OF_LABEL, LABELS, bone_length_mm, closest_points_on_mesh, lever_ratio, write_markups,
)
from pipeline.stl import load_mesh

BONES = ("malleus", "incus", "stapes")

#: Rule parameters (mm or fractions); see the module docstring.
SECTION_STEP_MM = 0.05
CONTACT_MM = 0.1
HEAD_QUARTER = 0.75
ON_SURFACE_MM = 0.05
DECIMALS = 6

DESCRIPTION = (
    "Placed by the geometric rules of scripts/place_landmarks.py (see docs/landmarks.md), not by an anatomist, "
    "on malleus.stl, incus.stl and stapes.stl of raw_ct/openear-alpha. Positions are in the meshes' own "
    "coordinates (declared LPS, mm), so they load onto the STL files in 3D Slicer unchanged."
)

RULE_OF_LABEL = {
    "KH7": "lowest malleus vertex along the superior axis (tip of the manubrium)",
    "KH5": "most anterior malleus point of the section at the lateral process's height (root of the manubrium)",
    "KH6": "most lateral malleus point of the section at the neck level (smallest section below the head)",
    "KH4": "most medial malleus point of the section at the lateral process's height (root of the manubrium)",
    "KA1": "most posterior incus vertex (tip of the short process)",
    "KAS": f"midpoint of incus and stapes surface points closest to the centre of their contact (< {CONTACT_MM} mm)",
    "KS2": "most posterior stapes point of the section at the stapes neck level",
    "KAR": "footplate centre of pipeline.frame.stapes_frame, on the stapes surface",
}


# --------------------------------------------------------------------------- rules


def anatomical_frame(meshes):
    """Unit posterior, medial and superior directions (mesh axes) and the model-frame origin.

    Parameters
    ----------
    meshes : dict
        Bone -> (vertices_mm (n, 3), faces (k, 3)) for malleus, incus, stapes.

    Returns
    -------
    dict
        ``posterior``, ``medial``, ``superior`` (3,) each, ``origin_mm`` (3,)
        (footplate centre), ``rotation`` (3, 3) rows x, y, z of the model frame.
    """
    origin, rotation, _ = stapes_frame(*meshes["stapes"])
    medial = rotation[1]
    malleus_v, malleus_f = meshes["malleus"]
    record = massprops.mass_properties(malleus_v, malleus_f, check_closed=False)
    # Principal axes come in ascending moments: the first is the long axis.
    axis = np.asarray(record["principal_axes"][0], dtype=float)
    contact = _closest_vertex_to(malleus_v, meshes["incus"])
    if (contact - record["center_of_mass_mm"]) @ axis < 0:
        axis = -axis
    superior = axis - (axis @ medial) * medial
    superior /= np.linalg.norm(superior)
    posterior = np.cross(superior, medial)
    if (meshes["incus"][0].mean(axis=0) - malleus_v.mean(axis=0)) @ posterior < 0:
        posterior = -posterior
    return {"posterior": posterior, "medial": medial, "superior": superior, "origin_mm": origin, "rotation": rotation}


def _closest_vertex_to(vertices, other_mesh):
    """The vertex of ``vertices`` nearest to the surface of ``other_mesh``."""
    from scipy.spatial import cKDTree

    distance, _ = cKDTree(other_mesh[0]).query(vertices)
    candidates = np.argsort(distance)[:20]
    _, exact = closest_points_on_mesh(vertices[candidates], *other_mesh)
    return vertices[candidates[np.argmin(exact)]]


def extreme(vertices, direction, mask=None):
    """The vertex of largest ``vertex . direction`` (among ``mask``)."""
    vertices = np.asarray(vertices, dtype=float)
    index = np.flatnonzero(np.ones(len(vertices), bool) if mask is None else mask)
    if index.size == 0:
        raise ValueError("no vertex in the band of a rule")
    return vertices[index[np.argmax(vertices[index] @ direction)]].copy()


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
    face_normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    forward = np.einsum("ij,ij->i", b - a, np.cross(normal, face_normal)) >= 0
    return np.where(forward[:, None], a, b), np.where(forward[:, None], b, a)


def section_area(vertices, faces, normal, offset):
    """Area of the cross-section of a closed mesh by the plane ``x . normal = offset``.

    The shoelace sum of the consistently oriented segments of
    :func:`section_segments` (holes subtract).
    """
    a, b = section_segments(vertices, faces, normal, offset)
    return abs(0.5 * float((np.cross(a, b) @ normal).sum()))


def section_extreme(vertices, faces, direction, normal, offset):
    """The outermost point along ``direction`` of the cross-section ``x . normal = offset``.

    A point of the exact section contour, so it lies on the surface.
    """
    a, b = section_segments(vertices, faces, normal, offset)
    if len(a) == 0:
        raise ValueError("the plane of a rule misses the bone")
    points = np.concatenate([a, b])
    return points[np.argmax(points @ direction)]


def section_profile(vertices, faces, normal, offsets, origin_mm):
    """Cross-section areas (n,) of a closed mesh at ``offsets`` (n,) from ``origin_mm`` along ``normal``."""
    base = float(np.asarray(origin_mm) @ normal)
    return np.array([section_area(vertices, faces, normal, base + t) for t in offsets])


def malleus_features(vertices, faces, frame):
    """Lateral process and neck level of the malleus (module docstring).

    Returns
    -------
    dict
        ``lateral_process_mm`` (3,); ``lateral_process_height_mm``,
        ``neck_height_mm`` and ``head_height_mm`` (largest section above LP),
        heights along s from the footplate centre; ``heights_mm`` and
        ``section_areas_mm2``, the profile searched.
    """
    s, m, origin = frame["superior"], frame["medial"], frame["origin_mm"]
    height = (vertices - origin) @ s
    lateral_process = extreme(vertices, -m)
    low = float((lateral_process - origin) @ s)
    heights = np.arange(low, height.max(), SECTION_STEP_MM)
    areas = section_profile(vertices, faces, s, heights, origin)
    head = int(np.argmax(areas))
    neck = int(np.argmin(areas[: head + 1]))
    return {
        "lateral_process_mm": lateral_process,
        "lateral_process_height_mm": low,
        "neck_height_mm": float(heights[neck]),
        "head_height_mm": float(heights[head]),
        "heights_mm": heights,
        "section_areas_mm2": areas,
    }


def stapes_features(vertices, faces, frame):
    """Head, crura junction and neck levels of the stapes (module docstring).

    Returns
    -------
    dict
        ``height_mm`` (largest rise), ``head_rise_mm``, ``junction_rise_mm``,
        ``neck_rise_mm``: rises from the footplate plane towards the head;
        ``rises_mm`` and ``section_areas_mm2``, the profile searched.
    """
    m, origin = frame["medial"], frame["origin_mm"]
    top = float((-(vertices - origin) @ m).max())
    rises = np.arange(0.5 * top, top, SECTION_STEP_MM)
    # A plane at rise r lies at offset -r along m (m points into the vestibule).
    areas = section_profile(vertices, faces, m, -rises, origin)
    upper = rises >= HEAD_QUARTER * top
    head = int(np.flatnonzero(upper)[np.argmax(areas[upper])])
    junction = int(np.argmax(areas[:head]))
    neck = junction + int(np.argmin(areas[junction:head + 1]))
    return {
        "height_mm": top,
        "head_rise_mm": float(rises[head]),
        "junction_rise_mm": float(rises[junction]),
        "neck_rise_mm": float(rises[neck]),
        "rises_mm": rises,
        "section_areas_mm2": areas,
    }


def place(meshes):
    """The eight landmarks by the rules of the module docstring.

    Parameters
    ----------
    meshes : dict
        Bone -> (vertices_mm, faces).

    Returns
    -------
    landmarks : dict
        Label -> (3,) mm in mesh coordinates, in :data:`LABELS` order.
    info : dict
        The anatomical frame, the malleus and stapes features.
    """
    frame = anatomical_frame(meshes)
    p, m, s, origin = frame["posterior"], frame["medial"], frame["superior"], frame["origin_mm"]
    mv, mf = meshes["malleus"]
    iv, i_f = meshes["incus"]
    sv, sf = meshes["stapes"]
    malleus = malleus_features(mv, mf, frame)
    stapes = stapes_features(sv, sf, frame)
    root, neck = malleus["lateral_process_height_mm"], malleus["neck_height_mm"]
    points = {
        "KH7": extreme(mv, -s),
        "KH5": section_extreme(mv, mf, -p, s, origin @ s + root),
        "KH6": section_extreme(mv, mf, -m, s, origin @ s + neck),
        "KH4": section_extreme(mv, mf, m, s, origin @ s + root),
        "KA1": extreme(iv, p),
    }
    # Incudo-stapedial joint: centre of the contact patch, then onto both surfaces.
    _, to_stapes = closest_points_on_mesh(iv, sv, sf)
    patch = iv[to_stapes <= CONTACT_MM]
    if len(patch) == 0:
        raise ValueError(f"the incus does not come within {CONTACT_MM} mm of the stapes")
    centre = patch.mean(axis=0)
    on_incus, _ = closest_points_on_mesh(centre, iv, i_f)
    on_stapes, _ = closest_points_on_mesh(centre, sv, sf)
    points["KAS"] = 0.5 * (on_incus + on_stapes)
    # The plane at rise r lies at offset origin . m - r (m points into the vestibule).
    points["KS2"] = section_extreme(sv, sf, p, m, origin @ m - stapes["neck_rise_mm"])
    points["KAR"], _ = closest_points_on_mesh(origin, sv, sf)
    info = {"frame": frame, "malleus": malleus, "stapes": stapes, "contact_patch_vertices": int(len(patch))}
    return {label: points[label] for label in LABELS}, info


def surface_checks(landmarks, meshes, origin_mm):
    """Distances (mm) of each landmark from its bone's surface, KAS from the stapes, KAR from the frame origin."""
    checks = {}
    for label, point in landmarks.items():
        checks[f"{label}_to_{BONE_OF_LABEL[label]}_mm"] = float(closest_points_on_mesh(point, *meshes[BONE_OF_LABEL[label]])[1])
    checks["KAS_to_stapes_mm"] = float(closest_points_on_mesh(landmarks["KAS"], *meshes["stapes"])[1])
    checks["KAR_to_frame_origin_mm"] = float(np.linalg.norm(landmarks["KAR"] - origin_mm))
    return checks


# --------------------------------------------------------------------------- pictures

COLORS = {"malleus": "#d8b48a", "incus": "#93c3e0", "stapes": "#9fd69a"}

#: Picture name -> (title, direction from the bones to the eye in the
#: anatomical frame (posterior, medial, superior), focus). Focus None shows
#: the whole chain with the hinge axis and the lever arms; a close-up focus
#: (labels, half width mm) shows the faces within a cube of that half width
#: about the labels' mean.
VIEWS = {
    "lateral": ("lateral view (from the ear canal)", (0, -1, 0), None),
    "anterior": ("anterior view", (-1, 0, 0), None),
    "medial": ("medial view (from the vestibule)", (0, 1, 0), None),
    "superior": ("superior view (from above)", (0, 0, 1), None),
    "stapes_superior": ("stapes close-up from above", (0, 0, 1), (("KAS", "KS2", "KAR"), 2.2)),
    "stapes_posterior": ("stapes close-up from behind", (1, -0.2, 0.25), (("KAS", "KS2", "KAR"), 2.2)),
    "malleus_neck_lateral": ("malleus neck close-up, lateral-anterior view", (-0.45, -1, 0.1), (("KH4", "KH5", "KH6"), 1.6)),
    "malleus_neck_medial": ("malleus neck close-up, medial-anterior view", (-0.45, 1, 0.1), (("KH4", "KH5", "KH6"), 1.6)),
}


def _rays_blocked(origins, direction, triangles, eps=1e-9):
    """Whether rays from ``origins`` (k, 3) along ``direction`` hit any triangle (Moeller-Trumbore)."""
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    e1, e2 = b - a, c - a
    pvec = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    ok = np.abs(det) > eps
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    blocked = np.zeros(len(origins), dtype=bool)
    for k, origin in enumerate(origins):
        tvec = origin - a
        u = np.einsum("ij,ij->i", tvec, pvec) * inv
        qvec = np.cross(tvec, e1)
        v = (qvec @ direction) * inv
        t = np.einsum("ij,ij->i", e2, qvec) * inv
        blocked[k] = np.any(ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > eps))
    return blocked


def _label_points(ax, points, step_px=15):
    """Write each label beside its point, moving labels down past ones already placed that they would overlap.

    Labels are annotations in the projected 2D coordinates of the view (so
    the view and the limits must be set first).
    """
    from mpl_toolkits.mplot3d import proj3d

    projection = ax.get_proj()
    placed = []
    # Top to bottom on the screen, so a clash pushes the lower label further down.
    screen = {}
    for label, x in points.items():
        u, v, _ = proj3d.proj_transform(*x, projection)
        screen[label] = (u, v, ax.transData.transform((u, v)))
    for label in sorted(screen, key=lambda k: -screen[k][2][1]):
        u, v, (px, py) = screen[label]
        dy = 0
        while any(abs(px - qx) < 42 and abs(py + dy - qy) < step_px for qx, qy in placed):
            dy -= step_px
        placed.append((px, py + dy))
        ax.annotate(label, xy=(u, v), xytext=(7, dy - 4), textcoords="offset points", fontsize=11,
                    fontweight="bold", zorder=9, arrowprops=dict(arrowstyle="-", lw=0.6) if dy else None)


def draw(meshes, landmarks, frame, out_dir, title="openear-alpha", views=VIEWS):
    """Draw ``views`` of the bones and landmarks to ``out_dir``/<title>_<view>.png.

    Orthographic matplotlib 3D views (Agg) in the anatomical frame, origin at
    the footplate centre. Landmarks are red dots, hollow where bone hides them
    from the eye; whole-chain views add the hinge axis KH5-KA1 and the lever
    arms L1 (KH7 to the axis) and L2 (KAS to the axis).

    Returns
    -------
    list of pathlib.Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    basis = np.stack([frame["posterior"], frame["medial"], frame["superior"]])
    origin = frame["origin_mm"]

    def local(x):
        return (np.asarray(x, dtype=float) - origin) @ basis.T

    tris = {bone: local(v)[f] for bone, (v, f) in meshes.items()}
    points = {label: local(x) for label, x in landmarks.items()}
    a, b = points["KH5"], points["KA1"]
    axis = (b - a) / np.linalg.norm(b - a)

    def foot(x):
        return a + ((x - a) @ axis) * axis

    ratio = lever_ratio(landmarks)
    paths = []
    for name, (view_title, eye, focus) in views.items():
        eye = np.asarray(eye, dtype=float) / np.linalg.norm(eye)
        chain = focus is None
        shown = list(LABELS)
        if chain:
            parts = dict(tris)
            box_points = np.concatenate([t.reshape(-1, 3) for t in parts.values()])
        else:
            centre = np.mean([points[label] for label in focus[0]], axis=0)
            low, high = centre - focus[1], centre + focus[1]

            def inside(x):
                return ((x >= low) & (x <= high)).all(axis=-1)

            parts = {bone: t[inside(t.mean(axis=1))] for bone, t in tris.items()}
            parts = {bone: t for bone, t in parts.items() if len(t)}
            box_points = np.stack([low, high])
            shown = [label for label in shown if inside(points[label])]
        all_tri = np.concatenate(list(parts.values()))
        color = np.concatenate([np.tile(matplotlib.colors.to_rgb(COLORS[bone]), (len(t), 1)) for bone, t in parts.items()])
        normal = np.cross(all_tri[:, 1] - all_tri[:, 0], all_tri[:, 2] - all_tri[:, 0])
        normal /= np.linalg.norm(normal, axis=1, keepdims=True) + 1e-300
        # Headlight shading: faces turned to the eye are bright; back faces
        # (seen through the cut edge of a close-up) are lit alike.
        light = np.clip(color * (0.25 + 0.75 * np.abs(normal @ eye) ** 0.8)[:, None], 0, 1)

        fig = plt.figure(figsize=(7.5, 7.5))
        ax = fig.add_axes([0.0, 0.1, 1.0, 0.82], projection="3d", proj_type="ortho", computed_zorder=False)
        # Edges in the face colour hide the seams between triangles.
        ax.add_collection3d(Poly3DCollection(all_tri, facecolors=light, edgecolors=light, linewidths=0.3, zorder=1))
        if chain:
            line = np.stack([a - 1.5 * axis, b + 1.5 * axis])
            ax.plot(*line.T, color="black", lw=1.5, ls="--", zorder=5, label="hinge axis KH5-KA1")
            for label, arm, tint in (("KH7", "L1", "crimson"), ("KAS", "L2", "navy")):
                ends = np.stack([points[label], foot(points[label])])
                ax.plot(*ends.T, color=tint, lw=2.2, zorder=6, label=f"{arm} = {ratio[arm + '_mm']:.2f} mm ({label} to the axis)")
        hidden = _rays_blocked(np.array([points[l] for l in shown]) + 0.03 * eye, eye, all_tri)
        for label, behind in zip(shown, hidden):
            ax.scatter(*points[label], s=50, zorder=8, depthshade=False, edgecolors="red", linewidths=1.8,
                       facecolors="white" if behind else "red")
        low, high = box_points.min(axis=0), box_points.max(axis=0)
        centre, half = (low + high) / 2, (high - low).max() / 2 + 0.2
        for set_lim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
            set_lim(c - half, c + half)
        ax.set_box_aspect((1, 1, 1), zoom=1.15)
        ax.view_init(elev=np.degrees(np.arcsin(np.clip(eye[2], -1, 1))), azim=np.degrees(np.arctan2(eye[1], eye[0])))
        _label_points(ax, {label: points[label] for label in shown})
        for k, (axis_of, name_of) in enumerate(((ax.xaxis, "posterior"), (ax.yaxis, "medial"), (ax.zaxis, "superior"))):
            # The axis pointing at the eye would only print its ticks on top of each other.
            if abs(eye[k]) > 0.9:
                axis_of.set_ticks([])
            else:
                axis_of.set_label_text(f"{name_of} (mm)")
        fig.suptitle(
            f"{title}: {view_title}\nred = visible, white = behind bone from this view; "
            f"lever ratio L1/L2 = {ratio['ratio']:.2f}", fontsize=10, y=0.98,
        )
        if chain:
            fig.legend(loc="lower center", fontsize=9, ncol=1, frameon=False)
        path = Path(out_dir) / f"{title}_{name}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# --------------------------------------------------------------------------- main


def main(argv):
    specimen = Path(argv[0] if argv else "raw_ct/openear-alpha")
    pictures = Path(argv[1] if len(argv) > 1 else "docs/landmarks")
    meshes = {bone: load_mesh(specimen / f"{bone}.stl")[:2] for bone in BONES}
    landmarks, info = place(meshes)
    # Rounded to 1 nm: far below the surface tolerance, and the committed file
    # does not change with the last bits of a platform's floating point.
    landmarks = {label: np.round(x, DECIMALS) for label, x in landmarks.items()}
    frame = info["frame"]
    checks = surface_checks(landmarks, meshes, frame["origin_mm"])
    bad = {key: value for key, value in checks.items() if value > ON_SURFACE_MM}
    if bad:
        raise SystemExit(f"landmarks off their surfaces: {bad}")
    descriptions = {label: f"{ELEMENT_OF_LABEL[label]}; rule: {RULE_OF_LABEL[label]}" for label in LABELS}
    write_markups(specimen / "landmarks.mrk.json", landmarks, description=DESCRIPTION, descriptions=descriptions,
                  name=f"{specimen.name} landmarks")
    paths = draw(meshes, landmarks, frame, pictures, title=specimen.name)
    basis = np.stack([frame["posterior"], frame["medial"], frame["superior"]])
    summary = {
        "landmarks_mm": {label: np.round(x, 4).tolist() for label, x in landmarks.items()},
        "landmarks_model_mm": {label: np.round((x - frame["origin_mm"]) @ frame["rotation"].T, 4).tolist() for label, x in landmarks.items()},
        "landmarks_anatomical_mm": {label: np.round((x - frame["origin_mm"]) @ basis.T, 4).tolist() for label, x in landmarks.items()},
        "lever_ratio": lever_ratio(landmarks),
        "directions": {key: np.round(frame[key], 4).tolist() for key in ("posterior", "medial", "superior")},
        "malleus_levels_mm": {key: info["malleus"][key] for key in ("lateral_process_height_mm", "neck_height_mm", "head_height_mm")},
        "stapes_levels_mm": {key: info["stapes"][key] for key in ("height_mm", "junction_rise_mm", "neck_rise_mm", "head_rise_mm")},
        "bone_lengths_mm": {bone: bone_length_mm(v) for bone, (v, _) in meshes.items()},
        "contact_patch_vertices": info["contact_patch_vertices"],
        "checks_mm": checks,
        "pictures": [p.as_posix() for p in paths],
    }
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main(sys.argv[1:])
