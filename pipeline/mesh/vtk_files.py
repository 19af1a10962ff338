"""Read VTK surface meshes: legacy ``.vtk`` polydata and XML ``.vtp``, as 3D Slicer saves models.

3D Slicer saves a model as ``.vtk`` by default (legacy format, version 4.2,
ASCII, or binary when "compress" is ticked) and as ``.vtp`` on request (VTK
XML PolyData: ASCII, or zlib-compressed appended binary data). The surface
is polygons (``POLYGONS``/``Polys``: triangles, or quads and larger polygons
from other tools) or triangle strips (``TRIANGLE_STRIPS``/``Strips``).

Reader: VTK's own, from the ``vtk`` wheel (``vtkPolyDataReader`` and
``vtkXMLPolyDataReader``, the classes Slicer itself reads and writes these
files with), given the bytes already read by
:func:`pipeline.core.files.read_input_bytes` (so a folder, a pipe, a device
or an unreadable file is refused the same way as for every other format).
meshio, the lighter candidate, was tried and cannot serve: its 5.3.5 release
reads neither legacy ``POLYDATA`` nor ``.vtp`` (and on such a file it prints
and calls ``sys.exit``). Whatever VTK reports while reading (a truncated
file, a syntax error, a bad compressed block) is caught, not printed, and
becomes a one-line :class:`~pipeline.core.errors.UserError` naming the file;
so does a file of another VTK type (an image volume, an unstructured grid), a
file without polygons, and a polygon that refers to a point the file does not
have.

Triangulation (:func:`polygon_triangles`, :func:`strip_triangles`): a polygon
of k corners becomes the fan of k - 2 triangles from its first corner; a
triangle strip of k points the k - 2 triangles of consecutive points, every
second one reversed so all keep the strip's orientation (VTK's rule). The fan
is exact for the mass properties of any planar polygon, convex or not: the
volume integrals are sums of signed triangle terms, and a fan's signed terms
add up to the polygon's (the shoelace formula). It changes no edge of the
surface: the fan's diagonals are inside the polygon, each shared by two of
its triangles. Polygons of fewer than 3 corners, lines and vertices are not
surface and are left out.

Coordinates: 3D Slicer states the coordinate system it wrote, in the title
line of a ``.vtk`` (``3D Slicer output. SPACE=RAS``) and in a string array
``SPACE`` of a ``.vtp``'s field data (:func:`coordinate_system`); RAS points
are turned to LPS, the pipeline's mesh coordinates, by negating x and y (a
rotation by 180 degrees about z: the winding and every mass property other
than the position are unchanged). A file that states nothing is taken as LPS,
what Slicer writes since 4.11, like an STL file.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import re

import numpy as np

from ..core.errors import UserError
from ..core.files import read_input_bytes
from . import stl

if TYPE_CHECKING:
    import os

    import numpy.typing as npt
    from typing import Any
    from collections.abc import Iterable

#: Negating x and y takes RAS to LPS (and back).
LPS_FROM_RAS = np.array([-1.0, -1.0, 1.0])
#: 3D Slicer's tag of the coordinate system, in a .vtk title line (vtkMRMLModelStorageNode).
_SPACE_TAG = re.compile(r"SPACE=(RAS|LPS)")
#: Legacy VTK dataset types other than polydata, as a user would say them.
_OTHER_LEGACY_TYPES = (
    ("IsFileUnstructuredGrid", "an unstructured grid (a volume mesh)"),
    ("IsFileStructuredPoints", "an image volume (structured points)"),
    ("IsFileStructuredGrid", "a structured grid"),
    ("IsFileRectilinearGrid", "a rectilinear grid"),
)
#: A VTK message's leading "ERROR: In file.cxx, line N" and "vtkClass (0x...): ", dropped from the user's line.
_VTK_MESSAGE_PREFIX = re.compile(r"^(?:ERROR|Warning|WARNING): In [^\n]*\n|^\s*vtk\w+ \(0x[0-9a-fA-F]+\): ", re.M)
#: The dataset type a VTK XML file declares on its VTKFile element.
_XML_TYPE = re.compile(rb"<VTKFile\b[^>]*?\btype=\"(\w+)\"")
#: Where the first of several VTK messages ends.
_NEXT_MESSAGE = re.compile(r"\n\s*\n")


def read_vtk_triangles(path: os.PathLike | str, kind: str) -> tuple[npt.NDArray[np.float64], int, str]:
    """The triangles of a ``.vtk`` or ``.vtp`` surface, in LPS.

    Parameters
    ----------
    path : str or os.PathLike
    kind : {"vtk", "vtp"}

    Returns
    -------
    triangles : (n, 3, 3) float64
        Corners in the file's length units, LPS, polygons first, then strips.
    unreferenced : int
        Points of the file that no triangle uses.
    space : str
        What the file says of its coordinates and what was done
        (``"RAS (SPACE=RAS), turned to LPS"``, ``"LPS (SPACE=LPS)"``,
        ``"not stated: taken as LPS"``).

    Raises
    ------
    UserError
        Missing, empty, unreadable, truncated or corrupt file; another VTK
        type; no polygons or strips; a cell that refers to a missing point;
        NaN or infinite coordinates.
    """
    what = "VTK" if kind == "vtk" else "VTP"
    data = read_input_bytes(path, f"a {what} mesh file")
    if len(data) == 0:
        raise UserError(path, "file is empty")
    _check_counts(data, kind, path)
    polydata, title = _read_polydata(data, kind, path)
    points, polys, strips = _arrays(polydata)
    faces = np.concatenate([polygon_triangles(*polys), strip_triangles(*strips)])
    if len(faces) == 0:
        rest = polydata.GetNumberOfLines() + polydata.GetNumberOfVerts()
        raise UserError(
            path,
            f"{what} file holds no polygons or triangle strips"
            + (" (only points or lines)" if rest else "")
            + f" ({len(points)} points): truncated, or not a surface",
        )
    if faces.min() < 0 or faces.max() >= len(points):
        raise UserError(path, f"a polygon refers to a point the file does not have ({len(points)} points)")
    stated = coordinate_system(title if kind == "vtk" else _field_space(polydata))
    if stated == "RAS":
        points = points * LPS_FROM_RAS
    triangles = points[faces]
    stl.check_triangles(triangles, path, f"{what} file")
    space = {"RAS": "RAS (SPACE=RAS), turned to LPS", "LPS": "LPS (SPACE=LPS)"}.get(stated, "not stated: taken as LPS")
    return triangles, int(len(points) - len(np.unique(faces))), space


def coordinate_system(text: str) -> str | None:
    """``"RAS"``, ``"LPS"`` or None: the ``SPACE=`` tag of 3D Slicer in a title line or field value.

    A ``.vtk`` title holds ``SPACE=RAS`` or ``SPACE=LPS``; a ``.vtp``'s
    ``SPACE`` field holds ``RAS`` or ``LPS`` alone (pass ``"SPACE=" + value``).
    """
    found = _SPACE_TAG.search(text or "")
    return found.group(1) if found else None


def polygon_triangles(offsets: npt.ArrayLike, connectivity: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Fan triangulation of polygons given as VTK cell arrays.

    Parameters
    ----------
    offsets : (p + 1,) int
        Start of each polygon in ``connectivity``, and its end.
    connectivity : (q,) int
        Point indices of all polygons, one after the other.

    Returns
    -------
    (t, 3) int64
        For a polygon (c0, ..., c[k-1]), k >= 3: (c0, c[j+1], c[j+2]) for
        j = 0 ... k - 3, in polygon order; polygons of fewer than 3 corners
        give none.
    """
    offsets = np.asarray(offsets, dtype=np.int64)
    connectivity = np.asarray(connectivity, dtype=np.int64)
    counts = np.maximum(np.diff(offsets) - 2, 0)
    start = np.repeat(offsets[:-1], counts)
    j = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    return np.stack([connectivity[start], connectivity[start + j + 1], connectivity[start + j + 2]], axis=1)


