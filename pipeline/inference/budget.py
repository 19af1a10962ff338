"""The documented default uncertainty budget of a model input: SPECs with the source of each spread."""

import math

import numpy as np

from ..core import seed
from ..dynamics import assembly
from .readings import credible_options, reading_applies
from .specs import EQ_4_5, budget_with_overrides

#: Distances (mm) between the landmarks placed by the rules and openear-alpha's shipped file
#: (docs/landmarks.md, "openear-alpha"): the one measured comparison of two placements.
LANDMARK_DISTANCES_MM = {
    "KH4": 0.018,
    "KH5": 0.244,
    "KH6": 0.078,
    "KA1": 0.180,
    "KAS": 0.000,
    "KS2": 0.083,
    "KAR": 0.000,
    "KH7": 0.135,
}
#: Element factors without a measurement: lognormal with a factor 2 either way at 95 % (an assumption).
ELEMENT_LOG_SD = math.log(2.0) / 1.96
#: The seed's eq. 4.5 factor c_human / c_gp = (w_human / w_gp)^2 (I_human / I_gp), one number behind every entry
#: of Table 4.6 (the human data divided by it): its log-sd from the one input with a measured spread, the human
#: first frequency (Table 4.5: 1000 Hz; Valvik et al. 1994: 1049 +- 261 Hz over 100 ears), squared:
#: 2 x 261 / 1049 = 0.498. Derived, and a lower bound: the guinea pig's 2000 Hz and both inertias have none.
EQ_4_5_LOG_SD = 2.0 * 261.0 / 1049.0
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
    return float(np.sqrt(np.mean(values**2) / 3.0))


def default_budget(model_input, splits=None, fit_result=None, landmark_distances_mm=None):
    """The documented default uncertainty budget of a model input: SPECs with the source of each spread.

    * every element's stiffness and damping (where not zero): lognormal with
      log-sd :data:`ELEMENT_LOG_SD` (a factor 2 either way at 95 %), an
      assumption: no source gives a spread of Table 4.6, the seed's "initial
      values"; a parameter the specimen's fit identified (stage 06 ``fit/``)
      gets the larger of that and the fit's own log-sd;
    * every landmark: ``normal_mm`` with the per-axis sd of
      :func:`landmark_sd_mm` of the specimen's own disagreements: between
      the two independent estimates of each landmark stage 05 made and, for
      hand-placed points, between them and the rules' (stage 05
      ``landmarks.json``); without any (gp-seed, no meshes), of openear-alpha's
      (:data:`LANDMARK_DISTANCES_MM`), said so in the source; the seed's
      estimated centres of gravity (Table 4.3 bodies) get the same;
    * with layer splits: the trabecular density uniform on
      :data:`TRABECULAR_RANGE_MG_MM3` and the thickness fraction on
      :data:`THICKNESS_RANGE` (seed Table 4.2); the cortical density stays
      (2.8 in all four of Table 4.2's simulations: no range to take);
    * a model on Table 4.6 as printed (the guinea pig's set, the seed's human
      data divided by its eq. 4.5 factor): that factor as one common input on
      every element, ``parameters.eq_4_5`` lognormal with log-sd
      :data:`EQ_4_5_LOG_SD`, fully correlated across the elements. The
      ``human-x6`` set multiplies the factor back out (Table 4.6 x 6 gives the
      human data's round values), so its elements do not carry it;
    * every damaged seed entry that applies, as an equal ``choice`` among
      its options whose model is credible (:func:`credible_options`), when
      there are two.

    Returns
    -------
    list of dict
        ``spec`` and ``source`` (one sentence) per input.
    """
    budget = _element_budget(model_input, fit_result)
    if model_input.get("provenance", {}).get("parameters") == "table-4.6":
        budget.append(
            {
                "spec": f"{EQ_4_5}:lognormal:{EQ_4_5_LOG_SD:.4g}",
                "source": "derived: the seed's eq. 4.5 factor (Table 4.6 = human data / 6), one input common to "
                "every element; log-sd 2 x 261 / 1049 from the human first frequency it assumes "
                "(1000 Hz; Valvik et al. 1994: 1049 +- 261 Hz), a lower bound (the guinea pig's "
                "2000 Hz and Table 4.5's inertias have no spread)",
            }
        )
    budget += _landmark_budget(model_input, landmark_distances_mm)
    if splits is not None:
        budget.append(
            {
                "spec": f"density.trabecular:uniform:{TRABECULAR_RANGE_MG_MM3[0]:g}:{TRABECULAR_RANGE_MG_MM3[1]:g}",
                "source": "seed Table 4.2: trabecular 1.0 (simulation d) to 2.8 mg/mm^3 (b, homogeneous)",
            }
        )
        budget.append(
            {
                "spec": f"thickness_fraction:uniform:{THICKNESS_RANGE[0]:g}:{THICKNESS_RANGE[1]:g}",
                "source": "seed Table 4.2: thickness fraction 5 % (simulations a, d) to 10 % (c)",
            }
        )
    for key in seed.READINGS:
        if not reading_applies(model_input, key):
            continue
        options = credible_options(model_input, key)
        if len(options) >= 2:
            budget.append(
                {
                    "spec": f"reading.{key}:choice:{','.join(options)}",
                    "source": "the seed's damaged entry: its options that give a passive, stable model, equally likely",
                }
            )
    return budget


