"""Landmarks placed by the pipeline's rules: on the surface, equivariant under mirror, rotation and scale, robust."""

import math

import numpy as np
import pytest
import trimesh

from conftest import SAMPLE, box, random_rotation
from pipeline.anatomy import earside, landmark_rules, landmarks, markups
from pipeline.stages import inertia
from pipeline.core.specimen import load_specimen
from pipeline.mesh.distance import closest_points_on_mesh
from pipeline.mesh.stl import load_mesh

BONES = ("malleus", "incus", "stapes")


@pytest.fixture(scope="module")
def openear():
    meshes = {bone: load_mesh(SAMPLE / f"{bone}.stl")[:2] for bone in BONES}
    return meshes, landmark_rules.place(meshes)


def transformed(meshes, matrix, shift):
    """Meshes under x -> matrix x + shift, faces turned where the matrix mirrors (so they stay outward)."""
    flip = np.linalg.det(matrix) < 0
    return {bone: (v @ matrix.T + shift, f[:, ::-1].copy() if flip else f) for bone, (v, f) in meshes.items()}


def test_section_area_and_extreme_of_a_box():
    vertices, faces = box((2.0, 3.0, 4.0), center=(1.0, -2.0, 0.5))
    assert landmark_rules.section_area(vertices, faces, np.array([0, 0, 1.0]), 1.2) == pytest.approx(6.0, rel=1e-12)
    # A plane at 45 degrees through the centre cuts the 2 x 3 faces: a 2 x 3 sqrt(2) rectangle... of area 6 sqrt 2.
    normal = np.array([1.0, 0, 1.0]) / math.sqrt(2)
    offset = normal @ np.array([1.0, -2.0, 0.5])
    assert landmark_rules.section_area(vertices, faces, normal, offset) == pytest.approx(6 * math.sqrt(2), rel=1e-12)
    top = landmark_rules.section_extreme(vertices, faces, np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), 1.2)
    assert top[0] == pytest.approx(2.0) and top[2] == pytest.approx(1.2)
    assert landmark_rules.section_extreme(vertices, faces, np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), 9.0) is None


def test_openear_points_lie_on_their_bones_and_make_a_human_left_ear(openear):
    meshes, result = openear
    points = result["points"]
    for label, point in points.items():
        _, distance = closest_points_on_mesh(point, *meshes[landmarks.BONE_OF_LABEL[label]])
        assert distance <= (0.05 if label == "KAS" else 1e-9), label
        assert result["quality"][label]["distance_to_surface_mm"] == pytest.approx(distance, abs=1e-12)
    assert closest_points_on_mesh(points["KAS"], *meshes["stapes"])[1] <= 0.05
    assert result["side"]["side"] == "left" and not result["side"]["unsure"]
    assert 1.3 / 2 <= result["lever_ratio"]["ratio"] <= 1.3 * 2
    assert result["warnings"] == []
    # The umbo hangs lowest, the incus's short process lies posterior of the joint, the anterior ligament anterior of the umbo.
    assert result["quality"]["KA1"]["posterior_of_kas_mm"] > 1.0
    assert result["quality"]["KH5"]["anterior_of_umbo_mm"] > 0.5


def test_the_rules_land_near_the_shipped_openear_points(openear):
    _, result = openear
    shipped = markups.read_landmarks(SAMPLE / "landmarks.mrk.json")
    distances = {label: float(np.linalg.norm(result["points"][label] - shipped[label])) for label in landmarks.LABELS}
    assert max(distances.values()) < 0.3, distances  # the shipped file came from the first version of these rules


@pytest.mark.parametrize("mirror", [False, True])
def test_points_move_with_the_bones(openear, mirror):
    meshes, result = openear
    rotation = random_rotation(np.random.default_rng(11 + mirror))
    matrix = rotation @ (np.diag([-1.0, 1.0, 1.0]) if mirror else np.eye(3))
    shift = np.array([12.0, -7.0, 3.5])
    moved = landmark_rules.place(transformed(meshes, matrix, shift))
    for label in landmarks.LABELS:
        np.testing.assert_allclose(
            moved["points"][label], matrix @ result["points"][label] + shift, atol=1e-6, err_msg=label
        )
    assert moved["side"]["side"] == ("right" if mirror else "left")


def test_a_guinea_pig_sized_chain_scales_its_points(openear):
    meshes, result = openear
    scale = 0.4
    small = landmark_rules.place({bone: (v * scale, f) for bone, (v, f) in meshes.items()}, species="guinea-pig")
    for label in landmarks.LABELS:
        np.testing.assert_allclose(small["points"][label], scale * result["points"][label], atol=1e-6, err_msg=label)
    assert small["lever_ratio"]["ratio"] == pytest.approx(result["lever_ratio"]["ratio"], rel=1e-9)


