"""Figures of the check stage: Bode plot, time response and mode animations.

Everything draws on a bare :class:`matplotlib.figure.Figure` with the Agg
canvas, never through pyplot: no screen is needed, no global backend is
switched under the caller, and no figure is left open. Each figure is drawn
in matplotlib's default style (whatever ``matplotlibrc`` the user has) with
fixed sizes and dpi, and a PNG carries no "Software" metadata, so the same
inputs give the same bytes. Files are written to a temporary name in the
same folder and renamed into place (:func:`pipeline.core.files.write_bytes_atomic`).

Units
-----
* Mode shapes and responses are SI, in the order of
  :data:`pipeline.dynamics.assembly.COORDINATES` (m for translations, rad for rotations).
* Model input (bodies, markers) is SI: m, kg, kg*m^2, model frame.
* Drawing geometry (``bodies_geometry``) is in **mm**, model frame:
  ``{"MIC": (vertices_mm, faces), "stapes": (vertices_mm, faces)}``.

A mode is drawn as a rigid motion of each body (docs/design.md, Linearization): a
point p of a body with centre of gravity c moves by ``u + theta x (p - c)``,
where ``[u; theta]`` are the body's components of the shape (the stapes' x, z
and beta are locked, so zero). The complex shape is first turned so that its
largest component is real (the convention of
:func:`pipeline.dynamics.modes.normalize_shape`); its real part is then animated as
``magnification * cos(2 pi k / frames)`` times the displacement, one period.
"""

import io
import math
from pathlib import Path

import numpy as np

from ..dynamics import assembly, rigidbody
from ..core import progress
from ..core.files import write_bytes_atomic

#: Faces per bone for drawing. At the animations' 400 x 400 pixels, where a
#: bone spans about 200, 1,500 faces draw the same silhouette and shading as
#: 3,000 (compared frame by frame on openear-alpha) in 0.55 of the time
#: (24 frames: 1.2 s against 2.2 s, the bones being most of a blitted frame).
DRAWING_FACES = 1500

#: Largest drawn point displacement as a fraction of the drawing's extent when
#: the magnification is chosen automatically.
DISPLACEMENT_FRACTION = 0.15

#: Sizes (inches) and resolutions (dpi) of the figures; fixed so files are reproducible.
BODE_SIZE_IN, BODE_DPI = (6.4, 8.0), 100
TIME_SIZE_IN, TIME_DPI = (6.4, 4.0), 100
FIT_PANEL_HEIGHT_IN, FIT_WIDTH_IN, FIT_DPI = 2.6, 6.4, 100
ANIMATION_SIZE_IN, ANIMATION_DPI = (5.0, 5.0), 80

#: Camera of the mode animations (matplotlib's 3D elevation and azimuth, degrees).
VIEW_ELEVATION_DEG, VIEW_AZIMUTH_DEG = 15.0, -30.0

#: Face colours (RGB) of the bodies in the animations.
BODY_COLORS = {"MIC": (0.93, 0.86, 0.68), "stapes": (0.62, 0.78, 0.93)}

#: Which body each bone mesh belongs to (malleus and incus form the MIC; the
#: guinea pig's fused malleus-incus is one mesh, "mic").
BONE_BODY = {"malleus": "MIC", "incus": "MIC", "mic": "MIC", "stapes": "stapes"}

#: Metadata of every PNG: no software version, so the bytes do not change with matplotlib.
PNG_METADATA = {"Software": None}


# --- small helpers -----------------------------------------------------------------------


def _new_figure(size_in, dpi):
    """A pyplot-free figure on the Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=size_in, dpi=dpi)
    FigureCanvasAgg(figure)
    return figure


def _default_style():
    """Matplotlib's default style, so a user's matplotlibrc cannot change the bytes."""
    import matplotlib.style

    return matplotlib.style.context("default")


def _save_png(figure, path, dpi):
    """Render ``figure`` to PNG bytes and write them atomically."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi, metadata=PNG_METADATA)
    write_bytes_atomic(path, buffer.getvalue())
    return Path(path)


def short_number(value, digits=2):
    """``23456.0`` -> ``"2.3e4"``; numbers between 0.01 and 1000 stay plain (``"15"``, ``"0.42"``).

    Parameters
    ----------
    value : float
    digits : int
        Significant digits.
    """
    value = float(value)
    if value == 0.0 or not math.isfinite(value):
        return f"{value:g}"
    if 1e-2 <= abs(value) < 1e3:
        return f"{value:.{digits}g}"
    mantissa, exponent = f"{value:.{digits - 1}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def length_scale(largest_m):
    """Unit prefix for plotting lengths of size ``largest_m``: (factor, unit name).

    ``values * factor`` are in that unit; the unit keeps the numbers between
    about 0.1 and 1000.
    """
    for factor, unit in ((1.0, "m"), (1e3, "mm"), (1e6, "um"), (1e9, "nm"), (1e12, "pm")):
        if largest_m * factor >= 0.1:
            return factor, unit
    return 1e15, "fm"


