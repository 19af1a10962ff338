"""Uncertainty and sensitivity of the headline numbers: specs, sampling, batched evaluation, quantiles, Sobol.

The pure kernel of ``python -m pipeline uq`` (the file wrapper is
:mod:`pipeline.stages.uq`, cohorts :mod:`pipeline.cohort`).

Inputs (a SPEC names one and its distribution, ``NAME:DIST[:PARAM...]``)
------------------------------------------------------------------------
``ELEMENT``, ``ELEMENT.stiffness``, ``ELEMENT.damping``
    a positive factor on an element's entries (the names of
    :func:`pipeline.inference.fit.parse_free`): ``lognormal:SIGMA`` (median 1, log-sd
    SIGMA) or ``uniform:LOW:HIGH``;
``body.MIC.mass``, ``body.MIC.inertia``, ``body.stapes.mass``, ``body.stapes.inertia``
    a factor on a body's mass (centre kept) or inertia tensor, as above;
``body.MIC.center``, ``body.stapes.center``, ``landmark.LABEL``
    a displacement of a centre of gravity or a marker: ``normal_mm:SD``,
    each model-frame coordinate moved by N(0, SD^2) mm (three variables,
    one input: Sobol indices are of the three together);
``density.cortical``, ``density.trabecular``
    mg/mm^3, ``uniform:LOW:HIGH`` or ``normal:MEAN:SD``; a specimen with
    meshes only (its layer splits, below);
``thickness_fraction``
    f of eq. 4.2, ``uniform:LOW:HIGH`` within the span of the splits;
``reading.KEY``
    a damaged seed entry (:data:`pipeline.core.seed.READINGS`): ``choice``
    (every option that gives a model, equal weights), ``choice:A,B`` or
    ``choice:A=0.8,B=0.2``.

An unknown name, a distribution the input does not take, a malformed or
out-of-range parameter, a name given twice, an option that gives no model:
one-line :class:`~pipeline.core.errors.UserError` naming the SPEC.

Two-density bodies
------------------
Mass, first and second moments of a bone are linear in the two densities
once shell and core are split: ``rho_c (bone - core) + rho_t core``
(:mod:`pipeline.stages.layers`). The core depends on the thickness fraction f; its
volume integrals are precomputed at a few fractions (``layer_splits.json``:
:data:`pipeline.mesh.layer_splits.SPLIT_FRACTIONS` and the specimen's own, recorded by
stage 05 and completed by the uq stage) and interpolated quadratically in f
through f = 0, where the core is the whole bone, and the splits
(:func:`_interpolate`). The error of that interpolation is measured
(:func:`thickness_interpolation_error`) against a split at
:data:`pipeline.mesh.layer_splits.SPLIT_CHECK_FRACTION` that is never a node.

Sampling
--------
Every input is a function of uniform variables u in (0, 1): an inverse CDF
(lognormal, normal) or a scale (uniform); a ``choice`` is a uniform cut at
the cumulative weights, which is how a discrete input enters Saltelli's
scheme (its indices are those of the reading). Quantiles come from plain
Monte-Carlo draws (numpy ``default_rng``; chunk k of a run draws from
``SeedSequence(seed).spawn`` child k, so a chunk's samples do not depend on
which machine draws them or in what order). Sobol first-order and total
indices come from Saltelli's scheme (SALib ``sample.sobol``, scrambled
Sobol' sequence with the seed; ``analyze.sobol`` with a seeded bootstrap for
the 95 % confidence), one group per SPEC.

Batched evaluation
------------------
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

import math
import re
import warnings

import numpy as np
from scipy.special import ndtri

from ..dynamics import assembly
from ..dynamics.classification import FOOTPLATE_HALF_LENGTH_M, FOOTPLATE_HALF_WIDTH_M, HINGE_ANGLE_MAX_DEG, HINGE_DISTANCE_MAX, PISTON_SHARE_MIN, STILL_RTOL
from ..dynamics.modes import COMPLEX_RTOL, ZERO_RTOL
from ..core import seed
from ..mesh import massprops
from ..core.errors import UserError

#: Quantile levels reported, percent.
LEVELS = (2.5, 50.0, 97.5)
#: u is kept this far inside (0, 1) so that an inverse CDF stays finite (|z| <= 7).
U_EPS = 1e-12
#: Samples per evaluation chunk: fixed, so chunk boundaries depend only on the sample count.
CHUNK = 1024
#: Frequency of the Sobol responses, Hz.
RESPONSE_HZ = 1000.0
#: Band of the frequency-response magnitude quantiles: log-spaced, Hz.
BAND_HZ, BAND_POINTS = (100.0, 10000.0), 25
#: Bootstrap resamples of SALib's confidence intervals, and their level.
SOBOL_RESAMPLES, SOBOL_CONF = 100, 0.95
#: An output whose sample standard deviation is below this times its mean is constant: indices 0.
CONSTANT_RTOL = 1e-12

#: Scalar outputs: name -> (unit, what).
OUTPUTS = {
    "f1_hz": ("Hz", "first undamped eigenfrequency"),
    "f2_hz": ("Hz", "second undamped eigenfrequency"),
    "f3_hz": ("Hz", "third undamped eigenfrequency"),
    "damping_ratio_1": ("1", "damping ratio of the first oscillatory mode"),
    "damping_ratio_2": ("1", "damping ratio of the second oscillatory mode"),
    "damping_ratio_3": ("1", "damping ratio of the third oscillatory mode"),
    "lever_ratio": ("1", "L1/L2 about KH5-KA1"),
    "umbo_velocity_1khz_db": ("dB re 1 m/(s*Pa)", "umbo velocity along y per pascal at 1 kHz"),
    "footplate_velocity_1khz_db": ("dB re 1 m/(s*Pa)", "footplate velocity along y per pascal at 1 kHz"),
}
#: Outputs that get Sobol indices.
SOBOL_OUTPUTS = ("f1_hz", "f2_hz", "f3_hz", "lever_ratio", "damping_ratio_1", "umbo_velocity_1khz_db",
                 "footplate_velocity_1khz_db")
#: Response outputs: name -> (body, marker) of a displacement along y.
RESPONSE_POINTS = {"umbo": ("MIC", "KH7"), "footplate": ("stapes", "KAR")}

FACTOR_DISTS = ("lognormal", "uniform")
BODY_FACTORS = ("mass", "inertia")
DENSITIES = ("cortical", "trabecular")


# --- specs ----------------------------------------------------------------------------------


def _number(text, spec, what, source):
    try:
        value = float(text)
    except ValueError:
        raise UserError(source, f"SPEC {spec!r}: {what} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise UserError(source, f"SPEC {spec!r}: {what} must be finite, got {text!r}")
    return value


def _distribution(spec, dist, params, allowed, source):
    """(dist, params) checked: the distribution is one the input takes, with valid parameters."""
    if dist not in allowed:
        raise UserError(source, f"SPEC {spec!r}: this input takes {' or '.join(allowed)}, not {dist!r}")
    counts = {"lognormal": 1, "uniform": 2, "normal": 2, "normal_mm": 1}
    if len(params) != counts[dist]:
        shape = {"lognormal": "lognormal:SIGMA", "uniform": "uniform:LOW:HIGH", "normal": "normal:MEAN:SD",
                 "normal_mm": "normal_mm:SD"}[dist]
        raise UserError(source, f"SPEC {spec!r}: give {shape}")
    values = [_number(p, spec, "a parameter", source) for p in params]
    if dist in ("lognormal", "normal_mm") and not values[0] > 0:
        raise UserError(source, f"SPEC {spec!r}: the spread must be positive, got {params[0]}")
    if dist == "uniform" and not values[0] < values[1]:
        raise UserError(source, f"SPEC {spec!r}: uniform needs LOW < HIGH, got {params[0]}, {params[1]}")
    if dist == "normal" and not values[1] > 0:
        raise UserError(source, f"SPEC {spec!r}: the standard deviation must be positive, got {params[1]}")
    return values


def parse_spec(text, model_input, splits=None, source=None):
    """One SPEC ``NAME:DIST[:PARAM...]`` as an input record.

    Parameters
    ----------
    text : str
    model_input : dict
        The model input of docs/design.md (names of elements, markers, readings).
    splits : dict, optional
        Stage 05's ``layer_splits.json``; without it densities and the
        thickness fraction are refused.
    source : str, optional
        Named first in error messages (``--vary``, specimen.toml).

    Returns
    -------
    dict
        ``name``, ``spec``, ``kind`` (``element``, ``body_factor``,
        ``displacement``, ``density``, ``thickness``, ``reading``), ``dist``,
        ``params``, ``dim`` (variables: 1, or 3 for a displacement) and the
        kind's target (``element``/``parts``, ``body``/``what``, ``marker``,
        ``key``/``options``/``weights``).
    """
    if not isinstance(text, str) or text.count(":") < 1 or not text.split(":")[0]:
        raise UserError(source, f"SPEC {text!r}: give NAME:DIST[:PARAM...], e.g. lig_annulare.stiffness:lognormal:0.3")
    name, dist, *params = text.split(":")
    record = {"name": name, "spec": text, "dist": dist, "dim": 1}
    elements = [e["name"] for e in model_input["elements"]]
    head, _, rest = name.partition(".")
    if head in elements:
        from .fit import parse_free

        free = parse_free([name], model_input, source)[0]
        record.update(kind="element", element=free["element"], parts=list(free["parts"]),
                      params=_distribution(text, dist, params, FACTOR_DISTS, source))
        if dist == "uniform" and not record["params"][0] > 0:
            raise UserError(source, f"SPEC {text!r}: a factor must stay positive (LOW > 0)")
    elif head == "body":
        body, _, what = rest.partition(".")
        if body not in assembly.BODIES or what not in BODY_FACTORS + ("center",):
            raise UserError(source, f"SPEC {text!r}: a body input is body.MIC|stapes.mass|inertia|center")
        if what == "center":
            record.update(kind="displacement", body=body, marker=None, dim=3,
                          params=_distribution(text, dist, params, ("normal_mm",), source))
        else:
            record.update(kind="body_factor", body=body, what=what,
                          params=_distribution(text, dist, params, FACTOR_DISTS, source))
            if dist == "uniform" and not record["params"][0] > 0:
                raise UserError(source, f"SPEC {text!r}: a factor must stay positive (LOW > 0)")
    elif head == "landmark":
        if rest not in model_input["markers"]:
            raise UserError(source, f"SPEC {text!r}: no marker {rest!r} in the model "
                                    f"(markers: {', '.join(model_input['markers'])})")
        record.update(kind="displacement", body=None, marker=rest, dim=3,
                      params=_distribution(text, dist, params, ("normal_mm",), source))
    elif head == "density":
        if rest not in DENSITIES:
            raise UserError(source, f"SPEC {text!r}: a density is density.cortical or density.trabecular")
        _needs_splits(text, splits, source)
        record.update(kind="density", which=rest, params=_distribution(text, dist, params, ("uniform", "normal"), source))
        low = record["params"][0] if dist == "uniform" else record["params"][0] - 7 * record["params"][1]
        if not low > 0:
            raise UserError(source, f"SPEC {text!r}: the density must stay positive"
                                    + (" (MEAN - 7 SD > 0)" if dist == "normal" else " (LOW > 0)"))
    elif name == "thickness_fraction":
        _needs_splits(text, splits, source)
        record.update(kind="thickness", params=_distribution(text, dist, params, ("uniform",), source))
        nodes = split_fractions(splits)
        if record["params"][0] < nodes[0] - 1e-12 or record["params"][1] > nodes[-1] + 1e-12:
            raise UserError(source, f"SPEC {text!r}: the layer splits span f = {nodes[0]:g}-{nodes[-1]:g} "
                                    "(outside it the core would be extrapolated)")
    elif head == "reading":
        record.update(kind="reading", key=rest, **_choice(text, rest, dist, params, model_input, source))
    else:
        raise UserError(source, f"SPEC {text!r}: unknown input {name!r}; inputs are ELEMENT[.stiffness|.damping] "
                                f"(elements: {', '.join(elements)}), body.MIC|stapes.mass|inertia|center, "
                                "landmark.LABEL, density.cortical|trabecular, thickness_fraction, reading.KEY")
    return record


def _needs_splits(text, splits, source):
    if splits is None:
        raise UserError(source, f"SPEC {text!r}: densities and the thickness fraction need a specimen with meshes "
                                "(--specimen: stage 05's layer_splits.json)")


def _choice(text, key, dist, params, model_input, source):
    """Options and weights of a reading's ``choice``."""
    if key not in seed.READINGS:
        raise UserError(source, f"SPEC {text!r}: unknown reading {key!r} (readings: {', '.join(seed.READINGS)})")
    if dist != "choice" or len(params) > 1:
        raise UserError(source, f"SPEC {text!r}: a reading takes choice, choice:A,B or choice:A=0.5,B=0.5")
    valid = reading_options(model_input, key, source=f"SPEC {text!r}")
    if params and params[0]:
        options, weights = [], []
        for item in params[0].split(","):
            option, _, weight = item.partition("=")
            if option not in seed.READINGS[key].options:
                raise UserError(source, f"SPEC {text!r}: {option!r} is not an option of {key} "
                                        f"({', '.join(seed.READINGS[key].options)})")
            if option in options:
                raise UserError(source, f"SPEC {text!r}: option {option!r} given twice")
            if option not in valid:
                raise UserError(source, f"SPEC {text!r}: option {option!r} of {key} gives no model "
                                        f"({valid_reason(model_input, key, option)})")
            options.append(option)
            weights.append(_number(weight, text, "a weight", source) if weight else 1.0)
        if any(not w > 0 for w in weights):
            raise UserError(source, f"SPEC {text!r}: weights must be positive")
    else:
        options, weights = list(valid), [1.0] * len(valid)
    if len(options) < 2:
        raise UserError(source, f"SPEC {text!r}: {key} has only {', '.join(options) or 'no'} option(s) that give a "
                                "model here: nothing to choose")
    total = sum(weights)
    return {"options": options, "weights": [w / total for w in weights], "params": []}


