"""Parameter identification: positive factors on force elements, fitted to measured targets.

The seed calls Table 4.6 "initial values". A free parameter is a positive
factor on a group of one element's entries (:func:`parse_free`):

``ELEMENT``
    its stiffness and its damping, one factor;
``ELEMENT.stiffness``, ``ELEMENT.damping``
    one of the two.

ELEMENT is an element name of the model input (``lig_annulare``,
``tympanic_membrane``, ...). A positive factor on a passive element keeps it
passive, so every identified model is as passive as the initial one (and
the identified model is tested again).

The fit (:func:`identify`) is weighted least squares in the logarithms of
the factors, theta = ln f, with scipy's ``least_squares`` (trust-region
reflective, bounds :data:`FACTOR_BOUNDS`): residuals are those of
:func:`pipeline.inference.targets.residuals`, ln |model / measured| over the relative
sd, and phase differences over their sd. Because they are in units of the
measurements' own SDs, the Jacobian J at the optimum gives the covariance
of theta as (J^T J)^-1 without rescaling; the 95 % interval of a factor is
exp(theta +- 1.96 sigma). Several starts (the initial model and
:data:`N_STARTS` - 1 points drawn from a seeded generator within a factor
:data:`START_SPREAD` either way) guard against local minima; the best is kept
and every start's cost is reported.

What the targets cannot determine is named, not fixed silently
(:func:`identifiability`): a direction of theta whose singular value s of J is
below :data:`S_MIN` (its 95 % interval, +- 1.96 / s in ln f, is wider than a
factor 10 either way) is listed with the parameters that make it up, and
every pair with |correlation| above :data:`CORRELATION_MAX` is named.

This module is the identification kernel; the files of a fit (``fit.json``,
the identified ``model_input.json``, ``fit.md``, ``fit.png``) are written by
stage 06 (:func:`pipeline.stages.fit.write_fit_files`,
:func:`pipeline.stages.fit.write_fit`), from :func:`plot_data`,
:func:`pipeline.report.fit_markdown.fit_markdown` and
:func:`pipeline.report.fit_plot.fit_plot`.
"""

import copy
import math

import numpy as np

from ..core import species
from ..dynamics import assembly, stability
from . import targets as targets_module
from ..core.specimen import DEFAULTS

#: Bounds of every factor: the fit stays within two decades either way of the initial value.
FACTOR_BOUNDS = (1e-2, 1e2)
#: Starts of the optimizer: the initial model, then seeded draws (specimen.toml's default).
N_STARTS = DEFAULTS["fit"]["n_starts"]
#: Seeded starts lie within this factor either way of the initial value.
START_SPREAD = 10.0
#: Seed of the start generator (determinism: the same inputs give the same fit).
SEED = 20261214
#: A direction of ln f is determined when 1.96 / s < ln 10 (its 95 % interval within a factor 10 either way).
S_MIN = 1.96 / math.log(10.0)
#: Pairs of parameters correlated beyond this are named.
CORRELATION_MAX = 0.95
#: Residual used where the model gives no value (an unstable stapes, a non-positive magnitude).
PENALTY = 1e3
#: z within which a held-out target passes (mean +- 2 SD, as every validation row).
HOLD_OUT_Z = 2.0

PARTS = ("stiffness", "damping")


def parse_free(names, model_input):
    """The free parameters: ``[{"name", "element", "parts"}]`` for ``ELEMENT[.stiffness|.damping]`` names.

    Raises
    ------
    ValueError
        An unknown element (the message lists the model's), an unknown part,
        a parameter given twice or overlapping another, no parameter.
    """
    if not names:
        raise ValueError("no free parameters: give ELEMENT, ELEMENT.stiffness or ELEMENT.damping")
    elements = [e["name"] for e in model_input["elements"]]
    free, taken = [], set()
    for name in names:
        if not isinstance(name, str) or not name:
            raise ValueError(f"free parameter {name!r}: give ELEMENT, ELEMENT.stiffness or ELEMENT.damping")
        element, dot, part = name.partition(".")
        if dot and not part:
            raise ValueError(
                f"free parameter {name!r}: give ELEMENT, ELEMENT.stiffness or ELEMENT.damping (nothing after the dot)"
            )
        if element not in elements:
            raise ValueError(
                f"free parameter {name!r}: no element {element!r} in the model (elements: {', '.join(elements)})"
            )
        if part and part not in PARTS:
            raise ValueError(f"free parameter {name!r}: {part!r} is not stiffness or damping")
        parts = (part,) if part else PARTS
        for p in parts:
            if (element, p) in taken:
                raise ValueError(f"free parameter {name!r}: {element} {p} is already free")
            taken.add((element, p))
        free.append({"name": name, "element": element, "parts": parts})
    return free


