"""MJCF (MuJoCo) of the linear 9-DOF model, and MuJoCo's own view of it.

The MJCF (:func:`mjcf_text`): bodies MIC and stapes, each with its body frame
at its centre of mass and axes parallel to the model frame, and an explicit
``<inertial>`` (mass, centre of mass, full inertia tensor of the model input,
which for a specimen with meshes is stage 05's); the compiler is told
``inertiafromgeom="false"``, so MuJoCo never computes an inertia from a mesh
(its default mesh inertia was measured 60 % off on a torus: docs/design.md).
The nine generalized coordinates are the joints: slides x, y, z and hinges
alpha, beta, gamma through the MIC's centre of mass along the model axes;
slide y and hinges alpha, gamma of the stapes. At the rest pose qpos = 0 the
joint velocities are exactly q'; the hinge sequence composes Kardan angles
x-y-z, which agree with the model's small angles to first order, so MuJoCo's
linearization at rest has the model's coordinates. Geoms are the repaired
bones of stage 03 in the model frame or, without meshes, inertia-equivalent
ellipsoids; they are visual only (contacts disabled, no inertia).

Force elements are fixed tendons (:func:`element_tendons`). An element sees
``e = G q`` (:func:`pipeline.dynamics.assembly.element_jacobian`) and gives ``G^T K_e G``
to K. A diagonal element (seed eq. 4.4) becomes one tendon per component r,
of length ``G[r] . q`` (the component of the relative motion at the
element's marker, m or rad) with the stiffness and damping of that
component: exactly eq. 4.4. A 6x6 element (eq. 4.3) has its symmetric part
written exactly as a sum of rank-one terms (eigenvectors of the diagonally
scaled matrix), one tendon each; MuJoCo accepts a negative tendon stiffness,
so this holds for a non-passive element too. The antisymmetric
(circulatory) part of an element matrix has no passive MuJoCo element (the
force of a tendon or actuator acts along the gradient of its own length, so
every MJCF spring is symmetric in joint space): the file carries it as
custom numeric fields, which :mod:`pipeline.dynamics.mujoco_callback` applies
through MuJoCo's passive-force callback, and :func:`approximation` measures
what leaving it out (no callback) changes in the pipeline's own
eigenanalysis and forced response. The excitation is an actuator (``ctrl``
newtons at the excitation marker along its direction); the outputs are
``framepos`` and ``framelinvel`` sensors (world frame = model frame).
Mesh assets are declared ``inertia="exact"``: with geometry inertia on,
MuJoCo's default (legacy) mesh inertia gave the openear-alpha stapes
4.39 mm^3 against its 2.31 mm^3.

:func:`mujoco_check` loads a written file with the real ``mujoco`` package
and compares its bodies, its mass matrix and its own linearization
(``mjd_transitionFD``, without and with the callback) with the pipeline's
model: undamped frequencies and the frequency response.

Everything is SI (docs/design.md).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import math

import numpy as np

from . import assembly, mujoco_callback
from . import excitation as excitations
from .modes import state_matrix, undamped_modes
from .response import DEFAULT_OUTPUTS, frequency_grid, frequency_response, harmonic_response, output_rows
from ..anatomy import frame
from ..mesh import massprops
from ..core import units

if TYPE_CHECKING:
    import os
    from collections.abc import Sequence

    import mujoco
    import numpy.typing as npt

#: The joints of the MJCF, in the order of :data:`pipeline.dynamics.assembly.COORDINATES`:
#: (name, body, MuJoCo joint type, axis in the model frame).
JOINTS = tuple(
    (
        name,
        name.split("_", 1)[1],
        "slide" if name[0] in "xyz" else "hinge",
        {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1), "alpha": (1, 0, 0), "beta": (0, 1, 0), "gamma": (0, 0, 1)}[
            name.split("_", 1)[0]
        ],
    )
    for name in assembly.COORDINATES
)

#: Which body of the model each bone mesh belongs to.
BODY_OF_BONE = {"malleus": "MIC", "incus": "MIC", "mic": "MIC", "stapes": "stapes"}

#: Outputs of the state space and sensors of the MJCF: name -> (body, marker, component).
OUTPUTS = DEFAULT_OUTPUTS

#: The fastest pole times the MJCF timestep is at most this (the timestep is
#: rounded down to a power of ten): the semi-implicit Euler map then moves a
#: pole by at most about this fraction (the exact shift is computed).
TIMESTEP_POLE_PRODUCT = 0.01

#: A rank-one term of a 6x6 element below this fraction of the largest is rounding.
TERM_RTOL = 1e-13

#: Bound of the MuJoCo checks: bodies and mass matrix (relative), the model's
#: continuous-time matrices recovered from MuJoCo's transition matrix.
INERTIA_RTOL = 1e-9
LINEARIZATION_RTOL = 1e-7

#: The band and grid of the forced-response comparisons (Hz, log-spaced points), and the bound of MuJoCo's
#: frequency response with the circulatory callback against the model's (relative, at every frequency).
FRF_BAND_HZ = (100.0, 10_000.0)
FRF_POINTS = 2000
FRF_RTOL = 1e-6

BONE_RGBA = "0.89 0.85 0.76 1"


# --- numbers as text ------------------------------------------------------------------------


def _num(value: float):
    """A float as the shortest text that reads back to the same double (an integral value without ``.0``)."""
    value = float(value)
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def _nums(values: npt.ArrayLike):
    return " ".join(_num(v) for v in np.ravel(values))


# --- force elements as tendons ------------------------------------------------------------


def split_symmetric(matrix: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """``(S, A)`` with ``matrix = S + A``, S symmetric and A antisymmetric."""
    matrix = np.asarray(matrix, dtype=np.float64)
    return 0.5 * (matrix + matrix.T), 0.5 * (matrix - matrix.T)


def rank_one_terms(
    symmetric: npt.ArrayLike, rtol: float = TERM_RTOL
) -> list[tuple[int, npt.NDArray[np.float64], float]]:
    """A symmetric matrix as a sum of rank-one terms ``sum_k value_k w_k w_k^T``.

    Parameters
    ----------
    symmetric : (n, n) array_like
        Symmetric; may mix units (an element matrix: N/m, N/rad, N, N*m/rad).
    rtol : float
        Terms below ``rtol`` times the largest (of the diagonally scaled
        matrix) are rounding and left out.

    Returns
    -------
    list of (int, (n,) float, float)
        ``(pivot, w, value)``: w has ``w[pivot] = 1`` (its largest component in
        the scaled matrix), value carries the pivot component's units. A
        diagonal matrix gives its non-zero diagonal entries, each with a unit
        vector: no arithmetic at all. Otherwise the eigenvectors u of the
        diagonally scaled matrix ``S^-1 A S^-1`` (S = sqrt |diag A|, which
        makes the eigendecomposition independent of the units) give
        ``w = S u / (S u)[pivot]`` and ``value = lambda (S u)[pivot]^2``.
        Negative values (a non-passive matrix) are kept.
    """
    matrix = np.asarray(symmetric, dtype=np.float64)
    n = matrix.shape[0]
    if not np.any(matrix - np.diag(np.diag(matrix))):
        return [(k, np.eye(n)[k], float(matrix[k, k])) for k in range(n) if matrix[k, k] != 0.0]
    diagonal = np.abs(np.diag(matrix))
    scale = np.sqrt(np.where(diagonal > 0, diagonal, 1.0))
    values, vectors = np.linalg.eigh(matrix / np.outer(scale, scale))
    largest = np.abs(values).max()
    terms = []
    for value, vector in zip(values[::-1], vectors.T[::-1]):
        if not abs(value) > rtol * largest:
            continue
        pivot = int(np.argmax(np.abs(vector)))
        full = scale * vector
        terms.append((pivot, full / full[pivot], float(value * full[pivot] ** 2)))
    return terms


def element_tendons(model_input: dict) -> tuple[list[dict], list[dict]]:
    """The force elements as fixed tendons in the joint coordinates.

    Parameters
    ----------
    model_input : dict
        The model input of docs/design.md (bodies, markers, elements).

    Returns
    -------
    tendons : list of dict
        ``name``, ``element``, ``coefficients`` ((9,) float: the tendon's
        length is ``coefficients . q``), ``stiffness`` and ``damping`` (the
        tendon's, in the units of the pivot component: N/m or N*m/rad and
        N*s/m or N*m*s/rad), ``component`` (the element component the length
        is, with the others' weights for a rank-one term of a 6x6 matrix),
        ``unit`` (of the length: m or rad).
    left_out : list of dict
        Per element and matrix: ``element``, ``matrix`` ("stiffness" or
        "damping"), ``antisymmetric_max`` (largest |entry| of the
        antisymmetric part, which no tendon carries), ``max`` (largest
        |entry| of the matrix).
    """
    bodies, markers = _geometry(model_input)
    tendons, left_out = [], []
    for element in model_input["elements"]:
        name = element["name"]
        jacobian = assembly.element_jacobian(element, bodies, markers)
        terms = {}
        for kind in ("stiffness", "damping"):
            matrix = assembly.element_matrix(element[kind], f"element {name!r} {kind}")
            symmetric, skew = split_symmetric(matrix)
            if np.any(skew):
                left_out.append(
                    {
                        "element": name,
                        "matrix": kind,
                        "antisymmetric_max": float(np.abs(skew).max()),
                        "max": float(np.abs(matrix).max()),
                    }
                )
            terms[kind] = rank_one_terms(symmetric)
        diagonal = {kind: all(not np.any(w - np.eye(6)[p]) for p, w, _ in terms[kind]) for kind in terms}
        merged = diagonal["stiffness"] and diagonal["damping"]
        if merged:
            pivots = sorted({p for kind in terms for p, _, _ in terms[kind]})
            rows = [
                (
                    assembly.COMPONENTS[p],
                    np.eye(6)[p],
                    next((v for q, _, v in terms["stiffness"] if q == p), 0.0),
                    next((v for q, _, v in terms["damping"] if q == p), 0.0),
                    p,
                )
                for p in pivots
            ]
        else:
            rows = []
            for kind in ("stiffness", "damping"):
                for k, (p, w, value) in enumerate(terms[kind], 1):
                    label = f"{kind}_{assembly.COMPONENTS[p]}" if diagonal[kind] else f"{kind}_term{k}"
                    rows.append(
                        (label, w, value if kind == "stiffness" else 0.0, value if kind == "damping" else 0.0, p)
                    )
        for label, weights, stiffness, damping, pivot in rows:
            coefficients = weights @ jacobian
            coefficients[np.abs(coefficients) == 0.0] = 0.0  # no negative zeros in the file
            if not np.any(coefficients):
                continue  # a locked component (the stapes' x, z, beta at its own centre): no motion, no force
            tendons.append(
                {
                    "name": f"{name}_{label}",
                    "element": name,
                    "coefficients": coefficients,
                    "stiffness": float(stiffness),
                    "damping": float(damping),
                    "component": _component_text(weights, pivot),
                    "unit": "m" if pivot < 3 else "rad",
                }
            )
    return tendons, left_out


def _component_text(weights: npt.ArrayLike, pivot: int):
    """``"y"`` for a unit vector, else ``"y + 0.12 alpha - ..."`` (weights in SI, mixed units)."""
    text = assembly.COMPONENTS[pivot]
    for k, w in enumerate(weights):
        if k != pivot and w != 0.0:
            text += f" {'+' if w > 0 else '-'} {abs(w):.6g} {assembly.COMPONENTS[k]}"
    return text


def tendon_matrices(tendons: Sequence[dict]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """K and D (9, 9) that the tendons give: ``sum k c c^T`` and ``sum b c c^T``."""
    stiffness = np.zeros((assembly.N_COORDINATES, assembly.N_COORDINATES))
    damping = np.zeros_like(stiffness)
    for tendon in tendons:
        outer = np.outer(tendon["coefficients"], tendon["coefficients"])
        stiffness += tendon["stiffness"] * outer
        damping += tendon["damping"] * outer
    return stiffness, damping


def _geometry(model_input: dict):
    bodies = {
        name: {"center_of_mass": np.asarray(body["center_of_mass"], dtype=float)}
        for name, body in model_input["bodies"].items()
    }
    markers = {name: np.asarray(point, dtype=float) for name, point in model_input["markers"].items()}
    return bodies, markers


# --- what the MJCF approximates ---------------------------------------------------------


def relative_scaled_error(approximate: npt.ArrayLike, exact: npt.ArrayLike, mass: npt.ArrayLike) -> float:
    """Largest entry of ``S^-1 (approximate - exact) S^-1`` over the largest of ``S^-1 exact S^-1``, S = sqrt diag M.

    The mass scaling makes a stiffness matrix's entries rad^2/s^2 and a
    damping matrix's 1/s whatever the coordinate's unit.
    """
    scale = 1.0 / np.sqrt(np.diag(np.asarray(mass, dtype=float)))
    weights = np.outer(scale, scale)
    largest = np.abs(np.asarray(exact) * weights).max()
    return float(np.abs((np.asarray(approximate) - np.asarray(exact)) * weights).max() / largest) if largest else 0.0


def euler_transition(M: npt.ArrayLike, D: npt.ArrayLike, K: npt.ArrayLike, timestep: float) -> npt.NDArray[np.float64]:
    """MuJoCo's semi-implicit Euler step of ``M q'' + D q' + K q = 0`` as a matrix on ``[q; q']`` (18, 18).

    ``v' = v + dt M^-1 (-K q - D v)``, ``q' = q + dt v'`` (MuJoCo's Euler, with
    every damping term explicit: the exported model has no joint damping).
    """
    n = np.shape(M)[0]
    inverse_k = np.linalg.solve(M, K)
    inverse_d = np.linalg.solve(M, D)
    eye = np.eye(n)
    velocity_q, velocity_v = -timestep * inverse_k, eye - timestep * inverse_d
    return np.block([[eye + timestep * velocity_q, timestep * velocity_v], [velocity_q, velocity_v]])


def discrete_poles(transition: npt.ArrayLike, timestep: float) -> npt.NDArray[np.complex128]:
    """Continuous-time poles ``log(z) / dt`` of a transition matrix's eigenvalues z, 1/s."""
    return np.log(np.linalg.eigvals(transition).astype(np.complex128)) / timestep


def matched_relative_difference(
    values: npt.ArrayLike, reference: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.intp]]:
    """Largest ``|values_i - reference_j| / |reference_j|`` over the best one-to-one matching (complex)."""
    from scipy.optimize import linear_sum_assignment  # lazy: scipy.optimize (docs/design.md, Import costs)

    values = np.asarray(values, dtype=np.complex128)
    reference = np.asarray(reference, dtype=np.complex128)
    cost = np.abs(values[:, None] - reference[None, :]) / np.abs(reference)[None, :]
    rows, columns = linear_sum_assignment(cost)
    return cost[rows, columns], columns


