"""Read a bone's surface mesh from any of the formats segmentation and CAD tools write.

:func:`read_mesh` is what stage 01 and ``massprops`` read user files with. The
format is the file's suffix, in any case: ``.stl`` goes to the project's own
reader (:mod:`pipeline.mesh.stl`); ``.vtk`` (legacy polydata) and ``.vtp``
(VTK XML PolyData), as 3D Slicer saves models, to VTK's own readers
(:mod:`pipeline.mesh.vtk_files`: polygons and triangle strips triangulated,
a file's ``SPACE=RAS`` turned to LPS); ``.obj``, ``.ply``, ``.off``, ``.glb``, ``.gltf``
and ``.3mf`` are read by trimesh as a scene, whose graph transforms are applied
to each geometry (a glTF node's scale, rotation and translation; a 3MF build
item's and component's matrix; a mirroring transform keeps the triangles
facing outward, as glTF prescribes), and the triangles of all geometries are
concatenated in the scene's node order. trimesh's ``process`` is off, so
nothing is cleaned: degenerate faces are kept, exactly like the STL route.

Whatever the format, the mesh is its triangles: their corners are merged
exactly (:func:`pipeline.mesh.stl.merge_vertices`, equal coordinates are one
vertex, in order of first appearance), so the same triangles give the same
arrays from every format. A vertex of the file that no triangle uses is not
part of the surface and is left out (and counted). When the exact merge
leaves the mesh open, the corners on open edges that lie within a tolerance
relative to the bounding-box diagonal are merged too
(:func:`merge_close_vertices`): CAD exporters write the same corner with
coordinates that differ in the last bits.

Units are the caller's (``mesh_units`` of specimen.toml or ``--units``), never
the file's: glTF declares metres by its specification and most tools ignore
that. A 3MF file's ``unit`` attribute is compared with them and a mismatch is
warned.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import io
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from . import stl, topology
from .description import mesh_report
from ..core.errors import UserError, blame, warn
from ..core.files import read_input_bytes, recorded_path
from ..core.specimen_files import MESH_SUFFIXES
from ..core.units import mm_per_unit, normalize_units
from .vtk_files import read_vtk_triangles, LPS_FROM_RAS, coordinate_system

if TYPE_CHECKING:
    import numpy.typing as npt

#: Default merge tolerance, relative to the bounding-box diagonal.
MERGE_TOLERANCE = 1e-9
#: Largest merge tolerance accepted: 1e-3 of a 10 mm bone is 10 um, half a CT voxel.
MAX_MERGE_TOLERANCE = 1e-3
#: Every suffix stage 01 reads: the one list, kept where make can read it without the package.
SUPPORTED_SUFFIXES = MESH_SUFFIXES
#: Suffixes read by VTK (:mod:`pipeline.mesh.vtk_files`).
VTK_FORMATS = ("vtk", "vtp")
#: Suffixes read through trimesh (its file-type names): all but STL and VTK's.
TRIMESH_FORMATS = tuple(suffix[1:] for suffix in SUPPORTED_SUFFIXES if suffix[1:] not in ("stl", *VTK_FORMATS))
#: 3MF ``unit`` attribute values (as trimesh reports them) in this project's unit names.
_3MF_UNITS = {"micron": "um", "millimeter": "mm", "centimeter": "cm", "inch": "in", "meter": "m"}


class MeshFile(NamedTuple):
    """A mesh read from a file, with what reading it did.

    Attributes
    ----------
    vertices_mm : (m, 3) float64
        Vertices in mm.
    faces : (n, 3) int64
        Triangles, indices into ``vertices_mm``.
    format : str
        ``"binary"`` or ``"ascii"`` (STL), else the suffix (``"obj"``, ``"glb"``, ...).
    merge_tolerance : float
        Relative tolerance (of the bounding-box diagonal) of the merge of
        close corners; 0 when the exact merge left no open edge and so none ran.
    merge_tolerance_mm : float
        The same as a distance in mm.
    vertices_merged_by_tolerance : int
        Vertices that merge removed.
    unreferenced_vertices : int
        Vertices of the file that no triangle uses, left out (0 for STL).
    coordinate_system : str or None
        What a VTK file (:func:`pipeline.mesh.vtk_files.read_vtk_triangles`)
        or an STL file with 3D Slicer's ``SPACE=`` tag
        (:func:`stl_coordinate_system`) says of its coordinates and what was
        done; None for the other formats and untagged STL, taken as LPS.
    """

    vertices_mm: np.ndarray
    faces: np.ndarray
    format: str
    merge_tolerance: float
    merge_tolerance_mm: float
    vertices_merged_by_tolerance: int
    unreferenced_vertices: int
    coordinate_system: str | None = None


def read_mesh(
    path: os.PathLike | str, units: str = "mm", merge_tolerance: float = MERGE_TOLERANCE
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], str]:
    """Read a mesh file: its triangles, corners merged, in mm.

    Parameters
    ----------
    path : str or os.PathLike
        ``.stl``, ``.vtk``, ``.vtp``, ``.obj``, ``.ply``, ``.off``, ``.glb``,
        ``.gltf`` or ``.3mf`` (suffix in any case).
    units : str
        Units of the file's coordinates (:data:`pipeline.core.units.MM_PER_UNIT`).
    merge_tolerance : float
        Relative to the bounding-box diagonal; used only when the exact merge
        leaves open edges (:func:`read_mesh_file`).

    Returns
    -------
    vertices_mm : (m, 3) float64
    faces : (n, 3) int64
    fmt : str
        ``"binary"`` or ``"ascii"`` for STL, else the suffix without the dot.

    Raises
    ------
    UserError
        Unknown suffix, missing, empty, unreadable or corrupt file, a file
        without triangles, NaN or infinite coordinates, unknown units, a bad
        tolerance.
    """
    mesh = read_mesh_file(path, units, merge_tolerance)
    return mesh.vertices_mm, mesh.faces, mesh.format


def read_mesh_file(path: os.PathLike | str, units: str = "mm", merge_tolerance: float = MERGE_TOLERANCE) -> MeshFile:
    """:func:`read_mesh` with what the merge did (:class:`MeshFile`)."""
    with blame(path):
        factor = mm_per_unit(units)
    merge_tolerance = check_merge_tolerance(merge_tolerance)
    kind = mesh_format(path)
    space = None
    if kind == "stl":
        triangles, fmt = stl.read_stl(path)
        unreferenced = 0
        triangles, space = stl_coordinate_system(path, triangles)
    elif kind in VTK_FORMATS:
        triangles, unreferenced, space = read_vtk_triangles(path, kind)
        fmt = kind
    else:
        triangles, unreferenced, declared_units = read_scene_triangles(path, kind)
        fmt = kind
        if declared_units is not None and declared_units != normalize_units(units):
            warn(
                f"the file declares its units as {declared_units} but is read in {units} "
                "(mesh_units of specimen.toml or --units decide)",
                path,
            )
    vertices, faces = stl.merge_vertices(triangles)
    used, tolerance_mm, merged = 0.0, 0.0, 0
    if len(topology.boundary_half_edges(faces, len(vertices))):
        used = merge_tolerance
        tolerance_mm = merge_tolerance * bounding_box_diagonal(vertices) * factor
        vertices, faces, merged = merge_close_vertices(vertices, faces, tolerance_mm / factor)
    return MeshFile(vertices * factor, faces, fmt, used, tolerance_mm, merged, unreferenced, space)


def file_report(mesh: MeshFile, source: str, units: str) -> dict:
    """Stage 01's report of a bone read from a file: what reading did (:class:`MeshFile`),
    then :func:`mesh_report`; ``source`` is the file as recorded, ``units`` those it was read in."""
    report = {
        "source": source,
        "format": mesh.format,
        "units_in_file": units,
        "merge_tolerance": mesh.merge_tolerance,
        "merge_tolerance_mm": mesh.merge_tolerance_mm,
        "vertices_merged_by_tolerance": mesh.vertices_merged_by_tolerance,
        "unreferenced_vertices": mesh.unreferenced_vertices,
        **({"coordinate_system": mesh.coordinate_system} if mesh.coordinate_system else {}),
    }
    report.update(mesh_report(mesh.vertices_mm, mesh.faces))
    return report


def read_bone(
    path: os.PathLike | str, units: str, merge_tolerance: float = MERGE_TOLERANCE
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Read one bone for stage 01: vertices in mm, faces, its report (:func:`file_report`).

    The report says what reading did besides the exact merge:
    ``merge_tolerance`` (relative to the bounding-box diagonal; 0 when the exact
    merge left no open edge, so no tolerance merge ran), ``merge_tolerance_mm``,
    ``vertices_merged_by_tolerance`` and ``unreferenced_vertices`` (vertices of
    the file no triangle uses, left out).
    """
    mesh = read_mesh_file(path, units, merge_tolerance)
    return mesh.vertices_mm, mesh.faces, file_report(mesh, recorded_path(path), units)