def scaled_input(model_input, free, factors):
    """A copy of the model input with each free group of entries multiplied by its factor."""
    scaled = copy.deepcopy(model_input)
    by_name = {e["name"]: e for e in scaled["elements"]}
    for parameter, factor in zip(free, factors):
        element = by_name[parameter["element"]]
        for part in parameter["parts"]:
            element[part] = (np.asarray(element[part], dtype=float) * float(factor)).tolist()
    return scaled


class Problem:
    """The residual function of one identification, with the element contributions assembled once.

    K(f) = K_0 + sum_j (f_j - 1) K_j and D likewise, where K_j is the
    assembled contribution of parameter j's entries: the model is linear in
    the factors, so one assembly serves every evaluation.
    """

    def __init__(self, model_input, target_list, free):
        self.model_input = model_input
        self.targets = target_list
        self.free = free
        base = assembly.assemble(model_input)
        self.M, self.D0, self.K0, self.h = base["M"], base["D"], base["K"], base["h"]
        self.parts = []
        for parameter in free:
            only = scaled_input(model_input, [parameter], [2.0])  # doubles the group: the difference is it
            doubled = assembly.assemble(only)
            self.parts.append((doubled["K"] - self.K0, doubled["D"] - self.D0))
        self.area = targets_module.tm_area_m2(model_input) if targets_module.needs_area(target_list) else None
        self.needs_input = any(t["quantity"] == "isolated_stapes_stiffness_n_per_m" for t in target_list)

    def matrices(self, factors):
        K, D = self.K0.copy(), self.D0.copy()
        for (k_part, d_part), factor in zip(self.parts, factors):
            K += (factor - 1.0) * k_part
            D += (factor - 1.0) * d_part
        return self.M, D, K, self.h

    def values(self, factors, target_list=None):
        chosen = self.targets if target_list is None else target_list
        model_input = (
            scaled_input(self.model_input, self.free, factors) if self.needs_input or target_list else self.model_input
        )
        return targets_module.model_values(model_input, self.matrices(factors), chosen, self.area)

    def __call__(self, theta):
        r, _ = targets_module.residuals(self.values(np.exp(theta)), self.targets)
        return np.where(np.isfinite(r), r, PENALTY)


def identifiability(jacobian, names):
    """Singular values, covariance, correlation and what the targets cannot determine.

    Parameters
    ----------
    jacobian : (m, p) float
        d residual / d ln f at the optimum.
    names : list of str

    Returns
    -------
    dict
        ``singular_values`` (descending), ``covariance_ln`` ((p, p), of ln f;
        pseudo-inverse where J^T J is singular), ``sigma_ln`` (p,),
        ``correlation`` ((p, p); nan where a sigma is infinite),
        ``undetermined`` (list of {``singular_value``, ``parameters``: the
        names with |component| >= 0.3 in that right singular vector,
        ``direction``}), ``correlated_pairs`` (list of {``a``, ``b``,
        ``correlation``}).
    """
    J = np.asarray(jacobian, dtype=float)
    p = J.shape[1]
    # Every right singular vector (p of them, the null space's included), never the m x m left ones: with
    # m >= p the economy SVD already has all p; with m < p the full one's U is only m x m. (Full matrices
    # for 30,000 target rows asked for 7 GB, for 200,000 rows 298 GiB; issue 21.)
    _, s, vt = np.linalg.svd(J, full_matrices=J.shape[0] < p)
    s_full = np.zeros(p)
    s_full[: len(s)] = s
    tiny = s_full <= max(s_full.max(initial=0.0), 1.0) * 1e-12
    inverse = np.where(tiny, 0.0, 1.0 / np.where(tiny, 1.0, s_full) ** 2)
    covariance = (vt.T * inverse) @ vt
    variance = np.diag(covariance).copy()
    # A parameter that an undetermined direction moves has no finite interval.
    for j in np.flatnonzero(tiny):
        variance[np.abs(vt[j]) > 1e-9] = np.inf
    sigma = np.sqrt(variance)
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = covariance / np.outer(np.sqrt(np.diag(covariance)), np.sqrt(np.diag(covariance)))
    correlation[~np.isfinite(np.outer(sigma, sigma))] = np.nan
    undetermined = []
    for j in range(p):
        if s_full[j] < S_MIN:
            members = [names[i] for i in np.flatnonzero(np.abs(vt[j]) >= 0.3)]
            undetermined.append(
                {
                    "singular_value": float(s_full[j]),
                    "parameters": members,
                    "direction": {names[i]: float(vt[j, i]) for i in range(p)},
                }
            )
    pairs = []
    for a in range(p):
        for b in range(a + 1, p):
            if np.isfinite(correlation[a, b]) and abs(correlation[a, b]) > CORRELATION_MAX:
                pairs.append({"a": names[a], "b": names[b], "correlation": float(correlation[a, b])})
    return {
        "singular_values": s_full.tolist(),
        "covariance_ln": covariance.tolist(),
        "sigma_ln": [float(x) if np.isfinite(x) else None for x in sigma],
        "correlation": [[float(x) if np.isfinite(x) else None for x in row] for row in correlation],
        "undetermined": undetermined,
        "correlated_pairs": pairs,
    }


