"""Independent estimates of the frame and the landmarks, how far they disagree, and whether the frame is credible.

Every frame axis and every one of the eight landmarks has two estimates made
by different rules (:mod:`pipeline.anatomy.chain`,
:mod:`pipeline.anatomy.frame`, :mod:`pipeline.anatomy.landmark_rules`):

==================  ==========================================  ==========================================
item                estimate 1 (used)                            estimate 2
==================  ==========================================  ==========================================
y, piston axis      footplate-plane normal (fitted in a cone)    stapes head (incus contact) -> far-end centroid
x, footplate line   long axis of the plate's faces               long axis of the far-end slab's faces
KAR                 centroid of the plate's faces                centroid of the far-end slab (in the plane)
KH7, umbo           malleus point farthest from the incus joint  malleus end of the MIC's least-inertia axis
KAS                 incus-side contact patch (the joint rule)    stapes-side contact centre (the head)
KH4                 most medial point of the malleus' exact      most medial vertex of the malleus' vertex
                    section at LP's height                       slab at LP's height, second directions
KH5                 most anterior point of that section          most anterior vertex of that slab
KH6                 most lateral point of the section at the     most lateral vertex of the slab at the
                    neck, the smallest-area section              neck, the narrowest slab (RMS width)
KA1                 most posterior incus vertex                  incus vertex farthest from both its joints
                                                                 (fused MIC: most posterior in the second
                                                                 directions)
KS2                 most posterior point of the stapes' section  most posterior vertex of the stapes' slab at
                    at the smallest-area neck                    the narrowest level, second directions
ear side            chirality of the chain                       handedness of the landmarks (earside.py)
==================  ==========================================  ==========================================

The *second directions* (:func:`pipeline.anatomy.landmark_rules.second_directions`)
are medial = the stapes' head -> far-end axis (not the footplate normal),
superior from the second umbo estimate to the MIC's centre of mass, and
posterior signed by the stapes-side contact centre (not KAS); LP is the
malleus vertex most lateral along that medial. A *vertex slab* is the mesh
vertices within half a slab thickness (the bone's mean edge, at least 1 % of
its length) of the plane, of the face-connected band component nearest the
point followed (:func:`pipeline.anatomy.landmark_rules.band_points`), not the
exact crossings of a section; a neck by width is the slab of least RMS
distance from its centroid, not of least area. So a wrong footplate normal,
a wrong umbo, a sectioning fault or a neck that is a thin fin moves one
estimate and not the other. KA1's second estimate uses no direction at all:
the short process' tip is the incus point farthest from the incudomallear
joint and the stapes head both (the incus' third extremity), so a fragment
behind the incus body, or a posterior direction that is off, splits the two.
Estimate 2 of the suggested kind for KA1 (most posterior in the second
directions) picks the same vertex on openear-alpha, but a stray island
posterior of the incus takes both rules' extreme alike; the joints' rule does
not follow it (``tests/test_anatomy_chain.py``).

Where hand landmarks set the frame (:func:`pipeline.anatomy.frame.hand_frame`)
the same construction is made from the rules' points, and the two frames are
compared like with like: origin (mm), y and x (degrees).

Tolerances (:data:`TOLERANCES`) are a base, chosen from anatomy and from the
measured spread on openear-alpha, plus the mesh's resolution where the
estimate can only be as good as it: a length tolerance adds the bone's mean
edge length (malleus, incus or stapes: the landmark's bone; the MIC's where
fused), an angle tolerance ``atan(edge / length)`` of the stapes. Measured
(2026-12-21) on openear-alpha (edges 0.166, 0.175, 0.136 mm) and on
openear-alpha-ct (stage 03, 0.058, 0.062, 0.032 mm): KH4 0.300 / 0.305 mm
(tolerance 0.67 / 0.56), KH5 0.241 / 0.152, KH6 0.181 / 0.054 (0.77 / 0.66), KA1 0.141 /
0.099 (0.68 / 0.56), KS2 0.186 / 0.167 (0.54 / 0.43); both stay credible.

============================  =====  ==============================================================
entry                         base   why
============================  =====  ==============================================================
y: plate normal / head axis   25 deg a human stapes' long axis leans off its footplate normal (15.4 deg on
                                     openear-alpha); the crura ring's flat side is 90 deg off
x: plate / slab long axis     20 deg the footplate is an oval 2.4 x 1.1 mm: its long axis is well defined
KAR                           0.3 mm a tenth of the footplate's length (0.10 mm measured on openear-alpha)
KH7                           0.5 mm the benchmark's umbo target (0.00 mm on openear-alpha)
KAS                           0.3 mm the head's articular facet is about 1 mm across (0.19 mm measured)
KH4                           0.5 mm the tensor tympani tendon's insertion is about 1 mm across; the
                                     15 deg between the medial estimates slides the most medial point
                                     round the manubrium's root (0.30 mm alpha, 0.31 mm alpha-ct)
KH5                           0.5 mm the anterior mallear ligament's insertion, about 1 mm (0.24, 0.15 mm)
KH6                           0.6 mm the lateral mallear ligament fans out from the neck, about 1.2 mm
                                     (0.18, 0.05 mm); on a 400-600-face malleus (edge 0.39 mm) the
                                     slab's lateral vertex wanders 0.89 mm while the section's
                                     stays within 0.09 mm of the reference (robustness benchmark)
KA1                           0.5 mm the short process' tip, about 1 mm across (0.14, 0.10 mm); incus edge
KS2                           0.4 mm the stapedius insertion on the neck, the neck 0.5 mm tall on a 3.4 mm
                                     stapes (0.19, 0.17 mm)
hand vs meshes: origin        0.5 mm KAR by hand against the rules' KAR
hand vs meshes: y             15 deg KAS -> KAR by hand against the rules' KAS -> KAR
hand vs meshes: x             20 deg KA1 -> KH5 (made perpendicular to y) by hand against the rules'
ear side                      0.25   the chirality's normalized triple product (:data:`chain.CHIRALITY_MARGIN`)
============================  =====  ==============================================================

:func:`disagreement_block` builds the ``disagreement`` block of
``landmarks.json``; :func:`frame_credibility` reads it back as one-line
reasons (empty when the frame is credible), the input of the report's
``credibility.status``.
"""

