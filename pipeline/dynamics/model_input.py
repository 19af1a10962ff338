"""The model input of docs/design.md from bodies, markers and a specimen's settings (the pure part of stage 06).

:func:`build_model_input` puts together the bodies (stage 05's, or the seed's
Table 4.3 in the readings a specimen selects, :func:`table_4_3_bodies`), the
markers in the model frame (:func:`markers_in_model_m`, mm to m), the force
elements of the parameter set (mirrored for the other ear, :func:`ear_side`),
the cochlear load and the excitation (:func:`acoustics`), with the checks
that keep a species' constants to its own specimens
(:func:`species_mismatch`); its file wrapper :mod:`pipeline.stages.model`
checks x anterior on the landmarks first (:func:`check_x_anterior`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..anatomy import earside, frame
from ..core import seed, species, units
from ..core.errors import warn
from . import excitation as excitations
from . import parameters

if TYPE_CHECKING:
    import os
    from collections.abc import Sequence

    from ..core.specimen import Specimen

#: Labels the model needs (docs/design.md, Landmarks and force elements).
LABELS = ("KH4", "KH5", "KH6", "KA1", "KAS", "KS2", "KAR", "KH7")


def parameter_set_for(specimen: Specimen) -> str:
    """``[model] parameters``; ``auto`` is Table 4.6 for guinea pigs and the human set otherwise."""
    name = specimen.section("model")["parameters"]
    if name == "auto":
        return "table-4.6" if specimen.settings["species"] == "guinea-pig" else "human-x6"
    return name


def markers_in_model_m(landmarks_mm: dict, frame_document: dict | None = None) -> dict[str, list[float]]:
    """Landmarks (mm) to model-frame markers in m (through stage 05's frame when given)."""
    markers = {}
    for label in LABELS:
        point = np.asarray(landmarks_mm[label], dtype=float)
        if frame_document is not None:
            point = frame.to_model(
                point, np.asarray(frame_document["origin_mm"]), np.asarray(frame_document["rotation_rows_xyz_in_mesh"])
            )
        markers[label] = units.mm_to_m(point).tolist()
    return markers


def table_4_3_bodies(readings: dict[str, str], centers_mm: dict) -> dict:
    """The model bodies of Table 4.3 (SI) in the given readings, with centres of gravity (mm, model frame)."""
    bodies = {}
    tables = seed.table_4_3(
        mic_tensor=readings["mic_tensor"], stapes_tensor=readings["stapes_tensor"], stapes_mass=readings["stapes_mass"]
    )
    for name, (mass_kg, inertia_kg_m2) in tables.items():
        if name not in centers_mm:
            raise ValueError(f"[model.centers_of_mass_mm]: no centre of gravity for {name}")
        center = np.asarray(centers_mm[name], dtype=object)
        if center.shape != (3,) or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in center):
            raise ValueError(f"[model.centers_of_mass_mm] {name} must be three numbers (mm)")
        bodies[name] = {
            "mass": mass_kg,
            "center_of_mass": units.mm_to_m(center.astype(float)).tolist(),
            "inertia": np.asarray(inertia_kg_m2).tolist(),
        }
    return bodies


def model_provenance(specimen: Specimen, body_source: str, landmarks: str, landmarks_source: dict) -> dict:
    """The model input's ``provenance``: the specimen, its bodies, parameter set and landmarks (recorded path)."""
    settings = specimen.section("model")
    return {
        "specimen": specimen.name,
        "species": specimen.settings["species"],
        "bodies": body_source,
        "bodies_from_seed": settings["bodies"] == "table-4.3",
        "parameters": parameter_set_for(specimen),
        "landmarks": landmarks,
        "landmarks_frame": settings["landmarks_frame"],
        "landmarks_source": landmarks_source,
    }


def table_4_3_source(readings: dict[str, str]) -> str:
    """The provenance of Table 4.3's bodies in the given readings."""
    return (
        "seed Table 4.3 (readings: MIC tensor "
        + readings["mic_tensor"]
        + ", stapes tensor "
        + readings["stapes_tensor"]
        + ", stapes mass "
        + readings["stapes_mass"]
        + "); centres of gravity from specimen.toml (estimates)"
    )


def record_measured_footplate(document: dict, area_mm2: float | None) -> None:
    """Record stage 05's measured footplate area in the model input's acoustics (nothing when None).

    Recorded beside the species' area, never used for it: the flat end face stage 05 found is a
    segmentation's footplate (cone-beam CT blurs its rim), the species value a measured mean.
    """
    if area_mm2 is not None:
        document["acoustics"]["footplate_area_measured_mm2"] = float(area_mm2)
        document["acoustics"]["sources"]["footplate_area_measured_mm2"] = (
            "stage 05 frame: the stapes mesh's flat end face (for reference; the model uses footplate_area_mm2)"
        )


def stage_parameters(document: dict, fit_settings: dict | None) -> dict:
    """The manifest's parameters of stage 06 for a model input and the fit's settings (None: no fit)."""
    return {
        "parameters": document["provenance"]["parameters"],
        "excitation": document["excitation"]["amplitude_source"],
        "ear": document["ear"]["side"],
        "readings": document["readings"],
        "fit": None if fit_settings is None else {k: fit_settings[k] for k in ("free", "hold_out", "n_starts")},
    }


