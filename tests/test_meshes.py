"""Mesh formats (pipeline/mesh/formats.py), scene transforms, and the merge tolerance.

The OpenEar bones (raw_ct/openear-alpha/, CC BY 4.0, Sieber et al. 2019) are
written to OBJ, PLY, OFF, GLB, glTF and 3MF by trimesh inside each test; no
file is copied.
"""

import json

import numpy as np
import pytest
import trimesh
from trimesh.exchange import gltf, obj, off, ply, threemf

from pipeline.mesh import description
from pipeline.mesh import massprops, formats, stl
from pipeline.core.errors import UserError

from conftest import SAMPLE, icosphere, random_rotation

BONES = ("malleus", "incus", "stapes")


def bone(name):
    """An OpenEar bone as its single-precision source has it (incus.stl is ASCII, 9 digits: float32 exact)."""
    vertices, faces, _ = stl.load_mesh(SAMPLE / f"{name}.stl")
    return vertices.astype(np.float32).astype(np.float64), faces


def as_trimesh(vertices, faces):
    return trimesh.Trimesh(vertices, faces, process=False)


def export(path, scene_or_mesh):
    """Write ``scene_or_mesh`` in the format of ``path``'s suffix, losslessly where the format allows."""
    kind = path.suffix.lower()[1:]
    scene = scene_or_mesh if isinstance(scene_or_mesh, trimesh.Scene) else trimesh.Scene(scene_or_mesh)
    mesh = scene_or_mesh if isinstance(scene_or_mesh, trimesh.Trimesh) else None
    if kind == "obj":
        data = obj.export_obj(mesh, digits=17, include_normals=False).encode()
    elif kind == "off":
        data = off.export_off(mesh, digits=17).encode()
    elif kind == "ply":
        data = ply.export_ply(mesh, encoding="binary")
    elif kind == "glb":
        data = gltf.export_glb(scene)
    elif kind == "3mf":
        data = threemf.export_3MF(scene)
    elif kind == "gltf":
        for name, blob in gltf.export_gltf(scene).items():
            (path.parent / (path.name if name == "model.gltf" else name)).write_bytes(blob)
        return path
    else:
        raise ValueError(kind)
    path.write_bytes(data)
    return path


def volume_and_centroid(vertices, faces):
    record = massprops.mass_properties(vertices, faces, 1.0, check_closed=False)
    return record["volume_mm3"], np.array(record["center_of_mass_mm"]), record


# --- every format gives the same bone ---------------------------------------------


@pytest.mark.parametrize("name", BONES)
def test_every_format_gives_the_same_bone(tmp_path, name):
    vertices, faces = bone(name)
    volume, centroid, _ = volume_and_centroid(vertices, faces)
    suffixes = {".OBJ": 1e-15, ".ply": 0.0, ".Off": 1e-15, ".glb": 0.0, ".gltf": 0.0, ".3MF": 0.0}
    for suffix, coordinate_error in suffixes.items():
        path = export(tmp_path / f"{name}{suffix}", as_trimesh(vertices, faces))
        read_vertices, read_faces, fmt = formats.read_mesh(path, "mm")
        assert fmt == suffix.lower()[1:]
        # The same triangles in the same order: the same merged arrays as the STL route.
        assert np.array_equal(read_faces, faces), suffix
        assert np.abs(read_vertices - vertices).max() <= coordinate_error, suffix
        read_volume, read_centroid, _ = volume_and_centroid(read_vertices, read_faces)
        assert read_volume == pytest.approx(volume, rel=1e-9), suffix
        assert np.abs(read_centroid - centroid).max() <= 1e-9 * np.ptp(vertices, axis=0).max(), suffix
        assert description.mesh_report(read_vertices, read_faces)["closed"], suffix


def test_stl_route_is_unchanged():
    vertices, faces, _ = stl.load_mesh(SAMPLE / "incus.stl")
    mesh = formats.read_mesh_file(SAMPLE / "incus.stl")
    assert mesh.format == "ascii" and np.array_equal(mesh.faces, faces) and np.array_equal(mesh.vertices_mm, vertices)
    assert (mesh.merge_tolerance, mesh.vertices_merged_by_tolerance, mesh.unreferenced_vertices) == (0.0, 0, 0)


def test_units_come_from_the_caller_and_cm_is_ten_mm(tmp_path):
    vertices, faces = bone("stapes")
    path = export(tmp_path / "stapes.glb", as_trimesh(vertices / 10.0, faces))  # glTF says metres; ignored
    read_vertices, _, _ = formats.read_mesh(path, "cm")
    assert np.abs(read_vertices - vertices).max() < 1e-6
    read_um, _, _ = formats.read_mesh(path, "um")
    assert np.abs(read_um * 1e4 - read_vertices).max() < 1e-9


