"""Force-element parameters and the excitation: seed Tables 4.5-4.7 and eq. 4.5.

Parameter sets a specimen can choose (``[model] parameters`` in specimen.toml):

``table-4.6``
    The seed's guinea-pig set, Table 4.6 exactly as printed
    (``seed_tables/table_4_6.toml``, with its OCR notes).
``human-x6``
    Table 4.6 times the seed's factor 6: the seed scaled human values down by
    eq. 4.5, so multiplying back gives the human set it started from (most
    entries times 6 are round numbers: 70, 40, 6500, 1300, 800, 4000, 2000 N/m).

Eq. 4.5, c1 / c2 = (w1^2 / w2^2) (m1 / m2), with Table 4.5's first
eigenfrequencies and moments of inertia (:func:`scale_factor`): the sums of
the four inertias give 5.84 for human over guinea pig; the seed rounds to 6.

Excitation (seed eq. 4.6, Table 4.7): a force a sin(2 pi f t) at the umbo KH7
along +y. Its amplitude is Table 4.7's, or the peak sqrt(2) p_rms A from a
sound pressure level and an effective tympanic-membrane area
(:func:`force_from_spl`); its rules are :mod:`pipeline.dynamics.excitation`'s.
"""

from __future__ import annotations

import numpy as np

from ..anatomy import earside
from ..core import seed, units
from ..core.specimen import range_violation

#: Parameter sets and the factor applied to Table 4.6.
PARAMETER_SETS = {"table-4.6": 1.0, "human-x6": 6.0}

#: Reference sound pressure of dB SPL, Pa.
P_REF_PA = 20e-6

COMPONENTS = ("X", "Y", "Z", "AL", "BE", "GA")
MATRIX_COMPONENTS = ("X", "Y", "Z", "a", "b", "g")


def table_4_6_elements(readings: dict[str, str] | None = None) -> list[dict]:
    """The eight force elements of Table 4.6, as printed or with the named readings.

    Parameters
    ----------
    readings : dict, optional
        ``annular_KRYg`` and ``tm_KTab`` options (:data:`pipeline.core.seed.READINGS`);
        default: both as printed.

    Returns
    -------
    list of dict
        ``name``, ``marker``, ``body_a``, ``body_b``, ``stiffness`` (6 values
        or 6x6), ``damping`` (6 values), ``components`` (the seed's names of
        the stiffness entries, for traceability).
    """
    readings = readings or {}
    table = seed.table_4_6(
        annular_KRYg=readings.get("annular_KRYg", "as-printed"), tm_KTab=readings.get("tm_KTab", "as-printed")
    )
    return [_element(name, entry) for name, entry in table["elements"].items()]


def _element(name: str, entry: dict):
    element = {"name": name, "marker": entry["marker"], "body_a": entry["between"][0], "body_b": entry["between"][1]}
    if "stiffness" in entry:
        element["stiffness"] = list(entry["stiffness"].values())
        element["components"] = list(entry["stiffness"])
    elif "stiffness_upper" in entry:
        element["stiffness"] = _symmetric_from_upper(entry["stiffness_upper"]).tolist()
        element["components"] = list(entry["stiffness_upper"])
    else:
        element["stiffness"] = _embed_y_alpha_gamma(entry["stiffness_block"]).tolist()
        element["components"] = list(entry["stiffness_block"])
    element["damping"] = list(entry["damping"].values()) if "damping" in entry else [0.0] * 6
    return element


def _symmetric_from_upper(upper: dict[str, float]):
    values = list(upper.values())
    matrix = np.zeros((6, 6))
    rows, cols = np.triu_indices(6)
    matrix[rows, cols] = values
    matrix[cols, rows] = values
    return matrix


def _embed_y_alpha_gamma(block: dict[str, float]):
    """The annular ligament's 3x3 over (y, alpha, gamma) inside a 6x6 (x, y, z, alpha, beta, gamma)."""
    values = np.array(list(block.values()), dtype=float).reshape(3, 3)
    matrix = np.zeros((6, 6))
    index = [1, 3, 5]
    matrix[np.ix_(index, index)] = values
    return matrix


def element_set(name: str, readings: dict[str, str] | None = None, mirror: bool = False) -> list[dict]:
    """The force elements of a parameter set (see the module docstring).

    Parameters
    ----------
    name : str
        A key of :data:`PARAMETER_SETS`.
    readings : dict, optional
        Readings of the damaged Table 4.6 entries (see :func:`table_4_6_elements`).
    mirror : bool
        Carry the matrices to the other ear (:func:`pipeline.anatomy.earside.mirror_element_matrix`):
        True when the specimen is not the ear the set was measured on.
    """
    if name not in PARAMETER_SETS:
        raise ValueError(f"unknown parameter set {name!r}; known: {', '.join(PARAMETER_SETS)}")
    factor = PARAMETER_SETS[name]
    elements = []
    for element in table_4_6_elements(readings):
        scaled = dict(element)
        for part in ("stiffness", "damping"):
            matrix = factor * np.asarray(element[part], dtype=float)
            scaled[part] = (earside.mirror_element_matrix(matrix) if mirror else matrix).tolist()
        scaled["source"] = (
            "seed Table 4.6"
            + ("" if factor == 1 else f" times {factor:g} (human set)")
            + (", mirrored to the other ear" if mirror else "")
        )
        elements.append(scaled)
    return elements


