"""Stage 01 ingest: the report, the outputs, the manifest, determinism."""

import json

import numpy as np
import pytest

from pipeline.mesh import description
from pipeline.stages import ingest
from pipeline.mesh import stl
from pipeline.core.files import sha256_file
from pipeline.core.specimen import load_specimen

from conftest import SAMPLE, icosphere, torus


def test_report_of_closed_sphere_and_torus():
    report = description.mesh_report(*icosphere(3))
    assert report["closed"] and report["boundary_loops"] == 0 and report["genus"] == 0
    assert report["orientation"] == "outward"
    assert report["euler_characteristic"] == 2
    report = description.mesh_report(*torus(3.0, 1.0, 24, 12))
    assert report["closed"] and report["genus"] == 1


def test_report_counts_holes_components_and_defects():
    vertices, faces = icosphere(3)
    # Two holes: remove one face here, and a vertex fan (5 or 6 faces) there.
    fan = np.flatnonzero((faces == faces[300, 0]).any(axis=1))
    keep = np.setdiff1d(np.arange(len(faces)), np.concatenate([[0], fan]))
    holed = faces[keep]
    second = icosphere(2)[0] + [5.0, 0, 0]
    fin_tip = [[0.0, 0.0, 3.0]]
    vertices2 = np.concatenate([vertices, second, fin_tip])
    faces2 = np.concatenate([holed, icosphere(2)[1] + len(vertices)])
    # A degenerate face (repeated vertex) and a fin: a third face on an existing edge.
    a, b = holed[10, 0], holed[10, 1]
    faces2 = np.concatenate([faces2, [[a, a, b], [a, b, len(vertices2) - 1]]])
    report = description.mesh_report(vertices2, faces2)
    assert report["boundary_loops"] >= 2
    assert report["connected_components"] == 2
    assert report["degenerate_faces"] == 1
    assert report["nonmanifold_edges"] == 1
    assert not report["closed"]
    assert report["orientation"].startswith("undefined")


def test_report_flags_inside_out_and_inconsistent_winding():
    vertices, faces = icosphere(2)
    assert description.mesh_report(vertices, faces[:, ::-1])["orientation"].startswith("inward")
    mixed = faces.copy()
    mixed[:7] = mixed[:7, ::-1]
    report = description.mesh_report(vertices, mixed)
    assert report["misoriented_edges"] > 0 and not report["closed"]


def test_sample_specimen(tmp_path):
    specimen = load_specimen(SAMPLE)
    document = ingest.run_specimen(specimen, tmp_path)
    out = tmp_path / "openear-alpha" / "01_ingest"
    assert sorted(p.name for p in out.iterdir()) == [
        "incus.stl",
        "malleus.stl",
        "manifest.json",
        "massprops.json",
        "report.json",
        "stapes.stl",
    ]
    bones = document["bones"]
    assert {b: bones[b]["format"] for b in bones} == {"malleus": "binary", "incus": "ascii", "stapes": "binary"}
    assert {b: bones[b]["genus"] for b in bones} == {"malleus": 0, "incus": 0, "stapes": 1}
    # The files' own triangles and volumes (trimesh, independently of the pipeline's readers), and the
    # density specimen.toml states.
    import tomllib

    import trimesh

    density = tomllib.loads((SAMPLE / "specimen.toml").read_text())["massprops"]["density_mg_mm3"]
    masses = json.loads((out / "massprops.json").read_text())
    assert masses["density_mg_mm3"] == density
    for bone in ("malleus", "incus", "stapes"):
        source = trimesh.load(SAMPLE / f"{bone}.stl", process=False)
        assert bones[bone]["faces"] == len(source.faces), bone
        # measured 4.4e-16 (2026-12-14); round-off only (both sum the same float32 triangles), a floor of 1e-14
        assert bones[bone]["signed_volume_mm3"] == pytest.approx(source.volume, rel=1e-14), bone
        assert masses["bones"][bone]["mass_mg"] == pytest.approx(density * source.volume, rel=1e-14), bone
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["stage"] == "01_ingest"
    inputs = {item["path"].rsplit("/", 1)[-1]: item["sha256"] for item in manifest["inputs"]}
    assert inputs["malleus.stl"] == sha256_file(SAMPLE / "malleus.stl")
    assert "specimen.toml" in inputs
    outputs = {item["path"]: item["sha256"] for item in manifest["outputs"]}
    assert outputs["report.json"] == sha256_file(out / "report.json")
    assert manifest["versions"]["numpy"] == np.__version__