import math

import numpy as np

from . import chain
from .landmarks import bone_length_mm

#: Base tolerances: (value, unit, what scales it) -- see the module docstring.
TOLERANCES = {
    "y_piston_axis": (25.0, "deg", "stapes"),
    "x_footplate_line": (20.0, "deg", "stapes"),
    "KAR": (0.3, "mm", "stapes"),
    "KH7": (0.5, "mm", "malleus"),
    "KAS": (0.3, "mm", "stapes"),
    "KH4": (0.5, "mm", "malleus"),
    "KH5": (0.5, "mm", "malleus"),
    "KH6": (0.6, "mm", "malleus"),
    "KA1": (0.5, "mm", "incus"),
    "KS2": (0.4, "mm", "stapes"),
    "hand_origin": (0.5, "mm", "stapes"),
    "hand_y": (15.0, "deg", "stapes"),
    "hand_x": (20.0, "deg", "stapes"),
}

#: What the two estimates of each entry are (one line each, for the report).
ESTIMATES = {
    "y_piston_axis": "footplate-plane normal vs stapes head (incus contact) -> far-end centroid",
    "x_footplate_line": "long axis of the footplate's faces vs of the stapes' far-end slab",
    "KAR": "footplate faces' centroid vs far-end slab's centroid, in the footplate plane",
    "KH7": "malleus point farthest from the incudomallear joint vs end of the MIC's least-inertia axis",
    "KAS": "incus-side contact patch (the joint rule) vs stapes-side contact centre",
    "KH4": "most medial point of the malleus' section at the lateral process vs of a vertex slab there, "
    "in the second directions",
    "KH5": "most anterior point of the malleus' section at the lateral process vs of a vertex slab there, "
    "in the second directions",
    "KH6": "most lateral point of the malleus' section at the smallest-area neck vs of the narrowest vertex slab, "
    "in the second directions",
    "KA1": "most posterior incus point vs incus point farthest from both its joints",
    "KS2": "most posterior point of the stapes' section at the smallest-area neck vs of the narrowest vertex slab, "
    "in the second directions",
    "hand_origin": "KAR by hand vs by the rules",
    "hand_y": "KAS -> KAR by hand vs by the rules",
    "hand_x": "KA1 -> KH5 perpendicular to y, by hand vs by the rules",
}

