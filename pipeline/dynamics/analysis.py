"""Analysis of the linear 9-DOF model  M q'' + D q' + K q = h sin(2 pi f t).

Eigenanalysis, frequency response and time response of the model that
:func:`pipeline.dynamics.assembly.assemble` builds (docs/design.md, stage 07 "check"), and a
classification of a mode by what a middle-ear researcher looks at: how much
of the footplate's motion is piston rather than rocking, where the MIC's
instantaneous screw axis lies relative to the seed's hinge KH5-KA1, and the
dynamic lever ratio umbo / incus tip.

Conventions
-----------
* q is in the order of :data:`pipeline.dynamics.assembly.COORDINATES` (m for
  translations, rad for rotations); M, D, K, h in SI (docs/design.md).
* h carries the force amplitude a (h = G_exc^T [a d; 0]); the right-hand side
  is ``h sin(w t)``. Responses "per newton" use ``h / a``.
* A complex amplitude Q (a "phasor") stands for the real motion
  ``q(t) = Im(Q exp(i w t)) = Re(Q) sin(w t) + Im(Q) cos(w t)``, i.e. its
  phase is measured against the force ``sin(w t)``: ``Q = H(w) h`` with
  ``H(w) = (K - w^2 M + i w D)^-1``.
* K (and D) need not be symmetric: the annular ligament of seed Table 4.6 is
  not. Nothing here symmetrizes them; eigenvalues that come out complex or
  negative are reported, never dropped.
* Mode shapes are rows ``(n_modes, 9)``, complex, normalized by
  :func:`normalize_shape` (largest component real positive, unit 2-norm).
  The 2-norm mixes m and rad, so the "largest component" is in practice a
  rotation (an ossicle's lever arms are about 1e-3 m); only the direction of
  the shape means anything.
"""

import numpy as np
import scipy.integrate
import scipy.linalg

from . import assembly
from ..core.errors import UserError

#: Default frequency grid of the frequency response: log-spaced, Hz.
F_MIN_HZ, F_MAX_HZ, N_FREQUENCIES = 100.0, 20_000.0, 2000

#: Footplate half-length (along x) and half-width (along z), m, of the rim used
#: for the rocking motion: a human footplate is about 3.0 mm x 1.4 mm.
FOOTPLATE_HALF_LENGTH_M = 1.5e-3
FOOTPLATE_HALF_WIDTH_M = 0.7e-3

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
ZERO_RTOL_W2 = ZERO_RTOL ** 2

#: A mode is called "stapes piston" when the footplate's piston motion is at
#: least this share of piston + rim rocking ...
PISTON_SHARE_MIN = 0.5
#: ... and "MIC hinge about KH5-KA1" when its screw axis is within this angle
#: of the line KH5-KA1 ...
HINGE_ANGLE_MAX_DEG = 30.0
#: ... and passes both KH5 and KA1 closer than this fraction of their distance.
HINGE_DISTANCE_MAX = 0.5

#: A body whose motion is below this fraction of the mode's largest motion
#: (rotations times the hinge length, so that m and rad compare) is still.
STILL_RTOL = 1e-9

#: Outputs of the frequency and time responses: name -> (body, marker, component
#: index of the displacement: 0 x, 1 y, 2 z). The umbo KH7 is carried by the
#: MIC, the footplate centre KAR by the stapes; y is the piston direction.
DEFAULT_OUTPUTS = {"umbo": ("MIC", "KH7", 1), "footplate": ("stapes", "KAR", 1)}


# --- shapes ---------------------------------------------------------------------------------


def normalize_shape(shape):
    """A mode shape made unique: largest component real positive, unit 2-norm.

    Parameters
    ----------
    shape : (n,) array_like, real or complex

    Returns
    -------
    (n,) complex
        ``shape * exp(-i phi_k) / |shape|`` with k the index of the largest
        ``|shape_k|`` (the first such index on a tie) and phi_k its phase; a
        zero vector stays zero.
    """
    shape = np.asarray(shape, dtype=np.complex128)
    largest = int(np.argmax(np.abs(shape)))
    norm = np.linalg.norm(shape)
    if norm == 0.0:
        return shape.copy()
    # Eigenvectors are defined only up to a complex factor; fixing the phase of
    # the largest component (not of, say, the first) keeps it away from zero.
    normalized = shape * (np.conj(shape[largest]) / abs(shape[largest])) / norm
    normalized[largest] = normalized[largest].real
    return normalized