# --- Bode and time plots ---------------------------------------------------------------


def bode_plot(path, frequencies_hz, responses, title, references=None):
    """Magnitudes (log-log, one panel per unit) and phases (degrees, semilog-x) of complex responses, as a PNG.

    Parameters
    ----------
    path : str or os.PathLike
        The PNG to write (atomically: temporary name in the same folder, then rename).
    frequencies_hz : (n,) array_like
        Hz, positive.
    responses : dict
        Unit -> {legend text -> (n,) complex array}: responses in one unit
        share a magnitude panel whose axis is labelled with that unit (e.g.
        ``"m/(s*Pa)"`` for velocity per pascal, ``"m/N"`` for displacement
        per newton); no axis mixes units. The last panel holds the phases
        of the first unit's responses against the excitation (``sin(w t)``,
        see :mod:`pipeline.dynamics.response`), unwrapped along the frequency (the
        others differ from them by a fixed 90 degrees or none).
    title : str
    references : list of dict, optional
        Measured points drawn on the panel of their ``unit``:
        ``frequency_hz``, ``value``, ``low``, ``high`` (the tolerance band,
        drawn as an error bar), ``unit``, ``label``.

    Returns
    -------
    pathlib.Path
    """
    frequencies = np.asarray(frequencies_hz, dtype=np.float64)
    references = list(references or [])
    unknown = sorted({r["unit"] for r in references} - set(responses))
    if unknown:
        raise ValueError(f"reference points in unit(s) {', '.join(unknown)} have no panel")
    with _default_style():
        figure = _new_figure(BODE_SIZE_IN, BODE_DPI)
        panels = figure.subplots(len(responses) + 1, 1, sharex=True, squeeze=False)[:, 0]
        phase_axes = panels[-1]
        for panel, (axes, (unit, curves)) in enumerate(zip(panels, responses.items())):
            for name, response in curves.items():
                response = np.asarray(response, dtype=np.complex128)
                if response.shape != frequencies.shape:
                    raise ValueError(f"response {name!r} has shape {response.shape}, the frequencies {frequencies.shape}")
                (line,) = axes.loglog(frequencies, np.abs(response), label=name)
                if panel == 0:
                    phase_axes.semilogx(frequencies, np.degrees(np.unwrap(np.angle(response))), color=line.get_color(),
                                        label=name)
            for point in (r for r in references if r["unit"] == unit):
                value = float(point["value"])
                axes.errorbar([point["frequency_hz"]], [value],
                              yerr=[[value - float(point["low"])], [float(point["high"]) - value]],
                              fmt="o", color="black", markersize=3, capsize=3, linewidth=0.8,
                              label=point["label"])
            axes.set_ylabel(f"magnitude ({unit})", fontsize=8)
            axes.grid(True, which="both", alpha=0.3)
            axes.legend(fontsize=6)
        panels[0].set_title(title, fontsize=10)
        phase_axes.set_ylabel(f"phase of the {next(iter(responses))} responses (deg)", fontsize=8)
        phase_axes.set_xlabel("frequency (Hz)")
        phase_axes.grid(True, which="both", alpha=0.3)
        figure.tight_layout()
        return _save_png(figure, path, BODE_DPI)


