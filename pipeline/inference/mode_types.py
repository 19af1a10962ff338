"""Mode 1's coarse type over a stack of samples: the batched :func:`pipeline.dynamics.classification.classify_mode`."""

import re

import numpy as np

from ..dynamics import assembly
from ..dynamics.classification import (
    FOOTPLATE_HALF_LENGTH_M,
    FOOTPLATE_HALF_WIDTH_M,
    HINGE_ANGLE_MAX_DEG,
    HINGE_DISTANCE_MAX,
    PISTON_SHARE_MIN,
    STILL_RTOL,
)


def _normalized(shapes):
    """Batched :func:`pipeline.dynamics.modes.normalize_shape` of rows (S, 9)."""
    largest = np.argmax(np.abs(shapes), axis=-1)
    pivot = np.take_along_axis(shapes, largest[:, None], axis=-1)
    norm = np.linalg.norm(shapes, axis=-1, keepdims=True)
    safe = np.where(np.abs(pivot) > 0, pivot, 1.0)
    return np.where(norm > 0, shapes * (np.conj(safe) / np.abs(safe)) / np.where(norm > 0, norm, 1.0), shapes)


#: Coarse mode-1 types (the label of :func:`pipeline.dynamics.classification.classify_mode` without its numbers).
MODE_TYPES_STAPES = ("stapes piston", "stapes rocking", "stapes still")
MODE_TYPES_MIC = ("MIC hinge about KH5-KA1", "MIC rotation (not about the hinge)", "MIC translation", "MIC still")


def coarse_mode_type(label):
    """The coarse type of a :func:`pipeline.dynamics.classification.classify_mode` label (numbers dropped)."""
    return re.sub(r"MIC rotation .*$", MODE_TYPES_MIC[1], label)


def mode_types(shapes, center, markers, footplate_half_axes_m=(FOOTPLATE_HALF_LENGTH_M, FOOTPLATE_HALF_WIDTH_M)):
    """Batched coarse :func:`pipeline.dynamics.classification.classify_mode`: (S,) int codes stapes * 4 + MIC.

    ``MODE_TYPES_STAPES[code // 4] + " + " + MODE_TYPES_MIC[code % 4]`` is the label.
    """
    shape = _normalized(shapes)
    kh5, ka1 = markers["KH5"], markers["KA1"]
    length = np.linalg.norm(ka1 - kh5, axis=-1)
    rotation_columns = np.array([unit == "rad" for unit in assembly.COORDINATE_UNITS])
    weights = np.where(rotation_columns[None, :], length[:, None], 1.0)
    still = STILL_RTOL * np.max(np.abs(shape) * weights, axis=-1)
    # Footplate: piston at KAR against the rocking of the rim.
    arm = markers["KAR"] - center[:, 1]
    alpha, gamma = shape[:, 7], shape[:, 8]
    piston = np.abs(shape[:, 6] + gamma * arm[:, 0] - alpha * arm[:, 2])
    a, b = footplate_half_axes_m
    phasors = np.stack([gamma * a, -alpha * b], axis=-1)
    rocking = np.linalg.norm(np.stack([phasors.real, phasors.imag], axis=-1), ord=2, axis=(-2, -1))
    moves = piston + rocking > still
    share = np.where(moves, piston / np.where(moves, piston + rocking, 1.0), np.nan)
    stapes = np.where(~moves, 2, np.where(share >= PISTON_SHARE_MIN, 0, 1))
    # MIC: screw axis of the real motion.
    mic_moves = np.max(np.abs(shape[:, 0:3]), axis=-1) + length * np.max(np.abs(shape[:, 3:6]), axis=-1) > still
    real = np.where(mic_moves[:, None], shape.real, 0.0)
    u, theta = real[:, 0:3], real[:, 3:6]
    rot = np.linalg.norm(theta, axis=-1)
    turning = rot * length > 1e-12 * np.linalg.norm(u, axis=-1)
    safe = np.where(turning, rot, 1.0)
    direction = theta / safe[:, None]
    point = center[:, 0] + np.cross(theta, u) / (safe**2)[:, None]
    reference = ka1 - kh5
    cosine = np.abs(np.sum(direction * reference, axis=-1)) / length
    angle = np.degrees(np.arccos(np.minimum(cosine, 1.0)))
    distance = (
        np.maximum(
            np.linalg.norm(np.cross(kh5 - point, direction), axis=-1),
            np.linalg.norm(np.cross(ka1 - point, direction), axis=-1),
        )
        / length
    )
    hinge = (angle <= HINGE_ANGLE_MAX_DEG) & (distance <= HINGE_DISTANCE_MAX)
    mic = np.where(~mic_moves, 3, np.where(~turning, 2, np.where(hinge, 0, 1)))
    return stapes * 4 + mic


def mode_type_label(code):
    return f"{MODE_TYPES_STAPES[code // 4]} + {MODE_TYPES_MIC[code % 4]}"