def _normalized_rows(vectors):
    """Columns of an eigenvector matrix (n, m) as normalized rows (m, n)."""
    return np.array([normalize_shape(column) for column in np.asarray(vectors).T]).reshape(-1, vectors.shape[0])


# --- eigenanalysis --------------------------------------------------------------------------


def undamped_modes(M, K, complex_rtol=COMPLEX_RTOL, zero_rtol=ZERO_RTOL_W2):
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
    status = ["zero" if z else "complex" if c else "negative" if n else "real"
              for z, c, n in zip(zero, complex_, negative)]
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


def _ascending(values, rtol=1e-10):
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


def _undamped_note(eigenvalues, status):
    n = len(status)
    odd = [(k, s) for k, s in enumerate(status) if s != "real"]
    if not odd:
        return f"all {n} eigenvalues w^2 of K v = w^2 M v are real and positive"
    parts = []
    for kind, meaning in (("complex", "complex (non-symmetric K; a flutter pair)"),
                          ("negative", "real and negative (statically unstable)"),
                          ("zero", "zero (free rigid-body motion)")):
        which = [k for k, s in odd if s == kind]
        if which:
            values = ", ".join(f"{eigenvalues[k].real:.4g}{eigenvalues[k].imag:+.4g}j" for k in which)
            parts.append(f"{len(which)} {meaning}: w^2 = {values} rad^2/s^2")
    return f"of {n} eigenvalues w^2, " + "; ".join(parts)


def state_matrix(M, D, K):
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


def damped_modes(M, D, K, zero_rtol=ZERO_RTOL, real_rtol=1e-9):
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


# --- classification of a mode ---------------------------------------------------------------


def _geometry(model_input, names):
    """Marker positions (m) and body centres of gravity (m) from a model input."""
    markers = model_input["markers"]
    missing = [name for name in names if name not in markers]
    if missing:
        raise UserError(None, f"mode classification needs marker(s) {', '.join(missing)}, which the model input lacks")
    points = {name: np.asarray(markers[name], dtype=np.float64) for name in names}
    centers = {body: np.asarray(model_input["bodies"][body]["center_of_mass"], dtype=np.float64)
               for body in assembly.BODIES}
    return points, centers


def _peak_amplitude(phasors):
    """Largest displacement over a cycle of a complex vector amplitude.

    ``Re(U exp(i w t))`` traces an ellipse whose largest half-axis is the
    largest singular value of ``[Re U, Im U]``; for a real U that is ``|U|``.

    Parameters
    ----------
    phasors : (k,) complex
    """
    phasors = np.atleast_1d(np.asarray(phasors, dtype=np.complex128))
    return float(np.linalg.norm(np.stack([phasors.real, phasors.imag], axis=1), 2))


def screw_axis(u, theta, center, reference_from, reference_to):
    """Instantaneous screw (helical) axis of a small rigid motion, against a reference line.

    Parameters
    ----------
    u : (3,) float
        Translation of the body's centre of gravity, m.
    theta : (3,) float
        Rotation vector, rad.
    center : (3,) float
        The centre of gravity, m, model frame.
    reference_from, reference_to : (3,) float
        Two points of the reference line (the hinge KH5-KA1), m.

    Returns
    -------
    dict
        ``direction`` ([3], unit, ``theta / |theta|``), ``point_m`` ([3]:
        the point of the axis nearest the centre of gravity, ``c + theta x u
        / |theta|^2``), ``pitch_m_per_rad`` (translation along the axis per
        radian, ``theta . u / |theta|^2``), ``angle_to_reference_deg``
        (0-90: lines have no sense), ``distance_from_m`` and
        ``distance_to_m`` (of the two reference points from the axis), and
        ``distance_relative`` (the larger of the two over the reference
        length). All None when theta is zero (a pure translation: the axis is
        at infinity).
    """
    u, theta, center = (np.asarray(v, dtype=np.float64) for v in (u, theta, center))
    start, end = np.asarray(reference_from, dtype=np.float64), np.asarray(reference_to, dtype=np.float64)
    reference = end - start
    length = np.linalg.norm(reference)
    rotation = np.linalg.norm(theta)
    # A rotation too small to move the reference length by a part in 1e12 of
    # the translation leaves the axis undefined: a pure translation.
    if not rotation * length > 1e-12 * np.linalg.norm(u):
        keys = ("direction", "point_m", "pitch_m_per_rad", "angle_to_reference_deg",
                "distance_from_m", "distance_to_m", "distance_relative")
        return dict.fromkeys(keys)
    direction = theta / rotation
    point = center + np.cross(theta, u) / rotation ** 2
    cosine = abs(direction @ reference) / length

    def distance(p):
        return float(np.linalg.norm(np.cross(p - point, direction)))

    from_distance, to_distance = distance(start), distance(end)
    return {
        "direction": direction.tolist(),
        "point_m": point.tolist(),
        "pitch_m_per_rad": float(theta @ u / rotation ** 2),
        "angle_to_reference_deg": float(np.degrees(np.arccos(min(cosine, 1.0)))),
        "distance_from_m": from_distance,
        "distance_to_m": to_distance,
        "distance_relative": max(from_distance, to_distance) / length,
    }


