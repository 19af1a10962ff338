"""Segmentation volumes as input: .seg.nrrd, NRRD and NIfTI label maps to bone surfaces in LPS mm.

The acceptance test: the openear-alpha bones voxelized (the project's exact
parity voxelizer) into one label map on a rotated, shifted voxel grid, written
as a RAS NRRD and as a NIfTI file, and ingested by stage 01 from
``segmentation = FILE``, give each bone's mass within 0.5 % of the STL route
and the first undamped eigenfrequency within 1 %. The other tests use small
synthetic volumes.
"""

import json

import nibabel
import nrrd
import numpy as np
import pytest

from conftest import SAMPLE, random_rotation
from pipeline.mesh import description
from pipeline.dynamics import assembly
from pipeline.dynamics.modes import undamped_modes
from pipeline.mesh import decimation
from pipeline.anatomy import markups
from pipeline.mesh import massprops, repair, segmentation, voxels
from pipeline.core.errors import UserError
from pipeline.mesh.stl import load_mesh
from test_earside import model_input_of

BONES = ("malleus", "incus", "stapes")
LABELS = {"malleus": 1, "incus": 2, "stapes": 3}
#: Voxel edge of the acceptance test, mm: the stapes' mass comes out 0.2 % low
#: (marching cubes cuts the voxels' corners), well inside the 0.5 % bound.
VOXEL_MM = 0.03
RAS_FROM_LPS = np.diag([-1.0, -1.0, 1.0])


# --- writing label maps (what 3D Slicer, ITK-SNAP, ... would write) -----------------------------


def write_nrrd(path, labels, index_to_lps, space="right-anterior-superior", segments=(), units=None):
    """A NRRD label map of ``labels`` (3-D, or 4-D with the layer first) with the given geometry.

    ``index_to_lps`` (4, 4) is written in ``space`` (LPS or RAS); ``segments``
    are (name, label, layer) triples written as 3D Slicer's header fields.
    """
    to_space = RAS_FROM_LPS if space == "right-anterior-superior" else np.eye(3)
    directions = (to_space @ index_to_lps[:3, :3]).T  # one row per axis
    layered = labels.ndim == 4
    header = {
        "space": space,
        "space directions": np.vstack([np.full((1, 3), np.nan), directions]) if layered else directions,
        "space origin": to_space @ index_to_lps[:3, 3],
        "kinds": (["list"] if layered else []) + ["domain"] * 3,
        "encoding": "gzip",
    }
    if units:
        header["space units"] = [units] * 3
    for k, (name, label, layer) in enumerate(segments):
        header.update(
            {
                f"Segment{k}_ID": f"Segment_{k + 1}",
                f"Segment{k}_Name": name,
                f"Segment{k}_LabelValue": str(label),
                f"Segment{k}_Layer": str(layer),
            }
        )
    nrrd.write(str(path), labels, header, compression_level=1)
    return path


def write_nifti(path, labels, index_to_lps, sform=True, qform=True, units="mm"):
    """A NIfTI-1 label map; its affine is RAS by definition."""
    affine = np.eye(4)
    affine[:3] = np.diag([-1.0, -1.0, 1.0]) @ index_to_lps[:3]
    image = nibabel.Nifti1Image(labels, affine)
    image.set_sform(affine, code=1 if sform else 0)
    image.set_qform(affine, code=1 if qform else 0)
    image.header.set_xyzt_units(xyz=units)
    nibabel.save(image, str(path))
    return path


def specimen_folder(root, file, labels=None, extra=""):
    """A specimen folder whose specimen.toml names ``file`` as its segmentation."""
    root.mkdir(parents=True, exist_ok=True)
    text = f'species = "human"\nsegmentation = "{file}"\n{extra}'
    if labels is not None:
        text += "\n[labels]\n" + "".join(f"{bone} = {value}\n" for bone, value in labels.items())
    (root / "specimen.toml").write_text(text)
    return root


# --- the acceptance test: openear-alpha as a label map --------------------------------------------


@pytest.fixture(scope="module")
def openear():
    meshes = {bone: load_mesh(SAMPLE / f"{bone}.stl")[:2] for bone in BONES}
    points = markups.read_landmarks(SAMPLE / "landmarks.mrk.json")
    masses = {bone: massprops.mass_properties(v, f, 2.2) for bone, (v, f) in meshes.items()}
    return meshes, points, masses, first_frequency(meshes, points)


