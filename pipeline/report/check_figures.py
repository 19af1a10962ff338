"""The figures of stage 07 (``bode.png``, ``time_response.png``, ``mode_<k>.gif``) and the points on the Bode plot."""

import numpy as np

from ..dynamics.response import frequency_response, output_rows
from ..core import species, units
from . import validation
from .animation import modes_animations
from .bode import bode_plot
from .time_plot import time_plot


def figure_list(summary):
    """(title, file) of the report's figures: the frequency and time responses, the first three oscillatory modes."""
    figures = [("Frequency response", "bode.png"), ("Time response", "time_response.png")]
    return figures + [
        (f"Mode {k}", f"mode_{k}.gif") for k in range(1, min(3, len(validation.oscillatory_modes(summary))) + 1)
    ]


def reference_points(model_input):
    """Measured stapes velocities of the validation rows, for the Bode plot (m/s/Pa)."""
    points = []
    area = model_input["acoustics"].get("footplate_area_mm2")
    for measured in species.validation_rows(model_input["provenance"]["species"]):
        if measured["tolerance"] != "db":
            continue
        f = measured["frequency_hz"]
        if measured["quantity"] == "stapes_velocity_per_pa":
            value = measured["mean"]
        elif measured["quantity"] == "stapes_volume_displacement_per_pa" and area:
            value = 2 * np.pi * f * measured["mean"] / units.mm2_to_m2(area)
        else:
            continue
        factor = 10 ** (measured["spread_db"] / 20)
        points.append(
            {
                "frequency_hz": f,
                "value": value,
                "low": value / factor,
                "high": value * factor,
                "unit": "m/(s*Pa)",
                "label": "stapes, " + species.short_citation(measured["source"]),
            }
        )
    return points


def target_points(identification, model_input):
    """The fit's and hold-out's velocity targets as Bode references (m/s/Pa), measured +- their spread.

    A footplate volume velocity is drawn over the model's one footplate area
    (the area the model multiplies by), so the point and the curve compare
    like with like.
    """
    points = []
    area = model_input["acoustics"].get("footplate_area_mm2")
    for target in identification["targets"] + identification["hold_out"]:
        quantity, f = target["quantity"], target["frequency_hz"]
        if f is None or target["target"].endswith("(phase)"):
            continue
        scale = 1.0
        if quantity == "footplate_volume_velocity_per_pa" and area:
            scale = 1.0 / units.mm2_to_m2(area)
        elif quantity not in ("footplate_velocity_per_pa", "umbo_velocity_per_pa"):
            continue
        value, sd = target["measured"] * scale, target["sd"] * scale
        spread = "derived spread" if target.get("sd_kind") == "derived" else "SD"
        points.append(
            {
                "frequency_hz": f,
                "value": value,
                "low": max(value - 2 * sd, value * 1e-3),
                "high": value + 2 * sd,
                "unit": "m/(s*Pa)",
                "label": f"{target['used_for']} target at {f:g} Hz +- 2 {spread}",
            }
        )
    return points


def bode_curves(outputs, fitted=None):
    """Unit -> label -> (n_f,) complex of the Bode plot: per output its velocity per pascal and displacement per newton.

    Parameters
    ----------
    outputs : dict
        The ``outputs`` of :func:`pipeline.dynamics.response.frequency_response` (the specimen's model).
    fitted : dict, optional
        The same of the identified model, whose velocities per pascal are drawn beside.
    """
    curves = {
        "m/(s*Pa)": {
            f"{name} velocity per pascal on the eardrum": np.asarray(o["velocity_per_Pa"]["value"])
            for name, o in outputs.items()
        },
        "m/N": {
            f"{name} displacement per newton at the umbo": np.asarray(o["displacement_per_N"]["value"])
            for name, o in outputs.items()
        },
    }
    if fitted is not None:
        curves["m/(s*Pa)"].update(
            {
                f"{name} velocity per pascal, identified model": np.asarray(o["velocity_per_Pa"]["value"])
                for name, o in fitted.items()
            }
        )
    return curves


def identified_outputs(identified_model, frequencies_hz):
    """The identified model's frequency response outputs on the report's grid (per pascal on its own TM area).

    Parameters
    ----------
    identified_model : tuple
        (model input, :func:`pipeline.dynamics.assembly.assemble` of it).
    frequencies_hz : (n_f,) float
    """
    identified_input, identified = identified_model
    return frequency_response(
        identified["M"],
        identified["D"],
        identified["K"],
        identified["h"],
        frequencies_hz,
        outputs=output_rows(identified_input),
        tm_area_m2=validation.per_pascal(identified_input),
    )["outputs"]


def write_figures(
    out_dir, title, geometry, model_input, analysis, references, identification=None, identified_model=None
):
    """Write the Bode plot, the time response and the first three modes' animations into ``out_dir``.

    Parameters
    ----------
    out_dir : pathlib.Path
    title : str
        The specimen's name, at the head of each plot.
    geometry : dict
        Body -> (vertices_mm, faces) the modes move: the bones (:func:`pipeline.report.drawing.load_bone_geometry`)
        or the bodies' ellipsoids (:func:`pipeline.report.ellipsoids.inertia_ellipsoids`).
    model_input : dict
    analysis : tuple
        (response, steady, summary) of the model: :func:`pipeline.dynamics.response.frequency_response`,
        :func:`pipeline.dynamics.response.time_response`, :func:`pipeline.dynamics.summary.modal_summary`.
    references : list of dict
        Measured points on the Bode plot (:func:`reference_points`).
    identification : dict, optional
        Stage 06's ``fit.json``: its targets go on the Bode plot (:func:`target_points`).
    identified_model : tuple, optional
        (model input, assembled) of the identified model, whose response is drawn beside
        (:func:`identified_outputs`).
    """
    response, steady, summary = analysis
    frequencies = np.asarray(response["frequencies_hz"])
    fitted = None
    if identified_model is not None:
        fitted = identified_outputs(identified_model, frequencies)
        references = references + target_points(identification, model_input)
    bode_plot(
        out_dir / "bode.png",
        frequencies,
        bode_curves(response["outputs"], fitted),
        f"{title}: frequency response (along y)",
        references,
    )
    q = np.asarray(steady["q"])
    series = {name: q @ row_vector for name, row_vector in output_rows(model_input).items()}
    time_plot(
        out_dir / "time_response.png",
        np.asarray(steady["t_s"]),
        series,
        f"{title}: harmonic force switched on at t = 0",
        steady={name: o["steady_amplitude_m"] for name, o in steady["outputs"].items()},
    )
    modes_animations(out_dir, geometry, model_input, validation.oscillatory_modes(summary), n=3)