def reading_applies(model_input, key):
    """Whether a reading changes this model input (body readings need the seed's Table 4.3 bodies)."""
    provenance = model_input.get("provenance", {})
    if "readings" not in model_input or "parameters" not in provenance:
        return False
    return key not in seed.TABLE_4_3_READING_KEYS or bool(provenance.get("bodies_from_seed"))


def reading_options(model_input, key, source=None):
    """The options of a reading that give a model here (a valid rigid body), in the reading's order."""
    if not reading_applies(model_input, key):
        raise UserError(source, f"reading {key!r} does not apply to this model input (a body reading needs the "
                                "seed's Table 4.3 bodies; any reading needs the model input's readings and provenance)")
    return [option for option in seed.READINGS[key].options if valid_reason(model_input, key, option) is None]


def valid_reason(model_input, key, option):
    """None when the option gives a model, else why not (one phrase)."""
    from ..dynamics import rigidbody

    if key in ("annular_KRYg", "tm_KTab"):
        return None
    bodies = _reading_bodies(model_input, key, option)
    for name, (mass, inertia) in bodies.items():
        result = rigidbody.check_inertia(inertia, mass)
        if not result["valid"]:
            return f"the {name} tensor is no rigid body: {', '.join(result['failed'])}"
    return None


def _reading_bodies(model_input, key, option):
    """Body name -> (mass kg, inertia kg*m^2, model axes) of Table 4.3 with one reading changed."""
    from ..anatomy import earside

    chosen = {**model_input["readings"], key: option}
    tables = seed.table_4_3(mic_tensor=chosen["mic_tensor"], stapes_tensor=chosen["stapes_tensor"],
                            stapes_mass=chosen["stapes_mass"])
    mirror = model_input.get("ear", {}).get("parameters_mirrored", False)
    return {name: (mass, earside.mirror_tensor(inertia) if mirror else np.asarray(inertia, dtype=float))
            for name, (mass, inertia) in tables.items()}


