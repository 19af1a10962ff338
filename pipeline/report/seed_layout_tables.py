"""Tables 4.1-4.3 of the seed in its layout, from the bodies of stage 05 (pure functions of records).

* :func:`table_4_1`: malleus and incus, mass, mean density and the moments
  about the anatomical directions (AP, SI, LM; model axes x, z, y), beside
  the seed's literature means (as printed and, where OCR damaged an entry,
  corrected);
* :func:`table_4_2`: simulations a-d (two densities, a cortical thickness
  fraction) of malleus and incus, each a two-density body
  (:func:`simulation_body`) in the model frame;
* :func:`table_4_3`: MIC and stapes, mass (kg) and tensor (kg*m^2) about the
  centre of gravity in the model frame, beside the seed's guinea-pig values.

Each is a :class:`pandas.DataFrame`; :func:`markdown` renders one (numbers to
4 significant digits). Stage 05 (:mod:`pipeline.stages.inertia`) writes them
as CSV and Markdown.
"""

import itertools

import numpy as np
import pandas as pd

from ..core import progress, seed
from ..dynamics.bodies import anatomical_moments, record_in_frame, to_si
from ..mesh import massprops


def table_4_1(records_model):
    """Rows of Table 4.1 for malleus and incus: ours beside the seed's literature means."""
    printed = seed.table_4_1("as-printed")
    corrected = seed.table_4_1("corrected")
    rows = []
    for bone in ("malleus", "incus"):
        if bone not in records_model:
            continue
        body = records_model[bone]
        moments = anatomical_moments(body)
        density = body["mass_mg"] / body["volume_mm3"]
        angle = moments["angle_deg"]
        quantities = [
            ("mass_mg", body["mass_mg"], printed[bone]["mass_mg"]["mean"], None, None),
            ("mean_density_mg_mm3", density, printed[bone]["density_mg_mm3"]["mean"], None, None),
        ]
        for direction in ("AP", "SI", "LM"):
            quantities.append(
                (
                    f"moment_{direction}_mg_mm2",
                    moments[direction],
                    printed[bone]["moment_mg_mm2"]["mean"][direction],
                    None,
                    angle[direction],
                )
            )
        for direction in ("AP", "SI", "LM"):
            as_printed = printed[bone]["relative"]["mean"][direction]
            fixed = corrected[bone]["relative"]["mean"][direction]
            quantities.append(
                (
                    f"relative_{direction}",
                    moments[direction] / moments["SI"],
                    as_printed,
                    fixed if fixed != as_printed else None,
                    angle[direction],
                )
            )
        for name, ours, mean, fixed, axis_angle in quantities:
            reference = mean if fixed is None else fixed
            rows.append(
                {
                    "bone": bone,
                    "quantity": name,
                    "ours": ours,
                    "seed_mean_as_printed": mean,
                    "seed_mean_corrected": fixed,
                    "relative_error": ours / reference - 1,
                    "axis_angle_deg": axis_angle,
                    "note": f"seed OCR defect: printed {mean} is {fixed} (docs/design.md)" if fixed is not None else "",
                }
            )
    return pd.DataFrame(rows)


