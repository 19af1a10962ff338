"""Seed integrity rows of the check report: what the seed's tables are (never the tool's pass or fail).

The data file against the printed Table 4.6, the eq. 4.5 scale factor, the
rigid-body test of Table 4.3, the passivity of its matrices, the stability of
its stapes, the Table 4.7 amplitude; each row ``consistent`` or ``defect``.
"""

import re

import numpy as np

from ..core import rigidbody
from ..dynamics import parameters, stability
from ..core import seed, units
from . import validation
from .check_rows import row

#: eq. 4.5: the seed's rounding to 6 is called consistent within this.
FACTOR_RTOL = 0.05
#: The report section of every row here.
_SECTION = "seed integrity"
_GREEK = {r"\alpha": "a", r"\beta": "b", r"\gamma": "g"}
#: Printed names whose reading the OCR notes repair, to the names of table_4_6.toml.
_OCR_NAMES = {"KT11": "KTXX", "KTa": "KTYa"}


def _printed_name(cell):
    text = re.sub(r"\\mathrm\{([^}]*)\}", r"\1", cell.replace("$", ""))
    for symbol, letter in _GREEK.items():
        text = text.replace(symbol, letter)
    name = "".join(text.split())
    return _OCR_NAMES.get(name, name)


def _printed_value(cell):
    text = cell.replace("$", "").replace(" ", "")
    match = re.fullmatch(r"(-?[\d.]+)(?:\\cdot10\^\{(-?\d+)\})?", text)
    if not match:
        return None
    mantissa, exponent = match.groups()
    return float(mantissa) * 10.0 ** int(exponent or 0)


