"""Physical validation: the model's numbers beside the measurements of its species.

Each row of a species table (``pipeline/core/species_data/<species>.toml``,
``[[validation]]``) names a measured quantity, its mean and spread, the kind
of tolerance, its source and the conditions of the measurement. This module
computes the same quantity from the model, the way the measurement defines
it, and rates it:

``pass`` / ``fail``
    inside / outside the tolerance: ``sd`` the 95 % prediction interval of
    one more ear, mean +- t(0.975, n - 1) sqrt(1 + 1/n) SD when the row
    gives the sample size ``n`` (4.97 SD for n = 3, 2.37 for 10), else mean +-
    2 SD (:func:`band_sds`); ``range`` the
    published low-high; ``db`` +- ``spread_db`` about the mean (a ratio);
    ``deg`` +- ``spread_deg`` (a phase); ``classification`` the mode type;
``warn``
    the model cannot give the quantity the way it was measured (no
    zero crossing of the admittance phase in the band);
``info``
    the source gives no spread (``none``): shown with its deviation, never
    counted;
``n/a``
    the specimen has nothing to measure (a bone's volume or length without
    meshes, a volume displacement without a footplate area): shown, never
    counted.

Quantities (what the model computes)
------------------------------------
``volume_mm3``, ``mass_mg``, ``principal_moment_{si,ap,lm}_mg_mm2``
    a bone of stage 05 (the principal moment whose axis lies closest to
    superior-inferior, the model's z; anterior-posterior, x; lateral-medial,
    y: :func:`pipeline.dynamics.bodies.anatomical_moments`);
``bone_length_mm``
    the diameter of a bone's repaired mesh (largest distance of two of its points);
``mic_min_principal_moment_mg_mm2``
    the MIC's smallest principal moment about its centre of mass;
``stapes_to_mic_mass_ratio``
    stapes mass over MIC mass (``regression = "nummela"``: the reference is
    Nummela's S = 0.054 (M+I)^0.993 at the specimen's M+I, as a ratio);
``lever_ratio_anatomical``
    umbo over incus-tip distance from the hinge KH5-KA1;
``lever_ratio_dynamic``
    peak umbo over peak incus-tip (KAS) displacement at ``frequency_hz``, 3-D;
``tympanometric_resonance_hz``
    the lowest frequency where the phase of the umbo's velocity per force
    (the driving-point admittance at the umbo, which a tympanometer measures
    through the eardrum) falls through 0;
``stapes_velocity_per_pa``, ``stapes_velocity_phase_deg``
    the footplate centre's velocity along the piston axis per pascal on the
    eardrum (force ``p A_eff`` at the umbo), magnitude (m/s/Pa) and phase
    against the pressure;
``stapes_volume_displacement_per_pa``
    footplate area times the footplate centre's displacement per pascal (m^3/Pa);
``isolated_stapes_stiffness_n_per_m``
    :func:`pipeline.dynamics.stability.isolated_stapes_stiffness` (joint to the incus
    removed, load along the piston axis at the stapes head KAS);
``forced_piston_share``
    the footplate's piston share (:func:`pipeline.dynamics.classification.classify_mode`)
    of the motion forced by sound at ``frequency_hz``: what an experiment
    sees, to compare with "the stapes moves piston-like at low
    frequencies" (``expect = "piston"``: at least 0.5);
``mode_1_type``
    the classification of the lowest oscillatory damped mode (``expect =
    "piston+hinge"``: piston share at least 0.5 and the MIC's screw axis
    within 30 degrees of KH5-KA1), for comparing with a model's statement.

A row with ``counted = false`` (a reference that is a model's statement,
not a measurement) is shown as ``info`` whatever its result.
"""

import numpy as np

from ..dynamics import assembly, stability
from ..dynamics.classification import (
    HINGE_ANGLE_MAX_DEG,
    HINGE_DISTANCE_MAX,
    PISTON_SHARE_MIN,
    classify_mode,
    peak_amplitude,
)
from ..dynamics.response import admittance_zero_crossing_hz, force_amplitude, harmonic_response, phase_difference_deg
from ..dynamics import bodies
from ..core import species, units

#: Prefix of the reason a quantity does not apply to a specimen (n/a, not counted).
NOT_APPLICABLE = "not applicable: "

#: Tolerance band in SDs for ``sd`` rows without a sample size: mean +- 2 SD (about 95 % of a normal population).
SD_BAND = 2.0