def mjcf_timestep(poles: npt.ArrayLike) -> float:
    """The MJCF timestep, s: ``TIMESTEP_POLE_PRODUCT / max|pole|`` rounded down to a power of ten."""
    fastest = float(np.abs(poles).max())
    return 10.0 ** math.floor(math.log10(TIMESTEP_POLE_PRODUCT / fastest))


def frf_frequencies_hz() -> npt.NDArray[np.float64]:
    """The grid of the forced-response comparisons: (FRF_POINTS,) float, Hz, log-spaced over :data:`FRF_BAND_HZ`."""
    return frequency_grid(*FRF_BAND_HZ, FRF_POINTS)


def forced_response_change(assembled: dict, tendons: Sequence[dict], rows: dict) -> dict:
    """What the tendons alone (no circulatory callback) change in the forced response, per output.

    Parameters
    ----------
    assembled : dict
        ``M``, ``D``, ``K``, ``h`` (SI).
    tendons : list of dict
        :func:`element_tendons`.
    rows : dict
        Output name -> (9,) row of a displacement (m per unit of q).

    Returns
    -------
    dict
        Name -> ``max`` (largest ``|H_t - H| / |H|`` over :func:`frf_frequencies_hz`,
        H the model's displacement response per unit force, H_t that of the
        tendons' K and D) and ``at_hz`` (where).
    """
    M, D, K, h = (np.asarray(assembled[k], dtype=float) for k in ("M", "D", "K", "h"))
    tendon_k, tendon_d = tendon_matrices(tendons)
    frequencies = frf_frequencies_hz()
    full = harmonic_response(M, D, K, h, frequencies)
    symmetric = harmonic_response(M, tendon_d, tendon_k, h, frequencies)
    change = {}
    for name, row in rows.items():
        exact = np.einsum("fi,i->f", full, np.asarray(row, dtype=float))
        relative = np.abs(np.einsum("fi,i->f", symmetric, np.asarray(row, dtype=float)) - exact) / np.abs(exact)
        worst = int(np.argmax(relative))
        change[name] = {"max": float(relative[worst]), "at_hz": float(frequencies[worst])}
    return change