def parse_specs(texts, model_input, splits=None, source=None):
    """Every SPEC of a run, checked together (no name twice, no overlapping element parts).

    Returns
    -------
    list of dict
        :func:`parse_spec` records, in the given order.
    """
    if not texts:
        raise UserError(source, "nothing to vary: give --vary SPEC ... (or [uq] vary / the default budget)")
    records, names = [], set()
    for text in texts:
        record = parse_spec(text, model_input, splits, source)
        if record["name"] in names:
            raise UserError(source, f"SPEC {text!r}: {record['name']} is varied twice")
        names.add(record["name"])
        records.append(record)
    element_names = [r["name"] for r in records if r["kind"] == "element"]
    if element_names:
        from .fit import parse_free

        parse_free(element_names, model_input, source)  # refuses ELEMENT beside ELEMENT.stiffness
    return records


# --- layer splits (two-density bodies) ---------------------------------------------------------


def split_fractions(splits):
    """The thickness fractions of the interpolation's nodes, ascending: 0 (the core is the bone) and the splits."""
    fractions = None
    for bone in splits["bones"].values():
        own = sorted(c["thickness_fraction"] for c in bone["cores"])
        fractions = own if fractions is None else sorted(set(fractions) & set(own))
    return [0.0] + [f for f in fractions if f > 0]


def _split_arrays(splits):
    """Node fractions (n,) and per bone its body, bone integrals and core integrals at the nodes, mm."""
    fractions = split_fractions(splits)
    bones = {}
    for name, entry in splits["bones"].items():
        whole = entry["bone"]
        by_f = {c["thickness_fraction"]: c for c in entry["cores"]}
        cores = [whole if f == 0 else by_f[f] for f in fractions]
        bones[name] = {
            "body": splits["body_of_bone"][name],
            "bone": (float(whole["volume_mm3"]), np.asarray(whole["first_mm4"], dtype=float),
                     np.asarray(whole["second_mm5"], dtype=float)),
            "cores": (np.array([c["volume_mm3"] for c in cores], dtype=float),
                      np.array([c["first_mm4"] for c in cores], dtype=float),
                      np.array([c["second_mm5"] for c in cores], dtype=float)),
        }
    return np.asarray(fractions, dtype=float), bones


def _interpolate(fractions, values, f):
    """Quadratic (Lagrange) interpolation through the three nodes nearest each f: (S, ...) from nodes (n, ...).

    The stencil of f in [f_k, f_k+1] is nodes k-1, k, k+1 (k, k+1, k+2 at the
    first interval), so a node's value is returned exactly; with two nodes the
    interpolation is linear.
    """
    f = np.clip(np.atleast_1d(np.asarray(f, dtype=float)), fractions[0], fractions[-1])
    n = len(fractions)
    if n == 2:
        w = (f - fractions[0]) / (fractions[1] - fractions[0])
        shape = (-1,) + (1,) * (values.ndim - 1)
        return values[0] * (1 - w).reshape(shape) + values[1] * w.reshape(shape)
    interval = np.clip(np.searchsorted(fractions, f, side="right") - 1, 0, n - 2)
    first = np.clip(interval - 1, 0, n - 3)
    result = 0.0
    for j in range(3):
        node = first + j
        weight = np.ones_like(f)
        for m in range(3):
            if m != j:
                other = first + m
                weight = weight * (f - fractions[other]) / (fractions[node] - fractions[other])
        shape = (-1,) + (1,) * (values.ndim - 1)
        result = result + values[node] * weight.reshape(shape)
    return result


def bodies_from_splits(splits, rho_c, rho_t, fraction, cores=None):
    """The model's two bodies (SI) of a batch of densities and thickness fractions.

    Parameters
    ----------
    splits : dict
        ``layer_splits.json`` of stage 05 (volume integrals about the model
        origin in model axes, mm).
    rho_c, rho_t : (S,) array_like
        Cortical and trabecular densities, mg/mm^3.
    fraction : (S,) array_like
        Thickness fraction f of eq. 4.2; the core's integrals are
        interpolated (:func:`_interpolate`) between f = 0 and the splits.
    cores : dict, optional
        Bone -> core integrals (``volume_mm3``, ``first_mm4``,
        ``second_mm5``) to use instead of the interpolation (the check split).

    Returns
    -------
    mass : (S, 2) float
        kg, bodies in the order of :data:`pipeline.dynamics.assembly.BODIES`.
    center : (S, 2, 3) float
        Centres of gravity, m, model frame.
    inertia : (S, 2, 3, 3) float
        About the centre of gravity, kg*m^2, model axes.
    """
    rho_c, rho_t, fraction = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (rho_c, rho_t, fraction))
    fractions, bones = _split_arrays(splits)
    S = len(fraction)
    totals = {body: [np.zeros(S), np.zeros((S, 3)), np.zeros((S, 3, 3))] for body in assembly.BODIES}
    for name, entry in bones.items():
        if cores is None:
            core = [_interpolate(fractions, c, fraction) for c in entry["cores"]]
        else:
            given = cores[name]
            core = [np.full(S, float(given["volume_mm3"])), np.tile(np.asarray(given["first_mm4"], dtype=float), (S, 1)),
                    np.tile(np.asarray(given["second_mm5"], dtype=float), (S, 1, 1))]
        for k, (whole, part) in enumerate(zip(entry["bone"], core)):
            shape = (-1,) + (1,) * (part.ndim - 1)
            (body_part,) = massprops.two_density_integrals((whole,), (part,), rho_c.reshape(shape), rho_t.reshape(shape))
            totals[entry["body"]][k] = totals[entry["body"]][k] + body_part
    mass = np.stack([totals[b][0] for b in assembly.BODIES], axis=1)
    first = np.stack([totals[b][1] for b in assembly.BODIES], axis=1)
    second = np.stack([totals[b][2] for b in assembly.BODIES], axis=1)
    center = first / mass[..., None]
    central = second - mass[..., None, None] * center[..., :, None] * center[..., None, :]
    inertia = np.trace(central, axis1=-2, axis2=-1)[..., None, None] * np.eye(3) - central
    # mg -> kg, mm -> m, mg*mm^2 -> kg*m^2.
    return mass * 1e-6, center * 1e-3, inertia * 1e-12


