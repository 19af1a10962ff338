"""The one line a stage prints on stdout when it succeeds, and its details under ``--verbose``.

:func:`line` says what the stage wrote and its headline figure, e.g.
``05 inertia openear-alpha: outputs/openear-alpha/05_inertia/ (3 bones -> 2 bodies: MIC 42.3 mg, stapes 3.1 mg)``;
:func:`details` gives the lines ``--verbose`` adds (on stderr: per bone or
body, the files written). Both read only the document the stage returned
(its report, ``bodies.json``, ``model.json``, ...) and ``extra``, the few
numbers the CLI read beside it (the lever ratio of stage 06).
"""

from pathlib import Path

import numpy as np

from ..core import files


def _label(stage):
    """``"05_inertia"`` -> ``"05 inertia"``."""
    return stage.replace("_", " ", 1)


def _count(n, word, plural=None):
    return f"{n} {word if n == 1 else plural or word + 's'}"


def _ingest(document, extra):
    bones = document["bones"]
    closed = sum(bool(b.get("closed")) for b in bones.values())
    faces = sum(int(b["faces"]) for b in bones.values())
    return f"{_count(len(bones), 'bone')} ({', '.join(bones)}), {faces:,} faces, {closed} of {len(bones)} closed"


def _decimate(document, extra):
    bones = document["bones"]
    before = sum(int(b["faces_in"]) for b in bones.values())
    after = sum(int(b["faces_out"]) for b in bones.values())
    return f"{_count(len(bones), 'bone')}, {before:,} -> {after:,} faces"


def _repair(document, extra):
    bones = document["bones"]
    holes = sum(len(b.get("holes_filled", [])) for b in bones.values())
    fragments = sum(len(b.get("fragments_removed", [])) for b in bones.values())
    return (
        f"{_count(len(bones), 'closed bone')}, {_count(holes, 'hole')} filled, {_count(fragments, 'fragment')} removed"
    )


def _layers(document, extra):
    bones = document["bones"]
    mass = sum(float(b["combined"]["mass_mg"]) for b in bones.values())
    thickness = ", ".join(f"{bone} {b['thickness_mm']:.3g}" for bone, b in bones.items())
    return f"{_count(len(bones), 'bone')}, {mass:.4g} mg in all; cortical thickness {thickness} mm"


def _inertia(document, extra):
    bodies = document["bodies"]
    masses = ", ".join(f"{name} {float(body['mass_mg']):.3g} mg" for name, body in bodies.items())
    return f"{_count(len(document['bones']), 'bone')} -> {_count(len(bodies), 'body', 'bodies')}: {masses}"


def _model(document, extra):
    from ..dynamics.modes import undamped_modes  # lazy: pipeline.dynamics.modes (docs/design.md, Import costs)

    frequencies = undamped_modes(np.asarray(document["M"], dtype=float), np.asarray(document["K"], dtype=float))[
        "frequencies_hz"
    ]
    text = f"f1 {frequencies[0]:.0f} Hz"
    if extra.get("lever_ratio") is not None:
        text += f", lever ratio {extra['lever_ratio']:.3f}"
    if extra.get("identified"):
        text += "; identified " + ", ".join(extra["identified"])
    return text


def _check(document, extra):
    physical = document["counts"]["physical validation"]
    numerical = document["counts"]["numerical consistency"]
    return (
        f"physical {physical['pass']} pass, {physical['warn']} warn, {physical['fail']} fail "
        f"({physical['info']} info); numerical {numerical['pass']} pass, {numerical['fail']} fail"
    )


def _export(document, extra):
    if "mujoco_check" not in document or "mjcf" not in document:
        return document.get("output", "")
    check = document["mujoco_check"]
    response = check["max_frequency_response_difference"]
    low, high = check["linearization"]["frequency_response"]["band_hz"]
    return (
        f"chain.xml, chain.mat, chain.npz, bodies.csv, bodies.md, elements.csv; MuJoCo's undamped frequencies "
        f"within {check['max_undamped_frequency_difference']:.1e} of the model's "
        f"({check['max_undamped_frequency_difference_with_callback']:.1e} with pipeline.dynamics.mujoco_callback), "
        f"its frequency response {low:g} Hz-{high / 1000:g} kHz within {response['without_callback']:.1e} "
        f"({response['with_callback']:.1e} with the callback); Euler poles at the timestep "
        f"{document['mjcf']['timestep_s']:g} s within {check['max_euler_pole_difference']:.1e}"
    )


def _uq(document, extra):
    if "skipped" in document:
        return f"skipped: {document['skipped']}"
    from ..inference import uncertainty  # lazy: pipeline.inference.uncertainty (docs/design.md, Import costs)

    f1 = document["quantiles"]["f1_hz"]
    lever = document["quantiles"]["lever_ratio"]
    return (
        f"f1 {f1['50']:.4g} Hz, 95 %: {uncertainty.interval_text(f1, 4)}; "
        f"lever ratio {lever['50']:.4g}, 95 %: {uncertainty.interval_text(lever, 4)}"
    )


def _sample_ct(document, extra):
    bones = document.get("bones", {})
    return _count(len(bones), "bone") + (f" ({', '.join(bones)})" if bones else "")