def fit_plot(path, curves, points, scalars, title):
    """Targets against the initial and the identified model, as a PNG: one panel per response, one for scalars.

    Parameters
    ----------
    path : str or os.PathLike
    curves : dict
        Quantity -> {``unit``, ``frequencies_hz`` (n,), ``initial`` (n,)
        complex, ``identified`` (n,) complex}: the models' responses.
    points : list of dict
        Measured responses: ``quantity``, ``frequency_hz``, ``value``,
        ``sd`` (drawn as +- 2 SD in ln: ``value exp(+-2 sd/value)``),
        ``used_for`` (``fit``: filled, ``hold-out``: open).
    scalars : list of dict
        ``label``, ``measured``, ``sd``, ``initial``, ``identified``, ``used_for``:
        drawn as model / measured with the +- 2 SD band.
    title : str
    """
    n_panels = len(curves) + (1 if scalars else 0)
    with _default_style():
        figure = _new_figure((FIT_WIDTH_IN, FIT_PANEL_HEIGHT_IN * max(n_panels, 1)), FIT_DPI)
        panels = list(figure.subplots(max(n_panels, 1), 1, squeeze=False)[:, 0])
        for axes, (quantity, curve) in zip(panels, curves.items()):
            f = np.asarray(curve["frequencies_hz"], dtype=float)
            axes.loglog(f, np.abs(curve["initial"]), color="0.55", linestyle="--", label="initial model")
            axes.loglog(f, np.abs(curve["identified"]), color="C0", label="identified model")
            for used_for, marker in (("fit", "o"), ("hold-out", "s")):
                chosen = [p for p in points if p["quantity"] == quantity and p["used_for"] == used_for]
                if not chosen:
                    continue
                values = np.array([p["value"] for p in chosen])
                spread = np.exp(2 * np.array([p["sd"] / p["value"] for p in chosen]))
                axes.errorbar([p["frequency_hz"] for p in chosen], values,
                              yerr=[values - values / spread, values * spread - values], fmt=marker, color="black",
                              markerfacecolor="black" if used_for == "fit" else "white", markersize=4, capsize=3,
                              linewidth=0.8, label=f"target ({used_for}), +- 2 SD")
            axes.set_ylabel(f"{quantity}\n({curve['unit']})", fontsize=7)
            axes.set_xlabel("frequency (Hz)", fontsize=7)
            axes.grid(True, which="both", alpha=0.3)
            axes.legend(fontsize=6)
        if scalars:
            axes = panels[-1]
            x = np.arange(len(scalars))
            band = np.exp(2 * np.array([s["sd"] / s["measured"] for s in scalars]))
            axes.errorbar(x, np.ones(len(scalars)), yerr=[1 - 1 / band, band - 1], fmt="none", color="black",
                          capsize=4, linewidth=0.8, label="target +- 2 SD")
            axes.plot(x, [s["initial"] / s["measured"] for s in scalars], "x", color="0.55", label="initial model")
            axes.plot(x, [s["identified"] / s["measured"] for s in scalars], "o", color="C0", label="identified model")
            axes.set_yscale("log")
            axes.set_xticks(x, [s["label"] + ("\n(hold-out)" if s["used_for"] == "hold-out" else "") for s in scalars],
                            fontsize=6)
            axes.set_ylabel("model / measured", fontsize=7)
            axes.grid(True, which="both", alpha=0.3)
            axes.legend(fontsize=6)
        panels[0].set_title(title, fontsize=9)
        figure.tight_layout()
        return _save_png(figure, path, FIT_DPI)


def time_plot(path, t_s, series, title, steady=None):
    """Displacements against time, optionally with their steady-state amplitudes dashed, as a PNG.

    Parameters
    ----------
    path : str or os.PathLike
        The PNG to write (atomically).
    t_s : (n,) array_like
        Time, s (drawn in ms).
    series : dict
        Legend text -> (n,) displacement, m, e.g. ``"umbo"``, ``"stapes footplate"``.
    title : str
    steady : dict, optional
        Legend text of ``series`` -> steady-state amplitude, m (a complex
        phasor counts by its modulus); drawn as dashed lines at +- the
        amplitude in the colour of its series.

    Returns
    -------
    pathlib.Path
    """
    t = np.asarray(t_s, dtype=np.float64)
    arrays = {name: np.asarray(values, dtype=np.float64) for name, values in series.items()}
    amplitudes = {name: float(np.abs(value)) for name, value in (steady or {}).items()}
    largest = max([np.abs(a).max(initial=0.0) for a in arrays.values()] + list(amplitudes.values()) + [0.0])
    # One unit for all curves (nm for a middle ear at 0.7 uN), so the axis reads plainly.
    factor, unit = length_scale(largest) if largest > 0 else (1.0, "m")
    with _default_style():
        figure = _new_figure(TIME_SIZE_IN, TIME_DPI)
        axes = figure.subplots()
        for name, values in arrays.items():
            if values.shape != t.shape:
                raise ValueError(f"series {name!r} has shape {values.shape}, the time {t.shape}")
            (line,) = axes.plot(t * 1e3, values * factor, linewidth=0.8, label=name)
            if name in amplitudes:
                for sign in (1.0, -1.0):
                    axes.axhline(sign * amplitudes[name] * factor, color=line.get_color(), linestyle="--",
                                 linewidth=0.8, label=f"{name}: steady amplitude" if sign > 0 else None)
        unknown = sorted(set(amplitudes) - set(arrays))
        if unknown:
            raise ValueError(f"steady amplitude given for {', '.join(unknown)}, which are not in series")
        axes.set_xlabel("time (ms)")
        axes.set_ylabel(f"displacement ({unit})")
        axes.grid(True, alpha=0.3)
        if largest > 0:
            # Head room above the curves for the legend, which would hide a dense oscillation.
            axes.set_ylim(-1.1 * largest * factor, 1.6 * largest * factor)
        axes.legend(fontsize=7, loc="upper left", ncol=2)
        axes.set_title(title, fontsize=10)
        figure.tight_layout()
        return _save_png(figure, path, TIME_DPI)


