"""VTK models as 3D Slicer saves them (.vtk legacy polydata, .vtp XML PolyData): pipeline/mesh/vtk_files.py.

The OpenEar bones (raw_ct/openear-alpha/, CC BY 4.0, Sieber et al. 2019) are
written inside the tests by VTK's own writers, the ones Slicer uses (legacy
4.2 and 5.1, ASCII and binary; XML ASCII, base64, raw and zlib-compressed
appended), as polygons and as triangle strips, in LPS and in RAS with
Slicer's ``SPACE=`` tag; each must give the mass properties of the STL it was
made from. Hand-written ASCII files check the closed forms of a box of quads
and of an L-shaped prism whose non-convex faces are fanned from a vertex
that sees part of the fan outside the face. No file is downloaded.
"""

import json
import shutil

import numpy as np
import pytest

from conftest import SAMPLE, one_line_error
from pipeline.core import specimen_files
from pipeline.core.errors import UserError
from pipeline.mesh import formats, massprops, stl, vtk_files

RAS = np.array([-1.0, -1.0, 1.0])


def sample_bone(name):
    vertices, faces, _ = stl.load_mesh(SAMPLE / f"{name}.stl")
    return vertices, faces


def polydata(vertices, faces, strips=False, space=None, dtype=np.float32):
    """A vtkPolyData of triangles (float32 points, as Slicer stores them), or of strips of them."""
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkPoints, vtkStringArray
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
    from vtkmodules.vtkFiltersCore import vtkStripper

    points = vtkPoints()
    points.SetData(numpy_to_vtk(np.ascontiguousarray(vertices, dtype=dtype), deep=True))
    cells = vtkCellArray()
    offsets = np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64)
    cells.SetData(
        numpy_to_vtkIdTypeArray(offsets, deep=True),
        numpy_to_vtkIdTypeArray(np.ascontiguousarray(faces, dtype=np.int64).ravel(), deep=True),
    )
    data = vtkPolyData()
    data.SetPoints(points)
    data.SetPolys(cells)
    if strips:
        stripper = vtkStripper()
        stripper.SetInputData(data)
        stripper.Update()
        data = stripper.GetOutput()
        assert data.GetNumberOfStrips() > 0 and data.GetNumberOfPolys() == 0
    if space:  # Slicer's tag of a .vtp: a field-data string array SPACE
        tag = vtkStringArray()
        tag.SetName("SPACE")
        tag.InsertNextValue(space)
        data.GetFieldData().AddArray(tag)
    return data


def write_vtk(path, data, binary=True, version=42, title="3D Slicer output. SPACE=LPS"):
    from vtkmodules.vtkIOLegacy import vtkPolyDataWriter

    writer = vtkPolyDataWriter()
    writer.SetInputData(data)
    writer.SetFileVersion(version)
    writer.SetFileType(2 if binary else 1)
    writer.SetHeader(title)
    writer.SetFileName(str(path))
    assert writer.Write() == 1
    return path


def write_vtp(path, data, mode="zlib"):
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter, vtkXMLWriter

    writer = vtkXMLPolyDataWriter()
    writer.SetInputData(data)
    writer.SetDataMode({"ascii": vtkXMLWriter.Ascii, "base64": vtkXMLWriter.Binary}.get(mode, vtkXMLWriter.Appended))
    writer.SetCompressorType(vtkXMLWriter.ZLIB if mode == "zlib" else vtkXMLWriter.NONE)
    writer.SetFileName(str(path))
    assert writer.Write() == 1
    return path


def mass_properties(path):
    vertices, faces, _ = formats.read_mesh(path)
    return massprops.mass_properties(vertices, faces, 2.2)


def assert_same_mass_properties(got, want, rtol=1e-9):
    """Volume and inertia within ``rtol``; the centre of mass within ``rtol`` of a 5 mm bone."""
    assert got["volume_mm3"] == pytest.approx(want["volume_mm3"], rel=rtol)
    np.testing.assert_allclose(got["center_of_mass_mm"], want["center_of_mass_mm"], rtol=0, atol=5.0 * rtol)
    np.testing.assert_allclose(
        got["inertia_mg_mm2"], want["inertia_mg_mm2"], rtol=rtol, atol=rtol * np.abs(want["inertia_mg_mm2"]).max()
    )