def first_frequency(meshes, points):
    """f1 of the homogeneous chain (tests/test_earside.py's route: stages 05-06 in memory)."""
    document = model_input_of(meshes, points)
    assembled = assembly.assemble(document)
    return float(undamped_modes(assembled["M"], assembled["K"])["frequencies_hz"][0])


@pytest.fixture(scope="module")
def label_map(openear):
    """openear-alpha voxelized on a rotated, shifted grid: (labels (ni, nj, nk) uint8, index_to_lps (4, 4)).

    Each bone is voxelized in the grid's axes; all grids of :func:`voxels.voxelize`
    lie on one lattice (multiples of h plus a fixed offset), so they are pasted
    into one array. The malleus and the incus overlap at their joint (the
    meshes interpenetrate; 2,000-odd voxels, 0.3 % of the malleus): a label
    map holds one label per voxel, so the incus, painted after the malleus,
    keeps them.
    """
    meshes = openear[0]
    rotation = random_rotation(np.random.default_rng(20261214))
    shift = np.array([12.5, -40.25, 7.75])
    grids = {bone: voxels.voxelize((v - shift) @ rotation, f, VOXEL_MM) for bone, (v, f) in meshes.items()}
    corner = np.min([origin for _, origin in grids.values()], axis=0)
    offsets = {bone: np.round((origin - corner) / VOXEL_MM).astype(int) for bone, (_, origin) in grids.items()}
    shape = np.max([offsets[b] + grids[b][0].shape for b in BONES], axis=0)
    labels = np.zeros(shape, dtype=np.uint8)
    for bone in BONES:
        occupancy = grids[bone][0]
        window = labels[tuple(slice(o, o + n) for o, n in zip(offsets[bone], occupancy.shape))]
        window[occupancy] = LABELS[bone]
    index_to_lps = np.eye(4)
    index_to_lps[:3, :3] = VOXEL_MM * rotation
    index_to_lps[:3, 3] = shift + rotation @ corner
    return labels, index_to_lps


@pytest.fixture(scope="module", params=["nrrd", "nii.gz"])
def ingested(request, label_map, tmp_path_factory):
    """Stage 01 (the CLI, in-process) on a specimen whose bones are a RAS NRRD or a NIfTI label map."""
    from pipeline.cli import main

    labels, index_to_lps = label_map
    root = tmp_path_factory.mktemp(request.param.replace(".", "_")) / "alpha-labels"
    root.mkdir()
    file = f"bones.{request.param}"
    if request.param == "nrrd":
        write_nrrd(root / file, labels, index_to_lps, space="right-anterior-superior")
    else:
        write_nifti(root / file, labels, index_to_lps)
    specimen_folder(root, file, LABELS)
    out = root.parent / "outputs"
    assert main(["ingest", "--specimen", str(root), "--out-root", str(out)]) == 0
    stage = out / "alpha-labels" / "01_ingest"
    meshes = {bone: load_mesh(stage / f"{bone}.stl")[:2] for bone in BONES}
    report = json.loads((stage / "report.json").read_text())
    masses = json.loads((stage / "massprops.json").read_text())["bones"]
    return request.param, meshes, report, masses


def test_label_map_route_gives_the_stl_route_masses(openear, ingested):
    _, _, stl_masses, _ = openear
    _, meshes, report, masses = ingested
    for bone in BONES:
        assert report["bones"][bone]["closed"] and report["bones"][bone]["orientation"] == "outward"
        assert masses[bone]["mass_mg"] == pytest.approx(stl_masses[bone]["mass_mg"], rel=5e-3), bone
        # Same place in LPS: the grid's rotation, origin and RAS -> LPS were applied (0.03 mm voxels).
        np.testing.assert_allclose(
            masses[bone]["center_of_mass_mm"], stl_masses[bone]["center_of_mass_mm"], atol=0.01, err_msg=bone
        )


def test_label_map_route_gives_the_stl_route_first_frequency(openear, ingested):
    _, points, _, stl_f1 = openear
    _, meshes, _, _ = ingested
    # The stapes through stages 02 and 03, as the pipeline runs them, to a size at which the footplate
    # fit is quick (5,000 faces, from 53,000; the fit takes 5 s on the full surface).
    vertices, faces, _ = repair.repair(*decimation.decimate(*meshes["stapes"], 5000)[:2])
    f1 = first_frequency({**meshes, "stapes": (vertices, faces)}, points)
    assert f1 == pytest.approx(stl_f1, rel=5e-3)  # measured 1.8e-3 (2026-12-14)


