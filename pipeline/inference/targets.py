"""Measured targets of a parameter identification: the CSV file, and the model's side of each.

A targets file is CSV with the header

    quantity,frequency_hz,value,phase_deg,sd,unit,source

and optionally a last column ``phase_sd_deg``. One row per measured value:

``quantity``
    one of :data:`QUANTITIES`;
``frequency_hz``
    Hz for a response, blank for a scalar (``first_resonance_hz``,
    ``isolated_stapes_stiffness_n_per_m``);
``value``
    the magnitude, SI, in ``unit`` (which must be the quantity's, e.g.
    ``m/s/Pa``; a few spellings are accepted, :data:`UNIT_SPELLINGS`);
``phase_deg``
    optional (blank: the magnitude only), the phase against the pressure or
    force, ``x(t) = |X| sin(w t + phase)`` for the drive ``sin(w t)``;
``sd``
    the standard deviation, in the unit of ``value``, > 0;
``source``
    a citation (quote a field containing commas);
``phase_sd_deg``
    the phase's standard deviation; blank with a phase given: the
    magnitude's relative spread taken as the phase's in radians,
    ``degrees(sd / value)`` (a complex value with a circular spread of
    relative radius sd/value scatters as much in ln|H| as in arg H).

Lines that begin with ``#`` are comments (the shipped files say there how
each value was read). A bad row (unknown quantity, a unit that does not
match, an sd that is not positive, a number that is not finite, a frequency
where none belongs or missing where one does) is refused with its line
number.

What the model computes for each quantity (:func:`model_values`), the way
the measurement defines it:

* ``umbo_*`` the umbo KH7 and ``footplate_*`` the footplate centre KAR,
  each along the model's y (the piston direction, medial), as
  :data:`pipeline.dynamics.response.DEFAULT_OUTPUTS`; ``*_per_n`` per newton of the
  umbo force, ``*_per_pa`` per pascal on the species' effective
  tympanic-membrane area (force ``p A_eff``);
* ``footplate_to_umbo_velocity`` the ratio of the two velocities (complex);
* ``first_resonance_hz`` the lowest frequency where the phase of the umbo's
  velocity per force falls through 0, as a tympanometer sees the ear's
  resonance (:func:`pipeline.dynamics.response.admittance_zero_crossing_hz`);
* ``isolated_stapes_stiffness_n_per_m`` the static stiffness of the stapes
  with the incudo-stapedial joint removed, loaded at its head
  (:func:`pipeline.dynamics.stability.isolated_stapes_stiffness`).
"""

import csv
import io
import math

import numpy as np

from ..dynamics import assembly, stability
from ..dynamics.response import (
    admittance_zero_crossing_hz,
    force_amplitude,
    harmonic_response,
    output_rows,
    phase_difference_deg,
    unwrapped_phase_deg,
)
from ..core import files, units
from ..core.errors import UserError

#: Quantity -> (unit, kind). Kind ``frf``: (output, response, per); ``scalar``: None.
QUANTITIES = {
    "umbo_displacement_per_n": ("m/N", ("umbo", "displacement", "N")),
    "umbo_velocity_per_n": ("m/s/N", ("umbo", "velocity", "N")),
    "footplate_velocity_per_n": ("m/s/N", ("footplate", "velocity", "N")),
    "umbo_velocity_per_pa": ("m/s/Pa", ("umbo", "velocity", "Pa")),
    "footplate_velocity_per_pa": ("m/s/Pa", ("footplate", "velocity", "Pa")),
    # The footplate's volume velocity: its velocity times the model's one footplate area (acoustics
    # footplate_area_mm2, the same the cochlear load uses), so that a volume measurement never carries an
    # area of its own.
    "footplate_volume_velocity_per_pa": ("m^3/s/Pa", ("footplate", "volume_velocity", "Pa")),
    "footplate_to_umbo_velocity": ("1", ("ratio", "velocity", None)),
    "first_resonance_hz": ("Hz", None),
    "isolated_stapes_stiffness_n_per_m": ("N/m", None),
}

#: Accepted spellings of each unit (spaces ignored).
UNIT_SPELLINGS = {
    "m/N": ("m/N",),
    "m/s/N": ("m/s/N", "m/(s*N)", "m/(N*s)", "ms^-1N^-1"),
    "m/s/Pa": ("m/s/Pa", "m/(s*Pa)", "m/(Pa*s)", "ms^-1Pa^-1"),
    "m^3/s/Pa": ("m^3/s/Pa", "m^3/(s*Pa)", "m3/s/Pa"),
    "1": ("1", "", "ratio", "(m/s)/(m/s)"),
    "Hz": ("Hz",),
    "N/m": ("N/m",),
}