def classify_mode(shape, model_input, footplate_half_length_m=FOOTPLATE_HALF_LENGTH_M,
                  footplate_half_width_m=FOOTPLATE_HALF_WIDTH_M, hinge=("KH5", "KA1"),
                  umbo="KH7", incus_tip="KAS", footplate="KAR"):
    """What a mode does: stapes piston vs rocking, the MIC's screw axis, the dynamic lever ratio.

    Parameters
    ----------
    shape : (9,) array_like, real or complex
        A mode shape (or any motion) in the order of
        :data:`pipeline.dynamics.assembly.COORDINATES`; its scale does not matter.
    model_input : dict
        The "Model input" of docs/design.md (only ``bodies`` ... ``center_of_mass``,
        m, and ``markers``, m, are used).
    footplate_half_length_m, footplate_half_width_m : float
        Half-axes of the footplate rim along x and z, m. These are
        parameters, not taken from markers (KS2, the stapedius insertion, lies
        on the stapes head, not on the rim); the defaults are a human
        footplate's (3.0 mm x 1.4 mm).
    hinge : (str, str)
        The markers of the reference hinge axis (seed: KH5-KA1).
    umbo, incus_tip, footplate : str
        Markers of the umbo and the incus tip (carried by the MIC) and of the
        footplate centre (carried by the stapes).

    Returns
    -------
    dict
        ``piston_share`` (0-1, None when the stapes is still; "still" is
        below :data:`STILL_RTOL` of the largest motion, rotations counted
        times the hinge length): ``P / (P + R)`` with P the footplate centre's
        displacement along y and R the largest y displacement of the
        elliptical rim (half-axes a along x, b along z, in the footplate's
        plane y = y_KAR) from the rocking alone, ``(gamma x - alpha z)`` over
        ``(x/a)^2 + (z/b)^2 = 1``; both are peak values over a cycle of the
        complex shape (magnitudes, for a real shape simply ``|.|``), so the
        share is independent of the phase normalization. 1 = pure piston,
        0 = pure rocking about the footplate centre.
        ``footplate_piston``, ``footplate_rocking`` (P and R, in the shape's
        units), ``rim_half_axes_m`` ([a, b]) and ``rim_half_axes_source``.
        ``screw_axis``: the MIC's instantaneous screw axis of the real part of
        the shape after :func:`normalize_shape` (the motion at the instant
        the largest component peaks), see :func:`screw_axis`, against the
        hinge; its distances renamed ``distance_<hinge[0]>_m``,
        ``distance_<hinge[1]>_m``.
        ``lever_ratio_dynamic``: peak displacement of the umbo over that of
        the incus tip (3-D, both carried by the MIC; magnitudes, i.e. peak
        over a cycle, phase-independent); None when the incus tip is still.
        The screw axis's entries are None when the MIC is still or only
        translates.
        ``lever_ratio_geometric``: :func:`pipeline.dynamics.assembly.lever_ratio` of the
        markers (distances from the hinge line), for comparison.
        ``label``: "stapes piston + MIC hinge about KH5-KA1" when
        ``piston_share >= PISTON_SHARE_MIN``, the axis angle
        ``<= HINGE_ANGLE_MAX_DEG`` and ``distance_relative <=
        HINGE_DISTANCE_MAX``; else a short description of what it is.
    """
    shape = normalize_shape(shape)
    if shape.shape != (assembly.N_COORDINATES,):
        raise ValueError(f"a mode shape has {assembly.N_COORDINATES} components, got shape {shape.shape}")
    points, centers = _geometry(model_input, (*hinge, umbo, incus_tip, footplate))
    length = float(np.linalg.norm(points[hinge[1]] - points[hinge[0]]))
    # m and rad made comparable: a rotation moves a point at the hinge length by
    # theta * length. A body moving less than STILL_RTOL of the largest motion
    # so measured is still (its "axis" or "share" would be rounding noise).
    rotations = np.array([unit == "rad" for unit in assembly.COORDINATE_UNITS])
    still = STILL_RTOL * np.abs(shape * np.where(rotations, length, 1.0)).max()

    # Footplate: piston at its centre against rocking of its rim.
    carried = assembly.body_point_jacobian("stapes", centers["stapes"], points[footplate]) @ shape
    alpha, gamma = shape[7], shape[8]
    a, b = float(footplate_half_length_m), float(footplate_half_width_m)
    # y displacement of a rim point (x, z) relative to the centre is gamma x - alpha z.
    piston = abs(carried[1])
    rocking = _peak_amplitude([gamma * a, -alpha * b])
    piston_share = piston / (piston + rocking) if piston + rocking > still else None

    # MIC: screw axis of the real motion after the phase normalization.
    mic_moves = np.abs(shape[0:3]).max() + length * np.abs(shape[3:6]).max() > still
    # A still MIC gets no axis (all None) rather than one through rounding noise.
    real = shape.real if mic_moves else np.zeros(assembly.N_COORDINATES)
    axis = screw_axis(real[0:3], real[3:6], centers["MIC"], points[hinge[0]], points[hinge[1]])
    axis[f"distance_{hinge[0]}_m"] = axis.pop("distance_from_m")
    axis[f"distance_{hinge[1]}_m"] = axis.pop("distance_to_m")

    def displacement(name):
        return (assembly.body_point_jacobian("MIC", centers["MIC"], points[name]) @ shape)[:3]

    umbo_motion, tip_motion = _peak_amplitude(displacement(umbo)), _peak_amplitude(displacement(incus_tip))
    dynamic = umbo_motion / tip_motion if tip_motion > still else None
    geometric = assembly.lever_ratio({name: points[name] for name in (*hinge, umbo, incus_tip)},
                                  axis_from=hinge[0], axis_to=hinge[1], umbo=umbo, incus_tip=incus_tip)["ratio"]
    return {
        "piston_share": None if piston_share is None else float(piston_share),
        "footplate_piston": float(piston),
        "footplate_rocking": float(rocking),
        "rim_half_axes_m": [a, b],
        "rim_half_axes_source": ("default: human footplate 3.0 x 1.4 mm" if
                                 (a, b) == (FOOTPLATE_HALF_LENGTH_M, FOOTPLATE_HALF_WIDTH_M) else "parameter"),
        "screw_axis": axis,
        "lever_ratio_dynamic": None if dynamic is None else float(dynamic),
        "lever_ratio_geometric": float(geometric),
        "label": _label(piston_share, axis, hinge, mic_moves),
    }