def test_stage_01_report_records_the_segmentation(ingested, label_map):
    kind, _, report, _ = ingested
    record = report["segmentation"]
    assert record["file"].endswith(f"bones.{kind}")
    assert record["labels_from"] == "[labels] of specimen.toml"
    assert {bone: record["labels"][bone]["label"] for bone in BONES} == LABELS
    np.testing.assert_allclose(
        record["voxel_spacing_mm"], [VOXEL_MM] * 3, rtol=6e-8
    )  # float32: measured 2.3e-8 (2026-12-14)
    assert record["space"] == ("NRRD space right-anterior-superior" if kind == "nrrd" else "NIfTI sform (RAS)")
    np.testing.assert_allclose(
        record["index_to_lps_mm"], label_map[1], atol=5e-7
    )  # NIfTI stores float32: measured 1.5e-7 (2026-12-14)
    assert record["labels"]["stapes"]["voxels"] == int((label_map[0] == 3).sum())


# --- geometry on small volumes ------------------------------------------------------------------------


def ellipsoid(shape=(24, 20, 18), center=(11.3, 9.6, 8.2), radii=(9.0, 7.0, 6.0)):
    """A bool ellipsoid of voxel centres (index units)."""
    grid = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), axis=-1)
    return (((grid - center) / radii) ** 2).sum(axis=-1) <= 1.0


def small_affine(seed=3, spacing=(0.1, 0.08, 0.12)):
    """A rotated, anisotropic, shifted index-to-LPS affine (mm)."""
    affine = np.eye(4)
    affine[:3, :3] = random_rotation(np.random.default_rng(seed)) * np.asarray(spacing)
    affine[:3, 3] = [-31.0, 17.5, 104.25]
    return affine


def sorted_rows(vertices):
    return vertices[np.lexsort(np.round(vertices, 9).T[::-1])]


def test_ras_and_lps_headers_and_nifti_give_the_same_lps_surface(tmp_path):
    labels = ellipsoid().astype(np.uint8) * 5
    affine = small_affine()
    surfaces = {}
    for name, write in (
        ("lps.nrrd", lambda p: write_nrrd(p, labels, affine, space="left-posterior-superior")),
        ("ras.nrrd", lambda p: write_nrrd(p, labels, affine, space="right-anterior-superior")),
        ("ras.nii", lambda p: write_nifti(p, labels, affine)),
    ):
        volume = segmentation.read_volume(write(tmp_path / name))
        np.testing.assert_allclose(volume.index_to_lps, affine, atol=1e-5)
        vertices, faces = segmentation.mask_surface(volume.layers[0] == 5, volume.index_to_lps)
        surfaces[name] = (vertices, faces)
    # The LPS surface is the voxel-index surface mapped through the affine: its centre is where the
    # ellipsoid's centre lies in LPS.
    vertices, faces = surfaces["lps.nrrd"]
    center = massprops.mass_properties(vertices, faces)["center_of_mass_mm"]
    np.testing.assert_allclose(center, affine[:3, :3] @ [11.3, 9.6, 8.2] + affine[:3, 3], atol=0.02)
    for name in ("ras.nrrd", "ras.nii"):
        np.testing.assert_array_equal(surfaces[name][1], faces)
        np.testing.assert_allclose(surfaces[name][0], vertices, atol=1e-5)


def test_a_mirrored_voxel_grid_gives_an_outward_surface(tmp_path):
    mask = ellipsoid()
    affine = small_affine()
    # The same voxels in physical space, stored with the last axis reversed: det < 0.
    mirrored = affine.copy()
    mirrored[:3, 2] = -affine[:3, 2]
    mirrored[:3, 3] = affine[:3, 3] + affine[:3, 2] * (mask.shape[2] - 1)
    assert np.linalg.det(mirrored[:3, :3]) < 0
    write_nrrd(tmp_path / "mirrored.nrrd", mask[:, :, ::-1].astype(np.uint8), mirrored)
    volume = segmentation.read_volume(tmp_path / "mirrored.nrrd")
    assert volume.mirrored
    vertices, faces = segmentation.mask_surface(volume.layers[0] == 1, volume.index_to_lps)
    straight, straight_faces = segmentation.mask_surface(mask, affine)
    volume_mirrored = massprops.volume_integrals(vertices, faces, vertices.mean(axis=0))[0]
    volume_straight = massprops.volume_integrals(straight, straight_faces, straight.mean(axis=0))[0]
    assert volume_mirrored > 0 and volume_mirrored == pytest.approx(volume_straight, rel=1e-12)
    assert description.mesh_report(vertices, faces)["orientation"] == "outward"
    np.testing.assert_allclose(sorted_rows(vertices), sorted_rows(straight), atol=1e-9)