def approximation(assembled: dict, tendons: Sequence[dict], timestep: float, rows: dict | None = None) -> dict:
    """What the MJCF's tendons leave out and what that changes, in the pipeline's own eigenanalysis.

    Parameters
    ----------
    assembled : dict
        ``M``, ``D``, ``K`` (and ``h`` with ``rows``), SI.
    tendons : list of dict
        :func:`element_tendons`.
    timestep : float
        The MJCF's timestep, s.
    rows : dict, optional
        Output name -> (9,) displacement row: adds ``forced_response_change``.

    Returns
    -------
    dict
        ``K_antisymmetric_max``, ``K_max`` (largest |entry| of the antisymmetric
        part of K and of K), likewise ``D_...``; ``K_reconstruction`` and
        ``D_reconstruction`` (:func:`relative_scaled_error` of the tendons' K, D
        against the symmetric parts: rounding); ``undamped_frequency_change``
        (largest relative change of the undamped eigenfrequencies, K against
        its symmetric part), ``pole_change`` (largest relative change of a
        damped pole, (K, D) against their symmetric parts), ``euler_pole_shift``
        (largest relative difference of the poles of the Euler map at the
        timestep, log(z)/dt, from the continuous ones of the tendons' model);
        with ``rows``, ``forced_response_change`` (:func:`forced_response_change`:
        what MuJoCo without :mod:`pipeline.dynamics.mujoco_callback` changes in
        the displacement responses).
    """
    M, D, K = (np.asarray(assembled[k], dtype=float) for k in ("M", "D", "K"))
    tendon_k, tendon_d = tendon_matrices(tendons)
    k_sym, k_skew = split_symmetric(K)
    d_sym, d_skew = split_symmetric(D)
    full = undamped_modes(M, K)["eigenvalues_rad2_s2"]
    symmetric = undamped_modes(M, tendon_k)["eigenvalues_rad2_s2"]
    frequency_change, _ = matched_relative_difference(np.sqrt(symmetric + 0j), np.sqrt(full + 0j))
    poles = np.linalg.eigvals(state_matrix(M, D, K))
    poles_tendons = np.linalg.eigvals(state_matrix(M, tendon_d, tendon_k))
    pole_change, _ = matched_relative_difference(poles_tendons, poles)
    shift, _ = matched_relative_difference(
        discrete_poles(euler_transition(M, tendon_d, tendon_k, timestep), timestep), poles_tendons
    )
    measure = {
        "K_antisymmetric_max": float(np.abs(k_skew).max()),
        "K_max": float(np.abs(K).max()),
        "D_antisymmetric_max": float(np.abs(d_skew).max()),
        "D_max": float(np.abs(D).max()),
        "K_reconstruction": relative_scaled_error(tendon_k, k_sym, M),
        "D_reconstruction": relative_scaled_error(tendon_d, d_sym, M),
        "undamped_frequency_change": float(frequency_change.max()),
        "pole_change": float(pole_change.max()),
        "euler_pole_shift": float(shift.max()),
    }
    if rows is not None:
        measure["forced_response_change"] = forced_response_change(assembled, tendons, rows)
    return measure


# --- geoms ------------------------------------------------------------------------------------


