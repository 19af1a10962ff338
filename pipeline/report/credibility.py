"""The specimen's verdict: ``credible``, or ``suspect`` with one-line reasons (report.json ``credibility``).

A model built on a wrong anatomy prints plausible numbers; this verdict is
how the tool says it cannot vouch for them. A specimen is suspect when any
of these holds (each gives one reason, in this order):

1. the frame and landmarks: two independent estimates of a landmark or axis
   disagree beyond their tolerance, the ear side is unsure, or hand landmarks
   contradict the meshes (:func:`pipeline.anatomy.agreement.frame_credibility`,
   from stage 05's ``landmarks.json``);
2. a bone's volume or length is more than :data:`MAX_SD` standard deviations
   from its species' mean (the species table's rows with a spread; for a
   published range low-high the SD is *derived* as (high - low) / 4, said so
   in the reason);
3. a bone's mesh is too coarse for its size: fewer than
   :data:`MIN_FACES_PER_LENGTH2` faces per squared bone length, given in
   faces per mm^2;
4. the lever ratio is outside the species' plausible range
   (:data:`LEVER_RATIO_PLAUSIBLE`);
5. the MIC's inertia puts its mass farther out than the bone reaches: its
   largest radius of gyration exceeds :data:`pipeline.dynamics.bodies.GYRATION_FRACTION_MAX` times the
   umbo's distance from its centre of mass (:func:`gyration_reasons`; the
   guinea pig's Table 4.3 tensor read as a second moment fails it: 2.68 mm
   against 0.8 x 2.54 mm).

The physics record (passivity, static stability) stays where it was, in
``report.json["credibility"]``; the verdict adds ``status`` and ``reasons``
to that block.
"""

import math

from ..anatomy import agreement
from ..dynamics import bodies
from ..core import species as species_tables

#: Standard deviations from the species' mean beyond which a bone's volume or length makes the specimen suspect.
MAX_SD = 4.0

#: Faces per squared bone length below which a mesh is too coarse for its landmarks. 100 faces per L^2 is a mean
#: triangle edge of about L / 6.6 (an equilateral triangle of area L^2 / 100): the stapes (3.4 mm) with fewer
#: than about 8.7 faces per mm^2, a human malleus (8 mm) with fewer than 1.6 per mm^2.
MIN_FACES_PER_LENGTH2 = 100.0

#: The lever ratio's plausible range per species: a factor 1.5 either way of the species' sourced dynamic lever
#: ratio (human 1.3, JASA 41:1220, 1967; guinea pig 2.0, Mossbauer measurement), both in the species tables. This
#: band is the project's plausibility argument, not a measured spread: the published values have none.
LEVER_RATIO_PLAUSIBLE = {"human": (1.3 / 1.5, 1.3 * 1.5), "guinea-pig": (2.0 / 1.5, 2.0 * 1.5)}


def range_sd(row):
    """The row's SD and whether it is derived: ``sd`` as published, (high - low) / 4 for a range, else None."""
    if row.get("sd") is not None:
        return float(row["sd"]), False
    if row.get("low") is not None and row.get("high") is not None and row.get("tolerance") == "range":
        return (float(row["high"]) - float(row["low"])) / 4.0, True
    return None, False


def species_range_reasons(rows, volumes_mm3, lengths_mm):
    """Reasons for a bone's volume or length beyond :data:`MAX_SD` SDs of its species' mean.

    Parameters
    ----------
    rows : list of dict
        The species' validation rows (:func:`pipeline.core.species.validation_rows`).
    volumes_mm3, lengths_mm : dict or None
        Bone -> the specimen's value.

    Returns
    -------
    list of str
    """
    reasons = []
    measured = {
        "volume_mm3": (volumes_mm3 or {}, "volume", "mm^3"),
        "bone_length_mm": (lengths_mm or {}, "length", "mm"),
    }
    for row in rows:
        if row["quantity"] not in measured or row.get("mean") is None:
            continue
        values, what, unit = measured[row["quantity"]]
        value = values.get(row.get("bone"))
        sd, derived = range_sd(row)
        if value is None or not sd:
            continue
        z = (float(value) - float(row["mean"])) / sd
        if abs(z) > MAX_SD:
            spread = (
                f"derived SD {sd:.3g} {unit} = ({row['high']:g} - {row['low']:g}) / 4"
                if derived
                else f"SD {sd:.3g} {unit}"
            )
            reasons.append(
                f"{row['bone']} {what} {value:.3g} {unit} is {z:+.1f} SD from the species' mean "
                f"{row['mean']:g} {unit} ({spread}; more than {MAX_SD:g} SD)"
            )
    return reasons


