"""Stage 07 check: modes, responses, figures and the check report of a specimen.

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

Beside them: the specimen's bodies, parameter set, ear side, readings (each
damaged seed entry with the model it gives as printed), excitation and
cochlear load, and the element passivity table.

Exit status of ``python -m pipeline check``: 1 when a numerical-consistency
row fails (the report is written first); with ``--strict`` also when a
counted physical row fails; else 0.
"""

import re
from pathlib import Path

import numpy as np

from ..dynamics import assembly, parameters, rigidbody, stability
from ..dynamics.modes import state_matrix, undamped_modes
from ..dynamics.response import frequency_response, harmonic_response, output_rows, time_response
from ..dynamics.summary import modal_summary
from ..anatomy import earside
from ..core import files, seed, species
from ..report import validation, uq_markdown
from ..core.errors import UserError

STAGE = "07_check"

SECTIONS = ("physical validation", "numerical consistency", "seed integrity")

#: eq. 4.5: the seed's rounding to 6 is called consistent within this.
FACTOR_RTOL = 0.05
#: Time response against the frequency response (integration tolerance 1e-9; the fit is over 5 periods).
STEADY_RTOL = 0.01
#: Eigenpair residual ||K v - w^2 M v|| / (||K|| ||v||): LAPACK's backward error is about 1e-15.
EIGEN_RTOL = 1e-9
#: Steady-state power in against power dissipated, relative.
POWER_RTOL = 1e-9
#: Mirror image of the model against the model: eigenfrequencies, relative.
MIRROR_RTOL = 1e-9


def row(section, check, value, reference, tolerance, source, status, note="", counted=None):
    return {"section": section, "check": check, "value": value, "reference": reference, "tolerance": tolerance,
            "source": source, "status": status, "counted": section != "seed integrity" if counted is None else counted,
            "note": note}


# --- seed integrity ------------------------------------------------------------------------

_GREEK = {r"\alpha": "a", r"\beta": "b", r"\gamma": "g"}
#: Printed names whose reading the OCR notes repair, to the names of table_4_6.toml.
_OCR_NAMES = {"KT11": "KTXX", "KTa": "KTYa"}


def _printed_name(cell):
    text = re.sub(r"\\mathrm\{([^}]*)\}", r"\1", cell.replace("$", ""))
    for symbol, letter in _GREEK.items():
        text = text.replace(symbol, letter)
    name = "".join(text.split())
    return _OCR_NAMES.get(name, name)


def _printed_value(cell):
    text = cell.replace("$", "").replace(" ", "")
    match = re.fullmatch(r"(-?[\d.]+)(?:\\cdot10\^\{(-?\d+)\})?", text)
    if not match:
        return None
    mantissa, exponent = match.groups()
    return float(mantissa) * 10.0 ** int(exponent or 0)