COLUMNS = ("quantity", "frequency_hz", "value", "phase_deg", "sd", "unit", "source")
OPTIONAL_COLUMNS = ("phase_sd_deg", "sd_kind")

#: What a target's sd is: the paper's own SD ("measured", the default) or a spread the project
#: derived from the paper's words ("derived"; the derivation is in the targets file's comments).
SD_KINDS = ("measured", "derived")

#: Band and resolution where the first resonance is looked for (Hz, log-spaced points).
RESONANCE_BAND_HZ = (100.0, 10000.0)
RESONANCE_POINTS = 801


#: Bounds of a target file (docs/errors.md, Limits): magnitudes a measurement of an ear can have, a spread between a
#: millionth and a thousand times the value, frequencies up to 1 MHz, and 10,000 rows. Past them float
#: arithmetic breaks (issue 21: a value of 1e200 with an sd of 1e-200 divided by zero).
VALUE_RANGE = (1e-30, 1e30)
RELATIVE_SD_RANGE = (1e-6, 1e3)
FREQUENCY_MAX_HZ = 1e6
ROWS_MAX = 10_000


def _number(text, what, path, line, required=True, positive=False):
    text = (text or "").strip()
    if not text:
        if required:
            raise UserError(path, f"line {line}: {what} is missing")
        return None
    try:
        value = float(text)
    except ValueError:
        raise UserError(path, f"line {line}: {what} {text!r} is not a number") from None
    if "_" in text or not text.isascii() or not math.isfinite(value):
        raise UserError(path, f"line {line}: {what} {text!r} is not a finite number in ASCII digits")
    if positive and not value > 0:
        raise UserError(path, f"line {line}: {what} must be positive, got {text}")
    return value


