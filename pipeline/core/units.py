"""Units: the one place where numbers change units.

Geometry stages work in mm, mg, mg/mm^3 (= g/cm^3) and mg*mm^2; the model
and everything after it in SI (docs/design.md, "Units"). Mesh files come in the
units the segmentation tool wrote; :func:`mm_per_unit` names the factor, and
:func:`check_chain_units` tells, from the species' bone lengths, whether the
stated units fit (and which would).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError, warn
from . import species

if TYPE_CHECKING:
    import os

    import numpy.typing as npt

#: Millimetres per mesh unit, for the units a mesh file may be written in.
MM_PER_UNIT = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "um": 1.0e-3, "in": 25.4}

#: An ossicle (malleus, incus, stapes, or the MIC of a small mammal) measured
#: along its longest bounding-box side, mm (docs/design.md): outside it, a warning.
BONE_EXTENT_RANGE_MM = (0.5, 10.0)
#: Outside this wider band no ossicle of any species lies; a bone there is in
#: other units (every mix-up of mm, m, um and in is a factor of 25.4 or more),
#: and that is an error.
BONE_EXTENT_LIMITS_MM = (0.3, 30.0)

# SI conversions from geometry units, and back (for display in mm and mg).
M_PER_MM = 1.0e-3
MM_PER_M = 1.0e3
M2_PER_MM2 = 1.0e-6
KG_PER_MG = 1.0e-6
MG_PER_KG = 1.0e6
KG_M2_PER_MG_MM2 = KG_PER_MG * M_PER_MM**2
MG_MM2_PER_KG_M2 = 1.0e12
MS_PER_S = 1.0e3

#: Length units for display, with how many of each make a metre, from the largest unit.
UNITS_PER_M = (("m", 1.0), ("mm", 1.0e3), ("um", 1.0e6), ("nm", 1.0e9), ("pm", 1.0e12), ("fm", 1.0e15))


def mm_per_unit(units: str) -> float:
    """Factor that converts lengths in ``units`` to mm.

    Parameters
    ----------
    units : str
        One of ``mm``, ``m``, ``um`` (also ``µm``, ``micron``), ``in``.
    """
    key = str(units).strip().lower().replace("µ", "u")
    key = {
        "micron": "um",
        "microns": "um",
        "inch": "in",
        "inches": "in",
        "millimetre": "mm",
        "millimeter": "mm",
        "centimetre": "cm",
        "centimeter": "cm",
        "metre": "m",
        "meter": "m",
    }.get(key, key)
    if key not in MM_PER_UNIT:
        known = ", ".join(MM_PER_UNIT)
        raise ValueError(f"unknown units {units!r}; use one of {known}")
    return MM_PER_UNIT[key]


def normalize_units(units: str) -> str:
    """The canonical spelling (a key of :data:`MM_PER_UNIT`) of ``units``."""
    factor = mm_per_unit(units)
    return next(k for k, v in MM_PER_UNIT.items() if v == factor)


def likely_units(extent_in_file_units: float) -> str | None:
    """The unit in which a bone of this size is plausible, or None.

    Parameters
    ----------
    extent_in_file_units : float
        Longest bounding-box side, in the units the file was written in.
    """
    low, high = BONE_EXTENT_RANGE_MM
    centre = np.sqrt(low * high)
    best = None
    for name, factor in MM_PER_UNIT.items():
        extent_mm = extent_in_file_units * factor
        if low <= extent_mm <= high:
            score = abs(np.log(extent_mm / centre))
            if best is None or score < best[0]:
                best = (score, name)
    return None if best is None else best[1]


def check_bone_extent(extent_mm: float, units: str, path: os.PathLike | str) -> None:
    """Raise when a bone's size does not fit the stated units; warn when it is unusual (no species known).

    The generic test for a mesh whose bone or species has no reference
    length: an ossicle of any species is 0.5 to 10 mm long (a warning
    outside); outside 0.3 to 30 mm it is in other units (an error that names
    them).

    Parameters
    ----------
    extent_mm : float
        Length of the bone after conversion to mm.
    units : str
        The units the file was said to be in.
    path : str
        The file, for the message.
    """
    low, high = BONE_EXTENT_RANGE_MM
    if low <= extent_mm <= high:
        return
    in_file_units = extent_mm / mm_per_unit(units)
    guess = likely_units(in_file_units)
    hint = f"; it is probably in {guess}" if guess and guess != normalize_units(units) else ""
    text = (
        f"bone is {extent_mm:.4g} mm long in the stated units {units}, not the {low:g}-{high:g} mm of an ossicle{hint}"
    )
    limit_low, limit_high = BONE_EXTENT_LIMITS_MM
    if limit_low <= extent_mm <= limit_high:
        warn(text, path)
        return
    raise InputError(path, text, remedy="units")


#: A bone is plausible from 1/2 to 2 times its species' reference length: wide
#: enough for how segmentations differ (a malleus with or without its anterior
#: process, a stapes measured by its diagonal), narrow enough that every
#: mix-up of mm, cm, m, um and in (a factor of 10 or more) falls outside.
PLAUSIBLE_FACTOR = 2.0


def reference_length(bone: str, species_name: str | None) -> tuple[float, str] | None:
    """The species' reference length of a bone (mm) and its source, or None.

    From the ``bone_length_mm`` rows of the species table
    (:mod:`pipeline.core.species`); a fused ``mic`` takes the malleus's.
    """
    wanted = "malleus" if bone == "mic" else bone
    for row in species.validation_rows(species_name):
        if row["quantity"] == "bone_length_mm" and row.get("bone") == wanted:
            return float(row["mean"]), species.short_citation(row["source"])
    return None


def plausible_range_mm(bone: str, species_name: str | None) -> tuple[float, float, float, str] | None:
    """(low, high, reference, source) of a bone's plausible length for its species, or None."""
    reference = reference_length(bone, species_name)
    if reference is None:
        return None
    length, source = reference
    return length / PLAUSIBLE_FACTOR, length * PLAUSIBLE_FACTOR, length, source


