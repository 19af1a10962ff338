"""The specimen's verdict: credible, or suspect with a reason that names the problem.

Each kernel is checked on values whose verdict follows from the species
tables by hand (a stapes of 1.0 mm against 3.43 mm, a lever ratio of 3.39
against the human 1.3); the whole chain (stage 07's report, the summary,
``check --strict``) on gp-seed with its hand landmarks moved, where moving
KH7 away from the hinge axis changes the lever ratio by the closed form.
"""

import json
import shutil

import numpy as np
import pytest

from pipeline.anatomy import landmarks
from pipeline.anatomy.markups import read_landmarks, write_markups
from pipeline.cli import main
from pipeline.core import species
from pipeline.report import credibility
from pipeline.stages.uq import specimen_landmark_distances
from pipeline.inference.budget import default_budget, landmark_sd_mm

from conftest import GP_SEED

HUMAN = species.validation_rows("human")


def test_a_stapes_of_one_millimetre_is_suspect_with_a_derived_sd():
    # human stapes height 3.43 mm, published range 3.20-3.80: derived SD (3.80 - 3.20) / 4 = 0.15 mm,
    # so 1.0 mm is (1.0 - 3.43) / 0.15 = -16.2 SD; 3.0 mm is -2.9 SD (inside 4).
    reasons = credibility.species_range_reasons(HUMAN, {}, {"stapes": 1.0})
    assert len(reasons) == 1 and "-16.2 SD" in reasons[0] and "derived SD 0.15 mm" in reasons[0]
    assert credibility.species_range_reasons(HUMAN, {}, {"stapes": 3.0}) == []


def test_a_volume_beyond_four_published_sds_is_suspect():
    # human malleus 13.85 +- 2.15 mm^3: 4 SD reach 22.45; 22.0 is inside, 23.0 outside (+4.3 SD).
    assert credibility.species_range_reasons(HUMAN, {"malleus": 22.0}, {}) == []
    reasons = credibility.species_range_reasons(HUMAN, {"malleus": 23.0}, {})
    assert len(reasons) == 1 and "+4.3 SD" in reasons[0] and "SD 2.15 mm^3" in reasons[0]


def test_a_mesh_too_coarse_for_its_size_names_its_faces_per_mm2():
    # A 3.4 mm stapes needs 100 / 3.4^2 = 8.65 faces per mm^2: 300 faces on 10 mm^2 (30 per mm^2) pass,
    # 60 faces (6 per mm^2) do not.
    assert credibility.resolution_reasons({"stapes": {"faces": 300, "area_mm2": 10.0, "length_mm": 3.4}}) == []
    reasons = credibility.resolution_reasons({"stapes": {"faces": 60, "area_mm2": 10.0, "length_mm": 3.4}})
    assert len(reasons) == 1 and "6 faces per mm^2" in reasons[0] and "8.65" in reasons[0]


@pytest.mark.parametrize(
    "species_name, ratio, suspect",
    [
        ("human", 1.3, False),
        ("human", 3.39, True),
        ("human", 0.48, True),
        ("human", 1.57, False),
        ("guinea-pig", 2.045, False),
        ("guinea-pig", 42.8, True),
        ("human", float("inf"), True),
    ],
)
def test_lever_ratio_outside_the_plausible_range_is_suspect(species_name, ratio, suspect):
    assert bool(credibility.lever_ratio_reasons(species_name, ratio)) == suspect


def test_an_unsure_side_or_a_disagreement_makes_the_verdict_suspect():
    within = {"value": 1.0, "unit": "deg", "tolerance": 25.0, "within": True, "estimates": "a vs b"}
    beyond = {**within, "value": 34.0, "within": False}
    sure = {"status": "sure", "reason": None}
    record = {
        "disagreement": {
            "axes_deg": {"y_piston_axis": within},
            "landmarks_mm": {},
            "hand_vs_meshes": {},
            "side": sure,
            "footplate_plane_found": True,
        }
    }
    assert credibility.verdict(credibility.specimen_reasons(record, "human", HUMAN)) == {
        "status": "credible",
        "reasons": [],
    }
    record["disagreement"]["axes_deg"]["y_piston_axis"] = beyond
    reasons = credibility.specimen_reasons(record, "human", HUMAN)
    assert credibility.verdict(reasons)["status"] == "suspect" and "piston axis disagree by 34" in reasons[0]
    record["disagreement"]["axes_deg"]["y_piston_axis"] = within
    record["disagreement"]["side"] = {"status": "unsure", "reason": "ear side unsure: chirality +0.03"}
    assert credibility.specimen_reasons(record, "human", HUMAN) == ["ear side unsure: chirality +0.03"]