# --- inertia-equivalent ellipsoids -----------------------------------------------------------


def ellipsoid_of_inertia(mass_kg, inertia_kg_m2, what="body"):
    """Semi-axes and axes of the homogeneous solid ellipsoid with this mass and inertia.

    A solid ellipsoid with semi-axes a, b, c has principal moments
    ``I_1 = m (b^2 + c^2) / 5``, ``I_2 = m (a^2 + c^2) / 5``,
    ``I_3 = m (a^2 + b^2) / 5``, hence ``a^2 = 5 (I_2 + I_3 - I_1) / (2 m)``
    and so on: a square is negative exactly when the moments break the
    triangle inequality, i.e. when no rigid body has this tensor.

    Parameters
    ----------
    mass_kg : float
        kg (any mass unit works if the inertia uses it).
    inertia_kg_m2 : (3, 3) array_like
        About the centre of mass, kg*m^2.
    what : str
        Names the body in the error message.

    Returns
    -------
    semi_axes : (3,) float
        m (the length unit of the inertia), descending: ``semi_axes[k]``
        lies along ``axes[k]``.
    axes : (3, 3) float
        Rows are the principal axes (unit vectors) in the frame of the
        tensor, in the order of ascending principal moments; right-handed.

    Raises
    ------
    ValueError
        The mass is not positive, or the tensor is not symmetric or no rigid
        body's (a negative squared semi-axis); the message names ``what``.
    """
    inertia = np.asarray(inertia_kg_m2, dtype=np.float64)
    mass = float(mass_kg)
    if not mass > 0:
        raise ValueError(f"{what}: mass must be positive for an ellipsoid of inertia, got {mass:g}")
    if inertia.shape != (3, 3) or not np.isfinite(inertia).all():
        raise ValueError(f"{what}: inertia must be a finite 3x3 matrix")
    scale = max(np.abs(inertia).max(), np.finfo(float).tiny)
    if np.abs(inertia - inertia.T).max() > 1e-9 * scale:
        raise ValueError(f"{what}: inertia tensor is not symmetric")
    moments, vectors = np.linalg.eigh(0.5 * (inertia + inertia.T))
    squares = 5.0 / (2.0 * mass) * (moments.sum() - 2.0 * moments)
    if squares.min() < -1e-9 * abs(squares).max():
        check = rigidbody.check_inertia(inertia, mass=mass)
        raise ValueError(
            f"{what}: no solid ellipsoid has this inertia (squared semi-axes "
            f"{', '.join(f'{s:.3g}' for s in squares)}): not a rigid body's tensor: "
            f"{rigidbody.describe_failure(check) or 'principal moments ' + str(check['principal_moments'])}")
    axes = vectors.T.copy()
    if np.linalg.det(axes) < 0:
        axes[2] = -axes[2]  # a right-handed set, so a mesh built on it keeps its winding
    return np.sqrt(np.clip(squares, 0.0, None)), axes