def _starts(p, n_starts, seed):
    rng = np.random.default_rng(seed)
    draws = rng.uniform(-math.log(START_SPREAD), math.log(START_SPREAD), size=(max(n_starts - 1, 0), p))
    return np.vstack([np.zeros((1, p)), draws])


def target_rows(values, target_list, used_for):
    """Per target: measured, model, z, the fit's residual, and whether the fit used it.

    ``z_magnitude`` is ``(model - measured) / SD``, in the units of the printed
    tolerance "measured +- SD", and it alone rates a held-out target;
    ``fit_residual`` is what the fit minimizes, ``ln(model / measured) / (SD /
    measured)`` (:func:`pipeline.inference.targets.residuals`). The two differ
    at large residuals: a model 45 % above a target of relative SD 0.2 is
    z = +2.25 but a fit residual of +1.86.
    """
    r, owners = targets_module.residuals(values, target_list)
    rows = []
    for k, (value, target) in enumerate(zip(values, target_list)):
        z = {part: float(r[i]) for i, (owner, part) in enumerate(owners) if owner == k}
        magnitude = z.get("magnitude")
        model = float(abs(value)) if np.isfinite(abs(value)) else None
        row = {
            "target": targets_module.label(target) + (" (phase)" if target.get("phase_only") else ""),
            "line": target["line"],
            "quantity": target["quantity"],
            "frequency_hz": target["frequency_hz"],
            "measured": target["value"],
            "sd": target["sd"],
            "unit": target["unit"],
            "model": model,
            "z_magnitude": (
                None if model is None or target.get("phase_only") else targets_module.linear_z(model, target)
            ),
            "fit_residual": magnitude if magnitude is not None and np.isfinite(magnitude) else None,
            "sd_kind": target.get("sd_kind", "measured"),
            "source": target["source"],
            "used_for": used_for,
        }
        if target["phase_deg"] is not None:
            row.update(
                measured_phase_deg=target["phase_deg"],
                phase_sd_deg=targets_module.phase_sd_deg(target),
                model_phase_deg=float(math.degrees(np.angle(value))),
                z_phase=z["phase"],
            )
        rows.append(row)
    return rows


def hold_out_status(row):
    """ "pass" when the row's z (linear magnitude, and phase) are within :data:`HOLD_OUT_Z`, else "fail"."""
    zs = [abs(row[k]) for k in ("z_magnitude", "z_phase") if row.get(k) is not None]
    return "pass" if zs and max(zs) <= HOLD_OUT_Z else "fail"


