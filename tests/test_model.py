"""Assembly of the 9-DOF model: closed forms by hand, energy, and the public edge's errors."""

import copy
import json

import numpy as np
import pytest

from conftest import random_rotation
from pipeline.core import files
from pipeline.dynamics import assembly
from pipeline.core.errors import UserError, blame

MM = 1e-3

#: Seed Table 4.6, the guinea-pig set (diagonal elements: x, y, z, alpha, beta, gamma).
TABLE_4_6_DIAGONAL = {
    "musculus_tensor_tympani": ("KH4", "MIC", [5, 11.66, 6.66, 0, 0, 0], [5e-4, 8.33e-4, 5e-4, 0, 0, 0]),
    "lig_mallei_anterius": (
        "KH5",
        "MIC",
        [1083, 216.6, 216.6, 12.8e-4, 12.8e-5, 12.8e-5],
        [25e-3, 11.6e-3, 11.6e-3, 0, 0, 0],
    ),
    "lig_mallei_laterale": ("KH6", "MIC", [50, 133.3, 50, 0, 0, 0], [5e-4, 1.66e-3, 5e-4, 0, 0, 0]),
    "lig_incudis_posterius": ("KA1", "MIC", [666, 83.3, 50, 3.83e-5, 3.83e-5, 3.83e-5], [3.33e-3] * 3 + [0] * 3),
    "musculus_stapedius": ("KS2", "stapes", [25, 0, 0, 0, 0, 0], [8.33e-4, 0, 0, 0, 0, 0]),
}
TABLE_4_6_JOINT = ([333.3] * 3 + [4.16e-5] * 3, [8.33e-4, 8.33e-4, 1.66e-3, 1e-9, 5e-9, 5e-9])
#: Tympanic membrane, upper triangle row by row (KT11, KTXY, ... KTgg).
TABLE_4_6_TM_UPPER = [
    59.16,
    2.03,
    -0.18,
    -0.32e-3,
    1.29e-1,
    0.56e-1,
    7.35,
    -6.15,
    0.25e-2,
    -0.24e-4,
    -0.928e-6,
    72.0,
    -0.585e-1,
    9.72e-4,
    -1.33e-5,
    2.6e-4,
    -1.8e-4,
    -3.98e-8,
    4.18e-4,
    1.8e-4,
    7.81e-5,
]
TABLE_4_6_TM_DAMPING = [1.66e-3, 0, 1.66e-3, 0, 0, 0]
#: Annular ligament over (y, alpha, gamma), rows as printed: not symmetric.
TABLE_4_6_ANNULAR = [[50.0, -1.51e-5, -1.57e-1], [-2.03e-5, 1.125e-5, -1.585e-6], [-0.16e-1, -1.553e-6, 3.33e-5]]

#: A plausible guinea-pig geometry in the model frame (origin KAR, y into the vestibule), m.
MARKERS = {
    name: (np.array(point) * MM).tolist()
    for name, point in {
        "KAR": (0.0, 0.0, 0.0),
        "KAS": (0.05, -1.3, 0.1),
        "KS2": (0.3, -1.1, 0.0),
        "KH4": (0.1, -3.0, 2.0),
        "KH5": (-1.0, -2.5, 1.5),
        "KH6": (0.3, -3.2, 1.2),
        "KA1": (1.8, -2.4, 1.0),
        "KH7": (0.2, -4.0, 3.0),
    }.items()
}
MIC_CENTER = (np.array([0.4, -2.2, 0.9]) * MM).tolist()
STAPES_CENTER = (np.array([0.0, -0.45, 0.02]) * MM).tolist()
#: Table 4.3's MIC read as the second-moment tensor J (docs/design.md), so a valid inertia tr(J) 1 - J.
TABLE_4_3_MIC_PRINTED = np.array(
    [[2.726e-11, -1.246e-11, 5.68e-12], [-1.246e-11, 1.072e-11, -3.41e-12], [5.68e-12, -3.41e-12, 7.35e-12]]
)
MIC_INERTIA = np.trace(TABLE_4_3_MIC_PRINTED) * np.eye(3) - TABLE_4_3_MIC_PRINTED
STAPES_INERTIA = np.array(
    [[1.122e-13, 0.3e-14, 0.5e-14], [0.3e-14, 1.004e-13, -0.2e-14], [0.5e-14, -0.2e-14, 9.26e-14]]
)