def test_a_fused_mic_mesh_gets_the_same_chain(openear):
    meshes, result = openear
    malleus, incus = meshes["malleus"], meshes["incus"]
    mic = (np.vstack([malleus[0], incus[0]]), np.vstack([malleus[1], incus[1] + len(malleus[0])]))
    fused = landmark_rules.place({"mic": mic, "stapes": meshes["stapes"]})
    assert fused["fused_mic"]
    for label in landmarks.LABELS:
        # The neck and root levels come from sections of the whole MIC, where the incus body joins in.
        limit = 0.8 if label in ("KH4", "KH5", "KH6") else 0.05
        assert np.linalg.norm(fused["points"][label] - result["points"][label]) < limit, label
    # measured 2.2e-16 (2026-12-14): KH5, KA1, KH7 and KAS come out the same on the fused mesh
    assert fused["lever_ratio"]["ratio"] == pytest.approx(result["lever_ratio"]["ratio"], rel=1e-12)
    assert fused["side"]["side"] == "left"


def test_a_gap_at_the_joint_is_warned_not_refused(openear):
    meshes, result = openear
    medial = np.asarray(result["directions"]["medial"])
    apart = dict(meshes)
    apart["stapes"] = (meshes["stapes"][0] + 0.3 * medial, meshes["stapes"][1])  # pulled into the vestibule
    moved = landmark_rules.place(apart)
    assert moved["quality"]["KAS"]["joint_gap_mm"] > 0.1
    assert any(line.startswith("KAS:") and "apart" in line for line in moved["warnings"])
    assert all(math.isfinite(c) for p in moved["points"].values() for c in p)


def test_an_implausible_lever_ratio_is_warned(openear, monkeypatch):
    meshes, result = openear
    assert not any("lever ratio" in line for line in result["warnings"])
    # The same chain judged against a reference of 10 (band 5-20): its ratio (about 1.6, the umbo's and the
    # incus tip's distances from the line KH5-KA1, computed here) is implausible and said so.
    points = {label: np.asarray(p, dtype=float) for label, p in result["points"].items()}
    axis = (points["KA1"] - points["KH5"]) / np.linalg.norm(points["KA1"] - points["KH5"])
    arm = {label: np.linalg.norm(np.cross(points[label] - points["KH5"], axis)) for label in ("KH7", "KAS")}
    ratio = arm["KH7"] / arm["KAS"]
    assert not 10 / 2 <= ratio <= 10 * 2
    monkeypatch.setitem(landmark_rules.LEVER_REFERENCE, "human", 10.0)
    warned = landmark_rules.place(meshes)
    assert [line for line in warned["warnings"] if line.startswith(f"lever ratio L1/L2 = {ratio:.2f} is outside")]


def test_specimen_file_takes_precedence_over_the_rules(tmp_path):
    folder = tmp_path / "specimen"
    folder.mkdir()
    (folder / "specimen.toml").write_text('species = "human"\n')
    assert inertia.landmarks_file_for(load_specimen(folder)) is None  # nothing hand-placed: the rules place them
    (folder / "landmarks.fcsv").write_text("# Markups fiducial file version = 4.11\n")
    assert inertia.landmarks_file_for(load_specimen(folder)).name == "landmarks.fcsv"
    (folder / "specimen.toml").write_text('species = "human"\n[model]\nlandmarks = "rules"\n')
    assert inertia.landmarks_file_for(load_specimen(folder)) is None
    (folder / "specimen.toml").write_text('species = "human"\n[model]\nlandmarks = "mine.mrk.json"\n')
    with pytest.raises(Exception, match="no such file"):
        inertia.landmarks_file_for(load_specimen(folder))


def test_side_of_a_sphere_chain_is_unsure_not_an_error():
    # Three round blobs: the rules still place every point and say what they doubt.
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    meshes = {
        "malleus": (v * [1, 1, 3] + [0, -3, 0], f),
        "incus": (v * [2, 1, 1] + [-2, -2.1, 2], f),
        "stapes": (v * [1, 0.4, 0.6] + [0, -0.4, 0], f),
    }
    result = landmark_rules.place(meshes)
    assert len(result["points"]) == 8 and isinstance(result["warnings"], list)
    assert earside.side_from_landmarks(result["points"])["side"] in earside.SIDES