HEADLINES = {
    "01_ingest": _ingest,
    "02_decimate": _decimate,
    "03_repair": _repair,
    "04_layers": _layers,
    "05_inertia": _inertia,
    "06_model": _model,
    "07_check": _check,
    "08_export": _export,
    "uq": _uq,
    "sample-ct": _sample_ct,
}


def line(stage, specimen, folder, document, extra=None):
    """The one line of a stage that succeeded: ``NN stage [specimen]: folder/ (headline)``.

    Parameters
    ----------
    stage : str
        A key of :data:`HEADLINES` (``"01_ingest"`` ... ``"08_export"``, ``"uq"``, ``"sample-ct"``).
    specimen : str or None
        The specimen's name (None in file mode).
    folder : path
        What the stage wrote: its folder, or one file (stage 07's report.md, file mode's model.json).
    document : dict
        What the stage returned.
    extra : dict, optional
        Numbers read beside it (``lever_ratio``, ``identified`` for stage 06).
    """
    where = files.display_path(folder) + ("" if Path(folder).suffix else "/")
    head = _label(stage) + (f" {specimen}" if specimen else "")
    return f"{head}: {where} ({HEADLINES[stage](document, extra or {})})"


def _ingest_details(document):
    return [
        f"{bone}: {b['faces']:,} faces, {b['vertices']:,} vertices, {b['boundary_loops']} open boundary loop(s), "
        f"signed volume {b['signed_volume_mm3']:.4g} mm^3, {'closed' if b['closed'] else 'NOT closed'}"
        for bone, b in document["bones"].items()
    ]


def _decimate_details(document):
    return [
        f"{bone}: {b['faces_in']:,} -> {b['faces_out']:,} faces (target {b['target_faces']:,}); volume "
        f"{b['before']['volume_mm3']:.4g} -> {b['after']['volume_mm3']:.4g} mm^3"
        for bone, b in document["bones"].items()
    ]


def _repair_details(document):
    return [
        f"{bone}: {len(b['holes_filled'])} hole(s) filled, {len(b['fragments_removed'])} fragment(s) removed, "
        f"{b['faces_in']:,} -> {b['faces_out']:,} faces, volume {b['after']['volume_mm3']:.4g} mm^3"
        for bone, b in document["bones"].items()
    ]


def _layers_details(document):
    lines = []
    for bone, b in document["bones"].items():
        parts = ", ".join(
            f"{part} {b[part]['mass_mg']:.4g} mg" for part in ("cortical", "trabecular", "combined") if b.get(part)
        )
        lines.append(f"{bone}: cortical thickness {b['thickness_mm']:.4g} mm; {parts}")
    return lines


def _inertia_details(document):
    lines = [f"bone {name}: {float(r['mass_mg']):.4g} mg" for name, r in document["bones"].items()]
    for name, body in document["bodies"].items():
        centre = ", ".join(f"{c:.3f}" for c in body["center_of_mass_mm"])
        lines.append(f"body {name}: {float(body['mass_mg']):.4g} mg, centre of mass ({centre}) mm in the model frame")
    return lines


def _model_details(document):
    from ..dynamics.modes import undamped_modes  # lazy: pipeline.dynamics.modes (docs/design.md, Import costs)

    frequencies = undamped_modes(np.asarray(document["M"], dtype=float), np.asarray(document["K"], dtype=float))[
        "frequencies_hz"
    ]
    excitation = document["excitation"]
    return [
        "undamped frequencies: " + ", ".join(f"{f:.1f}" for f in frequencies) + " Hz",
        f"excitation {excitation['amplitude_N']:.4g} N at {excitation['frequency_Hz']:g} Hz "
        f"({excitation.get('amplitude_source', '')})",
    ]


def _check_details(document):
    lines = [
        "first three undamped frequencies: "
        + ", ".join(f"{f:.1f}" for f in document["first_three_frequencies_hz"])
        + f" Hz; lever ratio {document['lever_ratio']:.4g}; mode 1: {document['mode_1']}"
    ]
    lines += [
        f"assumption {a['name']}: {a['value']} {a['unit'] if a['unit'] != '1' else ''}".rstrip()
        for a in document.get("assumptions", [])
    ]
    return lines


def _uq_details(document):
    if "skipped" in document:
        return []
    from ..inference import uncertainty  # lazy: pipeline.inference.uncertainty (docs/design.md, Import costs)

    lines = [
        f"{name}: {document['quantiles'][name]['50']:.4g} "
        f"(95 %: {uncertainty.interval_text(document['quantiles'][name], 4)})"
        for name in ("f1_hz", "f2_hz", "f3_hz", "lever_ratio")
    ]
    top = uncertainty.ranked(document["sobol"]["f1_hz"])
    lines.append("f1 most influential: " + "; ".join(f"{n} (S1 {e['S1']:.2f}, ST {e['ST']:.2f})" for n, e in top))
    return lines


DETAILS = {
    "01_ingest": _ingest_details,
    "02_decimate": _decimate_details,
    "03_repair": _repair_details,
    "04_layers": _layers_details,
    "05_inertia": _inertia_details,
    "06_model": _model_details,
    "07_check": _check_details,
    "uq": _uq_details,
}


def details(stage, document, written=()):
    """The lines ``--verbose`` adds for a stage: per bone or body, then the files written (``written``)."""
    lines = DETAILS[stage](document) if stage in DETAILS else []
    if written:
        lines.append(f"wrote {len(written)} file(s): " + ", ".join(written))
    return lines