def tympanic_membrane_matrix():
    matrix = np.zeros((6, 6))
    rows, cols = np.triu_indices(6)
    matrix[rows, cols] = TABLE_4_6_TM_UPPER
    matrix[cols, rows] = TABLE_4_6_TM_UPPER
    return matrix


def annular_matrix():
    matrix = np.zeros((6, 6))
    matrix[np.ix_([1, 3, 5], [1, 3, 5])] = TABLE_4_6_ANNULAR
    return matrix


def seed_input():
    """The whole model: Table 4.6 elements on the geometry above, Table 4.7 excitation."""
    elements = [
        {"name": name, "marker": marker, "body_a": "ground", "body_b": body, "stiffness": k, "damping": c}
        for name, (marker, body, k, c) in TABLE_4_6_DIAGONAL.items()
    ]
    elements += [
        {
            "name": "tympanic_membrane",
            "marker": "KH7",
            "body_a": "ground",
            "body_b": "MIC",
            "stiffness": tympanic_membrane_matrix().tolist(),
            "damping": TABLE_4_6_TM_DAMPING,
        },
        {
            "name": "incudo_stapedial_joint",
            "marker": "KAS",
            "body_a": "MIC",
            "body_b": "stapes",
            "stiffness": TABLE_4_6_JOINT[0],
            "damping": TABLE_4_6_JOINT[1],
        },
        {
            "name": "lig_annulare",
            "marker": "KAR",
            "body_a": "ground",
            "body_b": "stapes",
            "stiffness": annular_matrix().tolist(),
            "damping": [0.0] * 6,
            "source": "seed Table 4.6",
        },
    ]
    return {
        "bodies": {
            "MIC": {"mass": 5.738e-6, "center_of_mass": MIC_CENTER, "inertia": MIC_INERTIA.tolist()},
            "stapes": {"mass": 0.4e-6, "center_of_mass": STAPES_CENTER, "inertia": STAPES_INERTIA.tolist()},
        },
        "markers": copy.deepcopy(MARKERS),
        "elements": elements,
        "excitation": {
            "marker": "KH7",
            "body": "MIC",
            "direction": [0.0, 1.0, 0.0],
            "amplitude": 0.748e-6,
            "frequency": 1000.0,
            "amplitude_source": "seed Table 4.7 as printed",
        },
        "source": "test geometry",
    }


def with_elements(*elements, markers=None):
    """The seed input with only the given elements (and optionally extra markers)."""
    data = seed_input()
    data["elements"] = list(elements)
    data["markers"].update(markers or {})
    return data


def spring(name, marker, body_a, body_b, stiffness, damping=None):
    return {
        "name": name,
        "marker": marker,
        "body_a": body_a,
        "body_b": body_b,
        "stiffness": stiffness,
        "damping": [0.0] * 6 if damping is None else damping,
    }


def point_motion(q, body, point):
    """Displacement of a point carried by a body and the body's rotation, written out from q."""
    q = np.asarray(q, dtype=float)
    if body == "ground":
        return np.zeros(3), np.zeros(3)
    if body == "MIC":
        u, theta, center = q[0:3], q[3:6], MIC_CENTER
    else:
        u, theta, center = np.array([0.0, q[6], 0.0]), np.array([q[7], 0.0, q[8]]), STAPES_CENTER
    return u + np.cross(theta, np.asarray(point) - np.asarray(center)), theta


def relative_motion(q, element, markers):
    """e = [dr; dphi] of an element, by hand (no Jacobian)."""
    point = np.asarray(markers[element["marker"]])
    r_a, phi_a = point_motion(q, element["body_a"], point)
    r_b, phi_b = point_motion(q, element["body_b"], point)
    return np.concatenate([r_b - r_a, phi_b - phi_a])


def as_matrix(value):
    value = np.asarray(value, dtype=float)
    return np.diag(value) if value.shape == (6,) else value


# --- closed forms ----------------------------------------------------------------------------


def test_coordinates_in_the_order_of_eq_4_1():
    assert assembly.COORDINATES == (
        "x_MIC",
        "y_MIC",
        "z_MIC",
        "alpha_MIC",
        "beta_MIC",
        "gamma_MIC",
        "y_stapes",
        "alpha_stapes",
        "gamma_stapes",
    )
    result = assembly.assemble(seed_input())
    assert result["coordinates"] == list(assembly.COORDINATES)
    assert {key: np.shape(result[key]) for key in ("M", "D", "K", "h")} == {
        "M": (9, 9),
        "D": (9, 9),
        "K": (9, 9),
        "h": (9,),
    }


