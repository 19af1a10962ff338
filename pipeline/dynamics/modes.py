"""Modes of the linear 9-DOF model  M q'' + D q' + K q = 0: undamped and damped eigenproblems.

The undamped modes (the pencil ``K v = w^2 M v``) and the damped modes (the
poles of the state matrix) of the model that
:func:`pipeline.dynamics.assembly.assemble` builds (docs/design.md, stage 07
"check"), and the phase normalization of a mode shape.

Conventions
-----------
* q is in the order of :data:`pipeline.dynamics.assembly.COORDINATES` (m for
  translations, rad for rotations); M, D, K, h in SI (docs/design.md).
* K (and D) need not be symmetric: the annular ligament of seed Table 4.6 is
  not. Nothing here symmetrizes them; eigenvalues that come out complex or
  negative are reported, never dropped.
* Mode shapes are rows ``(n_modes, 9)``, complex, normalized by
  :func:`normalize_shape` (largest component real positive, unit 2-norm).
  The 2-norm mixes m and rad, so the "largest component" is in practice a
  rotation (an ossicle's lever arms are about 1e-3 m); only the direction of
  the shape means anything.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

if TYPE_CHECKING:
    import numpy.typing as npt
    from collections.abc import Sequence

#: |Im(w^2)| / |w^2| above which an undamped eigenvalue counts as complex;
#: a genuinely real eigenvalue of a real pencil comes out of LAPACK with an
#: imaginary part of exactly 0, so this only guards against rounding in a
#: nearly defective pair.
COMPLEX_RTOL = 1e-8
#: |pole| / largest |pole| below which a pole counts as zero (a free
#: rigid-body motion). A zero pole of the state matrix is defective (a Jordan
#: block: q = a + b t), and rounding splits it by about sqrt(eps) * |A|, so
#: this is far above sqrt(eps) = 1.5e-8 and far below any real mode (1e-6 of
#: a 10 kHz mode is 0.01 Hz).
ZERO_RTOL = 1e-6
#: The same for the undamped w^2: the square of ZERO_RTOL, the same frequency
#: ratio. A zero w^2 of the pencil (K, M) is not defective, so rounding leaves
#: it at about eps * max|w^2|, well below this.
ZERO_RTOL_W2 = ZERO_RTOL**2


# --- shapes ---------------------------------------------------------------------------------


def normalize_shape(shape: npt.ArrayLike) -> npt.NDArray[np.complex128]:
    """A mode shape made unique: :func:`phase_normalized` (largest component real positive), then unit 2-norm.

    ``shape * exp(-i phi_k) / |shape|``, (n,) complex, for a real or complex
    (n,) ``shape``; a zero vector stays zero.
    """
    shape = np.asarray(shape, dtype=np.complex128)
    norm = np.linalg.norm(shape)
    if norm == 0.0:
        return shape.copy()
    return phase_normalized(shape) / norm


def phase_normalized(shape: npt.ArrayLike) -> npt.NDArray[np.complex128]:
    """A mode shape turned so that its largest component is real and positive (length unchanged).

    Eigenvectors are defined only up to a complex factor; fixing the phase of
    the largest component (not of, say, the first) keeps it away from zero.
    Unlike :func:`normalize_shape` this keeps the scale, so that a physical
    response (m/N, ...) keeps its meaning.

    Parameters
    ----------
    shape : (n,) array_like, real or complex

    Returns
    -------
    (n,) complex
        ``shape * exp(-i phi_k)`` with k the index of the largest
        ``|shape_k|`` (the first such index on a tie) and phi_k its phase,
        component k made exactly real; a zero vector stays zero.
    """
    shape = np.asarray(shape, dtype=np.complex128)
    largest = int(np.argmax(np.abs(shape)))
    if shape[largest] == 0:
        return shape.copy()
    turned = shape * (np.conj(shape[largest]) / abs(shape[largest]))
    turned[largest] = turned[largest].real
    return turned


def _normalized_rows(vectors: np.ndarray):
    """Columns of an eigenvector matrix (n, m) as normalized rows (m, n)."""
    return np.array([normalize_shape(column) for column in np.asarray(vectors).T]).reshape(-1, vectors.shape[0])


# --- eigenanalysis --------------------------------------------------------------------------


def undamped_modes(
    M: npt.ArrayLike, K: npt.ArrayLike, complex_rtol: float = COMPLEX_RTOL, zero_rtol: float = ZERO_RTOL_W2
) -> dict:
    """Undamped modes: the general eigenproblem ``K v = w^2 M v``.

    Parameters
    ----------
    M : (n, n) array_like
        Mass matrix (kg, kg*m^2 by block), symmetric positive definite.
    K : (n, n) array_like
        Stiffness matrix (N/m, N/rad, N, N*m/rad by block); may be non-symmetric.
    complex_rtol : float
        An eigenvalue with ``|Im w^2| > complex_rtol |w^2|`` is complex.
    zero_rtol : float
        An eigenvalue with ``|w^2| <= zero_rtol max|w^2|`` is zero.

    Returns
    -------
    dict
        ``frequencies_hz`` ((n,) float, ascending): ``sqrt(|w^2|) / (2 pi)``;
        ``eigenvalues_rad2_s2`` ((n,) complex): w^2 in the same order;
        ``shapes`` ((n, n) complex): row k is the normalized eigenvector of
        eigenvalue k (real for a real eigenvalue); ``status`` (list of n
        str): ``"real"`` (real and positive: an oscillation),
        ``"complex"`` (a non-symmetric K can give a flutter pair),
        ``"negative"`` (real and negative: statically unstable), ``"zero"``
        (a free rigid-body motion); ``complex``, ``negative``, ``zero``
        ((n,) bool masks of the same); ``note`` (str, one line saying which
        eigenvalues are not real and positive). None is dropped: every
        eigenvalue is in the arrays, the flags say what it is.
    """
    M = np.asarray(M, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    # scipy's general eig (QZ) works on the pencil directly: no M^-1 K, and no
    # symmetry assumed, so a non-symmetric K keeps its complex eigenvalues.
    eigenvalues, vectors = scipy.linalg.eig(K, M)
    order, eigenvalues = _ascending(eigenvalues)
    vectors = vectors[:, order]
    moduli = np.abs(eigenvalues)
    scale = moduli.max() if moduli.size and moduli.max() > 0 else 1.0
    zero = moduli <= zero_rtol * scale
    complex_ = ~zero & (np.abs(eigenvalues.imag) > complex_rtol * moduli)
    negative = ~zero & ~complex_ & (eigenvalues.real < 0)
    status = [
        "zero" if z else "complex" if c else "negative" if n else "real" for z, c, n in zip(zero, complex_, negative)
    ]
    return {
        "frequencies_hz": np.sqrt(moduli) / (2 * np.pi),
        "eigenvalues_rad2_s2": eigenvalues,
        "shapes": _normalized_rows(vectors),
        "status": status,
        "complex": complex_,
        "negative": negative,
        "zero": zero,
        "note": _undamped_note(eigenvalues, status),
    }


def _ascending(values: npt.ArrayLike, rtol: float = 1e-10):
    """Order by modulus, a conjugate pair negative imaginary part first, and made exactly conjugate.

    The QZ algorithm returns the two members of a pair as alpha / beta with
    slightly different beta, so their moduli differ in the last bits; sorting
    on the modulus alone would order a pair by rounding noise (and could put a
    frequency one ulp below its predecessor).

    Returns
    -------
    order : (n,) int
    values : (n,) complex
        ``values[order]``, each pair replaced by its mean ``(a + conj(b)) / 2``
        and the conjugate of that (a change in the last bits).
    """
    values = np.asarray(values, dtype=np.complex128)
    order = list(np.argsort(np.abs(values), kind="stable"))
    ordered = values[order]
    k = 0
    while k < len(order) - 1:
        a, b = ordered[k], ordered[k + 1]
        if a.imag != 0 and abs(a - np.conj(b)) <= rtol * abs(a):
            mean = 0.5 * (a + np.conj(b))
            lower = mean if mean.imag < 0 else np.conj(mean)
            if a.imag > 0:
                order[k], order[k + 1] = order[k + 1], order[k]
            ordered[k], ordered[k + 1] = lower, np.conj(lower)
            k += 2
        else:
            k += 1
    return np.array(order, dtype=int), ordered


def _undamped_note(eigenvalues: npt.ArrayLike, status: Sequence[str]):
    n = len(status)
    odd = [(k, s) for k, s in enumerate(status) if s != "real"]
    if not odd:
        return f"all {n} eigenvalues w^2 of K v = w^2 M v are real and positive"
    parts = []
    for kind, meaning in (
        ("complex", "complex (non-symmetric K; a flutter pair)"),
        ("negative", "real and negative (statically unstable)"),
        ("zero", "zero (free rigid-body motion)"),
    ):
        which = [k for k, s in odd if s == kind]
        if which:
            values = ", ".join(f"{eigenvalues[k].real:.4g}{eigenvalues[k].imag:+.4g}j" for k in which)
            parts.append(f"{len(which)} {meaning}: w^2 = {values} rad^2/s^2")
    return f"of {n} eigenvalues w^2, " + "; ".join(parts)


def state_matrix(M: npt.ArrayLike, D: npt.ArrayLike, K: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """First-order form ``x' = A x`` of the free model, ``x = [q; q']``.

    Parameters
    ----------
    M, D, K : (n, n) array_like
        SI; D and K may be non-symmetric.

    Returns
    -------
    (2n, 2n) float
        ``[[0, I], [-M^-1 K, -M^-1 D]]``.
    """
    M = np.asarray(M, dtype=np.float64)
    n = M.shape[0]
    # One factorization of M for both products.
    both = np.linalg.solve(M, np.hstack([np.asarray(K, dtype=np.float64), np.asarray(D, dtype=np.float64)]))
    inverse_k, inverse_d = both[:, :n], both[:, n:]
    return np.block([[np.zeros((n, n)), np.eye(n)], [-inverse_k, -inverse_d]])


def damped_modes(
    M: npt.ArrayLike, D: npt.ArrayLike, K: npt.ArrayLike, zero_rtol: float = ZERO_RTOL, real_rtol: float = 1e-9
) -> dict:
    """Damped modes: the poles of the state matrix A = [[0, I], [-M^-1 K, -M^-1 D]].

    Parameters
    ----------
    M, D, K : (n, n) array_like
        Mass (kg, kg*m^2), damping (N*s/m ...) and stiffness (N/m ...)
        matrices; D and K may be non-symmetric.
    zero_rtol : float
        A pole with ``|lambda| <= zero_rtol max|lambda|`` is a zero pole (a
        free rigid-body motion), kept apart from the modes.
    real_rtol : float
        A pole with ``|Im lambda| <= real_rtol |lambda|`` is real.

    Returns
    -------
    dict
        One entry per mode, sorted by natural frequency: each complex
        conjugate pair gives one mode (its pole with positive imaginary
        part); each real pole (an overdamped motion, or an unstable
        divergence) gives one mode of its own.

        ``poles`` ((m,) complex, 1/s), ``natural_frequencies_hz`` ((m,):
        ``|lambda| / (2 pi)``), ``damping_ratios`` ((m,): ``-Re lambda /
        |lambda|``; 1 for a decaying real pole, negative for an unstable
        pole), ``decay_rates_1_s`` ((m,): ``-Re lambda``), ``shapes`` ((m, n)
        complex: the displacement part q of the eigenvector, normalized by
        :func:`normalize_shape`), ``kinds`` (list of m str: "oscillatory" or
        "real"), ``unstable`` ((m,) bool: ``Re lambda > 0``), ``zero_poles``
        ((k,) complex: the poles at zero, as computed), ``all_poles`` ((2n,)
        complex: every eigenvalue of A, as computed, for the record).
    """
    A = state_matrix(M, D, K)
    n = A.shape[0] // 2
    # numpy's eig (LAPACK geev) balances A first, which matters here: the
    # lower blocks are ~1e8 (w^2) against the identity's 1.
    poles, vectors = np.linalg.eig(A)
    # numpy returns real arrays when every eigenvalue happens to be real.
    poles, vectors = poles.astype(np.complex128), vectors.astype(np.complex128)
    moduli = np.abs(poles)
    scale = moduli.max() if moduli.size and moduli.max() > 0 else 1.0
    zero = moduli <= zero_rtol * scale
    real = ~zero & (np.abs(poles.imag) <= real_rtol * moduli)
    # Of a conjugate pair keep the member with Im > 0; a real matrix gives its
    # pairs exactly conjugate, so this keeps exactly one per pair.
    keep = ~zero & (real | (poles.imag > 0))
    kept = np.flatnonzero(keep)
    kept = kept[np.lexsort((poles[kept].imag, moduli[kept]))]
    selected = poles[kept].copy()
    selected[real[kept]] = selected[real[kept]].real + 0j
    selected_moduli = np.abs(selected)
    return {
        "poles": selected,
        "natural_frequencies_hz": selected_moduli / (2 * np.pi),
        "damping_ratios": -selected.real / selected_moduli,
        "decay_rates_1_s": -selected.real,
        "shapes": _normalized_rows(vectors[:n, kept]),
        "kinds": ["real" if r else "oscillatory" for r in real[kept]],
        "unstable": selected.real > 0,
        "zero_poles": poles[zero],
        "all_poles": poles,
    }


def batched_undamped_frequencies(
    M: npt.ArrayLike, K: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
    """Batched undamped frequencies, Hz, ascending (S, 9), and whether each w^2 is real and positive.

    The pencil scaled to a unit mass diagonal, reduced by the Cholesky factor
    L of M: the eigenvalues of ``L^-1 K L^-T`` (general: K need not be
    symmetric) are the w^2 of ``K v = w^2 M v``; frequencies are
    ``sqrt(|w^2|) / (2 pi)`` in the order of ``|w^2|``, as
    :func:`undamped_modes` gives them; for S models at once (:mod:`pipeline.inference.batched`).
    """
    scale = 1.0 / np.sqrt(np.diagonal(M, axis1=-2, axis2=-1))
    outer = scale[:, :, None] * scale[:, None, :]
    L = np.linalg.cholesky(M * outer)
    left = np.linalg.solve(L, K * outer)  # L^-1 K
    reduced = np.swapaxes(np.linalg.solve(L, np.swapaxes(left, -1, -2)), -1, -2)  # L^-1 K L^-T
    w2 = np.linalg.eigvals(reduced)
    order = np.argsort(np.abs(w2), axis=-1, kind="stable")
    w2 = np.take_along_axis(w2, order, axis=-1)
    modulus = np.abs(w2)
    real = (np.abs(w2.imag) <= COMPLEX_RTOL * modulus) & (w2.real > 0)
    return np.sqrt(modulus) / (2 * np.pi), real
