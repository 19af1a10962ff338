"""The model over a stack of samples: sampled bodies, assembly, eigenproblems and responses without a loop over samples.

The model is linear in the element factors and a point's Jacobian is
linear in its position, so a batch of S samples is assembled with stacked
numpy arithmetic (no Python loop over samples): ``K = sum_e G_e^T (f_e K_e)
G_e`` with G_e (S, 6, 9) from batched point Jacobians, M (S, 9, 9) from the
sampled bodies. Undamped frequencies: the pencil is scaled to a unit mass
diagonal and reduced with the Cholesky factor of M, ``C = L^-1 K L^-T``,
whose eigenvalues (``numpy.linalg.eigvals`` on the stack: K is not
symmetric) are those of ``K v = w^2 M v``. Damping ratios and mode 1: the
state matrices (S, 18, 18) of :func:`pipeline.dynamics.modes.state_matrix`, one
``numpy.linalg.eig`` on the stack. Responses: ``np.linalg.solve`` on the
(S, F, 9, 9) stack with the power-of-two scaling of
:func:`pipeline.dynamics.response.harmonic_response`. The per-sample reference is
:meth:`Evaluator.sample_input` fed to the stage functions
(``tests/test_uq.py`` checks both agree to 1e-10).
"""

import numpy as np

from ..anatomy.landmarks import point_line_distance
from ..core import units
from ..dynamics import assembly
from ..dynamics.modes import ZERO_RTOL, batched_undamped_frequencies
from .layer_bodies import bodies_from_splits
from .mode_types import mode_types
from .readings import reading_bodies, reading_element_matrix

#: Frequency of the Sobol responses, Hz.
RESPONSE_HZ = 1000.0
#: Band of the frequency-response magnitude quantiles: log-spaced, Hz.
BAND_HZ, BAND_POINTS = (100.0, 10000.0), 25
#: Grid of the driven-resonance search per sample (the footplate-velocity peak): 3.8 % steps, refined by a
#: parabola in (ln f, ln |v|). Measured on single oscillators (f0 300-5000 Hz): worst error 0.002 % at Q 1,
#: 0.02 % at Q 3, 0.24 % at Q 15; 60 points gave 0.65 % there but 1.4 % on a gp-seed sample, 160 points
#: 0.08 % for 1.6 times the solves (the search is most of a batch's cost).
PEAK_HZ, PEAK_POINTS = (200.0, 8000.0), 100
#: Response outputs: name -> (body, marker) of a displacement along y.
RESPONSE_POINTS = {"umbo": ("MIC", "KH7"), "footplate": ("stapes", "KAR")}