def test_spring_at_the_stapes_centre_touches_only_its_own_coordinates():
    k, k_alpha, k_gamma = 50.0, 2e-5, 3e-5
    # x, z and beta are locked: their stiffness must not appear anywhere.
    element = spring("s", "C", "ground", "stapes", [7.0, k, 9.0, k_alpha, 4e-5, k_gamma])
    stiffness = assembly.assemble(with_elements(element, markers={"C": STAPES_CENTER}))["K"]
    expected = np.zeros((9, 9))
    expected[6, 6], expected[7, 7], expected[8, 8] = k, k_alpha, k_gamma
    assert np.array_equal(stiffness, expected)


def test_y_spring_alone_gives_k_on_y_stapes_and_nothing_else():
    k = 16.0
    stiffness = assembly.assemble(
        with_elements(spring("s", "C", "ground", "stapes", [0, k, 0, 0, 0, 0]), markers={"C": STAPES_CENTER})
    )["K"]
    assert stiffness[6, 6] == k
    stiffness[6, 6] = 0.0
    assert not stiffness.any()


@pytest.mark.parametrize(
    "offset_axis, spring_axis, rotation, sign",
    [
        (2, 1, 3, -1.0),  # y spring at c + d z: dy = u_y + (theta x d z)_y = u_y - d alpha
        (0, 1, 5, +1.0),  # y spring at c + d x: dy = u_y + d gamma
        (1, 0, 5, -1.0),  # x spring at c + d y: dx = u_x - d gamma
        (1, 2, 3, +1.0),  # z spring at c + d y: dz = u_z + d alpha
    ],
)
def test_offset_spring_on_the_mic_couples_translation_and_rotation(offset_axis, spring_axis, rotation, sign):
    k, d = 200.0, 1.5 * MM
    point = np.array(MIC_CENTER)
    point[offset_axis] += d
    values = [0.0] * 6
    values[spring_axis] = k
    stiffness = assembly.assemble(
        with_elements(spring("s", "P", "ground", "MIC", values), markers={"P": point.tolist()})
    )["K"]
    expected = np.zeros((9, 9))
    expected[spring_axis, spring_axis] = k
    expected[spring_axis, rotation] = expected[rotation, spring_axis] = sign * k * d
    expected[rotation, rotation] = k * d * d
    assert np.allclose(stiffness, expected, rtol=1e-12, atol=1e-12 * k * d * d)


def test_mass_matrix_blocks_come_from_the_inputs():
    mass = assembly.assemble(seed_input())["M"]
    assert np.array_equal(mass[:3, :3], 5.738e-6 * np.eye(3))
    assert np.allclose(mass[3:6, 3:6], MIC_INERTIA, rtol=1e-15, atol=0)
    assert mass[6, 6] == 0.4e-6
    # The stapes keeps only I_xx, I_xz, I_zx, I_zz (alpha, gamma): its I_xy, I_yy, I_yz are locked away.
    assert np.array_equal(mass[7:, 7:], STAPES_INERTIA[np.ix_([0, 2], [0, 2])])
    block = np.zeros((9, 9), dtype=bool)
    block[:3, :3] = block[3:6, 3:6] = block[6, 6] = block[7:, 7:] = True
    assert not mass[~block].any()


def test_h_of_a_unit_force_along_y_at_the_umbo_is_r_cross_y():
    data = seed_input()
    data["excitation"]["amplitude"] = 1.0
    h = assembly.assemble(data)["h"]
    r = np.array(MARKERS["KH7"]) - np.array(MIC_CENTER)
    # Moment of y_hat at r about the centre of gravity: r x y_hat = (-r_z, 0, r_x).
    assert np.allclose(h, [0, 1, 0, -r[2], 0, r[0], 0, 0, 0], rtol=1e-14, atol=1e-18)


def test_h_takes_the_amplitude_and_only_the_sense_of_the_direction():
    data = seed_input()
    reference = assembly.assemble(data)["h"]
    data["excitation"]["direction"] = [0.0, 2.5, 0.0]
    scaled = assembly.assemble(data)
    assert np.allclose(scaled["h"], reference, rtol=1e-15, atol=0)
    assert scaled["excitation"]["direction"] == [0.0, 1.0, 0.0]
    assert scaled["h"][1] == pytest.approx(0.748e-6, rel=1e-15, abs=0)


