from ..inference.fit import HOLD_OUT_Z

"""The rows of the check report (stage 07): one row, the held-out predictions as rows, and their tally.

A row has its section (:data:`SECTIONS`), check, value, reference, tolerance,
source, status and whether it is counted; :func:`counts` tallies a section's
counted rows. The rows themselves come from :mod:`pipeline.report.validation`
(physical validation), :mod:`pipeline.report.consistency` (numerical
consistency) and :mod:`pipeline.report.seed_integrity`.
"""

SECTIONS = ("physical validation", "numerical consistency", "seed integrity")


def row(section, check, value, reference, tolerance, source, status, note="", counted=None):
    return {
        "section": section,
        "check": check,
        "value": value,
        "reference": reference,
        "tolerance": tolerance,
        "source": source,
        "status": status,
        "counted": section != "seed integrity" if counted is None else counted,
        "note": note,
    }


def hold_out_rows(identification):
    """Physical rows of the identified model's predictions of held-out targets (never in the validation count).

    Each row is rated like a validation row, |z| <= 2 (z: (model - measured)
    / SD, the units of the printed "measured +- SD", or the phase difference
    over its sd), and tallied
    apart in the headline: the rows judge the identified model (stage 06
    ``fit/``), the validation rows the initial one.
    """
    if identification is None:
        return []
    rows = []
    for target in identification["hold_out"]:
        phase = target["target"].endswith("(phase)")
        if phase:
            value, reference = (
                target["model_phase_deg"],
                f"{target['measured_phase_deg']:.4g} +- {target['phase_sd_deg']:.3g} deg",
            )
            z = target.get("z_phase")
        else:
            spread = "derived spread" if target.get("sd_kind") == "derived" else "SD"
            value, reference = (
                target["model"],
                f"{target['measured']:.4g} +- {target['sd']:.3g} {target['unit']} ({spread})",
            )
            z = target["z_magnitude"]
        rows.append(
            {
                "section": "physical validation",
                "kind": "hold-out",
                "check": f"hold-out: {target['target']}, identified model",
                "value": None if value is None else float(f"{value:.4g}"),
                "reference": reference,
                "tolerance": f"|z| <= {HOLD_OUT_Z:g}",
                "source": target["source"],
                "source_key": None,
                "status": target["status"],
                "counted": False,
                "note": (f"z {z:+.2f}" if z is not None else "no model value")
                + "; predicted, not fitted (fitted: "
                + ", ".join(sorted({t["target"] for t in identification["targets"]}))
                + ")",
            }
        )
    return rows


def counts(rows, section):
    chosen = [r for r in rows if r["section"] == section and r["counted"]]
    statuses = ("pass", "warn", "fail") if section == "physical validation" else ("pass", "fail")
    result = {s: sum(r["status"] == s for r in chosen) for s in statuses}
    if section == "physical validation":
        result["info"] = sum(r["section"] == section and not r["counted"] and r.get("kind") != "hold-out" for r in rows)
    return result