def identify(model_input, fit_targets, free_names, hold_out=(), n_starts=N_STARTS, seed=SEED):
    """Fit factors on the free parameters to the targets; predict the held-out targets.

    Parameters
    ----------
    model_input : dict
        The initial model input (SI).
    fit_targets, hold_out : list of dict
        :func:`pipeline.inference.targets.parse_targets` rows to fit, and to predict only.
    free_names : list of str
        ``ELEMENT``, ``ELEMENT.stiffness`` or ``ELEMENT.damping``.
    n_starts : int
        Optimizer starts (the first is the initial model).
    seed : int
        Of the start generator.

    Returns
    -------
    result : dict
        ``parameters`` (per free parameter ``name``, ``factor``,
        ``ci95_low``, ``ci95_high`` (None when unbounded), ``sigma_ln``,
        ``determined`` (the 95 % interval within a factor 10 either way),
        ``at_bound``),
        ``correlation``, ``singular_values``, ``undetermined``,
        ``correlated_pairs``, ``cost_initial``, ``cost_final`` (half the sum
        of squared residuals), ``starts`` (each start's factors and final
        cost), ``targets`` (rows of :func:`target_rows`, initial and fitted
        model), ``hold_out`` (the same for the held-out targets), the
        identified model's ``passivity`` and ``stability``.
    identified : dict
        The identified model input.
    """
    if not fit_targets:
        raise ValueError("no targets to fit (every target is held out)")
    assembly.assemble(model_input)  # the model input checked before its elements are named
    free = parse_free(free_names, model_input)
    problem = Problem(model_input, fit_targets, free)
    names = [p["name"] for p in free]
    runs, best = _optimize(problem, len(free), n_starts, seed)
    theta = best.x
    factors = np.exp(theta)
    ident = identifiability(best.jac, names)
    sigma = np.array([np.inf if x is None else x for x in ident["sigma_ln"]])
    initial_residuals = problem(np.zeros(len(free)))
    parameters = _parameter_rows(free, theta, factors, sigma)
    identified = scaled_input(model_input, free, factors)
    identified.setdefault("provenance", {})
    identified["provenance"] = {
        **identified["provenance"],
        "identified": {
            "free": names,
            "factors": {p["name"]: p["factor"] for p in parameters},
            "targets": sorted({t["source"] for t in fit_targets}),
        },
    }
    rows = _fit_rows(problem, free, factors, fit_targets)
    held = _hold_out_rows(model_input, free, factors, hold_out)
    credibility = stability.chain_credibility(identified)
    result = {
        "parameters": parameters,
        "names": names,
        "correlation": ident["correlation"],
        "singular_values": ident["singular_values"],
        "undetermined": ident["undetermined"],
        "correlated_pairs": ident["correlated_pairs"],
        "cost_initial": float(0.5 * np.sum(initial_residuals**2)),
        "cost_final": float(best.cost),
        "n_residuals": int(best.fun.size),
        "starts": [{"factors": np.exp(start).tolist(), "cost": cost} for cost, start, _ in runs],
        "optimizer": {
            "status": int(best.status),
            "message": str(best.message),
            "nfev": int(best.nfev),
            "bounds": list(FACTOR_BOUNDS),
            "n_starts": int(n_starts),
            "seed": int(seed),
        },
        "targets": rows,
        "hold_out": held,
        "passivity": {"not_passive": credibility["not_passive"]},
        "stability": {name: r["stable"] for name, r in credibility["static_stability"].items()},
    }
    return result, identified


def _optimize(problem, p, n_starts, seed):
    """Least squares from every start: the runs ``(cost, start, solution)`` and the best solution."""
    low, high = np.log(FACTOR_BOUNDS[0]), np.log(FACTOR_BOUNDS[1])
    runs = []
    from scipy.optimize import least_squares  # lazy: scipy.optimize (docs/design.md, Import costs)

    for start in _starts(p, n_starts, seed):
        solution = least_squares(
            problem,
            start,
            bounds=(low, high),
            method="trf",
            jac="3-point",
            x_scale=1.0,
            ftol=1e-12,
            xtol=1e-12,
            gtol=1e-12,
            max_nfev=2000,
        )
        runs.append((float(solution.cost), start, solution))
    best = min(runs, key=lambda run: run[0])[2]
    return runs, best


def _parameter_rows(free, theta, factors, sigma):
    """One row per free parameter: its factor, 95 % interval, sigma of ln f, determined, at a bound."""
    low, high = np.log(FACTOR_BOUNDS[0]), np.log(FACTOR_BOUNDS[1])
    with np.errstate(over="ignore", invalid="ignore"):
        low_ci = np.where(np.isfinite(sigma), np.exp(theta - 1.96 * sigma), np.nan)
        high_ci = np.where(np.isfinite(sigma), np.exp(theta + 1.96 * sigma), np.nan)
    parameters = []
    for j, parameter in enumerate(free):
        parameters.append(
            {
                "name": parameter["name"],
                "element": parameter["element"],
                "parts": list(parameter["parts"]),
                "factor": float(factors[j]),
                "ci95_low": float(low_ci[j]) if np.isfinite(low_ci[j]) else None,
                "ci95_high": float(high_ci[j]) if np.isfinite(high_ci[j]) else None,
                "sigma_ln": float(sigma[j]) if np.isfinite(sigma[j]) else None,
                # Determined: its own 95 % interval lies within a factor 10 either way.
                "determined": bool(np.isfinite(sigma[j]) and 1.96 * sigma[j] < math.log(10.0)),
                "at_bound": bool(theta[j] <= low + 1e-9 or theta[j] >= high - 1e-9),
            }
        )
    return parameters