def inertia_ellipsoid(
    mass_kg: float, inertia_kg_m2: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The homogeneous ellipsoid of the same mass and inertia tensor.

    Returns
    -------
    semi_axes_m : (3,) float
        ``a_k^2 = 5 (I_i + I_j - I_k) / (2 m)`` along the principal axes.
    axes : (3, 3) float
        Rows: the principal axes (model frame), right-handed
        (:func:`pipeline.mesh.massprops.principal_axes`).
    """
    moments, axes = massprops.principal_axes(np.asarray(inertia_kg_m2, dtype=float))
    total = moments.sum()
    squares = 5.0 * (total - 2.0 * moments) / (2.0 * float(mass_kg))
    return np.sqrt(np.maximum(squares, 0.0)), axes


def bone_meshes_in_model(bone_meshes_mm: dict, origin_mm: npt.ArrayLike, rotation: npt.ArrayLike) -> dict:
    """Bone meshes from mesh coordinates (mm) to the model frame (m): ``model = (mesh - origin_mm) @ rotation.T``."""
    return {
        bone: (units.mm_to_m(frame.to_model(vertices, np.asarray(origin_mm, dtype=float), rotation)), faces)
        for bone, (vertices, faces) in bone_meshes_mm.items()
    }


def mesh_bones(bones: dict) -> dict | None:
    """The bones that become mesh geoms: those of a model body, the mic in place of the malleus and incus.

    Parameters
    ----------
    bones : dict
        Bone -> anything (its file, its mesh), in the order to keep.

    Returns
    -------
    dict or None
        The selection; None without the stapes and the malleus and incus (or the mic).
    """
    bones = {bone: value for bone, value in bones.items() if bone in BODY_OF_BONE}
    if "mic" in bones:
        bones = {bone: value for bone, value in bones.items() if bone not in ("malleus", "incus")}
    if "stapes" not in bones or not ({"mic"} <= set(bones) or {"malleus", "incus"} <= set(bones)):
        return None
    return bones


# --- MJCF -------------------------------------------------------------------------------------


def site_name(marker: str, body: str) -> str:
    return f"{marker}_{body}"


def mjcf_sites(model_input: dict) -> list[tuple[str, str]]:
    """(marker, body) of every site: the elements' markers on their moving bodies, the excitation, the outputs."""
    pairs = []
    for element in model_input["elements"]:
        for body in (element["body_a"], element["body_b"]):
            if body != assembly.GROUND:
                pairs.append((element["marker"], body))
    pairs.append((model_input["excitation"]["marker"], model_input["excitation"]["body"]))
    pairs += [(marker, body) for body, marker, _ in OUTPUTS.values()]
    return list(dict.fromkeys(pairs))


def mjcf_text(
    model_input: dict,
    assembled: dict,
    name: str,
    meshes: dict | None = None,
    mesh_dir: str = "meshes",
    header: Sequence[str] = (),
) -> str:
    """The MJCF document of the model.

    Parameters
    ----------
    model_input : dict
        Model input of docs/design.md (SI, model frame).
    assembled : dict
        :func:`pipeline.dynamics.assembly.assemble` of it (``M``, ``D``, ``K``).
    name : str
        The model's name.
    meshes : dict, optional
        Bone -> file name (in ``mesh_dir``) of a mesh in the model frame, m.
        Without it each body gets its inertia-equivalent ellipsoid.
    mesh_dir : str
        The asset folder, relative to the XML file.
    header : sequence of str
        Lines of the opening comment.

    Returns
    -------
    str
    """
    tendons, _ = element_tendons(model_input)
    poles = np.linalg.eigvals(state_matrix(assembled["M"], assembled["D"], assembled["K"]))
    lines = _opening_lines(name, mjcf_timestep(poles), meshes, mesh_dir, header)
    lines.append("  <worldbody>")
    sites = mjcf_sites(model_input)
    for body_name in assembly.BODIES:
        lines += _body_lines(model_input, body_name, sites, meshes)
    lines.append("  </worldbody>")
    lines += _tendon_lines(tendons)
    lines += _actuator_and_sensor_lines(excitations.normalized(model_input["excitation"]))
    lines += _custom_lines(assembled)
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


def _opening_lines(name: str, timestep: float, meshes: dict | None, mesh_dir: str, header: Sequence[str]):
    """The MJCF up to ``<worldbody>``: the comment, compiler, option (timestep, s), defaults and mesh assets."""
    lines = ["<!--"] + [f"  {_comment_safe(line)}" for line in header] + ["-->"]
    lines.append(f'<mujoco model="{_attribute(name)}">')
    mesh_attribute = f' meshdir="{mesh_dir}"' if meshes else ""
    lines.append(f'  <compiler angle="radian" inertiafromgeom="false" autolimits="true"{mesh_attribute}/>')
    lines.append(f'  <option timestep="{_num(timestep)}" integrator="Euler" gravity="0 0 0">')
    lines.append('    <flag contact="disable"/>')
    lines.append("  </option>")
    lines.append("  <default>")
    lines.append(f'    <geom contype="0" conaffinity="0" group="1" rgba="{BONE_RGBA}"/>')
    lines.append('    <site size="0.0001" rgba="0.8 0.1 0.1 1"/>')
    lines.append("  </default>")
    if meshes:
        lines.append("  <asset>")
        # inertia="exact": MuJoCo's default (legacy) volume of a non-convex bone is wrong (stapes 4.39 mm^3 for 2.31);
        # it matters only to a user who turns geometry inertia on, but then it is the bone's.
        lines += [f'    <mesh name="{bone}" file="{file}" inertia="exact"/>' for bone, file in meshes.items()]
        lines.append("  </asset>")
    return lines


def _body_lines(model_input: dict, body_name: str, sites: Sequence[tuple[str, str]], meshes: dict | None):
    """One ``<body>``: its inertial, joints, geoms (meshes or the ellipsoid) and sites (:func:`mjcf_sites`)."""
    body = model_input["bodies"][body_name]
    center = np.asarray(body["center_of_mass"], dtype=float)
    inertia = np.asarray(body["inertia"], dtype=float)
    full = [inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    lines = [
        f'    <body name="{body_name}" pos="{_nums(center)}">',
        f'      <inertial pos="0 0 0" mass="{_num(body["mass"])}" fullinertia="{_nums(full)}"/>',
    ]
    for joint, owner, kind, axis in JOINTS:
        if owner == body_name:
            lines.append(f'      <joint name="{joint}" type="{kind}" axis="{_nums(axis)}" pos="0 0 0"/>')
    if meshes:
        for bone, _ in meshes.items():
            if BODY_OF_BONE[bone] == body_name:
                lines.append(f'      <geom name="{bone}" type="mesh" mesh="{bone}" pos="{_nums(-center)}"/>')
    else:
        semi_axes, axes = inertia_ellipsoid(body["mass"], inertia)
        lines.append(
            f'      <geom name="{body_name}_ellipsoid" type="ellipsoid" size="{_nums(semi_axes)}" '
            f'xyaxes="{_nums(axes[:2])}"/>'
        )
    for marker, owner in sites:
        if owner == body_name:
            point = np.asarray(model_input["markers"][marker], dtype=float) - center
            lines.append(f'      <site name="{site_name(marker, owner)}" pos="{_nums(point)}"/>')
    lines.append("    </body>")
    return lines


def _tendon_lines(tendons: Sequence[dict]):
    """The ``<tendon>`` block: one fixed tendon per entry of :func:`element_tendons`."""
    lines = ["  <tendon>"]
    for tendon in tendons:
        attributes = f'name="{tendon["name"]}"'
        if tendon["stiffness"]:
            attributes += f' stiffness="{_num(tendon["stiffness"])}" springlength="0"'
        if tendon["damping"]:
            attributes += f' damping="{_num(tendon["damping"])}"'
        lines.append(f"    <fixed {attributes}>")
        for (joint, _, _, _), coefficient in zip(JOINTS, tendon["coefficients"]):
            if coefficient != 0.0:
                lines.append(f'      <joint joint="{joint}" coef="{_num(coefficient)}"/>')
        lines.append("    </fixed>")
    lines.append("  </tendon>")
    return lines


def _actuator_and_sensor_lines(excitation: dict):
    """The excitation's actuator (newtons along its direction, normalized: unit) and the outputs' position and
    velocity sensors."""
    direction = np.asarray(excitation["direction"], dtype=float)
    lines = ["  <actuator>"]
    lines.append(
        f'    <general name="excitation_force" site="{site_name(excitation["marker"], excitation["body"])}" '
        f'gear="{_nums(direction)} 0 0 0"/>'
    )
    lines.append("  </actuator>")
    lines.append("  <sensor>")
    for output, (body, marker, _) in OUTPUTS.items():
        lines.append(f'    <framepos name="{output}_position" objtype="site" objname="{site_name(marker, body)}"/>')
    for output, (body, marker, _) in OUTPUTS.items():
        lines.append(f'    <framelinvel name="{output}_velocity" objtype="site" objname="{site_name(marker, body)}"/>')
    lines.append("  </sensor>")
    return lines


def _custom_lines(assembled: dict):
    """The ``<custom>`` numerics: the antisymmetric parts of K and D, which no MJCF element carries.

    :mod:`pipeline.dynamics.mujoco_callback` applies them.
    """
    k_skew, d_skew = (split_symmetric(assembled[key])[1] for key in ("K", "D"))
    lines = ["  <custom>"]
    for field, matrix in ((mujoco_callback.NUMERIC_STIFFNESS, k_skew), (mujoco_callback.NUMERIC_DAMPING, d_skew)):
        lines.append(f'    <numeric name="{field}" size="{matrix.size}" data="{_nums(matrix + 0.0)}"/>')
    lines.append("  </custom>")
    return lines


def _comment_safe(text: object):
    return str(text).replace("--", "- -")


def _attribute(text: object):
    return str(text).replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;")


def mjcf_header(model_input: dict, assembled: dict, source: str, meshes_from: str | None = None) -> list[str]:
    """The opening comment of ``chain.xml``: what it is, what it holds, what it approximates (lines)."""
    tendons, left_out = element_tendons(model_input)
    poles = np.linalg.eigvals(state_matrix(assembled["M"], assembled["D"], assembled["K"]))
    timestep = mjcf_timestep(poles)
    measure = approximation(assembled, tendons, timestep, output_rows(model_input, OUTPUTS))
    excitation = assembled["excitation"]
    lines = [
        f"The linear 9-DOF middle-ear model of {source}, for MuJoCo (written by python -m pipeline export, "
        "pipeline/stages/export.py; do not edit, re-export).",
        "Frame and units: the model frame of docs/design.md (origin the footplate centre, x anterior, y the piston "
        "direction (medial), z = x cross y); SI: m, kg, kg*m^2, s, N. No gravity: the model is linearized about rest.",
        "Bodies MIC and stapes: body frame at the centre of mass, axes parallel to the model frame; <inertial> holds "
        "the model input's mass and full inertia tensor (stage 05's for a specimen with meshes); "
        'inertiafromgeom="false": MuJoCo computes no inertia from the geoms.',
        (
            "Geoms: the bones as meshes (" + meshes_from + '), in the model frame, m; mesh assets inertia="exact" '
            "(MuJoCo's default volume of a non-convex bone is not the bone's; it matters only with geometry inertia on)"
            if meshes_from
            else "Geoms: inertia-equivalent ellipsoids (same mass, same inertia tensor)"
        )
        + "; visual only, contacts disabled.",
        "Joints = the generalized coordinates q of seed eq. 4.1: slides x, y, z and hinges alpha, beta, gamma of the "
        "MIC, slide y and hinges alpha, gamma of the stapes, through each body's centre of mass along the model axes. "
        "At qpos = 0 the joint velocities are q' exactly; the hinges compose Kardan angles x-y-z, equal to the "
        "model's small angles to first order.",
        f"Force elements: {len(tendons)} fixed tendons. An element of a diagonal matrix (seed eq. 4.4) is one "
        "tendon per component, of length G[r] . q (that component of the relative motion at the element's marker, "
        "m or rad) with its stiffness and damping: exact. A 6x6 element (eq. 4.3) has its symmetric part written "
        "exactly as rank-one terms (<element>_stiffness_termN). Together the tendons give the symmetric parts of K "
        f"and D to {max(measure['K_reconstruction'], measure['D_reconstruction']):.1e} (mass-scaled, rounding). "
        "Springs act in joint coordinates: this is the linear model, not a model of ligaments at large motions.",
    ]
    lines += _approximation_lines(left_out, measure)
    lines += [
        f"Excitation: actuator excitation_force, ctrl newtons at {excitation['marker']} on the "
        f"{excitation['body']} along {_nums(np.round(excitation['direction'], 12))}; the model's excitation is "
        f"{excitation['amplitude_N']:.6g} N at {excitation['frequency_Hz']:.6g} Hz. Sensors: framepos of "
        + ", ".join(f"{name} ({marker} on the {body})" for name, (body, marker, _) in OUTPUTS.items())
        + ", m (<name>_position); framelinvel of the same sites, m/s (<name>_velocity); both in the world frame, "
        "which is the model frame.",
        f"Integrator Euler, timestep {_num(timestep)} s ({TIMESTEP_POLE_PRODUCT:g} / the fastest pole "
        f"{np.abs(poles).max():.4g} 1/s, rounded down to a power of ten): the Euler map moves the poles "
        f"(log(z) / dt) by at most {measure['euler_pole_shift']:.2e} relative; a smaller timestep reduces that in "
        "proportion. Other integrators and larger timesteps, measured against the model's steady-state response: "
        "docs/exports.md.",
    ]
    return lines


def _approximation_lines(left_out: list[dict], measure: dict) -> list[str]:
    """The header's lines on what the tendons leave out (the circulatory part) and what that changes (lines)."""
    band = f"{FRF_BAND_HZ[0]:g} Hz to {FRF_BAND_HZ[1] / 1000:g} kHz"
    custom = (
        f"<custom> numeric {mujoco_callback.NUMERIC_STIFFNESS} and {mujoco_callback.NUMERIC_DAMPING} hold the "
        "antisymmetric parts K_a = (K - K^T) / 2 and D_a of the assembled K and D (81 numbers each, row-major, "
        "SI, rows and columns in the order of the joints above)"
    )
    if left_out:
        parts = "; ".join(
            f"{entry['element']} {entry['matrix']}: largest antisymmetric entry "
            f"{entry['antisymmetric_max']:.3g} of {entry['max']:.3g}"
            for entry in left_out
        )
        change = measure["forced_response_change"]
        return [
            "CIRCULATORY PART: the antisymmetric part of an element matrix has no passive MuJoCo element (a tendon's "
            f"force acts along the gradient of its own length) ({parts}). {custom}. Only a callback applies them: "
            "load the model, then step inside pipeline.dynamics.mujoco_callback.installed() (MuJoCo's passive-force "
            "callback, mjcb_passive, adds -K_a qpos - D_a qvel to qfrc_passive in every step, integrator stage and "
            "mjd_transitionFD; MuJoCo's Python bindings compile no model while it is installed); in plain MuJoCo: "
            "Ka = model.numeric('circulatory_stiffness').data.reshape(9, 9), Da likewise; def cb(m, d): "
            "d.qfrc_passive[:] -= Ka @ d.qpos + Da @ d.qvel; mujoco.set_mjcb_passive(cb). With it MuJoCo's "
            "linearization is the model's: stage 08 checks MuJoCo's frequency response against the pipeline's to "
            f"{FRF_RTOL:g} (relative) from {band}.",
            "APPROXIMATED WITHOUT THE CALLBACK (the tendons alone), in the pipeline's own analysis: the undamped "
            f"eigenfrequencies move by at most {measure['undamped_frequency_change']:.2e}, the damped poles by at most "
            f"{measure['pole_change']:.2e}, and the forced response from {band} by at most "
            + ", ".join(
                f"{entry['max']:.2e} ({name} displacement, at {entry['at_hz']:.0f} Hz)"
                for name, entry in change.items()
            )
            + " (relative).",
        ]
    return [
        f"Approximated: nothing; every element matrix is symmetric, and the tendons give K and D "
        f"exactly ({custom}: zeros here, so pipeline.dynamics.mujoco_callback adds nothing)."
    ]


# --- MuJoCo's view ----------------------------------------------------------------------------


def linearize(
    mj: mujoco.MjModel, data: mujoco.MjData, eps: float = 1e-6
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """MuJoCo's own linearization at the state in ``data``: ``mjd_transitionFD`` (centred).

    Returns
    -------
    A : (2 nv, 2 nv) float
        The transition matrix of one step on ``[qpos; qvel]`` (no activations here).
    B : (2 nv, nu) float
        Per unit of ``ctrl``.
    C : (nsensordata, 2 nv) float
        The sensors' derivatives.
    """
    import mujoco  # lazy: mujoco (docs/design.md, Import costs)

    n = mj.nv
    A = np.zeros((2 * n + mj.na, 2 * n + mj.na))
    B = np.zeros((2 * n + mj.na, mj.nu))
    C = np.zeros((mj.nsensordata, 2 * n + mj.na))
    feedthrough = np.zeros((mj.nsensordata, mj.nu))
    mujoco.mjd_transitionFD(mj, data, eps, True, A, B, C, feedthrough)
    return A, B, C


def continuous_from_euler(
    A: npt.ArrayLike, B: npt.ArrayLike, timestep: float
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The continuous ``x' = A_c x + B_c u`` (x = [q; q']) behind MuJoCo's Euler transition matrices.

    MuJoCo's semi-implicit Euler step is ``v+ = v + dt qacc(q, v, u)``, ``q+ =
    q + dt v+`` (without joint damping, which the file has none of, every force
    is explicit). The velocity rows of A are therefore ``[0 I] + dt
    d(qacc)/d(q, v)`` and those of B ``dt d(qacc)/du``: divided by dt they are
    the derivatives of the continuous dynamics themselves, whatever dt is
    (the Euler step's error lies only in how the position rows combine them).

    Parameters
    ----------
    A : (2 n, 2 n) float
    B : (2 n, m) float
    timestep : float
        s.

    Returns
    -------
    A_c : (2 n, 2 n) float
        1/s (blocks 1, 1/s^2, 1/s).
    B_c : (2 n, m) float
    """
    n = A.shape[0] // 2
    A_c = np.zeros_like(A)
    A_c[:n, n:] = np.eye(n)
    A_c[n:, :n] = A[n:, :n] / timestep
    A_c[n:, n:] = (A[n:, n:] - np.eye(n)) / timestep
    B_c = np.zeros_like(B)
    B_c[n:] = B[n:] / timestep
    return A_c, B_c


def transfer(
    A_c: npt.ArrayLike, b: npt.ArrayLike, c: npt.ArrayLike, frequencies_hz: npt.ArrayLike
) -> npt.NDArray[np.complex128]:
    """``c (i w I - A_c)^-1 b`` over a frequency grid: (n_f,) complex (the output per unit input, phasor convention of
    :mod:`pipeline.dynamics.response`)."""
    s = 2j * np.pi * np.asarray(frequencies_hz, dtype=float)
    size = A_c.shape[0]
    states = np.linalg.solve(
        s[:, None, None] * np.eye(size) - A_c, np.broadcast_to(np.asarray(b, dtype=complex), (len(s), size))[..., None]
    )[..., 0]
    return np.einsum("fi,i->f", states, np.asarray(c, dtype=float))


def _largest(relative: npt.ArrayLike, frequencies: npt.ArrayLike):
    worst = int(np.argmax(relative))
    return {"max": float(relative[worst]), "at_hz": float(frequencies[worst])}


def mujoco_check(
    xml_path: os.PathLike | str,
    model_input: dict,
    assembled: dict,
    reference_bodies: dict | None = None,
    eps: float = 1e-6,
) -> dict:
    """Load ``chain.xml`` with MuJoCo and compare it with the pipeline's model.

    Parameters
    ----------
    xml_path : path
    model_input, assembled : dict
        What the file was written from.
    reference_bodies : dict, optional
        Body -> ``mass`` (kg), ``center_of_mass`` (m), ``inertia`` (kg*m^2)
        to compare MuJoCo's bodies with (stage 05's); default the model input's.
    eps : float
        Finite-difference step of ``mjd_transitionFD`` (centred).

    Returns
    -------
    dict
        Every difference relative.

        ``mujoco_version``; ``warnings`` (MuJoCo's warning counters that are
        not zero after the linearizations: none for a sound model);
        ``bodies``: per body ``mass``, ``center_of_mass``
        (|dc| / |c|) and ``inertia`` (largest entry of the difference over the
        largest entry) of MuJoCo's loaded model (``body_mass``, ``xipos``,
        ``ximat diag(body_inertia) ximat^T``) against the reference;
        ``mass_matrix``: MuJoCo's M at qpos = 0 against the model's
        (:func:`relative_scaled_error`).

        ``linearization`` (:func:`linearize` at rest, the file alone and with
        :mod:`pipeline.dynamics.mujoco_callback`): ``method``, ``timestep``
        (s); ``stiffness_recovered``, ``damping_recovered``: M^-1 K and M^-1 D
        read back from MuJoCo's transition matrix of the file alone (from its
        velocity and its position rows, the larger difference) against the
        tendons' model, mass-scaled; ``stiffness_recovered_callback``,
        ``damping_recovered_callback``: read back (velocity rows) with the
        callback, against the full model's M^-1 K and M^-1 D; ``input``:
        MuJoCo's actuator force in joint space against h / a; ``outputs``:
        the sensors' rows (``<name>_position`` against
        :func:`pipeline.dynamics.response.output_rows` on q,
        ``<name>_velocity`` against the same rows on q');
        ``undamped_frequencies_mujoco_hz`` (of the read-back M^-1 K of the
        file alone), ``undamped_frequencies_callback_hz`` (with the callback),
        ``undamped_frequencies_pipeline_hz`` (the full model's) and their
        ``undamped_frequency_difference``,
        ``undamped_frequency_difference_callback``; ``frequency_response``:
        ``band_hz``, ``points``, and for ``without_callback`` and
        ``with_callback`` per output and ``displacement`` (position sensor)
        or ``velocity`` (velocity sensor): ``max`` and ``at_hz`` of ``|H_mj -
        H| / |H|`` over :func:`frf_frequencies_hz`, H_mj from
        :func:`continuous_from_euler` of MuJoCo's linearization, H the
        pipeline's :func:`pipeline.dynamics.response.frequency_response` of
        M, D, K. The poles of MuJoCo's discrete Euler map at the timestep
        (file alone; they differ from the model's by the Euler step, first
        order in |s| dt, not by the model): ``euler_poles_mujoco`` (log(z) /
        dt, 1/s, upper half plane, by modulus), ``euler_pole_moduli_hz`` and
        ``pole_moduli_pipeline_hz`` (the matched poles of the full model),
        ``euler_pole_difference`` (complex, relative) and
        ``euler_pole_modulus_difference`` (| |s_mj| - |s| | / |s|) per pole;
        ``euler_pole_difference_max``: MuJoCo's poles against those of the
        tendons' model stepped by :func:`euler_transition` (what is left
        beyond the Euler step); ``continuous_pole_difference_tendons_max`` and
        ``continuous_pole_difference_max``: poles of the read-back continuous
        model against the tendons' model and against the full model (the
        latter is what the antisymmetric part changes).
    """
    import mujoco  # lazy: mujoco (docs/design.md, Import costs)

    mj, data = _loaded(xml_path)
    bodies = body_differences(mj, data, reference_bodies or model_input["bodies"])
    M, D, K = (np.asarray(assembled[k], dtype=float) for k in ("M", "D", "K"))
    full_mass = full_mass_matrix(mj, data)
    with mujoco_callback.skipped(mj):  # the file alone, even where the callback is installed
        A, B, C = linearize(mj, data, eps)
    with mujoco_callback.installed():
        A_cb, B_cb, C_cb = linearize(mj, data, eps)
    dt = float(mj.opt.timestep)
    tendon_k, tendon_d = tendon_matrices(element_tendons(model_input)[0])
    errors, recovered = rate_errors((A, A_cb, B_cb), (M, D, K), (tendon_k, tendon_d), dt)
    rows = output_rows(model_input, OUTPUTS)
    linearizations = {"without_callback": (A, B, C), "with_callback": (A_cb, B_cb, C_cb)}
    warnings = {
        mujoco.mjtWarning(k).name: int(data.warning[k].number)
        for k in range(len(data.warning))
        if data.warning[k].number
    }
    return {
        "mujoco_version": mujoco.__version__,
        "warnings": warnings,
        "bodies": bodies,
        "mass_matrix": relative_scaled_error(full_mass, M, M),
        "linearization": {
            "method": "mjd_transitionFD (centred, eps " + _num(eps) + ") at qpos = 0, qvel = 0, the file alone and "
            "with pipeline.dynamics.mujoco_callback; continuous rates from the velocity rows / dt",
            "timestep": dt,
            **errors,
            "input": input_error(B, M, assembled, dt),
            "outputs": sensor_errors(C, rows),
            **undamped_comparison(M, K, recovered),
            "frequency_response": {
                "band_hz": list(FRF_BAND_HZ),
                "points": FRF_POINTS,
                **response_differences(linearizations, dt, (M, D, K), assembled, rows),
            },
            **pole_comparison(A, dt, (M, D, K), (tendon_k, tendon_d), recovered),
        },
    }


def _loaded(xml_path: os.PathLike | str):
    """MuJoCo's model of ``xml_path`` and its data at rest (``mj_forward``), its joints checked to be the coordinates.

    Raises
    ------
    RuntimeError
        MuJoCo's joints are not :data:`pipeline.dynamics.assembly.COORDINATES` (the tool's failure).
    """
    import mujoco  # lazy: mujoco (docs/design.md, Import costs)

    mj = mujoco_callback.load_model(xml_path)  # never while another thread has the callback installed
    data = mujoco.MjData(mj)
    mujoco.mj_forward(mj, data)
    names = [mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, k) for k in range(mj.njnt)]
    if names != list(assembly.COORDINATES) or mj.nv != assembly.N_COORDINATES:
        raise RuntimeError(f"{xml_path}: MuJoCo's joints are {names}, not the model's coordinates")
    return mj, data


def body_differences(mj: mujoco.MjModel, data: mujoco.MjData, reference: dict) -> dict:
    """Per body: MuJoCo's mass, centre of mass and inertia against ``reference``, relative (see :func:`mujoco_check`).

    Parameters
    ----------
    mj, data : mujoco.MjModel, mujoco.MjData
        After ``mj_forward``.
    reference : dict
        Body -> ``mass`` (kg), ``center_of_mass`` (m), ``inertia`` (kg*m^2).
    """
    import mujoco  # lazy: mujoco (docs/design.md, Import costs)

    bodies = {}
    for name in assembly.BODIES:
        index = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, name)
        rotation = data.ximat[index].reshape(3, 3)
        inertia = rotation @ np.diag(mj.body_inertia[index]) @ rotation.T
        expected = reference[name]
        center = np.asarray(expected["center_of_mass"], dtype=float)
        expected_inertia = np.asarray(expected["inertia"], dtype=float)
        bodies[name] = {
            "mass": abs(float(mj.body_mass[index]) / float(expected["mass"]) - 1.0),
            "center_of_mass": float(np.linalg.norm(data.xipos[index] - center) / np.linalg.norm(center)),
            "inertia": float(np.abs(inertia - expected_inertia).max() / np.abs(expected_inertia).max()),
        }
    return bodies


def full_mass_matrix(mj: mujoco.MjModel, data: mujoco.MjData) -> npt.NDArray[np.float64]:
    """MuJoCo's joint-space mass matrix at the state in ``data``: (nv, nv) float, under MuJoCo 3 and 4."""
    import mujoco  # lazy: mujoco (docs/design.md, Import costs)

    full_mass = np.zeros((mj.nv, mj.nv))
    try:
        mujoco.mj_fullM(mj, data, full_mass)  # MuJoCo 4
    except TypeError:
        mujoco.mj_fullM(mj, full_mass, data.qM)  # MuJoCo 3
    return full_mass


