"""``report.md`` of stage 07: the check report's document (``report.json``) in markdown.

The headline counts, the assumptions behind the numbers with their sources
(:mod:`pipeline.report.assumptions`), the specimen's result lines, the bodies, the rows by
section (:data:`pipeline.report.check_rows.SECTIONS`), the identification,
the uncertainty intervals (:mod:`pipeline.report.uq_markdown`), the readings,
the element passivity, the figures and the sources.
"""

from ..core import species
from . import uq_markdown
from .assumptions import markdown_lines as assumption_lines
from .check_rows import SECTIONS
from .headline import headline_lines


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


def frame_agreement_lines(agreement):
    """The report's section on the frame's and landmarks' independent estimates (stage 05's ``disagreement``).

    Parameters
    ----------
    agreement : dict or None
        ``{"frame": ..., "disagreement": ..., "reasons": [...]}`` from stage
        05's ``landmarks.json`` (None: a specimen without meshes; no section).
    """
    if not agreement:
        return []
    block, reasons = agreement.get("disagreement"), agreement.get("reasons", [])
    lines = ["## Frame and landmark agreement", ""]
    made = agreement.get("frame") or {}
    if made.get("method"):
        lines += [
            f"Model frame {made['method']}"
            + (
                f"; its y is {made['y_to_footplate_normal_deg']:.1f} deg from the meshes' footplate normal"
                if made.get("y_to_footplate_normal_deg") is not None
                else ""
            )
            + ".",
            "",
        ]
    if block is None:
        return lines + ["No estimates recorded (stage 05 predates them).", ""]
    lines += [
        "Each item estimated twice by independent rules (pipeline/anatomy/agreement.py); "
        + (
            "**" + str(len(reasons)) + " reason(s) for suspicion**: " + "; ".join(reasons) + "."
            if reasons
            else "all within their tolerances."
        ),
        "",
    ]
    rows = []
    for group in ("axes_deg", "landmarks_mm", "hand_vs_meshes"):
        for name, e in block.get(group, {}).items():
            rows.append(
                {
                    "item": name,
                    "disagreement": f"{e['value']:.3g} {e['unit']}",
                    "tolerance": f"{e['tolerance']:.3g} {e['unit']}",
                    "within": "yes" if e["within"] else "**no**",
                    "estimates compared": e["estimates"],
                }
            )
    side = block.get("side") or {}
    if side:
        rows.append(
            {
                "item": "ear side",
                "disagreement": f"chirality {side['chirality']} "
                f"({side['chirality_triple_product']:+.2f}), landmarks {side['landmarks']}",
                "tolerance": f"abs(triple product) >= {side['margin']:g}",
                "within": "yes" if side["status"] == "sure" else "**no**",
                "estimates compared": "chain chirality vs landmarks' handedness",
            }
        )
    return lines + _table(rows, ["item", "disagreement", "tolerance", "within", "estimates compared"]) + [""]


def verdict_text(credibility):
    """The verdict for a first line: "credible", or "SUSPECT: <first reason>" (the others follow as bullets)."""
    if credibility.get("status") == "suspect":
        return "SUSPECT: " + credibility["reasons"][0]
    return credibility.get("status", "credible")


def report_markdown(document, figures):
    lines = _opening_lines(document)
    lines += _results_lines(document)
    lines += _bodies_lines(document["bodies"])
    lines += frame_agreement_lines(document.get("frame_agreement"))
    lines += _row_sections(document["rows"])
    lines += _identification_section(document.get("identification"))
    lines += uq_markdown.report_lines(document.get("uq"))
    lines += _readings_section(document["readings"])
    lines += _passivity_section(document["credibility"]["elements"])
    for title, name in figures:
        lines += [f"## {title}", "", f"![{title}]({name})", ""]
    lines += _sources_section(document["rows"])
    return "\n".join(lines)


def _physics_text(credibility):
    """The sentences on passivity and stability of the headline paragraph."""
    unstable = [name.replace("_", " ") for name, r in credibility["static_stability"].items() if not r["stable"]]
    if not credibility["dynamic_stability"]["stable"]:
        unstable.append("damped chain (a pole grows)")
    physics = (
        "**The model is not passive**: " + ", ".join(credibility["not_passive"]) + " (symmetric part not positive "
        "semi-definite: the element can deliver energy)."
        if credibility["not_passive"]
        else "Every element, K and D are passive."
    )
    physics += (
        " **Unstable**: " + ", ".join(unstable) + "."
        if unstable
        else " The chain and the isolated stapes are statically stable, and every pole decays."
    )
    return physics


