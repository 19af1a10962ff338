"""What a mesh is made of, in plain numbers: stage 01's per-bone report (:func:`mesh_report`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from . import massprops, topology

if TYPE_CHECKING:
    import numpy.typing as npt


def mesh_report(vertices_mm: npt.ArrayLike, faces: npt.ArrayLike) -> dict:
    """What a mesh is made of, in plain numbers (geometry in mm).

    Parameters
    ----------
    vertices_mm : (m, 3) float
    faces : (n, 3) int

    Returns
    -------
    dict
    """
    n = len(vertices_mm)
    table = topology.EdgeTable(faces, n)
    loops = topology.boundary_loops(faces, n, table)
    nonmanifold = len(topology.nonmanifold_edges(faces, n, table))
    misoriented = topology.misoriented_edges(faces, n, table)
    n_components, _ = topology.face_components(faces, n)
    volume, _, _ = massprops.volume_integrals(vertices_mm, faces, vertices_mm.mean(axis=0))
    closed = not loops and not nonmanifold
    consistent = misoriented == 0
    if not closed:
        orientation = "undefined (mesh not closed)"
    elif not consistent:
        orientation = "inconsistent winding"
    else:
        orientation = "outward" if volume > 0 else "inward (inside-out)"
    chi = topology.euler_characteristic(faces, n, table)
    low, high = vertices_mm.min(axis=0), vertices_mm.max(axis=0)
    return {
        "faces": int(len(faces)),
        "vertices": int(n),
        "boundary_edges": int(sum(len(loop) for loop in loops)),
        "boundary_loops": len(loops),
        "boundary_loop_lengths": [len(loop) for loop in loops],
        "connected_components": int(n_components),
        "degenerate_faces": int(topology.degenerate_faces(vertices_mm, faces).sum()),
        "nonmanifold_edges": int(nonmanifold),
        "misoriented_edges": int(misoriented),
        "closed": bool(closed and consistent),
        "signed_volume_mm3": float(volume),
        "orientation": orientation,
        "euler_characteristic": chi,
        "genus": (2 - chi) // 2 if closed and n_components == 1 else None,
        "bounding_box_mm": {"min": low.tolist(), "max": high.tolist(), "extent": (high - low).tolist()},
    }


def stage_documents(
    reports: dict,
    props: dict,
    density_mg_mm3: float,
    units: str,
    units_in_file: str | None = None,
    extra_document: dict | None = None,
) -> tuple[dict, dict]:
    """Stage 01's ``report.json`` (the bones' reports, with the units and ``extra_document``) and ``massprops.json``
    (``props``: bone -> homogeneous mass properties, None for a bone that is not closed)."""
    document = {"units": {"input": units_in_file or units, "output": "mm"}, **(extra_document or {}), "bones": reports}
    mass_document = {
        "density_mg_mm3": density_mg_mm3,
        "note": "homogeneous density; null for a bone that is not closed (run repair)",
        "bones": props,
    }
    return document, mass_document


def stage_parameters(
    units: str, density_mg_mm3: float, check_size: bool, species: str | None, extra_parameters: dict | None = None
) -> dict:
    """The manifest's parameters of stage 01."""
    return {
        "units": units,
        "density_mg_mm3": density_mg_mm3,
        "check_size": check_size,
        "species": species,
        **(extra_parameters or {}),
    }
