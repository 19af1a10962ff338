"""Inertia-equivalent ellipsoids: drawing geometry for a specimen without bone meshes.

Units
-----
* Mode shapes and responses are SI, in the order of
  :data:`pipeline.dynamics.assembly.COORDINATES` (m for translations, rad for rotations).
* Model input (bodies, markers) is SI: m, kg, kg*m^2, model frame.
* Drawing geometry (``bodies_geometry``) is in **mm**, model frame:
  ``{"MIC": (vertices_mm, faces), "stapes": (vertices_mm, faces)}``.
"""

import numpy as np

from ..core import rigidbody
from ..dynamics import assembly
from ..core import units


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
            f"{rigidbody.describe_failure(check) or 'principal moments ' + str(check['principal_moments'])}"
        )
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
    ring = np.stack(
        [
            np.outer(np.sin(polar), np.cos(azimuth)).ravel(),
            np.outer(np.sin(polar), np.sin(azimuth)).ravel(),
            np.repeat(np.cos(polar), n_long),
        ],
        axis=1,
    )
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
        center_mm = units.m_to_mm(np.asarray(record["center_of_mass"], dtype=np.float64))
        geometry[body] = ellipsoid_mesh(center_mm, units.m_to_mm(semi_axes_m), axes, n=n)
    return geometry