def _opening_lines(document):
    """The title with the verdict, the suspect reasons, the headline counts and the assumptions."""
    physical = document["counts"]["physical validation"]
    numerical = document["counts"]["numerical consistency"]
    physics = _physics_text(document["credibility"])
    return [
        f"# Check report: {document['specimen']} ({document['species']}): {verdict_text(document['credibility'])}",
        "",
        *[f"- suspect: {reason}" for reason in document["credibility"].get("reasons", [])],
        *([""] if document["credibility"].get("reasons") else []),
        f"**Physical validation: {physical['pass']} pass, {physical['warn']} warn, {physical['fail']} fail** "
        f"(and {physical['info']} shown for information or not applicable, never counted). "
        f"Numerical consistency: {numerical['pass']} pass, {numerical['fail']} fail. {physics}"
        + _identification_headline(document),
        "",
        *assumption_lines(document["assumptions"]),
    ]


def _results_lines(document):
    """The results section: frequencies, damping, mode 1, the headline numbers, landmarks, lever ratio."""
    freqs = ", ".join(f"{f:.0f}" for f in document["first_three_frequencies_hz"] if f is not None)
    freqs += uq_markdown.frequency_interval_text(document.get("uq"))
    lines = [
        "## Results",
        "",
        f"- First three undamped eigenfrequencies: {freqs} Hz; damping ratios of the first three oscillatory modes: "
        + ", ".join(f"{z:.3g}" for z in document["damping_ratios"])
        + (
            f"; {len(document['overdamped_decay_rates_1_s'])} overdamped motion(s) (real poles, decay rates "
            + ", ".join(f"{r:.4g}" for r in document["overdamped_decay_rates_1_s"])
            + " 1/s)"
            if document["overdamped_decay_rates_1_s"]
            else ""
        ),
        f"- Mode 1: {document['mode_1']}",
        *(headline_lines(document["headline"], document.get("uq")) if document.get("headline") else []),
    ]
    if document["mode_1_explanation"]:
        lines.append(f"- Why: {document['mode_1_explanation']}")
    landmarks = document["landmarks"]
    where = landmarks.get("file") or landmarks.get("rules")
    return lines + [
        f"- Landmarks: {landmarks['kind']} ({where})"
        + (
            f"; {len(landmarks['warnings'])} warning(s): " + "; ".join(landmarks["warnings"])
            if landmarks["warnings"]
            else ""
        )
        + (f"; quality figures in {landmarks['record']}" if landmarks.get("record") else ""),
        f"- Lever ratio L1/L2 about KH5-KA1: {document['lever_ratio']:.3f}"
        + uq_markdown.lever_interval_text(document.get("uq")),
        "",
    ]


def _bodies_lines(bodies):
    """The bodies section: mass, volume, centre of mass and principal moments of each."""
    return [
        "## Bodies",
        "",
        *_table(
            [
                {
                    "name": b["name"],
                    "mass (mg)": b["mass_mg"],
                    "volume (mm^3)": b["volume_mm3"],
                    "centre of mass (mm, model frame)": [round(c, 4) for c in b["center_of_mass_mm"]],
                    "principal moments (mg*mm^2)": [float(f"{m:.4g}") for m in b["principal_moments_mg_mm2"]],
                }
                for b in bodies
            ],
            ["name", "mass (mg)", "volume (mm^3)", "centre of mass (mm, model frame)", "principal moments (mg*mm^2)"],
        ),
        "",
    ]


def _row_sections(rows):
    """One section per :data:`SECTIONS` entry, its rows as a table."""
    lines = []
    columns = ["check", "value", "reference", "tolerance", "status", "source", "note"]
    for section in SECTIONS:
        chosen = [r for r in rows if r["section"] == section]
        lines += [f"## {section[0].upper()}{section[1:]}", ""]
        if section == "seed integrity":
            lines += ["What the seed's tables are; never counted as the tool's pass or fail.", ""]
        lines += _table(chosen, columns) + [""]
    return lines


def _readings_section(readings):
    """The readings of the seed's damaged entries and the other ear: each as used and what its variant gives."""
    lines = [
        "## Readings of the seed's damaged entries, and the other ear",
        "",
        "Each reading as used, and the model the entry gives as printed (the other readings as used); last, the "
        "model with the parameter set taken as the other ear's.",
        "",
    ]
    reading_rows = []
    for name, entry in readings.items():
        printed = entry.get("as_printed")
        if not entry["applies"]:
            effect = "not used by this specimen's bodies"
        elif entry["refused"]:
            effect = "refused: " + entry["refused"]
        elif printed:
            effect = (
                f"f1-f3 {', '.join(f'{f:.0f}' for f in printed['first_three_frequencies_hz'])} Hz; mode 1 "
                f"{printed['mode_1']}; not passive: {', '.join(printed['not_passive']) or 'none'}; isolated stapes "
                + ("stable" if printed["isolated_stapes_stable"] else "unstable")
                + _gyration_text(printed)
            )
        else:
            effect = "used as printed"
        reading_rows.append(
            {
                "reading": name,
                "used": entry.get("used", ""),
                "value used": entry.get("value_used"),
                "as printed": entry.get("value_as_printed"),
                "the variant gives": effect,
                "argument": entry.get(
                    "argument",
                    "every reading as printed where that gives a model"
                    + (
                        " (kept as used: " + ", ".join(entry.get("kept_as_chosen", [])) + ")"
                        if entry.get("kept_as_chosen")
                        else ""
                    ),
                ),
            }
        )
    lines += _table(reading_rows, ["reading", "used", "value used", "as printed", "the variant gives", "argument"]) + [
        ""
    ]
    return lines


