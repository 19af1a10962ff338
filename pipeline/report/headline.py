"""The numbers a hearing researcher compares with data first: the driven resonance and where each mode's energy sits.

* the footplate-velocity peak per pascal (frequency, half-power band, Q;
  :func:`pipeline.dynamics.response.driven_resonance`) and the frequency
  where the umbo's admittance phase falls through 0 (what a tympanometer
  reads as the ear's resonance);
* the first three oscillatory modes described by energy shares
  (:func:`pipeline.dynamics.energy.energy_description`): MIC translation
  against rotation, stapes piston against rocking, and the element that
  carries the most strain energy.
"""

import numpy as np

from ..dynamics.energy import energy_description
from ..dynamics.response import admittance_zero_crossing_hz, driven_resonance


def headline(response, summary, model_input, M, n_modes=3):
    """The headline block of stage 07's report.json.

    Parameters
    ----------
    response : dict
        :func:`pipeline.dynamics.response.frequency_response` with the
        ``umbo`` and ``footplate`` outputs and the per-pascal responses.
    summary : dict
        :func:`pipeline.dynamics.summary.modal_summary`.
    model_input : dict
    M : (9, 9) float

    Returns
    -------
    dict
        ``footplate_velocity_peak`` (:func:`driven_resonance` of the footplate
        velocity per pascal, its ``peak`` in m/s/Pa), ``umbo_admittance_zero_crossing_hz``
        (or None), ``modes`` (per oscillatory mode: ``natural_frequency_hz``,
        ``kinetic``, ``strain``, ``largest_strain``, ``text``).
    """
    outputs = response["outputs"]
    footplate = outputs["footplate"].get("velocity_per_Pa") or outputs["footplate"]["velocity_per_N"]
    peak = driven_resonance(response["frequencies_hz"], footplate["magnitude"])
    peak["per"] = "Pa" if "velocity_per_Pa" in outputs["footplate"] else "N"
    crossing = admittance_zero_crossing_hz(response["frequencies_hz"], outputs["umbo"]["velocity_per_N"]["phase_deg"])
    modes = []
    for mode in [m for m in summary["modes"] if m["kind"] == "oscillatory"][:n_modes]:
        shape = np.array([complex(re, im) for re, im in mode["shape"]])
        modes.append(
            {"natural_frequency_hz": mode["natural_frequency_hz"], **energy_description(shape, M, model_input)}
        )
    return {"footplate_velocity_peak": peak, "umbo_admittance_zero_crossing_hz": crossing, "modes": modes}


def headline_lines(block, intervals=None):
    """Markdown bullet lines of :func:`headline` for the report's Results (with the uq stage's 95 % interval
    of the peak frequency, ``intervals`` of :func:`pipeline.stages.uq.report_intervals`, when there is one)."""
    peak = block["footplate_velocity_peak"]
    interval = (intervals or {}).get("quantiles", {}).get("footplate_peak_hz")
    interval_text = (
        f" (95 %: {interval['2.5']:.0f}-{interval['97.5']:.0f} Hz)"
        if interval and interval.get("2.5") is not None
        else ""
    )
    if peak["at_edge"]:
        resonance = (
            f"the footplate velocity per {peak['per']} rises to the edge of the band "
            f"({peak['peak_hz']:.0f} Hz): no driven resonance inside it"
        )
    else:
        band = (
            f"half-power band {peak['low_hz']:.0f}-{peak['high_hz']:.0f} Hz, Q {peak['q']:.2f}"
            if peak["q"] is not None
            else "half-power band not closed inside the grid"
        )
        resonance = (
            f"footplate-velocity peak {peak['peak']:.3g} m/s/{peak['per']} at {peak['peak_hz']:.0f} Hz"
            f"{interval_text}; {band}"
        )
    crossing = block["umbo_admittance_zero_crossing_hz"]
    lines = [
        f"- Driven resonance: {resonance}; the umbo admittance's phase crosses 0 at "
        + (f"{crossing:.0f} Hz" if crossing is not None else "no frequency of the band")
    ]
    for k, mode in enumerate(block["modes"], start=1):
        lines.append(f"- Mode {k} ({mode['natural_frequency_hz']:.0f} Hz) energy: {mode['text']}")
    return lines