def stl_coordinate_system(
    path: os.PathLike | str, triangles: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], str | None]:
    """An STL's triangles in LPS, by 3D Slicer's ``SPACE=`` tag in its header, and what was done.

    Slicer writes ``3D Slicer output. SPACE=RAS`` (or ``LPS``) into the
    80-byte header of a binary STL and the ``solid`` line of an ASCII one
    (:func:`pipeline.mesh.vtk_files.coordinate_system`). A RAS file is turned
    to LPS (x and y negated: a rotation, the winding is kept); a file that
    states nothing is LPS, as before, and is not remarked on (None).

    Returns
    -------
    triangles : (n, 3, 3) float64
    space : str or None
        ``"RAS (SPACE=RAS), turned to LPS"``, ``"LPS (SPACE=LPS)"`` or None.
    """
    with open(path, "rb") as handle:
        head = handle.read(84)
    stated = coordinate_system(head[:80].split(b"\n")[0].decode("latin-1"))
    if stated == "RAS":
        return triangles * LPS_FROM_RAS, "RAS (SPACE=RAS), turned to LPS"
    return triangles, ("LPS (SPACE=LPS)" if stated == "LPS" else None)


def check_merge_tolerance(value: float | str, source: str = "--merge-tolerance") -> float:
    """``value`` as a float in [0, :data:`MAX_MERGE_TOLERANCE`]; else a one-line :class:`UserError`."""
    try:
        tolerance = float(value)
    except (TypeError, ValueError):
        raise UserError(source, f"merge tolerance must be a number, got {value!r}") from None
    if not (0.0 <= tolerance <= MAX_MERGE_TOLERANCE):
        raise UserError(
            source,
            f"merge tolerance must be between 0 and {MAX_MERGE_TOLERANCE:g} of the bounding-box diagonal, got {value!r}",
        )
    return tolerance


