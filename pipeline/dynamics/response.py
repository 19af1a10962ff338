"""Frequency and time response of the linear 9-DOF model  M q'' + D q' + K q = h sin(2 pi f t).

The steady harmonic response (one batched solve over a frequency grid) and the
transient from rest integrated to steady state, at points carried by a body
(the umbo, the footplate centre).

Conventions
-----------
* q is in the order of :data:`pipeline.dynamics.assembly.COORDINATES` (m for
  translations, rad for rotations); M, D, K, h in SI; K and D may be non-symmetric (docs/design.md).
* h carries the force amplitude a (h = G_exc^T [a d; 0]); the right-hand side
  is ``h sin(w t)``. Responses "per newton" use ``h / a``.
* A complex amplitude Q (a "phasor") stands for the real motion
  ``q(t) = Im(Q exp(i w t)) = Re(Q) sin(w t) + Im(Q) cos(w t)``, i.e. its
  phase is measured against the force ``sin(w t)``: ``Q = H(w) h`` with
  ``H(w) = (K - w^2 M + i w D)^-1``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.integrate

from . import assembly
from .modes import damped_modes, state_matrix

if TYPE_CHECKING:
    import numpy.typing as npt
    from collections.abc import Sequence

#: Default frequency grid of the frequency response: log-spaced, Hz.
F_MIN_HZ, F_MAX_HZ, N_FREQUENCIES = 100.0, 20_000.0, 2000

#: Outputs of the frequency and time responses: name -> (body, marker, component
#: index of the displacement: 0 x, 1 y, 2 z). The umbo KH7 is carried by the
#: MIC, the footplate centre KAR by the stapes; y is the piston direction.
DEFAULT_OUTPUTS = {"umbo": ("MIC", "KH7", 1), "footplate": ("stapes", "KAR", 1)}


# --- frequency response ---------------------------------------------------------------------


def frequency_grid(
    f_min_hz: float = F_MIN_HZ, f_max_hz: float = F_MAX_HZ, n: int = N_FREQUENCIES
) -> npt.NDArray[np.float64]:
    """Log-spaced frequencies, Hz: (n,) float from f_min_hz to f_max_hz inclusive."""
    return np.geomspace(f_min_hz, f_max_hz, int(n))


def output_rows(model_input: dict, outputs: dict | None = None) -> dict[str, npt.NDArray[np.float64]]:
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
            raise ValueError(f"output {name!r} needs marker {marker!r}, which the model input lacks")
        center = model_input["bodies"][body]["center_of_mass"]
        rows[name] = assembly.body_point_jacobian(body, center, model_input["markers"][marker])[component]
    return rows


def force_amplitude(h: npt.ArrayLike) -> float:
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


def _binary_scaling(M: npt.ArrayLike):
    """Powers of two near 1/sqrt(diag M): a scaling that adds no rounding.

    Z = K - w^2 M + i w D mixes kg and kg*m^2 (1e6 apart for an ossicle);
    the symmetric scaling S Z S makes its diagonal about K/M - w^2, so that
    partial pivoting compares like with like. Powers of two multiply exactly.
    Measured on random ossicle models against an extended-precision
    refinement: the largest componentwise error drops by about 2 (to about
    1e-14); both ways are accurate, this is the cheap better one.
    """
    return np.exp2(np.round(-0.5 * np.log2(np.diag(np.asarray(M, dtype=np.float64)))))


def dynamic_stiffness(
    M: npt.ArrayLike, D: npt.ArrayLike, K: npt.ArrayLike, frequencies_hz: npt.ArrayLike
) -> npt.NDArray[np.complex128]:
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
    return (np.asarray(K, dtype=np.float64) - w**2 * np.asarray(M, dtype=np.float64)) + 1j * w * np.asarray(
        D, dtype=np.float64
    )


def harmonic_response(
    M: npt.ArrayLike, D: npt.ArrayLike, K: npt.ArrayLike, h: npt.ArrayLike, frequencies_hz: npt.ArrayLike
) -> npt.NDArray[np.complex128]:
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


def unwrapped_phase_deg(values: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Phase (deg) of a complex response along frequency, unwrapped: no jumps of 360 deg between neighbours."""
    return np.degrees(np.unwrap(np.angle(values)))


def phase_difference_deg(
    phase_deg: float | npt.ArrayLike, reference_deg: float | npt.ArrayLike
) -> float | npt.NDArray[np.float64]:
    """``phase_deg - reference_deg`` wrapped into [-180, 180) deg: the nearer way round the circle."""
    return (phase_deg - reference_deg + 180.0) % 360.0 - 180.0