def ellipsoid_mesh(center, semi_axes, axes, n=16):
    """A closed triangle mesh of an ellipsoid (latitude-longitude grid), outward winding.

    Parameters
    ----------
    center : (3,) array_like
    semi_axes : (3,) array_like
        Same length unit as ``center``.
    axes : (3, 3) array_like
        Rows are the unit directions of the semi-axes (right-handed keeps the
        winding outward).
    n : int
        Latitude bands (at least 2); there are ``2 n`` longitudes and
        ``4 n (n - 1)`` faces.

    Returns
    -------
    vertices : (2 n (n - 1) + 2, 3) float
    faces : (4 n (n - 1), 3) int64
    """
    if n < 2:
        raise ValueError(f"ellipsoid_mesh needs n >= 2 latitude bands, got {n}")
    n_long = 2 * n
    polar = np.pi * np.arange(1, n) / n
    azimuth = 2 * np.pi * np.arange(n_long) / n_long
    ring = np.stack([
        np.outer(np.sin(polar), np.cos(azimuth)).ravel(),
        np.outer(np.sin(polar), np.sin(azimuth)).ravel(),
        np.repeat(np.cos(polar), n_long),
    ], axis=1)
    unit = np.vstack([[0.0, 0.0, 1.0], ring, [0.0, 0.0, -1.0]])
    top, bottom = 0, len(unit) - 1

    def index(band, j):
        return 1 + band * n_long + (j % n_long)

    faces = []
    for j in range(n_long):
        faces.append((top, index(0, j), index(0, j + 1)))
        faces.append((bottom, index(n - 2, j + 1), index(n - 2, j)))
        for band in range(n - 2):
            a, b = index(band, j), index(band, j + 1)
            c, d = index(band + 1, j), index(band + 1, j + 1)
            faces.extend([(a, c, d), (a, d, b)])
    vertices = (unit * np.asarray(semi_axes, dtype=np.float64)) @ np.asarray(axes, dtype=np.float64)
    return vertices + np.asarray(center, dtype=np.float64), np.array(faces, dtype=np.int64)


def inertia_ellipsoids(model_input, n=16):
    """Drawing geometry for a specimen without meshes: each body's inertia-equivalent ellipsoid.

    Parameters
    ----------
    model_input : dict
        The "Model input" of docs/design.md (SI): ``bodies`` -> ``mass`` (kg),
        ``center_of_mass`` (m), ``inertia`` (kg*m^2, model axes).
    n : int
        Latitude bands of each ellipsoid (see :func:`ellipsoid_mesh`).

    Returns
    -------
    dict
        Body -> (vertices, faces), vertices in mm, model frame.

    Raises
    ------
    ValueError
        A body's tensor is no rigid body's (named in the message).
    """
    geometry = {}
    for body in assembly.BODIES:
        record = model_input["bodies"][body]
        semi_axes_m, axes = ellipsoid_of_inertia(record["mass"], record["inertia"], what=body)
        center_mm = 1e3 * np.asarray(record["center_of_mass"], dtype=np.float64)
        geometry[body] = ellipsoid_mesh(center_mm, 1e3 * semi_axes_m, axes, n=n)
    return geometry


# --- bone meshes for drawing -----------------------------------------------------------


def drawing_mesh(vertices, faces, target_faces=DRAWING_FACES):
    """A copy with about ``target_faces`` faces (quadric decimation, agg 3), or the mesh if smaller."""
    from ..stages.decimate import decimate

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) <= target_faces:
        return vertices.copy(), faces.copy()
    reduced_vertices, reduced_faces, _ = decimate(vertices, faces, target_faces)
    return reduced_vertices, reduced_faces


def bone_geometry(bones_mm, origin_mm, rotation, target_faces=DRAWING_FACES):
    """Drawing geometry of bone meshes: decimated, in the model frame (mm), grouped by body.

    Parameters
    ----------
    bones_mm : dict
        Bone name (``malleus``, ``incus``, ``mic``, ``stapes``) -> (vertices, faces)
        in mesh coordinates, mm.
    origin_mm : (3,) array_like
        Model-frame origin in mesh coordinates (stage 05 ``frame.json``).
    rotation : (3, 3) array_like
        Rows x, y, z of the model frame in mesh coordinates, so that
        ``model = (mesh - origin) @ rotation.T``.
    target_faces : int
        Faces per bone after decimation.

    Returns
    -------
    dict
        ``"MIC"`` (malleus and incus in one mesh) and/or ``"stapes"`` -> (vertices_mm, faces).
    """
    from ..anatomy.frame import to_model

    parts = {}
    for name in sorted(bones_mm):  # sorted: the same meshes give the same vertex order
        body = BONE_BODY.get(name.lower())
        if body is None:
            raise ValueError(f"unknown bone {name!r}; use one of {', '.join(BONE_BODY)}")
        vertices, faces = drawing_mesh(*bones_mm[name], target_faces=target_faces)
        parts.setdefault(body, []).append((to_model(vertices, np.asarray(origin_mm, dtype=float), rotation), faces))
    return {body: _concatenated(meshes) for body, meshes in parts.items()}