# --- Slicer's files of a real bone ------------------------------------------------------------


VARIANTS = {
    "vtk-4.2-binary": lambda p, d: write_vtk(p.with_suffix(".vtk"), d),
    "vtk-4.2-ascii": lambda p, d: write_vtk(p.with_suffix(".vtk"), d, binary=False),
    "vtk-5.1-binary": lambda p, d: write_vtk(p.with_suffix(".vtk"), d, version=51),
    "vtp-zlib-appended": lambda p, d: write_vtp(p.with_suffix(".vtp"), d, "zlib"),
    "vtp-raw-appended": lambda p, d: write_vtp(p.with_suffix(".vtp"), d, "raw"),
    "vtp-base64": lambda p, d: write_vtp(p.with_suffix(".vtp"), d, "base64"),
    "vtp-ascii": lambda p, d: write_vtp(p.with_suffix(".vtp"), d, "ascii"),
}


@pytest.fixture(scope="module")
def stapes():
    vertices, faces = sample_bone("stapes")
    return vertices, faces, massprops.mass_properties(vertices, faces, 2.2)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("space", ["LPS", "RAS"])
def test_slicer_files_of_the_stapes_give_the_stl_mass_properties(tmp_path, stapes, variant, space):
    vertices, faces, want = stapes
    stored = vertices * RAS if space == "RAS" else vertices  # what Slicer writes for a RAS file
    data = polydata(stored, faces, space=space)
    if variant.startswith("vtk"):
        path = write_vtk(
            tmp_path / "stapes.vtk",
            data,
            binary="binary" in variant,
            version=int(variant[4] + variant[6]),
            title=f"3D Slicer output. SPACE={space}",
        )
    else:
        path = VARIANTS[variant](tmp_path / "stapes", data)
    mesh = formats.read_mesh_file(path)
    assert mesh.coordinate_system == ("RAS (SPACE=RAS), turned to LPS" if space == "RAS" else "LPS (SPACE=LPS)")
    np.testing.assert_array_equal(mesh.faces, faces)
    got = massprops.mass_properties(mesh.vertices_mm, mesh.faces, 2.2)
    if variant == "vtk-4.2-ascii":
        # VTK's legacy ASCII writer prints 6 significant digits (%g), so does Slicer's uncompressed .vtk:
        # corners within 5e-6 of their size (measured 4.9e-6), mass properties within 1e-5 (measured 7e-7).
        np.testing.assert_allclose(mesh.vertices_mm, vertices, rtol=5e-6, atol=0)
        assert_same_mass_properties(got, want, rtol=1e-5)
    else:
        # The same float32 corners, merged the same way: the STL's very arrays.
        np.testing.assert_array_equal(mesh.vertices_mm, vertices)
        assert_same_mass_properties(got, want, rtol=0)


@pytest.mark.parametrize("suffix", [".vtk", ".vtp"])
def test_triangle_strips_give_the_stl_mass_properties(tmp_path, stapes, suffix):
    vertices, faces, want = stapes
    data = polydata(vertices * RAS, faces, strips=True, space="RAS")
    path = (
        write_vtk(tmp_path / "s.vtk", data, title="vtkMRMLModelNode1 SPACE=RAS")
        if suffix == ".vtk"
        else write_vtp(tmp_path / "s.vtp", data)
    )
    vertices_read, faces_read, _ = formats.read_mesh(path)
    assert len(faces_read) == len(faces)
    got = massprops.mass_properties(vertices_read, faces_read, 2.2)
    assert got["volume_mm3"] > 0  # every second triangle of a strip reversed: the surface still faces out
    assert_same_mass_properties(got, want)


def test_a_file_that_states_no_space_is_lps(tmp_path, stapes):
    vertices, faces, want = stapes
    path = write_vtk(tmp_path / "plain.vtk", polydata(vertices, faces), title="written by another tool")
    mesh = formats.read_mesh_file(path)
    assert mesh.coordinate_system == "not stated: taken as LPS"
    np.testing.assert_array_equal(mesh.vertices_mm, vertices)


# --- hand-written ASCII files, closed forms ----------------------------------------------------------


