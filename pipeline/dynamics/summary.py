"""The modes of the 9-DOF model as a JSON-able summary, each mode classified.

Undamped and damped modes (:mod:`pipeline.dynamics.modes`) and the
classification of each damped mode (:mod:`pipeline.dynamics.classification`)
in plain lists, numbers and None.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import assembly
from .classification import classify_mode
from .modes import damped_modes, undamped_modes

if TYPE_CHECKING:
    from typing import Any

    import numpy.typing as npt


def _json_number(value: float):
    """A float for JSON: None for NaN or infinity (JSON has neither)."""
    value = float(value)
    return value if np.isfinite(value) else None


def modal_summary(
    M: npt.ArrayLike, D: npt.ArrayLike, K: npt.ArrayLike, model_input: dict | None = None, **classify_options: Any
) -> dict:
    """Undamped and damped modes as a JSON-able dict (plain lists, numbers, None).

    Parameters
    ----------
    M, D, K : (9, 9) array_like
        SI.
    model_input : dict, optional
        The "Model input" of docs/design.md; with it every mode is classified by
        :func:`classify_mode` (``classify_options`` are passed on).

    Returns
    -------
    dict
        ``coordinates`` (the 9 names), ``undamped_frequencies_hz`` (ascending,
        every eigenvalue of ``K v = w^2 M v``: ``sqrt(|w^2|) / (2 pi)``),
        ``undamped_status`` (per frequency: real, complex, negative, zero),
        ``undamped_eigenvalues_rad2_s2`` ([re, im] pairs),
        ``complex_eigenvalues`` (one-line note: which eigenvalues are not
        real and positive, or that all are), ``modes`` (damped, by natural
        frequency: ``natural_frequency_hz``, ``damping_ratio``,
        ``pole_1_s`` ([re, im]), ``kind`` (oscillatory / real), ``unstable``,
        ``shape`` (9 [re, im] pairs in the order of ``coordinates``,
        normalized: largest component real positive, unit norm),
        ``classification`` (:func:`classify_mode`, or None)),
        ``zero_poles`` ([re, im] pairs of the poles at zero, free motions),
        ``units``.
    """
    undamped = undamped_modes(M, K)
    damped = damped_modes(M, D, K)
    modes = []
    for k, pole in enumerate(damped["poles"]):
        shape = damped["shapes"][k]
        modes.append(
            {
                "natural_frequency_hz": float(damped["natural_frequencies_hz"][k]),
                "damping_ratio": float(damped["damping_ratios"][k]),
                "pole_1_s": [float(pole.real), float(pole.imag)],
                "kind": damped["kinds"][k],
                "unstable": bool(damped["unstable"][k]),
                "shape": [[float(c.real), float(c.imag)] for c in shape],
                "classification": None
                if model_input is None
                else classify_mode(shape, model_input, **classify_options),
            }
        )
    return {
        "coordinates": list(assembly.COORDINATES),
        "undamped_frequencies_hz": [_json_number(v) for v in undamped["frequencies_hz"]],
        "undamped_status": list(undamped["status"]),
        "undamped_eigenvalues_rad2_s2": [[float(v.real), float(v.imag)] for v in undamped["eigenvalues_rad2_s2"]],
        "complex_eigenvalues": undamped["note"],
        "modes": modes,
        "zero_poles": [[float(v.real), float(v.imag)] for v in damped["zero_poles"]],
        "units": {
            "frequency": "Hz",
            "pole": "1/s",
            "eigenvalue": "rad^2/s^2",
            "damping_ratio": "1",
            "shape": "m, rad (coordinates); normalized, dimensionless scale",
            "classification": "lengths m, angles deg",
        },
    }