def test_h_of_a_force_on_the_stapes_lands_on_its_coordinates():
    data = seed_input()
    data["excitation"].update(marker="KAR", body="stapes", direction=[1.0, 1.0, 0.0], amplitude=np.sqrt(2))
    h = assembly.assemble(data)["h"]
    r = np.array(MARKERS["KAR"]) - np.array(STAPES_CENTER)
    moment = np.cross(r, [1.0, 1.0, 0.0])
    # x is locked: only the y component and the alpha, gamma moments remain.
    assert np.allclose(h, [0, 0, 0, 0, 0, 0, 1.0, moment[0], moment[2]], rtol=1e-13, atol=1e-18)


# --- structure -------------------------------------------------------------------------------


def test_symmetric_elements_give_symmetric_positive_semidefinite_k_and_d():
    rng = np.random.default_rng(7)
    data = seed_input()
    for element in data["elements"]:
        a, b = rng.normal(size=(6, 6)), rng.normal(size=(6, 6))
        element["stiffness"], element["damping"] = (a @ a.T).tolist(), (b @ b.T).tolist()
    result = assembly.assemble(data)
    for key in ("K", "D"):
        matrix = result[key]
        assert np.allclose(matrix, matrix.T, rtol=0, atol=1e-14 * np.abs(matrix).max()), key
        assert np.linalg.eigvalsh(matrix).min() >= -1e-12 * np.abs(matrix).max(), key


def test_non_symmetric_annular_ligament_stays_non_symmetric_and_transposes():
    annular = annular_matrix()
    forward = assembly.assemble(with_elements(spring("lig_annulare", "KAR", "ground", "stapes", annular.tolist())))["K"]
    assert not np.allclose(forward, forward.T, rtol=1e-6, atol=0)
    backward = assembly.assemble(with_elements(spring("lig_annulare", "KAR", "ground", "stapes", annular.T.tolist())))[
        "K"
    ]
    assert np.allclose(backward, forward.T, rtol=1e-13, atol=1e-13 * np.abs(forward).max())


def test_k_is_linear_in_the_element_matrices():
    rng = np.random.default_rng(3)
    first, second = rng.normal(size=(6, 6)), rng.normal(size=(6, 6))

    def stiffness(matrix):
        return assembly.assemble(with_elements(spring("e", "KH7", "ground", "MIC", matrix.tolist())))["K"]

    combined = stiffness(2.0 * first - 0.5 * second)
    assert np.allclose(
        combined, 2.0 * stiffness(first) - 0.5 * stiffness(second), rtol=1e-12, atol=1e-12 * np.abs(combined).max()
    )


def test_element_direction_does_not_matter():
    # Swapping A and B flips G, which G^T K_e G does not see.
    joint = dict(zip(("stiffness", "damping"), (annular_matrix().tolist(), TABLE_4_6_JOINT[1])))
    forward = assembly.assemble(with_elements(dict(spring("j", "KAS", "MIC", "stapes", None), **joint)))
    backward = assembly.assemble(with_elements(dict(spring("j", "KAS", "stapes", "MIC", None), **joint)))
    assert np.allclose(forward["K"], backward["K"], rtol=1e-14, atol=0)
    assert np.allclose(forward["D"], backward["D"], rtol=1e-14, atol=0)


def test_joint_transmits_no_force_when_both_bodies_move_as_one():
    # The stapes centre level with the joint point in y, so that the stapes (locked in x, z)
    # can follow a common rotation about x and z through the joint point.
    joint_point = np.array(MARKERS["KAS"])
    data = with_elements(spring("incudo_stapedial_joint", "KAS", "MIC", "stapes", *TABLE_4_6_JOINT))
    data["bodies"]["stapes"]["center_of_mass"] = (joint_point + np.array([0.2, 0.0, -0.3]) * MM).tolist()
    stiffness = assembly.assemble(data)["K"]

    common_translation = np.zeros(9)
    common_translation[[1, 6]] = 3e-9  # y_MIC = y_stapes, no rotation
    assert np.abs(stiffness @ common_translation).max() == 0.0

    theta = np.array([2e-6, 0.0, -1e-6])
    mic_center = np.array(data["bodies"]["MIC"]["center_of_mass"])
    stapes_center = np.array(data["bodies"]["stapes"]["center_of_mass"])
    u_mic, u_stapes = np.cross(theta, mic_center - joint_point), np.cross(theta, stapes_center - joint_point)
    assert u_stapes[0] == 0.0 and u_stapes[2] == 0.0  # the geometry lets the stapes follow
    rigid = np.concatenate([u_mic, theta, [u_stapes[1], theta[0], theta[2]]])
    scale = np.abs(stiffness).max() * np.abs(rigid).max()
    assert np.abs(stiffness @ rigid).max() <= 1e-12 * scale

    # ... while the stapes moving alone does load the joint.
    alone = np.zeros(9)
    alone[6] = 3e-9
    assert np.abs(stiffness @ alone).max() > 1e-3 * np.abs(stiffness).max() * 3e-9


