"""The model's rigid bodies from bone records: into the model frame, combined into the MIC, in SI.

Seed section 4.2: the MIC (malleus and incus as one rigid body, by the
parallel-axis theorem, or a fused ``mic`` mesh) and the stapes. A record is a
bone's mass properties (``mass_mg``, ``center_of_mass_mm``,
``inertia_mg_mm2`` about the centre of mass, mesh axes; stage 04's
``combined`` two-density body); :func:`record_in_frame` turns it into the
model frame of :mod:`pipeline.anatomy.frame`. Every combined tensor passes the
rigid-body validity test (:mod:`pipeline.core.rigidbody`). Stage 05
(:mod:`pipeline.stages.inertia`) writes the bodies; the validation rows and the
uncertainty stage read them.

Anatomical directions (Tables 4.1 and 4.2) come from the model frame: x, the
footplate's long axis, is anterior-posterior (AP); y, the piston direction,
lateral-medial (LM); z superior-inferior (SI). :func:`anatomical_moments`
assigns each principal axis to the model axis it is closest to.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import itertools

import numpy as np

from ..anatomy import frame
from ..core import units
from ..core.errors import InputError
from ..mesh import massprops
from ..core import rigidbody

if TYPE_CHECKING:
    import os
    from collections.abc import Sequence

    import numpy.typing as npt

#: Model axis -> anatomical direction (see the module docstring).
ANATOMY = {"AP": 0, "LM": 1, "SI": 2}


def record_in_frame(record: dict, origin_mm: npt.ArrayLike, rotation: npt.ArrayLike) -> dict:
    """A mass-properties record moved into the model frame (centre and axes)."""
    inertia = frame.tensor_to_model(record["inertia_mg_mm2"], rotation)
    center = frame.to_model(record["center_of_mass_mm"], origin_mm, rotation)
    return _body(record["mass_mg"], center, inertia, record.get("volume_mm3"))


def _body(mass_mg: float, center_mm: npt.ArrayLike, inertia_mg_mm2: npt.ArrayLike, volume_mm3: float | None = None):
    inertia = 0.5 * (np.asarray(inertia_mg_mm2) + np.asarray(inertia_mg_mm2).T)
    moments, axes = massprops.principal_axes(inertia)
    body = {
        "mass_mg": float(mass_mg),
        "center_of_mass_mm": np.asarray(center_mm, dtype=float).tolist(),
        "inertia_mg_mm2": inertia.tolist(),
        "principal_moments_mg_mm2": moments.tolist(),
        "principal_axes": axes.tolist(),
    }
    if volume_mm3 is not None:
        body["volume_mm3"] = float(volume_mm3)
    return body


def parallel_axis(inertia_mg_mm2: npt.ArrayLike, mass_mg: float, offset_mm: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Inertia about a point displaced by ``offset_mm`` from the centre of mass."""
    d = np.asarray(offset_mm, dtype=float)
    return np.asarray(inertia_mg_mm2) + mass_mg * (d @ d * np.eye(3) - np.outer(d, d))


def combine_bodies(bodies: Sequence[dict]) -> dict:
    """One rigid body from several in the same frame (parallel-axis theorem).

    Parameters
    ----------
    bodies : list of dict
        ``mass_mg``, ``center_of_mass_mm``, ``inertia_mg_mm2`` (about each
        body's own centre of mass).
    """
    masses = np.array([b["mass_mg"] for b in bodies])
    centers = np.array([b["center_of_mass_mm"] for b in bodies])
    mass = masses.sum()
    center = masses @ centers / mass
    inertia = sum(parallel_axis(b["inertia_mg_mm2"], m, c - center) for b, m, c in zip(bodies, masses, centers))
    volume = sum(b.get("volume_mm3", np.nan) for b in bodies)
    rigidbody.require_valid(inertia, mass=mass, what="combined inertia tensor")
    return _body(mass, center, inertia, None if np.isnan(volume) else volume)


def anatomical_moments(body: dict) -> dict:
    """Principal moments assigned to AP, SI, LM through the model axes.

    Returns
    -------
    dict
        ``AP``, ``SI``, ``LM`` (mg*mm^2) and ``angle_deg`` of each principal
        axis from its model axis.
    """
    axes = np.abs(np.asarray(body["principal_axes"]))  # row k: principal axis k in model axes
    moments = body["principal_moments_mg_mm2"]
    best = max(itertools.permutations(range(3)), key=lambda p: sum(axes[k, p[k]] for k in range(3)))
    out, angles = {}, {}
    for k, model_axis in enumerate(best):
        name = next(n for n, a in ANATOMY.items() if a == model_axis)
        out[name] = float(moments[k])
        angles[name] = float(np.degrees(np.arccos(min(1.0, axes[k, model_axis]))))
    return {"AP": out["AP"], "SI": out["SI"], "LM": out["LM"], "angle_deg": angles}


