"""Mode shapes as rigid motions of the drawn bodies: displacements and the magnification.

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
:func:`pipeline.dynamics.modes.phase_normalized`); its real part is then animated as
``magnification * cos(2 pi k / frames)`` times the displacement, one period.
"""

import numpy as np

from ..dynamics import assembly
from ..core import units
from ..dynamics.modes import phase_normalized

#: Largest drawn point displacement as a fraction of the drawing's extent when
#: the magnification is chosen automatically.
DISPLACEMENT_FRACTION = 0.15


def as_shape(mode_shape):
    """A mode shape as a (9,) complex array: from 9 numbers (real or complex) or 9 [re, im] pairs."""
    array = np.asarray(mode_shape)
    if array.shape == (assembly.N_COORDINATES, 2) and array.dtype.kind in "iuf":
        return array[:, 0].astype(np.float64) + 1j * array[:, 1].astype(np.float64)
    if array.shape == (assembly.N_COORDINATES,) and array.dtype.kind in "iufc":
        return array.astype(np.complex128)
    raise ValueError(
        f"a mode shape is {assembly.N_COORDINATES} numbers or {assembly.N_COORDINATES} [re, im] pairs, "
        f"got shape {array.shape}"
    )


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
    shape = phase_normalized(as_shape(mode_shape)).real
    moved = {}
    for body, (vertices_mm, _) in bodies_geometry.items():
        if body not in assembly.BODIES:
            raise ValueError(f"unknown body {body!r} in the drawing geometry; use {' or '.join(assembly.BODIES)}")
        center_m = model_input["bodies"][body]["center_of_mass"]
        vertices_m = units.mm_to_m(np.asarray(vertices_mm, dtype=np.float64))
        moved[body] = units.m_to_mm(body_motion(vertices_m, body, center_m, shape))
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