def load_bone_geometry(repair_dir, frame_path, target_faces=DRAWING_FACES):
    """:func:`bone_geometry` of the STLs in a stage folder (e.g. ``03_repair``) and a stage 05 ``frame.json``.

    Returns
    -------
    dict
        Body -> (vertices_mm, faces), model frame; empty when the folder holds no bone.
    """
    from ..core.files import read_json
    from ..mesh.stl import load_mesh

    frame = read_json(frame_path)
    bones = {}
    for name in BONE_BODY:
        path = Path(repair_dir) / f"{name}.stl"
        if path.is_file():
            vertices, faces, _ = load_mesh(path)
            bones[name] = (vertices, faces)
    return bone_geometry(bones, frame["origin_mm"], frame["rotation_rows_xyz_in_mesh"], target_faces)


def drawable(bodies_geometry, max_faces=2 * DRAWING_FACES):
    """The geometry with every body above ``max_faces`` decimated to it (the MIC holds two bones).

    :func:`mode_animation` calls this, so full-resolution meshes are safe to
    pass; already small ones (:func:`bone_geometry`, ellipsoids) pass unchanged.
    """
    return {body: drawing_mesh(vertices, faces, target_faces=max_faces) if len(faces) > max_faces
            else (np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64))
            for body, (vertices, faces) in bodies_geometry.items()}


def _concatenated(meshes):
    vertices, faces, offset = [], [], 0
    for v, f in meshes:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.vstack(vertices), np.vstack(faces)


# --- mode shapes as rigid motions -------------------------------------------------------------


def as_shape(mode_shape):
    """A mode shape as a (9,) complex array: from 9 numbers (real or complex) or 9 [re, im] pairs."""
    array = np.asarray(mode_shape)
    if array.shape == (assembly.N_COORDINATES, 2) and array.dtype.kind in "iuf":
        return array[:, 0].astype(np.float64) + 1j * array[:, 1].astype(np.float64)
    if array.shape == (assembly.N_COORDINATES,) and array.dtype.kind in "iufc":
        return array.astype(np.complex128)
    raise ValueError(f"a mode shape is {assembly.N_COORDINATES} numbers or {assembly.N_COORDINATES} [re, im] pairs, "
                     f"got shape {array.shape}")


def phase_normalized(mode_shape):
    """The shape turned so that its largest component is real and positive (length unchanged).

    Eigenvectors are defined up to a complex factor; this fixes the phase as
    :func:`pipeline.dynamics.modes.normalize_shape` does, but keeps the scale, so
    that a physical response (m/N, ...) keeps its meaning under a
    magnification.
    """
    shape = as_shape(mode_shape)
    largest = int(np.argmax(np.abs(shape)))
    if shape[largest] == 0:
        return shape
    turned = shape * (np.conj(shape[largest]) / abs(shape[largest]))
    turned[largest] = turned[largest].real
    return turned


def body_motion(points_m, body, center_m, mode_shape):
    """Displacement of points carried by a body under the generalized coordinates q: ``u + theta x (p - c)``.

    Parameters
    ----------
    points_m : (n, 3) array_like
        m, model frame.
    body : {"MIC", "stapes"}
        The MIC uses all six of its coordinates; the stapes y, alpha, gamma
        (x, z, beta locked at zero).
    center_m : (3,) array_like
        The body's centre of gravity, m, model frame.
    mode_shape : (9,) array_like
        q in the order of :data:`pipeline.dynamics.assembly.COORDINATES` (m, rad), real or
        complex (or 9 [re, im] pairs); linear in it.

    Returns
    -------
    (n, 3) float or complex
        m; complex only if ``mode_shape`` is.
    """
    shape = np.asarray(mode_shape)
    if shape.ndim == 2:
        shape = as_shape(shape)
    motion = assembly.body_selection(body) @ shape
    u, theta = motion[:3], motion[3:]
    arm = np.asarray(points_m, dtype=np.float64) - np.asarray(center_m, dtype=np.float64)
    return u + np.cross(theta, arm)


def drawn_displacements(bodies_geometry, model_input, mode_shape):
    """Displacement (mm) of every drawn vertex under the real, phase-normalized mode shape.

    Returns
    -------
    dict
        Body -> (n, 3) float, mm, model frame.
    """
    shape = phase_normalized(mode_shape).real
    moved = {}
    for body, (vertices_mm, _) in bodies_geometry.items():
        if body not in assembly.BODIES:
            raise ValueError(f"unknown body {body!r} in the drawing geometry; use {' or '.join(assembly.BODIES)}")
        center_m = model_input["bodies"][body]["center_of_mass"]
        moved[body] = 1e3 * body_motion(1e-3 * np.asarray(vertices_mm, dtype=np.float64), body, center_m, shape)
    return moved


