"""Landmarks: Slicer markups in and out, LPS/RAS, errors, lever ratio, scaling, the openear-alpha points."""

import json
import math

import numpy as np
import pytest

from pipeline.anatomy import landmarks as lm, markups
from pipeline.core.errors import UserError
from pipeline.anatomy.frame import stapes_frame
from pipeline.anatomy.landmark_rules import stapes_head
from pipeline.mesh.distance import closest_points_on_mesh
from pipeline.mesh.stl import load_mesh

from conftest import SAMPLE, box

POINTS = {label: np.array([1.25 + i, -2.5 * i + 0.125, 3.0 - 0.1 * i]) for i, label in enumerate(lm.LABELS)}
FLIP = np.array([-1.0, -1.0, 1.0])


def markups_json(points, system="LPS", **extra):
    """A hand-written markups document (as Slicer writes it)."""
    control = [
        {"id": str(i), "label": label, "position": list(map(float, xyz)), "positionStatus": "defined"}
        for i, (label, xyz) in enumerate(points.items())
    ]
    return {
        "@schema": markups.SCHEMA_URL,
        "markups": [
            {"type": "Fiducial", "coordinateSystem": system, "coordinateUnits": "mm", "controlPoints": control, **extra}
        ],
    }


def write(path, document):
    path.write_text(json.dumps(document) if not isinstance(document, str) else document, encoding="utf-8")
    return path


def fcsv(rows, system="LPS"):
    head = "# Markups fiducial file version = 4.11\n"
    if system is not None:
        head += f"# CoordinateSystem = {system}\n"
    head += "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n"
    return head + "".join(
        f"vtkMRMLMarkupsFiducialNode_{i},{row},0,0,0,1,1,1,0,{label},,\n" for i, (label, row) in enumerate(rows)
    )


def same(a, b):
    assert list(a) == list(b)
    for label in a:
        np.testing.assert_array_equal(a[label], b[label])


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("system", ["LPS", "RAS"])
def test_markups_round_trip_is_exact(tmp_path, system):
    path = tmp_path / "points.mrk.json"
    markups.write_markups(path, POINTS, coordinate_system=system, description="test")
    document = json.loads(path.read_text())
    assert document["@schema"] == markups.SCHEMA_URL
    markup = document["markups"][0]
    assert markup["type"] == "Fiducial" and markup["coordinateSystem"] == system and markup["coordinateUnits"] == "mm"
    assert [p["label"] for p in markup["controlPoints"]] == list(lm.LABELS)
    stored = np.array(markup["controlPoints"][0]["position"])
    np.testing.assert_array_equal(stored, POINTS["KH4"] * (FLIP if system == "RAS" else 1))
    same(markups.read_landmarks(path), POINTS)


@pytest.mark.parametrize("system", ["LPS", "RAS"])
def test_fcsv_round_trip_is_exact(tmp_path, system):
    path = tmp_path / "points.fcsv"
    markups.write_fcsv(path, POINTS, coordinate_system=system, descriptions={"KH7": "umbo, tip of the manubrium"})
    text = path.read_text()
    assert f"# CoordinateSystem = {system}" in text and '"umbo, tip of the manubrium"' in text
    same(markups.read_landmarks(path), POINTS)


def test_labels_written_in_fixed_order(tmp_path):
    path = tmp_path / "points.mrk.json"
    markups.write_markups(path, dict(reversed(list(POINTS.items()))))
    labels = [p["label"] for p in json.loads(path.read_text())["markups"][0]["controlPoints"]]
    assert labels == list(lm.LABELS)
    assert list(markups.read_landmarks(path)) == list(lm.LABELS)


# --------------------------------------------------------------------------- LPS and RAS


def test_ras_file_against_lps_meshes_flips_x_and_y(tmp_path):
    ras = markups.read_landmarks(
        write(tmp_path / "ras.mrk.json", markups_json(POINTS, "RAS")), mesh_coordinate_system="LPS"
    )
    lps = markups.read_landmarks(
        write(tmp_path / "lps.mrk.json", markups_json(POINTS, "LPS")), mesh_coordinate_system="LPS"
    )
    for label, xyz in POINTS.items():
        np.testing.assert_array_equal(ras[label], xyz * FLIP)
        np.testing.assert_array_equal(lps[label], xyz)
    # Against RAS meshes it is the other way round.
    np.testing.assert_array_equal(
        markups.read_landmarks(tmp_path / "ras.mrk.json", mesh_coordinate_system="RAS")["KH7"], POINTS["KH7"]
    )


@pytest.mark.parametrize("header, flipped", [("LPS", False), ("RAS", True), ("0", True), ("1", False), (None, True)])
def test_fcsv_coordinate_system_header(tmp_path, header, flipped):
    # Numeric codes of old Slicer: 0 = RAS, 1 = LPS; no header line = RAS (pre-4.11 files).
    path = write(tmp_path / "points.fcsv", fcsv([("KH7", "1.5,2.5,3.5")], system=header))
    expected = np.array([1.5, 2.5, 3.5]) * (FLIP if flipped else 1)
    np.testing.assert_array_equal(markups.read_landmarks(path)["KH7"], expected)