def ear_side(setting: str, markers: dict, source: os.PathLike | str | None = None, quiet: bool = False) -> dict:
    """The ear side of the specimen: the setting, or (``auto``) from the landmarks' handedness.

    Parameters
    ----------
    setting : {"auto", "left", "right"}
    markers : dict
        Label -> (3,) position in right-handed coordinates (mesh or model frame).

    Returns
    -------
    dict
        ``side``, ``decided_by`` ("specimen.toml" or "landmarks"), ``how``
        (one line), ``landmarks_say`` (the side the landmarks give),
        ``unsure`` (bool).
    """
    if setting not in ("auto",) + earside.SIDES:
        raise ValueError(f"[model] ear must be 'auto', 'left' or 'right', got {setting!r}")
    found = earside.side_from_landmarks(markers)
    if setting == "auto":
        return {
            "side": found["side"],
            "decided_by": "landmarks",
            "how": found["how"],
            "landmarks_say": found["side"],
            "unsure": found["unsure"],
        }
    if setting != found["side"] and not quiet:
        warn(f"[model] ear = {setting!r}, but the landmarks' handedness says {found['side']} ({found['how']})", source)
    return {
        "side": setting,
        "decided_by": "specimen.toml",
        "how": f"[model] ear = {setting!r}",
        "landmarks_say": found["side"],
        "unsure": found["unsure"],
    }


#: The species each parameter set and the seed's bodies were made for.
SET_SPECIES = {"table-4.6": "guinea-pig", "human-x6": "human"}


def species_mismatch(specimen_species: str, parameter_set: str, bodies_from_seed: bool) -> str | None:
    """A one-line warning when a specimen gets another species' parameters or bodies, else None."""
    problems = []
    made_for = SET_SPECIES.get(parameter_set)
    if made_for and made_for != specimen_species:
        problems.append(f"the parameter set {parameter_set!r} (a {made_for}'s)")
    if bodies_from_seed and specimen_species != "guinea-pig":
        problems.append("the bodies of the seed's Table 4.3 (a guinea pig's)")
    if not problems:
        return None
    return f"this {specimen_species} specimen gets another species' values, as specimen.toml asks: " + " and ".join(
        problems
    )


def check_x_anterior(markers: dict) -> None:
    """The model frame's x must point anterior (KA1 -> KH5), the sense the parameter sets assume.

    Not the criterion of :func:`pipeline.anatomy.frame.model_frame` (origin ->
    KH5 has x > 0), on purpose. For markers in stage 05's frame that one holds
    by construction, so checking it again would test nothing; and markers
    given in the model frame (``[model] landmarks_frame = "model"``) have no
    footplate centre found from a mesh to measure from. What the parameter sets
    assume is the sense of the hinge axis KA1 -> KH5 (the axis of the lever
    ratio and of the elements' directions), which this checks: it fails where
    the landmarks put KA1 anterior of KH5 along x, i.e. where they and the
    frame disagree. On the shipped specimens KA1 lies posterior of the
    footplate centre and KH5 anterior, so both criteria hold.
    """
    anterior = np.asarray(markers["KH5"], dtype=float) - np.asarray(markers["KA1"], dtype=float)
    if not anterior[0] > 0:
        raise ValueError(
            "the model frame's x does not point anterior (KA1 -> KH5 has x <= 0): the landmarks and the frame disagree"
        )


def acoustics(
    specimen_species: str, settings: dict, spl_db: float | None = None, tm_area_mm2: float | None = None
) -> dict:
    """Effective TM area, SPL, footplate area and cochlear resistance: settings over the species table.

    Returns
    -------
    dict
        ``tm_area_effective_mm2``, ``spl_db`` (None with ``table-4.7``),
        ``footplate_area_mm2`` and ``cochlear_resistance_pa_s_per_m3`` (None
        where neither the settings nor the species give one), and
        ``sources`` naming where each came from.
    """

    def pick(name: str, given: float | None):
        if given is not None:
            return float(given), "specimen.toml [model] / command line"
        value = species.constant(specimen_species, name)
        record = species.constant_record(specimen_species, name)
        return value, (
            None if record is None else f"species table {specimen_species}: " + ", ".join(record.get("sources", []))
        )

    tm_area, tm_source = pick(
        "tm_area_effective_mm2", tm_area_mm2 if tm_area_mm2 is not None else settings["tm_area_mm2"]
    )
    if tm_area is None:
        raise ValueError(
            f"no effective tympanic-membrane area for species {specimen_species!r}: set [model] tm_area_mm2"
        )
    if not tm_area > 0:
        raise ValueError(f"[model] tm_area_mm2 must be positive, got {tm_area:g}")
    spl, spl_source = pick("default_spl_db", spl_db if spl_db is not None else settings["spl_db"])
    footplate, footplate_source = pick("footplate_area_mm2", settings["footplate_area_mm2"])
    resistance, resistance_source = pick("cochlear_resistance_pa_s_per_m3", settings["cochlear_resistance_pa_s_per_m3"])
    for name, value in (("footplate_area_mm2", footplate), ("cochlear_resistance_pa_s_per_m3", resistance)):
        if value is not None and not value > 0:
            raise ValueError(f"[model] {name} must be positive, got {value:g}")
    return {
        "tm_area_effective_mm2": tm_area,
        "spl_db": spl,
        "footplate_area_mm2": footplate,
        "cochlear_resistance_pa_s_per_m3": resistance,
        "sources": {
            "tm_area_effective_mm2": tm_source,
            "spl_db": spl_source,
            "footplate_area_mm2": footplate_source,
            "cochlear_resistance_pa_s_per_m3": resistance_source,
        },
    }


