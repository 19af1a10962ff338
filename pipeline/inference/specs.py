"""The inputs of an uncertainty run: a SPEC names one and its distribution, ``NAME:DIST[:PARAM...]``.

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
    meshes only (its layer splits, :mod:`pipeline.inference.layer_bodies`);
``thickness_fraction``
    f of eq. 4.2, ``uniform:LOW:HIGH`` within the span of the splits;
``parameters.eq_4_5``
    one factor, common to every element the parameter set scaled by the seed's
    eq. 4.5 (all but the cochlea, on stiffness and damping alike): the fully
    correlated uncertainty of that factor, ``lognormal:SIGMA`` or ``uniform:LOW:HIGH``;
``reading.KEY``
    a damaged seed entry (:data:`pipeline.core.seed.READINGS`): ``choice``
    (every option that gives a model, equal weights), ``choice:A,B`` or
    ``choice:A=0.8,B=0.2``.

An unknown name, a distribution the input does not take, a malformed or
out-of-range parameter, a name given twice, an option that gives no model:
one-line :class:`~pipeline.core.errors.UserError` naming the SPEC.
"""

import math

from ..core import seed
from ..core.errors import UserError, blame
from ..core.specimen import RANGES
from ..dynamics import assembly
from .layer_bodies import split_fractions
from .readings import reading_options, valid_reason
from .fit import parse_free

FACTOR_DISTS = ("lognormal", "uniform")
#: Bounds of a SPEC's spread (docs/errors.md, Limits): a log-sd of 3 is a factor 360 either way at 95 %; a factor
#: outside 1e-6-1e6 or a displacement sd above 10 mm (the whole ear is about 10 mm) is no uncertainty of an ear
#: but a different one, and breaks float arithmetic further out (issue 21: lognormal:1000, uniform:1e-300:1e300).
LOG_SD_MAX = 3.0
FACTOR_RANGE = (1e-6, 1e6)
DISPLACEMENT_SD_MAX_MM = 10.0
DENSITY_MAX_MG_MM3 = RANGES["layers.cortical_density_mg_mm3"][1]  # the densities' bound in specimen.toml
#: The one input of the seed's eq. 4.5 factor, common to every element from Table 4.6.
EQ_4_5 = "parameters.eq_4_5"
#: Elements not from Table 4.6, which the eq. 4.5 factor leaves alone (the cochlear load, species data).
NOT_TABLE_4_6 = ("cochlea",)
BODY_FACTORS = ("mass", "inertia")
DENSITIES = ("cortical", "trabecular")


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
        shape = {
            "lognormal": "lognormal:SIGMA",
            "uniform": "uniform:LOW:HIGH",
            "normal": "normal:MEAN:SD",
            "normal_mm": "normal_mm:SD",
        }[dist]
        raise UserError(source, f"SPEC {spec!r}: give {shape}")
    values = [_number(p, spec, "a parameter", source) for p in params]
    if dist in ("lognormal", "normal_mm") and not values[0] > 0:
        raise UserError(source, f"SPEC {spec!r}: the spread must be positive, got {params[0]}")
    if dist == "lognormal" and values[0] > LOG_SD_MAX:
        raise UserError(
            source,
            f"SPEC {spec!r}: a log-sd of at most {LOG_SD_MAX:g} (a factor "
            f"{math.exp(1.96 * LOG_SD_MAX):.0f} either way at 95 %; docs/errors.md, Limits), got {params[0]}",
        )
    if dist == "normal_mm" and values[0] > DISPLACEMENT_SD_MAX_MM:
        raise UserError(
            source,
            f"SPEC {spec!r}: a displacement sd of at most {DISPLACEMENT_SD_MAX_MM:g} mm "
            f"(docs/errors.md, Limits), got {params[0]}",
        )
    if dist == "uniform" and not values[0] < values[1]:
        raise UserError(source, f"SPEC {spec!r}: uniform needs LOW < HIGH, got {params[0]}, {params[1]}")
    if dist == "normal" and not values[1] > 0:
        raise UserError(source, f"SPEC {spec!r}: the standard deviation must be positive, got {params[1]}")
    return values