def test_the_budget_landmark_spread_is_the_specimens_own_disagreement():
    record = {
        "source": {"kind": "placed by rules"},
        "disagreement": {"landmarks_mm": {"KAR": {"value": 0.3}, "KH7": {"value": 0.4}, "KAS": {"value": 0.0}}},
    }
    distances = specimen_landmark_distances(record)
    assert distances == {"KAR": 0.3, "KH7": 0.4, "KAS": 0.0}
    # RMS of (0.3, 0.4, 0) is sqrt(0.25 / 3); per axis / sqrt(3): sqrt(0.25) / 3 = 1/6 mm.
    assert landmark_sd_mm(distances) == pytest.approx(1.0 / 6.0, rel=1e-12)
    hand = {**record, "source": {"kind": "hand-placed"}, "distance_to_rules_mm": {"KH4": 1.0}}
    assert specimen_landmark_distances(hand)["KH4 hand"] == 1.0
    model_input = {"elements": [], "markers": {"KH7": [0, 0, 0]}, "provenance": {}}
    spec = [
        e["spec"]
        for e in default_budget(model_input, landmark_distances_mm=distances)
        if e["spec"].startswith("landmark.")
    ]
    assert spec == ["landmark.KH7:normal_mm:0.167"]


@pytest.fixture(scope="module")
def moved_gp(tmp_path_factory):
    """gp-seed with KH7 moved by hand 3x as far from the hinge axis: lever ratio x 3, beyond the plausible 3.0."""
    root = tmp_path_factory.mktemp("spec") / "gp-seed"
    shutil.copytree(GP_SEED, root)
    points = read_landmarks(root / "landmarks.mrk.json")
    a, b = points["KH5"], points["KA1"]
    axis = (b - a) / np.linalg.norm(b - a)
    foot = a + ((points["KH7"] - a) @ axis) * axis
    before = landmarks.lever_ratio(points)["ratio"]
    points["KH7"] = foot + 3.0 * (points["KH7"] - foot)
    write_markups(root / "landmarks.mrk.json", points)
    out = tmp_path_factory.mktemp("outputs")
    assert main(["model", "--specimen", str(root), "--out-root", str(out)]) == 0
    return root, out, before


@pytest.mark.slow  # stages 05-07 twice, about 27 s
def test_moved_hand_landmarks_move_the_lever_ratio_and_make_the_specimen_suspect(moved_gp, capsys):
    root, out, before = moved_gp
    lever = json.loads((out / "gp-seed" / "06_model" / "lever_ratio.json").read_text())["ratio"]
    assert lever == pytest.approx(3.0 * before, rel=1e-9)  # L1 is the umbo's distance from the axis
    assert main(["check", "--specimen", str(root), "--out-root", str(out)]) == 0
    report = json.loads((out / "gp-seed" / "07_check" / "report.json").read_text())
    assert report["credibility"]["status"] == "suspect"
    assert "lever ratio" in report["credibility"]["reasons"][0]
    first = (out / "gp-seed" / "07_check" / "report.md").read_text().splitlines()[0]
    assert "SUSPECT: lever ratio" in first
    capsys.readouterr()
    assert main(["check", "--specimen", str(root), "--out-root", str(out), "--strict"]) == 1
    assert "is suspect (--strict): lever ratio" in capsys.readouterr().err
    assert main(["summary", "--out-root", str(out)]) == 0
    assert "SUSPECT: lever ratio" in capsys.readouterr().out


def _body_input(inertia_kg_m2, mass_kg=1e-5, umbo_m=(2e-3, 0.0, 0.0)):
    return {
        "bodies": {"MIC": {"mass": mass_kg, "center_of_mass": [0.0, 0.0, 0.0], "inertia": inertia_kg_m2}},
        "markers": {"KH7": list(umbo_m)},
    }


def test_a_body_whose_inertia_reaches_past_its_farthest_landmark_is_suspect():
    # A uniform rod of length L = 4 mm about its centre: I = m L^2 / 12 across it,
    # radius of gyration L / sqrt(12) = 1.155 mm, 0.58 of its end's 2 mm: credible.
    # A thin ring of radius 2 mm about its axis: radius of gyration 2 mm = 1.0 of
    # a landmark on the ring: no malleus-incus, suspect.
    m, L, R = 1e-5, 4e-3, 2e-3
    rod = np.diag([0.0, m * L**2 / 12, m * L**2 / 12])
    assert credibility.gyration_reasons(_body_input(rod.tolist())) == []
    ring = np.diag([m * R**2, m * R**2 / 2, m * R**2 / 2])
    (reason,) = credibility.gyration_reasons(_body_input(ring.tolist(), umbo_m=(0.0, R, 0.0)))
    assert "2 mm" in reason and "KH7" in reason


def test_the_guinea_pig_table_4_3_mic_read_as_a_second_moment_is_suspect(tmp_path):
    # Issue 20: J as printed gives radii of gyration 1.31, 2.62, 2.68 mm, the umbo 2.54 mm from the
    # centre of mass: suspect. The default reading, J / 10, divides every radius by sqrt(10) and passes.
    from pipeline.core.specimen import load_specimen
    from pipeline.stages import model

    specimen = load_specimen(GP_SEED)
    model_input, _ = model.specimen_model_input(specimen, tmp_path, readings={"mic_tensor": "second-moment"})
    (reason,) = credibility.gyration_reasons(model_input)
    assert "2.68 mm" in reason and "2.54 mm" in reason
    default, _ = model.specimen_model_input(specimen, tmp_path)
    assert default["readings"]["mic_tensor"] == "second-moment-tenth"
    assert credibility.gyration_reasons(default) == []
