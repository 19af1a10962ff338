"""Stage 07 check: modes, responses, figures and the check report of a specimen.

Every row of the report has a value, a reference, its source and a status:

``pass``
    within the tolerance stated in the row;
``warn``
    outside it, where the reference is a typical value (anatomy varies, the
    guinea-pig geometry is estimated) or the comparison is between species;
``fail``
    a check of the tool's own making failed (an internal consistency, such
    as the time response against the frequency response), or, with kind
    ``seed defect``, the seed's own table fails a test: that is reported and
    flagged, never a failure of the tool.

``python -m pipeline check --specimen ...`` exits 1 only when a row of kind
``tool`` fails. Tolerances are constants below, each with its reason.
"""

import re
from pathlib import Path

import numpy as np

from . import analysis, files, parameters, rigidbody, seed
from .errors import UserError

STAGE = "07_check"

#: eq. 4.5: the seed's rounding to 6 is accepted within this.
FACTOR_RTOL = 0.05
#: Lever ratio against a typical value (anatomical spread of about 20 %).
LEVER_RTOL = 0.25
#: First eigenfrequency against the typical value: within a factor of this.
FREQUENCY_FACTOR = 1.5
#: Stapes mass against 5 % of the MIC (Nummela 1995): within this band.
STAPES_SHARE_BAND = (0.025, 0.10)
#: Time response against the frequency response (the issue's 1 %).
STEADY_RTOL = 0.01
#: Relative moments against Table 4.1 (the seed's own errors were 2 % and 7 %).
TABLE_4_1_RTOL = 0.25
#: Table 4.2: the seed found the thickness of little influence (spread of the ratios).
TABLE_4_2_SPREAD = 0.05
#: Guinea-pig stapes static stiffness, Wada et al. 2001: 16 +- 7 N/m.
WADA_N_PER_M = (16.0, 7.0)


def row(check, value, reference, source, status, kind="tool", note=""):
    return {"check": check, "value": value, "reference": reference, "source": source,
            "status": status, "kind": kind, "note": note}


# --- seed integrity --------------------------------------------------------------------


_GREEK = {r"\alpha": "a", r"\beta": "b", r"\gamma": "g"}
#: Printed names whose reading DESIGN.md repairs (OCR), to the names of table_4_6.toml.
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
    """Name -> value of every entry of the printed Table 4.6 (OCR names repaired as DESIGN.md says)."""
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
    status = "pass" if not mismatched else "fail"
    return [row("Table 4.6 data file against the seed", f"{len(ours)} entries", f"{len(printed)} printed",
                "seed Table 4.6 (pipeline/seed_tables/table_4_6_printed.md)", status,
                note="OCR names KT11 = KTXX and 'KT alpha' = KTYalpha (DESIGN.md); mismatched: "
                     + (", ".join(mismatched) if mismatched else "none"))]