def mesh_format(path: os.PathLike | str) -> str:
    """The format of ``path`` by its suffix, lower-cased without the dot (``"stl"``, ``"glb"``, ...)."""
    suffix = Path(os.fspath(path)).suffix.lower()
    if suffix not in SUPPORTED_SUFFIXES:
        what = f"unknown mesh format {suffix!r}" if suffix else "no suffix to tell the mesh format"
        raise UserError(path, f"{what}; supported: {', '.join(SUPPORTED_SUFFIXES)}")
    return suffix[1:]


def bounding_box_diagonal(vertices: npt.ArrayLike) -> float:
    """Length of the diagonal of the axis-aligned bounding box of ``vertices`` (m, 3), in their units."""
    vertices = np.asarray(vertices, dtype=np.float64)
    return float(np.linalg.norm(np.ptp(vertices, axis=0))) if len(vertices) else 0.0


def merge_close_vertices(
    vertices: npt.ArrayLike, faces: npt.ArrayLike, tolerance: float
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], int]:
    """Merge the corners of open edges that lie within ``tolerance`` of each other.

    Only vertices on a boundary edge (an edge of one face) are candidates, so
    a closed part of the mesh is never touched; close corners merge
    transitively (a chain of corners each within ``tolerance`` of the next
    becomes one vertex). Each group keeps its lowest-numbered vertex with its
    coordinates. Faces are kept, also those whose corners merge into a
    degenerate face.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (n, 3) int
    tolerance : float
        Largest distance of two corners that merge, in the units of ``vertices``.

    Returns
    -------
    vertices : (k, 3) float64
        The vertices that remain, in their order (k <= m).
    faces : (n, 3) int64
        Indices into the returned vertices.
    merged : int
        m - k.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    boundary = np.unique(topology.boundary_half_edges(faces, len(vertices)))
    if tolerance <= 0 or len(boundary) < 2:
        return vertices, faces, 0
    pairs = cKDTree(vertices[boundary]).query_pairs(tolerance, output_type="ndarray")
    if len(pairs) == 0:
        return vertices, faces, 0
    graph = sparse.coo_matrix(
        (np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(len(boundary), len(boundary))
    )
    _, labels = csgraph.connected_components(graph, directed=False)
    # boundary is sorted, so the first member of each group is its lowest index.
    _, first = np.unique(labels, return_index=True)
    target = np.arange(len(vertices))
    target[boundary] = boundary[first][labels]
    keep = target == np.arange(len(vertices))
    renumber = np.cumsum(keep) - 1
    return vertices[keep], renumber[target[faces]], int(len(vertices) - keep.sum())


def _check_obj_face_indices(data: bytes, path: os.PathLike | str):
    """Refuse an OBJ face index 0: OBJ counts vertices from 1 (negative: from the end), and a reader that
    subtracts 1 turns 0 into the last vertex without a word (issue 21)."""
    for number, line in enumerate(data.decode("latin-1").splitlines(), start=1):
        if line.startswith("f ") or line.startswith("f\t"):
            for token in line.split()[1:]:
                head = token.split("/")[0]
                if head.lstrip("+-").isdigit() and int(head) == 0:
                    raise UserError(path, f"line {number}: face index 0 (OBJ counts vertices from 1)")


def _regular_file_resolver(path: os.PathLike | str):
    """trimesh's resolver of a glTF's buffers and images, reading each through :func:`read_input_bytes`.

    trimesh's own opens whatever the name points at, so a buffer that is a FIFO
    blocked for ever (issue 21); this one refuses a pipe, a device or a folder
    as every other input is refused, and keeps trimesh's rule that an asset
    must lie below the glTF's folder.
    """
    import trimesh  # lazy: trimesh (docs/design.md, Import costs)

    class RegularFileResolver(trimesh.resolvers.FilePathResolver):
        def get(self, name: str):
            for candidate in (name.strip(), name.strip().lstrip("/"), os.path.split(name)[-1]):
                try:
                    asset = self.absolute(candidate)
                except ValueError:
                    continue
                if asset.exists():
                    return read_input_bytes(asset, "a glTF buffer or image")
            self.absolute(name)  # an escaping name raises trimesh's own error
            raise FileNotFoundError(name)

    return RegularFileResolver(path)


def read_scene_triangles(path: os.PathLike | str, kind: str) -> tuple[npt.NDArray[np.float64], int, str | None]:
    """Triangles of a mesh file read by trimesh as a scene, its transforms applied.

    Parameters
    ----------
    path : str or os.PathLike
    kind : str
        A name of :data:`TRIMESH_FORMATS`.

    Returns
    -------
    triangles : (n, 3, 3) float64
        Corners in the file's units after each node's transform, geometries in
        the scene graph's node order.
    unreferenced : int
        Vertices of the geometries that no triangle uses.
    declared_units : str or None
        The units a 3MF file declares, as a key of
        :data:`pipeline.core.units.MM_PER_UNIT`; None for other formats.

    Raises
    ------
    UserError
        Missing, empty or unreadable file; anything trimesh cannot read; no
        triangles; a face that refers to a missing vertex; NaN or infinite
        coordinates.
    """
    import trimesh  # lazy: trimesh (docs/design.md, Import costs)

    path = os.fspath(path)
    data = read_input_bytes(path, f"a {kind.upper()} mesh file")
    if len(data) == 0:
        raise UserError(path, "file is empty")
    if kind == "obj":
        _check_obj_face_indices(data, path)
    resolver = _regular_file_resolver(path) if kind == "gltf" else None
    try:
        scene = trimesh.load(io.BytesIO(data), file_type=kind, resolver=resolver, force="scene", process=False)
        nodes = [
            (scene.graph[node][0], scene.geometry.get(scene.graph[node][1])) for node in scene.graph.nodes_geometry
        ]
    except UserError:
        raise  # a buffer refused by the resolver: its own line
    except Exception as error:  # noqa: BLE001 - trimesh's loaders raise anything on a corrupt file
        raise UserError(path, f"cannot be read as {kind.upper()}: {_one_line(error)}") from None
    parts, unreferenced, other = [], 0, 0
    for matrix, geometry in nodes:
        faces = getattr(geometry, "faces", None)
        if faces is None or len(faces) == 0:
            other += geometry is not None
            continue
        vertices = np.asarray(geometry.vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64)
        if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= len(vertices):
            raise UserError(path, f"a face refers to a vertex the file does not have ({len(vertices)} vertices)")
        matrix = np.asarray(matrix, dtype=np.float64)
        if (
            matrix.shape != (4, 4)
            or not np.all(np.isfinite(matrix))
            or not np.array_equal(matrix[3], [0, 0, 0, 1])
            or not abs(np.linalg.det(matrix[:3, :3])) > 0
        ):
            # A projective or singular node transform (bottom row 0 0 0 0) is no placement of a bone (issue 21).
            raise UserError(path, "a node's transform is not an invertible affine one (its last row must be 0 0 0 1)")
        parts.append(transform_triangles(vertices[faces], matrix))
        unreferenced += len(vertices) - len(np.unique(faces))
    if not parts:
        only = " (only points or lines)" if other else ""
        raise UserError(path, f"{kind.upper()} file holds no triangles{only}")
    triangles = np.concatenate(parts)
    stl.check_triangles(triangles, path, f"{kind.upper()} file")
    declared = _3MF_UNITS.get(str(getattr(scene, "units", None)).lower()) if kind == "3mf" else None
    return triangles, int(unreferenced), declared


def transform_triangles(triangles: npt.ArrayLike, matrix: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Triangles moved by a 4x4 homogeneous transform, wound to keep their side.

    Parameters
    ----------
    triangles : (n, 3, 3) float
    matrix : (4, 4) float
        Affine transform (a scene node's world matrix).

    Returns
    -------
    (n, 3, 3) float64
        ``R p + t`` for each corner; with corners 1 and 2 swapped when ``R``
        mirrors (negative determinant), so an outward-facing surface stays
        outward-facing.
    """
    matrix = np.asarray(matrix, dtype=np.float64)
    moved = np.asarray(triangles, dtype=np.float64) @ matrix[:3, :3].T + matrix[:3, 3]
    return moved[:, [0, 2, 1]] if np.linalg.det(matrix[:3, :3]) < 0 else moved


def _one_line(error: BaseException):
    """An exception as one short line: its type and first line of text."""
    text = " ".join(str(error).split())
    text = text if len(text) <= 200 else text[:197] + "..."
    return f"{type(error).__name__}: {text}" if text else type(error).__name__