def fitting_units(length_in_file_units: float, low_mm: float, high_mm: float) -> list[str]:
    """The units under which a length given in file units lies within [low_mm, high_mm]."""
    return [name for name, factor in MM_PER_UNIT.items() if low_mm <= length_in_file_units * factor <= high_mm]


def check_chain_units(
    lengths_in_file_units: dict[str, float],
    units: str,
    species_name: str | None,
    paths: dict[str, os.PathLike | str],
    generic_check: bool = True,
) -> None:
    """Refuse a chain whose bones do not fit the stated units, naming the unit that fits, or whose bones disagree.

    Parameters
    ----------
    lengths_in_file_units : dict
        Bone name -> its length (largest distance between two points) in the
        units the file was written in.
    units : str
        The stated units.
    species_name : str
    paths : dict
        Bone name -> its file, for the messages.
    generic_check : bool
        Apply :func:`check_bone_extent` to bones without a reference length.

    Raises
    ------
    InputError
        ``"malleus is 0.82 mm long; a human malleus is 4.03-16.1 mm (half to
        twice 8.05 mm, Godson et al.): probably cm"``, or, when no one unit
        fits every bone, the units each bone implies.
    """
    units = normalize_units(units)
    factor = MM_PER_UNIT[units]
    ranges, implied = {}, {}
    for bone, length in lengths_in_file_units.items():
        plausible = plausible_range_mm(bone, species_name)
        if plausible is None:
            if generic_check:
                check_bone_extent(length * factor, units, paths.get(bone))
            continue
        ranges[bone] = plausible
        implied[bone] = fitting_units(length, plausible[0], plausible[1])
    misfits = [bone for bone, fits in implied.items() if units not in fits]
    if not misfits:
        return
    common = set(MM_PER_UNIT)
    for fits in implied.values():
        common &= set(fits)
    hopeless = [name for name in misfits if not implied[name]]
    bone = hopeless[0] if hopeless else misfits[0]
    low, high, reference, source = ranges[bone]
    said = (
        f"{bone} is {lengths_in_file_units[bone] * factor:.4g} mm long in the stated units ({units}); a "
        f"{species_name} {bone} is {low:.3g}-{high:.3g} mm (half to twice {reference:g} mm, {source})"
    )
    if hopeless:
        raise InputError(paths.get(bone), f"{said}; no length unit fits it: is the species right?", remedy="size-check")
    if common:
        hint = min(common, key=lambda name: abs(np.log(lengths_in_file_units[bone] * MM_PER_UNIT[name] / reference)))
        raise InputError(paths.get(bone), f"{said}: probably {hint}", remedy="units")
    listing = ", ".join(f"{name} {'/'.join(fits)}" for name, fits in implied.items())
    raise InputError(
        paths.get(bone),
        f"{said}; the bones disagree in the units they imply ({listing}): they cannot all be in one unit",
    )


def _times(value: float | npt.ArrayLike, factor: float):
    """``value * factor``: a scalar keeps its type (float, numpy scalar), anything else becomes a float array."""
    if isinstance(value, (int, float, np.integer, np.floating)):
        return value * factor
    return np.asarray(value, dtype=float) * factor


def mg_to_kg(mass_mg: float | npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Mass in kg of a mass in mg."""
    return _times(mass_mg, KG_PER_MG)


def kg_to_mg(mass_kg: float | npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Mass in mg of a mass in kg."""
    return _times(mass_kg, MG_PER_KG)


def mm_to_m(length_mm: float | npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Length in m of a length in mm."""
    return _times(length_mm, M_PER_MM)


def m_to_mm(length_m: float | npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Length in mm of a length in m."""
    return _times(length_m, MM_PER_M)


def mm2_to_m2(area_mm2: float | npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Area in m^2 of an area in mm^2."""
    return _times(area_mm2, M2_PER_MM2)


def mg_mm2_to_kg_m2(inertia_mg_mm2: float | npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Moment of inertia in kg*m^2 of one in mg*mm^2."""
    return _times(inertia_mg_mm2, KG_M2_PER_MG_MM2)


def kg_m2_to_mg_mm2(inertia_kg_m2: float | npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Moment of inertia in mg*mm^2 of one in kg*m^2 (1e6 mg/kg times 1e6 mm^2/m^2)."""
    return _times(inertia_kg_m2, MG_MM2_PER_KG_M2)


def s_to_ms(time_s: float | npt.ArrayLike) -> float | npt.NDArray[np.float64]:
    """Time in ms of a time in s."""
    return _times(time_s, MS_PER_S)


def period_ms(frequency_hz: float) -> float:
    """Period in ms of a frequency in Hz (``1000 / f``)."""
    return MS_PER_S / frequency_hz