def test_virtual_work_of_all_elements_matches_the_assembled_matrices():
    data = seed_input()
    result = assembly.assemble(data)
    rng = np.random.default_rng(11)
    for _ in range(5):
        q, dq = rng.normal(size=(2, 9)) * np.array([1e-8] * 3 + [1e-5] * 3 + [1e-8] + [1e-5] * 2)
        stored = sum(
            relative_motion(q, e, MARKERS) @ as_matrix(e["stiffness"]) @ relative_motion(q, e, MARKERS)
            for e in data["elements"]
        )
        assert q @ result["K"] @ q == pytest.approx(stored, rel=1e-10, abs=0)
        # The non-symmetric part shows only in the work of a virtual displacement dq.
        for key, name in (("K", "stiffness"), ("D", "damping")):
            work = sum(
                relative_motion(dq, e, MARKERS) @ as_matrix(e[name]) @ relative_motion(q, e, MARKERS)
                for e in data["elements"]
            )
            assert dq @ result[key] @ q == pytest.approx(work, rel=1e-10, abs=0), key


def test_body_point_jacobian_of_ground_is_zero_and_of_a_body_its_own_columns():
    assert not assembly.body_point_jacobian("ground", None, [1.0, 2.0, 3.0]).any()
    jacobian = assembly.body_point_jacobian("stapes", [0.0, 0.0, 0.0], [1.0, 2.0, 3.0])
    assert not jacobian[:, :6].any()
    mic = assembly.body_point_jacobian("MIC", [0.0, 0.0, 0.0], [1.0, 2.0, 3.0])
    assert not mic[:, 6:].any()
    q = np.arange(1.0, 10.0)
    assert np.allclose(mic @ q, np.concatenate([q[:3] + np.cross(q[3:6], [1.0, 2.0, 3.0]), q[3:6]]), rtol=1e-15, atol=0)


def test_element_matrix_diagonal_and_full():
    assert np.array_equal(assembly.element_matrix([1, 2, 3, 4, 5, 6], "x"), np.diag([1.0, 2, 3, 4, 5, 6]))
    full = np.arange(36.0).reshape(6, 6)
    assert np.array_equal(assembly.element_matrix(full.tolist(), "x"), full)


def test_document_is_json_with_the_promised_keys():
    data = seed_input()
    document = assembly.model_document(data, assembly.assemble(data))
    assert set(document) == {"coordinates", "M", "D", "K", "h", "units", "excitation", "elements", "provenance"}
    parsed = json.loads(files.json_text(document))
    assert parsed["coordinates"] == list(assembly.COORDINATES)
    assert np.shape(parsed["K"]) == (9, 9) and np.shape(parsed["h"]) == (9,)
    assert parsed["units"]["K"]["translation-translation"] == "N/m"
    assert parsed["units"]["coordinates"]["alpha_stapes"] == "rad"
    assert parsed["excitation"] == {
        "marker": "KH7",
        "body": "MIC",
        "direction": [0.0, 1.0, 0.0],
        "amplitude_N": 0.748e-6,
        "frequency_Hz": 1000.0,
        "amplitude_source": "seed Table 4.7 as printed",
    }
    assert parsed["provenance"] == {"source": "test geometry"}
    annular = next(e for e in parsed["elements"] if e["name"] == "lig_annulare")
    assert annular == {
        "name": "lig_annulare",
        "marker": "KAR",
        "body_a": "ground",
        "body_b": "stapes",
        "source": "seed Table 4.6",
    }


def test_seed_model_has_a_positive_definite_mass_matrix_and_a_non_symmetric_k():
    result = assembly.assemble(seed_input())
    assert np.linalg.eigvalsh(result["M"]).min() > 0
    assert not np.allclose(result["K"], result["K"].T, rtol=1e-6, atol=0)  # the annular ligament, kept as given