def to_si(body: dict) -> dict:
    """A body in SI: kg, m, kg*m^2."""
    return {
        "mass_kg": float(units.mg_to_kg(body["mass_mg"])),
        "center_of_mass_m": units.mm_to_m(body["center_of_mass_mm"]).tolist(),
        "inertia_kg_m2": units.mg_mm2_to_kg_m2(body["inertia_mg_mm2"]).tolist(),
    }


def model_input_body(body_si: dict) -> dict:
    """A body of :func:`to_si` as the model input holds it (docs/design.md, "Model input"): ``mass``, ``center_of_mass``, ``inertia``."""
    return {
        "mass": body_si["mass_kg"],
        "center_of_mass": body_si["center_of_mass_m"],
        "inertia": body_si["inertia_kg_m2"],
    }


def bodies_document(
    origin: npt.NDArray[np.float64], rotation: npt.NDArray[np.float64], frame_info: dict, records: dict, bodies: dict
) -> dict:
    """The contents of stage 05's ``bodies.json``: the frame, the bones' records, the bodies in mg/mm and SI."""
    return {
        "frame": {
            "origin_mm": origin.tolist(),
            "rotation_rows_xyz_in_mesh": rotation.tolist(),
            "model_from_mesh": "model = (mesh - origin_mm) @ rotation.T",
            **frame_info,
        },
        "anatomy_from_model_axes": {"AP": "x", "LM": "y", "SI": "z"},
        "bones": records,
        "bodies": bodies,
        "bodies_si": {name: to_si(body) for name, body in bodies.items()},
        "units": {"bones": "mg, mm, mg*mm^2", "bodies_si": "kg, m, kg*m^2"},
    }


def model_bodies(records_model: dict, source: os.PathLike | str | None = None) -> dict:
    """The model's bodies MIC and stapes from bone records already in the model frame."""
    if "mic" in records_model:
        mic = records_model["mic"]
    elif {"malleus", "incus"} <= set(records_model):
        mic = combine_bodies([records_model["malleus"], records_model["incus"]])
    else:
        raise InputError(
            source,
            "the MIC needs malleus and incus meshes, or a mic mesh (found: " + ", ".join(sorted(records_model)) + ")",
        )
    return {"MIC": mic, "stapes": records_model["stapes"]}


#: A body's largest radius of gyration may be at most this fraction of its farthest landmark's distance from
#: its centre of mass (issue 20): a uniform rod about its centre has L / sqrt(12) = 0.58 of its half length,
#: a thin ring 1.0; a malleus-incus, its mass gathered about head and body, lies far below 0.8 (openear-alpha's
#: MIC, from CT: 2.30 mm against 6.22 mm to the umbo, 0.37).
GYRATION_FRACTION_MAX = 0.8


def gyration_reach(model_input: dict, body: str = "MIC", landmark: str = "KH7") -> tuple[float, float] | None:
    """The body's largest radius of gyration and its landmark's distance from its centre of mass (mm), or None.

    ``sqrt(I_max / m)``, with ``I_max`` the largest principal moment of the
    body's inertia about its centre of mass, and ``|landmark - centre|``, from
    the model input (SI; the umbo KH7 is the MIC's farthest landmark). None
    when the body or the landmark is not in the model input.

    Returns
    -------
    (radius_mm, reach_mm) : tuple of float, or None
    """
    bodies, markers = model_input["bodies"], model_input["markers"]
    if body not in bodies or landmark not in markers:
        return None
    record = bodies[body]
    inertia = np.asarray(record["inertia"], dtype=float)
    moments = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    radius_mm = units.m_to_mm(float(np.sqrt(max(moments.max(), 0.0) / float(record["mass"]))))
    reach_mm = units.m_to_mm(
        float(
            np.linalg.norm(
                np.asarray(markers[landmark], dtype=float) - np.asarray(record["center_of_mass"], dtype=float)
            )
        )
    )
    return radius_mm, reach_mm


def gyration_exceeds_reach(model_input: dict, body: str = "MIC", landmark: str = "KH7") -> bool:
    """Whether the body's largest radius of gyration exceeds ``GYRATION_FRACTION_MAX`` times its landmark's reach."""
    measured = gyration_reach(model_input, body, landmark)
    return measured is not None and measured[0] > GYRATION_FRACTION_MAX * measured[1]
