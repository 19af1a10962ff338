"""``fit.md``: the Markdown page of a parameter identification (:func:`pipeline.inference.fit.identify`)."""

from ..inference.fit import FACTOR_BOUNDS, HOLD_OUT_Z, S_MIN
from .markdown import number as markdown_number


def fit_markdown(result, title):
    """``fit.md``: the factors with their intervals, what is undetermined, costs, and every target."""
    lines = [
        f"# {title}",
        "",
        f"Weighted least squares in ln(factor) (scipy least_squares, trust-region reflective, bounds "
        f"{FACTOR_BOUNDS[0]:g}-{FACTOR_BOUNDS[1]:g}, {result['optimizer']['n_starts']} starts, seed "
        f"{result['optimizer']['seed']}). Cost (half the sum of squared residuals in SDs): "
        f"{result['cost_initial']:.4g} initial, {result['cost_final']:.4g} identified, "
        f"{result['n_residuals']} residuals.",
        "",
        "| parameter | factor | 95 % interval | determined |",
        "|---|---|---|---|",
    ]
    lines += _parameter_lines(result)
    lines += _diagnosis_lines(result)
    lines += _target_lines(result)
    lines += [
        "",
        "z: (model - measured) / SD, in the units of the tolerance measured +- SD (phase: its difference "
        f"over its SD); a held-out target passes within |z| <= {HOLD_OUT_Z:g}. The fit itself minimizes "
        "ln(model / measured) / (SD / measured), which is z to first order and smaller above the target.",
        "",
        "![fit](fit.png)",
        "",
    ]
    return "\n".join(lines)


def _parameter_lines(result):
    """The factors' table rows: each factor, its 95 % interval, determined or not."""
    lines = []
    for p in result["parameters"]:
        interval = (
            f"{markdown_number(p['ci95_low'], 3)} - {markdown_number(p['ci95_high'], 3)}"
            if p["ci95_low"] is not None and p["ci95_high"] is not None
            else "unbounded"
        )
        lines.append(
            f"| {p['name']} | {p['factor']:.4g} | {interval} | "
            f"{'yes' if p['determined'] else 'no'}{' (at a bound)' if p['at_bound'] else ''} |"
        )
    lines.append("")
    return lines


def _diagnosis_lines(result):
    """The bullets: what is undetermined or correlated, the singular values, the identified model's physics."""
    lines = []
    for u in result["undetermined"]:
        lines.append(
            f"- Not determined by these targets: {', '.join(u['parameters'])} (singular value "
            f"{u['singular_value']:.3g} < {S_MIN:.3g}: the 95 % interval along this direction is wider "
            "than a factor 10 either way)."
        )
    for pair in result["correlated_pairs"]:
        lines.append(
            f"- {pair['a']} and {pair['b']} are correlated ({pair['correlation']:+.3f}): the targets fix a "
            "combination of the two."
        )
    lines.append(
        "- Singular values of the weighted Jacobian: " + ", ".join(f"{s:.3g}" for s in result["singular_values"])
    )
    names, correlation = result["names"], result["correlation"]
    if len(names) > 1:
        pairs = [
            f"{names[i]} / {names[j]} " + ("undetermined" if correlation[i][j] is None else f"{correlation[i][j]:+.3f}")
            for i in range(len(names))
            for j in range(i + 1, len(names))
        ]
        lines.append(
            "- Correlations of the fitted ln(factor)s (from the weighted Jacobian at the optimum): " + "; ".join(pairs)
        )
    problems = result["passivity"]["not_passive"] + [f"{k} unstable" for k, v in result["stability"].items() if not v]
    lines.append(
        "- Identified model: "
        + ("; ".join(problems) if problems else "passive, chain and isolated stapes statically stable")
    )
    return lines


def _target_lines(result):
    """The targets' table: measured, initial and identified model, z, status, source."""
    lines = [
        "",
        "| target | used for | measured | sd | initial model | identified model | z initial | z identified "
        "| status | source |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in result["targets"] + result["hold_out"]:
        if row["target"].endswith("(phase)"):
            measured, sd = f"{row['measured_phase_deg']:.4g} deg", f"{row['phase_sd_deg']:.3g} deg"
            initial, model_value = "", f"{row['model_phase_deg']:.4g} deg"
            z_initial, z_final = "", markdown_number(row.get("z_phase"), 3)
        else:
            measured = f"{row['measured']:.4g} {row['unit']}"
            sd = f"{row['sd']:.3g}" + (" (derived)" if row.get("sd_kind") == "derived" else "")
            initial, model_value = markdown_number(row["initial_model"]), markdown_number(row["model"])
            z_initial, z_final = markdown_number(row["initial_z_magnitude"], 3), markdown_number(row["z_magnitude"], 3)
            if "z_phase" in row:
                z_final += f"; phase {row['z_phase']:.3g}"
        lines.append(
            f"| {row['target']} | {row['used_for']} | {measured} | {sd} | {initial} | {model_value} | "
            f"{z_initial} | {z_final} | {row.get('status', '')} | {row['source']} |"
        )
    return lines