def test_3mf_unit_that_disagrees_is_warned(tmp_path, warned):
    path = export(tmp_path / "stapes.3mf", as_trimesh(*bone("stapes")))
    formats.read_mesh(path, "mm")
    assert warned() == ""
    formats.read_mesh(path, "um")
    err = warned()
    assert "declares its units as mm" in err and "read in um" in err and len(err.strip().splitlines()) == 1


# --- scene graphs: transforms and several geometries ------------------------------


@pytest.mark.parametrize("suffix", [".glb", ".3mf", ".gltf"])
def test_node_transform_is_applied(tmp_path, suffix):
    vertices, faces = bone("malleus")
    volume, centroid, record = volume_and_centroid(vertices, faces)
    scale, rotation, shift = 1.5, random_rotation(np.random.default_rng(3)), np.array([10.0, -4.0, 2.5])
    matrix = np.eye(4)
    matrix[:3, :3], matrix[:3, 3] = scale * rotation, shift
    scene = trimesh.Scene()
    scene.add_geometry(as_trimesh(vertices, faces), node_name="malleus", transform=matrix)
    read_vertices, read_faces, _ = formats.read_mesh(export(tmp_path / f"moved{suffix}", scene))
    read_volume, read_centroid, read_record = volume_and_centroid(read_vertices, read_faces)
    assert read_volume == pytest.approx(scale**3 * volume, rel=1e-9)
    assert np.abs(read_centroid - (scale * rotation @ centroid + shift)).max() < 1e-9 * 10
    assert np.allclose(
        read_record["principal_moments_mg_mm2"], scale**5 * np.array(record["principal_moments_mg_mm2"]), rtol=1e-8
    )
    assert description.mesh_report(read_vertices, read_faces)["orientation"] == "outward"


def test_mirroring_node_keeps_the_surface_outward(tmp_path):
    vertices, faces = bone("incus")
    volume, centroid, _ = volume_and_centroid(vertices, faces)
    mirror = np.diag([1.0, 1.0, -1.0, 1.0])
    scene = trimesh.Scene()
    scene.add_geometry(as_trimesh(vertices, faces), node_name="incus", transform=mirror)
    read_vertices, read_faces, _ = formats.read_mesh(export(tmp_path / "mirrored.glb", scene))
    report = description.mesh_report(read_vertices, read_faces)
    assert report["orientation"] == "outward" and report["signed_volume_mm3"] == pytest.approx(volume, rel=1e-9)
    assert np.allclose(volume_and_centroid(read_vertices, read_faces)[1], centroid * [1, 1, -1], atol=1e-9)


@pytest.mark.parametrize("suffix", [".glb", ".3mf"])
def test_geometries_of_one_file_are_concatenated(tmp_path, suffix):
    scene = trimesh.Scene()
    parts = [bone(name) for name in BONES]
    for name, (vertices, faces) in zip(BONES, parts):
        scene.add_geometry(as_trimesh(vertices, faces), node_name=name)
    read_vertices, read_faces, _ = formats.read_mesh(export(tmp_path / f"chain{suffix}", scene))
    assert len(read_faces) == sum(len(f) for _, f in parts)
    total = sum(volume_and_centroid(v, f)[0] for v, f in parts)
    assert volume_and_centroid(read_vertices, read_faces)[0] == pytest.approx(total, rel=1e-9)
    assert description.mesh_report(read_vertices, read_faces)["connected_components"] == 3


def test_obj_objects_are_concatenated(tmp_path):
    a, b = icosphere(1), icosphere(1)
    text = "o first\n" + "".join(f"v {x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in a[0])
    text += "".join(f"f {i + 1} {j + 1} {k + 1}\n" for i, j, k in a[1])
    text += "o second\n" + "".join(f"v {x + 5.0:.17g} {y:.17g} {z:.17g}\n" for x, y, z in b[0])
    n = len(a[0])
    text += "".join(f"f {i + n + 1} {j + n + 1} {k + n + 1}\n" for i, j, k in b[1])
    path = tmp_path / "two.obj"
    path.write_text(text)
    vertices, faces, _ = formats.read_mesh(path)
    assert len(faces) == 2 * len(a[1]) and len(vertices) == 2 * n
    assert description.mesh_report(vertices, faces)["connected_components"] == 2


def test_degenerate_faces_kept_unreferenced_vertices_counted(tmp_path):
    """No trimesh processing: what the STL route keeps, every route keeps."""
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [7, 7, 7], [0.5, 0, 0]], dtype=float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3], [0, 5, 1], [3, 3, 2]])  # two degenerate
    stl_path = tmp_path / "t.stl"
    stl.write_stl(stl_path, vertices, faces)
    reference = formats.read_mesh_file(stl_path)
    for suffix in (".ply", ".off", ".glb"):
        mesh = formats.read_mesh_file(export(tmp_path / f"t{suffix}", as_trimesh(vertices, faces)))
        assert np.array_equal(mesh.faces, reference.faces), suffix
        assert np.array_equal(mesh.vertices_mm, reference.vertices_mm), suffix
        assert mesh.unreferenced_vertices == 1, suffix  # vertex 4 is in the file, on no triangle
        assert description.mesh_report(mesh.vertices_mm, mesh.faces)["degenerate_faces"] == 2