def _label(piston_share, axis, hinge, mic_moves):
    hinge_name = f"{hinge[0]}-{hinge[1]}"
    piston = piston_share is not None and piston_share >= PISTON_SHARE_MIN
    stapes = "stapes piston" if piston else ("stapes rocking" if piston_share is not None else "stapes still")
    if not mic_moves:
        mic = "MIC still"
    elif axis["direction"] is None:
        mic = "MIC translation"
    elif axis["angle_to_reference_deg"] <= HINGE_ANGLE_MAX_DEG and axis["distance_relative"] <= HINGE_DISTANCE_MAX:
        mic = f"MIC hinge about {hinge_name}"
    else:
        mic = (f"MIC rotation {axis['angle_to_reference_deg']:.0f} deg from {hinge_name}, "
               f"{axis['distance_relative']:.2g} x its length away")
    return f"{stapes} + {mic}"


# --- frequency response ---------------------------------------------------------------------


def frequency_grid(f_min_hz=F_MIN_HZ, f_max_hz=F_MAX_HZ, n=N_FREQUENCIES):
    """Log-spaced frequencies, Hz: (n,) float from f_min_hz to f_max_hz inclusive."""
    return np.geomspace(f_min_hz, f_max_hz, int(n))


def output_rows(model_input, outputs=None):
    """Rows c (9,) with ``output = c . q`` for displacements of points carried by a body.

    Parameters
    ----------
    model_input : dict
        The "Model input" of docs/design.md (``bodies`` centres and ``markers``, m).
    outputs : dict, optional
        Name -> (body, marker, component 0/1/2 for x/y/z); default
        :data:`DEFAULT_OUTPUTS` (umbo KH7 on the MIC and footplate centre KAR
        on the stapes, along y).

    Returns
    -------
    dict
        Name -> (9,) float, m per unit of q.
    """
    outputs = DEFAULT_OUTPUTS if outputs is None else outputs
    rows = {}
    for name, (body, marker, component) in outputs.items():
        if marker not in model_input["markers"]:
            raise UserError(None, f"output {name!r} needs marker {marker!r}, which the model input lacks")
        center = model_input["bodies"][body]["center_of_mass"]
        rows[name] = assembly.body_point_jacobian(body, center, model_input["markers"][marker])[component]
    return rows