def band_sds(row):
    """Half width, in SDs, of an ``sd`` row's band: the 95 % prediction interval of one more ear.

    With the sample size ``n`` of the measurement, mean and SD are estimates
    from n ears, and a new ear falls within mean +- t(0.975, n - 1) sqrt(1 +
    1/n) SD with 95 % probability (Student's t; 4.97 for n = 3, 2.37 for n =
    10, 2.12 for n = 23); without it, 2 SD.
    """
    n = row.get("n")
    if n is None:
        return SD_BAND
    from scipy.stats import t as student_t  # lazy: scipy.stats (docs/design.md, Import costs)

    return float(student_t.ppf(0.975, n - 1) * np.sqrt(1.0 + 1.0 / n))


def _format(value, digits=4):
    if value is None:
        return "n/a"
    value = float(value)
    return f"{value:.{digits}g}"


def reference_text(row, reference_value=None):
    """The reference of a row as printed: mean and spread in its own words."""
    tolerance = row["tolerance"]
    mean = row.get("mean", reference_value)
    if tolerance == "sd":
        return f"{_format(mean)} +- {_format(row['sd'])} (SD, " + (f"n = {row['n']})" if "n" in row else "n not given)")
    if tolerance == "range":
        centre = f"{_format(mean)}, " if mean is not None else ""
        return f"{centre}range {_format(row['low'])}-{_format(row['high'])}"
    if tolerance == "db":
        return f"{_format(mean)} +- {row['spread_db']:g} dB"
    if tolerance == "deg":
        return f"{_format(mean)} +- {row['spread_deg']:g} deg"
    if tolerance == "classification":
        return row["expect"]
    if "low" in row:
        return f"{_format(row['low'])}-{_format(row['high'])} (no spread published)"
    return f"{_format(mean)} (no spread published)"


def tolerance_text(row):
    """The band a row passes within, as printed."""
    tolerance = row["tolerance"]
    if tolerance == "sd":
        band = band_sds(row)
        low, high = row["mean"] - band * row["sd"], row["mean"] + band * row["sd"]
        if "n" in row:
            return f"mean +- {band:.2f} SD (95 % prediction interval, t with n = {row['n']}): {_format(low)} to {_format(high)}"
        return f"mean +- 2 SD: {_format(low)} to {_format(high)}"
    if tolerance == "range":
        return f"published range {_format(row['low'])} to {_format(row['high'])}"
    if tolerance == "db":
        return (
            f"+- {row['spread_db']:g} dB: {_format(row['mean'] * 10 ** (-row['spread_db'] / 20))} to "
            f"{_format(row['mean'] * 10 ** (row['spread_db'] / 20))}"
        )
    if tolerance == "deg":
        return f"{_format(row['mean'] - row['spread_deg'])} to {_format(row['mean'] + row['spread_deg'])} deg"
    if tolerance == "classification":
        return "piston share >= 0.5" + (
            ", hinge axis within 30 deg of KH5-KA1" if row["expect"] == "piston+hinge" else ""
        )
    return "none (not counted)"


def rate(row, value, reference_value=None):
    """``pass``, ``fail`` or ``info`` of a numeric value against a row, and the deviation text."""
    tolerance = row["tolerance"]
    mean = row.get("mean", reference_value)
    if tolerance == "sd":
        z = (value - mean) / row["sd"]
        return ("pass" if abs(z) <= band_sds(row) else "fail"), f"{z:+.2f} SD from the mean"
    if tolerance == "range":
        inside = row["low"] <= value <= row["high"]
        return ("pass" if inside else "fail"), ("inside" if inside else "outside") + " the range"
    if tolerance == "db":
        db = 20 * np.log10(value / mean) if value > 0 else -np.inf
        return ("pass" if abs(db) <= row["spread_db"] else "fail"), f"{db:+.1f} dB from the mean"
    if tolerance == "deg":
        difference = phase_difference_deg(value, mean)
        return ("pass" if abs(difference) <= row["spread_deg"] else "fail"), f"{difference:+.1f} deg from the mean"
    if mean is not None and mean != 0:
        return "info", f"{value / mean - 1:+.1%} from the reference"
    if "low" in row:
        inside = row["low"] <= value <= row["high"]
        return "info", ("inside" if inside else "outside") + " the stated range"
    return "info", ""


# --- the model's side ----------------------------------------------------------------


#: Nummela 1995's regression of stapes mass on malleus + incus mass across 63 mammals, S = a (M+I)^b, mg.
NUMMELA_A, NUMMELA_B = 0.054, 0.993