def strip_triangles(offsets: npt.ArrayLike, connectivity: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Triangles of triangle strips given as VTK cell arrays.

    Parameters
    ----------
    offsets : (s + 1,) int
    connectivity : (q,) int

    Returns
    -------
    (t, 3) int64
        For a strip (p0, ..., p[k-1]): (p[j], p[j+1], p[j+2]) for even j and
        (p[j+1], p[j], p[j+2]) for odd j, j = 0 ... k - 3, so every triangle
        has the first one's orientation.
    """
    offsets = np.asarray(offsets, dtype=np.int64)
    connectivity = np.asarray(connectivity, dtype=np.int64)
    counts = np.maximum(np.diff(offsets) - 2, 0)
    j = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    first = np.repeat(offsets[:-1], counts) + j
    odd = (j % 2).astype(bool)
    a, b = np.where(odd, first + 1, first), np.where(odd, first, first + 1)
    return np.stack([connectivity[a], connectivity[b], connectivity[first + 2]], axis=1)


def _read_polydata(data: bytes, kind: str, path: os.PathLike | str):
    """(vtkPolyData, title line or None) of a file's bytes; VTK's complaints become one UserError."""
    # lazy: vtkmodules (docs/design.md, Import costs)
    from vtkmodules.vtkCommonCore import VTK_STRING, vtkLogger, vtkOutputWindow, vtkStringOutputWindow
    from vtkmodules.util.misc import calldata_type

    messages = []

    @calldata_type(VTK_STRING)
    def collect(_caller: object, _event: object, text: str):
        messages.append(text)

    window, verbosity = vtkOutputWindow.GetInstance(), vtkLogger.GetCurrentVerbosityCutoff()
    quiet = vtkStringOutputWindow()  # messages of VTK's helper objects (the XML parser, the pipeline)
    vtkOutputWindow.SetInstance(quiet)
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    try:
        if kind == "vtk":
            from vtkmodules.vtkIOLegacy import vtkPolyDataReader  # lazy: vtkmodules (docs/design.md, Import costs)

            reader = vtkPolyDataReader()
            reader.ReadFromInputStringOn()
            reader.SetBinaryInputString(data, len(data))
            reader.AddObserver("ErrorEvent", collect)
            if not reader.IsFilePolyData():
                _refuse_other_type(reader, data, path)
        else:
            from vtkmodules.vtkIOXML import vtkXMLPolyDataReader  # lazy: vtkmodules (docs/design.md, Import costs)

            _check_xml_type(data, path)

            reader = vtkXMLPolyDataReader()
            reader.ReadFromInputStringOn()
            reader.SetInputString(data)
            reader.AddObserver("ErrorEvent", collect)
        reader.Update()
        # The helpers' messages (the XML parser's line and column) come before the reader's summary.
        texts = [quiet.GetOutput(), *messages] if quiet.GetOutput().strip() else messages
    finally:
        vtkOutputWindow.SetInstance(window)
        vtkLogger.SetStderrVerbosity(vtkLogger.ConvertToVerbosity(int(verbosity)))
    if texts:
        raise UserError(
            path,
            f"cannot be read as {'VTK' if kind == 'vtk' else 'VTP'} polydata, truncated or corrupt "
            f"(VTK: {_first_message(texts)})",
        )
    title = reader.GetHeader() if kind == "vtk" else None
    return reader.GetOutput(), title


#: Points and cells a VTK or VTP file may declare (docs/errors.md, Limits): 50 million, a 2.5 GB STL's worth.
#: VTK allocates what the header says before it reads a byte of it: a 100-byte VTP claiming 2^31 points
#: aborted the interpreter (std::bad_alloc), a legacy file claiming 6e9 ran out of memory (issue 21's fuzz).
ELEMENTS_MAX = 50_000_000
_XML_COUNTS = re.compile(rb'NumberOf(Points|Polys|Strips|Verts|Lines)\s*=\s*"\s*(\d+)\s*"')
_LEGACY_COUNTS = re.compile(rb"^\s*(POINTS|POLYGONS|TRIANGLE_STRIPS|VERTICES|LINES|CELLS)\s+(\d+)", re.MULTILINE)


def _check_counts(data: bytes, kind: str, path: os.PathLike | str):
    """Refuse a file whose header declares more points or cells than :data:`ELEMENTS_MAX`, before VTK reads it."""
    pattern = _XML_COUNTS if kind == "vtp" else _LEGACY_COUNTS
    for name, count in pattern.findall(data if kind == "vtp" else data[: 1 << 20]):
        if int(count) > ELEMENTS_MAX:
            raise UserError(
                path,
                f"declares {int(count):,} {name.decode('ascii').lower()}, more than the "
                f"{ELEMENTS_MAX:,} a mesh file may hold (docs/errors.md, Limits)",
            )


def _check_xml_type(data: bytes, path: os.PathLike | str):
    """Refuse a .vtp that is legacy VTK, or VTK XML of another type than PolyData (from its first kB)."""
    head = data[:1024]
    if head.lstrip().lower().startswith(b"# vtk datafile"):
        raise UserError(path, "is a legacy VTK file, not VTK XML: name it .vtk")
    declared = _XML_TYPE.search(head)
    if declared and declared.group(1) != b"PolyData":
        raise UserError(path, f"holds VTK XML {declared.group(1).decode('ascii')}, not PolyData (a surface mesh)")


def _refuse_other_type(reader: Any, data: bytes, path: os.PathLike | str):
    """Raise the UserError for a legacy file that is not polydata (another dataset, or no VTK file)."""
    head = data[:1024].lstrip()
    if head.startswith((b"<?xml", b"<VTKFile")):
        raise UserError(path, "is VTK XML, not a legacy VTK file: name it .vtp (PolyData)")
    if not head.lower().startswith(b"# vtk datafile"):
        raise UserError(path, "not a legacy VTK file: it does not begin with '# vtk DataFile Version'")
    for test, name in _OTHER_LEGACY_TYPES:
        if getattr(reader, test)():
            raise UserError(
                path,
                f"holds {name}, not a surface mesh (POLYDATA): "
                "save the model as a surface (.vtk polydata, .stl) in 3D Slicer",
            )
    raise UserError(
        path, "not a VTK polydata file: its dataset line does not say DATASET POLYDATA (or the file ends before it)"
    )


def _arrays(polydata: Any):
    """(points (m, 3) float64, (offsets, connectivity) of the polygons, of the strips)."""
    from vtkmodules.util.numpy_support import vtk_to_numpy  # lazy: vtkmodules (docs/design.md, Import costs)

    points = polydata.GetPoints()
    # A legacy file cut inside its POINTS leaves the rest of VTK's array unset (VTK does not say so): the
    # values may be anything, a signalling NaN too; they are checked later, and the file then has no cells.
    with np.errstate(invalid="ignore"):
        points = (
            np.zeros((0, 3)) if points is None else vtk_to_numpy(points.GetData()).astype(np.float64).reshape(-1, 3)
        )

    def cells(array: Any):
        return (
            vtk_to_numpy(array.GetOffsetsArray()).astype(np.int64),
            vtk_to_numpy(array.GetConnectivityArray()).astype(np.int64),
        )

    return points, cells(polydata.GetPolys()), cells(polydata.GetStrips())


def _field_space(polydata: Any):
    """``"SPACE=<value>"`` of a .vtp's ``SPACE`` field-data string, or None."""
    field = polydata.GetFieldData()
    array = field.GetAbstractArray("SPACE") if field is not None else None
    if array is None or array.GetNumberOfValues() < 1:
        return None
    return f"SPACE={array.GetValue(0)}"


def _first_message(texts: Iterable[str]):
    """The first of VTK's messages as one short line, without its source file and object address.

    The pipeline executive's "returned failure for request" (with a dump of
    its request) follows every reader error and says nothing of the file: it
    is skipped unless it is all there is.
    """
    found = [m for text in texts for m in _NEXT_MESSAGE.split(_VTK_MESSAGE_PREFIX.sub("", text).strip()) if m.strip()]
    useful = [m for m in found if "returned failure for request" not in m] or found
    text = re.sub(r"\s*for file:.*$", "", " ".join(useful[0].split()))
    return text if len(text) <= 200 else text[:197] + "..."