def seed_rows():
    """Rows about the seed's own tables, the same for every specimen."""
    rows = []
    factor = parameters.scale_factor()["factor"]
    rows.append(row("eq. 4.5 scale factor human / guinea pig", round(factor, 4), 6, "seed eq. 4.5, Table 4.5",
                    "pass" if abs(factor / 6 - 1) <= FACTOR_RTOL else "warn",
                    note=f"computes to {factor:.3f}; the seed rounds to 6"))
    rows += table_4_6_rows()
    for reading in seed.TABLE_4_3_READINGS:
        mass, inertia = seed.table_4_3(reading)["MIC"]
        result = rigidbody.check_inertia(inertia, mass)
        if reading == "as-printed":
            rows.append(row("Table 4.3 MIC tensor as printed is a rigid body", "invalid" if not result["valid"] else "valid",
                            "valid", "seed Table 4.3", "fail" if not result["valid"] else "pass", kind="seed defect",
                            note="fails: " + ", ".join(result["failed"]) + "; the second-moment reading is offered"))
        else:
            rows.append(row("Table 4.3 MIC, second-moment reading tr(J) 1 - J", "valid" if result["valid"] else "invalid",
                            "valid", "DESIGN.md", "pass" if result["valid"] else "fail"))
    annular = next(e for e in parameters.table_4_6_elements() if e["name"] == "lig_annulare")
    block = np.asarray(annular["stiffness"])[np.ix_([1, 3, 5], [1, 3, 5])]
    lowest = float(np.linalg.eigvalsh(0.5 * (block + block.T)).min())
    rows.append(row("Table 4.6 annular ligament is passive (symmetric part positive semi-definite)",
                    float(f"{lowest:.3g}"), ">= 0", "seed Table 4.6 (y, alpha, gamma block)",
                    "pass" if lowest >= 0 else "warn", kind="seed defect" if lowest < 0 else "tool",
                    note="smallest eigenvalue of (K + K^T)/2; KRYg = -0.157 against KRgY = -0.016: "
                         "the element can deliver energy for some motions; kept as printed"))
    printed = seed.load_table("table_4_7")
    correct = parameters.force_from_spl(94, 23.9)
    rows.append(row("Table 4.7 amplitude against 94 dB SPL on 23.9 mm^2", printed["amplitude_N"], float(f"{correct:.4g}"),
                    "seed Table 4.7, section 4.4", "fail" if abs(printed["amplitude_N"] / correct - 1) > 0.05 else "pass",
                    kind="seed defect",
                    note=f"0.748e-6 N is {parameters.spl_from_force(printed['amplitude_N'], 23.9):.1f} dB on 23.9 mm^2; "
                         "94 dB gives 2.40e-5 N (use --spl-db 94 --tm-area-mm2 23.9)"))
    return rows


# --- specimen rows -----------------------------------------------------------------------


def stapes_static_stiffness(model_input, K):
    """Force along y at the footplate centre over its displacement there, N/m (K q = f)."""
    from . import model

    body = model_input["bodies"]["stapes"]
    jacobian = model.body_point_jacobian("stapes", body["center_of_mass"], model_input["markers"]["KAR"])
    force = jacobian.T @ np.array([0, 1.0, 0, 0, 0, 0])
    q = np.linalg.solve(np.asarray(K), force)
    return 1.0 / (jacobian @ q)[1]


def specimen_rows(species, model_input, model_document, summary, steady, lever, inertia_tables=None):
    rows = []
    human = species != "guinea-pig"
    masses = {name: b["mass"] for name, b in model_input["bodies"].items()}
    share = masses["stapes"] / masses["MIC"]
    rows.append(row("stapes mass / MIC mass", round(share, 4), 0.05, "Nummela 1995 (about 5 %)",
                    "pass" if STAPES_SHARE_BAND[0] <= share <= STAPES_SHARE_BAND[1] else "warn",
                    kind="seed defect" if "Table 4.3" in str(model_input.get("provenance", {}).get("bodies")) else "tool",
                    note="Table 4.3's stapes (4.958e-6 kg) implies a radius of gyration of 0.14 mm (DESIGN.md)"
                    if "Table 4.3" in str(model_input.get("provenance", {}).get("bodies")) else ""))
    references = [(2.1, "typical guinea pig (seed [9])"), (2.045, "seed's guinea-pig model")]
    if human:
        references.insert(0, (1.3, "typical human (DESIGN.md)"))
    for reference, source in references:
        between_species = human and reference != 1.3
        rows.append(row(f"lever ratio L1/L2 about KH5-KA1 against {reference}", round(lever["ratio"], 4), reference,
                        source + (" - a comparison between species" if between_species else ""),
                        "pass" if abs(lever["ratio"] / reference - 1) <= LEVER_RTOL and not between_species else "warn",
                        note=f"L1 {lever['L1_m'] * 1e3:.3f} mm, L2 {lever['L2_m'] * 1e3:.3f} mm"
                             + ("" if human else "; landmarks are estimates scaled from a human specimen")))
    frequencies = summary["undamped_frequencies_hz"]
    typical = 1000.0 if human else 2000.0
    first = frequencies[0]
    rows.append(row("first undamped eigenfrequency (Hz)", round(first, 1), typical,
                    "seed section 4.3 (typical: 1 kHz human, 2 kHz guinea pig)",
                    "pass" if 1 / FREQUENCY_FACTOR <= first / typical <= FREQUENCY_FACTOR else "warn",
                    note=summary.get("complex_eigenvalues", "")))
    if summary["modes"]:
        mode = summary["modes"][0]
        c = mode["classification"]
        screw = c["screw_axis"]
        piston_hinge = c["piston_share"] >= 0.5 and screw["angle_to_reference_deg"] is not None and screw["angle_to_reference_deg"] <= 30
        rows.append(row("mode 1: piston-like stapes, MIC hinge about KH5-KA1",
                        f"piston share {c['piston_share']:.2f}, axis {screw['angle_to_reference_deg']:.1f} deg from KH5-KA1",
                        "piston share >= 0.5, axis within 30 deg", "seed section 4.3",
                        "pass" if piston_hinge else "warn", note=c.get("label", "")))
    k_static = stapes_static_stiffness(model_input, model_document["K"])
    mean, spread = WADA_N_PER_M
    rows.append(row("stapes static stiffness at the footplate (N/m)", round(float(k_static), 2), f"{mean:g} +- {spread:g}",
                    "Wada et al. 2001 (guinea pig)",
                    ("pass" if abs(k_static - mean) <= spread else "warn") if not human else "warn",
                    note="a guinea-pig measurement: for a human specimen a comparison between species" if human else ""))
    for name, result in steady["outputs"].items():
        rows.append(row(f"time response: steady {name} amplitude against the frequency response",
                        float(f"{result['relative_difference']:.3g}"), f"<= {STEADY_RTOL}", "this stage (scipy solve_ivp)",
                        "pass" if result["relative_difference"] <= STEADY_RTOL else "fail"))
    if inertia_tables is not None:
        rows += inertia_rows(*inertia_tables)
    return rows


