"""Passivity and static stability of the chain and of its parts.

A force element whose stiffness K_e has a symmetric part that is not positive
semi-definite can deliver energy: for some relative motion e the work
``1/2 e^T K_e e`` it stores is negative. The same holds for a damping matrix
(``e'^T C_e e'`` is the power it dissipates). Such an element is **not
passive**. The assembled ``K = sum G^T K_e G`` is passive when every element
is (a congruence keeps semi-definiteness), and may be even when one is not.

A model is **statically stable** when no static load makes it diverge: every
eigenvalue w^2 of ``K v = w^2 M v`` that is real is positive. A non-symmetric
K may also give complex pairs of w^2 (flutter); those are listed apart, since
damping decides whether they grow.

The **isolated stapes** is the stapes with every element joining it to the
MIC removed (the incudo-stapedial joint): only the annular ligament, the
stapedius muscle and the cochlear load hold it. It must be stable on its own,
and its static stiffness is what a stapes-mobility measurement on a
disarticulated chain measures (:func:`isolated_stapes_stiffness`).

Eigenvalues of a symmetric part mix units (N/m with N*m/rad); passivity does
not depend on them, but the tolerance does, so the test is made on the matrix
scaled by its diagonal, ``S^-1/2 A S^-1/2`` (a congruence, which keeps the
signs of the eigenvalues), and the smallest eigenvalue of the unscaled
symmetric part is reported beside it in SI.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..core.errors import warn
from . import assembly
from .modes import damped_modes

if TYPE_CHECKING:
    import os

    import numpy.typing as npt

#: The smallest eigenvalue of the diagonally scaled symmetric part (whose
#: diagonal is 1) above which a matrix counts as passive: rounding of a
#: semi-definite matrix assembled from entries of 1e-5 to 1e3 stays near 1e-14.
PASSIVE_RTOL = 1e-10

#: |Im w^2| / |w^2| below which an eigenvalue of the pencil counts as real.
REAL_RTOL = 1e-8


def symmetric_part(matrix: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``(A + A^T) / 2``."""
    matrix = np.asarray(matrix, dtype=np.float64)
    return 0.5 * (matrix + matrix.T)


def passivity(matrix: npt.ArrayLike) -> dict:
    """Whether a stiffness or damping matrix is passive (symmetric part positive semi-definite).

    Parameters
    ----------
    matrix : (n, n) or (n,) array_like
        SI; a 6-vector is a diagonal (seed eq. 4.4).

    Returns
    -------
    dict
        ``passive`` (bool), ``min_eigenvalue`` (smallest eigenvalue of the
        symmetric part, SI, mixed units), ``min_eigenvalue_scaled`` (of the
        symmetric part scaled to a unit diagonal; rows and columns with a zero
        diagonal are scaled by 1), ``symmetric`` (bool: A equals its
        transpose), ``components`` (the indices the element acts on: rows
        and columns that are all zero are left out, so the annular
        ligament's 6x6 is judged on its 3x3 over y, alpha, gamma).
    """
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.ndim == 1:
        matrix = np.diag(matrix)
    symmetric = bool(np.array_equal(matrix, matrix.T))
    # Only the components the element acts on: the annular ligament's 3x3 over
    # (y, alpha, gamma) inside its 6x6, not the exact zeros around it.
    support = np.flatnonzero(np.any(matrix != 0, axis=0) | np.any(matrix != 0, axis=1))
    if support.size == 0:
        return {
            "passive": True,
            "min_eigenvalue": 0.0,
            "min_eigenvalue_scaled": 0.0,
            "symmetric": True,
            "components": [],
        }
    matrix = matrix[np.ix_(support, support)]
    sym = symmetric_part(matrix)
    diagonal = np.abs(np.diag(sym))
    scale = 1.0 / np.sqrt(np.where(diagonal > 0, diagonal, 1.0))
    # Row then column (not the outer product, whose 1/d_i for a denormal diagonal overflows): an entry that
    # still overflows is one far beyond sqrt(d_i d_j), which no positive semi-definite matrix has; it is held
    # at 1e300, which keeps the verdict (not passive) and the record finite.
    with np.errstate(over="ignore", invalid="ignore"):
        scaled = (sym * scale[:, None]) * scale[None, :]
    scaled = np.nan_to_num(scaled, nan=0.0, posinf=1e300, neginf=-1e300)
    lowest_scaled = float(np.linalg.eigvalsh(scaled).min())
    return {
        "passive": bool(lowest_scaled >= -PASSIVE_RTOL),
        "min_eigenvalue": float(np.linalg.eigvalsh(sym).min()),
        "min_eigenvalue_scaled": lowest_scaled,
        "symmetric": symmetric,
        "components": support.tolist(),
    }