def test_several_markups_lists_and_micrometres(tmp_path):
    first = dict(list(POINTS.items())[:4])
    second = {label: xyz * 1000 for label, xyz in list(POINTS.items())[4:]}
    document = markups_json(first, "LPS")
    document["markups"] += markups_json(second, "RAS", coordinateUnits="um")["markups"]
    got = markups.read_landmarks(write(tmp_path / "two.mrk.json", document))
    assert list(got) == list(lm.LABELS)
    np.testing.assert_allclose(got["KH7"], POINTS["KH7"] * FLIP, rtol=1e-15)
    np.testing.assert_array_equal(got["KH4"], POINTS["KH4"])


def test_label_case_and_blanks_are_forgiven(tmp_path):
    got = markups.read_landmarks(write(tmp_path / "p.mrk.json", markups_json({" kh7 ": POINTS["KH7"]})))
    assert list(got) == ["KH7"]


# --------------------------------------------------------------------------- errors


def _doc_with(**point):
    document = markups_json({"KH7": POINTS["KH7"]})
    document["markups"][0]["controlPoints"][0].update(point)
    return document


ERRORS = [
    ("missing.mrk.json", None, "no such file"),
    ("bad.mrk.json", "{not json", r"not JSON \(line 1"),
    ("nolist.mrk.json", {"@schema": "x"}, "no 'markups' list"),
    (
        "empty.mrk.json",
        {"@schema": "x", "markups": [{"type": "Fiducial", "controlPoints": []}]},
        "holds no control points",
    ),
    ("system.mrk.json", markups_json({"KH7": [1, 2, 3]}, "XYZ"), "unknown coordinate system 'XYZ'"),
    ("units.mrk.json", markups_json({"KH7": [1, 2, 3]}, coordinateUnits="inch"), "unknown coordinate units"),
    (
        "label.mrk.json",
        markups_json({"KH9": [1, 2, 3]}),
        r"unknown landmark label 'KH9' \(known: KH4, KH5, KH6, KA1, KAS, KS2, KAR, KH7\)",
    ),
    (
        "nan.mrk.json",
        '{"markups": [{"type": "Fiducial", "controlPoints": [{"label": "KH5", "position": [1, NaN, 2]}]}]}',
        "landmark 'KH5' has a NaN",
    ),
    ("short.mrk.json", _doc_with(position=[1, 2]), "landmark 'KH7': position .* is not three numbers"),
    ("unplaced.mrk.json", _doc_with(positionStatus="undefined"), "landmark 'KH7' is not placed"),
    (
        "nopos.mrk.json",
        {"markups": [{"type": "Fiducial", "controlPoints": [{"label": "KAS"}]}]},
        "landmark 'KAS' has no position",
    ),
    ("bad.fcsv", fcsv([("KH7", "1.0,abc,3.0")]), r"bad CSV at line 4: x, y, z must be numbers"),
    ("few.fcsv", "# CoordinateSystem = LPS\nvtk_0,1.0,2.0\n", r"bad CSV at line 2: 3 fields"),
    ("empty.fcsv", fcsv([]), "holds no control points"),
    ("system.fcsv", fcsv([("KH7", "1,2,3")], system="7"), "unknown coordinate system '7'"),
    ("label.fcsv", fcsv([("F-1", "1,2,3")]), r"unknown landmark label 'F-1' \(known: KH4"),
    ("nan.fcsv", fcsv([("KA1", "nan,2,3")]), "landmark 'KA1' has a NaN"),
    ("points.txt", "KH7,1,2,3\n", "unknown landmark file type"),
]


@pytest.mark.parametrize("name, content, message", ERRORS, ids=[e[0] for e in ERRORS])
def test_errors_are_one_line_naming_the_file(tmp_path, name, content, message):
    path = tmp_path / name
    if content is not None:
        write(path, content)
    with pytest.raises(UserError, match=message) as caught:
        markups.read_landmarks(path)
    text = str(caught.value)
    assert "\n" not in text
    assert text.startswith(str(path))


def test_duplicated_label_is_named(tmp_path):
    document = markups_json({"KH5": [1, 2, 3]})
    document["markups"] += markups_json({"KH5": [4, 5, 6]}, "RAS")["markups"]
    with pytest.raises(UserError, match="landmark label 'KH5' appears more than once") as caught:
        markups.read_landmarks(write(tmp_path / "dup.mrk.json", document))
    assert str(caught.value).startswith(str(tmp_path / "dup.mrk.json")) and "\n" not in str(caught.value)
    path = write(tmp_path / "dup.fcsv", fcsv([("KA1", "1,2,3"), ("KA1", "1,2,4")]))
    with pytest.raises(UserError, match="'KA1' appears more than once"):
        markups.read_landmarks(path)


