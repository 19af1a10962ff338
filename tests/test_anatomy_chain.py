"""Anatomy that holds on real segmentations: footplate away from the incus, umbo, chirality, hand frames, agreement."""

import math

import numpy as np
import pytest
import trimesh

from conftest import SAMPLE, random_rotation
from pipeline.anatomy import agreement, chain, earside, frame, landmark_record, landmark_rules, landmarks, markups
from pipeline.mesh.stl import load_mesh

BONES = ("malleus", "incus", "stapes")


@pytest.fixture(scope="module")
def openear():
    meshes = {bone: load_mesh(SAMPLE / f"{bone}.stl")[:2] for bone in BONES}
    points = markups.read_landmarks(SAMPLE / "landmarks.mrk.json")
    return meshes, points, landmark_rules.place(meshes)


def moved(meshes, matrix, shift):
    flip = np.linalg.det(matrix) < 0
    return {bone: (v @ matrix.T + shift, f[:, ::-1].copy() if flip else f) for bone, (v, f) in meshes.items()}


@pytest.mark.parametrize("mirror", [False, True])
def test_a_moved_and_mirrored_chain_gives_the_same_frame_and_the_other_side(openear, mirror):
    meshes, points, placed = openear
    matrix = random_rotation(np.random.default_rng(40 + mirror)) @ (np.diag([1.0, -1, 1]) if mirror else np.eye(3))
    shift = np.array([-3.0, 8.0, 21.0])
    other = landmark_rules.place(moved(meshes, matrix, shift))
    origin, rotation, info = placed["stapes_frame"]
    o, r, i = other["stapes_frame"]
    np.testing.assert_allclose(o, matrix @ origin + shift, atol=1e-6)
    np.testing.assert_allclose(r[1], matrix @ rotation[1], atol=1e-6)  # y, a direction, goes with the motion
    assert abs(r[0] @ (matrix @ rotation[0])) == pytest.approx(1.0, abs=1e-9)  # x's line
    np.testing.assert_allclose(i["head_mm"], matrix @ np.asarray(info["head_mm"]) + shift, atol=1e-6)
    np.testing.assert_allclose(other["points"]["KH7"], matrix @ placed["points"]["KH7"] + shift, atol=1e-6)
    for label in ("KH4", "KH5", "KH6", "KA1", "KS2"):  # the second estimates move with the bones too
        np.testing.assert_allclose(
            other["estimates"][label], matrix @ placed["estimates"][label] + shift, atol=1e-6, err_msg=label
        )
    # The chirality's triple product is a pseudo-scalar: a mirror flips its sign, a rotation keeps it.
    triple = placed["chirality"]["triple_product"]
    assert other["chirality"]["triple_product"] == pytest.approx(-triple if mirror else triple, abs=1e-9)
    assert other["chirality"]["side"] == (
        ("right" if placed["chirality"]["side"] == "left" else "left") if mirror else placed["chirality"]["side"]
    )
    # The hand frame moves with the points in the same way.
    hand = frame.hand_frame(points)
    hand_moved = frame.hand_frame({k: matrix @ p + shift for k, p in points.items()})
    np.testing.assert_allclose(hand_moved[0], matrix @ hand[0] + shift, atol=1e-9)
    np.testing.assert_allclose(hand_moved[1][:2], hand[1][:2] @ matrix.T, atol=1e-9)


def test_openear_alpha_is_a_left_ear_by_every_estimate(openear):
    """Chain chirality, the landmark handedness and the eardrum's lean (posterior and superior) all say left."""
    meshes, points, placed = openear
    assert placed["chirality"]["side"] == "left" and placed["chirality"]["triple_product"] < -0.8
    assert earside.side_from_landmarks(points)["side"] == "left"
    origin, rotation, _ = frame.model_frame(None, None, points["KH5"], stapes=placed["stapes_frame"])
    tm = frame.to_model(load_mesh(SAMPLE / "tympanic_membrane.stl")[0], origin, rotation)
    _, vectors = np.linalg.eigh(np.cov((tm - tm.mean(axis=0)).T))
    normal = vectors[:, 0] if vectors[1, 0] > 0 else -vectors[:, 0]
    # A real eardrum's medial normal leans posterior (-x) and superior: -z only in a left ear (z = x cross y).
    assert normal[0] < -0.1 and normal[2] < -0.03