def thickness_interpolation_error(splits, evaluator=None):
    """The interpolation in f, measured at the check split (never an interpolation node).

    Returns
    -------
    dict
        ``nodes`` (fractions), ``check_fraction``, ``densities_mg_mm3``,
        ``per_body``: the relative difference of mass, of the centre (its
        shift over the body's radius of gyration) and the largest of the
        principal moments, interpolated against the check split's body; with
        an evaluator also ``frequencies``: f1-f3 of the model with either
        body (the specimen's densities, everything else as given).
    """
    check = splits["check"]
    fraction = next(iter(check.values()))["thickness_fraction"]
    rho_c, rho_t = splits["layers"]["cortical_density_mg_mm3"], splits["layers"]["trabecular_density_mg_mm3"]
    scheme = bodies_from_splits(splits, [rho_c], [rho_t], [fraction])
    exact = bodies_from_splits(splits, [rho_c], [rho_t], [fraction], cores=check)
    per_body = {}
    for b, body in enumerate(assembly.BODIES):
        gyration = math.sqrt(np.trace(exact[2][0, b]) / exact[0][0, b])
        moments = np.linalg.eigvalsh(exact[2][0, b])
        per_body[body] = {
            "mass": float(scheme[0][0, b] / exact[0][0, b] - 1),
            "center_over_gyration_radius": float(np.linalg.norm(scheme[1][0, b] - exact[1][0, b]) / gyration),
            "principal_moments": float(np.max(np.abs(np.linalg.eigvalsh(scheme[2][0, b]) / moments - 1)))}
    result = {"nodes": split_fractions(splits), "check_fraction": fraction,
              "check_grid": next(iter(check.values()))["grid"], "densities_mg_mm3": [rho_c, rho_t],
              "per_body": per_body,
              "largest": max(max(abs(v) for v in entry.values()) for entry in per_body.values())}
    if evaluator is not None:
        freqs = []
        for bodies in (scheme, exact):
            sampled = evaluator.base_sampled(1)
            sampled.update(mass=bodies[0], center=bodies[1], inertia=bodies[2])
            M, _, K, _ = evaluator.matrices(sampled)
            freqs.append(undamped_frequencies(M, K)[0][0, :3])
        result["frequencies"] = {"interpolated_hz": freqs[0].tolist(), "check_split_hz": freqs[1].tolist(),
                                 "largest_relative": float(np.max(np.abs(freqs[0] / freqs[1] - 1)))}
    return result


# --- sampling -------------------------------------------------------------------------------


def variable_names(inputs):
    """(names of the uniform variables, their group = the SPEC's name), in input order."""
    names, groups = [], []
    for record in inputs:
        for k in range(record["dim"]):
            names.append(record["name"] if record["dim"] == 1 else f"{record['name']}[{'xyz'[k]}]")
            groups.append(record["name"])
    return names, groups


def monte_carlo_u(n, n_variables, seed_value, chunk):
    """Uniform draws (n, d) of Monte-Carlo chunk ``chunk``: ``SeedSequence(seed).spawn`` child ``chunk``."""
    child = np.random.SeedSequence(int(seed_value)).spawn(int(chunk) + 1)[int(chunk)]
    return np.random.default_rng(child).random((int(n), int(n_variables)))


def monte_carlo_chunks(n_samples, chunk=None):
    """(start, stop) of the chunks of n samples (:data:`CHUNK` each): a function of the sample count only."""
    chunk = CHUNK if chunk is None else int(chunk)
    return [(a, min(a + chunk, n_samples)) for a in range(0, n_samples, chunk)]


def saltelli_u(inputs, n_base, seed_value):
    """Saltelli's design (n_base (G + 2), d) on the unit cube, one group per input, without second order.

    The rows of SALib's ``sample.sobol`` (scrambled Sobol' sequence of 2d
    dimensions from scipy's ``qmc.Sobol`` with the seed; per base point the
    row A, one row per group with that group's columns taken from B, and
    the row B), built with array indexing instead of SALib's Python loop
    (``tests/test_uq.py`` checks the two are equal).
    """
    from scipy.stats import qmc

    _, groups = variable_names(inputs)
    d = len(groups)
    base = qmc.Sobol(d=2 * d, scramble=True, seed=int(seed_value)).random(int(n_base))
    A, B = base[:, :d], base[:, d:]
    names = list(dict.fromkeys(groups))
    blocks = [A]
    for name in names:
        mixed = A.copy()
        columns = [j for j, g in enumerate(groups) if g == name]
        mixed[:, columns] = B[:, columns]
        blocks.append(mixed)
    blocks.append(B)
    return np.stack(blocks, axis=1).reshape(-1, d)


def saltelli_u_salib(inputs, n_base, seed_value):
    """The same design from SALib's ``sample.sobol`` itself (the reference of :func:`saltelli_u`)."""
    from SALib.sample import sobol as sobol_sample

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return sobol_sample.sample(salib_problem(inputs), int(n_base), calc_second_order=False, scramble=True,
                                   seed=int(seed_value))


def salib_problem(inputs):
    names, groups = variable_names(inputs)
    return {"num_vars": len(names), "names": names, "bounds": [[0.0, 1.0]] * len(names), "groups": groups}


def physical_values(inputs, u):
    """The inputs' values of uniform draws u (S, d).

    Returns
    -------
    list of ndarray
        Per input: (S,) factors, densities or fractions; (S, 3) displacements
        in m; (S,) int option indices of a choice.
    """
    u = np.clip(np.asarray(u, dtype=float), U_EPS, 1 - U_EPS)
    values, column = [], 0
    for record in inputs:
        block = u[:, column: column + record["dim"]]
        column += record["dim"]
        dist, p = record["dist"], record["params"]
        if dist == "lognormal":
            values.append(np.exp(p[0] * ndtri(block[:, 0])))
        elif dist == "uniform":
            values.append(p[0] + (p[1] - p[0]) * block[:, 0])
        elif dist == "normal":
            values.append(p[0] + p[1] * ndtri(block[:, 0]))
        elif dist == "normal_mm":
            values.append(p[0] * 1e-3 * ndtri(block))
        elif dist == "choice":
            edges = np.cumsum(record["weights"])[:-1]
            values.append(np.searchsorted(edges, block[:, 0], side="right"))
        else:  # parse_spec admits nothing else
            raise ValueError(dist)
    return values


# --- batched model ----------------------------------------------------------------------------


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
    axis = markers["KA1"] - markers["KH5"]
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    l1 = np.linalg.norm(np.cross(markers["KH7"] - markers["KH5"], axis), axis=-1)
    l2 = np.linalg.norm(np.cross(markers["KAS"] - markers["KH5"], axis), axis=-1)
    return l1 / l2


def undamped_frequencies(M, K):
    """Batched undamped frequencies, Hz, ascending (S, 9), and whether each w^2 is real and positive.

    The pencil scaled to a unit mass diagonal, reduced by the Cholesky factor
    L of M: the eigenvalues of ``L^-1 K L^-T`` (general: K need not be
    symmetric) are the w^2 of ``K v = w^2 M v``; frequencies are
    ``sqrt(|w^2|) / (2 pi)`` in the order of ``|w^2|``, as
    :func:`pipeline.dynamics.modes.undamped_modes` gives them.
    """
    scale = 1.0 / np.sqrt(np.diagonal(M, axis1=-2, axis2=-1))
    outer = scale[:, :, None] * scale[:, None, :]
    L = np.linalg.cholesky(M * outer)
    left = np.linalg.solve(L, K * outer)                              # L^-1 K
    reduced = np.swapaxes(np.linalg.solve(L, np.swapaxes(left, -1, -2)), -1, -2)   # L^-1 K L^-T
    w2 = np.linalg.eigvals(reduced)
    order = np.argsort(np.abs(w2), axis=-1, kind="stable")
    w2 = np.take_along_axis(w2, order, axis=-1)
    modulus = np.abs(w2)
    real = (np.abs(w2.imag) <= COMPLEX_RTOL * modulus) & (w2.real > 0)
    return np.sqrt(modulus) / (2 * np.pi), real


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
    S, N = M.shape[0], M.shape[1]
    both = np.linalg.solve(M, np.concatenate([K, D], axis=-1))
    A = np.zeros((S, 2 * N, 2 * N))
    A[:, :N, N:] = np.eye(N)
    A[:, N:, :N] = -both[:, :, :N]
    A[:, N:, N:] = -both[:, :, N:]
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