def static_stability(K: npt.ArrayLike, M: npt.ArrayLike) -> dict:
    """Whether ``M q'' + K q = 0`` has no divergent static motion.

    Parameters
    ----------
    K, M : (n, n) array_like
        Stiffness (may be non-symmetric) and mass (symmetric positive definite), SI.

    Returns
    -------
    dict
        ``stable`` (bool: every real eigenvalue w^2 of ``K v = w^2 M v`` is
        positive and none is zero), ``eigenvalues_rad2_s2`` ([re, im] pairs,
        ascending by modulus), ``divergent`` (how many are real and <= 0),
        ``flutter`` (how many are complex), ``lowest_real_rad2_s2`` (the
        smallest real eigenvalue, or None), ``note`` (one line).
    """
    import scipy.linalg  # lazy: scipy.linalg (docs/design.md, Import costs)

    K = np.asarray(K, dtype=np.float64)
    M = np.asarray(M, dtype=np.float64)
    values = scipy.linalg.eigvals(K, M)
    values = values[np.argsort(np.abs(values), kind="stable")]
    moduli = np.abs(values)
    real = np.abs(values.imag) <= REAL_RTOL * np.where(moduli > 0, moduli, 1.0)
    scale = moduli.max() if moduli.size and moduli.max() > 0 else 1.0
    divergent = real & (values.real <= 1e-12 * scale)
    lowest = float(values.real[real].min()) if real.any() else None
    count, flutter = int(divergent.sum()), int((~real).sum())
    if count:
        note = f"statically unstable: {count} real eigenvalue(s) w^2 <= 0 (lowest {lowest:.4g} rad^2/s^2)"
    else:
        note = "statically stable: every real eigenvalue w^2 is positive"
    if flutter:
        note += f"; {flutter} complex eigenvalue(s) (flutter, decided by the damping)"
    return {
        "stable": count == 0,
        "eigenvalues_rad2_s2": [[float(v.real), float(v.imag)] for v in values],
        "divergent": count,
        "flutter": flutter,
        "lowest_real_rad2_s2": lowest,
        "note": note,
    }


def dynamic_stability(M: npt.ArrayLike, D: npt.ArrayLike, K: npt.ArrayLike) -> dict:
    """Whether every pole of ``M q'' + D q' + K q = 0`` decays (Re lambda < 0): flutter included.

    Returns
    -------
    dict
        ``stable`` (bool), ``largest_real_part_1_s``, ``note`` (one line).
    """
    modes = damped_modes(M, D, K)
    poles = np.concatenate([modes["poles"], modes["zero_poles"]])
    largest = float(poles.real.max()) if poles.size else -np.inf
    stable = bool(largest < 0)
    note = (
        f"every pole decays (largest Re lambda {largest:.4g} 1/s)"
        if stable
        else f"a pole grows or does not decay (Re lambda {largest:.4g} 1/s): no steady state"
    )
    return {"stable": stable, "largest_real_part_1_s": largest, "note": note}


def _joins_mic_and_stapes(element: dict):
    return {element["body_a"], element["body_b"]} == {"MIC", "stapes"}


def isolated_stapes_input(model_input: dict) -> dict:
    """The model input with every MIC-stapes element (the incudo-stapedial joint) removed."""
    reduced = dict(model_input)
    reduced["elements"] = [e for e in model_input["elements"] if not _joins_mic_and_stapes(e)]
    return reduced


#: Rows and columns of the stapes' coordinates (y, alpha, gamma) in q.
STAPES_COLUMNS = [index for index in assembly.BODY_COLUMNS["stapes"] if index is not None]


def isolated_stapes_matrices(model_input: dict) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """K (3x3) and M (3x3) of the isolated stapes over (y, alpha, gamma), SI."""
    result = assembly.assemble(isolated_stapes_input(model_input))
    block = np.ix_(STAPES_COLUMNS, STAPES_COLUMNS)
    return result["K"][block], result["M"][block]


def isolated_stapes_stiffness(model_input: dict, marker: str = "KAS") -> float:
    """Static stiffness of the isolated stapes: force along y at a point of it over that point's y displacement, N/m.

    Parameters
    ----------
    model_input : dict
        The model input of docs/design.md (SI).
    marker : str
        Where the load is applied and the displacement measured; default KAS,
        the stapes head where the incus joins it (a stapes-mobility
        measurement loads the disarticulated stapes there).

    Returns
    -------
    float
        N/m; negative or infinite when the isolated stapes is unstable or
        not held in y.
    """
    K_s, _ = isolated_stapes_matrices(model_input)
    body = model_input["bodies"]["stapes"]
    jacobian = assembly.body_point_jacobian("stapes", body["center_of_mass"], model_input["markers"][marker])
    row = jacobian[1, STAPES_COLUMNS]  # y displacement of the point per (y, alpha, gamma)
    try:
        compliance = float(row @ np.linalg.solve(K_s, row))
    except np.linalg.LinAlgError:
        return float("inf")
    return 1.0 / compliance if compliance != 0 else float("inf")


