"""Bone meshes for drawing: decimated, in the model frame (mm), grouped by body.

Units
-----
* Mode shapes and responses are SI, in the order of
  :data:`pipeline.dynamics.assembly.COORDINATES` (m for translations, rad for rotations).
* Model input (bodies, markers) is SI: m, kg, kg*m^2, model frame.
* Drawing geometry (``bodies_geometry``) is in **mm**, model frame:
  ``{"MIC": (vertices_mm, faces), "stapes": (vertices_mm, faces)}``.
"""

from pathlib import Path

import numpy as np

from ..mesh.decimation import decimate
from ..anatomy.frame import to_model
from ..core.files import read_json
from ..mesh.stl import load_mesh

#: Faces per bone for drawing. At the animations' 400 x 400 pixels, where a
#: bone spans about 200, 1,500 faces draw the same silhouette and shading as
#: 3,000 (compared frame by frame on openear-alpha) in 0.55 of the time
#: (24 frames: 1.2 s against 2.2 s, the bones being most of a blitted frame).
DRAWING_FACES = 1500

#: Which body each bone mesh belongs to (malleus and incus form the MIC; the
#: guinea pig's fused malleus-incus is one mesh, "mic").
BONE_BODY = {"malleus": "MIC", "incus": "MIC", "mic": "MIC", "stapes": "stapes"}


def drawing_mesh(vertices, faces, target_faces=DRAWING_FACES):
    """A copy with about ``target_faces`` faces (quadric decimation, agg 3), or the mesh if smaller."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) <= target_faces:
        return vertices.copy(), faces.copy()
    reduced_vertices, reduced_faces, _ = decimate(vertices, faces, target_faces)
    return reduced_vertices, reduced_faces


def bone_geometry(bones_mm, origin_mm, rotation, target_faces=DRAWING_FACES):
    """Drawing geometry of bone meshes: decimated, in the model frame (mm), grouped by body.

    Parameters
    ----------
    bones_mm : dict
        Bone name (``malleus``, ``incus``, ``mic``, ``stapes``) -> (vertices, faces)
        in mesh coordinates, mm.
    origin_mm : (3,) array_like
        Model-frame origin in mesh coordinates (stage 05 ``frame.json``).
    rotation : (3, 3) array_like
        Rows x, y, z of the model frame in mesh coordinates, so that
        ``model = (mesh - origin) @ rotation.T``.
    target_faces : int
        Faces per bone after decimation.

    Returns
    -------
    dict
        ``"MIC"`` (malleus and incus in one mesh) and/or ``"stapes"`` -> (vertices_mm, faces).
    """
    parts = {}
    for name in sorted(bones_mm):  # sorted: the same meshes give the same vertex order
        body = BONE_BODY.get(name.lower())
        if body is None:
            raise ValueError(f"unknown bone {name!r}; use one of {', '.join(BONE_BODY)}")
        vertices, faces = drawing_mesh(*bones_mm[name], target_faces=target_faces)
        parts.setdefault(body, []).append((to_model(vertices, np.asarray(origin_mm, dtype=float), rotation), faces))
    return {body: _concatenated(meshes) for body, meshes in parts.items()}


def load_bone_geometry(repair_dir, frame_path, target_faces=DRAWING_FACES):
    """:func:`bone_geometry` of the STLs in a stage folder (e.g. ``03_repair``) and a stage 05 ``frame.json``.

    Returns
    -------
    dict
        Body -> (vertices_mm, faces), model frame; empty when the folder holds no bone.
    """
    frame = read_json(frame_path)
    bones = {}
    for name in BONE_BODY:
        path = Path(repair_dir) / f"{name}.stl"
        if path.is_file():
            vertices, faces, _ = load_mesh(path)
            bones[name] = (vertices, faces)
    return bone_geometry(bones, frame["origin_mm"], frame["rotation_rows_xyz_in_mesh"], target_faces)


def drawable(bodies_geometry, max_faces=2 * DRAWING_FACES):
    """The geometry with every body above ``max_faces`` decimated to it (the MIC holds two bones).

    :func:`mode_animation` calls this, so full-resolution meshes are safe to
    pass; already small ones (:func:`bone_geometry`, ellipsoids) pass unchanged.
    """
    return {
        body: drawing_mesh(vertices, faces, target_faces=max_faces)
        if len(faces) > max_faces
        else (np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64))
        for body, (vertices, faces) in bodies_geometry.items()
    }


def _concatenated(meshes):
    vertices, faces, offset = [], [], 0
    for v, f in meshes:
        vertices.append(v)
        faces.append(f + offset)
        offset += len(v)
    return np.vstack(vertices), np.vstack(faces)
