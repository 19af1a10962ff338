"""Inputs users really have: float label maps, and one segment (or one mesh) holding several bones.

A float label map (values 0.0, 1.0, 2.0, 3.0, or 0.999999 after resampling)
must give the very outputs of its integer twin; an intensity image must be
refused naming a value. A chain fused into one segment, or one mesh, must be
refused by stage 01 with the remedy (split it in 3D Slicer's Segment Editor),
exit 2 and nothing written, and never a real chain (openear-alpha, CC BY 4.0,
Sieber et al. 2019, voxelized or as meshes).
"""

import os
import shutil

import numpy as np
import pytest

from conftest import SAMPLE
from pipeline.anatomy import fused
from pipeline.mesh import segmentation, voxels
from pipeline.mesh.stl import load_mesh, write_stl
from test_segmentation import ellipsoid, one_line_error, small_affine, specimen_folder, write_nifti, write_nrrd

BONES = ("malleus", "incus", "stapes")
REMEDY = "split it in 3D Slicer's Segment Editor ('Islands' or 'Scissors') into malleus, incus and stapes"


# --- float label maps ------------------------------------------------------------------------------------


def three_blobs(shape=(48, 24, 20)):
    """Three ellipsoids labelled 1, 2, 3 (uint8)."""
    labels = np.zeros(shape, dtype=np.uint8)
    labels[ellipsoid(shape, (11.0, 11.5, 9.5), (9.0, 7.0, 6.0))] = 1
    labels[ellipsoid(shape, (28.0, 11.5, 9.5), (7.0, 6.0, 5.0))] = 2
    labels[ellipsoid(shape, (41.0, 11.5, 9.5), (4.0, 5.0, 4.0))] = 3
    return labels


def resampled_float(labels, seed=5, noise=4e-4):
    """``labels`` as float32 with the rounding noise of a resampled, float-stored map (0.9996 for 1)."""
    rng = np.random.default_rng(seed)
    return (labels + rng.uniform(-noise, noise, labels.shape)).astype(np.float32)


def ingest_outputs(cli, folder, file, write):
    """Stage 01 of a specimen ``folder/spec`` whose label map ``file`` ``write`` makes; its output bytes."""
    root = specimen_folder(folder / "spec", file, {"malleus": 1, "incus": 2, "stapes": 3})
    write(root / file)
    cwd = os.getcwd()
    os.chdir(folder)  # the report names the file relative to the working folder: the same in both runs
    try:
        result = cli("ingest", "--specimen", "spec", "--out-root", "out", "--no-size-check", "--quiet")
    finally:
        os.chdir(cwd)
    assert result.status == 0, result.err
    stage = folder / "out" / "spec" / "01_ingest"
    return {p.name: p.read_bytes() for p in sorted(stage.iterdir()) if p.name != "manifest.json"}


@pytest.mark.parametrize(
    "file, write",
    [
        ("bones.nrrd", lambda p, labels: write_nrrd(p, labels, small_affine(spacing=(0.15, 0.15, 0.15)))),
        ("bones.nii.gz", lambda p, labels: write_nifti(p, labels, small_affine(spacing=(0.15, 0.15, 0.15)))),
    ],
    ids=["nrrd", "nifti"],
)
def test_a_float_label_map_gives_its_integer_twins_outputs(cli, tmp_path, file, write):
    labels = three_blobs()
    twin = ingest_outputs(cli, tmp_path / "int", file, lambda p: write(p, labels))
    floats = ingest_outputs(cli, tmp_path / "float", file, lambda p: write(p, resampled_float(labels)))
    assert sorted(floats) == ["incus.stl", "malleus.stl", "massprops.json", "report.json", "stapes.stl"]
    assert floats == twin


def test_a_float_seg_nrrd_is_read_by_segment_names(tmp_path):
    labels = resampled_float(three_blobs()).astype(np.float64)
    path = write_nrrd(
        tmp_path / "cbct.seg.nrrd",
        labels,
        small_affine(),
        space="left-posterior-superior",
        segments=[("Malleus", 1, 0), ("Incus", 2, 0), ("Stapes", 3, 0)],
    )
    volume = segmentation.read_volume(path)
    assert volume.layers.dtype.kind in "iu"
    np.testing.assert_array_equal(volume.layers[0], three_blobs())