def table_4_6_printed():
    """Name -> value of every entry of the printed Table 4.6 (OCR names repaired as the table's notes say)."""
    values = {}
    for line in (seed.TABLES / "table_4_6_printed.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 5:
            continue
        for name_cell, value_cell in ((cells[1], cells[2]), (cells[3], cells[4])):
            value = _printed_value(value_cell)
            if name_cell and value is not None:
                values[_printed_name(name_cell)] = value
    return values


def table_4_6_rows():
    """The data file against the printed table, entry by entry."""
    printed = table_4_6_printed()
    table = seed.load_table("table_4_6")["elements"]
    ours = {}
    for entry in table.values():
        for key in ("stiffness", "stiffness_upper", "stiffness_block", "damping"):
            ours.update(entry.get(key, {}))
    # "12.8 * 10^-5" and the TOML's 12.8e-5 may differ in the last bit: compare to 1e-12.
    mismatched = sorted(
        k
        for k in set(printed) | set(ours)
        if k not in printed or k not in ours or not np.isclose(printed[k], ours[k], rtol=1e-12, atol=0)
    )
    status = "consistent" if not mismatched else "defect"
    return [
        row(
            "seed integrity",
            "Table 4.6 data file against the seed",
            f"{len(ours)} entries",
            f"{len(printed)} printed",
            "every entry equal",
            "seed Table 4.6 (pipeline/core/seed_tables/table_4_6_printed.md)",
            status,
            note="OCR names KT11 = KTXX and 'KT alpha' = KTYalpha (table_4_6.toml); mismatched: "
            + (", ".join(mismatched) if mismatched else "none"),
        )
    ]


def tm_passive_interval(step=1e-7, span=1e-3):
    """The values of KTalphabeta (N*m/rad) for which the tympanic membrane's 6x6 is passive, the rest as printed.

    Returns
    -------
    (low, high) or None
        The interval found on a grid of ``step`` over +-``span``, or None.
    """
    element = next(e for e in parameters.table_4_6_elements() if e["name"] == "tympanic_membrane")
    matrix = np.asarray(element["stiffness"], dtype=float)
    values = np.arange(-span, span + step / 2, step)
    batch = np.broadcast_to(matrix, (len(values), 6, 6)).copy()
    batch[:, 3, 4] = batch[:, 4, 3] = values
    # The test of pipeline.dynamics.stability.passivity, batched: scaled to a unit diagonal (which KTab does not change).
    scale = 1.0 / np.sqrt(np.abs(np.diag(matrix)))
    passive = np.linalg.eigvalsh(batch * np.outer(scale, scale)).min(axis=1) >= -stability.PASSIVE_RTOL
    return (float(values[passive].min()), float(values[passive].max())) if passive.any() else None


def seed_rows(annular_as_printed=None):
    """Rows about the seed's own tables (never counted).

    ``annular_as_printed``: the specimen's model input with KRYg as printed,
    for the stability of its isolated stapes (None: the row is left out).
    """
    rows = [_scale_factor_row()]
    rows += table_4_6_rows()
    rows += _rigid_body_rows()
    rows.append(_stapes_share_row())
    rows += _passivity_rows()
    if annular_as_printed is not None:
        rows.append(_isolated_stapes_row(annular_as_printed))
    rows.append(_amplitude_row())
    return rows


def _scale_factor_row():
    """eq. 4.5's scale factor human / guinea pig against the seed's 6."""
    factor = parameters.scale_factor()["factor"]
    return row(
        _SECTION,
        "eq. 4.5 scale factor human / guinea pig",
        round(factor, 4),
        6,
        f"within {FACTOR_RTOL:.0%}",
        "seed eq. 4.5, Table 4.5",
        "consistent" if abs(factor / 6 - 1) <= FACTOR_RTOL else "defect",
        note=f"computes to {factor:.3f}; the seed rounds to 6",
    )


def _rigid_body_rows():
    """Table 4.3's tensors as printed: is each a rigid body?"""
    rows = []
    for body in ("MIC", "stapes"):
        mass, inertia = seed.table_4_3()[body]
        result = rigidbody.check_inertia(inertia, mass)
        rows.append(
            row(
                _SECTION,
                f"Table 4.3 {body} tensor as printed is a rigid body",
                "valid" if result["valid"] else "invalid",
                "valid",
                "symmetric, positive definite, triangle inequality",
                "seed Table 4.3",
                "consistent" if result["valid"] else "defect",
                note=(
                    "fails: " + ", ".join(result["failed"]) + "; reading 'second-moment' (tr(J) 1 - J) "
                    "gives a valid tensor"
                )
                if not result["valid"]
                else "",
            )
        )
    return rows


def _stapes_share_row():
    """Table 4.3's stapes mass over the MIC mass against Nummela 1995."""
    masses = seed.table_4_3()
    share = masses["stapes"][0] / masses["MIC"][0]
    nummela = validation.nummela_stapes_share(units.kg_to_mg(masses["MIC"][0]))
    read_mass = seed.reading_value("stapes_mass", "nummela")
    mean_moment = np.trace(masses["stapes"][1]) / 3  # the mean principal moment
    gyration = np.sqrt(mean_moment / masses["stapes"][0])
    return row(
        _SECTION,
        "Table 4.3 stapes mass / MIC mass as printed",
        round(share, 4),
        round(nummela, 4),
        "within a factor 2 of Nummela 1995",
        "seed Table 4.3; Nummela 1995",
        "consistent" if 0.5 <= share / nummela <= 2 else "defect",
        note=f"radius of gyration {units.m_to_mm(gyration):.2f} mm (mean principal moment) on a 1.38 mm "
        "stapes; "
        f"reading 'nummela' ({read_mass:.4g} kg) gives {read_mass / masses['MIC'][0]:.3f} and "
        f"{units.m_to_mm(np.sqrt(mean_moment / read_mass)):.2f} mm",
    )


def _passivity_rows():
    """The tympanic membrane's 6x6 and the annular ligament of Table 4.6 as printed: passive?"""
    rows = []
    for name, label in (
        ("tympanic_membrane", "tympanic membrane 6x6"),
        ("lig_annulare", "annular ligament (y, alpha, gamma)"),
    ):
        element = next(e for e in parameters.table_4_6_elements() if e["name"] == name)
        result = stability.passivity(element["stiffness"])
        note = f"smallest eigenvalue of the symmetric part {result['min_eigenvalue']:.3g} (SI)"
        if name == "tympanic_membrane":
            interval = tm_passive_interval()
            read = seed.reading_value("tm_KTab", "passive")
            note += (
                "; passive for KTab in "
                + (f"[{interval[0]:.3g}, {interval[1]:.3g}]" if interval else "no interval")
                + f" with the rest as printed; reading 'passive' ({read:g}) lies "
                + ("inside" if interval and interval[0] <= read <= interval[1] else "outside")
            )
        else:
            read = seed.reading_value("annular_KRYg", "lever-arm")
            note += f"; KRYg = -0.157 against KRgY = -0.016; reading 'lever-arm' ({read:g}) is passive"
        rows.append(
            row(
                _SECTION,
                f"Table 4.6 {label} as printed is passive",
                float(f"{result['min_eigenvalue_scaled']:.3g}"),
                ">= 0",
                "symmetric part positive semi-definite",
                "seed Table 4.6",
                "consistent" if result["passive"] else "defect",
                note=note,
            )
        )
    return rows


def _isolated_stapes_row(annular_as_printed):
    """The isolated stapes of the specimen's model input with KRYg as printed: statically stable?"""
    stable = stability.static_stability(*stability.isolated_stapes_matrices(annular_as_printed))
    stiffness = stability.isolated_stapes_stiffness(annular_as_printed)
    return row(
        _SECTION,
        "isolated stapes with KRYg as printed is statically stable (this geometry)",
        "stable" if stable["stable"] else "unstable",
        "stable",
        "every real w^2 > 0",
        "seed Table 4.6",
        "consistent" if stable["stable"] else "defect",
        note=f"{stable['note']}; stiffness at the head {stiffness:.4g} N/m",
    )


def _amplitude_row():
    """Table 4.7's amplitude against 94 dB SPL on the seed's 23.9 mm^2."""
    printed = seed.load_table("table_4_7")
    correct = parameters.force_from_spl(94, 23.9)
    return row(
        _SECTION,
        "Table 4.7 amplitude against 94 dB SPL on 23.9 mm^2",
        printed["amplitude_N"],
        float(f"{correct:.4g}"),
        "within 5 %",
        "seed Table 4.7, section 4.4",
        "defect" if abs(printed["amplitude_N"] / correct - 1) > 0.05 else "consistent",
        note=f"0.748e-6 N as a peak is {parameters.spl_from_force(printed['amplitude_N'], 23.9):.1f} dB SPL on "
        "23.9 mm^2; 94 dB SPL (1.002 Pa rms) gives a peak force of 3.39e-5 N, 2.40e-5 N rms "
        "([model] excitation = 'spl', the default)",
    )