def nummela_stapes_share(mic_mass_mg):
    """Stapes mass over MIC mass that Nummela's regression gives for a MIC of this mass (mg)."""
    return NUMMELA_A * mic_mass_mg**NUMMELA_B / mic_mass_mg


def point_frf(model_input, model_document, frequencies_hz, marker, body):
    """Complex 3-D displacement per newton of the umbo force of a point carried by a body: (n_f, 3), m/N."""
    M, D, K, h = (np.asarray(model_document[k], dtype=float) for k in ("M", "D", "K", "h"))
    q = harmonic_response(M, D, K, h / force_amplitude(h), np.atleast_1d(frequencies_hz))
    center = model_input["bodies"][body]["center_of_mass"]
    jacobian = assembly.body_point_jacobian(body, center, model_input["markers"][marker])[:3]
    return q @ jacobian.T


def per_pascal(model_input):
    """Effective tympanic-membrane area (m^2) of the model input."""
    return units.mm2_to_m2(float(model_input["acoustics"]["tm_area_effective_mm2"]))


def model_value(row, context):
    """The model's value of a validation row's quantity, or (None, why) when it cannot be computed.

    ``context`` holds ``model_input``, ``model_document``, ``response``
    (:func:`pipeline.dynamics.response.frequency_response` on the report's grid, with
    outputs ``umbo`` and ``footplate``), ``summary`` (modal summary),
    ``bones`` (stage-05 bone records in the model frame, or None) and
    ``bone_lengths_mm`` (bone -> mm, or None).
    """
    quantity = row["quantity"]
    model_input, model_document = context["model_input"], context["model_document"]
    bones = context.get("bones")
    bone = row.get("bone")
    if quantity in ("volume_mm3", "mass_mg") or quantity.startswith("principal_moment_"):
        if bones is None or bone not in bones:
            return None, NOT_APPLICABLE + "no mesh of this bone (bodies not from meshes)"
        record = bones[bone]
        if quantity.startswith("principal_moment_"):
            direction = quantity.split("_")[2].upper()  # si, ap, lm
            return bodies.anatomical_moments(record)[direction], ""
        if quantity == "volume_mm3" and "volume_mm3" not in record:
            return None, NOT_APPLICABLE + "no volume recorded"
        return record[quantity], ""
    if quantity == "bone_length_mm":
        lengths = context.get("bone_lengths_mm") or {}
        if bone not in lengths:
            return None, NOT_APPLICABLE + "no mesh of this bone"
        return lengths[bone], ""
    masses = {name: body["mass"] for name, body in model_input["bodies"].items()}
    if quantity == "mic_min_principal_moment_mg_mm2":
        moments = np.linalg.eigvalsh(np.asarray(model_input["bodies"]["MIC"]["inertia"], dtype=float))
        return units.kg_m2_to_mg_mm2(float(moments.min())), ""
    if quantity == "stapes_to_mic_mass_ratio":
        return masses["stapes"] / masses["MIC"], ""
    if quantity == "lever_ratio_anatomical":
        return assembly.lever_ratio(model_input["markers"])["ratio"], ""
    if quantity == "lever_ratio_dynamic":
        f = row["frequency_hz"]
        umbo = point_frf(model_input, model_document, [f], "KH7", "MIC")[0]
        tip = point_frf(model_input, model_document, [f], "KAS", "MIC")[0]
        return peak_amplitude(umbo) / peak_amplitude(tip), ""
    if quantity == "tympanometric_resonance_hz":
        response = context["response"]
        frequencies = np.asarray(response["frequencies_hz"])
        crossing = admittance_zero_crossing_hz(frequencies, response["outputs"]["umbo"]["velocity_per_N"]["phase_deg"])
        return (
            (crossing, "") if crossing is not None else (None, "the umbo admittance phase does not cross 0 in the band")
        )
    if quantity in ("stapes_velocity_per_pa", "stapes_velocity_phase_deg", "stapes_volume_displacement_per_pa"):
        f = row["frequency_hz"]
        area = per_pascal(model_input)
        footplate = point_frf(model_input, model_document, [f], "KAR", "stapes")[0][1] * area
        velocity = 2j * np.pi * f * footplate
        if quantity == "stapes_velocity_per_pa":
            return float(abs(velocity)), ""
        if quantity == "stapes_velocity_phase_deg":
            return float(np.degrees(np.angle(velocity))), ""
        footplate_area = model_input["acoustics"].get("footplate_area_mm2")
        if footplate_area is None:
            return None, NOT_APPLICABLE + "no footplate area for this species"
        return units.mm2_to_m2(float(abs(footplate)) * footplate_area), ""
    if quantity == "isolated_stapes_stiffness_n_per_m":
        return stability.isolated_stapes_stiffness(model_input, "KAS"), ""
    raise ValueError(f"unknown validation quantity {quantity!r}")


