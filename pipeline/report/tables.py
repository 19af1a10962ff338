"""The model as tables: the bodies (``bodies.csv``, ``bodies.md``) and the force elements (``elements.csv``) of stage 08.

:func:`bodies_table`: mass, centre of mass, inertia about it in model axes,
principal moments and axes, SI; :func:`bodies_markdown` the same in readable
units. :func:`elements_table`: bodies, marker, attachment point, all
stiffness and damping entries with units. The file wrapper is
:mod:`pipeline.stages.export`.
"""

import numpy as np
import pandas as pd

from ..core import units
from ..dynamics import assembly
from ..mesh import massprops

#: Units of the element matrices' entries, by block (row, column): t translation, r rotation.
ELEMENT_UNITS = {
    "stiffness": {"tt": "N/m", "tr": "N/rad", "rt": "N", "rr": "N*m/rad"},
    "damping": {"tt": "N*s/m", "tr": "N*s/rad", "rt": "N*s", "rr": "N*m*s/rad"},
}


def bodies_table(bodies):
    """One row per body: mass, centre of mass, inertia about it (model axes), principal moments and axes.

    Parameters
    ----------
    bodies : dict
        ``MIC``, ``stapes`` -> ``mass`` (kg), ``center_of_mass`` (m),
        ``inertia`` (kg*m^2, about the centre of mass, model axes).
    """
    rows = []
    for name in assembly.BODIES:
        body = bodies[name]
        inertia = np.asarray(body["inertia"], dtype=float)
        moments, axes = massprops.principal_axes(inertia)
        row = {"body": name, "mass_kg": float(body["mass"])}
        row.update({f"center_of_mass_{a}_m": float(v) for a, v in zip("xyz", body["center_of_mass"])})
        row.update(
            {
                f"inertia_{a}{b}_kg_m2": float(inertia[i, j])
                for i, j, a, b in (
                    (0, 0, "x", "x"),
                    (1, 1, "y", "y"),
                    (2, 2, "z", "z"),
                    (0, 1, "x", "y"),
                    (0, 2, "x", "z"),
                    (1, 2, "y", "z"),
                )
            }
        )
        row.update({f"principal_moment_{k + 1}_kg_m2": float(m) for k, m in enumerate(moments)})
        for k in range(3):
            row.update({f"principal_axis_{k + 1}_{a}": float(v) for a, v in zip("xyz", axes[k])})
        rows.append(row)
    return pd.DataFrame(rows)