#: The group of ``disagreement`` each entry is written in.
GROUP = {
    "y_piston_axis": "axes_deg",
    "x_footplate_line": "axes_deg",
    "KAR": "landmarks_mm",
    "KH7": "landmarks_mm",
    "KAS": "landmarks_mm",
    "KH4": "landmarks_mm",
    "KH5": "landmarks_mm",
    "KH6": "landmarks_mm",
    "KA1": "landmarks_mm",
    "KS2": "landmarks_mm",
    "hand_origin": "hand_vs_meshes",
    "hand_y": "hand_vs_meshes",
    "hand_x": "hand_vs_meshes",
}

#: The point landmarks compared by :func:`frame_estimates` (first estimate ``placed["points"]``, second
#: ``placed["estimates"]``).
POINT_ESTIMATES = ("KH7", "KAS", "KH4", "KH5", "KH6", "KA1", "KS2")


def tolerance(name, resolution):
    """The tolerance of an entry for a specimen.

    Parameters
    ----------
    name : str
        A key of :data:`TOLERANCES`.
    resolution : dict
        Bone -> ``{"mean_edge_mm": float, "length_mm": float}``.

    Returns
    -------
    float
        mm or degrees: the base plus the bone's mean edge (lengths) or
        ``atan(edge / length)`` (angles).
    """
    base, unit, bone = TOLERANCES[name]
    edge = resolution[bone]["mean_edge_mm"]
    if unit == "mm":
        return base + edge
    return base + math.degrees(math.atan(edge / resolution[bone]["length_mm"]))


def entry(name, value, resolution):
    """One entry of the block: value, unit, tolerance, within, and what was compared."""
    limit = tolerance(name, resolution)
    unit = TOLERANCES[name][1]
    return {
        "value": float(value),
        "unit": unit,
        "tolerance": float(limit),
        "within": bool(value <= limit),
        "estimates": ESTIMATES[name],
    }


def side_record(chirality, landmark_side):
    """The side's two estimates and its status: ``sure`` when they agree and the chirality clears its margin.

    Parameters
    ----------
    chirality : dict
        :func:`pipeline.anatomy.chain.chain_chirality`.
    landmark_side : dict
        :func:`pipeline.anatomy.earside.side_from_landmarks` of the points used.

    Returns
    -------
    dict
        ``side`` (the chirality's), ``status`` ("sure"/"unsure"),
        ``confidence`` (|triple product|), ``margin``, ``chirality``,
        ``landmarks`` (the two sides), ``reason`` (one line, or None).
    """
    agree = chirality["side"] == landmark_side["side"]
    reason = None
    if chirality["unsure"]:
        reason = (
            f"ear side unsure: the chain's chirality {chirality['triple_product']:+.2f} is below the margin "
            f"{chirality['margin']:g}"
        )
    elif not agree:
        reason = (
            f"ear side unsure: the chain's chirality says {chirality['side']}, the landmarks' handedness "
            f"{landmark_side['side']} (det {landmark_side['determinant']:+.2f})"
        )
    elif landmark_side["unsure"]:
        reason = f"ear side unsure: the landmarks hardly span a frame (det {landmark_side['determinant']:+.2f})"
    return {
        "side": chirality["side"],
        "status": "unsure" if reason else "sure",
        "confidence": abs(float(chirality["triple_product"])),
        "margin": chirality["margin"],
        "chirality": chirality["side"],
        "chirality_triple_product": float(chirality["triple_product"]),
        "landmarks": landmark_side["side"],
        "landmarks_determinant": float(landmark_side["determinant"]),
        "reason": reason,
    }


def disagreement_block(values, resolution, side, plate_found=True):
    """The ``disagreement`` block of ``landmarks.json``.

    Parameters
    ----------
    values : dict
        Entry name (:data:`TOLERANCES`) -> measured disagreement (mm or deg).
    resolution : dict
        Bone -> ``{"mean_edge_mm", "length_mm"}``.
    side : dict
        :func:`side_record`.
    plate_found : bool
        False where no footplate plane was found in the cone (y is then the head axis).

    Returns
    -------
    dict
        ``landmarks_mm``, ``axes_deg``, ``hand_vs_meshes`` (name -> entry),
        ``side``, ``footplate_plane_found``, ``resolution``, ``tolerances``
        (how they scale).
    """
    block = {"landmarks_mm": {}, "axes_deg": {}, "hand_vs_meshes": {}}
    for name, value in values.items():
        block[GROUP[name]][name] = entry(name, value, resolution)
    block["side"] = side
    block["footplate_plane_found"] = bool(plate_found)
    block["resolution"] = {bone: {k: float(v) for k, v in r.items()} for bone, r in resolution.items()}
    block["tolerances"] = (
        "base (pipeline/anatomy/agreement.py TOLERANCES) plus the bone's mean edge (mm) or "
        "atan(mean edge / stapes length) (deg)"
    )
    return block


