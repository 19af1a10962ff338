"""``export.json`` of stage 08: the files, the MJCF's tendons and approximation, MuJoCo's check as JSON."""

import numpy as np

from ..dynamics import mjcf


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
