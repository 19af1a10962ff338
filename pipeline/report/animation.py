"""Mode animations of the check stage: each mode as a GIF of the bodies' rigid motion over one period.

Drawn with the shared setup of :mod:`pipeline.report.figure_style` on a 3D
axes; geometry from :mod:`pipeline.report.drawing` or
:mod:`pipeline.report.ellipsoids`, motion from :mod:`pipeline.report.mode_motion`.
Frames are rendered with blitting and written as a palette GIF, so the same
inputs give the same bytes.

Units
-----
* Mode shapes and responses are SI, in the order of
  :data:`pipeline.dynamics.assembly.COORDINATES` (m for translations, rad for rotations).
* Model input (bodies, markers) is SI: m, kg, kg*m^2, model frame.
* Drawing geometry (``bodies_geometry``) is in **mm**, model frame:
  ``{"MIC": (vertices_mm, faces), "stapes": (vertices_mm, faces)}``.
"""

import io
import math
from pathlib import Path

import numpy as np

from ..core import progress, units
from ..mesh import triangles
from ..mesh.winding import winding_numbers
from ..core.files import write_bytes_atomic
from .drawing import drawable
from .figure_style import ANIMATION_DPI, ANIMATION_SIZE_IN, default_style, new_figure, short_number
from .mode_motion import auto_magnification, drawing_extent_mm, drawn_displacements
from PIL import Image

#: Camera of the mode animations (matplotlib's 3D elevation and azimuth, degrees).
VIEW_ELEVATION_DEG, VIEW_AZIMUTH_DEG = 15.0, -30.0

#: Face colours (RGB) of the bodies in the animations.
BODY_COLORS = {"MIC": (0.93, 0.86, 0.68), "stapes": (0.62, 0.78, 0.93)}


#: Opacity of a body that encloses another body's centre of gravity (an
#: inertia ellipsoid of the MIC swallows the stapes'), so the inner one shows.
ENCLOSING_OPACITY = 0.2


def body_opacities(bodies_geometry, model_input, opacity=None):
    """Opacity per body: ``opacity`` if given, else 1, or :data:`ENCLOSING_OPACITY`
    for a body whose mesh encloses another body's centre of gravity."""
    if opacity is not None:
        return {body: float(opacity) for body in bodies_geometry}
    result = {}
    for body, (vertices, faces) in bodies_geometry.items():
        others = [
            units.m_to_mm(np.asarray(model_input["bodies"][other]["center_of_mass"], dtype=np.float64))
            for other in bodies_geometry
            if other != body
        ]
        encloses = bool(others) and bool((np.abs(winding_numbers(vertices, faces, np.array(others))) > 0.5).any())
        result[body] = ENCLOSING_OPACITY if encloses else 1.0
    return result


def _shading(vertices, faces, color, light, opacity=1.0):
    """Face colours (RGBA) lit from ``light`` (unit); two-sided, so a flipped face is lit too."""
    normals = triangles.normals(vertices[faces])
    intensity = 0.35 + 0.65 * np.abs(normals @ light)
    rgb = np.clip(np.outer(intensity, color), 0.0, 1.0)
    return np.column_stack([rgb, np.full(len(faces), float(opacity))])


def _view_direction(elevation_deg, azimuth_deg):
    """Unit vector from the scene towards matplotlib's 3D camera (z up)."""
    elevation, azimuth = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])


def _draw_scene(axes, markers_mm, extent_mm):
    """Model-frame axes at the origin, the KH5-KA1 hinge line, the landmarks."""
    arrow = 0.25 * extent_mm
    for k, (name, color) in enumerate(zip("xyz", ("tab:red", "tab:green", "tab:blue"))):
        tip = np.zeros(3)
        tip[k] = arrow
        axes.quiver(0, 0, 0, *tip, color=color, linewidth=1.5, arrow_length_ratio=0.2)
        axes.text(*(1.12 * tip), name, color=color, fontsize=8, fontweight="bold")
    if "KH5" in markers_mm and "KA1" in markers_mm:
        start, end = np.asarray(markers_mm["KH5"]), np.asarray(markers_mm["KA1"])
        line = start + np.outer([-0.25, 1.25], end - start)
        axes.plot(*line.T, color="black", linestyle="--", linewidth=1.0, label="KH5-KA1 axis")
    if markers_mm:
        names = sorted(markers_mm)
        points = np.array([markers_mm[name] for name in names])
        axes.scatter(*points.T, color="black", s=6, depthshade=False, label="landmarks")
        for name, point in zip(names, points):
            axes.text(*point, f" {name}", fontsize=5, color="0.2")


#: Legend text of a body of the animations.
BODY_NAMES = {"MIC": "MIC (malleus and incus)", "stapes": "stapes"}


