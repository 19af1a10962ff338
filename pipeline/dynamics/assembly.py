"""Assembly of the linear 9-DOF middle-ear model  M q'' + D q' + K q = h sin(2 pi f t).

Two rigid bodies move in the model frame (docs/design.md, seed section 4.1): the
malleus-incus complex (MIC) with all six degrees of freedom and the stapes
with three. The generalized coordinates (seed eq. 4.1) are the translation
and the small Kardan angles x-y-z of the MIC's centre of gravity, then the
translation y and the rotations alpha (about x) and gamma (about z) of the
stapes' centre of gravity; the stapes' x, z translation and beta are locked.
Small Kardan angles are, to first order, the components of the rotation
vector theta = (alpha, beta, gamma), which is all the linear model needs.

A point P carried by a body with centre of gravity c moves by
``u + theta x (P - c)``. Each force element (ligament, muscle, joint,
tympanic membrane; seed Table 4.4) joins body A to body B at a point P where
its two frames coincide in the reference state, and sees the relative motion
``e = [dr; dphi] = G q`` with ``G = J_B(P) - J_A(P)`` (ground: J = 0). Its
force and moment on B are ``-(K_e e + C_e de/dt)`` (seed eq. 4.3, or eq. 4.4
with K_e, C_e diagonal), on A the opposite; by virtual work the generalized
forces are ``-G^T (K_e e + C_e de/dt)``, so that

    K = sum G^T K_e G,    D = sum G^T C_e G,

and the excitation ``a d sin(2 pi f t)`` at a marker of one body gives
``h = G_exc^T [a d; 0]`` (h carries the amplitude a, so it multiplies the
dimensionless sin(2 pi f t)). M holds ``m I_3`` and the inertia tensor about
the centre of gravity for the MIC, and m (y) with the rows and columns alpha,
gamma of the inertia tensor for the stapes. An element matrix is used as
given, never symmetrized: the annular ligament of seed Table 4.6 is not
symmetric, and then neither is K.

Everything is SI: m, rad, kg, kg*m^2, N/m, N*s/m, N*m/rad, N (docs/design.md).
The input is the "Model input" JSON of docs/design.md; :func:`assemble` checks it
and raises a one-line ``ValueError`` that names the body, marker or element at
fault (the stage that read the file names the file: ``errors.blame``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import copy

import numpy as np

from ..core import rigidbody
from ..anatomy import landmarks
from . import excitation as excitations
from .input_rules import BODIES, MAX_MAGNITUDE  # noqa: F401 (assembly's names too)
from .input_rules import finite_array as _finite_array, name as _name, require_keys as _require_keys
from .input_rules import shape_text as _shape_text

if TYPE_CHECKING:
    import numpy.typing as npt

#: Generalized coordinates q, in order (seed eq. 4.1).
COORDINATES = (
    "x_MIC",
    "y_MIC",
    "z_MIC",
    "alpha_MIC",
    "beta_MIC",
    "gamma_MIC",
    "y_stapes",
    "alpha_stapes",
    "gamma_stapes",
)
#: Units of the coordinates, in the order of :data:`COORDINATES`.
COORDINATE_UNITS = ("m", "m", "m", "rad", "rad", "rad", "m", "rad", "rad")
N_COORDINATES = len(COORDINATES)

GROUND = "ground"
#: The moving bodies (:data:`pipeline.dynamics.input_rules.BODIES`); an element joins two of these or one and ``ground``.
#: Component order of every 6-vector and 6x6 element matrix.
COMPONENTS = ("x", "y", "z", "alpha", "beta", "gamma")

#: Column of q carrying each component (x, y, z, alpha, beta, gamma) of a
#: body's motion [u; theta] at its centre of gravity; None where it is locked.
BODY_COLUMNS = {
    "MIC": (0, 1, 2, 3, 4, 5),
    "stapes": (None, 6, None, 7, None, 8),
}

#: The keys the model input must have; any other top-level key is kept as provenance.
INPUT_KEYS = ("bodies", "markers", "elements", "excitation")
BODY_KEYS = ("mass", "center_of_mass", "inertia")
ELEMENT_KEYS = ("name", "marker", "body_a", "body_b", "stiffness", "damping")

#: Smallest eigenvalue of the diagonally scaled mass matrix D^-1/2 M D^-1/2
#: (whose diagonal is 1) below which M counts as singular; scaling removes the
#: 1e6 between kg and kg*m^2 of an ossicle, so what remains is the shape.
MASS_EIGENVALUE_FLOOR = 1e-9

#: Units of the model's matrices, by block "row-column": rows are generalized
#: forces (N for a translation coordinate, N*m for a rotation), columns the
#: coordinates (m or rad) or their rates.
UNITS = {
    "coordinates": dict(zip(COORDINATES, COORDINATE_UNITS)),
    "M": {
        "translation-translation": "kg",
        "translation-rotation": "kg*m",
        "rotation-translation": "kg*m",
        "rotation-rotation": "kg*m^2",
    },
    "D": {
        "translation-translation": "N*s/m",
        "translation-rotation": "N*s/rad",
        "rotation-translation": "N*s",
        "rotation-rotation": "N*m*s/rad",
    },
    "K": {
        "translation-translation": "N/m",
        "translation-rotation": "N/rad",
        "rotation-translation": "N",
        "rotation-rotation": "N*m/rad",
    },
    "h": {"translation": "N", "rotation": "N*m"},
    "blocks": "row-column; translation = x_MIC, y_MIC, z_MIC, y_stapes; rotation = alpha_MIC, beta_MIC, "
    "gamma_MIC, alpha_stapes, gamma_stapes",
    "equation": "M q'' + D q' + K q = h sin(2*pi*frequency_Hz*t); h includes the amplitude, sin(...) is dimensionless",
}


def skew(vector: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The matrix [v]x with ``[v]x w = v x w``.

    Parameters
    ----------
    vector : (3,) array_like
    """
    x, y, z = np.asarray(vector, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def body_selection(body: str) -> npt.NDArray[np.float64]:
    """(6, 9) matrix S with ``[u; theta] = S q`` for a body at its centre of gravity.

    Parameters
    ----------
    body : {"ground", "MIC", "stapes"}

    Returns
    -------
    (6, 9) float
        Rows x, y, z (m), alpha, beta, gamma (rad); a locked component
        (stapes x, z, beta) and the ground give a row of zeros.
    """
    selection = np.zeros((6, N_COORDINATES))
    if body == GROUND:
        return selection
    if body not in BODY_COLUMNS:
        raise ValueError(f"unknown body {body!r}; use one of {(GROUND,) + BODIES}")
    for component, column in enumerate(BODY_COLUMNS[body]):
        if column is not None:
            selection[component, column] = 1.0
    return selection


def body_point_jacobian(body: str, center_m: npt.ArrayLike | None, point_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Jacobian of a point carried by a body: q -> [displacement of the point; rotation of the body].

    Parameters
    ----------
    body : {"ground", "MIC", "stapes"}
    center_m : (3,) array_like or None
        Centre of gravity of the body, m, model frame (ignored for ground).
    point_m : (3,) array_like
        The point P, m, model frame.

    Returns
    -------
    (6, 9) float
        ``J`` with ``J q = [u + theta x (P - c); theta]`` (m; rad) in the
        model frame; non-zero only in the body's own columns; zero for ground.
    """
    selection = body_selection(body)
    if body == GROUND:
        return selection
    arm = np.asarray(point_m, dtype=np.float64) - np.asarray(center_m, dtype=np.float64)
    # theta x (P - c) = -(P - c) x theta = -[P - c]x theta.
    carry = np.eye(6)
    carry[:3, 3:] = -skew(arm)
    return carry @ selection


def element_jacobian(element: dict, bodies: dict, markers: dict) -> npt.NDArray[np.float64]:
    """G (6, 9) with ``e = [dr; dphi] = G q``: motion of body B relative to body A at the element's point.

    Parameters
    ----------
    element : dict
        ``marker`` (a key of ``markers``), ``body_a``, ``body_b`` (each
        "ground", "MIC" or "stapes").
    bodies : dict
        Body name -> dict with ``center_of_mass`` (3,), m.
    markers : dict
        Marker name -> (3,) position, m, model frame.

    Returns
    -------
    (6, 9) float
        ``J_B(P) - J_A(P)`` (docs/design.md, Linearization); rows x, y, z (m),
        alpha, beta, gamma (rad).
    """
    point = markers[element["marker"]]

    def jacobian(body: str):
        center = None if body == GROUND else bodies[body]["center_of_mass"]
        return body_point_jacobian(body, center, point)

    return jacobian(element["body_b"]) - jacobian(element["body_a"])


def element_matrix(value: npt.ArrayLike, what: str) -> npt.NDArray[np.float64]:
    """The 6x6 stiffness or damping matrix of a force element, as given.

    Parameters
    ----------
    value : (6,) or (6, 6) array_like
        Six numbers: the diagonal of seed eq. 4.4; a 6x6: the matrix of
        eq. 4.3 (row = force/moment component, column = component of the
        relative motion). Order x, y, z, alpha, beta, gamma. Units N/m,
        N/rad, N, N*m/rad by block for a stiffness, times s for a damping.
    what : str
        Names the value in error messages, e.g. ``"element 'lig_annulare' stiffness"``.

    Returns
    -------
    (6, 6) float
        Never symmetrized: a non-symmetric element (the annular ligament of
        Table 4.6) stays so.

    Raises
    ------
    ValueError
        Not numbers, not finite, or neither 6 nor 6x6.
    """
    matrix = _finite_array(value, what)
    if matrix.shape == (6,):
        return np.diag(matrix)
    if matrix.shape == (6, 6):
        return matrix.copy()
    raise ValueError(
        f"{what} must be 6 numbers (x, y, z, alpha, beta, gamma) or a 6x6 matrix, got shape {_shape_text(matrix.shape)}"
    )


def mass_matrix(bodies: dict) -> npt.NDArray[np.float64]:
    """M (9, 9) of the MIC and the stapes.

    Parameters
    ----------
    bodies : dict
        ``"MIC"`` and ``"stapes"`` -> dict with ``mass`` (kg) and ``inertia``
        ((3, 3), kg*m^2, about the centre of gravity, model axes).

    Returns
    -------
    (9, 9) float
        MIC: ``m I_3`` (kg) and its inertia tensor (kg*m^2); stapes: m for y
        and the inertia rows and columns alpha, gamma (I_xx, I_xz; I_zx,
        I_zz). No translation-rotation coupling, since each body's motion is
        taken at its centre of gravity.
    """
    mass = np.zeros((N_COORDINATES, N_COORDINATES))
    for body in BODIES:
        own = np.zeros((6, 6))
        own[:3, :3] = float(bodies[body]["mass"]) * np.eye(3)
        own[3:, 3:] = np.asarray(bodies[body]["inertia"], dtype=np.float64)
        # Kinetic energy 1/2 v^T own v with v = S q': the locked components drop out.
        selection = body_selection(body)
        mass += selection.T @ own @ selection
    return mass


def check_mass_matrix(mass: npt.ArrayLike) -> None:
    """Raise a ``ValueError`` unless M is symmetric positive definite.

    Parameters
    ----------
    mass : (9, 9) array_like
        kg, kg*m^2 by block.
    """
    mass = np.asarray(mass, dtype=np.float64)
    diagonal = np.diag(mass)
    empty = [name for name, value in zip(COORDINATES, diagonal) if not value > 0]
    if empty:
        raise ValueError(f"mass matrix is singular: no inertia on coordinate(s) {', '.join(empty)}")
    if not np.allclose(mass, mass.T, rtol=0.0, atol=1e-12 * np.abs(mass).max()):
        raise ValueError("mass matrix is not symmetric")
    scale = 1.0 / np.sqrt(diagonal)
    lowest = np.linalg.eigvalsh(mass * np.outer(scale, scale)).min()
    if not lowest > MASS_EIGENVALUE_FLOOR:
        raise ValueError(
            f"mass matrix is singular or not positive definite (smallest eigenvalue of "
            f"the diagonally scaled matrix {lowest:.3g}, needs > {MASS_EIGENVALUE_FLOOR:g})"
        )


def assemble(model_input: dict) -> dict:
    """M, D, K and h of the linear model from the "Model input" JSON of docs/design.md.

    Parameters
    ----------
    model_input : dict
        ``bodies`` (``MIC`` and ``stapes``, each ``mass`` kg,
        ``center_of_mass`` [m, m, m], ``inertia`` [[kg*m^2]] about the centre
        of gravity in model axes), ``markers`` (name -> [m, m, m]),
        ``elements`` (list of ``name``, ``marker``, ``body_a``, ``body_b``,
        ``stiffness`` and ``damping``, each 6 numbers or 6x6; see
        :func:`element_matrix`), ``excitation`` (``marker``, ``body``,
        ``direction`` [3], ``amplitude`` N, ``frequency`` Hz; checked and
        normalized by :func:`pipeline.dynamics.excitation.normalized`: only
        the direction's sense counts, the force is ``amplitude``). Other keys
        are allowed; those of ``excitation`` are kept in the result's
        excitation (e.g. ``source``, ``amplitude_source``).

    Returns
    -------
    dict
        ``coordinates`` (list of the 9 names), ``M``, ``D``, ``K`` ((9, 9)
        float), ``h`` ((9,) float, includes the amplitude), ``units`` (see
        :data:`UNITS`), ``excitation`` (``marker``, ``body``, ``direction``
        (unit), ``amplitude_N``, ``frequency_Hz`` and the extra keys given).

    Raises
    ------
    ValueError
        One line naming the body, marker or element at fault: missing keys or
        bodies, unknown bodies or markers, element matrices of the wrong
        shape, numbers that are not finite, a mass <= 0, an inertia tensor
        that fails the rigid-body test, a singular mass matrix, a zero
        excitation direction.
    """
    bodies, markers, elements, excitation = _validated(model_input)
    mass = mass_matrix(bodies)
    check_mass_matrix(mass)
    stiffness = np.zeros((N_COORDINATES, N_COORDINATES))
    damping = np.zeros((N_COORDINATES, N_COORDINATES))
    for element in elements:
        jacobian = element_jacobian(element, bodies, markers)
        stiffness += jacobian.T @ element["stiffness"] @ jacobian
        damping += jacobian.T @ element["damping"] @ jacobian
    # The excitation acts on its body relative to ground: G_exc = J_body(P).
    carried = body_point_jacobian(
        excitation["body"], bodies[excitation["body"]]["center_of_mass"], markers[excitation["marker"]]
    )
    load = np.concatenate([excitation["amplitude_N"] * np.asarray(excitation["direction"]), np.zeros(3)])
    return {
        "coordinates": list(COORDINATES),
        "M": mass,
        "D": damping,
        "K": stiffness,
        "h": carried.T @ load,
        "units": copy.deepcopy(UNITS),
        "excitation": excitation,
    }


def model_document(model_input: dict, result: dict) -> dict:
    """The JSON-able model output (plain lists and numbers).

    Parameters
    ----------
    model_input : dict
        What :func:`assemble` was given (for the element list and provenance).
    result : dict
        What :func:`assemble` returned.

    Returns
    -------
    dict
        ``coordinates`` (9 names), ``M``, ``D``, ``K`` (9x9 lists), ``h``
        (9), ``units`` (:data:`UNITS`), ``excitation`` (``marker``, ``body``,
        ``direction``, ``amplitude_N``, ``frequency_Hz`` and any extra keys
        the input gave), ``elements`` (each element's ``name``, ``marker``,
        ``body_a``, ``body_b`` and extra keys, without its matrices, which
        went into K and D), ``provenance`` (the input's top-level keys other
        than bodies, markers, elements, excitation, as given).
    """
    elements = [
        {key: value for key, value in element.items() if key not in ("stiffness", "damping")}
        for element in model_input["elements"]
    ]
    return {
        "coordinates": list(result["coordinates"]),
        "M": np.asarray(result["M"], dtype=float).tolist(),
        "D": np.asarray(result["D"], dtype=float).tolist(),
        "K": np.asarray(result["K"], dtype=float).tolist(),
        "h": np.asarray(result["h"], dtype=float).tolist(),
        "units": result["units"],
        "excitation": dict(result["excitation"]),
        "elements": elements,
        "provenance": {key: value for key, value in model_input.items() if key not in INPUT_KEYS},
    }


def lever_ratio(
    markers: dict, axis_from: str = "KH5", axis_to: str = "KA1", umbo: str = "KH7", incus_tip: str = "KAS"
) -> dict:
    """Lever ratio L1/L2 of the MIC's hinge motion (seed section 4.2, fig. 4.6).

    Parameters
    ----------
    markers : dict
        Marker name -> (3,) position, m (any one length unit works; the
        distances come out in it).
    axis_from, axis_to : str
        Two points of the rotation axis (seed: the line KH5-KA1).
    umbo, incus_tip : str
        The points whose distances from the axis are L1 and L2.

    Returns
    -------
    dict
        ``L1_m`` (distance of the umbo from the line through the two axis
        points), ``L2_m`` (of the incus tip), ``ratio`` (L1 / L2; seed 2.045,
        typically 2.1).
    """
    points = {}
    for name in (axis_from, axis_to, umbo, incus_tip):
        if name not in markers:
            raise ValueError(f"lever ratio needs marker {name!r}, which the markers lack")
        points[name] = _finite_array(markers[name], f"marker {name!r}", shape=(3,))
    axis = points[axis_to] - points[axis_from]
    length = np.linalg.norm(axis)
    if not length > 0:
        raise ValueError(f"markers {axis_from!r} and {axis_to!r} coincide: they define no axis")
    arm_umbo, arm_tip = landmarks.lever_arms(points, axis_from, axis_to, umbo, incus_tip)
    if not arm_tip > 1e-12 * length:
        raise ValueError(f"incus tip {incus_tip!r} lies on the axis {axis_from}-{axis_to}: no lever ratio")
    return {"L1_m": arm_umbo, "L2_m": arm_tip, "ratio": arm_umbo / arm_tip}


# --- validation of the model input -------------------------------------------------------


def _validated(model_input: object):
    """Checked and converted bodies, markers, elements and excitation of the model input."""
    if not isinstance(model_input, dict):
        raise ValueError(f"model input must be a JSON object, got {type(model_input).__name__}")
    _require_keys(model_input, INPUT_KEYS, "model input")
    bodies = _validated_bodies(model_input["bodies"])
    markers = _validated_markers(model_input["markers"])
    elements = _validated_elements(model_input["elements"], markers)
    excitation = excitations.normalized(model_input["excitation"], markers)
    return bodies, markers, elements, excitation


#: Masses a body of the chain can have, kg: a microgram to 10 g, a thousand times beyond a rodent's and a human's
#: ossicles either way; 1e-300 kg once made MuJoCo's check divide by zero (issue 21).
MASS_RANGE_KG = (1e-9, 1e-2)


def _validated_bodies(given: object):
    if not isinstance(given, dict):
        raise ValueError("bodies must be an object: body name -> mass, center_of_mass, inertia")
    for name in BODIES:
        if name not in given:
            raise ValueError(f"bodies: missing body {name!r} (the model needs {' and '.join(BODIES)})")
    for name in given:
        if name not in BODIES:
            # An extra body would be silently dropped from M; refuse it instead.
            raise ValueError(f"bodies: unknown body {name!r}; the model has {' and '.join(BODIES)}")
    bodies = {}
    for name in BODIES:
        body = given[name]
        what = f"body {name!r}"
        if not isinstance(body, dict):
            raise ValueError(f"{what} must be an object with {', '.join(BODY_KEYS)}")
        _require_keys(body, BODY_KEYS, what)
        mass = _finite_array(body["mass"], f"{what} mass", shape=())
        if not MASS_RANGE_KG[0] <= mass <= MASS_RANGE_KG[1]:
            raise ValueError(
                f"{what} mass must lie within {MASS_RANGE_KG[0]:g} to {MASS_RANGE_KG[1]:g} kg "
                f"(an ossicle weighs milligrams; docs/errors.md, Limits), got {float(mass):g} kg"
            )
        center = _finite_array(body["center_of_mass"], f"{what} center_of_mass", shape=(3,))
        inertia = _finite_array(body["inertia"], f"{what} inertia", shape=(3, 3))
        rigidbody.require_valid(inertia, mass=float(mass), what=f"{what} inertia tensor")
        # It passed the symmetry test, so this only removes rounding and keeps M exactly symmetric.
        bodies[name] = {"mass": float(mass), "center_of_mass": center, "inertia": 0.5 * (inertia + inertia.T)}
    return bodies


def _validated_markers(given: object):
    if not isinstance(given, dict):
        raise ValueError("markers must be an object: marker name -> [x, y, z] in m")
    return {name: _finite_array(point, f"marker {name!r}", shape=(3,)) for name, point in given.items()}


def _validated_elements(given: object, markers: dict):
    if not isinstance(given, list):
        raise ValueError("elements must be a list of force elements")
    elements, names = [], set()
    for index, element in enumerate(given):
        if not isinstance(element, dict):
            raise ValueError(f"element {index} must be an object with {', '.join(ELEMENT_KEYS)}")
        label = f"element {element['name']!r}" if isinstance(element.get("name"), str) else f"element {index}"
        _require_keys(element, ELEMENT_KEYS, label)
        for key in ("name", "marker", "body_a", "body_b"):
            _name(element[key], f"{label} {key}")
        if element["name"] in names:
            raise ValueError(f"two elements are named {element['name']!r}; names must differ")
        names.add(element["name"])
        for end in ("body_a", "body_b"):
            if element[end] not in (GROUND,) + BODIES:
                raise ValueError(
                    f"{label}: unknown body {element[end]!r} as {end}; use {GROUND}, {' or '.join(BODIES)}"
                )
        if element["body_a"] == element["body_b"]:
            raise ValueError(f"{label} joins {element['body_a']!r} to itself")
        if element["marker"] not in markers:
            raise ValueError(f"{label}: unknown marker {element['marker']!r}")
        elements.append(
            {
                "name": element["name"],
                "marker": element["marker"],
                "body_a": element["body_a"],
                "body_b": element["body_b"],
                "stiffness": element_matrix(element["stiffness"], f"{label} stiffness"),
                "damping": element_matrix(element["damping"], f"{label} damping"),
            }
        )
    return elements