def test_integer_labels_kernel():
    np.testing.assert_array_equal(segmentation.integer_labels(np.array([0.0, 0.999999, 2.0004, 3.0])), [0, 1, 2, 3])
    assert segmentation.integer_labels(np.array([0.0, 300.0])).dtype == np.uint16
    assert segmentation.integer_labels(np.array([-1.0, 2.0])).dtype.kind == "i"
    for values, match in (
        ([0.0, 0.37, 1.0], "e.g. 0.37 "),
        ([0.0, 1.0015], "e.g. 1.0015 "),
        ([np.nan, 1.0], "NaN"),
        ([0.0, 1e12], "beyond any label"),
    ):
        with pytest.raises(ValueError, match=match):
            segmentation.integer_labels(np.array(values))


def test_an_intensity_image_is_refused_naming_the_file_and_a_value(cli, tmp_path):
    image = three_blobs().astype(np.float32) * 0.37  # 0.37, 0.74, 1.11: a CT intensity, not labels
    write_nrrd(tmp_path / "ct.nrrd", image, small_affine())
    root = specimen_folder(tmp_path / "spec", "../ct.nrrd", {"malleus": 1})
    out = tmp_path / "out"
    one_line_error(
        cli("ingest", "--specimen", root, "--out-root", out),
        "ct.nrrd",
        "label map holds non-integer values, e.g. 0.37",
        "is this an intensity image, not a segmentation?",
    )
    assert not out.exists()


# --- the whole chain in one segment ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def openear_meshes():
    return {bone: load_mesh(SAMPLE / f"{bone}.stl")[:2] for bone in BONES}


@pytest.fixture(scope="module")
def fused_chain(openear_meshes):
    """openear-alpha voxelized at 0.1 mm into one label, 1, as a clinical CT's threshold fuses it: (labels, affine)."""
    h = 0.1
    grids = {bone: voxels.voxelize(v, f, h) for bone, (v, f) in openear_meshes.items()}
    corner = np.min([origin for _, origin in grids.values()], axis=0)
    offsets = {b: np.round((origin - corner) / h).astype(int) for b, (_, origin) in grids.items()}
    shape = np.max([offsets[b] + grids[b][0].shape for b in BONES], axis=0) + 1
    labels = np.zeros(shape, dtype=np.uint8)
    for bone, (occupancy, _) in grids.items():
        window = labels[tuple(slice(o, o + n) for o, n in zip(offsets[bone], occupancy.shape))]
        window[occupancy] = 1
    affine = np.eye(4)
    affine[:3, :3] = h * np.eye(3)
    affine[:3, 3] = corner
    return labels, affine


@pytest.mark.parametrize("segment", ["malleus", "Stapes", "INCUS"])
def test_a_chain_fused_in_one_named_segment_is_refused_at_ingest_with_the_remedy(cli, tmp_path, fused_chain, segment):
    labels, affine = fused_chain
    write_nrrd(tmp_path / "chain.seg.nrrd", labels, affine, space="left-posterior-superior", segments=[(segment, 1, 0)])
    root = specimen_folder(tmp_path / "spec", "../chain.seg.nrrd")
    out = tmp_path / "out"
    one_line_error(
        cli("ingest", "--specimen", root, "--out-root", out),
        f"segment '{segment}' of chain.seg.nrrd",
        "looks like several bones fused",
        "mm^3",
        REMEDY,
    )
    assert not out.exists()


def test_a_chain_fused_in_one_label_of_a_plain_map_is_refused(cli, tmp_path, fused_chain):
    labels, affine = fused_chain
    write_nrrd(tmp_path / "chain.nrrd", labels, affine)
    root = specimen_folder(tmp_path / "spec", "../chain.nrrd", {"malleus": 1})
    result = cli("ingest", "--specimen", root, "--out-root", tmp_path / "out")
    one_line_error(
        result,
        "label 1 of chain.nrrd (taken as the malleus)",
        "looks like several bones fused",
        "a human malleus is 13.8 +- 2.1 mm^3",
        REMEDY,
    )
    volume = float(result.err.split("fused (")[1].split(" mm^3")[0])
    cell = 0.1**3
    assert volume == pytest.approx(labels.sum() * cell, rel=0.05)  # the surface encloses the labelled voxels
    assert not (tmp_path / "out").exists()