# --- lever ratio -----------------------------------------------------------------------------


def test_lever_ratio_on_a_hand_made_geometry():
    markers = {
        "KH5": [0.0, 0.0, 0.0],
        "KA1": [1e-3, 0.0, 0.0],
        "KH7": [0.5e-3, 3e-3, 4e-3],
        "KAS": [2e-3, 0.6e-3, 0.8e-3],
    }
    lever = assembly.lever_ratio(markers)
    assert lever["L1_m"] == pytest.approx(5e-3, rel=1e-14, abs=0)
    assert lever["L2_m"] == pytest.approx(1e-3, rel=1e-14, abs=0)
    assert lever["ratio"] == pytest.approx(5.0, rel=1e-14, abs=0)

    # Distances from a line do not change when the whole geometry is moved rigidly.
    rotation, shift = random_rotation(np.random.default_rng(5)), np.array([1e-3, -2e-3, 0.5e-3])
    moved = {name: (rotation @ np.asarray(p) + shift).tolist() for name, p in markers.items()}
    assert assembly.lever_ratio(moved)["ratio"] == pytest.approx(5.0, rel=1e-10, abs=0)


def test_lever_ratio_errors_name_the_marker():
    with pytest.raises(ValueError, match="KH7"):
        assembly.lever_ratio({"KH5": [0, 0, 0], "KA1": [1, 0, 0], "KAS": [0, 1, 0]})
    with pytest.raises(ValueError, match="coincide"):
        assembly.lever_ratio({"KH5": [0, 0, 0], "KA1": [0, 0, 0], "KH7": [0, 1, 0], "KAS": [0, 1, 0]})
    with pytest.raises(ValueError, match="KAS"):
        assembly.lever_ratio({"KH5": [0, 0, 0], "KA1": [1, 0, 0], "KH7": [0, 1, 0], "KAS": [3, 0, 0]})


# --- errors at the public edge ----------------------------------------------------------------


def _set(path, value):
    def change(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return change


def _delete(path):
    def change(data):
        target = data
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]

    return change


JOINT = 6  # index of the incudo-stapedial joint in seed_input()["elements"]