# --- bad files: one line, never a traceback ---------------------------------------


def _gltf_without_buffer(tmp_path):
    path = export(tmp_path / "lost.gltf", as_trimesh(*icosphere(1)))
    for buffer in tmp_path.glob("*.bin"):
        buffer.unlink()
    return path


BAD_FILES = {
    "bone.vtu": (
        b"<VTKFile",
        "unknown mesh format '.vtu'; supported: .stl, .obj, .ply, .off, .glb, .gltf, .3mf, .vtk, .vtp",
    ),
    "bone.vtk": (b"# vtk DataFile", "does not say DATASET POLYDATA (or the file ends before it)"),
    "bone": (b"solid x", "no suffix"),
    "empty.glb": (b"", "file is empty"),
    "noise.glb": (bytes(range(256)) * 8, "cannot be read as GLB"),
    "noise.3mf": (b"PK\x03\x04" + bytes(200), "cannot be read as 3MF"),
    "short.off": (b"OFF\n3 1 0\n0 0 0\n1 0 0\n", "cannot be read as OFF"),
    "badply.ply": (
        b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nend_header\n1 2\n",
        "cannot be read as PLY",
    ),
    "index.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "cannot be read as OBJ"),
    "points.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no triangles (only points or lines)"),
    "lines.obj": (b"v 0 0 0\nv 1 0 0\nv 0 1 0\nl 1 2 3\n", "no triangles (only points or lines)"),
    "cloud.ply": (
        b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
        b"end_header\n0 0 0\n1 0 0\n",
        "no triangles (only points or lines)",
    ),
    "nothing.gltf": (b'{"asset": {"version": "2.0"}}', "no triangles"),
    "nan.obj": (b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or infinite"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_files_are_one_line_errors(tmp_path, name):
    data, fragment = BAD_FILES[name]
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(UserError) as info:
        formats.read_mesh(path)
    message = str(info.value)
    assert message.startswith(str(path)) and fragment in message and "\n" not in message


def test_gltf_without_its_buffer(tmp_path):
    path = _gltf_without_buffer(tmp_path)
    with pytest.raises(UserError, match="cannot be read as GLTF") as info:
        formats.read_mesh(path)
    assert "\n" not in str(info.value)


def test_missing_and_folder(tmp_path):
    with pytest.raises(UserError, match="no such file"):
        formats.read_mesh(tmp_path / "gone.glb")
    (tmp_path / "folder.obj").mkdir()
    with pytest.raises(UserError, match="is a directory"):
        formats.read_mesh(tmp_path / "folder.obj")


def test_cli_on_a_corrupt_file_exits_2_and_writes_nothing(cli, tmp_path):
    (tmp_path / "incus.glb").write_bytes(b"glTF" + bytes(100))
    result = cli("massprops", tmp_path / "incus.glb", "--json")
    assert result.status == 2 and result.out == "" and "cannot be read as GLB" in result.err
    assert len(result.err.strip().splitlines()) == 1
    result = cli("ingest", SAMPLE / "malleus.stl", tmp_path / "incus.glb", "-o", tmp_path / "out")
    assert result.status == 2 and not (tmp_path / "out").exists()


# --- stage 01 and massprops read every format ------------------------------------------


def test_ingest_from_glb_obj_3mf_writes_what_ingest_from_stl_writes(cli, tmp_path):
    sources = {}
    for name, suffix in zip(BONES, (".glb", ".obj", ".3mf")):
        sources[name] = export(tmp_path / f"{name}{suffix}", as_trimesh(*bone(name)))
    result = cli("ingest", *sources.values(), "-o", tmp_path / "from_formats", "--json")
    assert result.status == 0, result.err
    report = result.json()["bones"]
    assert {b: report[b]["format"] for b in BONES} == {"malleus": "glb", "incus": "obj", "stapes": "3mf"}
    (tmp_path / "stl").mkdir()
    for name in BONES:
        stl.write_stl(tmp_path / "stl" / f"{name}.stl", *bone(name))
    assert cli("ingest", *(tmp_path / "stl" / f"{b}.stl" for b in BONES), "-o", tmp_path / "from_stl").status == 0
    for name in (*(f"{b}.stl" for b in BONES), "massprops.json"):
        assert (tmp_path / "from_formats" / name).read_bytes() == (tmp_path / "from_stl" / name).read_bytes(), name
    stl_report = json.loads((tmp_path / "from_stl" / "report.json").read_text())["bones"]
    for b in BONES:
        differing = {k for k in report[b] if report[b][k] != stl_report[b][k]}
        assert differing == {"source", "format"}, (b, differing)


def test_massprops_reads_a_glb(cli, tmp_path):
    path = export(tmp_path / "Stapes.GLB", as_trimesh(*bone("stapes")))
    result = cli("massprops", path, "--json")
    assert result.status == 0, result.err
    assert result.json()["volume_mm3"] == pytest.approx(volume_and_centroid(*bone("stapes"))[0], rel=1e-12)


# --- merge tolerance ---------------------------------------------------------------


def exact_ascii_stl(path, triangles):
    """ASCII STL with every coordinate in 17 significant digits (float64 round trip)."""
    rows = "".join(
        "facet normal 0 0 0\nouter loop\n"
        + "".join(f"vertex {x:.17g} {y:.17g} {z:.17g}\n" for x, y, z in tri)
        + "endloop\nendfacet\n"
        for tri in triangles.tolist()
    )
    path.write_text(f"solid cad\n{rows}endsolid cad\n")
    return path


def cad_soup(relative_offset, seed=0):
    """A closed icosphere as a triangle soup whose odd faces have their corners moved.

    relative_offset None: one float64 step (about 1e-16 relative); else a
    random displacement of this length times the bounding-box diagonal.
    """
    vertices, faces = icosphere(2, radius=2.0)
    triangles = vertices[faces]
    if relative_offset is None:
        triangles[1::2] = np.nextafter(triangles[1::2], np.inf)
    else:
        rng = np.random.default_rng(seed)
        step = rng.normal(size=triangles[1::2].shape)
        step *= relative_offset * formats.bounding_box_diagonal(vertices) / np.linalg.norm(step, axis=-1, keepdims=True)
        triangles[1::2] += step
    return vertices, faces, triangles


def trimesh_merged(triangles):
    """trimesh's own vertex merge of the soup, the independent reference."""
    mesh = trimesh.Trimesh(triangles.reshape(-1, 3), np.arange(triangles.size // 3).reshape(-1, 3), process=False)
    mesh.merge_vertices()
    return mesh


def test_corners_a_float_step_apart_merge_where_trimesh_merges(tmp_path):
    vertices, faces, triangles = cad_soup(None)
    path = exact_ascii_stl(tmp_path / "cad.stl", triangles)
    read, _ = stl.read_stl(path)
    exact_vertices, exact_faces = stl.merge_vertices(read)
    assert description.mesh_report(exact_vertices, exact_faces)["boundary_edges"] > 0  # exact merge leaves it open
    mesh = formats.read_mesh_file(path)
    report = description.mesh_report(mesh.vertices_mm, mesh.faces)
    assert report["closed"] and report["genus"] == 0 and len(mesh.vertices_mm) == len(vertices)
    assert mesh.vertices_merged_by_tolerance == len(exact_vertices) - len(vertices) > 0
    assert mesh.merge_tolerance == formats.MERGE_TOLERANCE
    assert mesh.merge_tolerance_mm == pytest.approx(1e-9 * formats.bounding_box_diagonal(mesh.vertices_mm))
    reference = trimesh_merged(triangles)
    assert reference.is_watertight and len(reference.vertices) == len(mesh.vertices_mm)
    assert report["signed_volume_mm3"] == pytest.approx(reference.volume, rel=1e-12)
    # The same soup as OBJ (one vertex per corner) closes the same way.
    soup = as_trimesh(triangles.reshape(-1, 3), np.arange(len(faces) * 3).reshape(-1, 3))
    from_obj = formats.read_mesh_file(export(tmp_path / "cad.obj", soup))
    assert from_obj.vertices_merged_by_tolerance == mesh.vertices_merged_by_tolerance
    assert description.mesh_report(from_obj.vertices_mm, from_obj.faces)["closed"]


def test_corners_1e6_apart_need_a_larger_tolerance(tmp_path):
    vertices, faces, triangles = cad_soup(1e-6)
    path = exact_ascii_stl(tmp_path / "cad.stl", triangles)
    default = formats.read_mesh_file(path)
    assert not description.mesh_report(default.vertices_mm, default.faces)["closed"]
    assert default.merge_tolerance == 1e-9 and default.vertices_merged_by_tolerance == 0
    assert not trimesh_merged(triangles).is_watertight  # trimesh's merge does not close it either
    wider = formats.read_mesh_file(path, merge_tolerance=1e-5)
    report = description.mesh_report(wider.vertices_mm, wider.faces)
    assert report["closed"] and len(wider.vertices_mm) == len(vertices)
    assert wider.merge_tolerance == 1e-5 and wider.vertices_merged_by_tolerance > 0
    assert report["signed_volume_mm3"] == pytest.approx(
        volume_and_centroid(vertices, faces)[0], rel=1.5e-6
    )  # measured 5.2e-7 (2026-12-14)


def test_real_holes_stay_open():
    vertices, faces = icosphere(2)
    merged_vertices, merged_faces, merged = formats.merge_close_vertices(vertices, faces[3:], 1e-3)
    assert merged == 0 and np.array_equal(merged_faces, faces[3:]) and len(merged_vertices) == len(vertices)


def test_close_corners_inside_the_surface_are_left_alone(tmp_path):
    """Only corners of open edges merge: a tiny edge in a closed part of an open mesh stays."""
    vertices, faces = icosphere(2)
    a, b = faces[0, 0], faces[0, 1]
    c = faces[0, 2]
    other = next(i for i, f in enumerate(faces) if i and {a, b} <= set(f.tolist()))
    d = next(v for v in faces[other] if v not in (a, b))
    p = len(vertices)
    vertices = np.concatenate([vertices, [vertices[a] + 1e-8 * (vertices[b] - vertices[a])]])
    split = [[a, p, c], [p, b, c], [p, a, d], [b, p, d]]
    far = int(np.argmax(vertices[faces].mean(axis=1) @ -vertices[a]))  # the face opposite the tiny edge
    faces = np.concatenate([np.delete(faces, [0, other, far], axis=0), split])
    path = tmp_path / "split.ply"
    path.write_bytes(ply.export_ply(as_trimesh(vertices, faces), encoding="binary"))
    mesh = formats.read_mesh_file(path, merge_tolerance=1e-6)
    assert mesh.merge_tolerance == 1e-6 and mesh.vertices_merged_by_tolerance == 0
    report = description.mesh_report(mesh.vertices_mm, mesh.faces)
    assert report["degenerate_faces"] == 0 and report["boundary_loops"] == 1 and len(mesh.vertices_mm) == p + 1


def test_merge_close_vertices_keeps_the_first_of_each_group():
    triangles = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[1e-12, 0, 0], [0, 0, 1], [1, 0, 0]]], dtype=float)
    vertices, faces = stl.merge_vertices(triangles)
    merged_vertices, merged_faces, merged = formats.merge_close_vertices(vertices, faces, 1e-9)
    assert merged == 1 and merged_faces.tolist() == [[0, 1, 2], [0, 3, 1]]
    assert merged_vertices[0].tolist() == [0.0, 0.0, 0.0]