def _element_budget(model_input, fit_result):
    """Every element's nonzero stiffness and damping: lognormal, an assumption or, wider, stage 06's fit."""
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
            sigma, source = (
                ELEMENT_LOG_SD,
                (
                    "assumption: a factor 2 either way at 95 % (no source gives a spread of "
                    + (
                        "the cochlear input resistance of the species table)"
                        if element["name"] == "cochlea"
                        else "the seed's Table 4.6 'initial values')"
                    )
                ),
            )
            if (element["name"], part) in fitted:
                fit_sigma, parameter = fitted[(element["name"], part)]
                if fit_sigma > sigma:
                    sigma = fit_sigma
                    source = (
                        f"stage 06 fit: 95 % interval {parameter['ci95_low']:.3g}-{parameter['ci95_high']:.3g} "
                        f"of the factor (log-sd {fit_sigma:.3g}), its width about the initial model"
                    )
                else:
                    source += f"; wider than stage 06's fit (log-sd {fit_sigma:.3g})"
            budget.append({"spec": f"{element['name']}.{part}:lognormal:{sigma:.4g}", "source": source})
    return budget


def _landmark_budget(model_input, landmark_distances_mm):
    """Every marker (and the seed's estimated centres of gravity): normal_mm with the landmarks' per-axis sd."""
    budget = []
    own = (
        landmark_distances_mm if landmark_distances_mm and any(v > 0 for v in landmark_distances_mm.values()) else None
    )
    distances = own or LANDMARK_DISTANCES_MM
    sd = landmark_sd_mm(distances)
    where = (
        "this specimen's two independent estimates of each landmark (stage 05 landmarks.json, disagreement) "
        "and, where hand-placed, its points against the rules'"
        if own
        else "openear-alpha's shipped points against the rules' (docs/landmarks.md): no estimate of this specimen's own"
    )
    landmark_source = (
        f"placement: RMS of the distances between {where}, {np.sqrt(np.mean(np.square(list(distances.values())))):.3g} "
        f"mm over {len(distances)} labels, / sqrt(3) per axis"
    )
    for label in model_input["markers"]:
        budget.append({"spec": f"landmark.{label}:normal_mm:{sd:.3g}", "source": landmark_source})
    if model_input.get("provenance", {}).get("bodies_from_seed"):
        for body in assembly.BODIES:
            budget.append(
                {
                    "spec": f"body.{body}.center:normal_mm:{sd:.3g}",
                    "source": "assumption: the estimated centre of gravity (specimen.toml) as uncertain as a landmark",
                }
            )
    return budget


def specimen_landmark_distances(record):
    """The specimen's own landmark disagreements (mm) for the budget's placement spread.

    The distances between the two independent estimates of each landmark stage
    05 made (``disagreement.landmarks_mm``: all eight), and, for
    hand-placed points, each point's distance to the rules' (keyed
    ``<label> hand``); None when there are none.
    """
    distances = {
        label: entry["value"] for label, entry in ((record.get("disagreement") or {}).get("landmarks_mm") or {}).items()
    }
    if record["source"]["kind"] == "hand-placed":
        distances.update({f"{label} hand": value for label, value in record["distance_to_rules_mm"].items()})
    return distances or None


def specimen_budget(context, vary=(), with_default=True):
    """The budget of a specimen: its default budget with ``vary`` over it, or ``vary`` alone (``with_default`` false).

    ``context`` is the stage's (:func:`pipeline.stages.uq.specimen_context`).
    """
    default = (
        default_budget(context["model_input"], context["splits"], context["fit"], context["landmark_distances_mm"])
        if with_default
        else []
    )
    return budget_with_overrides(default, list(vary))