def test_require_labels_names_the_missing(tmp_path):
    path = write(tmp_path / "some.mrk.json", markups_json({"KH7": [1, 2, 3], "KAS": [0, 0, 1]}))
    points = markups.read_landmarks(path)
    markups.require_labels(points, ["KH7", "KAS"], path)
    with pytest.raises(UserError, match=r"missing landmarks: KH5, KA1 \(the file has: KAS, KH7\)") as caught:
        markups.require_labels(points, ["KH5", "KA1", "KH7"], path)
    assert str(caught.value).startswith(str(path)) and "\n" not in str(caught.value)


def test_bad_mesh_coordinate_system_is_a_caller_bug(tmp_path):
    path = write(tmp_path / "p.mrk.json", markups_json({"KH7": [1, 2, 3]}))
    with pytest.raises(ValueError, match="LPS or RAS"):
        markups.read_landmarks(path, mesh_coordinate_system="IJK")


# --------------------------------------------------------------------------- geometry


def test_lever_ratio_closed_form():
    # Axis KH5-KA1 along x; KH7 4 mm below it, KAS at distance sqrt(1 + 2^2) = sqrt(5).
    points = {
        "KH5": np.array([0.0, 0, 0]),
        "KA1": np.array([10.0, 0, 0]),
        "KH7": np.array([3.0, 0, -4.0]),
        "KAS": np.array([12.0, 1.0, -2.0]),
    }
    got = lm.lever_ratio(points)
    assert got["L1_mm"] == pytest.approx(4.0, abs=1e-14)
    assert got["L2_mm"] == pytest.approx(math.sqrt(5), abs=1e-14)
    assert got["ratio"] == pytest.approx(4 / math.sqrt(5), rel=1e-14)
    # A rigid motion changes nothing.
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    moved = {k: q @ v + np.array([5.0, -7.0, 2.0]) for k, v in points.items()}
    assert lm.lever_ratio(moved)["ratio"] == pytest.approx(got["ratio"], rel=1e-12)


def test_point_line_distance_needs_two_points():
    with pytest.raises(ValueError, match="coincide"):
        lm.point_line_distance([1, 2, 3], [0, 0, 0], [0, 0, 0])


def test_bone_length_is_the_diameter():
    vertices, _ = box(
        (3.0, 4.0, 12.0), center=(5.0, -1.0, 2.0), rotation=np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    )
    assert lm.bone_length_mm(vertices) == pytest.approx(13.0, rel=1e-14)


def test_closest_points_on_a_box():
    vertices, faces = box((2.0, 2.0, 2.0))
    query = np.array([[3.0, 0.2, -0.4], [2.0, 2.0, 2.0], [0.5, 0.0, 0.0], [0.0, 0.0, 1.0]])
    closest, distance = closest_points_on_mesh(query, vertices, faces)
    np.testing.assert_allclose(closest, [[1.0, 0.2, -0.4], [1, 1, 1], [1.0, 0, 0], [0, 0, 1.0]], atol=1e-14)
    np.testing.assert_allclose(distance, [2.0, math.sqrt(3), 0.5, 0.0], atol=1e-14)


# --------------------------------------------------------------------------- the committed openear-alpha points


@pytest.fixture(scope="module")
def openear():
    meshes = {bone: load_mesh(SAMPLE / f"{bone}.stl")[:2] for bone in ("malleus", "incus", "stapes")}
    return meshes, markups.read_landmarks(SAMPLE / "landmarks.mrk.json")


def test_openear_landmarks_complete_and_described(openear):
    _, points = openear
    assert list(points) == list(lm.LABELS)
    markups.require_labels(points, lm.LABELS)
    markup = json.loads((SAMPLE / "landmarks.mrk.json").read_text())["markups"][0]
    assert markup["coordinateSystem"] == "LPS" and markup["coordinateUnits"] == "mm"
    assert "scripts/place_landmarks.py" in markup["description"] and "not by an anatomist" in markup["description"]


def test_openear_landmarks_on_their_bones(openear):
    meshes, points = openear
    for label, xyz in points.items():
        _, distance = closest_points_on_mesh(xyz, *meshes[lm.BONE_OF_LABEL[label]])
        assert distance <= 0.05, label
    # The joint touches both bones.
    for bone in ("incus", "stapes"):
        assert closest_points_on_mesh(points["KAS"], *meshes[bone])[1] <= 0.05, bone
    origin, _, _ = stapes_frame(*meshes["stapes"], stapes_head(meshes)[0])
    assert np.linalg.norm(points["KAR"] - origin) <= 0.05


def test_openear_lever_ratio_and_anatomy(openear):
    meshes, points = openear
    ratio = lm.lever_ratio(points)
    assert math.isfinite(ratio["ratio"]) and ratio["ratio"] > 0
    assert ratio["L1_mm"] > ratio["L2_mm"] > 0  # the umbo is farther from the hinge than the incus tip
    origin, rotation, _ = stapes_frame(*meshes["stapes"], stapes_head(meshes)[0])
    model = {label: (xyz - origin) @ rotation.T for label, xyz in points.items()}
    # Model y points from the stapes head into the vestibule: everything but
    # the footplate centre lies lateral of it (y < 0), the umbo lowest along the malleus.
    assert all(model[label][1] < -2.0 for label in lm.LABELS if label != "KAR")
    assert min(model, key=lambda label: model[label][2]) == "KH7"