def table_4_6_printed():
    """Name -> value of every entry of the printed Table 4.6 (OCR names repaired as the table's notes say)."""
    values = {}
    for line in (seed.TABLES / "table_4_6_printed.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 5:
            continue
        for name_cell, value_cell in ((cells[1], cells[2]), (cells[3], cells[4])):
            value = _printed_value(value_cell)
            if name_cell and value is not None:
                values[_printed_name(name_cell)] = value
    return values


def table_4_6_rows():
    """The data file against the printed table, entry by entry."""
    printed = table_4_6_printed()
    table = seed.load_table("table_4_6")["elements"]
    ours = {}
    for entry in table.values():
        for key in ("stiffness", "stiffness_upper", "stiffness_block", "damping"):
            ours.update(entry.get(key, {}))
    # "12.8 * 10^-5" and the TOML's 12.8e-5 may differ in the last bit: compare to 1e-12.
    mismatched = sorted(k for k in set(printed) | set(ours)
                        if k not in printed or k not in ours or not np.isclose(printed[k], ours[k], rtol=1e-12, atol=0))
    status = "consistent" if not mismatched else "defect"
    return [row("seed integrity", "Table 4.6 data file against the seed", f"{len(ours)} entries", f"{len(printed)} printed",
                "every entry equal", "seed Table 4.6 (pipeline/core/seed_tables/table_4_6_printed.md)", status,
                note="OCR names KT11 = KTXX and 'KT alpha' = KTYalpha (table_4_6.toml); mismatched: "
                     + (", ".join(mismatched) if mismatched else "none"))]


def tm_passive_interval(step=1e-7, span=1e-3):
    """The values of KTalphabeta (N*m/rad) for which the tympanic membrane's 6x6 is passive, the rest as printed.

    Returns
    -------
    (low, high) or None
        The interval found on a grid of ``step`` over +-``span``, or None.
    """
    element = next(e for e in parameters.table_4_6_elements() if e["name"] == "tympanic_membrane")
    matrix = np.asarray(element["stiffness"], dtype=float)
    values = np.arange(-span, span + step / 2, step)
    batch = np.broadcast_to(matrix, (len(values), 6, 6)).copy()
    batch[:, 3, 4] = batch[:, 4, 3] = values
    # The test of pipeline.dynamics.stability.passivity, batched: scaled to a unit diagonal (which KTab does not change).
    scale = 1.0 / np.sqrt(np.abs(np.diag(matrix)))
    passive = np.linalg.eigvalsh(batch * np.outer(scale, scale)).min(axis=1) >= -stability.PASSIVE_RTOL
    return (float(values[passive].min()), float(values[passive].max())) if passive.any() else None


def seed_rows(annular_as_printed=None):
    """Rows about the seed's own tables (never counted).

    ``annular_as_printed``: the specimen's model input with KRYg as printed,
    for the stability of its isolated stapes (None: the row is left out).
    """
    section = "seed integrity"
    rows = []
    factor = parameters.scale_factor()["factor"]
    rows.append(row(section, "eq. 4.5 scale factor human / guinea pig", round(factor, 4), 6, f"within {FACTOR_RTOL:.0%}",
                    "seed eq. 4.5, Table 4.5", "consistent" if abs(factor / 6 - 1) <= FACTOR_RTOL else "defect",
                    note=f"computes to {factor:.3f}; the seed rounds to 6"))
    rows += table_4_6_rows()
    for body in ("MIC", "stapes"):
        mass, inertia = seed.table_4_3()[body]
        result = rigidbody.check_inertia(inertia, mass)
        rows.append(row(section, f"Table 4.3 {body} tensor as printed is a rigid body", "valid" if result["valid"] else "invalid",
                        "valid", "symmetric, positive definite, triangle inequality", "seed Table 4.3",
                        "consistent" if result["valid"] else "defect",
                        note=("fails: " + ", ".join(result["failed"]) + "; reading 'second-moment' (tr(J) 1 - J) "
                              f"gives a valid tensor") if not result["valid"] else ""))
    masses = seed.table_4_3()
    share = masses["stapes"][0] / masses["MIC"][0]
    nummela = validation.nummela_stapes_share(masses["MIC"][0] * 1e6)
    read_mass = seed.reading_value("stapes_mass", "nummela")
    mean_moment = np.trace(masses["stapes"][1]) / 3  # the mean principal moment
    gyration = np.sqrt(mean_moment / masses["stapes"][0])
    rows.append(row(section, "Table 4.3 stapes mass / MIC mass as printed", round(share, 4), round(nummela, 4),
                    "within a factor 2 of Nummela 1995", "seed Table 4.3; Nummela 1995",
                    "consistent" if 0.5 <= share / nummela <= 2 else "defect",
                    note=f"radius of gyration {gyration * 1e3:.2f} mm (mean principal moment) on a 1.38 mm stapes; "
                         f"reading 'nummela' ({read_mass:.4g} kg) gives {read_mass / masses['MIC'][0]:.3f} and "
                         f"{np.sqrt(mean_moment / read_mass) * 1e3:.2f} mm"))
    for name, label in (("tympanic_membrane", "tympanic membrane 6x6"), ("lig_annulare", "annular ligament (y, alpha, gamma)")):
        element = next(e for e in parameters.table_4_6_elements() if e["name"] == name)
        result = stability.passivity(element["stiffness"])
        note = f"smallest eigenvalue of the symmetric part {result['min_eigenvalue']:.3g} (SI)"
        if name == "tympanic_membrane":
            interval = tm_passive_interval()
            read = seed.reading_value("tm_KTab", "passive")
            note += ("; passive for KTab in " + (f"[{interval[0]:.3g}, {interval[1]:.3g}]" if interval else "no interval")
                     + f" with the rest as printed; reading 'passive' ({read:g}) lies "
                     + ("inside" if interval and interval[0] <= read <= interval[1] else "outside"))
        else:
            read = seed.reading_value("annular_KRYg", "lever-arm")
            note += f"; KRYg = -0.157 against KRgY = -0.016; reading 'lever-arm' ({read:g}) is passive"
        rows.append(row(section, f"Table 4.6 {label} as printed is passive", float(f"{result['min_eigenvalue_scaled']:.3g}"),
                        ">= 0", "symmetric part positive semi-definite", "seed Table 4.6",
                        "consistent" if result["passive"] else "defect", note=note))
    if annular_as_printed is not None:
        stable = stability.static_stability(*stability.isolated_stapes_matrices(annular_as_printed))
        stiffness = stability.isolated_stapes_stiffness(annular_as_printed)
        rows.append(row(section, "isolated stapes with KRYg as printed is statically stable (this geometry)",
                        "stable" if stable["stable"] else "unstable", "stable", "every real w^2 > 0", "seed Table 4.6",
                        "consistent" if stable["stable"] else "defect",
                        note=f"{stable['note']}; stiffness at the head {stiffness:.4g} N/m"))
    printed = seed.load_table("table_4_7")
    correct = parameters.force_from_spl(94, 23.9)
    rows.append(row(section, "Table 4.7 amplitude against 94 dB SPL on 23.9 mm^2", printed["amplitude_N"],
                    float(f"{correct:.4g}"), "within 5 %", "seed Table 4.7, section 4.4",
                    "defect" if abs(printed["amplitude_N"] / correct - 1) > 0.05 else "consistent",
                    note=f"0.748e-6 N is {parameters.spl_from_force(printed['amplitude_N'], 23.9):.1f} dB on 23.9 mm^2; "
                         "94 dB gives 2.40e-5 N ([model] excitation = 'spl', the default)"))
    return rows


# --- numerical consistency ----------------------------------------------------------------------


def eigen_residual(M, D, K):
    """Largest relative residual of the undamped and the damped eigenpairs."""
    M, D, K = (np.asarray(a, dtype=float) for a in (M, D, K))
    undamped = undamped_modes(M, K)
    scale = np.linalg.norm(K, 2)
    worst = 0.0
    for w2, shape in zip(undamped["eigenvalues_rad2_s2"], undamped["shapes"]):
        worst = max(worst, np.linalg.norm(K @ shape - w2 * (M @ shape)) / (scale * np.linalg.norm(shape)))
    A = state_matrix(M, D, K)
    poles, vectors = np.linalg.eig(A)
    norm = np.linalg.norm(A, 2)
    for pole, vector in zip(poles, vectors.T):
        worst = max(worst, np.linalg.norm(A @ vector - pole * vector) / (norm * np.linalg.norm(vector)))
    return float(worst)


def power_balance(M, D, K, h, frequency_hz):
    """Steady state at one frequency: power in at the load against power out (dissipation, circulatory work).

    With ``Z Q = h``, ``Z = K - w^2 M + i w D``: multiplying by ``(i w Q)^H``
    and taking the real part, ``Re((i w Q)^H h) / 2 = w^2 Q^H D_s Q / 2 + w
    Im(Q^H K_a Q) / 2`` (D_s the symmetric part of D, K_a the skew part of
    K); the mass does no net work over a cycle.

    Returns
    -------
    float
        |in - out| / |in|.
    """
    M, D, K = (np.asarray(a, dtype=float) for a in (M, D, K))
    h = np.asarray(h, dtype=float)
    w = 2 * np.pi * frequency_hz
    Q = harmonic_response(M, D, K, h, [frequency_hz])[0]
    power_in = 0.5 * np.real(np.conj(1j * w * Q) @ h)
    damping_sym = stability.symmetric_part(D)
    skew = 0.5 * (K - K.T)
    power_out = 0.5 * w ** 2 * np.real(np.conj(Q) @ damping_sym @ Q) + 0.5 * w * np.imag(np.conj(Q) @ skew @ Q)
    return float(abs(power_in - power_out) / abs(power_in))


def mirrored_input(model_input):
    """The mirror image of a model input (z reversed in the model frame): bodies, markers, elements, load."""
    mirrored = dict(model_input)
    mirrored["bodies"] = {name: {"mass": body["mass"], "center_of_mass": earside.mirror_point(body["center_of_mass"]).tolist(),
                                 "inertia": earside.mirror_tensor(body["inertia"]).tolist()}
                          for name, body in model_input["bodies"].items()}
    mirrored["markers"] = {name: earside.mirror_point(p).tolist() for name, p in model_input["markers"].items()}
    mirrored["elements"] = [{**e, "stiffness": earside.mirror_element_matrix(assembly.element_matrix(e["stiffness"], "s")).tolist(),
                             "damping": earside.mirror_element_matrix(assembly.element_matrix(e["damping"], "d")).tolist()}
                            for e in model_input["elements"]]
    excitation = dict(model_input["excitation"])
    excitation["direction"] = earside.mirror_point(excitation["direction"]).tolist()
    mirrored["excitation"] = excitation
    return mirrored


def numerical_rows(model_input, model_document, steady):
    section = "numerical consistency"
    M, D, K, h = (np.asarray(model_document[k], dtype=float) for k in ("M", "D", "K", "h"))
    rows = []
    for name, result in steady["outputs"].items():
        rows.append(row(section, f"time response: steady {name} amplitude against the frequency response",
                        float(f"{result['relative_difference']:.3g}"), 0, f"<= {STEADY_RTOL}", "scipy solve_ivp (DOP853)",
                        "pass" if result["relative_difference"] <= STEADY_RTOL else "fail"))
    residual = eigen_residual(M, D, K)
    rows.append(row(section, "eigenpair residuals (undamped pencil and state matrix)", float(f"{residual:.3g}"), 0,
                    f"<= {EIGEN_RTOL:g}", "LAPACK (scipy.linalg.eig, numpy.linalg.eig)",
                    "pass" if residual <= EIGEN_RTOL else "fail", note="||A v - lambda v|| / (||A|| ||v||), worst pair"))
    frequency = model_document["excitation"]["frequency_Hz"]
    balance = power_balance(M, D, K, h, frequency)
    rows.append(row(section, f"power balance in steady state at {frequency:g} Hz", float(f"{balance:.3g}"), 0,
                    f"<= {POWER_RTOL:g}", "energy: power in = damping loss + circulatory work",
                    "pass" if balance <= POWER_RTOL else "fail",
                    note="Re((i w Q)^H h)/2 against w^2 Q^H D_s Q/2 + w Im(Q^H K_a Q)/2"))
    mirror = assembly.assemble(mirrored_input(model_input))
    ours = undamped_modes(M, K)["frequencies_hz"]
    theirs = undamped_modes(mirror["M"], mirror["K"])["frequencies_hz"]
    difference = float(np.max(np.abs(theirs - ours) / ours))
    rows.append(row(section, "the mirror image of the model has the same eigenfrequencies", float(f"{difference:.3g}"), 0,
                    f"<= {MIRROR_RTOL:g}", "symmetry (pipeline.anatomy.earside: T K T, S I S, S p)",
                    "pass" if difference <= MIRROR_RTOL else "fail"))
    return rows


# --- mode 1 -----------------------------------------------------------------------------------------


def hinge_piston_motion(model_input):
    """The ideal first mode of the seed: the MIC turning about KH5-KA1, the stapes following the incus tip in piston (9,)."""
    markers = {k: np.asarray(v, dtype=float) for k, v in model_input["markers"].items()}
    axis = markers["KA1"] - markers["KH5"]
    axis /= np.linalg.norm(axis)
    center = np.asarray(model_input["bodies"]["MIC"]["center_of_mass"], dtype=float)
    motion = np.zeros(assembly.N_COORDINATES)
    motion[0:3] = np.cross(axis, center - markers["KH5"])
    motion[3:6] = axis
    motion[6] = np.cross(axis, markers["KAS"] - markers["KH5"])[1]
    return motion


def mode_1_explanation(model_input, model_document, summary):
    """One sentence: why mode 1 is not the seed's piston + hinge mode (None when it is).

    The Rayleigh quotient of the ideal motion uses the symmetric part of K
    (a skew part does no work on a real motion).
    """
    modes = validation.oscillatory_modes(summary)
    if not modes:
        return None
    label = modes[0]["classification"]["label"]
    if "stapes piston" in label and "MIC hinge" in label:
        return None
    M = np.asarray(model_document["M"], dtype=float)
    K = np.asarray(model_document["K"], dtype=float)
    motion = hinge_piston_motion(model_input)
    rayleigh = np.sqrt(max(motion @ K @ motion / (motion @ M @ motion), 0.0)) / (2 * np.pi)
    below = sum(f is not None and f < rayleigh for f in summary["undamped_frequencies_hz"])
    overlaps = []
    for mode in modes:
        shape = np.array([complex(re, im) for re, im in mode["shape"]])
        overlaps.append(abs(np.conj(shape) @ M @ motion) ** 2 / (np.real(np.conj(shape) @ M @ shape) * (motion @ M @ motion)))
    best = int(np.argmax(overlaps))
    closest = (f"oscillatory mode {best + 1} at {modes[best]['natural_frequency_hz']:.0f} Hz is the closest to it"
               if best else "mode 1 is still the closest to it")
    return (f"mode 1 ({modes[0]['natural_frequency_hz']:.0f} Hz) is '{label}', not the seed's piston + hinge mode: "
            f"the ideal hinge about KH5-KA1 with the stapes in piston has a Rayleigh quotient of {rayleigh:.0f} Hz "
            f"(symmetric part of K), "
            f"above {below} undamped mode(s) of this model, so the MIC turns more easily about other axes; "
            f"{closest} (mass-weighted overlap {overlaps[best]:.2f}), the hinge being spread over several modes")


# --- readings ----------------------------------------------------------------------------------------


def reading_results(model_dir, variants):
    """Per reading: the model it gives as printed (first three frequencies, mode 1, passive, stable)."""
    results = {}
    for name, entry in variants.items():
        result = dict(entry)
        if entry.get("file"):
            document = files.read_json(model_dir / entry["file"])
            assembled = assembly.assemble(document)
            summary = modal_summary(assembled["M"], assembled["D"], assembled["K"], document)
            credibility = stability.chain_credibility(document, assembled)
            oscillatory = validation.oscillatory_modes(summary)
            result["as_printed"] = {
                "first_three_frequencies_hz": summary["undamped_frequencies_hz"][:3],
                "mode_1": oscillatory[0]["classification"]["label"] if oscillatory else None,
                "not_passive": credibility["not_passive"],
                "isolated_stapes_stable": credibility["static_stability"]["isolated_stapes"]["stable"],
                "chain_stable": credibility["static_stability"]["chain"]["stable"],
            }
        results[name] = result
    return results


# --- the stage ---------------------------------------------------------------------------------


def analyze(model_input, model_document):
    """Modes, frequency response (2000 points, per pascal on the specimen's effective TM area) and time response."""
    M, D, K, h = (np.asarray(model_document[k], dtype=float) for k in ("M", "D", "K", "h"))
    summary = modal_summary(M, D, K, model_input)
    outputs = output_rows(model_input)
    response = frequency_response(M, D, K, h, outputs=outputs, tm_area_m2=validation.per_pascal(model_input))
    steady = time_response(M, D, K, h, model_document["excitation"]["frequency_Hz"], outputs=outputs)
    return summary, response, steady


def hold_out_rows(identification):
    """Physical rows of the identified model's predictions of held-out targets (never in the validation count).

    Each row is rated like a validation row, |z| <= 2 (z: ln(model/measured)
    over the relative sd, or the phase difference over its sd), and tallied
    apart in the headline: the rows judge the identified model (stage 06
    ``fit/``), the validation rows the initial one.
    """
    if identification is None:
        return []
    from ..inference.fit import HOLD_OUT_Z

    rows = []
    for target in identification["hold_out"]:
        phase = target["target"].endswith("(phase)")
        if phase:
            value, reference = target["model_phase_deg"], f"{target['measured_phase_deg']:.4g} +- {target['phase_sd_deg']:.3g} deg"
            z = target.get("z_phase")
        else:
            value, reference = target["model"], f"{target['measured']:.4g} +- {target['sd']:.3g} {target['unit']} (SD)"
            z = target["z_magnitude"]
        rows.append({"section": "physical validation", "kind": "hold-out",
                     "check": f"hold-out: {target['target']}, identified model",
                     "value": None if value is None else float(f"{value:.4g}"), "reference": reference,
                     "tolerance": f"|z| <= {HOLD_OUT_Z:g}", "source": target["source"], "source_key": None,
                     "status": target["status"], "counted": False,
                     "note": (f"z {z:+.2f}" if z is not None else "no model value") + "; predicted, not fitted (fitted: "
                             + ", ".join(sorted({t["target"] for t in identification["targets"]})) + ")"})
    return rows


def counts(rows, section):
    chosen = [r for r in rows if r["section"] == section and r["counted"]]
    statuses = ("pass", "warn", "fail") if section == "physical validation" else ("pass", "fail")
    result = {s: sum(r["status"] == s for r in chosen) for s in statuses}
    if section == "physical validation":
        result["info"] = sum(r["section"] == section and not r["counted"] and r.get("kind") != "hold-out" for r in rows)
    return result


def bone_lengths(stage_root):
    """Bone -> length (mm) of the repaired meshes of stage 03 as the anatomists measure it, or None without meshes.

    Malleus and incus: the total length, the largest distance between two
    points of the bone. Stapes: its height, from the footplate plane (the
    model frame's y = 0) to the head, which is what a stapes' "length" is.
    """
    from ..anatomy import frame
    from ..anatomy.landmarks import bone_length_mm
    from ..mesh.stl import load_mesh

    repair_dir = stage_root / "03_repair"
    frame_path = stage_root / "05_inertia" / "frame.json"
    if not (repair_dir / "manifest.json").is_file() or not frame_path.is_file():
        return None
    model_frame = files.read_json(frame_path)
    lengths = {}
    for path in sorted(repair_dir.glob("*.stl")):
        vertices = load_mesh(path, "mm")[0]
        if path.stem == "stapes":
            model = frame.to_model(vertices, np.asarray(model_frame["origin_mm"]),
                                   np.asarray(model_frame["rotation_rows_xyz_in_mesh"]))
            lengths[path.stem] = float(-model[:, 1].min())
        else:
            lengths[path.stem] = bone_length_mm(vertices)
    return lengths


def run_specimen(specimen, out_root="outputs"):
    """Stage 07 for a specimen; returns the report document."""
    stage_root = Path(out_root) / specimen.name
    model_dir = stage_root / "06_model"
    files.require_stage(model_dir, "model", specimen.root)
    model_input = files.read_json(model_dir / "model_input.json")
    model_document = files.read_json(model_dir / "model.json")
    lever = files.read_json(model_dir / "lever_ratio.json")
    if not (model_dir / "readings.json").is_file() or not {"acoustics", "ear", "readings"} <= set(model_input):
        raise UserError(model_dir, "made by an older version of the pipeline: re-run "
                                   f"`python -m pipeline model --specimen {specimen.root}`")
    variants = files.read_json(model_dir / "readings.json")
    summary, response, steady = analyze(model_input, model_document)
    inertia_dir = stage_root / "05_inertia"
    bones = files.read_json(inertia_dir / "bodies.json")["bones"] if (inertia_dir / "manifest.json").is_file() else None
    species_name = model_input["provenance"]["species"]
    needs_lengths = bones is not None and any(r["quantity"] == "bone_length_mm" for r in species.validation_rows(species_name))
    context = {"model_input": model_input, "model_document": model_document, "response": response,
               "summary": summary, "bones": bones, "bone_lengths_mm": bone_lengths(stage_root) if needs_lengths else None}
    credibility = stability.chain_credibility(model_input, model_document)
    physical = [{**r, "section": "physical validation"} for r in
                validation.validation_rows(species_name, context)
                + validation.credibility_rows(credibility)]
    readings = reading_results(model_dir, variants)
    annular = variants.get("annular_KRYg", {})
    annular_as_printed = (model_input if annular.get("used") == "as-printed" else
                          files.read_json(model_dir / annular["file"]) if annular.get("file") else None)
    identification = files.read_json(model_dir / "fit" / "fit.json") if (model_dir / "fit" / "fit.json").is_file() else None
    if identification is not None:
        identified = assembly.assemble(files.read_json(model_dir / "fit" / "model_input.json"), source=model_dir / "fit")
        identification["first_three_frequencies_hz"] = [float(f) for f in undamped_modes(
            identified["M"], identified["K"])["frequencies_hz"][:3]]
    physical += hold_out_rows(identification)
    rows = physical + numerical_rows(model_input, model_document, steady) + seed_rows(annular_as_printed)
    expects_hinge = any(r["quantity"] == "mode_1_type" and r.get("expect") == "piston+hinge"
                        for r in species.validation_rows(species_name))
    explanation = mode_1_explanation(model_input, model_document, summary) if expects_hinge else None
    oscillatory = validation.oscillatory_modes(summary)
    overdamped = [m for m in summary["modes"] if m["kind"] != "oscillatory"]
    document = {
        "specimen": specimen.name, "species": model_input["provenance"]["species"],
        "rows": rows,
        "counts": {section: counts(rows, section) for section in SECTIONS[:2]},
        "numerical_failures": counts(rows, "numerical consistency")["fail"],
        "physical_failures": counts(rows, "physical validation")["fail"],
        "first_three_frequencies_hz": summary["undamped_frequencies_hz"][:3],
        "lever_ratio": lever["ratio"],
        "mode_1": oscillatory[0]["classification"]["label"] if oscillatory else None,
        "mode_1_explanation": explanation,
        "damping_ratios": [m["damping_ratio"] for m in oscillatory[:3]],
        "overdamped_decay_rates_1_s": [-m["pole_1_s"][0] for m in overdamped],
        "ear": model_input["ear"], "readings": readings, "acoustics": model_input["acoustics"],
        "cochlear_load": model_input["cochlear_load"], "excitation": model_document["excitation"],
        "parameters": model_input["provenance"]["parameters"],
        "landmarks": model_input["provenance"].get("landmarks_source",
                                                   {"kind": "file", "file": model_input["provenance"].get("landmarks"),
                                                    "warnings": []}),
        "credibility": credibility, "modes": summary,
        "bodies": _bodies_table(model_input, bones),
        "identification": identification,
        "hold_out_counts": {status: sum(r.get("kind") == "hold-out" and r["status"] == status for r in rows)
                            for status in ("pass", "fail")},
    }
    from . import uq

    document["uq"] = uq.report_intervals(stage_root)  # None without a current uq stage
    figure_list = [("Frequency response", "bode.png"), ("Time response", "time_response.png")]
    figure_list += [(f"Mode {k}", f"mode_{k}.gif") for k in range(1, min(3, len(oscillatory)) + 1)]
    references = _reference_points(physical, model_input)

    def write(tmp):
        _figures(tmp, specimen, stage_root, model_input, response, steady, summary, references)
        files.write_json_atomic(tmp / "report.json", document)
        files.write_text_atomic(tmp / "report.md", report_markdown(document, figure_list))

    files.write_stage(stage_root / STAGE, STAGE, [model_dir / "model_input.json", model_dir / "model.json",
                                                   model_dir / "readings.json"]
                      + ([model_dir / "fit" / "fit.json"] if identification is not None else [])
                      + ([stage_root / "uq" / "uq.json"] if document["uq"] is not None else []),
                      {"frequency_points": len(response["frequencies_hz"])}, write)
    return document


def _bodies_table(model_input, bones):
    """Per bone (stage 05) and per model body: mass (mg), centre of mass (mm, model frame), principal moments (mg*mm^2)."""
    table = []
    for name, record in (bones or {}).items():
        table.append({"name": name, "mass_mg": record["mass_mg"], "center_of_mass_mm": record["center_of_mass_mm"],
                      "principal_moments_mg_mm2": record["principal_moments_mg_mm2"],
                      "volume_mm3": record.get("volume_mm3")})
    for name, body in model_input["bodies"].items():
        moments = np.linalg.eigvalsh(np.asarray(body["inertia"], dtype=float)) * 1e12
        table.append({"name": f"{name} (model body)", "mass_mg": body["mass"] * 1e6,
                      "center_of_mass_mm": (np.asarray(body["center_of_mass"]) * 1e3).tolist(),
                      "principal_moments_mg_mm2": moments.tolist(), "volume_mm3": None})
    return table


def _footplate_line(acoustics):
    """The report's footplate-area line: the area used, and the specimen's measured face beside it."""
    used = acoustics.get("footplate_area_mm2")
    measured = acoustics.get("footplate_area_measured_mm2")
    if used is None and measured is None:
        return []
    text = "- Footplate area: " + ("none used" if used is None else
                                   f"{used:g} mm^2 used ({acoustics['sources']['footplate_area_mm2']})")
    if measured is not None:
        text += (f"; the specimen's flat footplate face measures {measured:.3g} mm^2 (stage 05 frame, "
                 "for reference, not used)")
    return [text]


def _reference_points(physical, model_input):
    """Measured stapes velocities of the validation rows, for the Bode plot (m/s/Pa)."""
    points = []
    area = model_input["acoustics"].get("footplate_area_mm2")
    for measured in species.validation_rows(model_input["provenance"]["species"]):
        if measured["tolerance"] != "db":
            continue
        f = measured["frequency_hz"]
        if measured["quantity"] == "stapes_velocity_per_pa":
            value = measured["mean"]
        elif measured["quantity"] == "stapes_volume_displacement_per_pa" and area:
            value = 2 * np.pi * f * measured["mean"] / (area * 1e-6)
        else:
            continue
        factor = 10 ** (measured["spread_db"] / 20)
        points.append({"frequency_hz": f, "value": value, "low": value / factor, "high": value * factor,
                       "unit": "m/(s*Pa)", "label": "stapes, " + species.short_citation(measured["source"])})
    return points


def _table(rows, columns):
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(c)) for c in columns) + " |")
    return lines