def inertia_rows(table_4_1, table_4_2):
    """Relative principal moments against Table 4.1; the Table 4.2 spread."""
    rows = []
    for record in table_4_1:
        if record["quantity"] in ("relative_AP", "relative_LM"):
            reference = record["seed_mean_corrected"] if record["seed_mean_corrected"] not in (None, "") else record["seed_mean_as_printed"]
            error = record["ours"] / reference - 1
            rows.append(row(f"{record['bone']} {record['quantity']} (moment / SI moment)", round(record["ours"], 3),
                            reference, "seed Table 4.1 (literature mean)",
                            "pass" if abs(error) <= TABLE_4_1_RTOL else "warn",
                            note=f"relative error {error:+.1%}; axes from the model frame, {record['axis_angle_deg']:.0f} deg off"))
    for bone in sorted({r["bone"] for r in table_4_2}):
        ratios = [r["relative_AP"] for r in table_4_2 if r["bone"] == bone]
        seed_ratios = [r["seed_relative_AP"] for r in table_4_2 if r["bone"] == bone]
        spread = (max(ratios) - min(ratios)) / np.mean(ratios)
        seed_spread = (max(seed_ratios) - min(seed_ratios)) / np.mean(seed_ratios)
        rows.append(row(f"{bone}: spread of the AP/SI ratio over simulations a-d", round(spread, 4), round(seed_spread, 4),
                        "seed Table 4.2", "pass" if spread <= TABLE_4_2_SPREAD else "warn",
                        note="the seed: the cortical thickness has little influence"))
    return rows


# --- the stage ---------------------------------------------------------------------------------


def analyze(model_input, model_document):
    """Modes, frequency response (2000 points) and time response at the excitation frequency."""
    M, D, K, h = (np.asarray(model_document[k], dtype=float) for k in ("M", "D", "K", "h"))
    summary = analysis.modal_summary(M, D, K, model_input)
    outputs = analysis.output_rows(model_input)
    response = analysis.frequency_response(M, D, K, h, outputs=outputs)
    steady = analysis.time_response(M, D, K, h, model_document["excitation"]["frequency_Hz"], outputs=outputs)
    return summary, response, steady