def drawing_extent_mm(bodies_geometry, markers_mm):
    """Largest side of the bounding box of the drawn vertices, the markers and the origin, mm."""
    points = [np.asarray(v, dtype=np.float64) for v, _ in bodies_geometry.values()]
    points.append(np.zeros((1, 3)))
    if len(markers_mm):
        points.append(np.asarray(list(markers_mm.values()), dtype=np.float64))
    points = np.vstack(points)
    return float(np.ptp(points, axis=0).max()), points


def auto_magnification(displacements_mm, extent_mm, fraction=DISPLACEMENT_FRACTION):
    """Magnification that makes the largest drawn displacement ``fraction`` of the extent.

    Raises
    ------
    ValueError
        The shape moves no drawn point.
    """
    largest = max(np.linalg.norm(d, axis=1).max(initial=0.0) for d in displacements_mm.values())
    if not largest > 0:
        raise ValueError("the mode shape moves no drawn point: nothing to animate")
    return fraction * extent_mm / largest


# --- the animation ---------------------------------------------------------------------------


#: Opacity of a body that encloses another body's centre of gravity (an
#: inertia ellipsoid of the MIC swallows the stapes'), so the inner one shows.
ENCLOSING_OPACITY = 0.2


def winding_number(point, vertices, faces):
    """Generalized winding number of a closed mesh about a point: 1 inside, 0 outside.

    The sum of the triangles' signed solid angles over 4 pi (Van Oosterom and
    Strackee 1983); robust to the small defects a decimated mesh may have.
    """
    arms = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)] - np.asarray(point, dtype=np.float64)
    a, b, c = arms[:, 0], arms[:, 1], arms[:, 2]
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    numerator = np.einsum("ij,ij->i", a, np.cross(b, c))
    denominator = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb
                   + np.einsum("ij,ij->i", b, c) * la)
    return float(np.sum(2.0 * np.arctan2(numerator, denominator)) / (4.0 * np.pi))


def body_opacities(bodies_geometry, model_input, opacity=None):
    """Opacity per body: ``opacity`` if given, else 1, or :data:`ENCLOSING_OPACITY`
    for a body whose mesh encloses another body's centre of gravity."""
    if opacity is not None:
        return {body: float(opacity) for body in bodies_geometry}
    result = {}
    for body, (vertices, faces) in bodies_geometry.items():
        others = [1e3 * np.asarray(model_input["bodies"][other]["center_of_mass"], dtype=np.float64)
                  for other in bodies_geometry if other != body]
        encloses = any(abs(winding_number(c, vertices, faces)) > 0.5 for c in others)
        result[body] = ENCLOSING_OPACITY if encloses else 1.0
    return result