def _magnitude_phase(values: npt.ArrayLike):
    """``value``, ``magnitude``, ``phase_deg`` (unwrapped along frequency) of a complex response."""
    return {"value": values, "magnitude": np.abs(values), "phase_deg": unwrapped_phase_deg(values)}


def frequency_response(
    M: npt.ArrayLike,
    D: npt.ArrayLike,
    K: npt.ArrayLike,
    h: npt.ArrayLike,
    frequencies_hz: npt.ArrayLike | None = None,
    outputs: dict | None = None,
    amplitude_n: float | None = None,
    tm_area_m2: float | None = None,
) -> dict:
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
        "units": {
            "frequencies_hz": "Hz",
            "q_per_newton": "m/N (translations), rad/N (rotations)",
            "displacement_per_N": "m/N",
            "velocity_per_N": "m/(s*N)",
            "displacement_per_Pa": "m/Pa",
            "velocity_per_Pa": "m/(s*Pa)",
            "phase_deg": "deg",
            "convention": "x(t) = magnitude * sin(2*pi*f*t + phase) for the force sin(2*pi*f*t)",
        },
    }


# --- time response --------------------------------------------------------------------------


def time_response(
    M: npt.ArrayLike,
    D: npt.ArrayLike,
    K: npt.ArrayLike,
    h: npt.ArrayLike,
    frequency_hz: float,
    t_end: float | None = None,
    outputs: dict | None = None,
    fit_periods: int = 5,
    samples_per_period: int = 40,
    decay_lifetimes: float = 10.0,
    max_periods: int = 2000,
    method: str = "DOP853",
    rtol: float = 1e-9,
    atol_factor: float = 1e-10,
) -> dict:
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

    rate = _slowest_decay_rate(M, D, K)
    t_end, rule, capped = _end_time(t_end, rate, period, decay_lifetimes, fit_periods, max_periods)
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

    def rhs(t: float, x: npt.NDArray[np.float64]):
        return A @ x + load * np.sin(w * t)

    # The Jacobian is constant; a callable (not the array) because LSODA tests it for truth.
    options = {"jac": lambda t, x: A} if method in ("Radau", "BDF", "LSODA") else {}
    samples = np.arange(n_periods * samples_per_period + 1) * (period / samples_per_period)
    solution = scipy.integrate.solve_ivp(
        rhs, (0.0, samples[-1]), np.zeros(2 * n), method=method, t_eval=samples, rtol=rtol, atol=atol, **options
    )
    if not solution.success:
        raise RuntimeError(f"time integration failed: {solution.message}")
    t, q = solution.t, solution.y[:n].T

    # Least squares on whole periods (the last sample repeats the first phase, so drop it).
    start = (n_periods - fit_periods) * samples_per_period
    window_t = t[start:-1]
    q_steady = steady_phasor(window_t, q[start:-1], w)
    responses = _output_responses(outputs, q_steady, q_frf)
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
        "solver": {
            "method": method,
            "rtol": rtol,
            "nfev": int(solution.nfev),
            "status": int(solution.status),
            "message": str(solution.message),
        },
    }


def _slowest_decay_rate(M: npt.ArrayLike, D: npt.ArrayLike, K: npt.ArrayLike):
    """min(-Re lambda) over the non-zero poles, 1/s (inf without any); ValueError for a growing pole."""
    poles = damped_modes(M, D, K)
    if poles["unstable"].any():
        growing = ", ".join(f"{p:.4g}" for p in poles["poles"][poles["unstable"]])
        raise ValueError(f"the model is unstable (poles {growing} 1/s): a harmonic force has no steady state")
    rates = poles["decay_rates_1_s"]
    return float(rates.min()) if rates.size else np.inf


def _end_time(
    t_end: float | None, rate: float, period: float, decay_lifetimes: float, fit_periods: int, max_periods: int
):
    """(t_end s, the rule that set it, capped): :func:`time_response`'s default end time, or the given one."""
    if t_end is not None:
        return float(t_end), "given", False
    settle_periods = np.ceil(decay_lifetimes / rate / period) if rate > 0 else np.inf
    total, capped = settle_periods + fit_periods, False
    if total > max_periods:
        total, capped = float(max_periods), True
    total = max(total, 2 * fit_periods)
    rule = (
        f"{decay_lifetimes:g} / min(-Re lambda) = {decay_lifetimes / rate:.4g} s rounded up to whole periods, "
        f"plus {fit_periods} periods for the fit" + (f"; capped at {max_periods} periods" if capped else "")
    )
    return total * period, rule, capped


