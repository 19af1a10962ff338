"""Species data: the acoustic constants of the model and the measurements it is checked against.

One table per species in ``species_data/<species>.toml`` (``human``,
``guinea-pig``), each number naming its source, a key of
``species_data/sources.toml``, where the sentence it was read from is kept.

``constants`` are what the model needs beyond the bones and the force
elements: the effective tympanic-membrane area (the umbo force of a pressure
p is ``p A_eff``, and per-pascal responses use it), the footplate area and the
cochlear input resistance (the cochlear load, a dashpot ``c = R A_fp^2`` on
the stapes' piston), and the default sound pressure level. A species may lack
a constant (the guinea pig has no sourced footplate area or cochlear
impedance); :func:`constant` then returns None and the caller says what it
does without it. Nothing falls back to another species' value.

``validation`` rows are measurements for the physical validation of stage 07
(:mod:`pipeline.report.validation`), with their spread and its kind.
"""

from __future__ import annotations

import functools
import tomllib
from pathlib import Path


DATA = Path(__file__).with_name("species_data")

#: Species with a table.
SPECIES = ("human", "guinea-pig")

#: Constants a table may hold, with their units in the names.
CONSTANTS = ("tm_area_effective_mm2", "footplate_area_mm2", "cochlear_resistance_pa_s_per_m3", "default_spl_db")

#: Tolerance kinds of a validation row (see human.toml).
TOLERANCES = ("sd", "range", "db", "deg", "none", "classification")


@functools.cache
def sources() -> dict:
    """Source key -> its record (``citation``, ``quote``, ``url``, ...)."""
    with open(DATA / "sources.toml", "rb") as handle:
        return tomllib.load(handle)


@functools.cache
def _table(species: str):
    with open(DATA / f"{species}.toml", "rb") as handle:
        table = tomllib.load(handle)
    _check_table(table, species)
    return table


def _check_table(table: dict, species: str):
    """The shipped tables are data: a broken one is a bug of the tool, caught by the tests."""
    known = sources()
    for name, entry in table.get("constants", {}).items():
        if name not in CONSTANTS:
            raise ValueError(f"{species}.toml: unknown constant {name!r}")
        for key in entry.get("sources", []):
            if key not in known:
                raise ValueError(f"{species}.toml: constant {name} cites unknown source {key!r}")
    for row in table.get("validation", []):
        if row["tolerance"] not in TOLERANCES:
            raise ValueError(f"{species}.toml: unknown tolerance {row['tolerance']!r}")
        for key in (row["source"], row.get("spread_source")):
            if key is not None and key not in known:
                raise ValueError(f"{species}.toml: validation {row['quantity']} cites unknown source {key!r}")
        if "n" in row and (not isinstance(row["n"], int) or row["n"] < 2 or row["tolerance"] != "sd"):
            raise ValueError(f"{species}.toml: validation {row['quantity']}: n must be an integer >= 2 on an sd row")


def known(species: str | None) -> bool:
    """True when the species has a table."""
    return species in SPECIES


def constant(species: str | None, name: str) -> float | None:
    """A constant's value for a species, or None when the species or the constant has none."""
    if name not in CONSTANTS:
        raise ValueError(f"unknown species constant {name!r}")
    if not known(species):
        return None
    entry = _table(species).get("constants", {}).get(name)
    return None if entry is None else float(entry["value"])


def constant_record(species: str | None, name: str) -> dict | None:
    """The whole entry of a constant (value, sources, derivation, note), or None."""
    if not known(species):
        return None
    return _table(species).get("constants", {}).get(name)


def short_citation(key: str) -> str:
    """The short form of a source for a table cell ("Aibara et al. 2001")."""
    return sources()[key]["short"]


def validation_rows(species: str | None) -> list[dict]:
    """The species' validation measurements (list of dict; empty for a species without a table)."""
    return [dict(row) for row in _table(species).get("validation", [])] if known(species) else []