def forced_piston_share(model_input, model_document, frequency_hz):
    """Piston share of the chain's steady motion under the excitation at one frequency."""
    M, D, K, h = (np.asarray(model_document[k], dtype=float) for k in ("M", "D", "K", "h"))
    q = harmonic_response(M, D, K, h, [frequency_hz])[0]
    return classify_mode(q, model_input)["piston_share"]


def reference_for(row, context):
    """The reference value of a row that is computed (the Nummela regression), else its mean."""
    if row.get("regression") == "nummela":
        return nummela_stapes_share(units.kg_to_mg(context["model_input"]["bodies"]["MIC"]["mass"]))
    return row.get("mean")


def oscillatory_modes(summary):
    """The damped modes that oscillate (a real pole, an overdamped motion, is no mode to rank)."""
    return [mode for mode in summary["modes"] if mode["kind"] == "oscillatory"]


def mode_1_rating(row, summary):
    """``pass`` / ``fail`` of the mode-1 type and the label."""
    modes = oscillatory_modes(summary)
    if not modes:
        return "warn", "no oscillatory mode", "n/a"
    classification = modes[0]["classification"]
    share = classification["piston_share"]
    axis = classification["screw_axis"]
    piston = share is not None and share >= PISTON_SHARE_MIN
    hinge = (
        axis["angle_to_reference_deg"] is not None
        and axis["angle_to_reference_deg"] <= HINGE_ANGLE_MAX_DEG
        and axis["distance_relative"] <= HINGE_DISTANCE_MAX
    )
    ok = piston and (hinge or row["expect"] == "piston")
    value = f"piston share {_format(share, 2)}, axis " + (
        f"{axis['angle_to_reference_deg']:.0f} deg from KH5-KA1"
        if axis["angle_to_reference_deg"] is not None
        else "none"
    )
    return ("pass" if ok else "fail"), classification["label"], value


def quantity_label(row):
    """A readable name of a row's quantity."""
    names = {
        "volume_mm3": "volume (mm^3)",
        "mass_mg": "mass (mg)",
        "principal_moment_si_mg_mm2": "SI principal moment (mg*mm^2)",
        "principal_moment_ap_mg_mm2": "AP principal moment (mg*mm^2)",
        "principal_moment_lm_mg_mm2": "LM principal moment (mg*mm^2)",
        "bone_length_mm": "length (mm)",
        "mic_min_principal_moment_mg_mm2": "MIC smallest principal moment (mg*mm^2)",
        "stapes_to_mic_mass_ratio": "stapes mass / MIC mass",
        "lever_ratio_anatomical": "lever ratio L1/L2 (anatomical)",
        "lever_ratio_dynamic": "lever ratio, umbo / incus-tip motion",
        "tympanometric_resonance_hz": "resonance: umbo admittance phase 0 (Hz)",
        "stapes_velocity_per_pa": "stapes velocity per pascal (m/s/Pa)",
        "stapes_velocity_phase_deg": "stapes velocity phase (deg)",
        "stapes_volume_displacement_per_pa": "stapes volume displacement per pascal (m^3/Pa)",
        "isolated_stapes_stiffness_n_per_m": "isolated stapes stiffness at its head (N/m)",
        "mode_1_type": "mode 1 type",
    }
    names["forced_piston_share"] = "stapes piston share of the motion forced by sound"
    label = names[row["quantity"]]
    if row.get("bone"):
        label = f"{row['bone']} {label}"
    if row.get("frequency_hz"):
        label += f" at {row['frequency_hz']:g} Hz"
    return label


