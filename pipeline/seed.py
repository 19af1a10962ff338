"""The seed's tables as data (``pipeline/seed_tables/*.toml``), exactly as printed.

The thesis chapter's tables are kept verbatim in TOML files, with every OCR
repair noted in the file beside the value; corrected readings are computed
here, never written over the printed values (DESIGN.md, known defects).
"""

import tomllib
from pathlib import Path

import numpy as np

from .massprops import inertia_from_second_moment

TABLES = Path(__file__).with_name("seed_tables")

#: The two readings of Table 4.3 a specimen can select.
TABLE_4_3_READINGS = ("as-printed", "second-moment")


def load_table(name):
    """The parsed TOML of ``seed_tables/<name>.toml``."""
    with open(TABLES / f"{name}.toml", "rb") as handle:
        return tomllib.load(handle)


def tensor_from_components(entry):
    """Symmetric 3x3 matrix from the printed components Ixx, Ixy, ... Izz."""
    return np.array(
        [
            [entry["Ixx"], entry["Ixy"], entry["Ixz"]],
            [entry["Ixy"], entry["Iyy"], entry["Iyz"]],
            [entry["Ixz"], entry["Iyz"], entry["Izz"]],
        ],
        dtype=float,
    )


def table_4_3(reading="as-printed"):
    """Bodies of Table 4.3: name -> (mass_kg, inertia_kg_m2 about the centre of gravity).

    Parameters
    ----------
    reading : {"as-printed", "second-moment"}
        ``as-printed`` takes the printed matrix as the inertia tensor;
        ``second-moment`` reads it as ``J = int r r^T dm`` and returns
        ``tr(J) 1 - J`` (DESIGN.md).
    """
    if reading not in TABLE_4_3_READINGS:
        raise ValueError(f"unknown reading {reading!r} of Table 4.3; use one of {TABLE_4_3_READINGS}")
    table = load_table("table_4_3")
    bodies = {}
    for body in ("MIC", "stapes"):
        printed = tensor_from_components(table[body])
        inertia = printed if reading == "as-printed" else inertia_from_second_moment(printed)
        bodies[body] = (float(table[body]["mass_kg"]), inertia)
    return bodies


#: Readings of Tables 4.1 and 4.2: as printed, or with the OCR repairs of DESIGN.md.
READINGS = ("as-printed", "corrected")

#: The OCR repairs, as (table, bone, row, column, printed, corrected, why).
OCR_REPAIRS = (
    ("4.1", "malleus", "SI", "mean relative", 115.6, 1.0,
     "'1' run together with the model's SI moment 15.6 (= 95.16 / 6.1)"),
    ("4.1", "malleus", "SI", "model moment", None, 15.6, "the model's SI moment, printed in the cell beside"),
    ("4.2", "malleus", "SI", "b", 11.0, 1.0, "a moment relative to itself is 1"),
)


def table_4_1(reading="as-printed"):
    """Table 4.1 as nested dicts; ``corrected`` applies the OCR repairs of :data:`OCR_REPAIRS`."""
    _check_reading(reading)
    table = load_table("table_4_1")
    if reading == "corrected":
        table["malleus"]["relative"]["mean"]["SI"] = 1.0
        table["malleus"]["moment_mg_mm2"]["model"]["SI"] = 15.6
    return table


def table_4_2(reading="as-printed"):
    """Table 4.2 as nested dicts; ``corrected`` applies the OCR repairs of :data:`OCR_REPAIRS`."""
    _check_reading(reading)
    table = load_table("table_4_2")
    if reading == "corrected":
        table["relative"]["malleus"]["SI"]["b"] = 1.0
    return table


def _check_reading(reading):
    if reading not in READINGS:
        raise ValueError(f"unknown reading {reading!r}; use one of {READINGS}")