def cochlear_element(resistance_pa_s_per_m3: float, footplate_area_mm2: float, marker: str = "KAR") -> dict:
    """The cochlear load: a dashpot on the stapes' piston at the footplate centre.

    The cochlea's input impedance at the footplate is, from 0.5 to 5 kHz in
    the human ear, a resistance R (acoustic, Pa*s/m^3). A footplate of area
    A moving at v drives the volume velocity A v against the pressure R A v,
    a force R A^2 v: a dashpot ``c = R A^2`` (N*s/m) along y, the piston
    direction, between ground and the stapes. Rocking moves no net volume and
    is not loaded.

    Returns
    -------
    dict
        A force element of the model input (name ``cochlea``), with
        ``source`` naming the two numbers.
    """
    area_m2 = units.mm2_to_m2(float(footplate_area_mm2))
    dashpot = float(resistance_pa_s_per_m3) * area_m2**2
    return {
        "name": "cochlea",
        "marker": marker,
        "body_a": "ground",
        "body_b": "stapes",
        "stiffness": [0.0] * 6,
        "damping": [0.0, dashpot, 0.0, 0.0, 0.0, 0.0],
        "source": f"cochlear input resistance {resistance_pa_s_per_m3:.4g} Pa*s/m^3 on a footplate of "
        f"{footplate_area_mm2:g} mm^2: c = R A^2 = {dashpot:.4g} N*s/m",
    }


def scale_factor(from_species: str = "human", to_species: str = "guinea-pig") -> dict:
    """Eq. 4.5 with Table 4.5: the stiffness ratio c_from / c_to.

    Returns
    -------
    dict
        ``factor`` (from the sums of the four inertias), ``per_element``
        (the same ratio from each inertia alone), ``frequency_ratio_squared``,
        ``inertia_ratio``, ``seed_rounds_to`` (6 for human over guinea pig).
    """
    table = seed.load_table("table_4_5")
    for species in (from_species, to_species):
        if species not in ("human", "guinea-pig"):
            raise ValueError(f"unknown species {species!r}; Table 4.5 has human and guinea-pig")
    a, b = table[from_species], table[to_species]
    frequency_ratio_squared = (a["first_frequency_Hz"] / b["first_frequency_Hz"]) ** 2
    inertia_a, inertia_b = a["inertia_kg_m2"], b["inertia_kg_m2"]
    inertia_ratio = sum(inertia_a.values()) / sum(inertia_b.values())
    per_element = {k: frequency_ratio_squared * inertia_a[k] / inertia_b[k] for k in table["columns"]}
    factor = frequency_ratio_squared * inertia_ratio
    return {
        "from": from_species,
        "to": to_species,
        "factor": factor,
        "frequency_ratio_squared": frequency_ratio_squared,
        "inertia_ratio": inertia_ratio,
        "per_element": per_element,
        "seed_rounds_to": 6.0
        if (from_species, to_species) == ("human", "guinea-pig")
        else (1 / 6.0 if (from_species, to_species) == ("guinea-pig", "human") else 1.0),
        "equation": "c_from / c_to = (w_from^2 / w_to^2) (I_from / I_to), seed eq. 4.5 with Table 4.5",
    }


def pressure_rms_pa(spl_db: float) -> float:
    """The rms sound pressure (Pa) of a level in dB SPL: 20 uPa x 10^(L/20) (dB SPL is defined on the rms)."""
    return P_REF_PA * 10 ** (spl_db / 20)


def force_from_spl(spl_db: float, tm_area_mm2: float) -> float:
    """Peak force (N) of a sine at a sound pressure level (dB re 20 uPa, rms) on an area (mm^2).

    dB SPL gives the rms pressure; the sine ``F sin(2 pi f t)`` that drives the
    model has the peak ``F = sqrt(2) p_rms A``: 94 dB SPL is 1.002 Pa rms,
    1.418 Pa peak, and on 23.9 mm^2 a peak force of 3.39e-5 N (2.40e-5 N rms).
    This is the one place a pressure level becomes a force.
    """
    for key, value in (("model.spl_db", spl_db), ("model.tm_area_mm2", tm_area_mm2)):
        violation = range_violation(key, value)  # the ranges of specimen.toml and the command line
        if violation is not None:
            raise ValueError(f"{key.partition('.')[2]} {violation}, got {value}")
    return units.mm2_to_m2(np.sqrt(2.0) * pressure_rms_pa(spl_db) * tm_area_mm2)


def spl_from_force(force_N: float, tm_area_mm2: float) -> float:
    """Sound pressure level (dB SPL, rms) whose sine has the peak force ``force_N`` on ``tm_area_mm2``."""
    return 20 * np.log10(force_N / np.sqrt(2.0) / units.mm2_to_m2(tm_area_mm2) / P_REF_PA)