def force_amplitude(h):
    """The force amplitude a (N) in h, for a force on the MIC: ``|h[0:3]|``.

    The MIC's translation rows of ``G_exc^T = J_MIC(P)^T`` are the identity,
    so they carry the force ``a d`` unchanged (the rotation rows get the
    moment). For a force on the stapes (x, z locked) this is not the
    amplitude: pass it explicitly.
    """
    amplitude = float(np.linalg.norm(np.asarray(h, dtype=np.float64)[:3]))
    if not amplitude > 0:
        raise ValueError("h has no force on the MIC's translations; pass amplitude_n explicitly")
    return amplitude


def _binary_scaling(M):
    """Powers of two near 1/sqrt(diag M): a scaling that adds no rounding.

    Z = K - w^2 M + i w D mixes kg and kg*m^2 (1e6 apart for an ossicle);
    the symmetric scaling S Z S makes its diagonal about K/M - w^2, so that
    partial pivoting compares like with like. Powers of two multiply exactly.
    Measured on random ossicle models against an extended-precision
    refinement: the largest componentwise error drops by about 2 (to about
    1e-14); both ways are accurate, this is the cheap better one.
    """
    return np.exp2(np.round(-0.5 * np.log2(np.diag(np.asarray(M, dtype=np.float64)))))


def dynamic_stiffness(M, D, K, frequencies_hz):
    """The batch of ``Z(w) = K - w^2 M + i w D``.

    Parameters
    ----------
    M, D, K : (n, n) array_like
        SI.
    frequencies_hz : (n_f,) array_like
        Hz.

    Returns
    -------
    (n_f, n, n) complex
    """
    w = 2 * np.pi * np.asarray(frequencies_hz, dtype=np.float64)[:, None, None]
    return (np.asarray(K, dtype=np.float64) - w ** 2 * np.asarray(M, dtype=np.float64)) \
        + 1j * w * np.asarray(D, dtype=np.float64)


def harmonic_response(M, D, K, h, frequencies_hz):
    """Complex amplitudes Q = Z(w)^-1 h for all frequencies in one batched solve.

    Parameters
    ----------
    M, D, K : (n, n) array_like
        SI.
    h : (n,) array_like
        Right-hand side (N, N*m): the response is to ``h sin(w t)``.
    frequencies_hz : (n_f,) array_like
        Hz.

    Returns
    -------
    (n_f, n) complex
        Q with ``q(t) = Im(Q exp(i w t))`` in steady state; m, rad per unit
        of h.
    """
    scale = _binary_scaling(M)
    batch = dynamic_stiffness(M, D, K, frequencies_hz) * (scale[:, None] * scale[None, :])
    rhs = np.broadcast_to((scale * np.asarray(h, dtype=np.float64))[:, None], batch.shape[:-1] + (1,))
    # One LAPACK gesv per matrix, all in one call: numpy loops in C.
    return np.linalg.solve(batch, rhs)[..., 0] * scale


def _magnitude_phase(values):
    """``value``, ``magnitude``, ``phase_deg`` (unwrapped along frequency) of a complex response."""
    return {"value": values, "magnitude": np.abs(values), "phase_deg": np.degrees(np.unwrap(np.angle(values)))}