def test_a_label_on_the_volume_border_still_closes():
    mask = np.zeros((6, 7, 8), dtype=bool)
    mask[:, 2:5, :] = True  # touches four faces of the volume
    vertices, faces = segmentation.mask_surface(mask, small_affine())
    report = description.mesh_report(vertices, faces)
    assert report["closed"] and report["orientation"] == "outward"
    cell = abs(np.linalg.det(small_affine()[:3, :3]))
    # Marching cubes at 0.5 on an a x b x c box of voxels: faces half a voxel out, each of the 12 edges cut by a
    # prism of section 1/8 voxel^2 and each of the 8 corners given back 1/12: V = abc - (a + b + c) / 2 + 2/3
    # voxels (1/6 for one voxel, the octahedron), scaled by the cell's volume under the affine map.
    assert report["signed_volume_mm3"] == pytest.approx(cell * (6 * 3 * 8 - (6 + 3 + 8) / 2 + 2 / 3), rel=1e-9)


def test_units_of_the_file_are_converted_to_mm(tmp_path):
    labels = ellipsoid().astype(np.uint8)
    affine_um = small_affine()
    affine_um[:3] *= 1000.0  # the same geometry in micrometres
    reference = segmentation.read_volume(write_nrrd(tmp_path / "mm.nrrd", labels, small_affine())).index_to_lps
    for volume in (
        segmentation.read_volume(write_nrrd(tmp_path / "um.nrrd", labels, affine_um, units="um")),
        segmentation.read_volume(write_nifti(tmp_path / "um.nii", labels, affine_um, units="micron")),
    ):
        assert volume.units == "um"
        np.testing.assert_allclose(volume.index_to_lps, reference, rtol=1e-6, atol=1e-5)


def test_nifti_without_sform_uses_the_qform(tmp_path):
    labels = ellipsoid().astype(np.uint8)
    volume = segmentation.read_volume(write_nifti(tmp_path / "q.nii.gz", labels, small_affine(), sform=False))
    assert volume.space == "NIfTI qform (RAS)"
    np.testing.assert_allclose(volume.index_to_lps, small_affine(), atol=1e-5)


# --- segment names of a .seg.nrrd ---------------------------------------------------------------------


@pytest.fixture
def layered_seg(tmp_path):
    """A two-layer .seg.nrrd: the incus overlaps the malleus, so it has a layer of its own (label 1 again)."""
    shape = (40, 24, 20)
    malleus = ellipsoid(shape, (12.0, 11.5, 9.5), (10.0, 7.0, 6.0))
    incus = ellipsoid(shape, (25.0, 11.5, 9.5), (9.0, 6.5, 5.5))
    stapes = ellipsoid(shape, (34.0, 11.5, 9.5), (5.0, 6.0, 5.0)) & ~incus
    layers = np.zeros((2,) + shape, dtype=np.uint8)
    layers[0][malleus] = 1
    layers[0][stapes] = 2
    layers[1][incus] = 1
    layers[0][2:4, 2:4, 2:4] = 3  # a "tympanic membrane" blob
    segments = [("MALLEUS", 1, 0), ("Incus", 1, 1), (" stapes", 2, 0), ("tympanic membrane", 3, 0), ("empty", 4, 0)]
    path = write_nrrd(
        tmp_path / "Segmentation.seg.nrrd",
        layers,
        small_affine(spacing=(0.15, 0.15, 0.15)),
        space="left-posterior-superior",
        segments=segments,
    )
    return path, {"malleus": malleus, "incus": incus, "stapes": stapes}


