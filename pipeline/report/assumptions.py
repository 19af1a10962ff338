"""The assumptions that drive a check report's numbers, each with its source: the report's first table.

:func:`assumptions` reads only what stage 07 already has: the model input of
stage 06 (``model_input.json``: parameter set, ear, acoustics, excitation,
cochlear load, readings, provenance), its ``readings.json`` and the layer
settings stage 04 ran with (its manifest's ``parameters``; None for a
specimen whose bodies come from the seed's Table 4.3). It says what the code
does, not what it should do: the excitation's pressure is the level's
p_ref 10^(L/20) used as the amplitude of a sine (see :func:`excitation_rows`).

Each row is ``{"name", "value", "unit", "source"}``; ``report.json`` keeps the
list under ``assumptions`` and ``report.md`` shows it right after its headline
(:func:`markdown_lines`).
"""

import math

from ..core import seed, species
from ..dynamics import excitation as excitations
from ..dynamics import parameters

#: The layer settings' names in stage 04's manifest and the row each gives: (key, row name, unit).
LAYER_ROWS = (
    ("cortical_density_mg_mm3", "cortical bone density", "mg/mm^3"),
    ("trabecular_density_mg_mm3", "trabecular bone density", "mg/mm^3"),
    ("thickness_fraction", "cortical thickness fraction f (t = f cbrt V)", "1"),
)


def _row(name, value, unit, source):
    return {"name": name, "value": value, "unit": unit, "source": source}


def parameter_rows(model_input):
    """The parameter set, the factor on Table 4.6 with its derivation (eq. 4.5), and the ear it is used for."""
    name = model_input["provenance"]["parameters"]
    factor = parameters.PARAMETER_SETS.get(name)
    if factor is None:
        return [_row("parameter set", name, "", "given in the model input")]
    if factor == 1:
        source = (
            "seed Table 4.6 as printed: the guinea pig's ligaments, joints and membrane (seed_tables/table_4_6.toml)"
        )
        factor_source = "Table 4.6 as printed"
    else:
        scale = parameters.scale_factor("human", "guinea-pig")
        source = (
            f"seed Table 4.6 (guinea pig) times {factor:g}: guinea-pig measurements scaled to a human ear, "
            "not human measurements"
        )
        factor_source = (
            f"seed eq. 4.5, c_h / c_gp = (w_h / w_gp)^2 (I_h / I_gp), with Table 4.5 gives "
            f"{scale['factor']:.3g}; the seed rounds it to {scale['seed_rounds_to']:g}; applied to "
            "stiffness and damping alike (pipeline/dynamics/parameters.py)"
        )
    ear = model_input["ear"]
    return [
        _row("parameter set", name, "", source),
        _row("factor on Table 4.6", float(factor), "1", factor_source),
        _row(
            "ear",
            ear["side"],
            "",
            f"{ear['how']}; the parameter set describes a {ear['parameters_ear']} ear ([model] parameters_ear), so "
            + ("its matrices are mirrored" if ear["parameters_mirrored"] else "its matrices are used as given"),
        ),
    ]


def body_rows(model_input, layer_settings):
    """Where the masses come from; with meshes, the two densities and the cortical thickness of stage 04."""
    rows = [_row("bodies", model_input["provenance"]["bodies"], "", "[model] bodies in specimen.toml")]
    if layer_settings is None:
        return rows
    simulation_c = seed.load_table("table_4_2")["simulations"]["c"]
    for key, name, unit in LAYER_ROWS:
        value = float(layer_settings[key])
        seed_value = float(simulation_c[key])
        source = (
            "seed Table 4.2, simulation c (the default of [layers])"
            if value == seed_value
            else f"specimen.toml [layers] {key} (seed Table 4.2 simulation c: {seed_value:g})"
        )
        rows.append(_row(name, value, unit, source + "; stage 04 ran with it"))
    return rows


def _constant_source(acoustics, specimen_species, key, species_key=None):
    """The acoustics source of ``key``, with the species table's derivation and note where it came from there."""
    source = acoustics["sources"].get(key) or "none"
    record = species.constant_record(specimen_species, species_key or key)
    if record is not None and source.startswith("species table"):
        if record.get("derivation"):
            source += f"; {record['derivation']}"
        if record.get("note"):
            source += f" ({record['note']})"
    return source


def area_rows(model_input):
    """The effective tympanic-membrane area, the footplate area and the cochlear load."""
    acoustics = model_input["acoustics"]
    specimen_species = model_input["provenance"]["species"]
    rows = [
        _row(
            "effective tympanic-membrane area",
            float(acoustics["tm_area_effective_mm2"]),
            "mm^2",
            "force on the umbo = pressure x this area (a piston eardrum), and every per-pascal response divides "
            "by it; " + _constant_source(acoustics, specimen_species, "tm_area_effective_mm2"),
        )
    ]
    footplate = acoustics.get("footplate_area_mm2")
    measured = acoustics.get("footplate_area_measured_mm2")
    source = (
        "none for this species"
        if footplate is None
        else _constant_source(acoustics, specimen_species, "footplate_area_mm2")
    )
    if measured is not None:
        source += f"; the specimen's own flat footplate face measures {measured:.3g} mm^2 (stage 05; not used)"
    rows.append(_row("footplate area", None if footplate is None else float(footplate), "mm^2", source))
    load = model_input["cochlear_load"]
    resistance = acoustics.get("cochlear_resistance_pa_s_per_m3")
    rows.append(
        _row(
            "cochlear input resistance",
            float(resistance) if load["included"] else None,
            "Pa*s/m^3",
            (load["how"] + "; " + _constant_source(acoustics, specimen_species, "cochlear_resistance_pa_s_per_m3"))
            if load["included"]
            else "not applied: " + load["why_not"],
        )
    )
    return rows