def _rate_error(found: npt.ArrayLike, exact: npt.ArrayLike, M: npt.ArrayLike):
    """Largest entry of ``found - exact`` over the largest of ``exact``, both scaled by ``sqrt(M_ii / M_jj)``."""
    root = np.sqrt(np.diag(M))

    def scaled(matrix: npt.NDArray[np.float64]):
        # (M^-1 K)_ij * sqrt(M_ii / M_jj): 1/s^2 (1/s for damping) whatever the coordinates' units.
        return matrix * root[:, None] / root[None, :]

    return float(np.abs(scaled(found - exact)).max() / np.abs(scaled(exact)).max())


def rate_errors(transitions: tuple, model: tuple, tendon_model: tuple, dt: float) -> tuple[dict, dict]:
    """M^-1 K and M^-1 D read back from MuJoCo's transition matrices, against the model's (mass-scaled).

    Parameters
    ----------
    transitions : tuple
        (A, A_cb, B_cb): :func:`linearize`'s A of the file alone, A and B with the callback.
    model : tuple
        (M, D, K) of the full model.
    tendon_model : tuple
        (K, D) of the tendons alone (:func:`tendon_matrices`).
    dt : float
        The timestep, s.

    Returns
    -------
    errors : dict
        ``stiffness_recovered``, ``damping_recovered`` (the file alone against the tendons' model, from its
        velocity and its position rows, the larger difference), ``stiffness_recovered_callback``,
        ``damping_recovered_callback`` (velocity rows, with the callback, against the full model).
    recovered : dict
        The read-back matrices: ``stiffness``, ``damping`` (the file alone, velocity rows) and
        ``stiffness_callback``; 1/s^2 and 1/s.
    """
    A, A_cb, B_cb = transitions
    M, D, K = model
    tendon_k, tendon_d = tendon_model
    n = len(M)
    eye = np.eye(n)
    # The model's M^-1 K and M^-1 D, read back from MuJoCo's transition matrix: from the velocity rows
    # (v' = v + dt M^-1 (-K q - D v)) and from the position rows (q' = q + dt v').
    recovered = {
        "stiffness": (-A[n:, :n] / dt, (eye - A[:n, :n]) / dt**2),
        "damping": ((eye - A[n:, n:]) / dt, (dt * eye - A[:n, n:]) / dt**2),
    }
    expected = {"stiffness": np.linalg.solve(M, tendon_k), "damping": np.linalg.solve(M, tendon_d)}
    continuous_cb, _ = continuous_from_euler(A_cb, B_cb, dt)
    recovered_cb = {"stiffness": -continuous_cb[n:, :n], "damping": -continuous_cb[n:, n:]}
    expected_cb = {"stiffness": np.linalg.solve(M, K), "damping": np.linalg.solve(M, D)}
    errors = {kind: max(_rate_error(r, expected[kind], M) for r in recovered[kind]) for kind in recovered}
    errors_cb = {kind: _rate_error(recovered_cb[kind], expected_cb[kind], M) for kind in recovered_cb}
    return (
        {
            "stiffness_recovered": errors["stiffness"],
            "damping_recovered": errors["damping"],
            "stiffness_recovered_callback": errors_cb["stiffness"],
            "damping_recovered_callback": errors_cb["damping"],
        },
        {
            "stiffness": recovered["stiffness"][0],
            "damping": recovered["damping"][0],
            "stiffness_callback": recovered_cb["stiffness"],
        },
    )


