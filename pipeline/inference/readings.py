"""The damaged seed entries (:data:`pipeline.core.seed.READINGS`) as uncertain inputs: their options and variants.

A ``reading.KEY`` SPEC (:mod:`pipeline.inference.specs`) chooses among the
options of a reading that give a model here (:func:`reading_options`); the
batched model (:mod:`pipeline.inference.batched`) takes the element matrix
(:func:`reading_element_matrix`) or the Table 4.3 bodies (:func:`reading_bodies`)
of each option, the default budget (:mod:`pipeline.inference.budget`) the
options whose model is credible (:func:`credible_options`).
"""

import numpy as np

from ..core import rigidbody, seed
from ..dynamics import assembly, bodies, parameters, stability
from ..anatomy import earside


def reading_applies(model_input, key):
    """Whether a reading changes this model input (body readings need the seed's Table 4.3 bodies)."""
    provenance = model_input.get("provenance", {})
    if "readings" not in model_input or "parameters" not in provenance:
        return False
    return key not in seed.TABLE_4_3_READING_KEYS or bool(provenance.get("bodies_from_seed"))


def reading_options(model_input, key):
    """The options of a reading that give a model here (a valid rigid body), in the reading's order."""
    if not reading_applies(model_input, key):
        raise ValueError(
            f"reading {key!r} does not apply to this model input (a body reading needs the "
            "seed's Table 4.3 bodies; any reading needs the model input's readings and provenance)"
        )
    return [option for option in seed.READINGS[key].options if valid_reason(model_input, key, option) is None]


def valid_reason(model_input, key, option):
    """None when the option gives a model, else why not (one phrase)."""
    if key in ("annular_KRYg", "tm_KTab"):
        return None
    bodies = reading_bodies(model_input, key, option)
    for name, (mass, inertia) in bodies.items():
        result = rigidbody.check_inertia(inertia, mass)
        if not result["valid"]:
            return f"the {name} tensor is no rigid body: {', '.join(result['failed'])}"
    return None


def reading_bodies(model_input, key, option):
    """Body name -> (mass kg, inertia kg*m^2, model axes) of Table 4.3 with one reading changed."""
    chosen = {**model_input["readings"], key: option}
    tables = seed.table_4_3(
        mic_tensor=chosen["mic_tensor"], stapes_tensor=chosen["stapes_tensor"], stapes_mass=chosen["stapes_mass"]
    )
    mirror = model_input.get("ear", {}).get("parameters_mirrored", False)
    return {
        name: (mass, earside.mirror_tensor(inertia) if mirror else np.asarray(inertia, dtype=float))
        for name, (mass, inertia) in tables.items()
    }


def reading_element_matrix(model_input, key, option):
    """(element name, its stiffness 6x6) with a Table 4.6 reading changed, the given factors kept."""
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
        variant["elements"] = [
            {**e, "stiffness": matrix.tolist()} if e["name"] == name else e for e in model_input["elements"]
        ]
    else:
        bodies = reading_bodies(model_input, key, option)
        variant["bodies"] = {
            name: {**model_input["bodies"][name], "mass": float(mass), "inertia": inertia.tolist()}
            for name, (mass, inertia) in bodies.items()
        }
    variant["readings"] = {**model_input["readings"], key: option}
    return variant


def credible_options(model_input, key):
    """Options of a reading the project accepts: not rejected by its argument (:class:`pipeline.core.seed.Reading`
    ``rejected``), and whose model is a rigid body, passive, statically stable (chain, isolated stapes) and
    within its bone (the MIC's largest radius of gyration at most 0.8 times its umbo's distance,
    :func:`pipeline.dynamics.bodies.gyration_exceeds_reach`)."""
    chosen = []
    rejected = seed.READINGS[key].rejected if key in seed.READINGS else ()
    for option in reading_options(model_input, key):
        if option in rejected:
            continue
        variant = reading_variant(model_input, key, option)
        credibility = stability.chain_credibility(variant)
        if (
            not credibility["not_passive"]
            and all(r["stable"] for r in credibility["static_stability"].values())
            and not bodies.gyration_exceeds_reach(variant)
        ):
            chosen.append(option)
    return chosen


def variant_requests(chosen, table_4_3, parameters_ear, built):
    """The variants stage 06 builds beside the model input, in order: (name, entry, readings, override, file, label).

    Parameters
    ----------
    chosen : dict
        Reading key -> the option the model input uses.
    table_4_3 : bool
        Whether the bodies are the seed's Table 4.3 (else the readings of its entries do not apply).
    parameters_ear : str
        ``"left"`` or ``"right"``: the side the parameter set is taken as.
    built : dict
        The entries built so far (name -> entry, ``refused`` filled in): the ``all-as-printed``
        variant keeps as chosen every reading whose as-printed model was refused. Read lazily, so
        the caller fills it while iterating.

    Yields
    ------
    name : str
    entry : dict
        ``applies``, ``file`` (None), ``refused`` (None) and what the variant is (``used``,
        ``argument``, ``entry``, ``value_used``, ``value_as_printed``).
    readings : dict or None
        Reading key -> option of the variant's model input; None: nothing to build.
    override : dict or None
        ``[model]`` keys replaced (the other ear's parameter set).
    file : str
        Name of the variant's file under ``variants/``.
    label : str
        How a refusal of the variant's assembly names it.
    """
    for name in list(seed.READINGS) + ["all-as-printed"]:
        if name == "all-as-printed":
            # Every reading as printed that can be: one whose as-printed value is no model stays as chosen.
            kept = [key for key, entry in built.items() if entry["refused"]]
            readings = {key: "as-printed" for key in seed.READINGS if key not in kept}
        else:
            readings = {name: "as-printed"}
        reading = seed.READINGS.get(name)
        entry = {"applies": table_4_3 or name not in seed.TABLE_4_3_READING_KEYS, "file": None, "refused": None}
        if reading is not None:
            entry.update(
                used=chosen[name],
                argument=reading.argument,
                entry=reading.entry,
                value_used=reading.values[chosen[name]],
                value_as_printed=reading.values["as-printed"],
            )
        else:
            entry["kept_as_chosen"] = kept
        same = all(chosen[key] == option for key, option in readings.items())
        yield name, entry, (readings if entry["applies"] and not same else None), None, name, "as printed"
    # The other options of a reading (neither used nor as printed), each beside the used one: "mic_tensor.second-moment".
    for key, reading in seed.READINGS.items():
        for option in reading.options:
            if option in (chosen[key], "as-printed") or not (table_4_3 or key not in seed.TABLE_4_3_READING_KEYS):
                continue
            name = f"{key}.{option}"
            entry = {
                "applies": True,
                "file": None,
                "refused": None,
                "used": option,
                "entry": reading.entry,
                "value_used": reading.values[option],
                "value_as_printed": reading.values["as-printed"],
                "argument": f"the option {option!r} of {key} instead of {chosen[key]!r} (argument: see {key})",
            }
            yield name, entry, {key: option}, None, name, name
    # The seed's side is a judgement (pipeline/anatomy/earside.py): the model with the parameter set taken as the other ear's.
    other = "left" if parameters_ear == "right" else "right"
    entry = {
        "applies": True,
        "file": None,
        "refused": None,
        "used": parameters_ear,
        "value_used": None,
        "value_as_printed": None,
        "entry": "[model] parameters_ear",
        "argument": f"the parameter set taken as a {other} ear's instead (pipeline/anatomy/earside.py: the side is read "
        "from a few degrees of the membrane's lean)",
    }
    yield "parameters-other-ear", entry, {}, {"parameters_ear": other}, "other-ear", "other ear"
