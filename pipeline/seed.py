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
