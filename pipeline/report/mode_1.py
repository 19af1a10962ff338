"""Why mode 1 is not the seed's piston + hinge mode: the check report's sentence about it.

:func:`hinge_piston_motion` is the seed's ideal first mode;
:func:`mode_1_explanation` compares the model's modes with it (Rayleigh
quotient, mass-weighted overlap).
"""

import numpy as np

from ..dynamics import assembly
from . import validation


def hinge_piston_motion(model_input):
    """The ideal first mode of the seed: the MIC turning about KH5-KA1, the stapes following the incus tip in piston (9,)."""
    markers = {k: np.asarray(v, dtype=float) for k, v in model_input["markers"].items()}
    axis = markers["KA1"] - markers["KH5"]
    axis /= np.linalg.norm(axis)
    center = np.asarray(model_input["bodies"]["MIC"]["center_of_mass"], dtype=float)
    motion = np.zeros(assembly.N_COORDINATES)
    motion[0:3] = np.cross(axis, center - markers["KH5"])
    motion[3:6] = axis
    motion[6] = np.cross(axis, markers["KAS"] - markers["KH5"])[1]
    return motion


def mode_1_explanation(model_input, model_document, summary):
    """One sentence: why mode 1 is not the seed's piston + hinge mode (None when it is).

    The Rayleigh quotient of the ideal motion uses the symmetric part of K
    (a skew part does no work on a real motion).
    """
    modes = validation.oscillatory_modes(summary)
    if not modes:
        return None
    label = modes[0]["classification"]["label"]
    if "stapes piston" in label and "MIC hinge" in label:
        return None
    M = np.asarray(model_document["M"], dtype=float)
    K = np.asarray(model_document["K"], dtype=float)
    motion = hinge_piston_motion(model_input)
    rayleigh = np.sqrt(max(motion @ K @ motion / (motion @ M @ motion), 0.0)) / (2 * np.pi)
    below = sum(f is not None and f < rayleigh for f in summary["undamped_frequencies_hz"])
    overlaps = []
    for mode in modes:
        shape = np.array([complex(re, im) for re, im in mode["shape"]])
        overlaps.append(
            abs(np.conj(shape) @ M @ motion) ** 2 / (np.real(np.conj(shape) @ M @ shape) * (motion @ M @ motion))
        )
    best = int(np.argmax(overlaps))
    closest = (
        f"oscillatory mode {best + 1} at {modes[best]['natural_frequency_hz']:.0f} Hz is the closest to it"
        if best
        else "mode 1 is still the closest to it"
    )
    return (
        f"mode 1 ({modes[0]['natural_frequency_hz']:.0f} Hz) is '{label}', not the seed's piston + hinge mode: "
        f"the ideal hinge about KH5-KA1 with the stapes in piston has a Rayleigh quotient of {rayleigh:.0f} Hz "
        f"(symmetric part of K), "
        f"above {below} undamped mode(s) of this model, so the MIC turns more easily about other axes; "
        f"{closest} (mass-weighted overlap {overlaps[best]:.2f}), the hinge being spread over several modes"
    )