BOX_42 = """# vtk DataFile Version 4.2
vtkMRMLModelNode1 SPACE=RAS
ASCII
DATASET POLYDATA
POINTS 8 float
{points}
POLYGONS 6 30
4 0 3 2 1
4 4 5 6 7
4 0 1 5 4
4 1 2 6 5
4 2 3 7 6
4 3 0 4 7
"""

BOX_51 = """# vtk DataFile Version 5.1
vtkMRMLModelNode1 SPACE=RAS
ASCII
DATASET POLYDATA
POINTS 8 float
{points}
POLYGONS 7 24
OFFSETS vtktypeint64
0 4 8 12 16 20 24
CONNECTIVITY vtktypeint64
0 3 2 1 4 5 6 7 0 1 5 4 1 2 6 5 2 3 7 6 3 0 4 7
"""


def box_points(size, center):
    """Corners of an axis-aligned box, bottom face then top face, each counter-clockwise seen from +z."""
    a, b, c = np.asarray(size) / 2
    corners = np.array(
        [[-a, -b, -c], [a, -b, -c], [a, b, -c], [-a, b, -c], [-a, -b, c], [a, -b, c], [a, b, c], [-a, b, c]]
    )
    return corners + center


@pytest.mark.parametrize("template", [BOX_42, BOX_51], ids=["4.2", "5.1"])
def test_hand_written_ras_box_of_quads(tmp_path, template):
    size, center_ras = np.array([2.0, 3.0, 5.0]), np.array([1.5, -4.0, 2.5])
    points = "\n".join(" ".join(f"{x:g}" for x in p) for p in box_points(size, center_ras))
    path = tmp_path / "box.vtk"
    path.write_text(template.format(points=points))
    mesh = formats.read_mesh_file(path)
    assert len(mesh.faces) == 12 and mesh.coordinate_system.startswith("RAS")
    props = massprops.mass_properties(mesh.vertices_mm, mesh.faces, 1.0)
    a, b, c = size
    assert props["volume_mm3"] == pytest.approx(a * b * c, rel=1e-12)  # outward: positive
    np.testing.assert_allclose(props["center_of_mass_mm"], center_ras * RAS, atol=1e-12)  # x and y negated
    mass = a * b * c
    np.testing.assert_allclose(
        props["inertia_mg_mm2"], np.diag([b * b + c * c, a * a + c * c, a * a + b * b]) * mass / 12, atol=1e-10
    )


L_PRISM = """# vtk DataFile Version 4.2
an L-shaped prism; its end faces are single non-convex hexagons
ASCII
DATASET POLYDATA
POINTS 12 double
{points}
POLYGONS 8 44
6 2 1 0 5 4 3
6 8 9 10 11 6 7
4 0 1 7 6
4 1 2 8 7
4 2 3 9 8
4 3 4 10 9
4 4 5 11 10
4 5 0 6 11
"""


def test_fan_of_a_non_convex_face_is_exact(tmp_path):
    """An L-shaped prism (area 3, height h); each end face is fanned from the reflex corner's neighbour,
    so one triangle of each fan lies outside the L and counts negative, as the shoelace formula has it."""
    h = 0.7
    outline = np.array([[2, 1], [1, 1], [1, 2], [0, 2], [0, 0], [2, 0]], dtype=float)  # counter-clockwise
    points = np.concatenate([np.c_[outline, np.zeros(6)], np.c_[outline, np.full(6, h)]])
    path = tmp_path / "l.vtk"
    path.write_text(L_PRISM.format(points="\n".join(" ".join(repr(float(x)) for x in p) for p in points)))
    vertices, faces, _ = formats.read_mesh(path)
    props = massprops.mass_properties(vertices, faces, 1.0)
    assert props["volume_mm3"] == pytest.approx(3 * h, rel=1e-12)
    # Centroid of the L: the 2x1 bar (centre (1, 0.5)) and the 1x1 square (centre (0.5, 1.5)).
    np.testing.assert_allclose(props["center_of_mass_mm"], [(2 * 1 + 0.5) / 3, (2 * 0.5 + 1.5) / 3, h / 2], atol=1e-12)
    from pipeline.mesh.description import mesh_report

    assert mesh_report(vertices, faces)["closed"]  # the fan's diagonals are interior edges of two triangles