def report_markdown(specimen_name, rows, summary, lever, figures):
    counts = {s: sum(r["status"] == s for r in rows) for s in ("pass", "warn", "fail")}
    lines = [f"# Check report: {specimen_name}", "",
             f"{counts['pass']} pass, {counts['warn']} warn, {counts['fail']} fail "
             f"({sum(r['status'] == 'fail' and r['kind'] == 'tool' for r in rows)} of the tool's own making).", "",
             "First undamped eigenfrequencies (Hz): " + ", ".join(f"{f:.1f}" for f in summary["undamped_frequencies_hz"][:3]),
             f"Lever ratio L1/L2: {lever['ratio']:.3f}", "",
             "| check | value | reference | source | status | kind | note |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append("| " + " | ".join(str(r[k]) for k in ("check", "value", "reference", "source", "status", "kind", "note")) + " |")
    lines.append("")
    for title, name in figures:
        lines += [f"## {title}", "", f"![{title}]({name})", ""]
    return "\n".join(lines)


def run_specimen(specimen, out_root="outputs"):
    """Stage 07 for a specimen; returns the report document (and its tool failures)."""
    stage_root = Path(out_root) / specimen.name
    model_dir = stage_root / "06_model"
    if not (model_dir / "manifest.json").is_file():
        raise UserError(model_dir, f"missing: run `python -m pipeline model --specimen {specimen.root}` first")
    model_input = files.read_json(model_dir / "model_input.json")
    model_document = files.read_json(model_dir / "model.json")
    lever = files.read_json(model_dir / "lever_ratio.json")
    summary, response, steady = analyze(model_input, model_document)
    tables = None
    inertia_dir = stage_root / "05_inertia"
    if (inertia_dir / "manifest.json").is_file():
        import pandas as pd

        tables = tuple(pd.read_csv(inertia_dir / f"{t}.csv").replace({np.nan: None}).to_dict("records")
                       for t in ("table_4_1", "table_4_2"))
    rows = seed_rows() + specimen_rows(specimen.settings["species"], model_input, model_document, summary, steady,
                                       lever, tables)
    document = {"specimen": specimen.name, "rows": rows, "modes": summary,
                "first_three_frequencies_hz": summary["undamped_frequencies_hz"][:3], "lever_ratio": lever["ratio"],
                "counts": {s: sum(r["status"] == s for r in rows) for s in ("pass", "warn", "fail")},
                "tool_failures": sum(r["status"] == "fail" and r["kind"] == "tool" for r in rows)}
    figure_list = [("Frequency response", "bode.png"), ("Time response", "time_response.png")]
    figure_list += [(f"Mode {k}", f"mode_{k}.gif") for k in range(1, min(3, len(summary["modes"])) + 1)]

    def write(tmp):
        _figures(tmp, specimen, stage_root, model_input, response, steady, summary)
        files.write_json_atomic(tmp / "report.json", document)
        files.write_text_atomic(tmp / "report.md", report_markdown(specimen.name, rows, summary, lever, figure_list))

    files.write_stage(stage_root / STAGE, STAGE, [model_dir / "model_input.json", model_dir / "model.json"],
                      {"frequency_points": len(response["frequencies_hz"])}, write)
    return document


def _figures(out_dir, specimen, stage_root, model_input, response, steady, summary):
    from . import figures

    frequencies = np.asarray(response["frequencies_hz"])
    curves = {}
    for name, output in response["outputs"].items():
        curves[f"{name} displacement per N (m/N)"] = np.asarray(output["displacement_per_N"]["value"])
        curves[f"{name} velocity per Pa (m/s/Pa)"] = np.asarray(output["velocity_per_Pa"]["value"])
    figures.bode_plot(out_dir / "bode.png", frequencies, curves, f"{specimen.name}: frequency response")
    q = np.asarray(steady["q"])
    series = {name: q @ row_vector for name, row_vector in analysis.output_rows(model_input).items()}
    figures.time_plot(out_dir / "time_response.png", np.asarray(steady["t_s"]), series,
                      f"{specimen.name}: harmonic force switched on at t = 0",
                      steady={name: o["steady_amplitude_m"] for name, o in steady["outputs"].items()})
    frame_path = stage_root / "05_inertia" / "frame.json"
    if frame_path.is_file():
        geometry = figures.load_bone_geometry(stage_root / "03_repair", frame_path)
    else:
        geometry = figures.inertia_ellipsoids(model_input)
    figures.modes_animations(out_dir, geometry, model_input, summary["modes"], n=3)
