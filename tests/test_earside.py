"""Ear side: the mirror of the parameter matrices, the side from the landmarks, and the symmetry it buys.

The physical truth tested here: a left and a right ear are mirror images, so
the same bones mirrored (or moved rigidly) must give the same eigenfrequencies,
damping ratios, lever ratio and frequency responses, and mirrored mode shapes.
"""

import numpy as np
import pytest

from conftest import SAMPLE, random_rotation
from pipeline.dynamics import assembly, parameters
from pipeline.dynamics.modes import undamped_modes
from pipeline.dynamics.response import frequency_response, output_rows
from pipeline.dynamics.summary import modal_summary
from pipeline.dynamics import model_input
from pipeline.dynamics import bodies as body_kernels
from pipeline.anatomy import earside, frame, landmark_rules, markups
from pipeline.mesh import massprops
from pipeline.core import seed, specimen
from pipeline.mesh.stl import load_mesh

BONES = ("malleus", "incus", "stapes")
#: Sign of each generalized coordinate under the mirror (x, y, z, alpha, beta, gamma; y, alpha, gamma).
Q_MIRROR = np.array([1, 1, -1, -1, -1, 1, 1, -1, 1], dtype=float)


@pytest.fixture(scope="module")
def openear():
    meshes = {bone: load_mesh(SAMPLE / f"{bone}.stl")[:2] for bone in BONES}
    points = markups.read_landmarks(SAMPLE / "landmarks.mrk.json")
    return meshes, points


def moved(meshes, points, mirror, rotation, shift):
    """The specimen mirrored (x -> -x, faces turned to stay outward) and moved rigidly."""
    flip = np.diag([-1.0, 1.0, 1.0]) if mirror else np.eye(3)
    transform = rotation @ flip
    new_meshes = {}
    for bone, (vertices, faces) in meshes.items():
        faces = faces[:, ::-1].copy() if mirror else faces
        new_meshes[bone] = (vertices @ transform.T + shift, faces)
    new_points = {label: transform @ p + shift for label, p in points.items()}
    return new_meshes, new_points


def model_input_of(meshes, points, **model_settings):
    """Stages 05-06 on homogeneous bones: frame from the stapes, bodies, markers, the chain's model input."""
    origin, rotation, _ = frame.model_frame(*meshes["stapes"], points["KH5"], landmark_rules.stapes_head(meshes)[0])
    records = {
        bone: body_kernels.record_in_frame(massprops.mass_properties(v, f, 2.2), origin, rotation)
        for bone, (v, f) in meshes.items()
    }
    bodies = {
        name: body_kernels.model_input_body(body_kernels.to_si(body))
        for name, body in body_kernels.model_bodies(records).items()
    }
    markers = model_input.markers_in_model_m(
        points, {"origin_mm": origin.tolist(), "rotation_rows_xyz_in_mesh": rotation.tolist()}
    )
    settings = {**specimen.DEFAULTS["model"], **model_settings}
    provenance = {"specimen": "test", "species": "human", "parameters": "human-x6"}
    return model_input.build_model_input(bodies, markers, settings, "human", seed.default_readings(), provenance)


def results(document):
    assembled = assembly.assemble(document)
    M, D, K, h = (assembled[k] for k in ("M", "D", "K", "h"))
    summary = modal_summary(M, D, K, document)
    response = frequency_response(M, D, K, h, frequencies_hz=[300.0, 1000.0, 3000.0], outputs=output_rows(document))
    return {
        "frequencies": np.array(summary["undamped_frequencies_hz"]),
        "damping": np.array([m["damping_ratio"] for m in summary["modes"]]),
        "lever": assembly.lever_ratio(document["markers"])["ratio"],
        "umbo": response["outputs"]["umbo"]["velocity_per_N"]["value"],
        "footplate": response["outputs"]["footplate"]["velocity_per_N"]["value"],
        "shapes": undamped_modes(M, K)["shapes"],
        "M": M,
        "side": document["ear"]["side"],
    }


def test_mirror_of_an_element_matrix_flips_exactly_the_odd_couplings():
    rng = np.random.default_rng(4)
    K = rng.normal(size=(6, 6))
    mirrored = earside.mirror_element_matrix(K)
    odd = np.array([0, 0, 1, 1, 1, 0])  # z, alpha, beta change sign under the mirror
    expected = K * np.where(np.add.outer(odd, odd) % 2, -1.0, 1.0)
    np.testing.assert_array_equal(mirrored, expected)
    np.testing.assert_array_equal(earside.mirror_element_matrix(mirrored), K)  # its own inverse
    diagonal = rng.normal(size=6)
    np.testing.assert_array_equal(earside.mirror_element_matrix(diagonal), diagonal)


def test_the_seed_tympanic_membrane_changes_under_the_mirror_and_a_diagonal_ligament_does_not():
    gp = {e["name"]: e for e in parameters.element_set("table-4.6", seed.default_readings())}
    mirrored = {e["name"]: e for e in parameters.element_set("table-4.6", seed.default_readings(), mirror=True)}
    tm, tm_m = np.asarray(gp["tympanic_membrane"]["stiffness"]), np.asarray(mirrored["tympanic_membrane"]["stiffness"])
    assert tm_m[1, 2] == -tm[1, 2] and tm_m[0, 1] == tm[0, 1]  # KTYZ flips, KTXY stays
    assert gp["lig_mallei_anterius"]["stiffness"] == mirrored["lig_mallei_anterius"]["stiffness"]