def crura_side_plate(stapes, origin, rotation, thickness=0.15):
    """A flat plate laid on the flat side (+z) of the crura ring, as large as the ring, in mesh coordinates."""
    model = frame.to_model(stapes[0], origin, rotation)
    band = (model[:, 1] < -0.4) & (model[:, 1] > -2.9)
    x0, x1 = model[band, 0].min(), model[band, 0].max()
    z = model[band, 2].max()
    plate = trimesh.creation.box(extents=[x1 - x0, 2.5, thickness])
    plate.apply_translation([(x0 + x1) / 2, -0.4 - 1.25, z + thickness / 2 - 0.02])
    vertices = np.asarray(plate.vertices) @ rotation + origin  # model -> mesh: rows of rotation are the axes
    return vertices, np.asarray(plate.faces, dtype=np.int64)


def with_plate(stapes, plate):
    return (np.concatenate([stapes[0], plate[0]]), np.concatenate([stapes[1], plate[1] + len(stapes[0])]))


def test_a_large_flat_plate_on_the_crura_side_does_not_become_the_footplate(openear):
    meshes, _, placed = openear
    origin, rotation, _ = placed["stapes_frame"]
    plated = with_plate(meshes["stapes"], crura_side_plate(meshes["stapes"], origin, rotation))
    # The premise: the plate's face is the largest flat end face of the bone (what the old rule chose).
    normals = frame.smoothed_normals(*plated)
    _, areas, centroids = frame.face_normals_areas(*plated)
    depth = frame.plate_depth_mm(plated[0])
    scores = frame.end_face_scores(plated[0], normals, areas, centroids, depth, np.stack([rotation[2], rotation[1]]))
    assert scores[0] > 2 * scores[1]
    test_meshes = {**meshes, "stapes": plated}
    head, _ = landmark_rules.stapes_head(test_meshes)
    o, r, info = frame.stapes_frame(*plated, head)
    assert chain.angle_deg(r[1], rotation[1]) < 3.0
    assert np.linalg.norm(o - origin) < 0.1
    assert info["plate_normal_found"]


def test_a_large_flat_plate_at_the_head_end_does_not_become_the_footplate(openear):
    meshes, _, placed = openear
    origin, rotation, info = placed["stapes_frame"]
    rise = float(((np.asarray(info["head_mm"]) - origin) @ rotation[1]))
    top = float((frame.to_model(meshes["stapes"][0], origin, rotation)[:, 1]).min())  # the head's extreme along -y
    plate = trimesh.creation.box(extents=[4.0, 0.1, 3.0])  # 12 mm^2, five footplates, just below the head's top
    plate.apply_translation([0.0, top + 0.1, 0.0])
    plate_mesh = (np.asarray(plate.vertices) @ rotation + origin, np.asarray(plate.faces, dtype=np.int64))
    plated = with_plate(meshes["stapes"], plate_mesh)
    assert rise < top + 0.3  # the head (the joint) is at that end
    normals = frame.smoothed_normals(*plated)
    _, areas, centroids = frame.face_normals_areas(*plated)
    scores = frame.end_face_scores(
        plated[0], normals, areas, centroids, frame.plate_depth_mm(plated[0]), np.stack([-rotation[1], rotation[1]])
    )
    assert scores[0] > 2 * scores[1]  # the premise: the largest flat end face is the plate's, at the head end
    head, _ = landmark_rules.stapes_head({**meshes, "stapes": plated})
    o, r, _ = frame.stapes_frame(*plated, head)
    assert chain.angle_deg(r[1], rotation[1]) < 3.0
    assert np.linalg.norm(o - origin) < 0.1


