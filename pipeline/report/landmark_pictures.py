"""Pictures of the landmarks on the bones, for review before they are trusted (stage 05).

Orthographic 3D views in the anatomical frame (posterior, medial, superior)
with the footplate centre at the origin: whole-chain views with the hinge
axis KH5-KA1 and the lever arms L1 and L2, and close-ups of the stapes and
the malleus neck. Landmarks are red dots, hollow where bone hides them from
the eye. Drawn on a bare matplotlib Figure (no pyplot, no screen) in the
default style with fixed sizes, so the same inputs give the same bytes
(:mod:`pipeline.report.figure_style`). In 3D Slicer the same points are reviewed from
``landmarks.mrk.json`` over the STL files of stage 03.
"""

from pathlib import Path

import numpy as np

from ..mesh import triangles
from .drawing import drawing_mesh
from .figure_style import default_style, new_figure, save_png
from ..anatomy.landmarks import LABELS, lever_ratio

#: Faces per bone in the pictures: enough for the shape, few enough for about 1 s a picture.
DRAWING_FACES = 6000
PICTURE_DPI = 90
COLORS = {"malleus": "#d8b48a", "incus": "#93c3e0", "mic": "#d8b48a", "stapes": "#9fd69a"}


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
    "malleus_neck_lateral": (
        "malleus neck close-up, lateral-anterior view",
        (-0.45, -1, 0.1),
        (("KH4", "KH5", "KH6"), 1.6),
    ),
    "malleus_neck_medial": (
        "malleus neck close-up, medial-anterior view",
        (-0.45, 1, 0.1),
        (("KH4", "KH5", "KH6"), 1.6),
    ),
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
    from mpl_toolkits.mplot3d import proj3d  # lazy: mpl_toolkits.mplot3d (docs/design.md, Import costs)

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
        ax.annotate(
            label,
            xy=(u, v),
            xytext=(7, dy - 4),
            textcoords="offset points",
            fontsize=11,
            fontweight="bold",
            zorder=9,
            arrowprops=dict(arrowstyle="-", lw=0.6) if dy else None,
        )


def draw(meshes, landmarks, frame, out_dir, title="specimen", views=VIEWS, faces_per_bone=DRAWING_FACES):
    """Draw ``views`` of the bones and landmarks to ``out_dir``/landmarks_<view>.png.

    Orthographic matplotlib 3D views (Agg) in the anatomical frame, origin at
    the footplate centre (:func:`view_figure`). ``frame`` holds ``posterior``,
    ``medial``, ``superior`` (unit, mesh axes) and ``origin_mm``; meshes are
    drawn decimated to ``faces_per_bone`` faces. Files are written
    atomically, without software metadata (reproducible).

    Returns
    -------
    list of pathlib.Path
    """
    scene = picture_scene(meshes, landmarks, frame, faces_per_bone)
    paths = []
    with default_style():
        for name, view in views.items():
            figure = view_figure(scene, view, title)
            paths.append(save_png(figure, Path(out_dir) / f"landmarks_{name}.png", PICTURE_DPI))
    return paths


def picture_scene(meshes, landmarks, frame, faces_per_bone=DRAWING_FACES):
    """The bones' triangles and the landmarks in the anatomical frame (mm), and the lever ratio: what every view draws.

    Returns
    -------
    dict
        ``triangles`` (bone -> (n, 3, 3) mm), ``points`` (label -> (3,) mm),
        ``ratio`` (:func:`pipeline.anatomy.landmarks.lever_ratio` of ``landmarks``).
    """
    meshes = {bone: drawing_mesh(v, f, faces_per_bone) for bone, (v, f) in meshes.items()}
    basis = np.stack([frame["posterior"], frame["medial"], frame["superior"]])
    origin = frame["origin_mm"]

    def local(x):
        return (np.asarray(x, dtype=float) - origin) @ basis.T

    return {
        "triangles": {bone: local(v)[f] for bone, (v, f) in meshes.items()},
        "points": {label: local(x) for label, x in landmarks.items()},
        "ratio": lever_ratio(landmarks),
    }