def test_rerun_is_byte_identical(tmp_path):
    specimen = load_specimen(SAMPLE)
    ingest.run_specimen(specimen, tmp_path / "a")
    ingest.run_specimen(specimen, tmp_path / "b")
    ingest.run_specimen(specimen, tmp_path / "b")  # replacing an existing folder
    first = sorted((tmp_path / "a").rglob("*"))
    second = sorted((tmp_path / "b").rglob("*"))
    assert [p.relative_to(tmp_path / "a") for p in first] == [p.relative_to(tmp_path / "b") for p in second]
    for a, b in zip(first, second):
        if a.is_file():
            assert a.read_bytes() == b.read_bytes(), a.name


def test_output_is_binary_stl_in_mm(tmp_path):
    vertices, faces = icosphere(3, radius=1.5)
    source = tmp_path / "stapes.stl"
    stl.write_stl(source, vertices * 1000.0, faces, binary=False)
    ingest.run({"stapes": source}, tmp_path / "out", units="um")
    triangles, fmt = stl.read_stl(tmp_path / "out" / "stapes.stl")
    assert fmt == "binary"
    assert np.abs(triangles - vertices[faces]).max() < 1e-6
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["units"] == {"input": "um", "output": "mm"}
    assert report["bones"]["stapes"]["bounding_box_mm"]["extent"][0] == pytest.approx(3.0, rel=1e-3)


def test_report_says_what_the_merge_did(tmp_path):
    document = ingest.run_specimen(load_specimen(SAMPLE), tmp_path)
    for record in document["bones"].values():
        assert record["merge_tolerance"] == 0 and record["merge_tolerance_mm"] == 0
        assert record["vertices_merged_by_tolerance"] == 0 and record["unreferenced_vertices"] == 0
    manifest = json.loads((tmp_path / "openear-alpha" / "01_ingest" / "manifest.json").read_text())
    assert manifest["parameters"]["merge_tolerance"] == 1e-9


def test_specimen_with_glb_and_ply_bones_in_cm(tmp_path):
    """A specimen names meshes of other formats in [bones]; stage 01 writes STL in mm from them."""
    import trimesh

    root = tmp_path / "raw" / "cad-ear"
    root.mkdir(parents=True)
    for bone, name in (("malleus", "Malleus.GLB"), ("incus", "incus-export.off"), ("stapes", "stapes.ply")):
        vertices, faces, _ = stl.load_mesh(SAMPLE / f"{bone}.stl")
        trimesh.Trimesh(vertices / 10.0, faces, process=False).export(root / name)
    (root / "specimen.toml").write_text(
        'species = "human"\nmesh_units = "cm"\n[bones]\nmalleus = "Malleus.GLB"\nincus = "incus-export.off"\n'
        'stapes = "stapes.ply"\n'
    )
    document = ingest.run_specimen(load_specimen(root), tmp_path / "out")
    bones = document["bones"]
    assert {b: bones[b]["format"] for b in bones} == {"malleus": "glb", "incus": "off", "stapes": "ply"}
    assert document["units"] == {"input": "cm", "output": "mm"}
    assert bones["stapes"]["closed"] and bones["stapes"]["genus"] == 1
    reference = description.mesh_report(*stl.load_mesh(SAMPLE / "malleus.stl")[:2])
    # the GLB's float32 vertices in cm: measured 6.7e-9 (2026-12-14)
    assert bones["malleus"]["signed_volume_mm3"] == pytest.approx(reference["signed_volume_mm3"], rel=2e-8)
    triangles, fmt = stl.read_stl(tmp_path / "out" / "cad-ear" / "01_ingest" / "malleus.stl")
    assert fmt == "binary" and len(triangles) == len(trimesh.load(SAMPLE / "malleus.stl", process=False).faces)