def frequency_response(M, D, K, h, frequencies_hz=None, outputs=None, amplitude_n=None, tm_area_m2=None):
    """Frequency response per newton at the umbo and per pascal on the tympanic membrane.

    Parameters
    ----------
    M, D, K : (9, 9) array_like
        SI (D, K may be non-symmetric).
    h : (9,) array_like
        Right-hand side including the amplitude (N, N*m).
    frequencies_hz : (n_f,) array_like, optional
        Hz; default :func:`frequency_grid` (100 Hz - 20 kHz, 2000 log-spaced).
    outputs : dict, optional
        Name -> (9,) row c of a displacement ``c . q`` (m); see
        :func:`output_rows` for the umbo and footplate along y. Without it
        only the generalized coordinates are returned.
    amplitude_n : float, optional
        The force amplitude in h, N; default :func:`force_amplitude` (a force
        on the MIC, the umbo excitation of docs/design.md).
    tm_area_m2 : float
        Effective tympanic-membrane area, m^2: a pressure p gives the force
        ``p * tm_area_m2``: the species' (:mod:`pipeline.core.species`). Without
        it the per-pascal responses are left out: no species' area is a
        default for another's.

    Returns
    -------
    dict
        ``frequencies_hz`` ((n_f,)), ``q_per_newton`` ((n_f, 9) complex, m/N
        and rad/N), ``outputs``: name -> ``displacement_per_N`` (m/N),
        ``velocity_per_N`` (m/s/N, ``i w`` times the displacement),
        ``displacement_per_Pa`` (m/Pa), ``velocity_per_Pa`` (m/s/Pa), each a
        dict of ``value`` ((n_f,) complex), ``magnitude`` ((n_f,)) and
        ``phase_deg`` ((n_f,), unwrapped along frequency; the phase against
        the force ``sin(w t)``: ``x(t) = magnitude sin(w t + phase)``);
        ``amplitude_n``, ``tm_area_m2``, ``units``.
    """
    frequencies = frequency_grid() if frequencies_hz is None else np.asarray(frequencies_hz, dtype=np.float64)
    amplitude = force_amplitude(h) if amplitude_n is None else float(amplitude_n)
    if not amplitude > 0:
        raise ValueError(f"the force amplitude must be positive, got {amplitude!r} N")
    q = harmonic_response(M, D, K, np.asarray(h, dtype=np.float64) / amplitude, frequencies)
    i_w = 2j * np.pi * frequencies
    responses = {}
    for name, row in (outputs or {}).items():
        # einsum, not q @ row: a (2000, 9) matvec goes to multi-threaded BLAS,
        # which on a busy machine costs 5-20 ms instead of 0.03 ms.
        displacement = np.einsum("fi,i->f", q, np.asarray(row, dtype=np.float64))
        velocity = i_w * displacement
        responses[name] = {
            "displacement_per_N": _magnitude_phase(displacement),
            "velocity_per_N": _magnitude_phase(velocity),
        }
        if tm_area_m2 is not None:
            # A pressure p on the area A is the force p A at the umbo.
            responses[name]["displacement_per_Pa"] = _magnitude_phase(displacement * tm_area_m2)
            responses[name]["velocity_per_Pa"] = _magnitude_phase(velocity * tm_area_m2)
    return {
        "frequencies_hz": frequencies,
        "q_per_newton": q,
        "outputs": responses,
        "amplitude_n": amplitude,
        "tm_area_m2": None if tm_area_m2 is None else float(tm_area_m2),
        "units": {"frequencies_hz": "Hz", "q_per_newton": "m/N (translations), rad/N (rotations)",
                  "displacement_per_N": "m/N", "velocity_per_N": "m/(s*N)",
                  "displacement_per_Pa": "m/Pa", "velocity_per_Pa": "m/(s*Pa)", "phase_deg": "deg",
                  "convention": "x(t) = magnitude * sin(2*pi*f*t + phase) for the force sin(2*pi*f*t)"},
    }


# --- time response --------------------------------------------------------------------------


