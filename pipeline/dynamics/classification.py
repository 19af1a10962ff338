"""Classification of a mode of the 9-DOF model: piston, rocking, hinge, lever ratio.

What a middle-ear researcher looks at in a mode shape: how much of the
footplate's motion is piston rather than rocking, where the MIC's
instantaneous screw axis lies relative to the seed's hinge KH5-KA1, and the
dynamic lever ratio umbo / incus tip. Shapes are in the order of
:data:`pipeline.dynamics.assembly.COORDINATES` (m, rad), normalized by
:func:`pipeline.dynamics.modes.normalize_shape`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import assembly
from .modes import normalize_shape

if TYPE_CHECKING:
    import numpy.typing as npt
    from collections.abc import Iterable

#: Footplate half-length (along x) and half-width (along z), m, of the rim used
#: for the rocking motion: a human footplate is about 3.0 mm x 1.4 mm.
FOOTPLATE_HALF_LENGTH_M = 1.5e-3
FOOTPLATE_HALF_WIDTH_M = 0.7e-3

#: A mode is called "stapes piston" when the footplate's piston motion is at
#: least this share of piston + rim rocking ...
PISTON_SHARE_MIN = 0.5
#: ... and "MIC hinge about KH5-KA1" when its screw axis is within this angle
#: of the line KH5-KA1 ...
HINGE_ANGLE_MAX_DEG = 30.0
#: ... and passes both KH5 and KA1 closer than this fraction of their distance.
HINGE_DISTANCE_MAX = 0.5

#: A body whose motion is below this fraction of the mode's largest motion
#: (rotations times the hinge length, so that m and rad compare) is still.
STILL_RTOL = 1e-9


def _geometry(model_input: dict, names: Iterable[str]):
    """Marker positions (m) and body centres of gravity (m) from a model input."""
    markers = model_input["markers"]
    missing = [name for name in names if name not in markers]
    if missing:
        raise ValueError(f"mode classification needs marker(s) {', '.join(missing)}, which the model input lacks")
    points = {name: np.asarray(markers[name], dtype=np.float64) for name in names}
    centers = {
        body: np.asarray(model_input["bodies"][body]["center_of_mass"], dtype=np.float64) for body in assembly.BODIES
    }
    return points, centers


def peak_amplitude(phasors: npt.ArrayLike) -> float:
    """Largest displacement over a cycle of a complex vector amplitude.

    ``Re(U exp(i w t))`` traces an ellipse whose largest half-axis is the
    largest singular value of ``[Re U, Im U]``; for a real U that is ``|U|``.

    Parameters
    ----------
    phasors : (k,) complex
    """
    phasors = np.atleast_1d(np.asarray(phasors, dtype=np.complex128))
    return float(np.linalg.norm(np.stack([phasors.real, phasors.imag], axis=1), 2))


def screw_axis(
    u: npt.ArrayLike,
    theta: npt.ArrayLike,
    center: npt.ArrayLike,
    reference_from: npt.ArrayLike,
    reference_to: npt.ArrayLike,
) -> dict:
    """Instantaneous screw (helical) axis of a small rigid motion, against a reference line.

    Parameters
    ----------
    u : (3,) float
        Translation of the body's centre of gravity, m.
    theta : (3,) float
        Rotation vector, rad.
    center : (3,) float
        The centre of gravity, m, model frame.
    reference_from, reference_to : (3,) float
        Two points of the reference line (the hinge KH5-KA1), m.

    Returns
    -------
    dict
        ``direction`` ([3], unit, ``theta / |theta|``), ``point_m`` ([3]:
        the point of the axis nearest the centre of gravity, ``c + theta x u
        / |theta|^2``), ``pitch_m_per_rad`` (translation along the axis per
        radian, ``theta . u / |theta|^2``), ``angle_to_reference_deg``
        (0-90: lines have no sense), ``distance_from_m`` and
        ``distance_to_m`` (of the two reference points from the axis), and
        ``distance_relative`` (the larger of the two over the reference
        length). All None when theta is zero (a pure translation: the axis is
        at infinity).
    """
    u, theta, center = (np.asarray(v, dtype=np.float64) for v in (u, theta, center))
    start, end = np.asarray(reference_from, dtype=np.float64), np.asarray(reference_to, dtype=np.float64)
    reference = end - start
    length = np.linalg.norm(reference)
    rotation = np.linalg.norm(theta)
    # A rotation too small to move the reference length by a part in 1e12 of
    # the translation leaves the axis undefined: a pure translation.
    if not rotation * length > 1e-12 * np.linalg.norm(u):
        keys = (
            "direction",
            "point_m",
            "pitch_m_per_rad",
            "angle_to_reference_deg",
            "distance_from_m",
            "distance_to_m",
            "distance_relative",
        )
        return dict.fromkeys(keys)
    direction = theta / rotation
    point = center + np.cross(theta, u) / rotation**2
    cosine = abs(direction @ reference) / length

    def distance(p: npt.NDArray[np.float64]):
        return float(np.linalg.norm(np.cross(p - point, direction)))

    from_distance, to_distance = distance(start), distance(end)
    return {
        "direction": direction.tolist(),
        "point_m": point.tolist(),
        "pitch_m_per_rad": float(theta @ u / rotation**2),
        "angle_to_reference_deg": float(np.degrees(np.arccos(min(cosine, 1.0)))),
        "distance_from_m": from_distance,
        "distance_to_m": to_distance,
        "distance_relative": max(from_distance, to_distance) / length,
    }


def classify_mode(
    shape: npt.ArrayLike,
    model_input: dict,
    footplate_half_length_m: float = FOOTPLATE_HALF_LENGTH_M,
    footplate_half_width_m: float = FOOTPLATE_HALF_WIDTH_M,
    hinge: tuple[str, str] = ("KH5", "KA1"),
    umbo: str = "KH7",
    incus_tip: str = "KAS",
    footplate: str = "KAR",
) -> dict:
    """What a mode does: stapes piston vs rocking, the MIC's screw axis, the dynamic lever ratio.

    Parameters
    ----------
    shape : (9,) array_like, real or complex
        A mode shape (or any motion) in the order of
        :data:`pipeline.dynamics.assembly.COORDINATES`; its scale does not matter.
    model_input : dict
        The "Model input" of docs/design.md (only ``bodies`` ... ``center_of_mass``,
        m, and ``markers``, m, are used).
    footplate_half_length_m, footplate_half_width_m : float
        Half-axes of the footplate rim along x and z, m. These are
        parameters, not taken from markers (KS2, the stapedius insertion, lies
        on the stapes head, not on the rim); the defaults are a human
        footplate's (3.0 mm x 1.4 mm).
    hinge : (str, str)
        The markers of the reference hinge axis (seed: KH5-KA1).
    umbo, incus_tip, footplate : str
        Markers of the umbo and the incus tip (carried by the MIC) and of the
        footplate centre (carried by the stapes).

    Returns
    -------
    dict
        ``piston_share`` (0-1, None when the stapes is still; "still" is
        below :data:`STILL_RTOL` of the largest motion, rotations counted
        times the hinge length): ``P / (P + R)`` with P the footplate centre's
        displacement along y and R the largest y displacement of the
        elliptical rim (half-axes a along x, b along z, in the footplate's
        plane y = y_KAR) from the rocking alone, ``(gamma x - alpha z)`` over
        ``(x/a)^2 + (z/b)^2 = 1``; both are peak values over a cycle of the
        complex shape (magnitudes, for a real shape simply ``|.|``), so the
        share is independent of the phase normalization. 1 = pure piston,
        0 = pure rocking about the footplate centre.
        ``footplate_piston``, ``footplate_rocking`` (P and R, in the shape's
        units), ``rim_half_axes_m`` ([a, b]) and ``rim_half_axes_source``.
        ``screw_axis``: the MIC's instantaneous screw axis of the real part of
        the shape after :func:`normalize_shape` (the motion at the instant
        the largest component peaks), see :func:`screw_axis`, against the
        hinge; its distances renamed ``distance_<hinge[0]>_m``,
        ``distance_<hinge[1]>_m``.
        ``lever_ratio_dynamic``: peak displacement of the umbo over that of
        the incus tip (3-D, both carried by the MIC; magnitudes, i.e. peak
        over a cycle, phase-independent); None when the incus tip is still.
        The screw axis's entries are None when the MIC is still or only
        translates.
        ``lever_ratio_geometric``: :func:`pipeline.dynamics.assembly.lever_ratio` of the
        markers (distances from the hinge line), for comparison.
        ``label``: "stapes piston + MIC hinge about KH5-KA1" when
        ``piston_share >= PISTON_SHARE_MIN``, the axis angle
        ``<= HINGE_ANGLE_MAX_DEG`` and ``distance_relative <=
        HINGE_DISTANCE_MAX``; else a short description of what it is.
    """
    shape = normalize_shape(shape)
    if shape.shape != (assembly.N_COORDINATES,):
        raise ValueError(f"a mode shape has {assembly.N_COORDINATES} components, got shape {shape.shape}")
    points, centers = _geometry(model_input, (*hinge, umbo, incus_tip, footplate))
    length = float(np.linalg.norm(points[hinge[1]] - points[hinge[0]]))
    # m and rad made comparable: a rotation moves a point at the hinge length by
    # theta * length. A body moving less than STILL_RTOL of the largest motion
    # so measured is still (its "axis" or "share" would be rounding noise).
    rotations = np.array([unit == "rad" for unit in assembly.COORDINATE_UNITS])
    still = STILL_RTOL * np.abs(shape * np.where(rotations, length, 1.0)).max()

    # Footplate: piston at its centre against rocking of its rim.
    carried = assembly.body_point_jacobian("stapes", centers["stapes"], points[footplate]) @ shape
    alpha, gamma = shape[7], shape[8]
    a, b = float(footplate_half_length_m), float(footplate_half_width_m)
    # y displacement of a rim point (x, z) relative to the centre is gamma x - alpha z.
    piston = abs(carried[1])
    rocking = peak_amplitude([gamma * a, -alpha * b])
    piston_share = piston / (piston + rocking) if piston + rocking > still else None

    # MIC: screw axis of the real motion after the phase normalization.
    mic_moves = np.abs(shape[0:3]).max() + length * np.abs(shape[3:6]).max() > still
    # A still MIC gets no axis (all None) rather than one through rounding noise.
    real = shape.real if mic_moves else np.zeros(assembly.N_COORDINATES)
    axis = screw_axis(real[0:3], real[3:6], centers["MIC"], points[hinge[0]], points[hinge[1]])
    axis[f"distance_{hinge[0]}_m"] = axis.pop("distance_from_m")
    axis[f"distance_{hinge[1]}_m"] = axis.pop("distance_to_m")

    def displacement(name: str):
        return (assembly.body_point_jacobian("MIC", centers["MIC"], points[name]) @ shape)[:3]

    umbo_motion, tip_motion = peak_amplitude(displacement(umbo)), peak_amplitude(displacement(incus_tip))
    dynamic = umbo_motion / tip_motion if tip_motion > still else None
    geometric = assembly.lever_ratio(
        {name: points[name] for name in (*hinge, umbo, incus_tip)},
        axis_from=hinge[0],
        axis_to=hinge[1],
        umbo=umbo,
        incus_tip=incus_tip,
    )["ratio"]
    return {
        "piston_share": None if piston_share is None else float(piston_share),
        "footplate_piston": float(piston),
        "footplate_rocking": float(rocking),
        "rim_half_axes_m": [a, b],
        "rim_half_axes_source": (
            "default: human footplate 3.0 x 1.4 mm"
            if (a, b) == (FOOTPLATE_HALF_LENGTH_M, FOOTPLATE_HALF_WIDTH_M)
            else "parameter"
        ),
        "screw_axis": axis,
        "lever_ratio_dynamic": None if dynamic is None else float(dynamic),
        "lever_ratio_geometric": float(geometric),
        "label": _label(piston_share, axis, hinge, mic_moves),
    }


def _label(piston_share: float | None, axis: dict, hinge: tuple[str, str], mic_moves: bool):
    hinge_name = f"{hinge[0]}-{hinge[1]}"
    piston = piston_share is not None and piston_share >= PISTON_SHARE_MIN
    stapes = "stapes piston" if piston else ("stapes rocking" if piston_share is not None else "stapes still")
    if not mic_moves:
        mic = "MIC still"
    elif axis["direction"] is None:
        mic = "MIC translation"
    elif axis["angle_to_reference_deg"] <= HINGE_ANGLE_MAX_DEG and axis["distance_relative"] <= HINGE_DISTANCE_MAX:
        mic = f"MIC hinge about {hinge_name}"
    else:
        mic = (
            f"MIC rotation {axis['angle_to_reference_deg']:.0f} deg from {hinge_name}, "
            f"{axis['distance_relative']:.2g} x its length away"
        )
    return f"{stapes} + {mic}"