def _shading(vertices, faces, color, light, opacity=1.0):
    """Face colours (RGBA) lit from ``light`` (unit); two-sided, so a flipped face is lit too."""
    tri = vertices[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    normals /= np.where(lengths > 0, lengths, 1.0)[:, None]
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


def _palette_quantized(frames_rgb):
    """One shared 256-colour palette for all frames (no flicker), no dithering (reproducible)."""
    from PIL import Image

    # The extremes of the swing (frames 0 and half a period) hold every colour of the period.
    sample = np.vstack([frames_rgb[0], frames_rgb[len(frames_rgb) // 2]])
    palette = Image.fromarray(sample).quantize(colors=256, method=Image.Quantize.MEDIANCUT,
                                               dither=Image.Dither.NONE)
    return [Image.fromarray(frame).quantize(palette=palette, dither=Image.Dither.NONE) for frame in frames_rgb]


def render_mode_frames(bodies_geometry, model_input, mode_shape, title, magnification=None, frames=24,
                       opacity=None):
    """The frames of a mode animation as RGB arrays, and the magnification used.

    See :func:`mode_animation` for the parameters.

    Returns
    -------
    frames_rgb : list of (h, w, 3) uint8
    magnification : float
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    if frames < 2:
        raise ValueError(f"an animation needs at least 2 frames, got {frames}")
    bodies_geometry = drawable(bodies_geometry)
    markers_mm = {name: 1e3 * np.asarray(p, dtype=np.float64) for name, p in model_input["markers"].items()}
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

    with _default_style():
        figure = _new_figure(ANIMATION_SIZE_IN, ANIMATION_DPI)
        axes = figure.add_subplot(projection="3d", computed_zorder=False)
        axes.view_init(elev=VIEW_ELEVATION_DEG, azim=VIEW_AZIMUTH_DEG)
        # One collection for all bodies: mplot3d sorts faces by depth only within a
        # collection, so separate ones would paint the stapes over a malleus in front of it.
        names = list(bodies_geometry)
        reference = {body: np.asarray(bodies_geometry[body][0], dtype=np.float64) for body in names}
        offsets = np.cumsum([0] + [len(reference[body]) for body in names])
        faces = np.vstack([np.asarray(bodies_geometry[body][1]) + offset for body, offset in zip(names, offsets)])
        colors = np.vstack([
            _shading(reference[body], np.asarray(bodies_geometry[body][1]), BODY_COLORS.get(body, (0.8, 0.8, 0.8)),
                     light, opacities[body])
            for body in names
        ])
        vertices = np.vstack([reference[body] for body in names])
        motion = np.vstack([displacements[body] for body in names])
        collection = Poly3DCollection(vertices[faces], facecolors=colors, edgecolors="none", linewidths=0.0,
                                      antialiased=False)
        axes.add_collection3d(collection)
        _draw_scene(axes, markers_mm, extent)
        for k, limit in enumerate((axes.set_xlim, axes.set_ylim, axes.set_zlim)):
            limit(middle[k] - half, middle[k] + half)
        axes.set_box_aspect((1, 1, 1))
        axes.set_xlabel("x (mm)", fontsize=7, labelpad=-8)
        axes.set_ylabel("y (mm)", fontsize=7, labelpad=-8)
        axes.set_zlabel("z (mm)", fontsize=7, labelpad=-8)
        axes.tick_params(labelsize=6, pad=-3)
        axes.legend(loc="lower left", fontsize=6, frameon=False)
        figure.suptitle(f"{title}\ndisplacement x {short_number(magnification)}", fontsize=8)
        figure.subplots_adjust(left=0.0, right=1.0, bottom=0.02, top=0.88)
        # The phase in a corner tells where in the period a frame is; it also keeps
        # every frame distinct, for Pillow merges identical consecutive GIF frames
        # (cos takes the same value at k and frames - k, which meet for odd frames).
        clock = figure.text(0.98, 0.015, "", ha="right", va="bottom", fontsize=6, color="0.3")
        rendered = _blitted_frames(figure, axes, clock, frames, lambda k: _set_frame(
            collection, clock, vertices + magnification * math.cos(2.0 * math.pi * k / frames) * motion, faces,
            k, frames))
    return rendered, magnification


def _set_frame(collection, clock, moved_vertices, faces, k, frames):
    """Frame ``k``: the bodies at ``moved_vertices`` and the phase in the corner."""
    collection.set_verts(moved_vertices[faces])
    clock.set_text(f"phase {360.0 * k / frames:.{0 if frames <= 360 else 2}f} deg")


def _blitted_frames(figure, axes, clock, frames, set_frame):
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

    Returns
    -------
    list of (h, w, 3) uint8
    """
    from matplotlib.axis import Axis

    still = {id(axes.patch), *(id(spine) for spine in axes.spines.values()),
             *(id(title) for title in (axes.title, axes._left_title, axes._right_title))}
    moving = [artist for artist in axes.get_children()
              if id(artist) not in still and not isinstance(artist, Axis)]
    for artist in (*moving, clock):
        artist.set_animated(True)
    moving.sort(key=lambda artist: artist.get_zorder())  # stable: insertion order within a zorder
    canvas = figure.canvas
    set_frame(0)
    canvas.draw()
    background = canvas.copy_from_bbox(figure.bbox)
    renderer = canvas.get_renderer()
    rendered = []
    for k in range(frames):
        set_frame(k)
        canvas.restore_region(background)
        for artist in moving:
            if hasattr(artist, "do_3d_projection"):
                artist.do_3d_projection()
            artist.draw(renderer)
        clock.draw(renderer)
        rendered.append(np.asarray(renderer.buffer_rgba())[..., :3].copy())
    return rendered


def mode_animation(path, bodies_geometry, model_input, mode_shape, title, magnification=None, frames=24, fps=12,
                   opacity=None):
    """A GIF of the bodies moving through one period of a mode.

    Each body moves rigidly (see :func:`body_motion`) by the real part of the
    phase-normalized shape (:func:`phase_normalized`) times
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
    rendered, magnification = render_mode_frames(bodies_geometry, model_input, mode_shape, title,
                                                 magnification=magnification, frames=frames, opacity=opacity)
    images = _palette_quantized(rendered)
    buffer = io.BytesIO()
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(round(1000.0 / fps)), loop=0, optimize=False)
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
        magnification = mode_animation(path, bodies_geometry, model_input, mode["shape"],
                                       mode_title(index, mode), **options)
        written.append({"path": path, "mode": index, "magnification": magnification})
    return written