def _direction_text(direction):
    """``[0, 1, 0]`` -> ``"+y"``; any other direction as its components."""
    for k, axis in enumerate("xyz"):
        for sign in (1.0, -1.0):
            if [float(c) for c in direction] == [sign if j == k else 0.0 for j in range(3)]:
                return ("+" if sign > 0 else "-") + axis
    return "(" + ", ".join(f"{float(c):g}" for c in direction) + ")"


def excitation_rows(model_input):
    """The excitation as the code makes it: level, the pressure it takes, the force, the frequency.

    With ``excitation = "spl"`` a level L in dB SPL is the rms pressure p_rms =
    p_ref 10^(L/20) (p_ref = 20 uPa); the umbo is driven by F(t) = F sin(2 pi
    f t) with the peak F = sqrt(2) p_rms A_eff, whose rms is p_rms A_eff
    (:func:`pipeline.dynamics.parameters.force_from_spl`). Both pressures are
    shown. The frequency responses are per pascal, a ratio, the same for peak
    or rms.
    """
    excitation = excitations.normalized(model_input["excitation"])
    acoustics = model_input["acoustics"]
    amplitude_n, frequency_hz = excitation["amplitude_N"], excitation["frequency_Hz"]
    where = f"at {excitation['marker']} ({excitation['body']}) along {_direction_text(excitation['direction'])}"
    rows = []
    level = acoustics.get("spl_db")
    if level is not None:
        rms_pa = parameters.pressure_rms_pa(level)
        rows.append(
            _row(
                "sound pressure level",
                float(level),
                "dB SPL (re 20 uPa)",
                _constant_source(acoustics, model_input["provenance"]["species"], "spl_db", "default_spl_db"),
            )
        )
        rows.append(_row("pressure (rms)", rms_pa, "Pa", "p_rms = 20 uPa x 10^(L/20): dB SPL is defined on the rms"))
        rows.append(
            _row(
                "pressure amplitude (peak)",
                math.sqrt(2.0) * rms_pa,
                "Pa",
                "sqrt(2) p_rms, the peak of p sin(2 pi f t) (pipeline.dynamics.parameters.force_from_spl)",
            )
        )
    rows.append(
        _row(
            "excitation force amplitude (peak)",
            amplitude_n,
            "N",
            f"F(t) = F sin(2 pi f t) {where}; {excitation.get('amplitude_source', '')}",
        )
    )
    rows.append(_row("excitation frequency", frequency_hz, "Hz", "seed Table 4.7 (the time response)"))
    rows.append(
        _row(
            "frequency responses",
            "per pascal of pressure amplitude",
            "",
            "force 1 Pa x the effective tympanic-membrane area at the umbo; a ratio, the same for peak or rms",
        )
    )
    return rows


def reading_rows(readings):
    """Each reading of a damaged seed entry that this specimen's model uses, with its value and why."""
    defaults = seed.default_readings()
    rows = []
    for key, reading in seed.READINGS.items():
        entry = readings.get(key)
        if entry is None or not entry.get("applies"):
            continue
        used = entry["used"]
        value = entry.get("value_used")
        unit = reading.entry.rsplit("(", 1)[1].rstrip(")") if reading.entry.endswith(")") else ""
        printed = entry.get("value_as_printed")
        rows.append(
            _row(
                f"reading: {reading.entry.rsplit(' (', 1)[0]}",
                used if value is None else value,
                unit,
                f"'{used}'"
                + ("" if printed is None or value == printed else f" (printed {printed:g})")
                + (
                    " (the default reading, pipeline/core/seed.py; readings.json)"
                    if used == defaults[key]
                    else " (specimen.toml [readings]; readings.json)"
                ),
            )
        )
    return rows


def assumptions(model_input, readings, layer_settings=None):
    """The assumptions of a check report, each with its source.

    Parameters
    ----------
    model_input : dict
        Stage 06's ``model_input.json``.
    readings : dict
        Stage 06's ``readings.json`` (reading key -> ``used``, ``applies``,
        ``value_used``, ``value_as_printed``, ...).
    layer_settings : dict or None
        ``cortical_density_mg_mm3``, ``trabecular_density_mg_mm3`` (mg/mm^3) and
        ``thickness_fraction`` stage 04 ran with; None without meshes.

    Returns
    -------
    list of dict
        ``name``, ``value`` (float, str or None), ``unit`` (str; "" for a
        name, "1" for a number without unit), ``source``.
    """
    return (
        parameter_rows(model_input)
        + body_rows(model_input, layer_settings)
        + area_rows(model_input)
        + excitation_rows(model_input)
        + reading_rows(readings)
    )


def _value_text(value):
    if value is None:
        return "none"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def markdown_lines(rows):
    """The assumptions as a markdown section (heading, one sentence, the table)."""
    lines = [
        "## Assumptions behind these numbers",
        "",
        "What the model was built from; change one and every number below changes with it.",
        "",
        "| assumption | value | unit | source |",
        "|---|---|---|---|",
    ]
    for row in rows:
        cells = (row["name"], _value_text(row["value"]), "" if row["unit"] == "1" else row["unit"], row["source"])
        lines.append("| " + " | ".join(str(c).replace("|", "/") for c in cells) + " |")
    return lines + [""]