def test_a_coarse_stapes_of_300_faces_keeps_its_piston_axis(openear):
    meshes, _, placed = openear
    import fast_simplification

    vertices, faces = fast_simplification.simplify(
        meshes["stapes"][0], meshes["stapes"][1].astype(np.int32), target_count=300
    )
    coarse = (np.asarray(vertices, dtype=float), np.asarray(faces, dtype=np.int64))
    assert len(coarse[1]) <= 330
    test_meshes = {**meshes, "stapes": coarse}
    head, _ = landmark_rules.stapes_head(test_meshes)
    _, r, info = frame.stapes_frame(*coarse, head)
    assert chain.angle_deg(r[1], placed["stapes_frame"][1][1]) < 15.0
    assert chain.angle_deg(info["axis_head_to_far"], placed["stapes_frame"][2]["axis_head_to_far"]) < 15.0


def test_hand_landmarks_set_the_frame_in_closed_form(openear):
    """Origin KAR, y = unit(KAR - KAS), x = (KH5 - KA1) minus its y part: moving KAR turns y by the expected angle."""
    _, points, placed = openear
    origin, rotation, _ = frame.hand_frame(points)
    kas, kar = points["KAS"], points["KAR"]
    np.testing.assert_allclose(origin, kar)
    np.testing.assert_allclose(rotation[1], (kar - kas) / np.linalg.norm(kar - kas), atol=1e-12)
    hinge = points["KH5"] - points["KA1"]
    assert rotation[0] @ hinge > 0 and abs(rotation[0] @ rotation[1]) < 1e-12
    # A right-handed frame (docs/design.md: z = x cross y), so that a mirrored ear is told by its landmarks.
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)
    # KAR moved 1 mm perpendicular to the piston: y turns by atan(1 / |KAR - KAS|), the origin by 1 mm.
    sideways = rotation[2]
    shifted = {**points, "KAR": kar + sideways}
    o, r, _ = frame.hand_frame(shifted)
    expected = math.degrees(math.atan(1.0 / np.linalg.norm(kar - kas)))
    assert chain.angle_deg(r[1], rotation[1]) == pytest.approx(expected, abs=1e-9)
    np.testing.assert_allclose(o - origin, sideways, atol=1e-12)
    # KH7 moved 1 mm away from the hinge along its own perpendicular: L1 grows by exactly 1 mm.
    axis = hinge / np.linalg.norm(hinge)
    arm = points["KH7"] - points["KA1"]
    away = arm - (arm @ axis) * axis
    lever = landmarks.lever_ratio(points)
    farther = landmarks.lever_ratio({**points, "KH7": points["KH7"] + away / np.linalg.norm(away)})
    assert farther["L1_mm"] == pytest.approx(lever["L1_mm"] + 1.0, abs=1e-9)
    assert farther["ratio"] == pytest.approx((lever["L1_mm"] + 1.0) / lever["L2_mm"], rel=1e-12)


def test_stage_05_frame_follows_hand_landmarks_and_reports_a_contradiction(openear):
    meshes, points, placed = openear
    stapes = placed["stapes_frame"]
    path = SAMPLE / "landmarks.mrk.json"
    origin, rotation, info = landmark_record.chosen_frame(points, stapes, None, path)
    assert info["frame_from"] == "landmarks"
    np.testing.assert_allclose(origin, points["KAR"])
    source = {"kind": "hand-placed", "file": "landmarks.mrk.json"}
    record = landmark_record.landmark_record(points, placed, meshes, source, frame_info=info)
    assert agreement.frame_credibility(record) == []  # the shipped points agree with the meshes
    # KAR dragged 2 mm sideways on the footplate's plane: the piston axis turns, and the record says so.
    dragged = {**points, "KAR": points["KAR"] + 2.0 * rotation[2]}
    o, r, _ = landmark_record.chosen_frame(dragged, stapes, None, path)
    turn = chain.angle_deg(r[1], rotation[1])
    assert turn == pytest.approx(math.degrees(math.atan(2.0 / np.linalg.norm(points["KAR"] - points["KAS"]))), abs=1e-9)
    reasons = agreement.frame_credibility(
        landmark_record.landmark_record(dragged, placed, meshes, source, frame_info=info)
    )
    assert any(reason.startswith("hand landmarks contradict the meshes: piston axis") for reason in reasons), reasons
    assert any("origin" in reason for reason in reasons), reasons
    # Without hand landmarks the meshes set it: y is the footplate normal.
    o, r, info = landmark_record.chosen_frame(placed["points"], stapes, None, None)
    assert info["frame_from"] == "meshes" and chain.angle_deg(r[1], stapes[1][1]) < 1e-9
    # [frame] from = "meshes" keeps the meshes' frame even with hand landmarks.
    o, r, info = landmark_record.chosen_frame(points, stapes, {"from": "meshes"}, path)
    assert info["frame_from"] == "meshes"