def time_response(M, D, K, h, frequency_hz, t_end=None, outputs=None, fit_periods=5, samples_per_period=40,
                  decay_lifetimes=10.0, max_periods=2000, method="DOP853", rtol=1e-9, atol_factor=1e-10):
    """The harmonic force switched on at t = 0 from rest, integrated to steady state.

    Parameters
    ----------
    M, D, K : (9, 9) array_like
        SI.
    h : (9,) array_like
        Right-hand side including the amplitude (N, N*m): the force is
        ``h sin(2 pi f t)`` for t >= 0, with ``q(0) = q'(0) = 0``.
    frequency_hz : float
        Excitation frequency f, Hz.
    t_end : float, optional
        End time, s (rounded down to whole periods). Default: ``decay_lifetimes`` lifetimes of the slowest
        decaying mode, ``decay_lifetimes / min(-Re lambda)`` over the
        non-zero poles, rounded up to whole periods, plus ``fit_periods``
        periods; at most ``max_periods`` periods (then ``capped`` is True and
        the transient may not have died out: see ``transient_left``).
    outputs : dict, optional
        Name -> (9,) row of a displacement (see :func:`output_rows`).
    fit_periods : int
        The steady amplitude is the least-squares fit of ``a sin(w t) + b
        cos(w t)`` over the last ``fit_periods`` whole periods.
    samples_per_period : int
        Samples of the returned q(t) per period (the fit uses them too).
    decay_lifetimes : float
        See ``t_end``; 10 lifetimes leave exp(-10) = 4.5e-5 of the transient.
    max_periods : int
        Cap of the default t_end, in periods (2000 at 1 kHz: 2 s simulated,
        about 10 s of computing on the seed model; only a mode with a damping
        ratio below about 1e-3 needs that long).
    method : str
        :func:`scipy.integrate.solve_ivp` method. DOP853 (explicit, 8th
        order) suits the model: its fast modes are heavily damped but
        oscillate, so accuracy, not stability, limits the step. A stiff
        method ("Radau", "BDF", "LSODA") gets the exact Jacobian A.
    rtol : float
        Relative tolerance of the integrator.
    atol_factor : float
        Absolute tolerance relative to the expected motion: coordinate i gets
        ``atol_factor * E / sqrt(M_ii)`` (velocity: times w), with ``E =
        max_j sqrt(M_jj) |Q_j|`` the steady amplitude (Q the frequency
        response) in mass-weighted units, which makes m and rad comparable.

    Returns
    -------
    dict
        ``t_s`` ((n_t,)), ``q`` ((n_t, 9): m, rad), ``t_end_s``, ``t_end_rule``
        (str), ``capped`` (bool), ``slowest_decay_rate_1_s``, ``periods``,
        ``fit_window_s`` ([t0, t1]), ``transient_left`` (``exp(-rate t0)``:
        the slowest transient at the start of the fit window, relative to its
        start), ``q_steady`` ((9,) complex: ``a + i b`` per coordinate, the
        phasor of the FRF convention), ``q_frf`` ((9,) complex: ``Z(w)^-1 h``
        directly), ``outputs``: name -> ``steady`` (complex, m),
        ``steady_amplitude_m`` (``|steady|``), ``frf`` (complex, m),
        ``relative_difference`` (``|steady - frf| / |frf|``), ``solver``
        (``method``, ``rtol``, ``nfev``, ``status``, ``message``).

    Raises
    ------
    ValueError
        The model has a pole with positive real part (no steady state), or
        ``t_end`` holds fewer than ``fit_periods`` periods.
    """
    M, D, K = (np.asarray(a, dtype=np.float64) for a in (M, D, K))
    h = np.asarray(h, dtype=np.float64)
    n = M.shape[0]
    f = float(frequency_hz)
    w = 2 * np.pi * f
    period = 1.0 / f
    A = state_matrix(M, D, K)
    load = np.concatenate([np.zeros(n), np.linalg.solve(M, h)])

    poles = damped_modes(M, D, K)
    if poles["unstable"].any():
        growing = ", ".join(f"{p:.4g}" for p in poles["poles"][poles["unstable"]])
        raise ValueError(f"the model is unstable (poles {growing} 1/s): a harmonic force has no steady state")
    rates = poles["decay_rates_1_s"]
    rate = float(rates.min()) if rates.size else np.inf
    capped = False
    if t_end is None:
        settle_periods = np.ceil(decay_lifetimes / rate / period) if rate > 0 else np.inf
        total = settle_periods + fit_periods
        if total > max_periods:
            total, capped = float(max_periods), True
        total = max(total, 2 * fit_periods)
        t_end = total * period
        rule = (f"{decay_lifetimes:g} / min(-Re lambda) = {decay_lifetimes / rate:.4g} s rounded up to whole periods, "
                f"plus {fit_periods} periods for the fit" + (f"; capped at {max_periods} periods" if capped else ""))
    else:
        t_end = float(t_end)
        rule = "given"
    n_periods = int(np.floor(t_end / period + 1e-9))
    if n_periods < fit_periods:
        raise ValueError(f"t_end = {t_end:g} s holds {n_periods} periods, fewer than fit_periods = {fit_periods}")

    q_frf = harmonic_response(M, D, K, h, [f])[0]
    mass_weights = np.sqrt(np.diag(M))
    energy_scale = float(np.max(mass_weights * np.abs(q_frf)))
    if not energy_scale > 0:
        energy_scale = 1.0  # no force: the exact answer is zero; any tolerance will do
    atol_q = atol_factor * energy_scale / mass_weights
    atol = np.concatenate([atol_q, w * atol_q])

    def rhs(t, x):
        return A @ x + load * np.sin(w * t)

    # The Jacobian is constant; a callable (not the array) because LSODA tests it for truth.
    options = {"jac": lambda t, x: A} if method in ("Radau", "BDF", "LSODA") else {}
    samples = np.arange(n_periods * samples_per_period + 1) * (period / samples_per_period)
    solution = scipy.integrate.solve_ivp(rhs, (0.0, samples[-1]), np.zeros(2 * n), method=method, t_eval=samples,
                                         rtol=rtol, atol=atol, **options)
    if not solution.success:
        raise RuntimeError(f"time integration failed: {solution.message}")
    t, q = solution.t, solution.y[:n].T

    # Least squares on whole periods (the last sample repeats the first phase, so drop it).
    start = (n_periods - fit_periods) * samples_per_period
    window_t, window_q = t[start:-1], q[start:-1]
    basis = np.stack([np.sin(w * window_t), np.cos(w * window_t)], axis=1)
    (a, b), *_ = np.linalg.lstsq(basis, window_q, rcond=None)
    q_steady = a + 1j * b

    responses = {}
    for name, row in (outputs or {}).items():
        row = np.asarray(row, dtype=np.float64)
        steady, frf = complex(q_steady @ row), complex(q_frf @ row)
        responses[name] = {"steady": steady, "steady_amplitude_m": abs(steady), "frf": frf,
                           "relative_difference": abs(steady - frf) / abs(frf) if frf != 0 else abs(steady)}
    return {
        "t_s": t,
        "q": q,
        "t_end_s": float(t[-1]),
        "t_end_rule": rule,
        "capped": capped,
        "slowest_decay_rate_1_s": rate,
        "periods": n_periods,
        "fit_window_s": [float(window_t[0]), float(t[-1])],
        "transient_left": float(np.exp(-rate * window_t[0])) if np.isfinite(rate) else 0.0,
        "q_steady": q_steady,
        "q_frf": q_frf,
        "outputs": responses,
        "solver": {"method": method, "rtol": rtol, "nfev": int(solution.nfev), "status": int(solution.status),
                   "message": str(solution.message)},
    }