def _skew(v):
    """Stacked [v]x (..., 3, 3) of vectors (..., 3)."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    zero = np.zeros_like(x)
    return np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2)


def point_jacobians(body, center, point):
    """Batched :func:`pipeline.dynamics.assembly.body_point_jacobian`: (S, 6, 9) from centres and points (S, 3), m."""
    selection = assembly.body_selection(body)
    S = np.broadcast_shapes(np.shape(center)[:-1], np.shape(point)[:-1])
    if body == assembly.GROUND:
        return np.zeros(S + (6, assembly.N_COORDINATES))
    arm = np.asarray(point, dtype=float) - np.asarray(center, dtype=float)
    jacobian = np.empty(S + (6, assembly.N_COORDINATES))
    # u + theta x (P - c) = u - [P - c]x theta.
    jacobian[..., :3, :] = selection[:3] - _skew(arm) @ selection[3:]
    jacobian[..., 3:, :] = selection[3:]
    return jacobian


def mass_matrices(mass, inertia):
    """Batched :func:`pipeline.dynamics.assembly.mass_matrix`: (S, 9, 9) from masses (S, 2) and inertias (S, 2, 3, 3)."""
    S = mass.shape[0]
    M = np.zeros((S, assembly.N_COORDINATES, assembly.N_COORDINATES))
    for b, body in enumerate(assembly.BODIES):
        selection = assembly.body_selection(body)
        own = np.zeros((S, 6, 6))
        own[:, [0, 1, 2], [0, 1, 2]] = mass[:, b, None]
        own[:, 3:, 3:] = inertia[:, b]
        M += selection.T @ own @ selection
    return M


def lever_ratios(markers):
    """Batched :func:`pipeline.dynamics.assembly.lever_ratio` of marker arrays (S, 3): (S,)."""
    a, b = markers["KH5"], markers["KA1"]
    return point_line_distance(markers["KH7"], a, b) / point_line_distance(markers["KAS"], a, b)


def state_matrices(M, D, K, b=None):
    """Batched state matrices A (S, 18, 18) of x = [q, q'], and B = [0; M^-1 b] (S, 18) when a load b (S, 9) is given.

    The batched :func:`pipeline.dynamics.modes.state_matrix`: one solve with M for K, D and b together.
    """
    S, N = M.shape[0], M.shape[1]
    parts = [K, D] + ([b[:, :, None]] if b is not None else [])
    both = np.linalg.solve(M, np.concatenate(parts, axis=-1))
    A = np.zeros((S, 2 * N, 2 * N))
    A[:, :N, N:] = np.eye(N)
    A[:, N:, :N] = -both[:, :, :N]
    A[:, N:, N:] = -both[:, :, N : 2 * N]
    if b is None:
        return A, None
    B = np.zeros((S, 2 * N))
    B[:, N:] = both[:, :, 2 * N]
    return A, B


def damped_first_modes(M, D, K, n=3):
    """Batched damped modes: damping ratios of the first n oscillatory modes and mode 1's shape.

    The state matrices of :func:`pipeline.dynamics.modes.state_matrix` (S, 18, 18),
    one ``numpy.linalg.eig`` on the stack, the zero, real and conjugate poles
    told apart as :func:`pipeline.dynamics.modes.damped_modes` does, oscillatory
    modes ordered by modulus.

    Returns
    -------
    zeta : (S, n) float
        ``-Re lambda / |lambda|``; NaN where a sample has fewer oscillatory modes.
    natural_hz : (S, n) float
    shape1 : (S, 9) complex
        Displacement part of mode 1's eigenvector (zeros without one).
    """
    N = M.shape[1]
    A, _ = state_matrices(M, D, K)
    poles, vectors = np.linalg.eig(A)
    poles, vectors = poles.astype(np.complex128), vectors.astype(np.complex128)
    modulus = np.abs(poles)
    zero = modulus <= ZERO_RTOL * modulus.max(axis=-1, keepdims=True)
    real = ~zero & (np.abs(poles.imag) <= 1e-9 * modulus)
    oscillatory = ~zero & ~real & (poles.imag > 0)
    key = np.where(oscillatory, modulus, np.inf)
    order = np.lexsort((poles.imag, key), axis=-1)
    picked = order[:, :n]
    valid = np.take_along_axis(oscillatory, picked, axis=-1)
    chosen = np.take_along_axis(poles, picked, axis=-1)
    zeta = np.where(valid, -chosen.real / np.abs(chosen), np.nan)
    natural = np.where(valid, np.abs(chosen) / (2 * np.pi), np.nan)
    shape1 = np.take_along_axis(vectors[:, :N, :], picked[:, None, :1], axis=-1)[..., 0]
    shape1 = np.where(valid[:, :1], shape1, 0.0)
    return zeta, natural, shape1


def modal_transfer(M, D, K, b, rows, frequencies_hz):
    """Batched ``c . (K - w^2 M + i w D)^-1 b`` of each output row c on a frequency grid, through the state
    matrix's eigenvectors.

    With ``A = V diag(lambda) V^-1`` the state matrix of
    :func:`damped_first_modes` (x = [q, q'], x' = A x + [0; M^-1 b] e^{i w t}),
    the response is ``sum_k (c V)_k (V^-1 B)_k / (i w - lambda_k)``: one
    eigenproblem and one solve a sample, then 18 terms a frequency, where the
    direct route solves a 9 x 9 system at every frequency (measured on
    gp-seed's budget, 1,000 samples: 0.43 s for 100 frequencies against
    1.25 s). ``tests/test_uq.py`` holds it to the stage's own responses.

    Parameters
    ----------
    M, D, K : (S, 9, 9) float
    b : (S, 9) float
        The load, per newton of amplitude.
    rows : dict
        Name -> (S, 9) output row c.
    frequencies_hz : (F,) float

    Returns
    -------
    dict
        Name -> (S, F) complex displacement per newton.
    """
    N = M.shape[1]
    A, B = state_matrices(M, D, K, b)
    poles, vectors = np.linalg.eig(A)
    vectors = vectors.astype(np.complex128)
    weights = np.linalg.solve(vectors, B.astype(np.complex128)[:, :, None])[..., 0]  # V^-1 B, (S, 2N)
    i_w = 2j * np.pi * np.asarray(frequencies_hz, dtype=float)
    kernel = 1.0 / (i_w[None, :, None] - poles[:, None, :])  # (S, F, 2N)
    return {
        name: np.einsum(
            "sk,sfk->sf", np.einsum("si,sik->sk", c.astype(np.complex128), vectors[:, :N, :]) * weights, kernel
        )
        for name, c in rows.items()
    }


def peak_frequencies(frequencies_hz, magnitudes):
    """Per row, the frequency of the largest magnitude, refined by the parabola in (ln f, ln |H|) through it and
    its neighbours (the grid's edge where the peak is there): (S,) Hz of (F,) and (S, F)."""
    f = np.asarray(frequencies_hz, dtype=float)
    m = np.asarray(magnitudes, dtype=float)
    k = np.clip(np.argmax(m, axis=1), 1, len(f) - 2)
    rows = np.arange(len(m))
    x = np.log(f)
    with np.errstate(divide="ignore", invalid="ignore"):
        y0, y1, y2 = (np.log(m[rows, k + j]) for j in (-1, 0, 1))
        x0, x1, x2 = x[k - 1], x[k], x[k + 1]
        # Vertex of the parabola through three points.
        num = (x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)
        den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
        vertex = x1 - 0.5 * num / den
    edge = (np.argmax(m, axis=1) == 0) | (np.argmax(m, axis=1) == len(f) - 1)
    inside = np.isfinite(vertex) & (vertex >= x0) & (vertex <= x2) & ~edge
    return np.where(inside, np.exp(np.where(inside, vertex, 0.0)), f[np.argmax(m, axis=1)])


class Evaluator:
    """A model input and its inputs prepared for batched evaluation.

    Parameters
    ----------
    model_input : dict
        The model input of docs/design.md (checked by :func:`pipeline.dynamics.assembly.assemble`).
    inputs : list of dict
        :func:`pipeline.inference.specs.parse_specs` records.
    splits : dict, optional
        Stage 05's ``layer_splits.json`` (densities, thickness fraction).
    band_hz : (F,) array_like, optional
        Frequencies of the response bands; default :data:`BAND_HZ`.
    """

    def __init__(self, model_input, inputs, splits=None, band_hz=None):
        base = assembly.assemble(model_input)  # checks the input once
        self.model_input = model_input
        self.inputs = inputs
        self.splits = splits
        self.band_hz = np.geomspace(*BAND_HZ, BAND_POINTS) if band_hz is None else np.asarray(band_hz, dtype=float)
        self.frequencies_hz = np.concatenate([[RESPONSE_HZ], self.band_hz])
        self.peak_hz = np.geomspace(*PEAK_HZ, PEAK_POINTS)
        self.marker_names = list(model_input["markers"])
        self.markers = np.array([model_input["markers"][m] for m in self.marker_names], dtype=float)
        bodies = model_input["bodies"]
        self.mass = np.array([float(bodies[b]["mass"]) for b in assembly.BODIES])
        self.center = np.array([bodies[b]["center_of_mass"] for b in assembly.BODIES], dtype=float)
        self.inertia = np.array(
            [
                0.5 * (np.asarray(bodies[b]["inertia"], dtype=float) + np.asarray(bodies[b]["inertia"], dtype=float).T)
                for b in assembly.BODIES
            ]
        )
        self.elements = []
        for element in model_input["elements"]:
            self.elements.append(
                {
                    "name": element["name"],
                    "marker": self.marker_names.index(element["marker"]),
                    "body_a": element["body_a"],
                    "body_b": element["body_b"],
                    "stiffness": assembly.element_matrix(element["stiffness"], "stiffness")[None],
                    "damping": assembly.element_matrix(element["damping"], "damping")[None],
                }
            )
        excitation = base["excitation"]
        self.excitation_marker = self.marker_names.index(excitation["marker"])
        self.excitation_body = excitation["body"]
        self.amplitude = excitation["amplitude_N"]
        self.load = np.concatenate([excitation["amplitude_N"] * np.asarray(excitation["direction"]), np.zeros(3)])
        acoustics = model_input.get("acoustics", {})
        area = acoustics.get("tm_area_effective_mm2")
        self.tm_area_m2 = None if area is None else units.mm2_to_m2(float(area))
        self.layers = None if splits is None else splits["layers"]
        # Readings: the option matrices of the element they change, the option bodies of Table 4.3.
        self.reading_elements, self.reading_bodies = {}, {}
        for index, record in enumerate(inputs):
            if record["kind"] != "reading":
                continue
            if record["key"] in ("annular_KRYg", "tm_KTab"):
                self.reading_elements[index] = self._reading_element(record)
            else:
                self.reading_bodies[index] = [
                    reading_bodies(model_input, record["key"], option) for option in record["options"]
                ]

    def _reading_element(self, record):
        """(element index, (n_options, 6, 6) stiffness matrices): the given matrix with the entry re-read."""
        matrices = [reading_element_matrix(self.model_input, record["key"], option) for option in record["options"]]
        index = next(k for k, e in enumerate(self.elements) if e["name"] == matrices[0][0])
        return index, np.array([matrix for _, matrix in matrices])

    # --- from uniform draws to the sampled quantities ---

    def base_sampled(self, S):
        """The model as given, as S identical samples (the layout of :meth:`sampled`)."""
        return {
            "mass": np.repeat(self.mass[None], S, axis=0),
            "center": np.repeat(self.center[None], S, axis=0),
            "inertia": np.repeat(self.inertia[None], S, axis=0),
            "markers": np.repeat(self.markers[None], S, axis=0),
            "stiffness": [e["stiffness"] for e in self.elements],
            "damping": [e["damping"] for e in self.elements],
        }

    def sampled(self, values):
        """The per-sample bodies, markers and element matrices of the inputs' values (:func:`pipeline.inference.sampling.physical_values`).

        Returns
        -------
        dict
            ``mass`` (S, 2) kg, ``center`` (S, 2, 3) m, ``inertia`` (S, 2, 3, 3)
            kg*m^2, ``markers`` (S, n_markers, 3) m, ``stiffness`` and
            ``damping``: per element (S or 1, 6, 6).
        """
        S = len(values[0]) if values else 1
        base = self.base_sampled(S)
        mass, center, inertia, markers = base["mass"], base["center"], base["inertia"], base["markers"]
        stiffness, damping = base["stiffness"], base["damping"]
        layer = {"cortical": None, "trabecular": None, "thickness": None}
        for index, (record, value) in enumerate(zip(self.inputs, values)):
            if record["kind"] == "density":
                layer[record["which"]] = value
            elif record["kind"] == "thickness":
                layer["thickness"] = value
            elif record["kind"] == "reading" and index in self.reading_bodies:
                options = self.reading_bodies[index]
                for b, body in enumerate(assembly.BODIES):
                    mass[:, b] = np.array([o[body][0] for o in options])[value]
                    inertia[:, b] = np.array([o[body][1] for o in options])[value]
            elif record["kind"] == "reading":
                element, matrices = self.reading_elements[index]
                stiffness[element] = matrices[value]
        if any(v is not None for v in layer.values()):
            defaults = self.layers
            rho_c = (
                layer["cortical"] if layer["cortical"] is not None else np.full(S, defaults["cortical_density_mg_mm3"])
            )
            rho_t = (
                layer["trabecular"]
                if layer["trabecular"] is not None
                else np.full(S, defaults["trabecular_density_mg_mm3"])
            )
            f = layer["thickness"] if layer["thickness"] is not None else np.full(S, defaults["thickness_fraction"])
            mass, center, inertia = bodies_from_splits(self.splits, rho_c, rho_t, f)
        for record, value in zip(self.inputs, values):
            if record["kind"] == "element":
                k = next(i for i, e in enumerate(self.elements) if e["name"] == record["element"])
                for part, matrices in (("stiffness", stiffness), ("damping", damping)):
                    if part in record["parts"]:
                        matrices[k] = value[:, None, None] * matrices[k]
            elif record["kind"] == "common_factor":
                for k, element in enumerate(self.elements):
                    if element["name"] in record["elements"]:
                        stiffness[k] = value[:, None, None] * stiffness[k]
                        damping[k] = value[:, None, None] * damping[k]
            elif record["kind"] == "body_factor":
                b = assembly.BODIES.index(record["body"])
                if record["what"] == "mass":
                    mass[:, b] = mass[:, b] * value
                else:
                    inertia[:, b] = inertia[:, b] * value[:, None, None]
            elif record["kind"] == "displacement" and record["marker"] is not None:
                markers[:, self.marker_names.index(record["marker"])] += value
            elif record["kind"] == "displacement":
                center[:, assembly.BODIES.index(record["body"])] += value
        return {
            "mass": mass,
            "center": center,
            "inertia": inertia,
            "markers": markers,
            "stiffness": stiffness,
            "damping": damping,
        }

    def matrices(self, sampled):
        """Batched :func:`pipeline.dynamics.assembly.assemble`: M, D, K (S, 9, 9) and h (S, 9)."""
        center, markers = sampled["center"], sampled["markers"]
        M = mass_matrices(sampled["mass"], sampled["inertia"])
        S = M.shape[0]
        K = np.zeros((S, assembly.N_COORDINATES, assembly.N_COORDINATES))
        D = np.zeros_like(K)

        def jacobian(body, point):
            if body == assembly.GROUND:
                return np.zeros((S, 6, assembly.N_COORDINATES))
            return point_jacobians(body, center[:, assembly.BODIES.index(body)], point)

        for k, element in enumerate(self.elements):
            point = markers[:, element["marker"]]
            G = jacobian(element["body_b"], point) - jacobian(element["body_a"], point)
            GT = np.swapaxes(G, -1, -2)
            K += GT @ sampled["stiffness"][k] @ G
            D += GT @ sampled["damping"][k] @ G
        carried = jacobian(self.excitation_body, markers[:, self.excitation_marker])
        h = np.swapaxes(carried, -1, -2) @ self.load
        return M, D, K, h

    def output_rows(self, sampled):
        """Rows c (S, 9) of the umbo's and the footplate's displacement along y."""
        rows = {}
        for name, (body, marker) in RESPONSE_POINTS.items():
            b = assembly.BODIES.index(body)
            point = sampled["markers"][:, self.marker_names.index(marker)]
            rows[name] = point_jacobians(body, sampled["center"][:, b], point)[:, 1, :]
        return rows

    def responses(self, M, D, K, h, rows, frequencies_hz):
        """Batched :func:`pipeline.dynamics.response.frequency_response`: displacement per newton (S, F) of each row."""
        w = 2 * np.pi * np.asarray(frequencies_hz, dtype=float)[None, :, None, None]
        scale = np.exp2(np.round(-0.5 * np.log2(np.diagonal(M, axis1=-2, axis2=-1))))  # (S, 9)
        outer = (scale[:, :, None] * scale[:, None, :])[:, None]
        Z = ((K[:, None] - w**2 * M[:, None]) + 1j * w * D[:, None]) * outer
        rhs = (scale * h / self.amplitude)[:, None, :, None]
        q = np.linalg.solve(Z, np.broadcast_to(rhs, Z.shape[:-1] + (1,)))[..., 0] * scale[:, None, :]
        return {name: np.einsum("sfi,si->sf", q, row) for name, row in rows.items()}

    def evaluate(self, values, damped=True, bands=True):
        """Every output of a batch (no Python loop over samples).

        Parameters
        ----------
        values : list of ndarray
            :func:`pipeline.inference.sampling.physical_values` of the batch.
        damped : bool
            Also the damping ratios and the mode-1 type (the state-matrix eigenproblem).
        bands : bool
            Also the responses at the band frequencies (else 1 kHz only).

        Returns
        -------
        dict
            The scalar outputs of :data:`pipeline.inference.uncertainty.OUTPUTS` ((S,) each), ``real_first_three``
            ((S,) bool), ``mode_1_type`` ((S,) int, :func:`pipeline.inference.mode_types.mode_type_label`),
            and per response point ``<point>_band`` ((S, F) magnitude of the
            velocity per pascal, or per newton without a TM area).
        """
        sampled = self.sampled(values)
        M, D, K, h = self.matrices(sampled)
        frequencies, real = batched_undamped_frequencies(M, K)
        result = {
            "f1_hz": frequencies[:, 0],
            "f2_hz": frequencies[:, 1],
            "f3_hz": frequencies[:, 2],
            "real_first_three": real[:, :3].all(axis=-1),
        }
        markers = {name: sampled["markers"][:, k] for k, name in enumerate(self.marker_names)}
        result["lever_ratio"] = lever_ratios(markers)
        frequencies = self.frequencies_hz if bands else self.frequencies_hz[:1]
        rows = self.output_rows(sampled)
        displacement = self.responses(M, D, K, h, rows, frequencies)
        w = 2 * np.pi * frequencies
        per = 1.0 if self.tm_area_m2 is None else self.tm_area_m2
        for name, values_f in displacement.items():
            velocity = np.abs(values_f) * w * per
            with np.errstate(divide="ignore"):  # a point the load does not move: -inf dB, no Sobol indices
                result[f"{name}_velocity_1khz_db"] = 20 * np.log10(velocity[:, 0])
            if bands:
                result[f"{name}_band"] = velocity[:, 1:]
        if bands:
            plate = modal_transfer(M, D, K, h / self.amplitude, {"footplate": rows["footplate"]}, self.peak_hz)[
                "footplate"
            ]
            result["footplate_peak_hz"] = peak_frequencies(self.peak_hz, np.abs(plate) * 2 * np.pi * self.peak_hz)
        if damped:
            zeta, _, shape1 = damped_first_modes(M, D, K)
            for k in range(3):
                result[f"damping_ratio_{k + 1}"] = zeta[:, k]
            result["mode_1_type"] = np.where(
                np.isfinite(zeta[:, 0]), mode_types(shape1, sampled["center"], markers), -1
            )
        return result

    # --- the per-sample reference ---

    def sample_input(self, values, s):
        """The model input of sample s, for the stage functions (:func:`pipeline.dynamics.assembly.assemble` ...).

        Built from the same sampled bodies, markers and element matrices, as
        plain JSON-like lists, so that the batched algebra is checked
        against the stages' own assembly and analysis.
        """
        sampled = self.sampled([v[s : s + 1] for v in values])
        document = dict(self.model_input)
        document["bodies"] = {
            body: {
                "mass": float(sampled["mass"][0, b]),
                "center_of_mass": sampled["center"][0, b].tolist(),
                "inertia": sampled["inertia"][0, b].tolist(),
            }
            for b, body in enumerate(assembly.BODIES)
        }
        document["markers"] = {name: sampled["markers"][0, k].tolist() for k, name in enumerate(self.marker_names)}
        document["elements"] = [
            {
                **e,
                "stiffness": np.broadcast_to(sampled["stiffness"][k], (1, 6, 6))[0].tolist(),
                "damping": np.broadcast_to(sampled["damping"][k], (1, 6, 6))[0].tolist(),
            }
            for k, e in enumerate(self.model_input["elements"])
        ]
        return document