_LABEL = {
    "y_piston_axis": "piston axis",
    "x_footplate_line": "footplate long axis",
    "KAR": "footplate centre KAR",
    "KH7": "umbo KH7",
    "KAS": "incudostapedial joint KAS",
    "KH4": "tensor tympani insertion KH4",
    "KH5": "anterior mallear ligament KH5",
    "KH6": "lateral mallear ligament KH6",
    "KA1": "posterior incudal ligament KA1",
    "KS2": "stapedius insertion KS2",
}
_HAND = {"hand_origin": "origin", "hand_y": "piston axis", "hand_x": "x axis"}


def frame_credibility(landmarks_json):
    """One-line reasons why a specimen's frame and landmarks are not credible; empty when they are.

    Parameters
    ----------
    landmarks_json : dict
        The contents of stage 05's ``landmarks.json`` (its ``disagreement``
        block; a document without one, from an older stage 05, gives one
        reason).

    Returns
    -------
    list of str
        For each estimate pair beyond its tolerance, "two estimates of the
        piston axis disagree by 34.1 deg (tolerance 25.4 deg): ...", for hand
        landmarks beyond theirs "hand landmarks contradict the meshes: piston
        axis 34 deg from the meshes' estimate (tolerance 15.4 deg)", the side
        when unsure, and a missing footplate plane.
    """
    block = (landmarks_json or {}).get("disagreement")
    if block is None:
        return ["landmarks.json has no disagreement block (made by an older stage 05): rerun stage 05"]
    reasons = []
    if not block.get("footplate_plane_found", True):
        reasons.append(
            "no flat footplate at the stapes end away from the incus: the piston axis is the stapes' "
            "head -> far-end axis"
        )
    for group in ("axes_deg", "landmarks_mm"):
        for name, e in block.get(group, {}).items():
            if not e["within"]:
                reasons.append(
                    f"two estimates of the {_LABEL.get(name, name)} disagree by {e['value']:.3g} "
                    f"{e['unit']} (tolerance {e['tolerance']:.3g} {e['unit']}): {e['estimates']}"
                )
    for name, e in block.get("hand_vs_meshes", {}).items():
        if not e["within"]:
            reasons.append(
                f"hand landmarks contradict the meshes: {_HAND.get(name, name)} {e['value']:.3g} "
                f"{e['unit']} from the meshes' estimate (tolerance {e['tolerance']:.3g} {e['unit']})"
            )
    side = block.get("side") or {}
    if side.get("status") != "sure":
        reasons.append(side.get("reason") or "ear side unsure")
    return reasons


def resolution_of(meshes):
    """Bone -> ``{"mean_edge_mm", "length_mm"}`` (malleus and incus: the MIC's where fused)."""
    out = {}
    fused = "mic" in meshes
    for bone, key in (
        ("malleus", "mic" if fused else "malleus"),
        ("incus", "mic" if fused else "incus"),
        ("stapes", "stapes"),
    ):
        vertices, faces = meshes[key]
        out[bone] = {"mean_edge_mm": chain.mean_edge_mm(vertices, faces), "length_mm": bone_length_mm(vertices)}
    return out


def frame_estimates(placed, stapes_info):
    """The measured disagreements of the meshes' own estimates (mm and deg), from a placement and its stapes frame.

    Parameters
    ----------
    placed : dict
        :func:`pipeline.anatomy.landmark_rules.place`.
    stapes_info : dict
        The ``info`` of :func:`pipeline.anatomy.frame.stapes_frame`.

    Returns
    -------
    dict
        Entry name -> value.
    """
    return {
        "y_piston_axis": stapes_info["piston_axis_estimates_deg"],
        "x_footplate_line": stapes_info["x_line_estimates_deg"],
        "KAR": stapes_info["footplate_centre_estimates_mm"],
        **{
            label: float(np.linalg.norm(placed["points"][label] - placed["estimates"][label]))
            for label in POINT_ESTIMATES
        },
    }