# --- summary --------------------------------------------------------------------------------


def _json_number(value):
    """A float for JSON: None for NaN or infinity (JSON has neither)."""
    value = float(value)
    return value if np.isfinite(value) else None


def modal_summary(M, D, K, model_input=None, **classify_options):
    """Undamped and damped modes as a JSON-able dict (plain lists, numbers, None).

    Parameters
    ----------
    M, D, K : (9, 9) array_like
        SI.
    model_input : dict, optional
        The "Model input" of docs/design.md; with it every mode is classified by
        :func:`classify_mode` (``classify_options`` are passed on).

    Returns
    -------
    dict
        ``coordinates`` (the 9 names), ``undamped_frequencies_hz`` (ascending,
        every eigenvalue of ``K v = w^2 M v``: ``sqrt(|w^2|) / (2 pi)``),
        ``undamped_status`` (per frequency: real, complex, negative, zero),
        ``undamped_eigenvalues_rad2_s2`` ([re, im] pairs),
        ``complex_eigenvalues`` (one-line note: which eigenvalues are not
        real and positive, or that all are), ``modes`` (damped, by natural
        frequency: ``natural_frequency_hz``, ``damping_ratio``,
        ``pole_1_s`` ([re, im]), ``kind`` (oscillatory / real), ``unstable``,
        ``shape`` (9 [re, im] pairs in the order of ``coordinates``,
        normalized: largest component real positive, unit norm),
        ``classification`` (:func:`classify_mode`, or None)),
        ``zero_poles`` ([re, im] pairs of the poles at zero, free motions),
        ``units``.
    """
    undamped = undamped_modes(M, K)
    damped = damped_modes(M, D, K)
    modes = []
    for k, pole in enumerate(damped["poles"]):
        shape = damped["shapes"][k]
        modes.append({
            "natural_frequency_hz": float(damped["natural_frequencies_hz"][k]),
            "damping_ratio": float(damped["damping_ratios"][k]),
            "pole_1_s": [float(pole.real), float(pole.imag)],
            "kind": damped["kinds"][k],
            "unstable": bool(damped["unstable"][k]),
            "shape": [[float(c.real), float(c.imag)] for c in shape],
            "classification": None if model_input is None else classify_mode(shape, model_input, **classify_options),
        })
    return {
        "coordinates": list(assembly.COORDINATES),
        "undamped_frequencies_hz": [_json_number(v) for v in undamped["frequencies_hz"]],
        "undamped_status": list(undamped["status"]),
        "undamped_eigenvalues_rad2_s2": [[float(v.real), float(v.imag)] for v in undamped["eigenvalues_rad2_s2"]],
        "complex_eigenvalues": undamped["note"],
        "modes": modes,
        "zero_poles": [[float(v.real), float(v.imag)] for v in damped["zero_poles"]],
        "units": {"frequency": "Hz", "pole": "1/s", "eigenvalue": "rad^2/s^2", "damping_ratio": "1",
                  "shape": "m, rad (coordinates); normalized, dimensionless scale",
                  "classification": "lengths m, angles deg"},
    }