def input_error(B: npt.ArrayLike, M: npt.ArrayLike, assembled: dict, dt: float) -> float:
    """MuJoCo's actuator force in joint space (``M B_v / dt``) against the model's h / amplitude (relative, scaled)."""
    n = len(M)
    root = np.sqrt(np.diag(M))
    amplitude = float(assembled["excitation"]["amplitude_N"])
    force_mj = M @ (B[n:, 0] / dt)
    force_pipe = np.asarray(assembled["h"], dtype=float) / amplitude
    return float(np.abs((force_mj - force_pipe) / root).max() / np.abs(force_pipe / root).max())


def sensor_errors(C: npt.ArrayLike, rows: dict) -> dict:
    """Per sensor ``<output>_position`` and ``<output>_velocity``: its row of C against the model's output row.

    Parameters
    ----------
    C : (nsensordata, 2 n) float
        :func:`linearize`'s sensor derivatives (n the model's coordinates).
    rows : dict
        Output -> (n,) float: :func:`pipeline.dynamics.response.output_rows` of :data:`OUTPUTS`.
    """
    n = assembly.N_COORDINATES  # MuJoCo's nv (:func:`_loaded`)
    position_rows = {name: C[3 * k + component, :n] for k, (name, (_, _, component)) in enumerate(OUTPUTS.items())}
    velocity_rows = {
        name: C[3 * (len(OUTPUTS) + k) + component, n:] for k, (name, (_, _, component)) in enumerate(OUTPUTS.items())
    }
    errors = {}
    for name in rows:
        scale = np.abs(rows[name]).max()
        errors[f"{name}_position"] = float(np.abs(position_rows[name] - rows[name]).max() / scale)
        errors[f"{name}_velocity"] = float(np.abs(velocity_rows[name] - rows[name]).max() / scale)
    return errors