def test_openear_alpha_is_a_left_ear_and_its_mirror_a_right_one(openear):
    meshes, points = openear
    assert earside.side_from_landmarks(points)["side"] == "left"
    _, mirrored_points = moved(meshes, points, True, np.eye(3), np.zeros(3))
    assert earside.side_from_landmarks(mirrored_points)["side"] == "right"
    rotation = random_rotation(np.random.default_rng(9))
    _, turned = moved(meshes, points, False, rotation, np.array([5.0, -3.0, 2.0]))
    assert earside.side_from_landmarks(turned)["side"] == "left"  # a rotation keeps the side


@pytest.fixture(scope="module")
def original_and_copies(openear):
    meshes, points = openear
    rng = np.random.default_rng(20261214)
    original = results(model_input_of(meshes, points))
    copies = {}
    for name, mirror in (("moved", False), ("mirrored and moved", True)):
        copy_meshes, copy_points = moved(meshes, points, mirror, random_rotation(rng), rng.normal(scale=10.0, size=3))
        copies[name] = results(model_input_of(copy_meshes, copy_points))
    return original, copies


@pytest.mark.parametrize("name", ["moved", "mirrored and moved"])
def test_a_mirrored_and_moved_specimen_gives_the_same_model(original_and_copies, name):
    original, copies = original_and_copies
    other = copies[name]
    assert other["side"] == ("right" if "mirrored" in name else "left")
    # The footplate plane is refitted on the moved mesh from a direction grid in mesh axes. measured 1.3e-13
    # (frequencies), 1.5e-14 (damping), 6e-15 (responses) (2026-12-14): round-off through the plane fit and LAPACK's
    # eigensolvers, so a wide margin (1e-10) for other platforms
    np.testing.assert_allclose(other["frequencies"], original["frequencies"], rtol=1e-10)
    np.testing.assert_allclose(other["damping"], original["damping"], rtol=1e-10)
    assert other["lever"] == pytest.approx(original["lever"], rel=1e-9)
    for output in ("umbo", "footplate"):
        np.testing.assert_allclose(np.abs(other[output]), np.abs(original[output]), rtol=1e-10)
        np.testing.assert_allclose(np.angle(other[output]), np.angle(original[output]), atol=1e-10)
    # Mode shapes: the mirrored specimen's are the original's with z, alpha, beta reversed.
    sign = Q_MIRROR if "mirrored" in name else np.ones(9)
    M = original["M"]
    for ours, theirs in zip(original["shapes"], other["shapes"]):
        back = sign * theirs  # the other specimen's shape in the original's coordinates
        mac = abs(np.conj(ours) @ M @ back) ** 2 / (
            np.real(np.conj(ours) @ M @ ours) * np.real(np.conj(back) @ M @ back)
        )
        assert mac == pytest.approx(1.0, abs=1e-10)  # measured 4.4e-16 (2026-12-14); eigenvectors (LAPACK): margin


def test_without_the_mirror_the_other_ear_gives_other_frequencies(openear):
    """The symmetry is not trivial: the parameter matrices are not mirror-symmetric themselves."""
    meshes, points = openear
    left = results(model_input_of(meshes, points))
    as_if_right = results(model_input_of(meshes, points, parameters_ear="left"))  # no mirror applied
    assert np.max(np.abs(as_if_right["frequencies"][:3] / left["frequencies"][:3] - 1)) > 0.03


def test_a_stated_side_that_disagrees_with_the_landmarks_is_warned(openear, warned):
    meshes, points = openear
    document = model_input_of(meshes, points, ear="right")
    assert document["ear"]["side"] == "right" and document["ear"]["landmarks_say"] == "left"
    assert "landmarks' handedness says left" in warned()


def test_the_seed_side_evidence_reproduces_from_the_openear_eardrum(openear):
    """pipeline/anatomy/earside.py reads the seed's tables as a right ear's; the two leanings it rests on, recomputed."""
    meshes, points = openear
    origin, rotation, _ = frame.model_frame(*meshes["stapes"], points["KH5"], landmark_rules.stapes_head(meshes)[0])
    tm_vertices = load_mesh(SAMPLE / "tympanic_membrane.stl")[0]
    model_tm = frame.to_model(tm_vertices, origin, rotation)
    _, vectors = np.linalg.eigh(np.cov((model_tm - model_tm.mean(axis=0)).T))
    normal = vectors[:, 0] if vectors[1, 0] > 0 else -vectors[:, 0]  # the medial normal (toward +y)
    side = earside.side_from_landmarks(points)["side"]
    superior = np.array([0.0, 0.0, 1.0 if side == "right" else -1.0])
    assert normal[0] < -0.1  # posterior (x is anterior): 13 degrees
    assert normal @ superior > 0.03  # superior: 4 degrees
    # The seed's membrane yields most along (-x, +z): posterior, and superior only in a right ear.
    element = next(
        e for e in parameters.table_4_6_elements(seed.default_readings()) if e["name"] == "tympanic_membrane"
    )
    _, modes = np.linalg.eigh(np.asarray(element["stiffness"])[:3, :3])
    soft = modes[:, 0] if modes[1, 0] > 0 else -modes[:, 0]
    assert soft[0] < 0 and soft[2] > 0
    assert earside.SEED_EAR == "right"
