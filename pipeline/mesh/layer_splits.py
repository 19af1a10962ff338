"""Layer splits: the volume integrals of each bone and of its core at a few thickness fractions.

The mass properties of a two-density bone are linear in the two densities
once shell and core are split, ``rho_c (bone - core) + rho_t core``; the core
depends on the thickness fraction f of seed eq. 4.2 (:mod:`pipeline.mesh.layers`).
The uncertainty stage (:mod:`pipeline.inference.uncertainty`) interpolates
the core's integrals in f through these splits; stage 05 records the splits
it has made anyway (:func:`layer_splits`), the uq stage completes them
(:func:`complete_layer_splits`). Integrals in mm, about the model frame's
origin in its axes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import layers, massprops

if TYPE_CHECKING:
    from collections.abc import Callable

    import numpy.typing as npt

#: Thickness fractions at which every bone's core is split for :mod:`pipeline.inference.uncertainty` (seed Table 4.2's 5 % and
#: 10 %; the specimen's own fraction is added); f = 0 (the core is the bone) needs no split. Stage 05 records
#: those it has (stage 04's, Table 4.2's); the uq stage makes the others (:func:`complete_layer_splits`).
SPLIT_FRACTIONS = (0.05, 0.10)
#: A split between them, computed only to measure the interpolation error (never interpolated from).
SPLIT_CHECK_FRACTION = 0.075
#: Grid of the splits that stages 04 and 05 do not make anyway (voxels per cortical thickness).
#: Coarser than stage 04's 10 to keep the time: on openear-alpha at f = 0.10, t/4 gives core volumes
#: 0.3 % (malleus) to 0.7 % (stapes) below t/10, at a fifth of the time (stapes at f = 0.05: 2.9 s).
SPLIT_VOXELS_PER_THICKNESS = 4


def _integrals_in_model(integrals: tuple, about_mm: npt.ArrayLike, origin_mm: npt.ArrayLike, rotation: npt.ArrayLike):
    """Volume integrals about a mesh point moved to the model frame: about its origin, in its axes (mm)."""
    volume, first, second = integrals
    R = np.asarray(rotation, dtype=float)
    d = R @ (np.asarray(about_mm, dtype=float) - np.asarray(origin_mm, dtype=float))
    s = R @ np.asarray(first, dtype=float)
    S = R @ np.asarray(second, dtype=float) @ R.T
    return {
        "volume_mm3": float(volume),
        "first_mm4": (s + volume * d).tolist(),
        "second_mm5": (S + np.outer(s, d) + np.outer(d, s) + volume * np.outer(d, d)).tolist(),
    }


def core_integrals_at(meshes: dict, stage_cores: dict, voxels_per_thickness: float | None = None) -> Callable:
    """The volume integrals of each bone's core at any thickness fraction, each computed once.

    Parameters
    ----------
    meshes : dict
        Bone -> (vertices_mm, faces), closed.
    stage_cores : dict
        Bone -> (fraction, core_vertices_mm, core_faces): the core stage 04 made (empty arrays when the bone
        has none), used at its own fraction.
    voxels_per_thickness : float, optional
        Other fractions: the finer grid h = t / this of :func:`pipeline.mesh.layers.core_integrals`
        (default its own, cbrt(V) / 100).

    Returns
    -------
    callable
        ``core_integrals(bone, fraction)`` -> (volume, first, second) about the bone's mean vertex (mm^3, mm^4,
        mm^5), memoized.
    """
    cache = {}

    def core_integrals(bone: str, fraction: float):
        if (bone, fraction) not in cache:
            vertices, faces = meshes[bone]
            about = vertices.mean(axis=0)
            own_fraction, core_v, core_f = stage_cores[bone]
            if np.isclose(own_fraction, fraction, rtol=0, atol=1e-12):
                cache[bone, fraction] = (
                    massprops.volume_integrals(core_v, core_f, about)
                    if len(core_f)
                    else (0.0, np.zeros(3), np.zeros((3, 3)))
                )
            else:
                volume = massprops.volume_integrals(vertices, faces, about)[0]
                thickness = layers.cortical_thickness_mm(volume, fraction)
                voxel_mm = None if voxels_per_thickness is None else thickness / voxels_per_thickness
                cache[bone, fraction] = layers.core_integrals(vertices, faces, thickness, about, voxel_mm)
        return cache[bone, fraction]

    return core_integrals


def layer_splits(
    meshes: dict, layer_report: dict, frame_of_model: tuple[npt.ArrayLike, npt.ArrayLike], core_integrals: Callable
) -> dict:
    """``layer_splits.json``: volume integrals of each bone and of the cores stages 04 and 05 made, model frame.

    The mass properties of a two-density bone are linear in the densities
    given the split, ``rho_c (bone - core) + rho_t core``, so these integrals
    give the bodies of any densities; :mod:`pipeline.inference.uncertainty` interpolates the
    core in f (a quadratic through f = 0, where the core is the bone, and
    the splits). Recorded here at no cost: stage 04's core (every bone, the
    specimen's fraction) and Table 4.2's (malleus and incus, 5 % and 10 %);
    ``missing`` lists the splits of :data:`SPLIT_FRACTIONS` not made, which
    the uq stage completes (:func:`complete_layer_splits`), with the check
    split at :data:`SPLIT_CHECK_FRACTION`.

    Parameters
    ----------
    meshes : dict
        Bone -> (vertices_mm, faces) of the repaired bones, mesh axes.
    layer_report : dict
        Stage 04's ``report.json`` bones (the specimen's fraction and densities).
    frame_of_model : (origin_mm, rotation)
    core_integrals : callable
        ``core_integrals(bone, fraction)``: :func:`core_integrals_at`.
    """
    origin, rotation = frame_of_model
    any_bone = next(iter(layer_report.values()))
    own = float(any_bone["thickness_fraction"])
    bones, missing = {}, []
    for bone, (vertices, faces) in meshes.items():
        about = vertices.mean(axis=0)
        cores = []
        for fraction in sorted({*SPLIT_FRACTIONS, own}):
            if np.isclose(fraction, layer_report[bone]["thickness_fraction"], rtol=0, atol=1e-12):
                grid = "stage 04 (t/10)"
            elif bone in ("malleus", "incus") and fraction in SPLIT_FRACTIONS:
                grid = "stage 05 Table 4.2"
            else:
                missing.append({"bone": bone, "thickness_fraction": fraction})
                continue
            cores.append(
                {
                    "thickness_fraction": fraction,
                    "grid": grid,
                    **_integrals_in_model(core_integrals(bone, fraction), about, origin, rotation),
                }
            )
        bones[bone] = {
            "bone": _integrals_in_model(massprops.volume_integrals(vertices, faces, about), about, origin, rotation),
            "cores": cores,
        }
    return {
        "units": "mm (volume mm^3, first moment mm^4, second moment mm^5), about the model frame's origin in its axes",
        "body_of_bone": {bone: "stapes" if bone == "stapes" else "MIC" for bone in meshes},
        "layers": {
            "thickness_fraction": own,
            "cortical_density_mg_mm3": float(any_bone["combined"]["density_mg_mm3"]["cortical"]),
            "trabecular_density_mg_mm3": float(any_bone["combined"]["density_mg_mm3"]["trabecular"]),
        },
        "bones": bones,
        "missing": missing,
        "scheme": "core integrals quadratic in f through f = 0 (the whole bone) and the nearest splits "
        "(pipeline/inference/uncertainty.py); the check split is never interpolated from",
    }


def complete_layer_splits(splits: dict, meshes: dict, frame_document: dict) -> dict:
    """The splits with the missing ones and the check split made on the :data:`SPLIT_VOXELS_PER_THICKNESS` grid.

    Parameters
    ----------
    splits : dict
        :func:`layer_splits` (stage 05's ``layer_splits.json``).
    meshes : dict
        Bone -> (vertices_mm, faces) of the repaired bones (stage 03), mesh axes.
    frame_document : dict
        Stage 05's ``frame.json`` (``origin_mm``, ``rotation_rows_xyz_in_mesh``).

    Returns
    -------
    dict
        ``splits`` with every bone's cores at every fraction, ``check`` (per
        bone the core at :data:`SPLIT_CHECK_FRACTION`), ``missing`` empty.
    """
    origin = np.asarray(frame_document["origin_mm"], dtype=float)
    rotation = np.asarray(frame_document["rotation_rows_xyz_in_mesh"], dtype=float)
    complete = {
        **splits,
        "bones": {name: {**entry, "cores": list(entry["cores"])} for name, entry in splits["bones"].items()},
        "check": {},
        "missing": [],
    }
    grid = f"t/{SPLIT_VOXELS_PER_THICKNESS:g}"
    for bone in complete["bones"]:
        vertices, faces = meshes[bone]
        about = vertices.mean(axis=0)
        volume = massprops.volume_integrals(vertices, faces, about)[0]
        for entry in splits.get("missing", []):
            if entry["bone"] == bone:
                integrals = _coarse_core(vertices, faces, volume, entry["thickness_fraction"], about)
                complete["bones"][bone]["cores"].append(
                    {
                        "thickness_fraction": entry["thickness_fraction"],
                        "grid": grid,
                        **_integrals_in_model(integrals, about, origin, rotation),
                    }
                )
        complete["bones"][bone]["cores"].sort(key=lambda c: c["thickness_fraction"])
        integrals = _coarse_core(vertices, faces, volume, SPLIT_CHECK_FRACTION, about)
        complete["check"][bone] = {
            "thickness_fraction": SPLIT_CHECK_FRACTION,
            "grid": grid,
            **_integrals_in_model(integrals, about, origin, rotation),
        }
    return complete


def _coarse_core(vertices: npt.ArrayLike, faces: npt.ArrayLike, volume: float, fraction: float, about: npt.ArrayLike):
    """Core volume integrals on the :data:`SPLIT_VOXELS_PER_THICKNESS` grid (zero for an empty core)."""
    thickness = layers.cortical_thickness_mm(volume, fraction)
    core_v, core_f, _ = layers.core_mesh(vertices, faces, thickness, thickness / SPLIT_VOXELS_PER_THICKNESS)
    if not len(core_f):
        return 0.0, np.zeros(3), np.zeros((3, 3))
    return massprops.volume_integrals(core_v, core_f, about)