def _fit_rows(problem, free, factors, fit_targets):
    """The fitted targets' rows, with the initial model's values beside the fitted model's."""
    initial_values = problem.values(np.ones(len(free)), fit_targets)
    fitted_values = problem.values(factors, fit_targets)
    rows = target_rows(fitted_values, fit_targets, "fit")
    for row, value in zip(rows, target_rows(initial_values, fit_targets, "fit")):
        row["initial_model"], row["initial_z_magnitude"] = value["model"], value["z_magnitude"]
        if "z_phase" in value:
            row["initial_model_phase_deg"], row["initial_z_phase"] = value["model_phase_deg"], value["z_phase"]
    return rows


def _hold_out_rows(model_input, free, factors, hold_out):
    """The held-out targets' rows, predicted by the identified model and rated (none without a hold-out)."""
    held = []
    if hold_out:
        held_problem = Problem(model_input, list(hold_out), free)
        held = target_rows(held_problem.values(factors, list(hold_out)), list(hold_out), "hold-out")
        for row, value in zip(
            held, target_rows(held_problem.values(np.ones(len(free)), list(hold_out)), list(hold_out), "hold-out")
        ):
            row["initial_model"], row["initial_z_magnitude"] = value["model"], value["z_magnitude"]
            row["status"] = hold_out_status(row)
    return held


# --- the file wrapper: fit.json, model_input.json, fit.md, fit.png ------------------------------

#: Band of the fit figure's model curves (Hz) and its points.
PLOT_BAND_HZ, PLOT_POINTS = (100.0, 10000.0), 300


def plot_data(model_input, identified, rows):
    """Curves of both models for every response quantity among the targets, the points and the scalars."""
    area = (
        targets_module.tm_area_m2(model_input)
        if any(
            targets_module.QUANTITIES[r["quantity"]][1] and targets_module.QUANTITIES[r["quantity"]][1][2] == "Pa"
            for r in rows
        )
        else None
    )
    grid = np.geomspace(*PLOT_BAND_HZ, PLOT_POINTS)
    curves = {}
    for quantity in dict.fromkeys(r["quantity"] for r in rows if r["frequency_hz"] is not None):
        probe = [{"quantity": quantity, "frequency_hz": float(f)} for f in grid]
        curves[quantity] = {
            "unit": targets_module.QUANTITIES[quantity][0],
            "frequencies_hz": grid,
            "initial": targets_module.model_values(model_input, targets_module.matrices_of(model_input), probe, area),
            "identified": targets_module.model_values(identified, targets_module.matrices_of(identified), probe, area),
        }
    points = [
        {
            "quantity": r["quantity"],
            "frequency_hz": r["frequency_hz"],
            "value": r["measured"],
            "sd": r["sd"],
            "used_for": r["used_for"],
        }
        for r in rows
        if r["frequency_hz"] is not None
    ]
    scalars = [
        {
            "label": f"{r['target'].replace('_', ' ')}\n{r['measured']:g} {r['unit']}",
            "measured": r["measured"],
            "sd": r["sd"],
            "initial": r["initial_model"],
            "identified": r["model"],
            "used_for": r["used_for"],
        }
        for r in rows
        if r["frequency_hz"] is None and r["model"] is not None and r["initial_model"] is not None
    ]
    return curves, points, scalars


def run(model_input, target_list, free_names, hold_out=(), n_starts=N_STARTS):
    """:func:`identify` on the targets split by :func:`pipeline.inference.targets.split_hold_out`."""
    fit_targets, held = targets_module.split_hold_out(target_list, hold_out)
    return identify(model_input, fit_targets, free_names, held, n_starts=n_starts)


def shipped_targets(species_name):
    """The path of a species' shipped targets (``pipeline/core/species_data/targets/<species>.csv``), or None."""
    path = species.DATA / "targets" / f"{species_name}.csv"
    return path if path.is_file() else None