def build_model_input(
    bodies: dict,
    markers: dict,
    settings: dict,
    specimen_species: str,
    readings: dict[str, str],
    provenance: dict,
    spl_db: float | None = None,
    tm_area_mm2: float | None = None,
    source: os.PathLike | str | None = None,
    quiet: bool = False,
) -> dict:
    """The model input from bodies and markers already in the model frame (SI): the pure part of stage 06.

    Parameters
    ----------
    bodies : dict
        ``MIC`` and ``stapes``: ``mass`` (kg), ``center_of_mass`` (m),
        ``inertia`` (kg*m^2), model frame.
    markers : dict
        The eight labels -> (3,) m, model frame.
    settings : dict
        The ``[model]`` section of specimen.toml (defaults filled in).
    specimen_species : str
    readings : dict
        Every reading's option (:func:`pipeline.core.seed.validated_readings`).
    provenance : dict
        Kept as the document's ``provenance``; ``parameters`` names the set.

    quiet : bool
        No warnings (the as-printed variants of stage 06 repeat the main model's).

    Returns
    -------
    dict
        The model input, with ``ear``, ``readings``, ``acoustics`` and
        ``cochlear_load`` beside the four keys of the contract.
    """
    side = ear_side(settings["ear"], markers, source, quiet=quiet)
    if settings["parameters_ear"] not in earside.SIDES:
        raise ValueError(f"[model] parameters_ear must be 'left' or 'right', got {settings['parameters_ear']!r}")
    mirror = earside.needs_mirror(side["side"], settings["parameters_ear"])
    elements = parameters.element_set(provenance["parameters"], readings, mirror=mirror)
    if mirror and provenance.get("bodies_from_seed"):
        # The seed's Table 4.3 tensors are the seed's ear's too: on the other ear, S I S.
        bodies = {
            name: {**body, "inertia": earside.mirror_tensor(body["inertia"]).tolist()} for name, body in bodies.items()
        }
    mixed = species_mismatch(specimen_species, provenance["parameters"], provenance.get("bodies_from_seed"))
    if mixed and not quiet:
        warn(mixed, source)
    sound = acoustics(specimen_species, settings, spl_db, tm_area_mm2)
    cochlea = {"included": False}
    if not isinstance(settings["cochlear_load"], bool):
        raise ValueError("[model] cochlear_load must be true or false")
    if settings["cochlear_load"]:
        if sound["footplate_area_mm2"] is None or sound["cochlear_resistance_pa_s_per_m3"] is None:
            cochlea["why_not"] = (
                f"no sourced cochlear input resistance and footplate area for species "
                f"{specimen_species!r} (set [model] cochlear_resistance_pa_s_per_m3 and "
                "footplate_area_mm2)"
            )
        else:
            element = parameters.cochlear_element(sound["cochlear_resistance_pa_s_per_m3"], sound["footplate_area_mm2"])
            elements.append(element)
            cochlea = {"included": True, "dashpot_n_s_per_m": element["damping"][1], "how": element["source"]}
    else:
        cochlea["why_not"] = "[model] cochlear_load = false"
    excitation, sound["spl_db"] = excitations.of_settings(settings["excitation"], sound, spl_db)
    extra = {
        "ear": {**side, "parameters_ear": settings["parameters_ear"], "parameters_mirrored": mirror},
        "readings": readings,
        "acoustics": sound,
        "cochlear_load": cochlea,
    }
    return model_input(bodies, markers, elements, excitation, provenance, extra)


def model_input(
    bodies: dict, markers: dict, elements: Sequence[dict], excitation: dict, provenance: dict, extra: dict | None = None
) -> dict:
    """The model-input document of docs/design.md (``extra``: further top-level provenance keys).

    ``excitation`` is a normalized one (:mod:`pipeline.dynamics.excitation`), written in the file's names.
    """
    document = {
        "bodies": bodies,
        "markers": markers,
        "elements": [
            {k: e[k] for k in ("name", "marker", "body_a", "body_b", "stiffness", "damping")} for e in elements
        ],
        "excitation": excitations.file_form(excitation),
        "provenance": provenance,
        "units": {
            "mass": "kg",
            "length": "m",
            "inertia": "kg*m^2",
            "stiffness": "SI (N/m, N*m/rad, mixed N, N/rad)",
            "damping": "SI (N*s/m, N*m*s/rad)",
            "amplitude": "N",
            "frequency": "Hz",
        },
    }
    document.update(extra or {})
    return document
