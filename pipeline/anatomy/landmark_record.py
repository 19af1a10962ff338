"""Stage 05's model frame, chosen from the landmarks or the meshes, and the record of its landmarks.

:func:`chosen_frame` is the frame (:func:`pipeline.anatomy.frame.hand_frame` or
:func:`pipeline.anatomy.frame.model_frame`, as ``[frame]`` says); :func:`landmark_record`
is ``landmarks.json``: where the points come from, their quality, the warnings, the
rules' points beside, and how far the estimates of the frame disagree. The file
wrapper is :mod:`pipeline.stages.inertia`.
"""

import numpy as np

from ..core.errors import InputError
from ..mesh.distance import closest_points_on_mesh
from . import agreement, earside, frame, landmark_rules, landmarks


#: The ``[frame]`` table's defaults (pipeline/core/specimen.py holds the same).
FRAME_DEFAULTS = {"from": "auto", "origin": "KAR", "piston": ["KAS", "KAR"], "anterior": ["KA1", "KH5"]}


def frame_from_points(frame_spec, landmarks_path):
    """True when the landmarks set the frame: ``[frame] from = "landmarks"``, or ``"auto"`` with a hand-placed file."""
    spec = {**FRAME_DEFAULTS, **(frame_spec or {})}
    return spec["from"] == "landmarks" or (spec["from"] == "auto" and landmarks_path is not None)


def chosen_frame(points, stapes, frame_spec=None, landmarks_path=None):
    """The model frame of stage 05: from the landmarks (:func:`pipeline.anatomy.frame.hand_frame`) or the meshes.

    Parameters
    ----------
    points : dict
        The landmarks used (mesh coordinates, mm).
    stapes : tuple
        :func:`pipeline.anatomy.frame.stapes_frame` of the stapes.
    frame_spec : dict, optional
        ``[frame]``: ``from`` ("auto", "landmarks", "meshes"), ``origin``,
        ``piston``, ``anterior`` (labels).
    landmarks_path : optional
        The hand-placed file, when there is one.

    Returns
    -------
    origin_mm, rotation, info
        ``info["frame_from"]`` is "landmarks" or "meshes"; from the meshes it
        is the stapes frame's with ``x_sign``.
    """
    spec = {**FRAME_DEFAULTS, **(frame_spec or {})}
    if frame_from_points(spec, landmarks_path):
        origin, rotation, info = frame.hand_frame(
            points, spec["origin"], tuple(spec["piston"]), tuple(spec["anterior"]), source=landmarks_path
        )
        plate = stapes[2]
        meshes_y = np.asarray(stapes[1][1])
        info = {
            **info,
            "frame_from": "landmarks",
            "y_to_footplate_normal_deg": float(np.degrees(np.arccos(np.clip(rotation[1] @ meshes_y, -1, 1)))),
            "footplate_area_mm2": plate["footplate_area_mm2"],
            "footplate_length_mm": plate["footplate_length_mm"],
            "footplate_width_mm": plate["footplate_width_mm"],
            "plane_rms_mm": plate["plane_rms_mm"],
        }
        return origin, rotation, info
    origin, rotation, info = frame.model_frame(None, None, points["KH5"], stapes=stapes)
    return origin, rotation, {**info, "frame_from": "meshes"}