def test_seg_nrrd_bones_are_matched_by_segment_name(layered_seg, cli, tmp_path):
    path, masks = layered_seg
    root = specimen_folder(path.parent / "spec", "../Segmentation.seg.nrrd")
    # Blobs, not bones: the species' size check is not what this tests.
    result = cli("ingest", "--specimen", root, "--out-root", tmp_path / "out", "--json", "--no-size-check")
    assert result.status == 0, result.err
    record = result.json()["segmentation"]
    assert record["format"] == "3D Slicer segmentation (.seg.nrrd)" and record["layers"] == 2
    assert record["labels_from"] == "segment names"
    assert record["segments_ignored"] == ["tympanic membrane", "empty"]
    assert {b: (c["layer"], c["label"], c["segment"]) for b, c in record["labels"].items()} == {
        "malleus": (0, 1, "MALLEUS"),
        "incus": (1, 1, "Incus"),
        "stapes": (0, 2, "stapes"),
    }
    assert list(record["labels"]) == ["malleus", "incus", "stapes"]
    for bone, mask in masks.items():
        assert record["labels"][bone]["voxels"] == int(mask.sum()), bone  # the overlap is in both bones
    assert "MALLEUS" in result.json()["bones"]["malleus"]["source"]


def test_seg_nrrd_labels_table_wins_over_names(layered_seg):
    path, _ = layered_seg
    volume = segmentation.read_volume(path)
    chosen, how, _ = segmentation.resolve_labels(volume, {"stapes": 2, "mic": 3}, "specimen.toml")
    assert how == "[labels] of specimen.toml"
    assert chosen == {
        "mic": {"label": 3, "layer": 0, "segment": "tympanic membrane"},
        "stapes": {"label": 2, "layer": 0, "segment": "stapes"},
    }


# --- bad input: one line, exit 2, nothing written ----------------------------------------------------


@pytest.fixture
def plain_map(tmp_path):
    labels = np.zeros((40, 24, 20), dtype=np.uint8)
    labels[ellipsoid((40, 24, 20), (12.0, 11.5, 9.5), (10.0, 7.0, 6.0))] = 1
    labels[ellipsoid((40, 24, 20), (30.0, 11.5, 9.5), (8.0, 6.0, 5.0))] = 2
    return write_nrrd(tmp_path / "labels.nrrd", labels, small_affine(spacing=(0.15, 0.15, 0.15)))


def one_line_error(result, *fragments):
    assert result.status == 2, (result.out, result.err)
    assert "Traceback" not in result.err
    lines = result.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), result.err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