def bodies_markdown(table, title):
    """``bodies.md``: the bodies in readable units (mg, mm, mg*mm^2), 6 significant digits."""
    lines = [
        f"# {title}",
        "",
        "Model frame (docs/design.md): x anterior, y the piston direction (medial), z = x cross y; "
        "inertia about the centre of mass in model axes; principal moments ascending, axes as unit vectors "
        "in the model frame (right-handed). The CSV beside holds the same in SI at full precision.",
        "",
        "| body | mass (mg) | centre of mass (mm) | Ixx, Iyy, Izz (mg*mm^2) | Ixy, Ixz, Iyz (mg*mm^2) | "
        "principal moments (mg*mm^2) | principal axes |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in table.to_dict("records"):
        mass_mg = units.kg_to_mg(row["mass_kg"])
        center = [units.m_to_mm(row[f"center_of_mass_{a}_m"]) for a in "xyz"]
        diagonal = [units.kg_m2_to_mg_mm2(row[f"inertia_{a}{a}_kg_m2"]) for a in "xyz"]
        off = [units.kg_m2_to_mg_mm2(row[f"inertia_{ab}_kg_m2"]) for ab in ("xy", "xz", "yz")]
        moments = [units.kg_m2_to_mg_mm2(row[f"principal_moment_{k}_kg_m2"]) for k in (1, 2, 3)]
        axes = ["(" + ", ".join(f"{row[f'principal_axis_{k}_{a}']:.4f}" for a in "xyz") + ")" for k in (1, 2, 3)]
        lines.append(
            f"| {row['body']} | {mass_mg:.6g} | {_list(center)} | {_list(diagonal)} | {_list(off)} | "
            f"{_list(moments)} | {'; '.join(axes)} |"
        )
    lines += ["", "<!-- written by middle-ear-pipeline -->"]  # the mark export -o looks for before replacing
    return "\n".join(lines) + "\n"


def _list(values):
    return ", ".join(f"{v:.6g}" for v in values)


def elements_table(model_input):
    """One row per force element: bodies, marker, attachment point (m), all 36 stiffness and damping entries.

    Column ``K_<row>_<column>_<unit>`` is the stiffness entry (row: force or
    moment component, column: component of the relative motion, order x, y,
    z, alpha, beta, gamma), ``C_..._<unit>`` the damping entry, units by block
    (:data:`ELEMENT_UNITS`); a 6-vector element (seed eq. 4.4) has its numbers
    on the diagonal. ``form`` says which the input gave.
    """
    rows = []
    for element in model_input["elements"]:
        point = np.asarray(model_input["markers"][element["marker"]], dtype=float)
        row = {
            "name": element["name"],
            "body_a": element["body_a"],
            "body_b": element["body_b"],
            "marker": element["marker"],
            "point_x_m": float(point[0]),
            "point_y_m": float(point[1]),
            "point_z_m": float(point[2]),
        }
        for kind, letter in (("stiffness", "K"), ("damping", "C")):
            matrix = assembly.element_matrix(element[kind], f"element {element['name']!r} {kind}")
            row[f"{kind}_form"] = "6x6" if np.shape(element[kind]) == (6, 6) else "diagonal"
            for i, a in enumerate(assembly.COMPONENTS):
                for j, b in enumerate(assembly.COMPONENTS):
                    block = ("t" if i < 3 else "r") + ("t" if j < 3 else "r")
                    unit = ELEMENT_UNITS[kind][block].replace("*", "_").replace("/", "_per_")
                    row[f"{letter}_{a}_{b}_{unit}"] = float(matrix[i, j])
        rows.append(row)
    return pd.DataFrame(rows)


#: What the products of inertia in bodies.csv are: the tensor entries, as Simscape Multibody defines them
#: ("negated convention", MathWorks, Specifying Custom Inertias) and MuJoCo's fullinertia takes them.
TENSOR_CONVENTION = (
    "inertia_xx_kg_m2 = int (y^2 + z^2) dm and so on; inertia_xy_kg_m2 = -int x y dm and so on: the entries of the "
    "inertia tensor about the centre of mass in the model axes (the negated convention of Simscape Multibody, whose "
    "Products of inertia parameter lists [Iyz Izx Ixy] = [inertia_yz, inertia_xz, inertia_xy]; MuJoCo's fullinertia "
    "is [xx yy zz xy xz yz] of the same entries)"
)


def _column(name, description, unit=None, datatype="number"):
    column = {"name": name, "titles": name, "datatype": datatype, "dc:description": description}
    if unit:
        column["schema:unitText"] = unit
    return column


def bodies_columns():
    """CSVW column descriptions of ``bodies.csv`` (:func:`bodies_table`), in its order."""
    columns = [
        _column("body", "body name (MIC: malleus-incus complex; stapes)", datatype="string"),
        _column("mass_kg", "mass", "kg"),
    ]
    columns += [_column(f"center_of_mass_{a}_m", f"centre of mass, {a} in the model frame", "m") for a in "xyz"]
    for a, b in (("x", "x"), ("y", "y"), ("z", "z"), ("x", "y"), ("x", "z"), ("y", "z")):
        what = (
            f"moment of inertia about the {a} axis through the centre of mass"
            if a == b
            else f"product of inertia, the tensor entry -int {a} {b} dm (about the centre of mass)"
        )
        columns.append(_column(f"inertia_{a}{b}_kg_m2", what, "kg*m^2"))
    columns += [
        _column(f"principal_moment_{k}_kg_m2", f"principal moment {k} (ascending)", "kg*m^2") for k in (1, 2, 3)
    ]
    columns += [
        _column(
            f"principal_axis_{k}_{a}",
            f"principal axis {k}, {a} component of the unit vector (model frame; the three axes right-handed)",
            "1",
        )
        for k in (1, 2, 3)
        for a in "xyz"
    ]
    return columns


def elements_columns():
    """CSVW column descriptions of ``elements.csv`` (:func:`elements_table`), in its order."""
    columns = [
        _column("name", "force element", datatype="string"),
        _column("body_a", "first body (ground, MIC or stapes)", datatype="string"),
        _column(
            "body_b",
            "second body: the element acts on it with -(K e + C e'), e its motion relative to body_a at the point",
            datatype="string",
        ),
        _column("marker", "landmark at which it acts", datatype="string"),
    ]
    columns += [_column(f"point_{a}_m", f"attachment point, {a} in the model frame", "m") for a in "xyz"]
    for kind, letter in (("stiffness", "K"), ("damping", "C")):
        columns.append(
            _column(
                f"{kind}_form",
                f"how the model input gave the {kind}: diagonal (6 numbers, seed eq. 4.4) or 6x6",
                datatype="string",
            )
        )
        for i, a in enumerate(assembly.COMPONENTS):
            for j, b in enumerate(assembly.COMPONENTS):
                unit = ELEMENT_UNITS[kind][("t" if i < 3 else "r") + ("t" if j < 3 else "r")]
                name = f"{letter}_{a}_{b}_{unit.replace('*', '_').replace('/', '_per_')}"
                columns.append(
                    _column(
                        name,
                        f"{kind} entry: {'force' if i < 3 else 'moment'} component {a} per "
                        f"relative motion component {b}",
                        unit,
                    )
                )
    return columns


def csv_metadata(csv_name, columns, title):
    """A W3C CSVW metadata document (``<csv_name>-metadata.json``, found by CSVW processors beside the CSV)."""
    return {
        "@context": "http://www.w3.org/ns/csvw",
        "url": csv_name,
        "dc:title": title,
        "dc:description": "Model frame (docs/design.md): x anterior, y the piston direction (medial), z = x cross y; "
        "SI units. " + TENSOR_CONVENTION,
        "written_by": "middle-ear-pipeline",
        "tableSchema": {"columns": columns},
    }