def test_the_side_is_unsure_on_a_flat_chain_and_that_is_a_reason():
    # Umbo, malleus head, incus, stapes head and footplate all in the plane z = 0: no handedness.
    flat = chain.chain_chirality(
        np.array([0.0, -5, 0]),
        np.zeros(3),
        np.array([-2.0, 0, 0]),
        np.array([-2.0, -3, 0]),
        np.array([-2.0, -3, 0]) + np.array([1.0, 0.2, 0.0]),
    )
    assert flat["unsure"] and abs(flat["triple_product"]) < 1e-12
    landmark_side = {"side": "left", "determinant": -0.7, "unsure": False}
    record = agreement.side_record(flat, landmark_side)
    assert record["status"] == "unsure"
    block = agreement.disagreement_block(
        {},
        {"stapes": {"mean_edge_mm": 0.1, "length_mm": 3.4}, "malleus": {"mean_edge_mm": 0.1, "length_mm": 8.0}},
        record,
    )
    reasons = agreement.frame_credibility({"disagreement": block})
    assert len(reasons) == 1 and reasons[0].startswith("ear side unsure")
    # A clean chain of either hand is sure, and its mirror the other side.
    right = chain.chain_chirality(
        np.array([0.0, 0, -5]), np.zeros(3), np.array([0.0, -2, 0]), np.array([0.0, -2, -3]), np.array([-3.0, -2, -3])
    )  # RAS: lateral +x, medial -x
    assert right["side"] == "right" and not right["unsure"]


def test_estimate_tolerances_scale_with_the_mesh_and_a_missing_block_is_a_reason():
    fine = {"stapes": {"mean_edge_mm": 0.02, "length_mm": 3.4}, "malleus": {"mean_edge_mm": 0.02, "length_mm": 8.0}}
    coarse = {"stapes": {"mean_edge_mm": 0.4, "length_mm": 3.4}, "malleus": {"mean_edge_mm": 0.4, "length_mm": 8.0}}
    assert agreement.tolerance("KH7", coarse) - agreement.tolerance("KH7", fine) == pytest.approx(0.38)
    assert agreement.tolerance("y_piston_axis", coarse) > agreement.tolerance("y_piston_axis", fine) + 5
    assert agreement.frame_credibility({}) != []


def test_the_frame_table_of_specimen_toml_is_validated(tmp_path):
    from pipeline.core.errors import UserError
    from pipeline.core.specimen import load_specimen

    def settings(text):
        (tmp_path / "specimen.toml").write_text(text, encoding="utf-8")
        return load_specimen(tmp_path).section("frame")

    assert settings("")["piston"] == ["KAS", "KAR"] and settings("")["from"] == "auto"
    assert settings('[frame]\nfrom = "landmarks"\npiston = ["KS2", "KAR"]\n')["piston"] == ["KS2", "KAR"]
    for bad in (
        '[frame]\npiston = ["KAS"]\n',
        '[frame]\npiston = ["KAS", "XX"]\n',
        '[frame]\norigin = "XX"\n',
        '[frame]\nanterior = ["KH5", "KH5"]\n',
        '[frame]\nfrom = "hands"\n',
        '[frame]\nup = "KH7"\n',
    ):
        with pytest.raises(UserError):
            settings(bad)


