"""``export.json`` of stage 08: the files, the MJCF's tendons and approximation, MuJoCo's check as JSON."""

import numpy as np

from ..dynamics import mjcf
from ..dynamics.modes import state_matrix


#: What the MJCF's header says of its mesh assets when the specimen has meshes.
MESHES_FROM = "meshes/<bone>.stl: stage 03's repaired bones, turned into the model frame by stage 05's frame.json"


def export_document(model_input, assembled, tendons, left_out, timestep, check, reference):
    """``export.json``: the files, the tendons, what is approximated, MuJoCo's check."""
    return {
        "files": {
            "chain.xml": "MJCF (MuJoCo), meshes/ its assets",
            "chain.mat": "state space and M, D_damping, K, h (MATLAB)",
            "chain.npz": "the same for NumPy / python-control",
            "bodies.csv": "bodies, SI",
            "bodies.md": "bodies, mg and mm",
            "elements.csv": "force elements, SI",
            "bodies.csv-metadata.json": "bodies.csv's columns, units and tensor convention (W3C CSVW)",
            "elements.csv-metadata.json": "elements.csv's columns, units and sign convention (W3C CSVW)",
        },
        "mjcf": {
            "timestep_s": timestep,
            "integrator": "Euler",
            "tendons": [
                {
                    "name": t["name"],
                    "element": t["element"],
                    "length": t["component"],
                    "unit": t["unit"],
                    "stiffness": t["stiffness"],
                    "damping": t["damping"],
                }
                for t in tendons
            ],
            "left_out": left_out,
            "approximation": mjcf.approximation(
                assembled, tendons, timestep, mjcf.output_rows(model_input, mjcf.OUTPUTS)
            ),
            "circulatory_callback": "pipeline.dynamics.mujoco_callback (custom numeric circulatory_stiffness, "
            "circulatory_damping)",
        },
        "mujoco_check": {"reference_bodies": reference, **check_document(check)},
        "units": {"poles": "1/s as [real, imaginary]", "frequencies": "Hz", "differences": "relative"},
    }


def check_document(check):
    """:func:`pipeline.dynamics.mjcf.mujoco_check`'s result as JSON (complex poles as [real, imaginary])."""
    linear = check["linearization"]
    return {
        "mujoco_version": check["mujoco_version"],
        "warnings": check["warnings"],
        "bodies": check["bodies"],
        "mass_matrix": check["mass_matrix"],
        "linearization": {
            key: (
                np.asarray(value).tolist()
                if not np.iscomplexobj(value)
                else [[float(v.real), float(v.imag)] for v in np.ravel(value)]
            )
            for key, value in linear.items()
        },
        "max_undamped_frequency_difference": float(np.max(linear["undamped_frequency_difference"])),
        "max_undamped_frequency_difference_with_callback": float(
            np.max(linear["undamped_frequency_difference_callback"])
        ),
        "max_frequency_response_difference": {
            label: mjcf.frf_difference_max(check, label) for label in ("without_callback", "with_callback")
        },
        "max_euler_pole_difference": float(np.max(linear["euler_pole_difference"])),
    }


def first_mismatch(document, assembled):
    """The first of M, D, K, h that a ``model.json`` document lacks or holds other than ``assembled``, or None."""
    for key in ("M", "D", "K", "h"):
        if (
            key not in document
            or np.shape(document[key]) != np.shape(assembled[key])
            or not np.array_equal(np.asarray(document[key], dtype=float), assembled[key])
        ):
            return key
    return None


def reference_bodies(document):
    """Stage 05's ``bodies.json`` as the SI bodies MuJoCo's are compared with (mass, centre of mass, inertia)."""
    return {
        name: {"mass": b["mass_kg"], "center_of_mass": b["center_of_mass_m"], "inertia": b["inertia_kg_m2"]}
        for name, b in document["bodies_si"].items()
    }


def model_timestep(assembled):
    """:func:`pipeline.dynamics.mjcf.mjcf_timestep` of the assembled model's poles."""
    return mjcf.mjcf_timestep(np.linalg.eigvals(state_matrix(assembled["M"], assembled["D"], assembled["K"])))