BAD_INPUTS = {
    "unknown body": (_set(("elements", JOINT, "body_b"), "incus"), ["incudo_stapedial_joint", "'incus'"]),
    "unknown marker": (_set(("elements", 0, "marker"), "KH9"), ["musculus_tensor_tympani", "'KH9'"]),
    "5-vector stiffness": (
        _set(("elements", 1, "stiffness"), [1, 2, 3, 4, 5]),
        ["lig_mallei_anterius", "stiffness", "shape 5"],
    ),
    "7x6 damping": (_set(("elements", 2, "damping"), [[0.0] * 6] * 7), ["lig_mallei_laterale", "damping", "7x6"]),
    "NaN stiffness": (
        _set(("elements", 3, "stiffness"), [1, float("nan"), 0, 0, 0, 0]),
        ["lig_incudis_posterius", "not finite"],
    ),
    "NaN marker": (_set(("markers", "KH5"), [0.0, float("nan"), 0.0]), ["'KH5'", "not finite"]),
    "infinite centre": (
        _set(("bodies", "stapes", "center_of_mass"), [0.0, float("inf"), 0.0]),
        ["'stapes'", "not finite"],
    ),
    "string stiffness": (_set(("elements", 0, "stiffness"), "stiff"), ["musculus_tensor_tympani", "numbers"]),
    "negative mass": (_set(("bodies", "MIC", "mass"), -5.738e-6), ["'MIC'", "mass must lie within"]),
    "zero mass": (_set(("bodies", "stapes", "mass"), 0.0), ["'stapes'", "mass must lie within"]),
    "singular mass (a rod)": (
        _set(("bodies", "MIC", "inertia"), np.diag([0.0, 1e-11, 1e-11]).tolist()),
        ["'MIC'", "positive_definite"],
    ),
    "table 4.3 MIC as printed": (
        _set(("bodies", "MIC", "inertia"), TABLE_4_3_MIC_PRINTED.tolist()),
        ["'MIC'", "triangle_inequality"],
    ),
    "asymmetric inertia": (
        _set(("bodies", "stapes", "inertia"), [[1e-13, 1e-14, 0], [0, 1e-13, 0], [0, 0, 1e-13]]),
        ["'stapes'", "symmetric"],
    ),
    "missing body": (_delete(("bodies", "stapes")), ["'stapes'", "missing"]),
    "extra body": (_set(("bodies", "incus"), {"mass": 1e-6}), ["'incus'", "unknown body"]),
    "missing key": (_delete(("elements", 4, "damping")), ["musculus_stapedius", "'damping'"]),
    "missing section": (_delete(("markers",)), ["'markers'"]),
    "self joint": (_set(("elements", JOINT, "body_a"), "stapes"), ["incudo_stapedial_joint", "itself"]),
    "zero direction": (_set(("excitation", "direction"), [0.0, 0.0, 0.0]), ["excitation direction", "zero"]),
    "excitation on ground": (_set(("excitation", "body"), "ground"), ["excitation", "'ground'"]),
    "excitation marker": (_set(("excitation", "marker"), "KH8"), ["excitation", "'KH8'"]),
    "zero frequency": (_set(("excitation", "frequency"), 0.0), ["excitation frequency"]),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_bad_input_raises_a_one_line_error_naming_the_culprit(case):
    # The kernel names the culprit in its own terms (ValueError); the stage that read the file names the file.
    change, words = BAD_INPUTS[case]
    data = seed_input()
    change(data)
    with pytest.raises(ValueError):
        assembly.assemble(data)
    with pytest.raises(UserError) as raised, blame("model_input.json"):
        assembly.assemble(data)
    message = str(raised.value)
    assert "\n" not in message
    assert message.startswith("model_input.json: ")
    for word in words:
        assert word in message, (case, message)


def test_duplicate_element_names_are_refused():
    data = seed_input()
    data["elements"].append(dict(data["elements"][0]))
    with pytest.raises(ValueError, match="musculus_tensor_tympani"):
        assembly.assemble(data)


def test_singular_mass_matrix_is_refused():
    mass = assembly.assemble(seed_input())["M"]
    mass[8, :] = mass[7, :]
    mass[:, 8] = mass[:, 7]  # gamma_stapes a copy of alpha_stapes: rank 8
    with pytest.raises(ValueError, match="singular"):
        assembly.check_mass_matrix(mass)
    mass[8, 8] = 0.0
    with pytest.raises(ValueError, match="gamma_stapes"):
        assembly.check_mass_matrix(mass)


def test_input_is_not_modified():
    data = seed_input()
    before = json.dumps(data, sort_keys=True)
    assembly.model_document(data, assembly.assemble(data))
    assert json.dumps(data, sort_keys=True) == before


def test_one_excitation_rule_set_for_the_three_sources():
    from pipeline.dynamics import excitation, parameters

    sound = {"spl_db": 94.0, "tm_area_effective_mm2": 23.9}
    level, used = excitation.of_settings("spl", sound)
    assert used == 94.0 and level["amplitude_N"] == parameters.force_from_spl(94.0, 23.9)
    assert (level["marker"], level["body"], level["direction"], level["frequency_Hz"]) == (
        "KH7",
        "MIC",
        [0, 1, 0],
        1000,
    )
    printed, used = excitation.of_settings("table-4.7", sound)
    assert used is None and printed["amplitude_N"] == 0.748e-6 and "Table 4.7" in printed["amplitude_source"]
    assert excitation.of_settings("table-4.7", sound, spl_db=94.0)[0] == level  # the command line's level wins
    with pytest.raises(ValueError, match="'spl' or 'table-4.7'"):
        excitation.of_settings("loud", sound)
    # The file's names outside (model_input.json), the code's inside, and back.
    written = excitation.file_form(printed)
    assert list(written) == [*excitation.FILE_KEYS, "amplitude_source"] and written["amplitude"] == 0.748e-6
    assert excitation.normalized(written, {"KH7": [0.0, 0.0, 0.0]}) == printed
    with pytest.raises(ValueError, match="missing key.*'amplitude'"):
        excitation.normalized(printed)  # the code's names are not a file's
    # The file mode's --spl-db: the level's excitation at the file's marker and body, its other keys kept.
    replaced = excitation.with_level({**written, "marker": "KAR", "body": "stapes", "note": "mine"}, 94.0, 23.9)
    assert replaced["amplitude"] == level["amplitude_N"] and replaced["amplitude_source"] == level["amplitude_source"]
    assert (replaced["marker"], replaced["body"], replaced["note"]) == ("KAR", "stapes", "mine")