def validation_rows(species_name, context):
    """The physical-validation rows of a specimen: one per measurement of its species.

    Returns
    -------
    list of dict
        ``check``, ``value``, ``reference``, ``tolerance``, ``source`` (a
        short citation), ``source_key``, ``status`` (pass, fail, warn, info),
        ``counted`` (bool: pass, fail and warn rows are; info rows are not),
        ``note`` (deviation, conditions, caveats).
    """
    rows = []
    for row in species.validation_rows(species_name):
        source = species.short_citation(row["source"])
        if row.get("spread_source"):
            source += "; spread: " + species.short_citation(row["spread_source"])
        counted = row.get("counted", True)
        if row["quantity"] in ("mode_1_type", "forced_piston_share"):
            if row["quantity"] == "mode_1_type":
                status, label, value = mode_1_rating(row, context["summary"])
            else:
                share = forced_piston_share(context["model_input"], context["model_document"], row["frequency_hz"])
                status = "pass" if share >= PISTON_SHARE_MIN else "fail"
                value, label = (
                    float(f"{share:.3g}"),
                    f"{'piston' if status == 'pass' else 'rocking'} at {row['frequency_hz']:g} Hz",
                )
            rows.append(
                {
                    "check": quantity_label(row),
                    "value": value,
                    "reference": reference_text(row),
                    "tolerance": tolerance_text(row),
                    "source": source,
                    "source_key": row["source"],
                    "spread_source_key": None,
                    "status": status if counted else "info",
                    "counted": counted,
                    "note": ("" if counted else f"would be {status}; ") + f"{label}; {row['conditions']}",
                }
            )
            continue
        value, why = model_value(row, context)
        reference = reference_for(row, context)
        if not counted and value is not None:
            status, deviation = "info", rate(row, value, reference)[1]
        elif value is None and why.startswith(NOT_APPLICABLE):
            status, deviation = "n/a", why[len(NOT_APPLICABLE) :]
        elif value is None:
            status, deviation = ("info" if row["tolerance"] == "none" else "warn"), why
        else:
            status, deviation = rate(row, value, reference)
        rows.append(
            {
                "check": quantity_label(row),
                "value": None if value is None else float(f"{value:.4g}"),
                "reference": reference_text(row, reference),
                "tolerance": tolerance_text(row),
                "source": source,
                "source_key": row["source"],
                "spread_source_key": row.get("spread_source"),
                "status": status,
                "counted": counted and status not in ("info", "n/a"),
                "note": "; ".join(part for part in (deviation, row["conditions"]) if part),
            }
        )
    return rows


def credibility_rows(credibility):
    """Rows of the physics every model obeys (:func:`pipeline.dynamics.stability.chain_credibility`).

    K and D passive, the chain and the isolated stapes statically stable, the
    damped chain dynamically stable. They are shown in the physical section
    and flagged in the headline when they fail, but never counted: with
    passive element matrices they cannot fail (a sum of congruences stays
    semi-definite), so a pass says nothing about the specimen.
    """
    rows = []
    for name in ("K", "D"):
        result = credibility[name]
        rows.append(
            {
                "check": f"assembled {name} passive (symmetric part positive semi-definite)",
                "value": float(f"{result['min_eigenvalue_scaled']:.3g}"),
                "reference": ">= 0",
                "tolerance": "smallest eigenvalue of the diagonally scaled symmetric part >= -1e-10",
                "source": "energy: a passive element stores or dissipates, never delivers",
                "source_key": None,
                "status": "pass" if result["passive"] else "fail",
                "counted": False,
                "note": f"smallest eigenvalue of the symmetric part {result['min_eigenvalue']:.3g} (SI, mixed units)",
            }
        )
    for name, label in (
        ("chain", "the chain"),
        ("isolated_stapes", "the isolated stapes (joint to the incus removed)"),
    ):
        result = credibility["static_stability"][name]
        lowest = result["lowest_real_rad2_s2"]
        rows.append(
            {
                "check": f"{label} statically stable",
                "value": "stable" if result["stable"] else "unstable",
                "reference": "every real w^2 of K v = w^2 M v > 0",
                "tolerance": "no real w^2 <= 0",
                "source": "statics",
                "source_key": None,
                "status": "pass" if result["stable"] else "fail",
                "counted": False,
                "note": result["note"] + ("" if lowest is None else f"; lowest real w^2 {lowest:.4g} rad^2/s^2"),
            }
        )
    dynamic = credibility["dynamic_stability"]
    rows.append(
        {
            "check": "the damped chain dynamically stable (every pole decays)",
            "value": "stable" if dynamic["stable"] else "unstable",
            "reference": "Re(lambda) < 0 for every pole",
            "tolerance": "largest Re(lambda) < 0",
            "source": "dynamics",
            "source_key": None,
            "status": "pass" if dynamic["stable"] else "fail",
            "counted": False,
            "note": dynamic["note"],
        }
    )
    return rows