def _passivity_section(elements):
    """Each force element's stiffness and damping: passive, and the least eigenvalue of the symmetric part."""
    lines = ["## Passivity of the force elements", ""]
    element_rows = [
        {
            "element": name,
            "stiffness passive": r["stiffness"]["passive"],
            "stiffness min eigenvalue (SI)": r["stiffness"]["min_eigenvalue"],
            "damping passive": r["damping"]["passive"],
            "damping min eigenvalue (SI)": r["damping"]["min_eigenvalue"],
        }
        for name, r in elements.items()
    ]
    lines += _table(
        element_rows,
        [
            "element",
            "stiffness passive",
            "stiffness min eigenvalue (SI)",
            "damping passive",
            "damping min eigenvalue (SI)",
        ],
    ) + [""]
    return lines


def _gyration_text(printed):
    """``; MIC radius of gyration ... of the umbo's ...`` for a variant's model, or "" (older reports, no MIC)."""
    measured = printed.get("mic_gyration_mm")
    if not measured:
        return ""
    radius_mm, reach_mm = measured
    return (
        f"; MIC's largest radius of gyration {radius_mm:.3g} mm, {radius_mm / reach_mm:.2f} of the umbo's "
        f"{reach_mm:.3g} mm (at most 0.8 accepted)"
    )


def _identification_headline(document):
    identification = document.get("identification")
    if identification is None:
        return ""
    factors = ", ".join(f"{p['name']} x {p['factor']:.3g}" for p in identification["parameters"])
    held = document["hold_out_counts"]
    return (
        f" Identified ({factors}; cost {identification['cost_initial']:.3g} -> {identification['cost_final']:.3g}); "
        + (
            f"its hold-out predictions: {held['pass']} pass, {held['fail']} fail."
            if identification["hold_out"]
            else "nothing held out."
        )
    )


def _identification_section(identification):
    """The initial and the identified model against the targets (stage 06 ``fit/``)."""
    if identification is None:
        return []
    lines = [
        "## Identification: initial and identified model against the targets",
        "",
        "Stage 06 fitted positive factors on the free parameters to the targets (`../06_model/fit/fit.md`, "
        f"`fit.json`); cost {identification['cost_initial']:.4g} initial, {identification['cost_final']:.4g} "
        "identified (half the sum of squared residuals in SDs). First three undamped eigenfrequencies of the "
        "identified model: "
        + ", ".join(f"{f:.0f}" for f in identification["first_three_frequencies_hz"] if f)
        + " Hz.",
        "",
        "| parameter | factor | 95 % interval |",
        "|---|---|---|",
    ]
    for p in identification["parameters"]:
        interval = (
            f"{p['ci95_low']:.3g} - {p['ci95_high']:.3g}"
            if p["ci95_low"] is not None and p["ci95_high"] is not None
            else "unbounded"
        )
        lines.append(
            f"| {p['name']} | {p['factor']:.4g} | {interval}"
            + ("" if p["determined"] else " (not determined by the targets)")
            + " |"
        )
    lines += [
        "",
        "| target | used for | measured | initial model | identified model | z initial | z identified | source |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in identification["targets"] + identification["hold_out"]:
        if t["target"].endswith("(phase)"):
            continue
        spread = " (derived spread)" if t.get("sd_kind") == "derived" else " (SD)"
        lines.append(
            f"| {t['target']} | {t['used_for']} | {t['measured']:.4g} +- {t['sd']:.3g} {t['unit']}{spread} | "
            f"{_cell(t['initial_model'])} | {_cell(t['model'])} | {_cell(t['initial_z_magnitude'])} | "
            f"{_cell(t['z_magnitude'])} | {t['source']} |"
        )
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
        lines.append(
            f"- **{record['short']}**: {record['citation']}"
            + (f" ({record['url']})" if record.get("url") else "")
            + f'. Read from the {record["how_read"]}: "{record["quote"]}"'
            + (f" Not shown there: {record['gaps']}." if record.get("gaps") else "")
        )
    return lines + [""]