def test_fan_and_strip_kernels():
    offsets, connectivity = np.array([0, 3, 5, 10]), np.array([7, 8, 9, 1, 2, 10, 11, 12, 13, 14])
    np.testing.assert_array_equal(
        vtk_files.polygon_triangles(offsets, connectivity), [[7, 8, 9], [10, 11, 12], [10, 12, 13], [10, 13, 14]]
    )  # the 2-gon gives none
    np.testing.assert_array_equal(
        vtk_files.strip_triangles(np.array([0, 5]), np.array([0, 1, 2, 3, 4])), [[0, 1, 2], [2, 1, 3], [2, 3, 4]]
    )


# --- bad files: one line, exit 2, nothing written ---------------------------------------------------


def bad_files(folder, stapes_data):
    ascii_file = write_vtk(folder / "a.vtk", stapes_data, binary=False).read_bytes()
    binary_file = write_vtk(folder / "b.vtk", stapes_data).read_bytes()
    xml = write_vtp(folder / "c.vtp", stapes_data).read_bytes()
    legacy = b"# vtk DataFile Version 4.2\nx\nASCII\nDATASET "
    return {
        "truncated-ascii.vtk": (ascii_file[: len(ascii_file) * 2 // 3], "truncated or corrupt"),
        "truncated-binary.vtk": (binary_file[: len(binary_file) * 2 // 3], "truncated or corrupt"),
        "truncated-zlib.vtp": (xml[: len(xml) // 2], "truncated or corrupt"),
        "cut-in-points.vtk": (ascii_file[:400], "no polygons"),
        "image.vtk": (
            legacy + b"STRUCTURED_POINTS\nDIMENSIONS 2 2 2\nSPACING 1 1 1\nORIGIN 0 0 0\n",
            "an image volume",
        ),
        "grid.vtk": (
            legacy + b"UNSTRUCTURED_GRID\nPOINTS 4 float\n0 0 0 1 0 0 0 1 0 0 0 1\nCELLS 1 5\n4 0 1 2 3\n"
            b"CELL_TYPES 1\n10\n",
            "unstructured grid",
        ),
        "lines.vtk": (
            legacy + b"POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 0 1 0\nLINES 1 3\n2 0 1\n",
            "no polygons or triangle strips (only points or lines)",
        ),
        "nan.vtk": (legacy + b"POLYDATA\nPOINTS 3 float\n0 0 0 nan 0 0 0 1 0\nPOLYGONS 1 4\n3 0 1 2\n", "NaN"),
        "index.vtk": (
            legacy + b"POLYDATA\nPOINTS 3 float\n0 0 0 1 0 0 0 1 0\nPOLYGONS 1 4\n3 0 1 9\n",
            "refers to a point the file does not have",
        ),
        # Counts past the bound are refused before VTK allocates them (a VTP claiming 2^31 once aborted Python).
        "huge.vtk": (legacy + b"POLYDATA\nPOINTS 100000000000 float\n0 0 0\n", "declares 100,000,000,000 points"),
        "huge.vtp": (
            b'<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="2147483648" NumberOfPolys="1">'
            b"</Piece></PolyData></VTKFile>",
            "declares 2,147,483,648 points, more than the 50,000,000",
        ),
        "garbage.vtk": (b"hello\n", "not a legacy VTK file"),
        "garbage.vtp": (b"\x1f\x8b\x08 not xml", "cannot be read as VTP"),
        "empty.vtk": (b"", "file is empty"),
        "xml.vtk": (xml, "name it .vtp"),
        "legacy.vtp": (binary_file, "name it .vtk"),
        "grid.vtp": (
            b'<?xml version="1.0"?>\n<VTKFile type="UnstructuredGrid" version="0.1"></VTKFile>\n',
            "VTK XML UnstructuredGrid, not PolyData",
        ),
    }


def test_bad_vtk_files_are_one_line_and_write_nothing(cli, tmp_path, stapes):
    vertices, faces, _ = stapes
    for name, (data, fragment) in bad_files(tmp_path, polydata(vertices, faces)).items():
        path = tmp_path / name
        path.write_bytes(data)
        out = tmp_path / f"out-{name.replace('.', '-')}"
        one_line_error(cli("ingest", path, "-o", out), name, fragment)
        assert not out.exists()
    (tmp_path / "dir.vtk").mkdir()
    with pytest.raises(UserError, match="is a directory"):
        formats.read_mesh(tmp_path / "dir.vtk")


# --- a specimen folder of VTK models ---------------------------------------------------------------


def test_specimen_of_three_vtk_models_ingests_to_the_stl_specimen_bytes(cli, tmp_path):
    """Three Slicer models (binary LPS .vtk, binary RAS .VTK, zlib RAS .vtp) and a two-line specimen.toml:
    stage 01 writes the STL specimen's very bytes, so every later stage of `make all` runs as on it."""
    folder = tmp_path / "raw" / "vtk-ear"
    folder.mkdir(parents=True)
    malleus, incus, stapes = (sample_bone(b) for b in ("malleus", "incus", "stapes"))
    write_vtk(folder / "Malleus.vtk", polydata(*malleus))
    # incus.stl is ASCII with 9 digits, not float32: its model keeps double points.
    write_vtk(
        folder / "incus.VTK", polydata(incus[0] * RAS, incus[1], dtype=np.float64), title="vtkMRMLModelNode2 SPACE=RAS"
    )
    write_vtp(folder / "STAPES.vtp", polydata(stapes[0] * RAS, stapes[1], space="RAS"))
    (folder / "specimen.toml").write_text('species = "human"\nmesh_units = "mm"\n')
    reference = tmp_path / "raw" / "stl-ear"
    reference.mkdir()
    for bone in ("malleus", "incus", "stapes"):
        shutil.copy(SAMPLE / f"{bone}.stl", reference / f"{bone}.stl")
    shutil.copy(folder / "specimen.toml", reference / "specimen.toml")
    # make sees the three models as the specimen's inputs (the makefile fragment's INPUTS_vtk-ear).
    described = specimen_files.describe(folder)
    assert described["kind"] == "mesh"
    assert sorted(p.name for p in described["inputs"]) == ["Malleus.vtk", "STAPES.vtp", "incus.VTK"]
    out = tmp_path / "outputs"
    for root in (folder, reference):
        result = cli("ingest", "--specimen", root, "--out-root", out, "--quiet")
        assert result.status == 0, result.err
    vtk_stage, stl_stage = out / "vtk-ear" / "01_ingest", out / "stl-ear" / "01_ingest"
    for name in ("malleus.stl", "incus.stl", "stapes.stl", "massprops.json"):
        assert (vtk_stage / name).read_bytes() == (stl_stage / name).read_bytes(), name
    report = json.loads((vtk_stage / "report.json").read_text())["bones"]
    assert {b: r["format"] for b, r in report.items()} == {"malleus": "vtk", "incus": "vtk", "stapes": "vtp"}
    assert report["incus"]["coordinate_system"] == "RAS (SPACE=RAS), turned to LPS"
    assert report["malleus"]["coordinate_system"] == "LPS (SPACE=LPS)"


@pytest.mark.parametrize("binary", [True, False], ids=["binary", "ascii"])
def test_an_stl_with_slicers_space_ras_tag_is_turned_to_lps(tmp_path, stapes, binary):
    """Slicer's STL export writes the same tag into the header (binary) or the solid line (ASCII)."""
    from vtkmodules.vtkIOGeometry import vtkSTLWriter

    vertices, faces, want = stapes
    for space, stored in (("RAS", vertices * RAS), ("LPS", vertices)):
        writer = vtkSTLWriter()
        writer.SetInputData(polydata(stored, faces))
        writer.SetFileType(2 if binary else 1)
        writer.SetHeader(f"3D Slicer output. SPACE={space}")
        writer.SetFileName(str(tmp_path / f"{space}.stl"))
        assert writer.Write() == 1
        mesh = formats.read_mesh_file(tmp_path / f"{space}.stl")
        assert mesh.coordinate_system == ("RAS (SPACE=RAS), turned to LPS" if space == "RAS" else "LPS (SPACE=LPS)")
        got = massprops.mass_properties(mesh.vertices_mm, mesh.faces, 2.2)
        assert_same_mass_properties(got, want, rtol=1e-9 if binary else 1e-5)
    assert formats.read_mesh_file(SAMPLE / "stapes.stl").coordinate_system is None  # untagged: LPS, as before