def resolution_reasons(meshes):
    """Reasons for a bone mesh too coarse for its size.

    Parameters
    ----------
    meshes : dict
        Bone -> ``{"faces": int, "area_mm2": float, "length_mm": float}``.

    Returns
    -------
    list of str
    """
    reasons = []
    for bone, m in meshes.items():
        if not (m.get("area_mm2") and m.get("length_mm")):
            continue
        density = m["faces"] / m["area_mm2"]
        needed = MIN_FACES_PER_LENGTH2 / m["length_mm"] ** 2
        if density < needed:
            reasons.append(
                f"{bone} mesh too coarse for its size: {m['faces']} faces on {m['area_mm2']:.3g} mm^2 "
                f"= {density:.3g} faces per mm^2, under the {needed:.3g} that a {m['length_mm']:.3g} mm "
                f"bone needs ({MIN_FACES_PER_LENGTH2:g} per squared length)"
            )
    return reasons


def lever_ratio_reasons(species, ratio):
    """A reason when the lever ratio lies outside the species' plausible range (:data:`LEVER_RATIO_PLAUSIBLE`)."""
    if species not in LEVER_RATIO_PLAUSIBLE or ratio is None:
        return []
    low, high = LEVER_RATIO_PLAUSIBLE[species]
    if not math.isfinite(ratio) or not low <= ratio <= high:
        return [
            f"lever ratio {ratio:.3g} is outside the {species} plausible range {low:.3g}-{high:.3g} "
            "(a factor 1.5 about the sourced dynamic lever ratio)"
        ]
    return []


def gyration_reasons(model_input, body="MIC", landmark="KH7"):
    """A reason when a body's inertia puts its mass farther out than its own landmark reaches.

    The largest radius of gyration against ``GYRATION_FRACTION_MAX`` times the
    distance from the body's centre of mass to ``landmark`` (the umbo, the MIC's
    farthest landmark; :func:`pipeline.dynamics.bodies.gyration_reach`). Read
    from the model input (SI), so it judges the bodies whatever their source:
    the seed's Table 4.3 reading or the meshes.
    """
    if not bodies.gyration_exceeds_reach(model_input, body, landmark):
        return []
    radius_mm, reach_mm = bodies.gyration_reach(model_input, body, landmark)
    return [
        f"the {body}'s largest radius of gyration {radius_mm:.3g} mm is more than {bodies.GYRATION_FRACTION_MAX:g} "
        f"times the distance {reach_mm:.3g} mm of {landmark} from its centre of mass: its inertia puts mass "
        "farther out than the bone reaches"
    ]


def verdict(reasons):
    """``{"status": "credible" | "suspect", "reasons": [...]}`` from the reasons, in order."""
    reasons = [str(r) for r in reasons]
    return {"status": "suspect" if reasons else "credible", "reasons": reasons}


def specimen_reasons(
    landmarks_json, species, rows, volumes_mm3=None, lengths_mm=None, meshes=None, lever_ratio=None, model_input=None
):
    """Every reason a specimen is suspect, in the order of the module docstring.

    Parameters
    ----------
    landmarks_json : dict or None
        Stage 05's ``landmarks.json`` (None for a specimen without meshes: no frame to doubt).
    species : str
    rows : list of dict
        The species' validation rows.
    volumes_mm3, lengths_mm : dict, optional
        Bone -> value.
    meshes : dict, optional
        Bone -> ``{"faces", "area_mm2", "length_mm"}`` (:func:`resolution_reasons`).
    lever_ratio : float, optional
    model_input : dict, optional
        The model input (SI), for :func:`gyration_reasons`.

    Returns
    -------
    list of str
    """
    reasons = list(agreement.frame_credibility(landmarks_json)) if landmarks_json is not None else []
    reasons += species_range_reasons(rows, volumes_mm3, lengths_mm)
    reasons += resolution_reasons(meshes or {})
    reasons += lever_ratio_reasons(species, lever_ratio)
    reasons += gyration_reasons(model_input) if model_input is not None else []
    return reasons


def specimen_verdict(landmarks_json, species_name, bones, lengths_mm, repaired, lever_ratio, model_input=None):
    """:func:`verdict` of :func:`specimen_reasons` from what stage 07 read.

    ``bones`` is stage 05's bone records (or None), ``repaired`` stage 03's
    ``report.json`` ``bones`` (faces and area of each repaired bone, or None);
    a specimen without meshes (gp-seed) is judged on its lever ratio alone.
    """
    meshes = {}
    if repaired and lengths_mm:
        for bone, entry in repaired.items():
            if bone in lengths_mm:
                meshes[bone] = {
                    "faces": entry["faces_out"],
                    "area_mm2": entry["after"]["area_mm2"],
                    "length_mm": lengths_mm[bone],
                }
    volumes = {bone: record.get("volume_mm3") for bone, record in (bones or {}).items()}
    reasons = specimen_reasons(
        landmarks_json,
        species_name,
        species_tables.validation_rows(species_name),
        volumes,
        lengths_mm,
        meshes,
        lever_ratio,
        model_input,
    )
    return verdict(reasons)


def frame_agreement(record, recorded):
    """Stage 07's block of stage 05's ``landmarks.json`` (``recorded``: its path as the report names it).

    The frame, the disagreement block and its reasons
    (:func:`pipeline.anatomy.agreement.frame_credibility`).
    """
    return {
        "frame": record.get("frame"),
        "disagreement": record.get("disagreement"),
        "reasons": agreement.frame_credibility(record),
        "record": recorded,
    }
