"""Numerical consistency rows of the check report: the solvers against each other and against conservation laws.

The time response against the frequency response, eigenpair residuals, the
balance of power in steady state, and the mirror image of the model giving
the same frequencies; each row ``pass`` or ``fail``.
"""

import numpy as np

from ..dynamics import assembly, stability
from ..dynamics.modes import state_matrix, undamped_modes
from ..dynamics.response import harmonic_response
from ..anatomy import earside
from .check_rows import row

#: Time response against the frequency response (integration tolerance 1e-9; the fit is over 5 periods).
STEADY_RTOL = 0.01
#: Eigenpair residual ||K v - w^2 M v|| / (||K|| ||v||): LAPACK's backward error is about 1e-15.
EIGEN_RTOL = 1e-9
#: Steady-state power in against power dissipated, relative.
POWER_RTOL = 1e-9
#: Mirror image of the model against the model: eigenfrequencies, relative.
MIRROR_RTOL = 1e-9


def eigen_residual(M, D, K):
    """Largest relative residual of the undamped and the damped eigenpairs."""
    M, D, K = (np.asarray(a, dtype=float) for a in (M, D, K))
    undamped = undamped_modes(M, K)
    scale = np.linalg.norm(K, 2)
    worst = 0.0
    for w2, shape in zip(undamped["eigenvalues_rad2_s2"], undamped["shapes"]):
        worst = max(worst, np.linalg.norm(K @ shape - w2 * (M @ shape)) / (scale * np.linalg.norm(shape)))
    A = state_matrix(M, D, K)
    poles, vectors = np.linalg.eig(A)
    norm = np.linalg.norm(A, 2)
    for pole, vector in zip(poles, vectors.T):
        worst = max(worst, np.linalg.norm(A @ vector - pole * vector) / (norm * np.linalg.norm(vector)))
    return float(worst)


def power_balance(M, D, K, h, frequency_hz):
    """Steady state at one frequency: power in at the load against power out (dissipation, circulatory work).

    With ``Z Q = h``, ``Z = K - w^2 M + i w D``: multiplying by ``(i w Q)^H``
    and taking the real part, ``Re((i w Q)^H h) / 2 = w^2 Q^H D_s Q / 2 + w
    Im(Q^H K_a Q) / 2`` (D_s the symmetric part of D, K_a the skew part of
    K); the mass does no net work over a cycle.

    Returns
    -------
    float
        |in - out| / |in|.
    """
    M, D, K = (np.asarray(a, dtype=float) for a in (M, D, K))
    h = np.asarray(h, dtype=float)
    w = 2 * np.pi * frequency_hz
    Q = harmonic_response(M, D, K, h, [frequency_hz])[0]
    power_in = 0.5 * np.real(np.conj(1j * w * Q) @ h)
    damping_sym = stability.symmetric_part(D)
    skew = 0.5 * (K - K.T)
    power_out = 0.5 * w**2 * np.real(np.conj(Q) @ damping_sym @ Q) + 0.5 * w * np.imag(np.conj(Q) @ skew @ Q)
    return float(abs(power_in - power_out) / abs(power_in))


def mirrored_input(model_input):
    """The mirror image of a model input (z reversed in the model frame): bodies, markers, elements, load."""
    mirrored = dict(model_input)
    mirrored["bodies"] = {
        name: {
            "mass": body["mass"],
            "center_of_mass": earside.mirror_point(body["center_of_mass"]).tolist(),
            "inertia": earside.mirror_tensor(body["inertia"]).tolist(),
        }
        for name, body in model_input["bodies"].items()
    }
    mirrored["markers"] = {name: earside.mirror_point(p).tolist() for name, p in model_input["markers"].items()}
    mirrored["elements"] = [
        {
            **e,
            "stiffness": earside.mirror_element_matrix(assembly.element_matrix(e["stiffness"], "s")).tolist(),
            "damping": earside.mirror_element_matrix(assembly.element_matrix(e["damping"], "d")).tolist(),
        }
        for e in model_input["elements"]
    ]
    excitation = dict(model_input["excitation"])
    excitation["direction"] = earside.mirror_point(excitation["direction"]).tolist()
    mirrored["excitation"] = excitation
    return mirrored


def numerical_rows(model_input, model_document, steady):
    section = "numerical consistency"
    M, D, K, h = (np.asarray(model_document[k], dtype=float) for k in ("M", "D", "K", "h"))
    rows = []
    for name, result in steady["outputs"].items():
        rows.append(
            row(
                section,
                f"time response: steady {name} amplitude against the frequency response",
                float(f"{result['relative_difference']:.3g}"),
                0,
                f"<= {STEADY_RTOL}",
                "scipy solve_ivp (DOP853)",
                "pass" if result["relative_difference"] <= STEADY_RTOL else "fail",
            )
        )
    residual = eigen_residual(M, D, K)
    rows.append(
        row(
            section,
            "eigenpair residuals (undamped pencil and state matrix)",
            float(f"{residual:.3g}"),
            0,
            f"<= {EIGEN_RTOL:g}",
            "LAPACK (scipy.linalg.eig, numpy.linalg.eig)",
            "pass" if residual <= EIGEN_RTOL else "fail",
            note="||A v - lambda v|| / (||A|| ||v||), worst pair",
        )
    )
    frequency = model_document["excitation"]["frequency_Hz"]
    balance = power_balance(M, D, K, h, frequency)
    rows.append(
        row(
            section,
            f"power balance in steady state at {frequency:g} Hz",
            float(f"{balance:.3g}"),
            0,
            f"<= {POWER_RTOL:g}",
            "energy: power in = damping loss + circulatory work",
            "pass" if balance <= POWER_RTOL else "fail",
            note="Re((i w Q)^H h)/2 against w^2 Q^H D_s Q/2 + w Im(Q^H K_a Q)/2",
        )
    )
    mirror = assembly.assemble(mirrored_input(model_input))
    ours = undamped_modes(M, K)["frequencies_hz"]
    theirs = undamped_modes(mirror["M"], mirror["K"])["frequencies_hz"]
    difference = float(np.max(np.abs(theirs - ours) / ours))
    rows.append(
        row(
            section,
            "the mirror image of the model has the same eigenfrequencies",
            float(f"{difference:.3g}"),
            0,
            f"<= {MIRROR_RTOL:g}",
            "symmetry (pipeline.anatomy.earside: T K T, S I S, S p)",
            "pass" if difference <= MIRROR_RTOL else "fail",
        )
    )
    return rows