def test_the_check_report_lists_the_disagreements(openear):
    from pipeline.report.check_markdown import frame_agreement_lines

    meshes, points, placed = openear
    stapes = placed["stapes_frame"]
    _, rotation, info = landmark_record.chosen_frame(points, stapes, None, SAMPLE / "landmarks.mrk.json")
    dragged = {**points, "KAR": points["KAR"] + 2.0 * rotation[2]}
    record = landmark_record.landmark_record(
        dragged, placed, meshes, {"kind": "hand-placed", "file": "x"}, frame_info=info
    )
    text = "\n".join(
        frame_agreement_lines(
            {
                "frame": record["frame"],
                "disagreement": record["disagreement"],
                "reasons": agreement.frame_credibility(record),
            }
        )
    )
    assert "## Frame and landmark agreement" in text and "reason(s) for suspicion" in text
    assert "| hand_y |" in text and "**no**" in text
    assert frame_agreement_lines(None) == []


def test_every_landmark_has_two_estimates_and_openear_alpha_is_credible(openear):
    """Issue 19 item 1: all eight landmarks carry a second estimate, in mm, against a tolerance."""
    meshes, points, placed = openear
    record = landmark_record.landmark_record(
        points, placed, meshes, {"kind": "hand-placed", "file": "landmarks.mrk.json"}
    )
    entries = record["disagreement"]["landmarks_mm"]
    assert set(entries) == set(landmarks.LABELS)
    resolution = record["disagreement"]["resolution"]
    for label, e in entries.items():
        # Each value is the distance of the two points the rules made; the tolerance its base plus the bone's edge.
        second = (
            placed["stapes_frame"][2]["footplate_centre_estimates_mm"]
            if label == "KAR"
            else np.linalg.norm(placed["points"][label] - placed["estimates"][label])
        )
        assert e["value"] == pytest.approx(second, abs=1e-12)
        bone = agreement.TOLERANCES[label][2]
        assert e["unit"] == "mm" and e["tolerance"] == pytest.approx(
            agreement.TOLERANCES[label][0] + resolution[bone]["mean_edge_mm"]
        )
        assert e["within"], (label, e)
    assert record["frame_reasons"] == []


def stray_fragment(centre, size=0.1):
    """A closed tetrahedron (outward faces) of edge about ``size`` mm at ``centre``: a segmentation island."""
    corners = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) * size / (2 * math.sqrt(2))
    faces = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    return corners + centre, faces


def test_a_stray_fragment_behind_the_incus_body_splits_ka1_and_makes_the_specimen_suspect(openear):
    """An island posterior of every incus point but close to the stapes head: the most posterior
    point (KA1's rule) jumps to it, the point farthest from both joints (its second estimate) stays on the
    short process, and the entry goes beyond its tolerance with a reason naming KA1."""
    meshes, _, placed = openear
    posterior = placed["directions"]["posterior"]
    joint = placed["estimates"]["joint_mm"]
    head = placed["estimates"]["KAS"]
    beyond = float((placed["points"]["KA1"] - head) @ posterior) + 0.8
    centre = head + beyond * posterior
    reach = lambda x: min(np.linalg.norm(x - joint), np.linalg.norm(x - head))  # noqa: E731
    assert reach(centre) + 0.1 < reach(placed["estimates"]["KA1"])  # nearer a joint than the short process' tip
    iv, i_f = meshes["incus"]
    fv, ff = stray_fragment(centre)
    broken = {**meshes, "incus": (np.vstack([iv, fv]), np.vstack([i_f, ff + len(iv)]))}
    other = landmark_rules.place(broken)
    tip = fv[np.argmax(fv @ other["directions"]["posterior"])]
    np.testing.assert_allclose(other["points"]["KA1"], tip)
    np.testing.assert_allclose(other["estimates"]["KA1"], placed["estimates"]["KA1"])
    record = landmark_record.landmark_record(other["points"], other, broken, {"kind": "placed by rules", "rules": "x"})
    entry = record["disagreement"]["landmarks_mm"]["KA1"]
    assert entry["value"] == pytest.approx(np.linalg.norm(tip - placed["estimates"]["KA1"]), abs=1e-12)
    assert not entry["within"]
    reasons = agreement.frame_credibility(record)
    assert any("KA1" in reason and reason.startswith("two estimates of the") for reason in reasons), reasons
    # The other entries did not notice the island.
    assert all(e["within"] for name, e in record["disagreement"]["landmarks_mm"].items() if name != "KA1")