def _cell(value):
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return ", ".join(_cell(v) for v in value)
    return str(value).replace("|", "/")


def report_markdown(document, figures):
    physical = document["counts"]["physical validation"]
    numerical = document["counts"]["numerical consistency"]
    freqs = ", ".join(f"{f:.0f}" for f in document["first_three_frequencies_hz"] if f is not None)
    freqs += uq_markdown.frequency_interval_text(document.get("uq"))
    ear = document["ear"]
    credibility = document["credibility"]
    unstable = [name.replace("_", " ") for name, r in credibility["static_stability"].items() if not r["stable"]]
    if not credibility["dynamic_stability"]["stable"]:
        unstable.append("damped chain (a pole grows)")
    physics = ("**The model is not passive**: " + ", ".join(credibility["not_passive"]) + " (symmetric part not positive "
               "semi-definite: the element can deliver energy)." if credibility["not_passive"] else
               "Every element, K and D are passive.")
    physics += (" **Unstable**: " + ", ".join(unstable) + "." if unstable else
                " The chain and the isolated stapes are statically stable, and every pole decays.")
    lines = [
        f"# Check report: {document['specimen']} ({document['species']})", "",
        f"**Physical validation: {physical['pass']} pass, {physical['warn']} warn, {physical['fail']} fail** "
        f"(and {physical['info']} shown for information or not applicable, never counted). "
        f"Numerical consistency: {numerical['pass']} pass, {numerical['fail']} fail. {physics}"
        + _identification_headline(document), "",
        f"- First three undamped eigenfrequencies: {freqs} Hz; damping ratios of the first three oscillatory modes: "
        + ", ".join(f"{z:.3g}" for z in document["damping_ratios"])
        + (f"; {len(document['overdamped_decay_rates_1_s'])} overdamped motion(s) (real poles, decay rates "
           + ", ".join(f"{r:.4g}" for r in document["overdamped_decay_rates_1_s"]) + " 1/s)"
           if document["overdamped_decay_rates_1_s"] else ""),
        f"- Mode 1: {document['mode_1']}",
    ]
    if document["mode_1_explanation"]:
        lines.append(f"- Why: {document['mode_1_explanation']}")
    landmarks = document["landmarks"]
    where = landmarks.get("file") or landmarks.get("rules")
    lines += [
        f"- Landmarks: {landmarks['kind']} ({where})" + (f"; {len(landmarks['warnings'])} warning(s): "
                                                         + "; ".join(landmarks["warnings"]) if landmarks["warnings"] else "")
        + (f"; quality figures in {landmarks['record']}" if landmarks.get("record") else ""),
        f"- Lever ratio L1/L2 about KH5-KA1: {document['lever_ratio']:.3f}"
        + uq_markdown.lever_interval_text(document.get("uq")),
        f"- Ear: {ear['side']} ({ear['how']}); the parameter set describes a {ear['parameters_ear']} ear, so its "
        f"matrices are {'mirrored' if ear['parameters_mirrored'] else 'used as given'}",
        f"- Parameters: {document['parameters']}; excitation {document['excitation']['amplitude_N']:.4g} N at "
        f"{document['excitation']['frequency_Hz']:g} Hz ({document['excitation'].get('amplitude_source', '')})",
        f"- Effective tympanic-membrane area {document['acoustics']['tm_area_effective_mm2']:g} mm^2 "
        f"({document['acoustics']['sources']['tm_area_effective_mm2']})",
        *_footplate_line(document["acoustics"]),
        "- Cochlear load: " + (document["cochlear_load"]["how"] if document["cochlear_load"]["included"]
                               else "none: " + document["cochlear_load"]["why_not"]),
        "",
        "## Bodies", "",
        *_table([{"name": b["name"], "mass (mg)": b["mass_mg"], "volume (mm^3)": b["volume_mm3"],
                  "centre of mass (mm, model frame)": [round(c, 4) for c in b["center_of_mass_mm"]],
                  "principal moments (mg*mm^2)": [float(f"{m:.4g}") for m in b["principal_moments_mg_mm2"]]}
                 for b in document["bodies"]],
                ["name", "mass (mg)", "volume (mm^3)", "centre of mass (mm, model frame)", "principal moments (mg*mm^2)"]),
        "",
    ]
    columns = ["check", "value", "reference", "tolerance", "status", "source", "note"]
    for section in SECTIONS:
        chosen = [r for r in document["rows"] if r["section"] == section]
        lines += [f"## {section[0].upper()}{section[1:]}", ""]
        if section == "seed integrity":
            lines += ["What the seed's tables are; never counted as the tool's pass or fail.", ""]
        lines += _table(chosen, columns) + [""]
    lines += _identification_section(document.get("identification"))
    lines += uq_markdown.report_lines(document.get("uq"))
    lines += ["## Readings of the seed's damaged entries, and the other ear", "",
              "Each reading as used, and the model the entry gives as printed (the other readings as used); last, the "
              "model with the parameter set taken as the other ear's.", ""]
    reading_rows = []
    for name, entry in document["readings"].items():
        printed = entry.get("as_printed")
        if not entry["applies"]:
            effect = "not used by this specimen's bodies"
        elif entry["refused"]:
            effect = "refused: " + entry["refused"]
        elif printed:
            effect = (f"f1-f3 {', '.join(f'{f:.0f}' for f in printed['first_three_frequencies_hz'])} Hz; mode 1 "
                      f"{printed['mode_1']}; not passive: {', '.join(printed['not_passive']) or 'none'}; isolated stapes "
                      + ("stable" if printed["isolated_stapes_stable"] else "unstable"))
        else:
            effect = "used as printed"
        reading_rows.append({"reading": name, "used": entry.get("used", ""), "value used": entry.get("value_used"),
                             "as printed": entry.get("value_as_printed"), "the variant gives": effect,
                             "argument": entry.get("argument", "every reading as printed where that gives a model"
                                                   + (" (kept as used: " + ", ".join(entry.get("kept_as_chosen", [])) + ")"
                                                      if entry.get("kept_as_chosen") else ""))})
    lines += _table(reading_rows, ["reading", "used", "value used", "as printed", "the variant gives", "argument"]) + [""]
    lines += ["## Passivity of the force elements", ""]
    element_rows = [{"element": name, "stiffness passive": r["stiffness"]["passive"],
                     "stiffness min eigenvalue (SI)": r["stiffness"]["min_eigenvalue"],
                     "damping passive": r["damping"]["passive"], "damping min eigenvalue (SI)": r["damping"]["min_eigenvalue"]}
                    for name, r in document["credibility"]["elements"].items()]
    lines += _table(element_rows, ["element", "stiffness passive", "stiffness min eigenvalue (SI)", "damping passive",
                                   "damping min eigenvalue (SI)"]) + [""]
    for title, name in figures:
        lines += [f"## {title}", "", f"![{title}]({name})", ""]
    lines += _sources_section(document["rows"])
    return "\n".join(lines)