def _normalized(shapes):
    """Batched :func:`pipeline.dynamics.modes.normalize_shape` of rows (S, 9)."""
    largest = np.argmax(np.abs(shapes), axis=-1)
    pivot = np.take_along_axis(shapes, largest[:, None], axis=-1)
    norm = np.linalg.norm(shapes, axis=-1, keepdims=True)
    safe = np.where(np.abs(pivot) > 0, pivot, 1.0)
    return np.where(norm > 0, shapes * (np.conj(safe) / np.abs(safe)) / np.where(norm > 0, norm, 1.0), shapes)


#: Coarse mode-1 types (the label of :func:`pipeline.dynamics.classification.classify_mode` without its numbers).
MODE_TYPES_STAPES = ("stapes piston", "stapes rocking", "stapes still")
MODE_TYPES_MIC = ("MIC hinge about KH5-KA1", "MIC rotation (not about the hinge)", "MIC translation", "MIC still")


def coarse_mode_type(label):
    """The coarse type of a :func:`pipeline.dynamics.classification.classify_mode` label (numbers dropped)."""
    return re.sub(r"MIC rotation .*$", MODE_TYPES_MIC[1], label)


def mode_types(shapes, center, markers, footplate_half_axes_m=(FOOTPLATE_HALF_LENGTH_M,
                                                             FOOTPLATE_HALF_WIDTH_M)):
    """Batched coarse :func:`pipeline.dynamics.classification.classify_mode`: (S,) int codes stapes * 4 + MIC.

    ``MODE_TYPES_STAPES[code // 4] + " + " + MODE_TYPES_MIC[code % 4]`` is the label.
    """
    shape = _normalized(shapes)
    kh5, ka1 = markers["KH5"], markers["KA1"]
    length = np.linalg.norm(ka1 - kh5, axis=-1)
    rotation_columns = np.array([unit == "rad" for unit in assembly.COORDINATE_UNITS])
    weights = np.where(rotation_columns[None, :], length[:, None], 1.0)
    still = STILL_RTOL * np.max(np.abs(shape) * weights, axis=-1)
    # Footplate: piston at KAR against the rocking of the rim.
    arm = markers["KAR"] - center[:, 1]
    alpha, gamma = shape[:, 7], shape[:, 8]
    piston = np.abs(shape[:, 6] + gamma * arm[:, 0] - alpha * arm[:, 2])
    a, b = footplate_half_axes_m
    phasors = np.stack([gamma * a, -alpha * b], axis=-1)
    rocking = np.linalg.norm(np.stack([phasors.real, phasors.imag], axis=-1), ord=2, axis=(-2, -1))
    moves = piston + rocking > still
    share = np.where(moves, piston / np.where(moves, piston + rocking, 1.0), np.nan)
    stapes = np.where(~moves, 2, np.where(share >= PISTON_SHARE_MIN, 0, 1))
    # MIC: screw axis of the real motion.
    mic_moves = np.max(np.abs(shape[:, 0:3]), axis=-1) + length * np.max(np.abs(shape[:, 3:6]), axis=-1) > still
    real = np.where(mic_moves[:, None], shape.real, 0.0)
    u, theta = real[:, 0:3], real[:, 3:6]
    rot = np.linalg.norm(theta, axis=-1)
    turning = rot * length > 1e-12 * np.linalg.norm(u, axis=-1)
    safe = np.where(turning, rot, 1.0)
    direction = theta / safe[:, None]
    point = center[:, 0] + np.cross(theta, u) / (safe ** 2)[:, None]
    reference = ka1 - kh5
    cosine = np.abs(np.sum(direction * reference, axis=-1)) / length
    angle = np.degrees(np.arccos(np.minimum(cosine, 1.0)))
    distance = np.maximum(np.linalg.norm(np.cross(kh5 - point, direction), axis=-1),
                          np.linalg.norm(np.cross(ka1 - point, direction), axis=-1)) / length
    hinge = (angle <= HINGE_ANGLE_MAX_DEG) & (distance <= HINGE_DISTANCE_MAX)
    mic = np.where(~mic_moves, 3, np.where(~turning, 2, np.where(hinge, 0, 1)))
    return stapes * 4 + mic


def mode_type_label(code):
    return f"{MODE_TYPES_STAPES[code // 4]} + {MODE_TYPES_MIC[code % 4]}"