def check_spread(text, source=None):
    """A SPEC's spread checked against its bounds before any model is read (the command line's edge).

    The distribution's parameters and :data:`LOG_SD_MAX`, :data:`DISPLACEMENT_SD_MAX_MM` and
    :data:`FACTOR_RANGE` only; the name and whether the input takes that distribution need the
    model, and :func:`parse_spec` checks them.
    """
    if not isinstance(text, str) or text.count(":") < 1 or not text.split(":")[0]:
        raise UserError(source, f"SPEC {text!r}: give NAME:DIST[:PARAM...], e.g. lig_annulare.stiffness:lognormal:0.3")
    name, dist, *params = text.split(":")
    if dist in ("lognormal", "uniform", "normal_mm", "normal"):
        record = {"dist": dist, "params": _distribution(text, dist, params, (dist,), source)}
        if name.partition(".")[0] not in ("density", "thickness_fraction"):
            _factor_range(text, record, source)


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
        ``displacement``, ``density``, ``thickness``, ``common_factor``, ``reading``), ``dist``,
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
        with blame(source):
            free = parse_free([name], model_input)[0]
        record.update(
            kind="element",
            element=free["element"],
            parts=list(free["parts"]),
            params=_distribution(text, dist, params, FACTOR_DISTS, source),
        )
        _factor_range(text, record, source)
    elif head == "body":
        _body_input(text, rest, dist, params, record, source)
    elif head == "landmark":
        if rest not in model_input["markers"]:
            raise UserError(
                source, f"SPEC {text!r}: no marker {rest!r} in the model (markers: {', '.join(model_input['markers'])})"
            )
        record.update(
            kind="displacement",
            body=None,
            marker=rest,
            dim=3,
            params=_distribution(text, dist, params, ("normal_mm",), source),
        )
    elif head == "density":
        _density_input(text, rest, dist, params, record, splits, source)
    elif name == "thickness_fraction":
        _thickness_input(text, dist, params, record, splits, source)
    elif name == EQ_4_5:
        record.update(
            kind="common_factor",
            elements=[e for e in elements if e not in NOT_TABLE_4_6],
            params=_distribution(text, dist, params, FACTOR_DISTS, source),
        )
        _factor_range(text, record, source)
    elif head == "reading":
        record.update(kind="reading", key=rest, **_choice(text, rest, dist, params, model_input, source))
    else:
        raise UserError(
            source,
            f"SPEC {text!r}: unknown input {name!r}; inputs are ELEMENT[.stiffness|.damping] "
            f"(elements: {', '.join(elements)}), body.MIC|stapes.mass|inertia|center, "
            f"landmark.LABEL, density.cortical|trabecular, thickness_fraction, {EQ_4_5}, reading.KEY",
        )
    return record


def _body_input(text, rest, dist, params, record, source):
    """A ``body.MIC|stapes.mass|inertia|center`` SPEC into ``record`` (``rest``: the name after ``body.``)."""
    body, _, what = rest.partition(".")
    if body not in assembly.BODIES or what not in BODY_FACTORS + ("center",):
        raise UserError(source, f"SPEC {text!r}: a body input is body.MIC|stapes.mass|inertia|center")
    if what == "center":
        record.update(
            kind="displacement",
            body=body,
            marker=None,
            dim=3,
            params=_distribution(text, dist, params, ("normal_mm",), source),
        )
    else:
        record.update(
            kind="body_factor", body=body, what=what, params=_distribution(text, dist, params, FACTOR_DISTS, source)
        )
        _factor_range(text, record, source)


def _density_input(text, rest, dist, params, record, splits, source):
    """A ``density.cortical|trabecular`` SPEC into ``record``: positive, and at most specimen.toml's bound."""
    if rest not in DENSITIES:
        raise UserError(source, f"SPEC {text!r}: a density is density.cortical or density.trabecular")
    _needs_splits(text, splits, source)
    record.update(kind="density", which=rest, params=_distribution(text, dist, params, ("uniform", "normal"), source))
    low = record["params"][0] if dist == "uniform" else record["params"][0] - 7 * record["params"][1]
    high = record["params"][1] if dist == "uniform" else record["params"][0] + 7 * record["params"][1]
    if not low > 0:
        raise UserError(
            source,
            f"SPEC {text!r}: the density must stay positive"
            + (" (MEAN - 7 SD > 0)" if dist == "normal" else " (LOW > 0)"),
        )
    if high > DENSITY_MAX_MG_MM3:
        raise UserError(
            source,
            f"SPEC {text!r}: the density must stay at most {DENSITY_MAX_MG_MM3:g} mg/mm^3, "
            "as in specimen.toml" + (" (MEAN + 7 SD)" if dist == "normal" else " (HIGH)"),
        )


def _thickness_input(text, dist, params, record, splits, source):
    """The ``thickness_fraction`` SPEC into ``record``: within the layer splits' span of f."""
    _needs_splits(text, splits, source)
    record.update(kind="thickness", params=_distribution(text, dist, params, ("uniform",), source))
    nodes = split_fractions(splits)
    if record["params"][0] < nodes[0] - 1e-12 or record["params"][1] > nodes[-1] + 1e-12:
        raise UserError(
            source,
            f"SPEC {text!r}: the layer splits span f = {nodes[0]:g}-{nodes[-1]:g} "
            "(outside it the core would be extrapolated)",
        )