def _identification_headline(document):
    identification = document.get("identification")
    if identification is None:
        return ""
    factors = ", ".join(f"{p['name']} x {p['factor']:.3g}" for p in identification["parameters"])
    held = document["hold_out_counts"]
    return (f" Identified ({factors}; cost {identification['cost_initial']:.3g} -> {identification['cost_final']:.3g}); "
            + (f"its hold-out predictions: {held['pass']} pass, {held['fail']} fail." if identification["hold_out"]
               else "nothing held out."))


def _identification_section(identification):
    """The initial and the identified model against the targets (stage 06 ``fit/``)."""
    if identification is None:
        return []
    lines = ["## Identification: initial and identified model against the targets", "",
             "Stage 06 fitted positive factors on the free parameters to the targets (`../06_model/fit/fit.md`, "
             f"`fit.json`); cost {identification['cost_initial']:.4g} initial, {identification['cost_final']:.4g} "
             "identified (half the sum of squared residuals in SDs). First three undamped eigenfrequencies of the "
             "identified model: " + ", ".join(f"{f:.0f}" for f in identification["first_three_frequencies_hz"] if f)
             + " Hz.", "",
             "| parameter | factor | 95 % interval |", "|---|---|---|"]
    for p in identification["parameters"]:
        interval = (f"{p['ci95_low']:.3g} - {p['ci95_high']:.3g}" if p["ci95_low"] is not None and p["ci95_high"] is not None
                    else "unbounded")
        lines.append(f"| {p['name']} | {p['factor']:.4g} | {interval}"
                     + ("" if p["determined"] else " (not determined by the targets)") + " |")
    lines += ["", "| target | used for | measured | initial model | identified model | z initial | z identified | source |",
              "|---|---|---|---|---|---|---|---|"]
    for t in identification["targets"] + identification["hold_out"]:
        if t["target"].endswith("(phase)"):
            continue
        lines.append(f"| {t['target']} | {t['used_for']} | {t['measured']:.4g} +- {t['sd']:.3g} {t['unit']} | "
                     f"{_cell(t['initial_model'])} | {_cell(t['model'])} | {_cell(t['initial_z_magnitude'])} | "
                     f"{_cell(t['z_magnitude'])} | {t['source']} |")
    if not identification["hold_out"]:
        lines += ["", "Nothing was held out: the targets leave no second measurement to predict."]
    lines += ["", "![Fit](../06_model/fit/fit.png)", ""]
    return lines