def parse_targets(text, path=None):
    """Targets from the text of a CSV file.

    Returns
    -------
    list of dict
        ``quantity``, ``frequency_hz`` (float or None), ``value``,
        ``phase_deg`` (or None), ``sd``, ``phase_sd_deg`` (or None, the
        default rule applied by :func:`phase_sd_deg`), ``unit`` (canonical),
        ``source``, ``line``, ``sd_kind`` (:data:`SD_KINDS`).
    """
    lines = [
        (number, line)
        for number, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not lines:
        raise UserError(path, "no targets: the file has no header and no rows")
    columns = _header_columns(*lines[0], path)
    targets, seen = [], {}
    for number, line in lines[1:]:
        row = _target_row(line, number, columns, path)
        targets.append(row)
        if len(targets) > ROWS_MAX:
            raise UserError(path, f"line {number}: more than {ROWS_MAX} targets (docs/errors.md, Limits)")
        value, sd = row["value"], row["sd"]
        key = (row["quantity"], row["frequency_hz"], row["phase_deg"] is not None)
        previous = seen.get(key)
        if previous is not None and (value, sd, row["source"]) == previous[1:]:
            # The same measurement twice would count twice and narrow every interval (issue 21).
            raise UserError(path, f"line {number}: repeats line {previous[0]} (one measurement, one row)")
        seen.setdefault(key, (number, value, sd, row["source"]))
    if not targets:
        raise UserError(path, "no targets: the file has a header but no rows")
    return targets


def _header_columns(header_line, header, path):
    """The header's column names, checked: :data:`COLUMNS`, then any of :data:`OPTIONAL_COLUMNS`, none twice."""
    columns = [c.strip() for c in next(csv.reader([header]))]
    if (
        tuple(columns[: len(COLUMNS)]) != COLUMNS
        or not set(columns[len(COLUMNS) :]) <= set(OPTIONAL_COLUMNS)
        or len(set(columns)) != len(columns)
    ):
        raise UserError(
            path,
            f"line {header_line}: the header must be {','.join(COLUMNS)}[,phase_sd_deg][,sd_kind], "
            f"got {header.strip()!r}",
        )
    return columns


def _target_row(line, number, columns, path):
    """One row (``line``, file line ``number``) as a target, checked."""
    fields = next(csv.reader(io.StringIO(line)))
    if len(fields) > len(columns) or len(fields) < len(COLUMNS):
        raise UserError(path, f"line {number}: {len(fields)} fields, the header has {len(columns)}")
    row = dict(zip(columns, [f.strip() for f in fields]))
    quantity = row["quantity"]
    if quantity not in QUANTITIES:
        raise UserError(path, f"line {number}: unknown quantity {quantity!r} (known: {', '.join(QUANTITIES)})")
    unit, kind = QUANTITIES[quantity]
    given_unit = row["unit"].replace(" ", "")
    if given_unit not in UNIT_SPELLINGS[unit]:
        raise UserError(path, f"line {number}: unit {row['unit']!r} does not match {quantity} (in {unit})")
    frequency = _number(row["frequency_hz"], "frequency_hz", path, number, required=False, positive=True)
    if kind is None and frequency is not None:
        raise UserError(path, f"line {number}: {quantity} is a scalar: leave frequency_hz blank")
    if kind is not None and frequency is None:
        raise UserError(path, f"line {number}: {quantity} needs frequency_hz")
    value = _number(row["value"], "value", path, number, positive=True)
    sd = _number(row["sd"], "sd", path, number, positive=True)
    phase = _number(row["phase_deg"], "phase_deg", path, number, required=False)
    phase_sd = _number(row.get("phase_sd_deg", ""), "phase_sd_deg", path, number, required=False, positive=True)
    if phase is None and phase_sd is not None:
        raise UserError(path, f"line {number}: phase_sd_deg without phase_deg")
    if phase is not None and kind is None:
        raise UserError(path, f"line {number}: {quantity} is a scalar: it has no phase")
    if not row["source"]:
        raise UserError(path, f"line {number}: source is missing (cite where the value comes from)")
    if frequency is not None and frequency > FREQUENCY_MAX_HZ:
        raise UserError(path, f"line {number}: frequency_hz must be at most {FREQUENCY_MAX_HZ:g}, got {frequency:g}")
    if not VALUE_RANGE[0] <= value <= VALUE_RANGE[1]:
        raise UserError(
            path,
            f"line {number}: value must lie within {VALUE_RANGE[0]:g} to {VALUE_RANGE[1]:g} "
            f"(docs/errors.md, Limits), got {value:g}",
        )
    if not RELATIVE_SD_RANGE[0] <= sd / value <= RELATIVE_SD_RANGE[1]:
        raise UserError(
            path,
            f"line {number}: sd must lie within {RELATIVE_SD_RANGE[0]:g} to "
            f"{RELATIVE_SD_RANGE[1]:g} times the value (docs/errors.md, Limits), got {sd:g} for {value:g}",
        )
    sd_kind = (row.get("sd_kind") or "measured").strip()
    if sd_kind not in SD_KINDS:
        raise UserError(path, f"line {number}: sd_kind {sd_kind!r} is not one of {', '.join(SD_KINDS)}")
    return {
        "quantity": quantity,
        "frequency_hz": frequency,
        "value": value,
        "phase_deg": phase,
        "sd": sd,
        "phase_sd_deg": phase_sd,
        "unit": unit,
        "source": row["source"],
        "line": number,
        "sd_kind": sd_kind,
    }


def read_targets(path):
    """:func:`parse_targets` of a file (UTF-8), errors naming it."""
    data = files.read_input_bytes(path)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise UserError(path, "not UTF-8 text") from None
    return parse_targets(text, path)


def phase_sd_deg(target):
    """The phase's standard deviation of a target with a phase, deg (the default rule when not given)."""
    if target["phase_sd_deg"] is not None:
        return target["phase_sd_deg"]
    return math.degrees(target["sd"] / target["value"])


def label(target):
    """A short name of a target: quantity and frequency."""
    if target["frequency_hz"] is None:
        return target["quantity"]
    return f"{target['quantity']} at {target['frequency_hz']:g} Hz"


# --- the model's side ------------------------------------------------------------------


def needs_area(targets):
    """True when a target is per pascal (it needs the effective tympanic-membrane area)."""
    return any(QUANTITIES[t["quantity"]][1] and QUANTITIES[t["quantity"]][1][2] == "Pa" for t in targets)


def tm_area_m2(model_input):
    """The effective tympanic-membrane area of a model input, m^2 (per-pascal targets need it)."""
    area = (model_input.get("acoustics") or {}).get("tm_area_effective_mm2")
    if area is None:
        raise ValueError(
            "per-pascal targets need the effective tympanic-membrane area: the model input has "
            "no acoustics.tm_area_effective_mm2 (stage 06 writes it)"
        )
    return units.mm2_to_m2(float(area))


def footplate_area_m2(model_input):
    """The model's one footplate area (acoustics ``footplate_area_mm2``), m^2; a ValueError when it has none
    (like a missing output marker, :func:`pipeline.dynamics.response.output_rows`)."""
    area = model_input.get("acoustics", {}).get("footplate_area_mm2")
    if area is None:
        raise ValueError("a footplate volume-velocity target needs a footplate area: set [model] footplate_area_mm2")
    return units.mm2_to_m2(float(area))


def model_values(model_input, matrices, targets, area_m2=None):
    """The model's complex value of every target (a real number for scalars).

    Parameters
    ----------
    model_input : dict
        The model input (markers, bodies: the output rows).
    matrices : tuple
        ``(M, D, K, h)`` of the model (SI), e.g. from :func:`pipeline.dynamics.assembly.assemble`.
    targets : list of dict
        :func:`parse_targets`.
    area_m2 : float, optional
        Effective tympanic-membrane area, m^2 (required for per-pascal targets).

    Returns
    -------
    (n,) complex
        Complex response (``X = |X| exp(i phase)``) for frequency-response
        targets; the real value for scalars (a resonance outside
        :data:`RESONANCE_BAND_HZ` is given as the band's edge beyond which it
        lies).
    """
    M, D, K, h = matrices
    rows = output_rows(model_input)
    values = np.full(len(targets), np.nan, dtype=complex)
    frf = [k for k, t in enumerate(targets) if QUANTITIES[t["quantity"]][1] is not None]
    if frf:
        frequencies = np.array([targets[k]["frequency_hz"] for k in frf])
        q = harmonic_response(M, D, K, h / force_amplitude(h), frequencies)
        displacement = {name: q @ rows[name] for name in ("umbo", "footplate")}
        i_w = 2j * np.pi * frequencies
        for j, k in enumerate(frf):
            output, response, per = QUANTITIES[targets[k]["quantity"]][1]
            if output == "ratio":
                values[k] = displacement["footplate"][j] / displacement["umbo"][j]
                continue
            value = displacement[output][j] * (i_w[j] if response in ("velocity", "volume_velocity") else 1.0)
            if response == "volume_velocity":
                value = value * footplate_area_m2(model_input)
            values[k] = value * (area_m2 if per == "Pa" else 1.0)
    for k, target in enumerate(targets):
        if target["quantity"] == "first_resonance_hz":
            grid = np.geomspace(*RESONANCE_BAND_HZ, RESONANCE_POINTS)
            q = harmonic_response(M, D, K, h / force_amplitude(h), grid)
            admittance = 2j * np.pi * grid * (q @ rows["umbo"])
            phase = unwrapped_phase_deg(admittance)
            crossing = admittance_zero_crossing_hz(grid, phase)
            if crossing is None:
                # No crossing in the band: the resonance lies beyond the edge the phase points to.
                crossing = RESONANCE_BAND_HZ[0] if phase[0] <= 0 else RESONANCE_BAND_HZ[1]
            values[k] = crossing
        elif target["quantity"] == "isolated_stapes_stiffness_n_per_m":
            values[k] = stability.isolated_stapes_stiffness(model_input, "KAS")
    return values


def spread_label(target):
    """How a target's spread is printed: "SD" (the paper's) or "derived spread" (the project's, from the paper's words)."""
    return "derived spread" if target.get("sd_kind") == "derived" else "SD"


def linear_z(magnitude, target):
    """``(magnitude - measured) / SD``: the distance from a target in its SDs, the units of "measured +- SD"."""
    return float((magnitude - target["value"]) / target["sd"])


def residuals(values, targets):
    """Weighted residuals: ln-magnitude over the relative sd, phase over its sd; one or two per target.

    A target with ``phase_only`` (a held-out phase, :func:`split_hold_out`)
    contributes its phase alone.

    Returns
    -------
    r : (m,) float
    owners : (m,) list of (target index, "magnitude" | "phase")
    """
    r, owners = [], []
    for k, (value, target) in enumerate(zip(values, targets)):
        magnitude = abs(value)
        if target.get("phase_only"):
            pass
        elif not np.isfinite(magnitude) or magnitude <= 0:
            r.append(np.nan)
            owners.append((k, "magnitude"))
        else:
            r.append(math.log(magnitude / target["value"]) / (target["sd"] / target["value"]))
            owners.append((k, "magnitude"))
        if target["phase_deg"] is not None:
            difference = phase_difference_deg(math.degrees(np.angle(value)), target["phase_deg"])
            r.append(difference / phase_sd_deg(target))
            owners.append((k, "phase"))
    return np.array(r, dtype=float), owners


def matrices_of(model_input):
    """``(M, D, K, h)`` of a model input."""
    assembled = assembly.assemble(model_input)
    return assembled["M"], assembled["D"], assembled["K"], assembled["h"]


def split_hold_out(target_list, hold_out):
    """The targets to fit and those held out to predict.

    Parameters
    ----------
    target_list : list of dict
    hold_out : list of str
        Quantity names (every target of that quantity is held out), and/or
        ``"phase"``: every phase is held out, its magnitude fitted.

    Returns
    -------
    fit, held : list of dict
    """
    tokens = list(hold_out or [])
    for token in tokens:
        if token != "phase" and token not in QUANTITIES:
            raise ValueError(f"hold_out: unknown {token!r} (a quantity of the targets, or 'phase')")
    fit, held = [], []
    for target in target_list:
        if target["quantity"] in tokens:
            held.append(target)
        elif "phase" in tokens and target["phase_deg"] is not None:
            fit.append({**target, "phase_deg": None, "phase_sd_deg": None})
            held.append({**target, "phase_only": True})
        else:
            fit.append(target)
    return fit, held