def steady_phasor(t_s: npt.ArrayLike, q: npt.ArrayLike, w: float) -> npt.NDArray[np.complex128]:
    """The least-squares ``a sin(w t) + b cos(w t)`` of each column of q over ``t_s``, as ``a + i b`` (the FRF's phasor).

    Parameters
    ----------
    t_s : (n,) float
        Samples spanning whole periods (the repeat of the first phase left out).
    q : (n, k) float
    w : float
        rad/s.

    Returns
    -------
    (k,) complex
    """
    basis = np.stack([np.sin(w * t_s), np.cos(w * t_s)], axis=1)
    (a, b), *_ = np.linalg.lstsq(basis, q, rcond=None)
    return a + 1j * b


def _output_responses(outputs: dict | None, q_steady: npt.NDArray[np.complex128], q_frf: npt.NDArray[np.complex128]):
    """Per output row: the steady phasor, its amplitude, the FRF's and their relative difference."""
    responses = {}
    for name, row in (outputs or {}).items():
        row = np.asarray(row, dtype=np.float64)
        steady, frf = complex(q_steady @ row), complex(q_frf @ row)
        responses[name] = {
            "steady": steady,
            "steady_amplitude_m": abs(steady),
            "frf": frf,
            "relative_difference": abs(steady - frf) / abs(frf) if frf != 0 else abs(steady),
        }
    return responses


def admittance_zero_crossing_hz(frequencies_hz: npt.ArrayLike, phase_deg: npt.ArrayLike) -> float | None:
    """The lowest frequency where a phase falls through 0 (interpolated in log f), or None."""
    f = np.asarray(frequencies_hz, dtype=float)
    phase = np.asarray(phase_deg, dtype=float)
    falls = np.flatnonzero((phase[:-1] > 0) & (phase[1:] <= 0))
    if not falls.size:
        return None
    k = falls[0]
    t = phase[k] / (phase[k] - phase[k + 1])
    return float(np.exp(np.log(f[k]) + t * (np.log(f[k + 1]) - np.log(f[k]))))


def driven_resonance(frequencies_hz: npt.ArrayLike, magnitude: npt.ArrayLike) -> dict:
    """The peak of a response magnitude and its sharpness: frequency, half-power band, Q.

    The peak is the grid's largest magnitude, refined by the parabola through
    it and its two neighbours in (ln f, ln |H|); the half-power band is where
    ``|H| >= peak / sqrt 2``, its edges interpolated linearly in (ln f, |H|)
    on each side of the peak; ``Q = f_peak / (f_high - f_low)``. For the
    velocity of a single damped oscillator the half-power band is exactly
    ``c / (2 pi m)`` wide about ``f_0`` (so Q = sqrt(k m) / c), which the
    tests check.

    Parameters
    ----------
    frequencies_hz : (n,) float
        Ascending, Hz.
    magnitude : (n,) float
        |H| on that grid (any unit).

    Returns
    -------
    dict
        ``peak_hz``, ``peak`` (the grid's largest magnitude), ``low_hz``,
        ``high_hz`` (None where the band runs off the grid), ``q`` (None then
        too), ``at_edge`` (the peak is the grid's first or last point: no
        resonance inside the band).
    """
    f = np.asarray(frequencies_hz, dtype=np.float64)
    m = np.asarray(magnitude, dtype=np.float64)
    k = int(np.argmax(m))
    at_edge = k == 0 or k == len(m) - 1
    peak_hz = float(f[k])
    if not at_edge and m[k - 1] > 0 and m[k + 1] > 0:
        x, y = np.log(f[k - 1 : k + 2]), np.log(m[k - 1 : k + 2])
        curvature = (y[2] - y[1]) / (x[2] - x[1]) - (y[1] - y[0]) / (x[1] - x[0])
        if curvature < 0:
            a = np.polyfit(x, y, 2)
            peak_hz = float(np.exp(-a[1] / (2 * a[0])))
    half = m[k] / np.sqrt(2.0)

    def edge(indices: Sequence[int]):
        # The first grid point past the half-power level, walking away from the peak.
        for j in indices:
            if m[j] < half:
                i = j + 1 if indices[0] < k else j - 1  # its neighbour towards the peak
                t = (m[i] - half) / (m[i] - m[j])
                return float(np.exp(np.log(f[i]) + t * (np.log(f[j]) - np.log(f[i]))))
        return None

    low = edge(list(range(k - 1, -1, -1)))
    high = edge(list(range(k + 1, len(m))))
    q = None if low is None or high is None or at_edge else peak_hz / (high - low)
    return {"peak_hz": peak_hz, "peak": float(m[k]), "low_hz": low, "high_hz": high, "q": q, "at_edge": bool(at_edge)}
