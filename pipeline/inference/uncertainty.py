"""Uncertainty and sensitivity of the headline numbers: a whole run, its statistics and the ``uq.json`` document.

The pure kernel of ``python -m pipeline uq`` (the file wrapper is
:mod:`pipeline.stages.uq`, cohorts :mod:`pipeline.cohort`). Its parts:

* :mod:`pipeline.inference.specs`: the SPECs ``NAME:DIST[:PARAM...]`` of the inputs;
* :mod:`pipeline.inference.budget`: the documented default budget;
* :mod:`pipeline.inference.readings`: the damaged seed entries as inputs;
* :mod:`pipeline.inference.sampling`: inverse CDFs, Monte-Carlo chunks, Saltelli's design;
* :mod:`pipeline.inference.layer_bodies`: two-density bodies from the layer splits;
* :mod:`pipeline.inference.batched`: the model over a stack of samples;
* :mod:`pipeline.inference.mode_types`: mode 1's coarse type over a stack;
* :mod:`pipeline.inference.sensitivity`: Sobol indices (SALib).

Quantiles come from plain Monte-Carlo draws, Sobol first-order and total
indices from Saltelli's scheme; every chunk of either is one task
(:func:`evaluate_task`), mapped in order by :func:`run`.
"""

import numpy as np

from .batched import RESPONSE_POINTS
from .layer_bodies import thickness_interpolation_error
from .mode_types import mode_type_label
from .sampling import monte_carlo_chunks, monte_carlo_u, physical_values, saltelli_u
from .sensitivity import SOBOL_CONF, SOBOL_RESAMPLES, sobol_indices

#: Quantile levels reported, percent.
LEVELS = (2.5, 50.0, 97.5)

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
    "footplate_peak_hz": ("Hz", "driven resonance: the footplate-velocity peak (per pascal), 200-8000 Hz"),
}
#: Outputs that get Sobol indices.
SOBOL_OUTPUTS = (
    "f1_hz",
    "f2_hz",
    "f3_hz",
    "lever_ratio",
    "damping_ratio_1",
    "umbo_velocity_1khz_db",
    "footplate_velocity_1khz_db",
)


def evaluate_chunk(evaluator, u, damped=True, bands=True):
    """:meth:`pipeline.inference.batched.Evaluator.evaluate` of uniform draws u (S, d): the unit of work of a Dask task."""
    return evaluator.evaluate(physical_values(evaluator.inputs, u), damped=damped, bands=bands)


def concatenate(parts):
    """Chunk results (dicts of arrays) joined along the samples, in the given order."""
    return {key: np.concatenate([p[key] for p in parts], axis=0) for key in parts[0]}


# --- statistics ---------------------------------------------------------------------------------


def quantiles(values, levels=LEVELS):
    """{"2.5", "50", "97.5"} of the finite values (numpy's linear interpolation), with the count used."""
    values = np.asarray(values, dtype=float)
    finite = values[np.isfinite(values)]
    result = {
        _level_key(level): (float(np.quantile(finite, level / 100.0)) if finite.size else None) for level in levels
    }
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
    evaluator : pipeline.inference.batched.Evaluator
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
    mc_tasks = [
        (evaluator, ("mc", int(seed_value), k, stop - start, d))
        for k, (start, stop) in enumerate(monte_carlo_chunks(n_samples))
    ]
    design = saltelli_u(inputs, n_base, seed_value)
    sobol_tasks = [(evaluator, ("rows", design[start:stop])) for start, stop in monte_carlo_chunks(len(design))]
    results = mapper(evaluate_task, mc_tasks + sobol_tasks)
    mc = concatenate(results[: len(mc_tasks)])
    saltelli = concatenate(results[len(mc_tasks) :])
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
        "inputs": [
            {key: record[key] for key in ("name", "spec", "kind", "dist", "params", "dim")}
            | ({"options": record["options"], "weights": record["weights"]} if record["kind"] == "reading" else {})
            for record in inputs
        ],
        "samples": int(n_samples),
        "sobol_base": int(n_base),
        "sobol_evaluations": int(len(saltelli["f1_hz"])),
        "seed": int(seed_value),
        "quantiles": {name: quantiles(mc[name]) for name in OUTPUTS},
        "units": {name: unit for name, (unit, _) in OUTPUTS.items()},
        "what": {name: what for name, (_, what) in OUTPUTS.items()},
        "histograms": {name: histogram(mc[name]) for name in OUTPUTS},
        "not_real_first_three": int(np.sum(~mc["real_first_three"])),
        "mode_1_types": mode_type_shares(mc["mode_1_type"]),
        "bands": {
            f"{point}_velocity": {
                "frequencies_hz": evaluator.band_hz.tolist(),
                "unit": "m/(s*Pa)" if evaluator.tm_area_m2 else "m/(s*N)",
                **band_quantiles(mc[f"{point}_band"]),
            }
            for point in RESPONSE_POINTS
        },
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
    """``"560-650"``-style text of a quantile entry's 95 % interval (``2.5`` to ``97.5``)."""
    low, high = entry["2.5"], entry["97.5"]
    if low is None:
        return "n/a"
    return f"{_g(low, digits)}-{_g(high, digits)}"


def _g(value, digits):
    return f"{value:.{digits}g}" if abs(value) < 10**digits else f"{value:.0f}"
