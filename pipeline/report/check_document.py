"""``report.json`` of stage 07 from what the stage computed.

The report has three sections, each row with its value, reference, tolerance,
source and status:

*Physical validation* (counted in the headline)
    the model against measurements of the specimen's species, like with
    like, the tolerance being the measurement's own spread
    (:mod:`pipeline.report.validation`). ``pass`` inside the tolerance, ``fail``
    outside, ``warn`` when the model cannot give the quantity the way it was
    measured, ``info`` (never counted) where the source publishes no spread
    or is a model's statement, ``n/a`` where the specimen has nothing to
    measure. Beside them, never counted (with passive elements they cannot
    fail) but flagged in the headline when they do: the physics every model
    obeys, K and D passive, the chain and the isolated stapes statically
    stable, every pole decaying.
*Numerical consistency* (``pass`` / ``fail``)
    the solvers checked against each other and against conservation laws:
    the time response against the frequency response, eigenpair residuals,
    the balance of power in steady state, and the mirror image of the model
    giving the same frequencies.
*Seed integrity* (``consistent`` / ``defect``; never the tool's pass or fail)
    what the seed's tables are: the data file against the printed Table
    4.6, the rigid-body test of Table 4.3, the passivity of its matrices,
    the stability of its stapes, the Table 4.7 amplitude.

First, right after the headline, the assumptions that drive the numbers, each
with its source (:mod:`pipeline.report.assumptions`: parameter set, ear,
densities, membrane and footplate areas, cochlear load, excitation, readings;
``report.json`` ``assumptions``). Beside the sections: the specimen's bodies,
the readings (each damaged seed entry with the model it gives as printed) and
the element passivity table.

The rows come from :mod:`pipeline.report.validation`,
:mod:`pipeline.report.consistency` and :mod:`pipeline.report.seed_integrity`
(:mod:`pipeline.report.check_rows`: a row, the hold-out rows, the tally), the
mode-1 sentence from :mod:`pipeline.report.mode_1`, ``report.md`` from
:mod:`pipeline.report.check_markdown`.
"""

import numpy as np

from ..dynamics import assembly, bodies, stability
from ..dynamics.response import frequency_response, output_rows, time_response
from ..dynamics.modes import undamped_modes
from ..dynamics.summary import modal_summary
from ..core import species, units
from . import validation
from .assumptions import assumptions
from .check_rows import SECTIONS, counts, hold_out_rows
from .consistency import numerical_rows
from .headline import headline
from .mode_1 import mode_1_explanation
from .seed_integrity import seed_rows


def analyze(model_input, model_document):
    """Modes, frequency response (2000 points, per pascal on the specimen's effective TM area) and time response."""
    M, D, K, h = (np.asarray(model_document[k], dtype=float) for k in ("M", "D", "K", "h"))
    summary = modal_summary(M, D, K, model_input)
    outputs = output_rows(model_input)
    response = frequency_response(M, D, K, h, outputs=outputs, tm_area_m2=validation.per_pascal(model_input))
    steady = time_response(M, D, K, h, model_document["excitation"]["frequency_Hz"], outputs=outputs)
    return summary, response, steady


def as_printed(document, summary, credibility):
    """What a reading's model gives as printed: first three frequencies, mode 1, passivity, stability, MIC reach.

    Parameters
    ----------
    document : dict
        The reading's model input.
    summary : dict
        Its :func:`pipeline.dynamics.summary.modal_summary`.
    credibility : dict
        Its :func:`pipeline.dynamics.stability.chain_credibility`.
    """
    oscillatory = validation.oscillatory_modes(summary)
    return {
        "first_three_frequencies_hz": summary["undamped_frequencies_hz"][:3],
        "mode_1": oscillatory[0]["classification"]["label"] if oscillatory else None,
        "not_passive": credibility["not_passive"],
        "isolated_stapes_stable": credibility["static_stability"]["isolated_stapes"]["stable"],
        "chain_stable": credibility["static_stability"]["chain"]["stable"],
        "mic_gyration_mm": bodies.gyration_reach(document),
    }


def reading_as_printed(document):
    """:func:`as_printed` of a reading's model document: assembled, summarized and rated here."""
    assembled = assembly.assemble(document)
    summary = modal_summary(assembled["M"], assembled["D"], assembled["K"], document)
    return as_printed(document, summary, stability.chain_credibility(document, assembled))


def first_three_undamped(assembled):
    """The first three undamped frequencies (Hz, floats) of an assembled model."""
    return [float(f) for f in undamped_modes(assembled["M"], assembled["K"])["frequencies_hz"][:3]]


def expects_quantity(species_name, quantity, expect=None):
    """Whether the species' validation rows measure ``quantity`` (with ``expect``, only a row expecting that)."""
    return any(
        r["quantity"] == quantity and (expect is None or r.get("expect") == expect)
        for r in species.validation_rows(species_name)
    )