def problems_line(credibility: dict) -> str | None:
    """One line naming what is not passive or not stable, or None (for stderr and the report)."""
    parts = []
    if credibility["not_passive"]:
        parts.append(
            "the model is not passive: "
            + ", ".join(credibility["not_passive"])
            + " (symmetric part not positive semi-definite)"
        )
    unstable = [name.replace("_", " ") for name, r in credibility["static_stability"].items() if not r["stable"]]
    if unstable:
        parts.append("statically unstable: " + ", ".join(unstable))
    if "dynamic_stability" in credibility and not credibility["dynamic_stability"]["stable"]:
        parts.append("a pole grows: " + credibility["dynamic_stability"]["note"])
    return "; ".join(parts) or None


def chain_credibility(model_input: dict, model_document: dict | None = None) -> dict:
    """Passivity of every element and of K and D, static stability of the chain and of the isolated stapes.

    Parameters
    ----------
    model_input : dict
        The model input (SI).
    model_document : dict, optional
        Its assembled model (``M``, ``D``, ``K``); assembled here when not given.

    Returns
    -------
    dict
        ``elements``: name -> {``stiffness``: :func:`passivity`, ``damping``:
        :func:`passivity`}; ``K``, ``D``: :func:`passivity` of the assembled
        matrices; ``static_stability``: ``chain`` and ``isolated_stapes``
        (:func:`static_stability`); ``not_passive`` (list of the names of
        what is not passive: elements as "name stiffness", and "K", "D").
    """
    if model_document is None:
        model_document = assembly.assemble(model_input)
    elements = {}
    not_passive = []
    for element in model_input["elements"]:
        entry = {
            part: passivity(assembly.element_matrix(element[part], f"element {element['name']!r} {part}"))
            for part in ("stiffness", "damping")
        }
        elements[element["name"]] = entry
        not_passive += [f"{element['name']} {part}" for part, result in entry.items() if not result["passive"]]
    K, D, M = (np.asarray(model_document[key], dtype=np.float64) for key in ("K", "D", "M"))
    assembled = {"K": passivity(K), "D": passivity(D)}
    not_passive += [name for name, result in assembled.items() if not result["passive"]]
    K_s, M_s = isolated_stapes_matrices(model_input)
    return {
        "elements": elements,
        **assembled,
        "static_stability": {"chain": static_stability(K, M), "isolated_stapes": static_stability(K_s, M_s)},
        "dynamic_stability": dynamic_stability(M, D, K),
        "not_passive": not_passive,
    }


def model_credibility(model_document: dict, model_input: dict | None = None) -> tuple[dict, dict, str | None]:
    """The passivity and static stability of an assembled model, with the chain's parts where its input is known.

    Parameters
    ----------
    model_document : dict
        ``M``, ``D``, ``K`` (9x9).
    model_input : dict, optional
        Its model input; with it every element is tested and the isolated
        stapes too (:func:`chain_credibility`), without it only K, D and the chain.

    Returns
    -------
    passivity : dict
        ``K``, ``D`` (:func:`passivity`) and, with the model input,
        ``elements`` (per element ``stiffness`` and ``damping``).
    static : dict
        ``chain`` (and ``isolated_stapes``): :func:`static_stability`.
    line : str or None
        :func:`problems_line`: what is not passive or not stable.
    """
    matrices = {key: np.asarray(model_document[key], dtype=float) for key in ("M", "D", "K")}
    passive = {name: passivity(matrices[name]) for name in ("K", "D")}
    static = {"chain": static_stability(matrices["K"], matrices["M"])}
    if model_input is not None:
        credibility = chain_credibility(model_input, matrices)
        passive["elements"] = credibility["elements"]
        static = credibility["static_stability"]
        line = problems_line(credibility)
    else:
        not_passive = [name for name, result in passive.items() if not result["passive"]]
        line = problems_line({"not_passive": not_passive, "static_stability": static})
    return passive, static, line


def element_passivity(credibility: dict) -> dict:
    """Per element, the passivity of its stiffness and damping, as ``model.json`` and ``analyze --json`` give it.

    Parameters
    ----------
    credibility : dict
        :func:`chain_credibility`.

    Returns
    -------
    dict
        Element name -> ``stiffness``, ``damping`` -> ``passive``, ``min_eigenvalue`` (SI, mixed units),
        ``min_eigenvalue_scaled`` (:func:`passivity`).
    """
    keys = ("passive", "min_eigenvalue", "min_eigenvalue_scaled")
    return {
        name: {part: {key: result[key] for key in keys} for part, result in entry.items()}
        for name, entry in credibility["elements"].items()
    }


def warned_element_passivity(model_input: dict, assembled: dict, where: os.PathLike | str) -> dict:
    """:func:`element_passivity` of the chain, after one line on stderr naming what is not passive or not stable
    (:func:`problems_line`)."""
    credibility = chain_credibility(model_input, assembled)
    line = problems_line(credibility)
    if line:
        warn(line, where)
    return element_passivity(credibility)