def _body_patches(names):
    """Legend patches naming each body's colour."""
    from matplotlib.patches import Patch  # lazy: matplotlib (docs/design.md, Import costs)

    return [
        Patch(
            facecolor=BODY_COLORS.get(body, (0.8, 0.8, 0.8)),
            edgecolor="0.4",
            linewidth=0.5,
            label=BODY_NAMES.get(body, body),
        )
        for body in names
    ]


def _palette_quantized(frames_rgb):
    """One shared 256-colour palette for all frames (no flicker), no dithering (reproducible)."""
    # The extremes of the swing (frames 0 and half a period) hold every colour of the period.
    sample = np.vstack([frames_rgb[0], frames_rgb[len(frames_rgb) // 2]])
    palette = Image.fromarray(sample).quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    return [Image.fromarray(frame).quantize(palette=palette, dither=Image.Dither.NONE) for frame in frames_rgb]


def render_mode_frames(bodies_geometry, model_input, mode_shape, title, magnification=None, frames=24, opacity=None):
    """The frames of a mode animation as RGB arrays, and the magnification used.

    See :func:`mode_animation` for the parameters.

    Returns
    -------
    frames_rgb : list of (h, w, 3) uint8
    magnification : float
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # lazy: mpl_toolkits.mplot3d (docs/design.md, Import costs)

    if frames < 2:
        raise ValueError(f"an animation needs at least 2 frames, got {frames}")
    bodies_geometry = drawable(bodies_geometry)
    markers_mm = {name: units.m_to_mm(np.asarray(p, dtype=np.float64)) for name, p in model_input["markers"].items()}
    extent, points = drawing_extent_mm(bodies_geometry, markers_mm)
    displacements = drawn_displacements(bodies_geometry, model_input, mode_shape)
    if magnification is None:
        magnification = auto_magnification(displacements, extent)
    magnification = float(magnification)
    largest = magnification * max(np.linalg.norm(d, axis=1).max(initial=0.0) for d in displacements.values())
    # Fixed, equal limits for every frame: a moving frame of reference would hide the motion.
    middle = 0.5 * (points.min(axis=0) + points.max(axis=0))
    half = 0.5 * extent + largest
    light = _view_direction(VIEW_ELEVATION_DEG + 25.0, VIEW_AZIMUTH_DEG - 30.0)
    opacities = body_opacities(bodies_geometry, model_input, opacity)

    with default_style():
        figure = new_figure(ANIMATION_SIZE_IN, ANIMATION_DPI)
        axes = figure.add_subplot(projection="3d", computed_zorder=False)
        axes.view_init(elev=VIEW_ELEVATION_DEG, azim=VIEW_AZIMUTH_DEG)
        # One collection for all bodies: mplot3d sorts faces by depth only within a
        # collection, so separate ones would paint the stapes over a malleus in front of it.
        names = list(bodies_geometry)
        vertices, faces, colors, motion = _scene_arrays(bodies_geometry, names, displacements, light, opacities)
        collection = Poly3DCollection(
            vertices[faces], facecolors=colors, edgecolors="none", linewidths=0.0, antialiased=False
        )
        axes.add_collection3d(collection)
        _draw_scene(axes, markers_mm, extent)
        _dress_axes(figure, axes, names, middle, half, f"{title}\ndisplacement x {short_number(magnification)}")
        # The phase in a corner tells where in the period a frame is; it also keeps
        # every frame distinct, for Pillow merges identical consecutive GIF frames
        # (cos takes the same value at k and frames - k, which meet for odd frames).
        clock = figure.text(0.98, 0.015, "", ha="right", va="bottom", fontsize=6, color="0.3")
        # cos(2 pi k / frames) takes one value at k and frames - k: the bodies stand where they stood
        # half a period before, so those frames reuse the drawn scene and only the phase is drawn anew.
        rendered = _blitted_frames(
            figure,
            axes,
            clock,
            frames,
            lambda k: _set_frame(
                collection,
                clock,
                vertices + magnification * math.cos(2.0 * math.pi * _mirror(k, frames) / frames) * motion,
                faces,
                k,
                frames,
            ),
            scene_of=lambda k: _mirror(k, frames),
        )
    return rendered, magnification


def _scene_arrays(bodies_geometry, names, displacements, light, opacities):
    """All bodies as one triangle set: vertices (mm), faces, lit face colours, the mode's displacement per vertex."""
    reference = {body: np.asarray(bodies_geometry[body][0], dtype=np.float64) for body in names}
    offsets = np.cumsum([0] + [len(reference[body]) for body in names])
    faces = np.vstack([np.asarray(bodies_geometry[body][1]) + offset for body, offset in zip(names, offsets)])
    colors = np.vstack(
        [
            _shading(
                reference[body],
                np.asarray(bodies_geometry[body][1]),
                BODY_COLORS.get(body, (0.8, 0.8, 0.8)),
                light,
                opacities[body],
            )
            for body in names
        ]
    )
    vertices = np.vstack([reference[body] for body in names])
    motion = np.vstack([displacements[body] for body in names])
    return vertices, faces, colors, motion


def _dress_axes(figure, axes, names, middle, half, suptitle):
    """Equal fixed limits about ``middle``, labels, the legend, the title and the margins."""
    for k, limit in enumerate((axes.set_xlim, axes.set_ylim, axes.set_zlim)):
        limit(middle[k] - half, middle[k] + half)
    axes.set_box_aspect((1, 1, 1))
    axes.set_xlabel("x (mm)", fontsize=7, labelpad=-8)
    axes.set_ylabel("y (mm)", fontsize=7, labelpad=-8)
    axes.set_zlabel("z (mm)", fontsize=7, labelpad=-8)
    axes.tick_params(labelsize=6, pad=-3)
    axes.legend(
        handles=_body_patches(names) + axes.get_legend_handles_labels()[0],
        loc="upper left",
        fontsize=6,
        frameon=False,
    )
    figure.suptitle(suptitle, fontsize=8)
    figure.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=0.88)


def _mirror(k, frames):
    """The frame of the first half period (k or frames - k) whose bodies stand where frame k's do."""
    return min(k, frames - k)


def _set_frame(collection, clock, moved_vertices, faces, k, frames):
    """Frame ``k``: the bodies at ``moved_vertices`` and the phase in the corner."""
    collection.set_verts(moved_vertices[faces])
    clock.set_text(f"phase {360.0 * k / frames:.{0 if frames <= 360 else 2}f} deg")


def _blitted_frames(figure, axes, clock, frames, set_frame, scene_of=None):
    """Render ``frames`` frames, drawing what does not move (panes, grid, ticks, labels, title) once.

    Every artist of the axes that the scene added (the bodies, axes arrows,
    hinge line, landmarks and their names, the legend) and the phase text are
    marked animated, so a full draw gives the still background; each frame
    restores it and draws the marked artists on top in the order (zorder, then
    insertion) in which :meth:`Axes3D.draw` would, after projecting the 3D
    collections with the same view. The pixels are those of a full redraw
    (checked byte for byte on the shipped specimens' GIFs); the time per frame
    drops from about 80 ms to about 15 ms, the ticks and their text being
    most of a full draw (measured with ``benchmarks/bench_figures.py``).
    A frame whose scene (everything but the phase text) is that of an
    earlier frame, by ``scene_of``, restores that frame's pixels and draws
    only the phase text: the pixels are the same as drawing it anew, since
    the same artists at the same places are drawn on the same background.

    Parameters
    ----------
    figure : matplotlib.figure.Figure
        On the Agg canvas, fully set up.
    axes : mpl_toolkits.mplot3d.Axes3D
    clock : matplotlib.text.Text
        The figure-level text that changes every frame (drawn last).
    frames : int
    set_frame : callable
        ``set_frame(k)`` updates the moving artists for frame k.
    scene_of : callable, optional
        ``scene_of(k)`` is a frame j <= k whose moving artists (the phase
        text aside) are set exactly as frame k's; default ``k`` (no reuse).

    Returns
    -------
    list of (h, w, 3) uint8
    """
    from matplotlib.axis import Axis  # lazy: matplotlib (docs/design.md, Import costs)

    still = {
        id(axes.patch),
        *(id(spine) for spine in axes.spines.values()),
        *(id(title) for title in (axes.title, axes._left_title, axes._right_title)),
    }
    moving = [artist for artist in axes.get_children() if id(artist) not in still and not isinstance(artist, Axis)]
    for artist in (*moving, clock):
        artist.set_animated(True)
    moving.sort(key=lambda artist: artist.get_zorder())  # stable: insertion order within a zorder
    canvas = figure.canvas
    set_frame(0)
    canvas.draw()
    background = canvas.copy_from_bbox(figure.bbox)
    renderer = canvas.get_renderer()
    rendered, scenes = [], {}
    for k in range(frames):
        set_frame(k)
        scene = k if scene_of is None else scene_of(k)
        if scene in scenes:
            canvas.restore_region(scenes[scene])
        else:
            canvas.restore_region(background)
            for artist in moving:
                if hasattr(artist, "do_3d_projection"):
                    artist.do_3d_projection()
                artist.draw(renderer)
            scenes[scene] = canvas.copy_from_bbox(figure.bbox)
        clock.draw(renderer)
        rendered.append(np.asarray(renderer.buffer_rgba())[..., :3].copy())
    return rendered


def mode_animation(
    path, bodies_geometry, model_input, mode_shape, title, magnification=None, frames=24, fps=12, opacity=None
):
    """A GIF of the bodies moving through one period of a mode.

    Each body moves rigidly (see :func:`body_motion`) by the real part of the
    phase-normalized shape (:func:`pipeline.dynamics.modes.phase_normalized`) times
    ``magnification * cos(2 pi k / frames)``, k = 0 .. frames - 1. The model
    frame's axes (x, y, z arrows at the origin, the footplate centre), the
    hinge line KH5-KA1 (extended a quarter beyond each end) and the
    landmarks (reference positions, not moved) are drawn with it.

    Parameters
    ----------
    path : str or os.PathLike
        The GIF to write (atomically).
    bodies_geometry : dict
        Body (``"MIC"``, ``"stapes"``) -> (vertices, faces), vertices in **mm**,
        model frame: the bone meshes (:func:`bone_geometry`; a body with more
        than ``2 * DRAWING_FACES`` faces is decimated here, see
        :func:`drawable`), or for a specimen without meshes the
        inertia-equivalent ellipsoids (:func:`inertia_ellipsoids`).
    model_input : dict
        The "Model input" of docs/design.md (SI): ``bodies`` (``center_of_mass``, m)
        and ``markers`` (m).
    mode_shape : (9,) array_like
        Complex (or real, or 9 [re, im] pairs), in the order of
        :data:`pipeline.dynamics.assembly.COORDINATES`, m and rad.
    title : str
        Frequency and mode type, e.g. ``"mode 1: 2.1 kHz\\nstapes piston + MIC hinge"``;
        the magnification is appended as ``"displacement x 2.3e4"``.
    magnification : float, optional
        Factor on the shape's displacement; default such that the largest
        drawn displacement is :data:`DISPLACEMENT_FRACTION` of the drawing's
        extent (largest side of the bounding box of bones, landmarks and
        origin).
    frames : int
        Frames per period; the GIF has exactly this many (each is labelled
        with its phase, so none is merged with its neighbour by Pillow).
    fps : int
        Frames per second (GIF delays are whole centiseconds, so 12 fps plays
        at 80 ms a frame).
    opacity : float, optional
        Opacity of every body; default 1, except :data:`ENCLOSING_OPACITY` for
        a body whose mesh encloses another's centre of gravity (the seed's
        MIC ellipsoid swallows the stapes).

    Returns
    -------
    float
        The magnification used.
    """
    rendered, magnification = render_mode_frames(
        bodies_geometry, model_input, mode_shape, title, magnification=magnification, frames=frames, opacity=opacity
    )
    images = _palette_quantized(rendered)
    buffer = io.BytesIO()
    images[0].save(
        buffer,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=int(round(units.period_ms(fps))),
        loop=0,
        optimize=False,
    )
    write_bytes_atomic(path, buffer.getvalue())
    return magnification


def mode_title(index, mode):
    """``"mode 1: 2,103 Hz, damping ratio 0.12\\n<label>"`` from a mode dict (see :func:`modes_animations`)."""
    frequency = mode.get("natural_frequency_hz")
    head = f"mode {index}: " + ("no oscillation" if frequency is None else f"{frequency:,.0f} Hz")
    if mode.get("damping_ratio") is not None:
        head += f", damping ratio {mode['damping_ratio']:.2g}"
    label = mode.get("label")
    if label is None and isinstance(mode.get("classification"), dict):
        label = mode["classification"].get("label")
    return head if not label else f"{head}\n{label}"


def modes_animations(out_dir, bodies_geometry, model_input, modes, n=3, **options):
    """GIFs ``mode_1.gif`` .. ``mode_<n>.gif`` of the first ``n`` modes.

    Parameters
    ----------
    out_dir : str or os.PathLike
    bodies_geometry, model_input
        See :func:`mode_animation`.
    modes : list of dict
        Each with ``shape`` (9 complex numbers or [re, im] pairs),
        ``natural_frequency_hz`` and ``label`` (mode type text; the
        ``classification["label"]`` of :func:`pipeline.dynamics.summary.modal_summary`
        is used when ``label`` is absent); ``damping_ratio`` is shown if present.
    n : int
        How many modes (fewer if ``modes`` is shorter).
    **options
        Passed to :func:`mode_animation` (``magnification``, ``frames``, ``fps``, ``opacity``).

    Returns
    -------
    list of dict
        Per GIF: ``path`` (pathlib.Path), ``mode`` (1-based), ``magnification``.
    """
    written = []
    for index, mode in progress.steps(list(enumerate(modes[:n], start=1)), "mode animations"):
        path = Path(out_dir) / f"mode_{index}.gif"
        magnification = mode_animation(
            path, bodies_geometry, model_input, mode["shape"], mode_title(index, mode), **options
        )
        written.append({"path": path, "mode": index, "magnification": magnification})
    return written