@pytest.mark.parametrize(
    "file, labels, fragments",
    [
        ("labels.nrrd", {"malus": 1}, ["specimen.toml", "labels.malus", "unknown bone"]),
        (
            "labels.nrrd",
            {"malleus": 1, "stapes": 7},
            ["specimen.toml", "labels.stapes = 7", "absent", "labels.nrrd", "labels present: 1, 2"],
        ),
        (
            "labels.nrrd",
            {"malleus": 1, "incus": 1},
            ["specimen.toml", "labels.incus = 1", "two bones on one label", "labels.malleus"],
        ),
        ("labels.nrrd", {"malleus": 0}, ["specimen.toml", "labels.malleus", "positive integer"]),
        ("labels.nrrd", {"malleus": 1.0}, ["specimen.toml", "labels.malleus", "positive integer"]),
        ("labels.nrrd", None, ["specimen.toml", "labels.nrrd", "plain label map", "[labels]"]),
        (
            "Segmentation.seg.nrrd",
            {"incus": 4},
            ["specimen.toml", "labels.incus = 4", "no voxels", "Segmentation.seg.nrrd"],
        ),
        ("Segmentation.seg.nrrd", {"incus": 9}, ["specimen.toml", "labels.incus = 9", "absent", "no segment"]),
        ("Segmentation.seg.nrrd", {"malleus": 1}, ["specimen.toml", "labels.malleus = 1", "several layers"]),
        ("missing.nrrd", {"malleus": 1}, ["specimen.toml", "segmentation", "missing.nrrd", "does not exist"]),
        ("garbage.nrrd", {"malleus": 1}, ["garbage.nrrd", "not a readable NRRD file"]),
        ("garbage.nii.gz", {"malleus": 1}, ["garbage.nii.gz", "not a readable NIfTI file"]),
        ("bones.vtk", {"malleus": 1}, ["bones.vtk", "not a segmentation file"]),
    ],
)
def test_bad_labels_are_one_line_and_write_nothing(cli, tmp_path, plain_map, layered_seg, file, labels, fragments):
    (tmp_path / "garbage.nrrd").write_bytes(b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4\n\n")
    (tmp_path / "garbage.nii.gz").write_bytes(b"\x1f\x8b not really gzip")
    (tmp_path / "bones.vtk").write_bytes(b"# vtk DataFile Version 3.0\n")
    root = specimen_folder(tmp_path / "spec", f"../{file}", labels)
    out = tmp_path / "out"
    one_line_error(cli("ingest", "--specimen", root, "--out-root", out), *fragments)
    assert not out.exists()


def test_an_empty_segment_matched_by_name_is_named(cli, tmp_path):
    layers = np.zeros((20, 20, 20), dtype=np.uint8)
    layers[ellipsoid((20, 20, 20), (9.5, 9.5, 9.5), (8.0, 6.0, 5.0))] = 1
    write_nrrd(
        tmp_path / "two.seg.nrrd",
        layers,
        small_affine(spacing=(0.15, 0.15, 0.15)),
        segments=[("malleus", 1, 0), ("Incus", 2, 0)],
    )
    root = specimen_folder(tmp_path / "spec", "../two.seg.nrrd")
    one_line_error(
        cli("ingest", "--specimen", root, "--out-root", tmp_path / "out"),
        "two.seg.nrrd",
        "segment 'Incus' (Segment1_Name)",
        "no voxels",
    )
    assert not (tmp_path / "out").exists()


def test_a_seg_nrrd_without_bone_names_says_what_it_has(cli, tmp_path):
    layers = np.zeros((20, 20, 20), dtype=np.uint8)
    layers[ellipsoid((20, 20, 20), (9.5, 9.5, 9.5), (8.0, 6.0, 5.0))] = 1
    write_nrrd(
        tmp_path / "s.seg.nrrd", layers, small_affine(spacing=(0.15, 0.15, 0.15)), segments=[("Segment_1", 1, 0)]
    )
    root = specimen_folder(tmp_path / "spec", "../s.seg.nrrd")
    one_line_error(
        cli("ingest", "--specimen", root, "--out-root", tmp_path / "out"),
        "s.seg.nrrd",
        "no segment is named",
        "'Segment_1'",
        "[labels]",
    )


@pytest.mark.parametrize(
    "text, fragments",
    [
        ("[labels]\nmalleus = 1\n", ["specimen.toml", "[labels] needs segmentation"]),
        ('segmentation = "x.nrrd"\n[bones]\nmalleus = "m.stl"\n', ["specimen.toml", "not both"]),
        ("segmentation = 3\n", ["specimen.toml", "segmentation must be a string"]),
    ],
)
def test_specimen_toml_segmentation_keys_are_checked(cli, tmp_path, text, fragments):
    root = tmp_path / "spec"
    root.mkdir()
    (root / "specimen.toml").write_text(text)
    one_line_error(cli("ingest", "--specimen", root, "--out-root", tmp_path / "out"), *fragments)
    assert not (tmp_path / "out").exists()


def test_a_volume_without_geometry_is_refused(tmp_path):
    nrrd.write(str(tmp_path / "bare.nrrd"), ellipsoid().astype(np.uint8))
    with pytest.raises(UserError, match="no 'space directions'|no 'space' field"):
        segmentation.read_volume(tmp_path / "bare.nrrd")
    image = nibabel.Nifti1Image(ellipsoid().astype(np.uint8), np.eye(4))
    image.set_sform(np.eye(4), code=0)
    image.set_qform(np.eye(4), code=0)
    nibabel.save(image, str(tmp_path / "bare.nii"))
    with pytest.raises(UserError, match="neither a qform nor an sform"):
        segmentation.read_volume(tmp_path / "bare.nii")


def test_a_negative_segment_layer_is_refused(cli, tmp_path):
    """Segment1_Layer = -1 would index numpy's last layer: the wrong bone, read without a word (issue 21)."""
    shape = (30, 20, 20)
    layers = np.zeros((2,) + shape, dtype=np.uint8)
    layers[0][ellipsoid(shape, (9.5, 9.5, 9.5), (8.0, 6.0, 5.0))] = 1
    layers[1][ellipsoid(shape, (20.5, 9.5, 9.5), (7.0, 5.0, 5.0))] = 1
    write_nrrd(
        tmp_path / "Segmentation.seg.nrrd",
        layers,
        small_affine(spacing=(0.15, 0.15, 0.15)),
        space="left-posterior-superior",
        segments=[("malleus", 1, 0), ("incus", 1, -1)],
    )
    root = specimen_folder(tmp_path / "spec", "../Segmentation.seg.nrrd")
    out = tmp_path / "out"
    one_line_error(
        cli("ingest", "--specimen", root, "--out-root", out, "--no-size-check"),
        "Segmentation.seg.nrrd",
        "Segment1_Layer = -1",
        "numbered from 0",
    )
    assert not out.exists()
