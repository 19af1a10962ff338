"""Stage 06 for specimens: parameters, eq. 4.5, the gp-seed specimen, the model CLI."""

import json
import shutil

import numpy as np
import pytest

from pipeline import chain, frame, landmarks, model, parameters, rigidbody, seed
from pipeline.specimen import load_specimen

from conftest import REPO, SAMPLE, random_rotation

GP = REPO / "raw_ct" / "gp-seed"


def test_eq_4_5_factor_from_table_4_5():
    result = parameters.scale_factor("human", "guinea-pig")
    human = 6.44e-10 + 2.4e-10 + 1.625e-10 + 2.7e-11
    gp = 2.54e-11 + 12.37e-12 + 8e-12 + 2e-13
    assert result["factor"] == pytest.approx((1000 / 2000) ** 2 * human / gp, rel=1e-12)
    assert round(result["factor"], 2) == 5.84
    back = parameters.scale_factor("guinea-pig", "human")
    assert back["factor"] * result["factor"] == pytest.approx(1.0, rel=1e-12)


def test_scale_cli_prints_the_factor(cli):
    result = cli("scale", "--from", "human", "--to", "guinea-pig")
    assert result.status == 0 and "5.838" in result.out and "rounds to 6" in result.out
    assert cli("scale", "--json").json()["per_element"]["incus"] == pytest.approx(0.25 * 2.7e-11 / 2e-13)
    assert cli("scale", "--from", "mouse").status == 2


def test_human_set_is_table_4_6_times_6_and_gives_round_numbers():
    gp = {e["name"]: e for e in parameters.element_set("table-4.6")}
    human = {e["name"]: e for e in parameters.element_set("human-x6")}
    for name in gp:
        np.testing.assert_allclose(human[name]["stiffness"], 6 * np.asarray(gp[name]["stiffness"]), rtol=1e-15)
    # DESIGN.md: most Table 4.6 entries times 6 are round human values.
    round_values = {"lig_mallei_laterale": (1, 800), "lig_incudis_posterius": (0, 4000),
                    "incudo_stapedial_joint": (0, 2000), "lig_mallei_anterius": (0, 6500)}
    for name, (component, value) in round_values.items():
        assert human[name]["stiffness"][component] == pytest.approx(value, rel=2e-3)


def test_table_4_6_keeps_the_annular_ligament_as_printed():
    elements = {e["name"]: e for e in parameters.table_4_6_elements()}
    annular = np.asarray(elements["lig_annulare"]["stiffness"])
    assert annular[1, 3] == -1.51e-5 and annular[3, 1] == -2.03e-5  # not symmetric, kept so
    tm = np.asarray(elements["tympanic_membrane"]["stiffness"])
    np.testing.assert_array_equal(tm, tm.T)
    assert tm[0, 0] == pytest.approx(59.16) and tm[1, 3] == 0.25e-2  # KT11 = KTXX; "KT alpha" = KTYalpha
    assert len(elements) == 8  # the repeated lig. incudis posterius block is kept once


def test_spl_excitation_and_the_table_4_7_defect():
    assert parameters.force_from_spl(94, 23.9) == pytest.approx(2.40e-5, rel=2e-3)
    assert parameters.spl_from_force(0.748e-6, 23.9) == pytest.approx(64, abs=0.2)
    assert parameters.excitation()["amplitude"] == 0.748e-6


def test_markers_follow_the_stage_05_frame():
    rng = np.random.default_rng(2)
    rotation = random_rotation(rng)
    origin = rng.normal(size=3)
    points = {label: rng.normal(size=3) for label in chain.LABELS}
    frame_document = {"origin_mm": origin.tolist(), "rotation_rows_xyz_in_mesh": rotation.tolist()}
    markers = chain.markers_in_model_m(points, frame_document)
    for label in chain.LABELS:
        np.testing.assert_allclose(markers[label], rotation @ (points[label] - origin) * 1e-3, atol=1e-15)
    # The lever ratio is a property of the geometry: frames and units do not change it.
    assert model.lever_ratio(markers)["ratio"] == pytest.approx(landmarks.lever_ratio(points)["ratio"], rel=1e-12)


def test_gp_seed_second_moment_reading_gives_a_model(tmp_path):
    document, _ = chain.specimen_model_input(load_specimen(GP), tmp_path)
    assert document["provenance"]["parameters"] == "table-4.6"
    mass_kg, inertia_kg_m2 = seed.table_4_3("second-moment")["MIC"]
    assert document["bodies"]["MIC"]["mass"] == mass_kg
    result = model.assemble(document)
    assert np.all(np.linalg.eigvalsh(result["M"]) > 0)
    assert rigidbody.check_inertia(document["bodies"]["MIC"]["inertia"])["valid"]


def test_gp_seed_as_printed_is_refused_in_one_line(cli, tmp_path):
    specimen = tmp_path / "gp-seed"
    shutil.copytree(GP, specimen)
    toml = specimen / "specimen.toml"
    toml.write_text(toml.read_text().replace('table_4_3_reading = "second-moment"', 'table_4_3_reading = "as-printed"'))
    result = cli("model", "--specimen", specimen, "--out-root", tmp_path / "out")
    assert result.status == 2
    assert len(result.err.strip().splitlines()) == 1 and "triangle_inequality" in result.err
    assert not (tmp_path / "out" / "gp-seed" / "06_model").exists()


def test_model_cli_on_files_and_spl(cli, tmp_path):
    document, _ = chain.specimen_model_input(load_specimen(GP), tmp_path)
    source = tmp_path / "model_input.json"
    source.write_text(json.dumps(document))
    result = cli("model", "--input", source, "-o", tmp_path / "model.json", "--spl-db", 94, "--tm-area-mm2", 23.9, "--json")
    assert result.status == 0, result.err
    written = json.loads((tmp_path / "model.json").read_text())
    assert written["excitation"]["amplitude_N"] == pytest.approx(2.396e-5, rel=1e-3)
    assert "94 dB SPL" in written["excitation"]["amplitude_source"]
    assert len(written["coordinates"]) == 9 and np.asarray(written["K"]).shape == (9, 9)


@pytest.mark.parametrize("breakage, word", [
    (lambda d: d["elements"][0].update(stiffness=[1, 2, 3, 4, 5]), "stiffness"),
    (lambda d: d["elements"][0].update(body_b="incus"), "incus"),
    (lambda d: d["elements"][0].update(marker="KH9"), "KH9"),
    (lambda d: d["bodies"]["stapes"].update(mass=float("nan")), "stapes"),
])
def test_model_cli_bad_input_is_one_line(cli, tmp_path, breakage, word):
    document, _ = chain.specimen_model_input(load_specimen(GP), tmp_path)
    breakage(document)
    source = tmp_path / "model_input.json"
    source.write_text(json.dumps(document).replace("NaN", "NaN"))
    result = cli("model", "--input", source, "-o", tmp_path / "model.json")
    assert result.status == 2
    assert len(result.err.strip().splitlines()) == 1 and word in result.err
    assert not (tmp_path / "model.json").exists()


def test_openear_landmarks_give_a_plausible_human_lever_ratio():
    points = landmarks.read_landmarks(SAMPLE / "landmarks.mrk.json")
    ratio = landmarks.lever_ratio(points)["ratio"]
    assert 1.0 < ratio < 2.5  # human: about 1.3 (DESIGN.md); the check stage compares