def _factor_range(text, record, source):
    """A uniform factor's LOW and HIGH within :data:`FACTOR_RANGE` (positive, and finite in products)."""
    if record["dist"] == "uniform":
        low, high = record["params"]
        if not FACTOR_RANGE[0] <= low or not high <= FACTOR_RANGE[1]:
            raise UserError(
                source,
                f"SPEC {text!r}: a factor must stay within {FACTOR_RANGE[0]:g} to "
                f"{FACTOR_RANGE[1]:g} (docs/errors.md, Limits)",
            )


def _needs_splits(text, splits, source):
    if splits is None:
        raise UserError(
            source,
            f"SPEC {text!r}: densities and the thickness fraction need a specimen with meshes "
            "(--specimen: stage 05's layer_splits.json)",
        )


def _choice(text, key, dist, params, model_input, source):
    """Options and weights of a reading's ``choice``."""
    if key not in seed.READINGS:
        raise UserError(source, f"SPEC {text!r}: unknown reading {key!r} (readings: {', '.join(seed.READINGS)})")
    if dist != "choice" or len(params) > 1:
        raise UserError(source, f"SPEC {text!r}: a reading takes choice, choice:A,B or choice:A=0.5,B=0.5")
    with blame(f"SPEC {text!r}"):
        valid = reading_options(model_input, key)
    if params and params[0]:
        options, weights = [], []
        for item in params[0].split(","):
            option, _, weight = item.partition("=")
            if option not in seed.READINGS[key].options:
                raise UserError(
                    source,
                    f"SPEC {text!r}: {option!r} is not an option of {key} ({', '.join(seed.READINGS[key].options)})",
                )
            if option in options:
                raise UserError(source, f"SPEC {text!r}: option {option!r} given twice")
            if option not in valid:
                raise UserError(
                    source,
                    f"SPEC {text!r}: option {option!r} of {key} gives no model "
                    f"({valid_reason(model_input, key, option)})",
                )
            options.append(option)
            weights.append(_number(weight, text, "a weight", source) if weight else 1.0)
        if any(not w > 0 for w in weights):
            raise UserError(source, f"SPEC {text!r}: weights must be positive")
    else:
        options, weights = list(valid), [1.0] * len(valid)
    if len(options) < 2:
        raise UserError(
            source,
            f"SPEC {text!r}: {key} has only {', '.join(options) or 'no'} option(s) that give a "
            "model here: nothing to choose",
        )
    total = sum(weights)
    return {"options": options, "weights": [w / total for w in weights], "params": []}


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
        with blame(source):
            parse_free(element_names, model_input)  # refuses ELEMENT beside ELEMENT.stiffness
    return records


#: The bounds of a uq run, the same for --samples/--sobol-base and [uq] (docs/errors.md, Limits): 1,000,000 Monte-Carlo
#: samples and Saltelli's N = 65,536 (about 4 million evaluations with 30 inputs) keep a run within a few GB and
#: about an hour on this machine's kind; N = 2^30 grew to 24 GB before the kernel killed it (issue 21).
SAMPLES_MAX = 1_000_000
SOBOL_BASE_MAX = 2**16
SEED_MAX = 2**63 - 1  #: seeds numpy's generators take (a 63-bit positive integer)


def check_counts(samples, sobol_base, seed_value, source, prefix="--"):
    """Sample counts and seed: integers within :data:`SAMPLES_MAX` and :data:`SOBOL_BASE_MAX`, Saltelli's N a power
    of 2, the seed positive."""

    def integer(value):
        return isinstance(value, int) and not isinstance(value, bool)

    if not integer(samples) or not 100 <= samples <= SAMPLES_MAX:
        raise UserError(
            source,
            f"{prefix}samples must be an integer from 100 to {SAMPLES_MAX} (docs/errors.md, Limits), got {samples!r}",
        )
    if not integer(sobol_base) or not 16 <= sobol_base <= SOBOL_BASE_MAX or sobol_base & (sobol_base - 1):
        raise UserError(
            source,
            f"{prefix}sobol_base must be a power of 2 from 16 to {SOBOL_BASE_MAX} "
            f"(docs/errors.md, Limits), got {sobol_base!r}",
        )
    if not integer(seed_value) or not 0 < seed_value <= SEED_MAX:
        raise UserError(source, f"{prefix}seed must be a positive integer below 2^63, got {seed_value!r}")


def budget_with_overrides(default, vary):
    """The default budget's entries, each replaced by a ``vary`` SPEC of the same name, then the other SPECs."""
    names = [spec.split(":")[0] for spec in vary]
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise UserError("--vary", f"{twice[0]} is varied twice: give each input once")
    given = {spec.split(":")[0]: spec for spec in vary}
    budget = []
    for entry in default:
        name = entry["spec"].split(":")[0]
        if name in given:
            budget.append({"spec": given.pop(name), "source": "given ([uq] vary / --vary)"})
        else:
            budget.append(entry)
    budget += [{"spec": spec, "source": "given ([uq] vary / --vary)"} for spec in given.values()]
    return budget
