"""The seed's tables as data (``pipeline/core/seed_tables/*.toml``), exactly as printed.

The thesis chapter's tables are kept verbatim in TOML files, with every OCR
repair noted in the file beside the value; corrected readings are computed
here, never written over the printed values (docs/design.md, Readings).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .rigidbody import inertia_from_second_moment

if TYPE_CHECKING:
    import numpy.typing as npt

TABLES = Path(__file__).with_name("seed_tables")

#: The eight landmarks of the force elements (seed Table 4.4; KH7, the umbo, of figure 4.9).
LANDMARK_LABELS = ("KH4", "KH5", "KH6", "KA1", "KAS", "KS2", "KAR", "KH7")

#: The readings of a Table 4.3 tensor (MIC or stapes): the printed matrix as the inertia tensor; as the
#: second-moment tensor J; as J with every entry one exponent digit less (J / 10, the seed's recurring damage).
TABLE_4_3_READINGS = ("as-printed", "second-moment", "second-moment-tenth")
#: The factor the ``second-moment-tenth`` reading applies to the printed matrix before reading it as J.
TENTH = 0.1
#: The readings (``[readings]`` keys) that apply only where the bodies come from the seed's Table 4.3.
TABLE_4_3_READING_KEYS = ("mic_tensor", "stapes_tensor", "stapes_mass")


def load_table(name: str) -> dict:
    """The parsed TOML of ``seed_tables/<name>.toml``."""
    with open(TABLES / f"{name}.toml", "rb") as handle:
        return tomllib.load(handle)


def tensor_from_components(entry: dict) -> npt.NDArray[np.float64]:
    """Symmetric 3x3 matrix from the printed components Ixx, Ixy, ... Izz."""
    return np.array(
        [
            [entry["Ixx"], entry["Ixy"], entry["Ixz"]],
            [entry["Ixy"], entry["Iyy"], entry["Iyz"]],
            [entry["Ixz"], entry["Iyz"], entry["Izz"]],
        ],
        dtype=float,
    )


# --- named readings of the seed's damaged entries --------------------------------------


@dataclass(frozen=True)
class Reading:
    """One damaged entry of the seed and the ways to read it (a ``[readings]`` key of specimen.toml).

    ``values`` maps each option to the number it gives (``None`` where the
    option re-reads a whole tensor rather than replacing one number);
    ``default`` is the physically defensible option, ``argument`` says why.
    """

    key: str
    entry: str
    values: dict
    default: str
    argument: str
    #: Options the argument rejects although their model is passive and stable: never sampled by the uq
    #: stage (it samples only readings the project accepts), still selectable in ``[readings]``.
    rejected: tuple = ()

    @property
    def options(self) -> tuple[str, ...]:
        return tuple(self.values)


READINGS = {
    reading.key: reading
    for reading in (
        Reading(
            "mic_tensor",
            "Table 4.3 MIC tensor",
            {"second-moment-tenth": None, "second-moment": None, "as-printed": None},
            "second-moment-tenth",
            "as printed it is no rigid body's inertia (Iyy + Izz < Ixx: the triangle inequality fails); read as the "
            "second-moment tensor J = int r r^T dm it is a valid inertia tr(J) 1 - J, but one whose largest radius of "
            "gyration, 2.68 mm, exceeds the 2.54 mm from the MIC's centre of mass to the umbo, its farthest point: a rod "
            "about 8.6 mm long, not a 3.5 mm guinea-pig malleus. A reading is accepted only where that radius is at most "
            "0.8 times the umbo's distance (pipeline.report.credibility.gyration_reasons). Read as J with every entry one "
            "exponent digit less, the damage the seed shows in the stapes mass and the membrane's KTab, the radius is "
            "0.85 mm, 0.33 of the umbo's distance, where the real human MIC of openear-alpha measures 0.37 (2.30 of 6.22 "
            "mm); the 1/10 is a reading, not a measurement",
        ),
        Reading(
            "stapes_tensor",
            "Table 4.3 stapes tensor",
            {"as-printed": None, "second-moment": None},
            "as-printed",
            "as printed it is a valid rigid body (with either stapes mass), so nothing forces the MIC's re-reading on "
            "it; 'second-moment' reads it as J too, for those who hold that one program printed both",
        ),
        Reading(
            "stapes_mass",
            "Table 4.3 stapes mass (kg)",
            {"nummela": 4.958e-7, "as-printed": 4.958e-6},
            "nummela",
            "as printed the stapes is 86 % of the MIC (5.738e-6 kg) with a radius of gyration of 0.14 mm on a 1.38 mm "
            "bone; Nummela 1995's cross-species regression of stapes on malleus + incus mass, S = 0.054 (M+I)^0.993 "
            "(mg), gives 0.31 mg for the MIC's 5.74 mg; one exponent digit less, 4.958e-7 kg, is 8.6 % of the MIC and a "
            "radius of gyration of 0.45 mm",
            rejected=("as-printed",),
        ),
        Reading(
            "annular_KRYg",
            "Table 4.6 lig. annulare KRYgamma (N/rad)",
            {"lever-arm": -1.57e-2, "as-printed": -1.57e-1},
            "lever-arm",
            "KRYg / KRYY = 0.157 / 50 is a 3.1 mm lever arm on a 1.38 mm stapes and leaves the stapes statically "
            "unstable once the incudo-stapedial joint is removed; its transpose partner KRgY = -0.016 suggests "
            "-1.57e-2, which makes the (y, alpha, gamma) block passive",
        ),
        Reading(
            "tm_KTab",
            "Table 4.6 tympanic membrane KTalphabeta (N*m/rad)",
            {"passive": -1.8e-5, "as-printed": -1.8e-4},
            "passive",
            "as printed the membrane's 6x6 has a negative eigenvalue (it can deliver energy); with every other entry as "
            "printed it is passive only for KTab in a narrow interval around 0 (computed in the report), which KTbg "
            "alone cannot reach; -1.8e-5, one exponent digit less like the stapes mass, lies inside it; KTab and KTbg "
            "printed with the same size 1.8e-4 suggest that one was copied",
        ),
    )
}


def default_readings() -> dict[str, str]:
    """The default option of every reading: key -> option."""
    return {key: reading.default for key, reading in READINGS.items()}


def validated_readings(readings: dict[str, str] | None) -> dict[str, str]:
    """Readings with defaults filled in; a ValueError for an unknown key or option."""
    chosen = default_readings()
    for key, option in (readings or {}).items():
        if key not in READINGS:
            raise ValueError(f"[readings]: unknown reading {key!r} (known: {', '.join(READINGS)})")
        if option not in READINGS[key].options:
            raise ValueError(f"[readings] {key} must be one of {', '.join(READINGS[key].options)}, got {option!r}")
        chosen[key] = option
    return chosen


def reading_value(key: str, option: str) -> float | None:
    """The number an option of a reading gives (for the one-number readings)."""
    return READINGS[key].values[option]


def table_4_3(
    mic_tensor: str = "as-printed", stapes_tensor: str = "as-printed", stapes_mass: str = "as-printed"
) -> dict[str, tuple[float, npt.NDArray[np.float64]]]:
    """Bodies of Table 4.3: name -> (mass_kg, inertia_kg_m2 about the centre of gravity).

    Parameters
    ----------
    mic_tensor, stapes_tensor : {"as-printed", "second-moment", "second-moment-tenth"}
        ``as-printed`` takes the printed matrix as the inertia tensor;
        ``second-moment`` reads it as ``J = int r r^T dm`` and returns
        ``tr(J) 1 - J``; ``second-moment-tenth`` reads ``J`` as the printed
        matrix times :data:`TENTH` (see :data:`READINGS`).
    stapes_mass : {"as-printed", "nummela"}
        The printed 4.958e-6 kg or the 4.958e-7 kg reading.
    """
    for name, reading in (("mic_tensor", mic_tensor), ("stapes_tensor", stapes_tensor)):
        if reading not in TABLE_4_3_READINGS:
            raise ValueError(f"unknown reading {reading!r} of the Table 4.3 {name}; use one of {TABLE_4_3_READINGS}")
    if stapes_mass not in READINGS["stapes_mass"].options:
        raise ValueError(f"unknown stapes mass reading {stapes_mass!r}")
    table = load_table("table_4_3")
    bodies = {}
    for body, reading in (("MIC", mic_tensor), ("stapes", stapes_tensor)):
        printed = tensor_from_components(table[body])
        if reading == "as-printed":
            inertia = printed
        else:
            inertia = inertia_from_second_moment(TENTH * printed if reading == "second-moment-tenth" else printed)
        bodies[body] = (float(table[body]["mass_kg"]), inertia)
    if stapes_mass != "as-printed":
        bodies["stapes"] = (float(reading_value("stapes_mass", stapes_mass)), bodies["stapes"][1])
    return bodies


def table_4_6(annular_KRYg: str = "as-printed", tm_KTab: str = "as-printed") -> dict:
    """Table 4.6 as parsed from ``table_4_6.toml``, with the two one-number readings applied.

    The file keeps the printed values; a reading replaces its entry in the
    returned copy only (``KRYg`` of the annular ligament, ``KTab`` of the
    tympanic membrane), so the printed table is never changed.
    """
    table = load_table("table_4_6")
    elements = table["elements"]
    elements["lig_annulare"]["stiffness_block"]["KRYg"] = float(reading_value("annular_KRYg", annular_KRYg))
    elements["tympanic_membrane"]["stiffness_upper"]["KTab"] = float(reading_value("tm_KTab", tm_KTab))
    return table


#: Readings of Tables 4.1 and 4.2: as printed, or with the OCR repairs of docs/design.md.
OCR_READINGS = ("as-printed", "corrected")

#: The OCR repairs, as (table, bone, row, column, printed, corrected, why).
OCR_REPAIRS = (
    (
        "4.1",
        "malleus",
        "SI",
        "mean relative",
        115.6,
        1.0,
        "'1' run together with the model's SI moment 15.6 (= 95.16 / 6.1)",
    ),
    ("4.1", "malleus", "SI", "model moment", None, 15.6, "the model's SI moment, printed in the cell beside"),
    ("4.2", "malleus", "SI", "b", 11.0, 1.0, "a moment relative to itself is 1"),
)


def table_4_1(reading: str = "as-printed") -> dict:
    """Table 4.1 as nested dicts; ``corrected`` applies the OCR repairs of :data:`OCR_REPAIRS`."""
    _check_reading(reading)
    table = load_table("table_4_1")
    if reading == "corrected":
        table["malleus"]["relative"]["mean"]["SI"] = 1.0
        table["malleus"]["moment_mg_mm2"]["model"]["SI"] = 15.6
    return table


def table_4_2(reading: str = "as-printed") -> dict:
    """Table 4.2 as nested dicts; ``corrected`` applies the OCR repairs of :data:`OCR_REPAIRS`."""
    _check_reading(reading)
    table = load_table("table_4_2")
    if reading == "corrected":
        table["relative"]["malleus"]["SI"]["b"] = 1.0
    return table


def _check_reading(reading: str):
    if reading not in OCR_READINGS:
        raise ValueError(f"unknown reading {reading!r}; use one of {OCR_READINGS}")