def table_4_2(bone_meshes, frame_of_model, core_integrals):
    """Rows of Table 4.2: simulations a-d for malleus and incus.

    Parameters
    ----------
    bone_meshes : dict
        Bone -> (vertices_mm, faces) of the repaired bones, mesh axes.
    frame_of_model : (origin_mm, rotation)
    core_integrals : callable
        ``core_integrals(bone, thickness_fraction)`` -> (volume, first, second)
        of the trabecular core about the bone's reference point (see
        :func:`simulation_body`).
    """
    printed = seed.table_4_2("as-printed")
    corrected = seed.table_4_2("corrected")
    rows = []
    cases = [
        (bone, name, sim)
        for bone in ("malleus", "incus")
        if bone in bone_meshes
        for name, sim in printed["simulations"].items()
    ]
    for bone, name, sim in progress.steps(cases, "Table 4.2 simulations", total=len(cases)):
        body = simulation_body(bone_meshes[bone], sim, lambda f: core_integrals(bone, f), frame_of_model)  # noqa: B023 (called within)
        moments = anatomical_moments(body)
        row = {
            "bone": bone,
            "simulation": name,
            "densities_mg_mm3": f"{sim['cortical_density_mg_mm3']}/{sim['trabecular_density_mg_mm3']}",
            "thickness_fraction": sim["thickness_fraction"],
            "mass_mg": body["mass_mg"],
        }
        for direction in ("AP", "SI", "LM"):
            row[f"moment_{direction}_mg_mm2"] = moments[direction]
        for direction in ("AP", "SI", "LM"):
            row[f"relative_{direction}"] = moments[direction] / moments["SI"]
            row[f"seed_relative_{direction}"] = printed["relative"][bone][direction][name]
        fixed = corrected["relative"][bone]["SI"][name]
        row["note"] = (
            "seed OCR defect: SI printed 11 is 1 (docs/design.md)"
            if fixed != printed["relative"][bone]["SI"][name]
            else ""
        )
        rows.append(row)
    return pd.DataFrame(rows)


def simulation_body(mesh, simulation, core_integrals, frame_of_model):
    """The two-density body of one Table 4.2 simulation, in the model frame."""
    vertices, faces = mesh
    origin = vertices.mean(axis=0)
    bone = massprops.volume_integrals(vertices, faces, origin)
    rho_c = simulation["cortical_density_mg_mm3"]
    rho_t = simulation["trabecular_density_mg_mm3"]
    if simulation["thickness_fraction"] > 0:
        core = core_integrals(simulation["thickness_fraction"])
    else:
        core = (0.0, np.zeros(3), np.zeros((3, 3)))
    record = massprops.record_from_integrals(
        massprops.two_density_integrals(bone, core, rho_c, rho_t),
        origin,
        {"cortical": rho_c, "trabecular": rho_t},
        vertices,
        volume_mm3=bone[0],
    )
    return record_in_frame(record, *frame_of_model)


def table_4_3(bodies_model):
    """Rows of Table 4.3: MIC and stapes, mass in kg and the tensor in kg*m^2 about the centre of gravity."""
    rows = []
    printed = seed.load_table("table_4_3")
    for name, body in bodies_model.items():
        si = to_si(body)
        inertia = np.asarray(si["inertia_kg_m2"])
        entries = [("mass_kg", si["mass_kg"])]
        entries += [
            (f"I{a}{b}_kg_m2", inertia[i, j])
            for (i, a), (j, b) in itertools.combinations_with_replacement(enumerate("xyz"), 2)
        ]
        for quantity, value in entries:
            key = "mass_kg" if quantity == "mass_kg" else quantity.split("_")[0]
            rows.append(
                {"body": name, "quantity": quantity, "ours": float(value), "seed_gp_as_printed": printed[name][key]}
            )
    return pd.DataFrame(rows)


def stage_tables(records, bone_meshes, frame_of_model, core_integrals, bodies):
    """Stage 05's tables: name -> (table, heading) of Tables 4.1, 4.2 and 4.3."""
    return {
        "table_4_1": (
            table_4_1(records),
            "Table 4.1 layout: human malleus and incus against the seed's literature means",
        ),
        "table_4_2": (table_4_2(bone_meshes, frame_of_model, core_integrals), "Table 4.2 layout: simulations a-d"),
        "table_4_3": (table_4_3(bodies), "Table 4.3 layout: MIC and stapes in the model frame, SI"),
    }


def markdown(table, title):
    """A small Markdown rendering of a table (numbers to 4 significant digits)."""

    def cell(value):
        if value is None or (isinstance(value, float) and np.isnan(value)):
            return ""
        if isinstance(value, float):
            return f"{value:.4g}"
        return str(value)

    header = "| " + " | ".join(table.columns) + " |"
    rule = "|" + "---|" * len(table.columns)
    body = ["| " + " | ".join(cell(v) for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join([f"# {title}", "", header, rule, *body, ""])