def test_a_segment_named_for_several_bones_is_refused_with_the_remedy(cli, tmp_path):
    labels = three_blobs()
    write_nrrd(tmp_path / "s.seg.nrrd", (labels > 0).astype(np.uint8), small_affine(), segments=[("Ossicles", 1, 0)])
    root = specimen_folder(tmp_path / "spec", "../s.seg.nrrd")
    one_line_error(
        cli("ingest", "--specimen", root, "--out-root", tmp_path / "out"),
        "s.seg.nrrd",
        "segment 'Ossicles' (Segment0_Name)",
        "several bones in one segment",
        REMEDY,
    )
    assert fused.missing_bones(["mic", "stapes"]) is None and not segmentation.names_several_bones("Malleus")
    assert segmentation.names_several_bones("malleus+incus") and segmentation.names_several_bones("Ossicular chain")


def test_a_malleus_mesh_holding_the_whole_chain_is_refused(cli, tmp_path, openear_meshes):
    vertices = np.concatenate([openear_meshes[b][0] for b in BONES])
    offsets = np.cumsum([0] + [len(openear_meshes[b][0]) for b in BONES])
    faces = np.concatenate([openear_meshes[b][1] + o for b, o in zip(BONES, offsets)])
    root = tmp_path / "spec"
    root.mkdir()
    write_stl(root / "malleus.stl", vertices, faces)
    (root / "specimen.toml").write_text('species = "human"\n')
    one_line_error(
        cli("ingest", "--specimen", root, "--out-root", tmp_path / "out"),
        "malleus.stl: the malleus mesh looks like several bones fused",
        "3 pieces",
        REMEDY,
    )
    # The stapes' file holding the chain, beside a malleus and an incus: too long for a stapes, and too large.
    for bone in ("malleus", "incus"):
        shutil.copy(SAMPLE / f"{bone}.stl", root / f"{bone}.stl")
    write_stl(root / "stapes.stl", vertices, faces)
    one_line_error(
        cli("ingest", "--specimen", root, "--out-root", tmp_path / "out"),
        "stapes.stl: the stapes mesh looks like several bones fused",
        "a human stapes is 1.24 +- 0.29 mm^3",
    )
    assert not (tmp_path / "out").exists()


def test_a_real_chain_missing_a_bone_is_refused_at_ingest_as_stage_05_would(cli, tmp_path):
    root = tmp_path / "spec"
    root.mkdir()
    for bone in ("malleus", "incus"):
        shutil.copy(SAMPLE / f"{bone}.stl", root / f"{bone}.stl")
    (root / "specimen.toml").write_text('species = "human"\n')
    one_line_error(
        cli("ingest", "--specimen", root, "--out-root", tmp_path / "out"),
        "specimen.toml",
        "no stapes mesh: the model frame is taken from the stapes",
        "(the specimen has malleus, incus)",
    )
    assert not (tmp_path / "out").exists()


def test_the_real_bones_are_not_fused(openear_meshes):
    from pipeline.anatomy.landmarks import bone_length_mm
    from pipeline.mesh import massprops

    for bone, (vertices, faces) in openear_meshes.items():
        volume = massprops.volume_integrals(vertices, faces, vertices.mean(axis=0))[0]
        assert fused.fused_evidence(bone, volume, bone_length_mm(vertices), "human") is None, bone
    # The openear-alpha stapes (2.3 mm^3) is +3.7 SD: a real bone, which the factor of 2 on the mean keeps.
    assert fused.fused_evidence("stapes", 2.315, 4.1, "human") is None
    assert fused.fused_evidence("stapes", 2.6, 4.1, "human") is not None
    assert fused.fused_evidence("stapes", 1e6, 100.0, "human") is None  # a unit error: the unit check's to say


def test_a_guinea_pig_chain_in_the_wrong_units_gets_the_unit_message_not_fused(cli, tmp_path, openear_meshes):
    """Without volumes, the guinea pig's fused evidence is length: a chain 10 times too long in every bone is
    a unit error (the unit check names the unit), not three fused bones."""
    from pipeline.anatomy.landmarks import bone_length_mm
    from pipeline.core.units import reference_length

    root = tmp_path / "gp"
    root.mkdir()
    for bone, (vertices, faces) in openear_meshes.items():
        # each human bone scaled to its guinea-pig reference length in mm, declared cm
        scale = reference_length(bone, "guinea-pig")[0] / bone_length_mm(vertices)
        write_stl(root / f"{bone}.stl", vertices * scale, faces)
    (root / "specimen.toml").write_text('species = "guinea-pig"\nmesh_units = "cm"\n')
    one_line_error(cli("ingest", "--specimen", root, "--out-root", tmp_path / "out"), "probably mm")
    assert not (tmp_path / "out").exists()