def test_cli_merge_tolerance(cli, tmp_path):
    _, _, triangles = cad_soup(1e-6, seed=1)
    path = exact_ascii_stl(tmp_path / "cad.stl", triangles)
    refused = cli("massprops", path, "--json")
    assert refused.status == 2 and "not closed" in refused.err
    accepted = cli("massprops", path, "--json", "--merge-tolerance", "1e-5")
    assert accepted.status == 0, accepted.err
    result = cli("ingest", path, "-o", tmp_path / "out", "--merge-tolerance", "1e-5", "--json")
    assert result.status == 0, result.err
    record = result.json()["bones"]["cad"]
    assert record["closed"] and record["merge_tolerance"] == 1e-5 and record["vertices_merged_by_tolerance"] > 0
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    assert manifest["parameters"]["merge_tolerance"] == 1e-5
    closed = cli("ingest", SAMPLE / "stapes.stl", "-o", tmp_path / "out2", "--json").json()["bones"]["stapes"]
    assert (closed["merge_tolerance"], closed["vertices_merged_by_tolerance"]) == (0, 0)
    for bad in ("-1", "nan", "0.5", "abc"):
        result = cli("ingest", path, "-o", tmp_path / "bad", "--merge-tolerance", bad)
        assert result.status == 2 and len(result.err.strip().splitlines()) == 1, bad
        assert not (tmp_path / "bad").exists()