def landmark_record(points, placed, meshes, source, frame_spec=None, frame_info=None):
    """``landmarks.json``: where the points come from, their quality figures, the warnings, the rules' points beside.

    Parameters
    ----------
    points : dict
        The landmarks used (mesh coordinates, mm).
    placed : dict
        :func:`pipeline.anatomy.landmark_rules.place` of the same meshes.
    meshes : dict
        Bone -> (vertices_mm, faces).
    source : dict
        ``kind`` ("hand-placed" or "placed by rules") and the file or rules.
    """
    fused = "mic" in meshes
    bone_of = {
        label: ("mic" if fused and bone in ("malleus", "incus") else bone)
        for label, bone in landmarks.BONE_OF_LABEL.items()
    }
    if source["kind"] == "placed by rules":
        quality, warnings = placed["quality"], list(placed["warnings"])
    else:
        quality, warnings = {}, []
        for label, point in points.items():
            _, distance = closest_points_on_mesh(point, *meshes[bone_of[label]])
            quality[label] = {"distance_to_surface_mm": float(distance)}
            if distance > 0.2:
                warnings.append(
                    f"{label}: the hand-placed point is {distance:.2f} mm off the {bone_of[label]}'s surface"
                )
    try:
        side = earside.side_from_landmarks(points)
    except ValueError as error:
        raise InputError(source.get("file") if isinstance(source, dict) else None, str(error)) from None
    stapes_info = placed["stapes_frame"][2]
    values = agreement.frame_estimates(placed, stapes_info)
    hand = source["kind"] == "hand-placed"
    if hand:
        spec = {**FRAME_DEFAULTS, **(frame_spec or {})}
        construct = (spec["origin"], tuple(spec["piston"]), tuple(spec["anterior"]))
        by_hand = frame.hand_frame(points, *construct, source=source.get("file"))
        by_rules = frame.hand_frame(placed["points"], *construct)
        apart = frame.frame_difference(by_hand, by_rules)
        values.update(hand_origin=apart["origin_mm"], hand_y=apart["y_deg"], hand_x=apart["x_deg"])
    side_status = agreement.side_record(placed["chirality"], side)
    block = agreement.disagreement_block(
        values, agreement.resolution_of(meshes), side_status, plate_found=stapes_info["plate_normal_found"]
    )
    reasons = agreement.frame_credibility({"disagreement": block})
    frame_summary = {
        key: value
        for key, value in (frame_info or {}).items()
        if key in ("frame_from", "method", "y_to_footplate_normal_deg", "x_sign")
    }
    return {
        "source": source,
        "units": "mm, mesh coordinates (LPS)",
        "points_mm": {label: np.asarray(p, dtype=float).tolist() for label, p in points.items()},
        "quality": quality,
        "warnings": warnings,
        "rules_points_mm": {label: p.tolist() for label, p in placed["points"].items()},
        "distance_to_rules_mm": {
            label: float(np.linalg.norm(np.asarray(points[label]) - placed["points"][label]))
            for label in landmarks.LABELS
        },
        "lever_ratio": landmarks.lever_ratio(points),
        "side": side,
        "side_status": side_status["status"],
        "side_confidence": side_status["confidence"],
        "frame": {
            **frame_summary,
            "meshes_estimates": {
                "head_mm": stapes_info["head_mm"],
                "far_centroid_mm": stapes_info["far_centroid_mm"],
                "axis_head_to_far": stapes_info["axis_head_to_far"],
                "footplate_normal": np.asarray(placed["stapes_frame"][1][1]).tolist(),
                "footplate_centre_mm": np.asarray(placed["stapes_frame"][0]).tolist(),
                "method": stapes_info["method"],
            },
        },
        "disagreement": block,
        "frame_reasons": reasons,
        "directions": {name: v.tolist() for name, v in placed["directions"].items()},
        "levels_mm": placed["levels"],
        "rules": placed["rules"],
    }


def markups_descriptions(source):
    """The descriptions of stage 05's ``landmarks.mrk.json``, as :func:`pipeline.anatomy.markups.write_markups`
    takes them: ``description`` of the file and ``descriptions`` of each point (None for hand-placed points)."""
    if source["kind"] == "hand-placed":
        description = (
            f"Hand-placed landmarks from {source['file']} (the specimen folder's file takes precedence over the rules)"
        )
        return {"description": description, "descriptions": None}
    description = (
        "Placed by the rules of pipeline/anatomy/landmark_rules.py on the repaired bones of stage 03, not by an anatomist; "
        "review in 3D Slicer over the STL files of outputs/<specimen>/03_repair (LPS, mm)"
    )
    descriptions = {
        label: f"{landmarks.ELEMENT_OF_LABEL[label]}; rule: {landmark_rules.RULES[label]}" for label in landmarks.LABELS
    }
    return {"description": description, "descriptions": descriptions}