def legend_handles(bones, chain, ratio=None):
    """The legend of a landmark picture: a patch per bone drawn, the two kinds of landmark dot, the chain's lines.

    Parameters
    ----------
    bones : iterable of str
        The bones drawn (keys of :data:`COLORS`).
    chain : bool
        A whole-chain view: the hinge axis and the lever arms L1, L2 too (``ratio`` needed).
    """
    # lazy: matplotlib (docs/design.md, Import costs)
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles = [
        Patch(
            facecolor=COLORS[bone],
            edgecolor="0.4",
            linewidth=0.5,
            label={"mic": "malleus and incus (one mesh)"}.get(bone, bone),
        )
        for bone in bones
    ]
    handles += [
        Line2D(
            [],
            [],
            linestyle="none",
            marker="o",
            markersize=7,
            markeredgecolor="red",
            markeredgewidth=1.8,
            markerfacecolor=face,
            label=text,
        )
        for face, text in (("red", "landmark, visible"), ("white", "landmark, behind bone"))
    ]
    if chain:
        handles.append(Line2D([], [], color="black", lw=1.5, ls="--", label="hinge axis KH5-KA1"))
        handles += [
            Line2D([], [], color=tint, lw=2.2, label=f"{arm} = {ratio[arm + '_mm']:.2f} mm ({label} to the axis)")
            for label, arm, tint in (("KH7", "L1", "crimson"), ("KAS", "L2", "navy"))
        ]
    return handles


def view_figure(scene, view, title="specimen"):
    """One landmark picture as a matplotlib Figure (Agg, not saved).

    Landmarks are red dots, hollow where bone hides them from the eye;
    whole-chain views add the hinge axis KH5-KA1 and the lever arms L1 (KH7 to
    the axis) and L2 (KAS to the axis). The legend names each bone's colour,
    the two kinds of dot and, in a whole-chain view, the lines; the axes are
    labelled in mm (posterior, medial, superior), except the one pointing at
    the eye.

    Parameters
    ----------
    scene : dict
        :func:`picture_scene`.
    view : tuple
        (title, direction from the bones to the eye (posterior, medial, superior), focus), a value of :data:`VIEWS`.
    title : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    # lazy: matplotlib, mpl_toolkits.mplot3d (docs/design.md, Import costs)
    import matplotlib.colors
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    tris, points, ratio = scene["triangles"], scene["points"], scene["ratio"]
    a, b = points["KH5"], points["KA1"]
    axis = (b - a) / np.linalg.norm(b - a)

    def foot(x):
        return a + ((x - a) @ axis) * axis

    view_title, eye, focus = view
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
    normal = triangles.normals(all_tri)
    # Headlight shading: faces turned to the eye are bright; back faces
    # (seen through the cut edge of a close-up) are lit alike.
    light = np.clip(color * (0.25 + 0.75 * np.abs(normal @ eye) ** 0.8)[:, None], 0, 1)

    fig = new_figure((7.5, 7.5), PICTURE_DPI)
    ax = fig.add_axes([0.0, 0.12, 1.0, 0.80], projection="3d", proj_type="ortho", computed_zorder=False)
    # Edges in the face colour hide the seams between triangles.
    ax.add_collection3d(Poly3DCollection(all_tri, facecolors=light, edgecolors=light, linewidths=0.3, zorder=1))
    if chain:
        line = np.stack([a - 1.5 * axis, b + 1.5 * axis])
        ax.plot(*line.T, color="black", lw=1.5, ls="--", zorder=5)
        for label, tint in (("KH7", "crimson"), ("KAS", "navy")):
            ends = np.stack([points[label], foot(points[label])])
            ax.plot(*ends.T, color=tint, lw=2.2, zorder=6)
    hidden = _rays_blocked(np.array([points[l] for l in shown]) + 0.03 * eye, eye, all_tri)
    for label, behind in zip(shown, hidden):
        ax.scatter(
            *points[label],
            s=50,
            zorder=8,
            depthshade=False,
            edgecolors="red",
            linewidths=1.8,
            facecolors="white" if behind else "red",
        )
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
    fig.suptitle(f"{title}: {view_title}\nlever ratio L1/L2 = {ratio['ratio']:.2f}", fontsize=10, y=0.98)
    fig.legend(handles=legend_handles(parts, chain, ratio), loc="lower center", fontsize=9, ncol=2, frameon=False)
    return fig