def response_differences(linearizations: dict, dt: float, model: tuple, assembled: dict, rows: dict) -> dict:
    """MuJoCo's frequency responses (continuous, from its Euler linearizations) against the pipeline's.

    Parameters
    ----------
    linearizations : dict
        Label -> (A, B, C) of :func:`linearize` (``without_callback``, ``with_callback``).
    dt : float
        s.
    model : tuple
        (M, D, K).
    assembled : dict
        With ``h`` and ``excitation``.
    rows : dict
        The output rows (:func:`sensor_errors`).

    Returns
    -------
    dict
        Label -> output -> ``displacement``, ``velocity`` -> ``max``, ``at_hz`` of ``|H_mj - H| / |H|`` over
        :func:`frf_frequencies_hz`.
    """
    M, D, K = model
    frequencies = frf_frequencies_hz()
    pipeline_frf = frequency_response(
        M, D, K, assembled["h"], frequencies, outputs=rows, amplitude_n=float(assembled["excitation"]["amplitude_N"])
    )["outputs"]
    responses = {}
    for label, (transition, inputs, sensors) in linearizations.items():
        A_c, B_c = continuous_from_euler(transition, inputs, dt)
        responses[label] = {}
        for k, (name, (_, _, component)) in enumerate(OUTPUTS.items()):
            entry = {}
            for kind, row in (("displacement", 3 * k + component), ("velocity", 3 * (len(OUTPUTS) + k) + component)):
                mine = transfer(A_c, B_c[:, 0], sensors[row], frequencies)
                theirs = pipeline_frf[name][f"{kind}_per_N"]["value"]
                entry[kind] = _largest(np.abs(mine - theirs) / np.abs(theirs), frequencies)
            responses[label][name] = entry
    return responses