def _sources_section(rows):
    """The full citations of the sources the physical rows name, with the sentence each number was read from."""
    keys = sorted({key for r in rows for key in (r.get("source_key"), r.get("spread_source_key")) if key})
    if not keys:
        return []
    lines = ["## Sources", ""]
    for key in keys:
        record = species.sources()[key]
        lines.append(f"- **{record['short']}**: {record['citation']}"
                     + (f" ({record['url']})" if record.get("url") else "")
                     + f". Read from the {record['how_read']}: \"{record['quote']}\""
                     + (f" Not shown there: {record['gaps']}." if record.get("gaps") else ""))
    return lines + [""]


def _figures(out_dir, specimen, stage_root, model_input, response, steady, summary, references):
    from ..report.animation import modes_animations
    from ..report.bode import bode_plot
    from ..report.drawing import load_bone_geometry
    from ..report.ellipsoids import inertia_ellipsoids
    from ..report.time_plot import time_plot

    frequencies = np.asarray(response["frequencies_hz"])
    outputs = response["outputs"]
    curves = {
        "m/(s*Pa)": {f"{name} velocity per pascal on the eardrum": np.asarray(o["velocity_per_Pa"]["value"])
                     for name, o in outputs.items()},
        "m/N": {f"{name} displacement per newton at the umbo": np.asarray(o["displacement_per_N"]["value"])
                for name, o in outputs.items()},
    }
    bode_plot(out_dir / "bode.png", frequencies, curves, f"{specimen.name}: frequency response (along y)",
                      references)
    q = np.asarray(steady["q"])
    series = {name: q @ row_vector for name, row_vector in output_rows(model_input).items()}
    time_plot(out_dir / "time_response.png", np.asarray(steady["t_s"]), series,
                      f"{specimen.name}: harmonic force switched on at t = 0",
                      steady={name: o["steady_amplitude_m"] for name, o in steady["outputs"].items()})
    frame_path = stage_root / "05_inertia" / "frame.json"
    if frame_path.is_file():
        geometry = load_bone_geometry(stage_root / "03_repair", frame_path)
    else:
        geometry = inertia_ellipsoids(model_input)
    modes_animations(out_dir, geometry, model_input, validation.oscillatory_modes(summary), n=3)