def bodies_table(model_input, bones):
    """Per bone (stage 05) and per model body: mass (mg), centre of mass (mm, model frame), principal moments (mg*mm^2)."""
    table = []
    for name, record in (bones or {}).items():
        table.append(
            {
                "name": name,
                "mass_mg": record["mass_mg"],
                "center_of_mass_mm": record["center_of_mass_mm"],
                "principal_moments_mg_mm2": record["principal_moments_mg_mm2"],
                "volume_mm3": record.get("volume_mm3"),
            }
        )
    for name, body in model_input["bodies"].items():
        moments = units.kg_m2_to_mg_mm2(np.linalg.eigvalsh(np.asarray(body["inertia"], dtype=float)))
        table.append(
            {
                "name": f"{name} (model body)",
                "mass_mg": units.kg_to_mg(body["mass"]),
                "center_of_mass_mm": units.m_to_mm(np.asarray(body["center_of_mass"])).tolist(),
                "principal_moments_mg_mm2": moments.tolist(),
                "volume_mm3": None,
            }
        )
    return table


def physical_rows(model_input, model_document, analysis, bones, lengths_mm, verdict):
    """The physical-validation rows (measurements, then credibility) and the credibility they rate.

    ``analysis`` is (summary, response) of :func:`analyze`; ``lengths_mm`` the
    bones' lengths (None where not measured); ``verdict`` the specimen's
    (:func:`pipeline.report.credibility.specimen_verdict`).
    """
    summary, response = analysis
    species_name = model_input["provenance"]["species"]
    context = {
        "model_input": model_input,
        "model_document": model_document,
        "response": response,
        "summary": summary,
        "bones": bones,
        "bone_lengths_mm": lengths_mm,
    }
    credibility = stability.chain_credibility(model_input, model_document)
    credibility.update(verdict)
    physical = [
        {**r, "section": "physical validation"}
        for r in validation.validation_rows(species_name, context) + validation.credibility_rows(credibility)
    ]
    return physical, credibility


def report_rows(model_input, model_document, steady, physical, identification, annular):
    """Every row of the three sections: ``physical``, the hold-out rows, numerical consistency, seed integrity."""
    physical = physical + hold_out_rows(identification)
    return physical + numerical_rows(model_input, model_document, steady) + seed_rows(annular)


def mode_1_sentence(model_input, model_document, summary):
    """:func:`pipeline.report.mode_1.mode_1_explanation` where the species expects a piston+hinge mode 1, else None."""
    expects_hinge = expects_quantity(model_input["provenance"]["species"], "mode_1_type", "piston+hinge")
    return mode_1_explanation(model_input, model_document, summary) if expects_hinge else None


def report_document(name, model_input, model_document, analysis, rows, found):
    """``report.json`` without the frame agreement and the uq intervals (the stage adds them last).

    Parameters
    ----------
    name : str
        The specimen's.
    model_input, model_document : dict
        Stage 06's ``model_input.json`` and ``model.json``.
    analysis : tuple
        (summary, response) of the model: :func:`pipeline.dynamics.summary.modal_summary` and
        :func:`pipeline.dynamics.response.frequency_response`.
    rows : list of dict
        Every row of the three sections (:mod:`pipeline.report.check_rows`).
    found : dict
        What the stage read and computed beside: ``variants`` (stage 06's ``readings.json``),
        ``layer_settings`` (stage 04's parameters, or None), ``lever_ratio``, ``explanation`` (the mode-1
        sentence, or None), ``readings`` (per reading, with its model as printed), ``credibility``, ``bones``
        (stage 05's, or None), ``identification`` (stage 06's ``fit.json``, or None).
    """
    summary, response = analysis
    oscillatory = validation.oscillatory_modes(summary)
    overdamped = [m for m in summary["modes"] if m["kind"] != "oscillatory"]
    provenance = model_input["provenance"]
    return {
        "specimen": name,
        "species": provenance["species"],
        "assumptions": assumptions(model_input, found["variants"], found["layer_settings"]),
        "rows": rows,
        "counts": {section: counts(rows, section) for section in SECTIONS[:2]},
        "numerical_failures": counts(rows, "numerical consistency")["fail"],
        "physical_failures": counts(rows, "physical validation")["fail"],
        "first_three_frequencies_hz": summary["undamped_frequencies_hz"][:3],
        "headline": headline(response, summary, model_input, np.asarray(model_document["M"], dtype=float)),
        "lever_ratio": found["lever_ratio"],
        "mode_1": oscillatory[0]["classification"]["label"] if oscillatory else None,
        "mode_1_explanation": found["explanation"],
        "damping_ratios": [m["damping_ratio"] for m in oscillatory[:3]],
        "overdamped_decay_rates_1_s": [-m["pole_1_s"][0] for m in overdamped],
        "ear": model_input["ear"],
        "readings": found["readings"],
        "acoustics": model_input["acoustics"],
        "cochlear_load": model_input["cochlear_load"],
        "excitation": model_document["excitation"],
        "parameters": provenance["parameters"],
        "landmarks": provenance.get(
            "landmarks_source", {"kind": "file", "file": provenance.get("landmarks"), "warnings": []}
        ),
        "credibility": found["credibility"],
        "modes": summary,
        "bodies": bodies_table(model_input, found["bones"]),
        "identification": found["identification"],
        "hold_out_counts": {
            status: sum(r.get("kind") == "hold-out" and r["status"] == status for r in rows)
            for status in ("pass", "fail")
        },
    }