class Evaluator:
    """A model input and its inputs prepared for batched evaluation.

    Parameters
    ----------
    model_input : dict
        The model input of docs/design.md (checked by :func:`pipeline.dynamics.assembly.assemble`).
    inputs : list of dict
        :func:`parse_specs` records.
    splits : dict, optional
        Stage 05's ``layer_splits.json`` (densities, thickness fraction).
    band_hz : (F,) array_like, optional
        Frequencies of the response bands; default :data:`BAND_HZ`.
    """

    def __init__(self, model_input, inputs, splits=None, band_hz=None, source=None):
        base = assembly.assemble(model_input, source)  # checks the input once
        self.model_input = model_input
        self.inputs = inputs
        self.splits = splits
        self.band_hz = (np.geomspace(*BAND_HZ, BAND_POINTS) if band_hz is None else
                        np.asarray(band_hz, dtype=float))
        self.frequencies_hz = np.concatenate([[RESPONSE_HZ], self.band_hz])
        self.marker_names = list(model_input["markers"])
        self.markers = np.array([model_input["markers"][m] for m in self.marker_names], dtype=float)
        bodies = model_input["bodies"]
        self.mass = np.array([float(bodies[b]["mass"]) for b in assembly.BODIES])
        self.center = np.array([bodies[b]["center_of_mass"] for b in assembly.BODIES], dtype=float)
        self.inertia = np.array([0.5 * (np.asarray(bodies[b]["inertia"], dtype=float)
                                        + np.asarray(bodies[b]["inertia"], dtype=float).T) for b in assembly.BODIES])
        self.elements = []
        for element in model_input["elements"]:
            self.elements.append({
                "name": element["name"], "marker": self.marker_names.index(element["marker"]),
                "body_a": element["body_a"], "body_b": element["body_b"],
                "stiffness": assembly.element_matrix(element["stiffness"], "stiffness")[None],
                "damping": assembly.element_matrix(element["damping"], "damping")[None]})
        excitation = base["excitation"]
        self.excitation_marker = self.marker_names.index(excitation["marker"])
        self.excitation_body = excitation["body"]
        self.amplitude = excitation["amplitude_N"]
        self.load = np.concatenate([excitation["amplitude_N"] * np.asarray(excitation["direction"]), np.zeros(3)])
        acoustics = model_input.get("acoustics", {})
        area = acoustics.get("tm_area_effective_mm2")
        self.tm_area_m2 = None if area is None else float(area) * 1e-6
        self.layers = None if splits is None else splits["layers"]
        # Readings: the option matrices of the element they change, the option bodies of Table 4.3.
        self.reading_elements, self.reading_bodies = {}, {}
        for index, record in enumerate(inputs):
            if record["kind"] != "reading":
                continue
            if record["key"] in ("annular_KRYg", "tm_KTab"):
                self.reading_elements[index] = self._reading_element(record)
            else:
                self.reading_bodies[index] = [_reading_bodies(model_input, record["key"], option)
                                              for option in record["options"]]

    def _reading_element(self, record):
        """(element index, (n_options, 6, 6) stiffness matrices): the given matrix with the entry re-read."""
        matrices = [reading_element_matrix(self.model_input, record["key"], option) for option in record["options"]]
        index = next(k for k, e in enumerate(self.elements) if e["name"] == matrices[0][0])
        return index, np.array([matrix for _, matrix in matrices])

    # --- from uniform draws to the sampled quantities ---

    def base_sampled(self, S):
        """The model as given, as S identical samples (the layout of :meth:`sampled`)."""
        return {"mass": np.repeat(self.mass[None], S, axis=0), "center": np.repeat(self.center[None], S, axis=0),
                "inertia": np.repeat(self.inertia[None], S, axis=0), "markers": np.repeat(self.markers[None], S, axis=0),
                "stiffness": [e["stiffness"] for e in self.elements], "damping": [e["damping"] for e in self.elements]}

    def sampled(self, values):
        """The per-sample bodies, markers and element matrices of the inputs' values (:func:`physical_values`).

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
            rho_c = layer["cortical"] if layer["cortical"] is not None else np.full(S, defaults["cortical_density_mg_mm3"])
            rho_t = layer["trabecular"] if layer["trabecular"] is not None else np.full(S, defaults["trabecular_density_mg_mm3"])
            f = layer["thickness"] if layer["thickness"] is not None else np.full(S, defaults["thickness_fraction"])
            mass, center, inertia = bodies_from_splits(self.splits, rho_c, rho_t, f)
        for record, value in zip(self.inputs, values):
            if record["kind"] == "element":
                k = next(i for i, e in enumerate(self.elements) if e["name"] == record["element"])
                for part, matrices in (("stiffness", stiffness), ("damping", damping)):
                    if part in record["parts"]:
                        matrices[k] = value[:, None, None] * matrices[k]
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
        return {"mass": mass, "center": center, "inertia": inertia, "markers": markers,
                "stiffness": stiffness, "damping": damping}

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
        scale = np.exp2(np.round(-0.5 * np.log2(np.diagonal(M, axis1=-2, axis2=-1))))     # (S, 9)
        outer = (scale[:, :, None] * scale[:, None, :])[:, None]
        Z = ((K[:, None] - w ** 2 * M[:, None]) + 1j * w * D[:, None]) * outer
        rhs = (scale * h / self.amplitude)[:, None, :, None]
        q = np.linalg.solve(Z, np.broadcast_to(rhs, Z.shape[:-1] + (1,)))[..., 0] * scale[:, None, :]
        return {name: np.einsum("sfi,si->sf", q, row) for name, row in rows.items()}

    def evaluate(self, values, damped=True, bands=True):
        """Every output of a batch (no Python loop over samples).

        Parameters
        ----------
        values : list of ndarray
            :func:`physical_values` of the batch.
        damped : bool
            Also the damping ratios and the mode-1 type (the state-matrix eigenproblem).
        bands : bool
            Also the responses at the band frequencies (else 1 kHz only).

        Returns
        -------
        dict
            The scalar outputs of :data:`OUTPUTS` ((S,) each), ``real_first_three``
            ((S,) bool), ``mode_1_type`` ((S,) int, :func:`mode_type_label`),
            and per response point ``<point>_band`` ((S, F) magnitude of the
            velocity per pascal, or per newton without a TM area).
        """
        sampled = self.sampled(values)
        M, D, K, h = self.matrices(sampled)
        frequencies, real = undamped_frequencies(M, K)
        result = {"f1_hz": frequencies[:, 0], "f2_hz": frequencies[:, 1], "f3_hz": frequencies[:, 2],
                  "real_first_three": real[:, :3].all(axis=-1)}
        markers = {name: sampled["markers"][:, k] for k, name in enumerate(self.marker_names)}
        result["lever_ratio"] = lever_ratios(markers)
        frequencies = self.frequencies_hz if bands else self.frequencies_hz[:1]
        displacement = self.responses(M, D, K, h, self.output_rows(sampled), frequencies)
        w = 2 * np.pi * frequencies
        per = 1.0 if self.tm_area_m2 is None else self.tm_area_m2
        for name, values_f in displacement.items():
            velocity = np.abs(values_f) * w * per
            with np.errstate(divide="ignore"):  # a point the load does not move: -inf dB, no Sobol indices
                result[f"{name}_velocity_1khz_db"] = 20 * np.log10(velocity[:, 0])
            if bands:
                result[f"{name}_band"] = velocity[:, 1:]
        if damped:
            zeta, _, shape1 = damped_first_modes(M, D, K)
            for k in range(3):
                result[f"damping_ratio_{k + 1}"] = zeta[:, k]
            result["mode_1_type"] = np.where(np.isfinite(zeta[:, 0]), mode_types(shape1, sampled["center"], markers), -1)
        return result

    # --- the per-sample reference ---

    def sample_input(self, values, s):
        """The model input of sample s, for the stage functions (:func:`pipeline.dynamics.assembly.assemble` ...).

        Built from the same sampled bodies, markers and element matrices, as
        plain JSON-like lists, so that the batched algebra is checked
        against the stages' own assembly and analysis.
        """
        sampled = self.sampled([v[s: s + 1] for v in values])
        document = dict(self.model_input)
        document["bodies"] = {body: {"mass": float(sampled["mass"][0, b]),
                                     "center_of_mass": sampled["center"][0, b].tolist(),
                                     "inertia": sampled["inertia"][0, b].tolist()}
                              for b, body in enumerate(assembly.BODIES)}
        document["markers"] = {name: sampled["markers"][0, k].tolist() for k, name in enumerate(self.marker_names)}
        document["elements"] = [{**e, "stiffness": np.broadcast_to(sampled["stiffness"][k], (1, 6, 6))[0].tolist(),
                                 "damping": np.broadcast_to(sampled["damping"][k], (1, 6, 6))[0].tolist()}
                                for k, e in enumerate(self.model_input["elements"])]
        return document


def evaluate_chunk(evaluator, u, damped=True, bands=True):
    """:meth:`Evaluator.evaluate` of uniform draws u (S, d): the unit of work of a Dask task."""
    return evaluator.evaluate(physical_values(evaluator.inputs, u), damped=damped, bands=bands)


def concatenate(parts):
    """Chunk results (dicts of arrays) joined along the samples, in the given order."""
    return {key: np.concatenate([p[key] for p in parts], axis=0) for key in parts[0]}


# --- statistics ---------------------------------------------------------------------------------


def quantiles(values, levels=LEVELS):
    """{"2.5", "50", "97.5"} of the finite values (numpy's linear interpolation), with the count used."""
    values = np.asarray(values, dtype=float)
    finite = values[np.isfinite(values)]
    result = {_level_key(level): (float(np.quantile(finite, level / 100.0)) if finite.size else None)
              for level in levels}
    result["n"] = int(finite.size)
    result["n_not_finite"] = int(values.size - finite.size)
    return result


def _level_key(level):
    return f"{level:g}"


#: Bins of the histograms kept in uq.json.
HISTOGRAM_BINS = 40


def histogram(values, bins=HISTOGRAM_BINS):
    """Bin ``edges`` (bins + 1) and ``counts`` of the finite values (numpy.histogram)."""
    values = np.asarray(values, dtype=float)
    finite = values[np.isfinite(values)]
    if not finite.size:
        return {"edges": [], "counts": []}
    counts, edges = np.histogram(finite, bins=bins)
    return {"edges": edges.tolist(), "counts": counts.tolist()}


def band_quantiles(band, levels=LEVELS):
    """Per-frequency quantiles of a magnitude band (S, F): level key -> (F,) list."""
    band = np.asarray(band, dtype=float)
    return {_level_key(level): np.quantile(band, level / 100.0, axis=0).tolist() for level in levels}


def mode_type_shares(codes):
    """Share of each coarse mode-1 type over the samples (sorted by share, then label)."""
    codes = np.asarray(codes)
    shares = {}
    for code in sorted(set(codes.tolist())):
        label = "no oscillatory mode" if code < 0 else mode_type_label(code)
        shares[label] = float(np.mean(codes == code))
    return dict(sorted(shares.items(), key=lambda item: (-item[1], item[0])))


def sobol_indices(inputs, y, seed_value):
    """First-order and total Sobol indices of one output over Saltelli's design (SALib, seeded bootstrap).

    Returns
    -------
    dict
        SPEC name -> {``S1``, ``S1_conf``, ``ST``, ``ST_conf``}; an output
        that does not vary gets zeros (``constant`` True); one with a value
        that is not finite gets None.
    """
    from SALib.analyze import sobol as sobol_analyze

    y = np.asarray(y, dtype=float)
    names = [r["name"] for r in inputs]
    if not np.isfinite(y).all():
        return None
    if not np.std(y) > CONSTANT_RTOL * max(abs(float(np.mean(y))), np.finfo(float).tiny):
        return {name: {"S1": 0.0, "S1_conf": 0.0, "ST": 0.0, "ST_conf": 0.0, "constant": True} for name in names}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = sobol_analyze.analyze(salib_problem(inputs), y, calc_second_order=False,
                                       num_resamples=SOBOL_RESAMPLES, conf_level=SOBOL_CONF, seed=int(seed_value))
    return {name: {key: float(result[key][k]) for key in ("S1", "S1_conf", "ST", "ST_conf")}
            for k, name in enumerate(names)}


def ranked(indices, top=3):
    """The ``top`` inputs by total index (then first-order), as (name, entry)."""
    if not indices:
        return []
    return sorted(indices.items(), key=lambda item: (-item[1]["ST"], -item[1]["S1"], item[0]))[:top]


# --- a whole run ----------------------------------------------------------------------------------


def run(evaluator, n_samples, n_base, seed_value, map_chunks=None):
    """Monte-Carlo quantiles and Sobol indices of every output.

    Parameters
    ----------
    evaluator : Evaluator
    n_samples : int
        Monte-Carlo samples for the quantiles, bands and mode-1 shares.
    n_base : int
        Saltelli's N (a power of 2): N (G + 2) evaluations for G inputs.
    seed_value : int
        Seeds the Monte-Carlo chunks (``SeedSequence(seed).spawn``), the
        Saltelli sequence and the bootstrap.
    map_chunks : callable, optional
        ``map_chunks(function, list_of_argument_tuples) -> list of results``
        in the order given (a Dask client's map and gather in
        :mod:`pipeline.cohort`); default a plain loop.

    Returns
    -------
    dict
        The ``uq.json`` document (:func:`document`).
    """
    inputs = evaluator.inputs
    d = sum(r["dim"] for r in inputs)
    mapper = map_chunks or (lambda function, arguments: [function(*a) for a in arguments])
    mc_tasks = [(evaluator, ("mc", int(seed_value), k, stop - start, d)) for k, (start, stop)
                in enumerate(monte_carlo_chunks(n_samples))]
    design = saltelli_u(inputs, n_base, seed_value)
    sobol_tasks = [(evaluator, ("rows", design[start:stop])) for start, stop in monte_carlo_chunks(len(design))]
    results = mapper(evaluate_task, mc_tasks + sobol_tasks)
    mc = concatenate(results[: len(mc_tasks)])
    saltelli = concatenate(results[len(mc_tasks):])
    return document(evaluator, mc, saltelli, n_samples, n_base, seed_value)


def evaluate_task(evaluator, what):
    """One chunk: ``("mc", seed, chunk, n, d)`` draws its own samples; ``("rows", u)`` evaluates given rows."""
    if what[0] == "mc":
        _, seed_value, chunk, n, d = what
        return evaluate_chunk(evaluator, monte_carlo_u(n, d, seed_value, chunk))
    return evaluate_chunk(evaluator, what[1], bands=False)


def document(evaluator, mc, saltelli, n_samples, n_base, seed_value):
    """The ``uq.json`` document from the Monte-Carlo and Saltelli outputs."""
    inputs = evaluator.inputs
    result = {
        "inputs": [{key: record[key] for key in ("name", "spec", "kind", "dist", "params", "dim")}
                   | ({"options": record["options"], "weights": record["weights"]} if record["kind"] == "reading" else {})
                   for record in inputs],
        "samples": int(n_samples), "sobol_base": int(n_base), "sobol_evaluations": int(len(saltelli["f1_hz"])),
        "seed": int(seed_value),
        "quantiles": {name: quantiles(mc[name]) for name in OUTPUTS},
        "units": {name: unit for name, (unit, _) in OUTPUTS.items()},
        "what": {name: what for name, (_, what) in OUTPUTS.items()},
        "histograms": {name: histogram(mc[name]) for name in OUTPUTS},
        "not_real_first_three": int(np.sum(~mc["real_first_three"])),
        "mode_1_types": mode_type_shares(mc["mode_1_type"]),
        "bands": {f"{point}_velocity": {"frequencies_hz": evaluator.band_hz.tolist(),
                                        "unit": "m/(s*Pa)" if evaluator.tm_area_m2 else "m/(s*N)",
                                        **band_quantiles(mc[f"{point}_band"])}
                  for point in RESPONSE_POINTS},
        "sobol": {name: sobol_indices(inputs, saltelli[name], seed_value) for name in SOBOL_OUTPUTS},
        "method": {
            "quantiles": "numpy.quantile (linear) of the Monte-Carlo samples; chunk k drawn from "
                         "SeedSequence(seed).spawn child k",
            "sobol": f"SALib sample.sobol (Saltelli's scheme, scrambled Sobol' sequence, seed) and analyze.sobol "
                     f"(first-order and total, {SOBOL_RESAMPLES} bootstrap resamples, {SOBOL_CONF:.0%} confidence), "
                     "one group per SPEC; a choice as a uniform cut at its cumulative weights",
            "evaluation": "batched over samples: assembly, Cholesky-reduced undamped eigenproblem, state-matrix "
                          "eigenproblem, responses by np.linalg.solve (pipeline/inference/uncertainty.py)",
        },
    }
    if evaluator.splits is not None:
        result["thickness_interpolation"] = thickness_interpolation_error(evaluator.splits, evaluator)
    return result


def interval_text(entry, digits=3):
    """``"608 (95 %: 560-650)"``-style text of a quantile entry's median and interval."""
    low, mid, high = entry["2.5"], entry["50"], entry["97.5"]
    if low is None:
        return "n/a"
    return f"{_g(low, digits)}-{_g(high, digits)}"


def _g(value, digits):
    return f"{value:.{digits}g}" if abs(value) < 10 ** digits else f"{value:.0f}"


# --- the default budget ----------------------------------------------------------------------

#: Distances (mm) between the landmarks placed by the rules and openear-alpha's shipped file
#: (docs/landmarks.md, "openear-alpha"): the one measured comparison of two placements.
LANDMARK_DISTANCES_MM = {"KH4": 0.018, "KH5": 0.244, "KH6": 0.078, "KA1": 0.180, "KAS": 0.000, "KS2": 0.083,
                         "KAR": 0.000, "KH7": 0.135}
#: Element factors without a measurement: lognormal with a factor 2 either way at 95 % (an assumption).
ELEMENT_LOG_SD = math.log(2.0) / 1.96
#: Seed Table 4.2: the trabecular density of simulations d (1.0) to b (2.8, homogeneous), mg/mm^3 ...
TRABECULAR_RANGE_MG_MM3 = (1.0, 2.8)
#: ... and the thickness fraction of simulations a (5 %) and c (10 %).
THICKNESS_RANGE = (0.05, 0.10)


def landmark_sd_mm(distances_mm):
    """Per-axis sd of a placement from distances between two placements of the same points.

    Taking one placement as right, a displacement with per-axis sd s has
    E|d|^2 = 3 s^2, so s = RMS(d) / sqrt(3), pooled over the labels.
    """
    values = np.asarray(list(distances_mm.values()), dtype=float)
    return float(np.sqrt(np.mean(values ** 2) / 3.0))


def reading_element_matrix(model_input, key, option):
    """(element name, its stiffness 6x6) with a Table 4.6 reading changed, the given factors kept."""
    from ..dynamics import parameters

    used = model_input["readings"]
    name = "lig_annulare" if key == "annular_KRYg" else "tympanic_membrane"
    given = assembly.element_matrix(next(e for e in model_input["elements"] if e["name"] == name)["stiffness"], name)
    mirror = model_input.get("ear", {}).get("parameters_mirrored", False)
    parameter_set = model_input["provenance"]["parameters"]

    def table(chosen_option):
        chosen = {**used, key: chosen_option}
        element = next(e for e in parameters.element_set(parameter_set, chosen, mirror=mirror) if e["name"] == name)
        return assembly.element_matrix(element["stiffness"], name)

    reference, other = table(used[key]), table(option)
    entries = other != reference
    matrix = given.copy()
    # The given matrix may carry a factor (a fit, the human set): keep it by the ratio on the entry.
    matrix[entries] = given[entries] * other[entries] / reference[entries]
    return name, matrix


def reading_variant(model_input, key, option):
    """The model input with one reading changed (element entry or Table 4.3 bodies)."""
    variant = dict(model_input)
    if key in ("annular_KRYg", "tm_KTab"):
        name, matrix = reading_element_matrix(model_input, key, option)
        variant["elements"] = [{**e, "stiffness": matrix.tolist()} if e["name"] == name else e
                               for e in model_input["elements"]]
    else:
        bodies = _reading_bodies(model_input, key, option)
        variant["bodies"] = {name: {**model_input["bodies"][name], "mass": float(mass), "inertia": inertia.tolist()}
                             for name, (mass, inertia) in bodies.items()}
    variant["readings"] = {**model_input["readings"], key: option}
    return variant


def credible_options(model_input, key):
    """Options of a reading whose model is a rigid body, passive and statically stable (chain, isolated stapes)."""
    from ..dynamics import stability

    chosen = []
    for option in reading_options(model_input, key):
        credibility = stability.chain_credibility(reading_variant(model_input, key, option))
        if not credibility["not_passive"] and all(r["stable"] for r in credibility["static_stability"].values()):
            chosen.append(option)
    return chosen


def default_budget(model_input, splits=None, fit_result=None, landmark_distances_mm=None):
    """The documented default uncertainty budget of a model input: SPECs with the source of each spread.

    * every element's stiffness and damping (where not zero): lognormal with
      log-sd :data:`ELEMENT_LOG_SD` (a factor 2 either way at 95 %), an
      assumption: no source gives a spread of Table 4.6, the seed's "initial
      values"; a parameter the specimen's fit identified (stage 06 ``fit/``)
      gets the larger of that and the fit's own log-sd;
    * every landmark: ``normal_mm`` with the per-axis sd of
      :func:`landmark_sd_mm` of the specimen's own distances between its
      hand-placed points and the rules' (stage 05 ``landmarks.json``), else
      of openear-alpha's (:data:`LANDMARK_DISTANCES_MM`); the seed's
      estimated centres of gravity (Table 4.3 bodies) get the same;
    * with layer splits: the trabecular density uniform on
      :data:`TRABECULAR_RANGE_MG_MM3` and the thickness fraction on
      :data:`THICKNESS_RANGE` (seed Table 4.2); the cortical density stays
      (2.8 in all four of Table 4.2's simulations: no range to take);
    * every damaged seed entry that applies, as an equal ``choice`` among
      its options whose model is credible (:func:`credible_options`), when
      there are two.

    Returns
    -------
    list of dict
        ``spec`` and ``source`` (one sentence) per input.
    """
    budget = []
    fitted = {}
    for parameter in (fit_result or {}).get("parameters", []):
        if parameter.get("sigma_ln") is not None:
            for part in parameter["parts"]:
                fitted[(parameter["element"], part)] = (parameter["sigma_ln"], parameter)
    for element in model_input["elements"]:
        for part in ("stiffness", "damping"):
            if not np.any(assembly.element_matrix(element[part], part)):
                continue
            sigma, source = ELEMENT_LOG_SD, ("assumption: a factor 2 either way at 95 % (no source gives a spread of "
                                             + ("the cochlear input resistance of the species table)" if element["name"] == "cochlea"
                                                else "the seed's Table 4.6 'initial values')"))
            if (element["name"], part) in fitted:
                fit_sigma, parameter = fitted[(element["name"], part)]
                if fit_sigma > sigma:
                    sigma = fit_sigma
                    source = (f"stage 06 fit: 95 % interval {parameter['ci95_low']:.3g}-{parameter['ci95_high']:.3g} "
                              f"of the factor (log-sd {fit_sigma:.3g}), its width about the initial model")
                else:
                    source += f"; wider than stage 06's fit (log-sd {fit_sigma:.3g})"
            budget.append({"spec": f"{element['name']}.{part}:lognormal:{sigma:.4g}", "source": source})
    own = landmark_distances_mm if landmark_distances_mm and any(v > 0 for v in landmark_distances_mm.values()) else None
    distances = own or LANDMARK_DISTANCES_MM
    sd = landmark_sd_mm(distances)
    where = ("this specimen's hand-placed points against the rules' (stage 05 landmarks.json)" if own else
             "openear-alpha's shipped points against the rules' (docs/landmarks.md)")
    landmark_source = (f"placement: RMS of the distances between {where}, {np.sqrt(np.mean(np.square(list(distances.values())))):.3g} "
                       f"mm over {len(distances)} labels, / sqrt(3) per axis")
    for label in model_input["markers"]:
        budget.append({"spec": f"landmark.{label}:normal_mm:{sd:.3g}", "source": landmark_source})
    if model_input.get("provenance", {}).get("bodies_from_seed"):
        for body in assembly.BODIES:
            budget.append({"spec": f"body.{body}.center:normal_mm:{sd:.3g}",
                           "source": "assumption: the estimated centre of gravity (specimen.toml) as uncertain as a "
                                     "landmark"})
    if splits is not None:
        budget.append({"spec": f"density.trabecular:uniform:{TRABECULAR_RANGE_MG_MM3[0]:g}:{TRABECULAR_RANGE_MG_MM3[1]:g}",
                       "source": "seed Table 4.2: trabecular 1.0 (simulation d) to 2.8 mg/mm^3 (b, homogeneous)"})
        budget.append({"spec": f"thickness_fraction:uniform:{THICKNESS_RANGE[0]:g}:{THICKNESS_RANGE[1]:g}",
                       "source": "seed Table 4.2: thickness fraction 5 % (simulations a, d) to 10 % (c)"})
    for key in seed.READINGS:
        if not reading_applies(model_input, key):
            continue
        options = credible_options(model_input, key)
        if len(options) >= 2:
            budget.append({"spec": f"reading.{key}:choice:{','.join(options)}",
                           "source": "the seed's damaged entry: its options that give a passive, stable model, "
                                     "equally likely"})
    return budget