def undamped_comparison(M: npt.ArrayLike, K: npt.ArrayLike, recovered: dict) -> dict:
    """Undamped frequencies (Hz) of the read-back M^-1 K (file alone, with the callback) against the model's."""
    undamped_pipe = undamped_modes(M, K)["frequencies_hz"]
    undamped_mj = np.sort(np.sqrt(np.abs(np.linalg.eigvals(recovered["stiffness"])))) / (2 * np.pi)
    undamped_cb = np.sort(np.sqrt(np.abs(np.linalg.eigvals(recovered["stiffness_callback"])))) / (2 * np.pi)
    return {
        "undamped_frequencies_mujoco_hz": undamped_mj,
        "undamped_frequencies_callback_hz": undamped_cb,
        "undamped_frequencies_pipeline_hz": undamped_pipe,
        "undamped_frequency_difference": np.abs(undamped_mj - undamped_pipe) / undamped_pipe,
        "undamped_frequency_difference_callback": np.abs(undamped_cb - undamped_pipe) / undamped_pipe,
    }


def pole_comparison(A: npt.ArrayLike, dt: float, model: tuple, tendon_model: tuple, recovered: dict) -> dict:
    """The poles of MuJoCo's Euler map and of its read-back continuous model against the model's.

    Parameters
    ----------
    A : (2 n, 2 n) float
        :func:`linearize`'s transition matrix of the file alone.
    dt : float
        s.
    model : tuple
        (M, D, K) of the full model.
    tendon_model : tuple
        (K, D) of the tendons alone.
    recovered : dict
        ``stiffness``, ``damping``: the read-back M^-1 K and M^-1 D (:func:`rate_errors`).

    Returns
    -------
    dict
        The ``euler_pole*``, ``pole_moduli_pipeline_hz`` and ``continuous_pole_difference*`` entries of
        :func:`mujoco_check`'s ``linearization``.
    """
    M, D, K = model
    tendon_k, tendon_d = tendon_model
    n = len(M)
    poles_mj = discrete_poles(A, dt)
    poles_pipe = np.linalg.eigvals(state_matrix(M, D, K))
    difference, match = matched_relative_difference(poles_mj, poles_pipe)
    modulus = np.abs(np.abs(poles_mj) - np.abs(poles_pipe[match])) / np.abs(poles_pipe[match])
    recovered_poles = np.linalg.eigvals(
        np.block([[np.zeros((n, n)), np.eye(n)], [-recovered["stiffness"], -recovered["damping"]]])
    )
    continuous, _ = matched_relative_difference(recovered_poles, poles_pipe)
    exact, _ = matched_relative_difference(recovered_poles, np.linalg.eigvals(state_matrix(M, tendon_d, tendon_k)))
    predicted, _ = matched_relative_difference(
        poles_mj, discrete_poles(euler_transition(M, tendon_d, tendon_k, dt), dt)
    )
    order = np.lexsort((poles_mj.imag, np.abs(poles_mj)))
    upper = order[poles_mj[order].imag >= 0]
    return {
        "euler_poles_mujoco": poles_mj[upper],
        "euler_pole_moduli_hz": np.abs(poles_mj[upper]) / (2 * np.pi),
        "pole_moduli_pipeline_hz": np.abs(poles_pipe[match][upper]) / (2 * np.pi),
        "euler_pole_difference": difference[upper],
        "euler_pole_modulus_difference": modulus[upper],
        "euler_pole_difference_max": float(predicted.max()),
        "continuous_pole_difference_tendons_max": float(exact.max()),
        "continuous_pole_difference_max": float(continuous.max()),
    }


def frf_difference_max(check: dict, label: str) -> float:
    """The largest relative frequency-response difference of a check, ``label`` "with_callback" or "without_callback"."""
    return max(
        entry["max"]
        for output in check["linearization"]["frequency_response"][label].values()
        for entry in output.values()
    )


def require_mujoco_agrees(check: dict, where: str) -> None:
    """Raise (the tool's failure, status 1) when MuJoCo's bodies or linearization disagree beyond the bounds."""
    problems = [
        f"{body} {what} differs by {value:.2e}"
        for body, entry in check["bodies"].items()
        for what, value in entry.items()
        if not value <= INERTIA_RTOL
    ]
    if not check["mass_matrix"] <= INERTIA_RTOL:
        problems.append(f"mass matrix differs by {check['mass_matrix']:.2e}")
    linear = check["linearization"]
    for key in (
        "stiffness_recovered",
        "damping_recovered",
        "stiffness_recovered_callback",
        "damping_recovered_callback",
        "input",
        "euler_pole_difference_max",
        "continuous_pole_difference_tendons_max",
    ):
        if not linear[key] <= LINEARIZATION_RTOL:
            problems.append(f"{key} differs by {linear[key]:.2e}")
    problems += [
        f"sensor {name} differs by {value:.2e}"
        for name, value in linear["outputs"].items()
        if not value <= LINEARIZATION_RTOL
    ]
    with_callback = frf_difference_max(check, "with_callback")
    if not with_callback <= FRF_RTOL:
        problems.append(f"frequency response with the circulatory callback differs by {with_callback:.2e}")
    problems += [f"MuJoCo warned {name} ({count} times)" for name, count in check["warnings"].items()]
    if problems:
        raise RuntimeError(f"{where}: MuJoCo's model is not the pipeline's: " + "; ".join(problems))
