"""Stage 06 for specimens: parameters, eq. 4.5, the gp-seed specimen, the model CLI."""

import json
import shutil

import numpy as np
import pytest

from pipeline.stages import model
from pipeline.dynamics import model_input
from pipeline.anatomy import earside, landmarks, markups
from pipeline.core import rigidbody
from pipeline.dynamics import assembly, excitation, parameters
from pipeline.core import seed, species
from pipeline.core.specimen import load_specimen

from conftest import REPO, SAMPLE, random_rotation

GP = REPO / "raw_ct" / "gp-seed"

#: The reference sound pressure of dB SPL, 20 uPa (ISO 80000-8), and the seed's own derivation of the
#: excitation (section 4.4): 94 dB SPL on a 23.9 mm^2 effective tympanic membrane.
P_REF = 20e-6
SEED_FORCE = np.sqrt(2) * P_REF * 10 ** (94 / 20) * 23.9e-6  # N, peak (1.0024 Pa rms on 23.9e-6 m^2)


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
    human = 6.44e-10 + 2.4e-10 + 1.625e-10 + 2.7e-11  # Table 4.5, as in test_eq_4_5_factor_from_table_4_5
    gp = 2.54e-11 + 12.37e-12 + 8e-12 + 2e-13
    factor = (1000 / 2000) ** 2 * human / gp
    assert result.status == 0 and f"{factor:.3f}" in result.out and "rounds to 6" in result.out
    assert cli("scale", "--json").json()["per_element"]["incus"] == pytest.approx(0.25 * 2.7e-11 / 2e-13)
    assert cli("scale", "--from", "mouse").status == 2


def test_human_set_is_table_4_6_times_6_and_gives_round_numbers():
    gp = {e["name"]: e for e in parameters.element_set("table-4.6")}
    human = {e["name"]: e for e in parameters.element_set("human-x6")}
    for name in gp:
        np.testing.assert_allclose(human[name]["stiffness"], 6 * np.asarray(gp[name]["stiffness"]), rtol=1e-15)
    # docs/design.md: most Table 4.6 entries times 6 are round human values.
    round_values = {
        "lig_mallei_laterale": (1, 800),
        "lig_incudis_posterius": (0, 4000),
        "incudo_stapedial_joint": (0, 2000),
        "lig_mallei_anterius": (0, 6500),
    }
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


def test_the_sine_of_a_level_has_the_level_as_its_rms():
    # dB SPL is an rms pressure: the force sine F sin(2 pi f t) that the model is
    # driven with must have the rms p_rms A over a period (sampled, not sqrt 2).
    force = parameters.force_from_spl(94, 23.9)
    t = np.arange(4096) / 4096  # one period, uniform: the mean of sin^2 is exactly 1/2
    rms = np.sqrt(np.mean((force * np.sin(2 * np.pi * t)) ** 2))
    assert rms == pytest.approx(1.0024e0 * 23.9e-6, rel=1e-4)  # 94 dB SPL is 1.0024 Pa rms
    assert rms == pytest.approx(P_REF * 10 ** (94 / 20) * 23.9e-6, rel=1e-12)


def test_spl_excitation_and_the_table_4_7_defect():
    # measured 3.3e-16 and 0 dB (2026-12-14): the same closed form; round-off floors
    assert parameters.force_from_spl(94, 23.9) == pytest.approx(SEED_FORCE, rel=1e-14)
    assert parameters.spl_from_force(0.748e-6, 23.9) == pytest.approx(
        20 * np.log10(0.748e-6 / np.sqrt(2) / 23.9e-6 / P_REF), abs=1e-12
    )
    assert parameters.spl_from_force(SEED_FORCE, 23.9) == pytest.approx(94, abs=1e-12)  # the inverse
    assert excitation.standard()["amplitude_N"] == 0.748e-6
    # The gp-seed default is the seed's own derivation, 94 dB on 23.9 mm^2, not the printed force.
    document, _ = model.specimen_model_input(load_specimen(GP), REPO / "outputs")
    assert document["excitation"]["amplitude"] == pytest.approx(SEED_FORCE, rel=1e-14)  # measured 0 (2026-12-14)


def test_markers_follow_the_stage_05_frame():
    rng = np.random.default_rng(2)
    rotation = random_rotation(rng)
    origin = rng.normal(size=3)
    points = {label: rng.normal(size=3) for label in model_input.LABELS}
    frame_document = {"origin_mm": origin.tolist(), "rotation_rows_xyz_in_mesh": rotation.tolist()}
    markers = model_input.markers_in_model_m(points, frame_document)
    for label in model_input.LABELS:
        np.testing.assert_allclose(markers[label], rotation @ (points[label] - origin) * 1e-3, atol=1e-15)
    # The lever ratio is a property of the geometry: frames and units do not change it.
    assert assembly.lever_ratio(markers)["ratio"] == pytest.approx(landmarks.lever_ratio(points)["ratio"], rel=1e-12)


def test_gp_seed_second_moment_reading_gives_a_model(tmp_path):
    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path)
    assert document["provenance"]["parameters"] == "table-4.6"
    mass_kg, inertia_kg_m2 = seed.table_4_3(mic_tensor="second-moment-tenth")["MIC"]
    assert document["bodies"]["MIC"]["mass"] == mass_kg
    # The model frame of gp-seed is Table 4.3's, so the MIC's tensor is the reading's itself.
    np.testing.assert_allclose(document["bodies"]["MIC"]["inertia"], inertia_kg_m2, rtol=1e-14, atol=0)
    result = assembly.assemble(document)
    assert np.all(np.linalg.eigvalsh(result["M"]) > 0)
    assert rigidbody.check_inertia(document["bodies"]["MIC"]["inertia"])["valid"]


def test_gp_seed_as_printed_is_refused_in_one_line(cli, tmp_path):
    specimen = tmp_path / "gp-seed"
    shutil.copytree(GP, specimen)
    toml = specimen / "specimen.toml"
    toml.write_text(toml.read_text().replace('mic_tensor = "second-moment-tenth"', 'mic_tensor = "as-printed"'))
    result = cli("model", "--specimen", specimen, "--out-root", tmp_path / "out")
    assert result.status == 2
    assert len(result.err.strip().splitlines()) == 1 and "triangle_inequality" in result.err
    assert not (tmp_path / "out" / "gp-seed" / "06_model").exists()


def test_model_cli_on_files_and_spl(cli, tmp_path):
    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path)
    source = tmp_path / "model_input.json"
    source.write_text(json.dumps(document))
    result = cli(
        "model", "--input", source, "-o", tmp_path / "model.json", "--spl-db", 94, "--tm-area-mm2", 23.9, "--json"
    )
    assert result.status == 0, result.err
    written = json.loads((tmp_path / "model.json").read_text())
    assert written["excitation"]["amplitude_N"] == pytest.approx(SEED_FORCE, rel=1e-14)  # measured 0 (2026-12-14)
    assert "94 dB SPL" in written["excitation"]["amplitude_source"]
    assert len(written["coordinates"]) == 9 and np.asarray(written["K"]).shape == (9, 9)


@pytest.mark.parametrize(
    "breakage, word",
    [
        (lambda d: d["elements"][0].update(stiffness=[1, 2, 3, 4, 5]), "stiffness"),
        (lambda d: d["elements"][0].update(body_b="incus"), "incus"),
        (lambda d: d["elements"][0].update(marker="KH9"), "KH9"),
        (lambda d: d["bodies"]["stapes"].update(mass=-1.0), "stapes"),
        (lambda d: d["bodies"]["stapes"].update(mass=float("nan")), "NaN is not a JSON number"),
    ],
)
def test_model_cli_bad_input_is_one_line(cli, tmp_path, breakage, word):
    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path)
    breakage(document)
    source = tmp_path / "model_input.json"
    source.write_text(json.dumps(document).replace("NaN", "NaN"))
    result = cli("model", "--input", source, "-o", tmp_path / "model.json")
    assert result.status == 2
    assert len(result.err.strip().splitlines()) == 1 and word in result.err
    assert not (tmp_path / "model.json").exists()


def test_openear_landmarks_give_a_plausible_human_lever_ratio():
    points = markups.read_landmarks(SAMPLE / "landmarks.mrk.json")
    ratio = landmarks.lever_ratio(points)["ratio"]
    assert 1.0 < ratio < 2.5  # human: about 1.3 (docs/design.md); the check stage compares


# --- readings, species constants, the gp-seed estimates ------------------------------------------


def gp_copy(tmp_path, replace=None, append=""):
    """A copy of gp-seed with specimen.toml edited."""
    specimen = tmp_path / "gp-seed"
    shutil.copytree(GP, specimen)
    toml = specimen / "specimen.toml"
    text = toml.read_text()
    for old, new in (replace or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    toml.write_text(text + append)
    return specimen


def test_every_reading_is_selectable_in_specimen_toml(tmp_path):
    base, _ = model.specimen_model_input(load_specimen(GP), tmp_path)
    cases = {
        'stapes_mass = "nummela"': ('stapes_mass = "as-printed"', lambda d: d["bodies"]["stapes"]["mass"] == 4.958e-6),
        'stapes_tensor = "as-printed"': (
            'stapes_tensor = "second-moment"',
            lambda d: d["bodies"]["stapes"]["inertia"][0][0] == pytest.approx(1.004e-13 + 9.26e-14),
        ),
        'annular_KRYg = "lever-arm"': (
            'annular_KRYg = "as-printed"',
            lambda d: d["elements"][6]["stiffness"][1][5] == -0.157,
        ),
        'tm_KTab = "passive"': ('tm_KTab = "as-printed"', lambda d: d["elements"][3]["stiffness"][3][4] == -1.8e-4),
        'mic_tensor = "second-moment-tenth"': (
            'mic_tensor = "second-moment"',
            lambda d: d["bodies"]["MIC"]["inertia"][0][0] == pytest.approx(1.072e-11 + 7.35e-12),
        ),
    }
    assert base["bodies"]["stapes"]["mass"] == 4.958e-7 and base["elements"][6]["stiffness"][1][5] == -1.57e-2
    for index, (old, (new, holds)) in enumerate(cases.items()):
        folder = gp_copy(tmp_path / str(index), {old: new})
        document, _ = model.specimen_model_input(load_specimen(folder), tmp_path)
        assert holds(document), new
        assert document["readings"][new.split()[0]] == "as-printed" or "second-moment" in new


@pytest.mark.parametrize(
    "edit, word",
    [
        ({'tm_KTab = "passive"': 'tm_KTab = "maybe"'}, "tm_KTab must be one of"),
        ({'tm_KTab = "passive"': 'tm_KTab = "passive"\nKRYY = "x"'}, "unknown key 'readings.KRYY'"),
        ({'ear = "right"': 'ear = "middle"'}, "ear must be"),
    ],
)
def test_bad_readings_and_sides_are_one_line_errors(cli, tmp_path, edit, word):
    folder = gp_copy(tmp_path, edit)
    result = cli("model", "--specimen", folder, "--out-root", tmp_path / "out")
    assert result.status == 2 and len(result.err.strip().splitlines()) == 1 and word in result.err
    assert not (tmp_path / "out" / "gp-seed" / "06_model").exists()


def test_gp_seed_estimates_have_the_seed_lever_and_a_piston_incus_tip():
    points = markups.read_landmarks(GP / "landmarks.mrk.json")
    assert landmarks.lever_ratio(points)["ratio"] == pytest.approx(2.045, abs=1e-4)
    axis = points["KA1"] - points["KH5"]
    axis /= np.linalg.norm(axis)
    # Velocity of the incus tip under a unit rotation about the hinge line: along the piston axis y.
    velocity = np.cross(axis, points["KAS"] - points["KH5"])
    assert abs(velocity[1]) / np.linalg.norm(velocity) == pytest.approx(1.0, abs=1e-9)
    assert earside.side_from_landmarks(points)["side"] == "right"  # the seed's ear


def test_a_human_specimen_gets_human_acoustics_and_the_cochlear_load(tmp_path):
    specimen = tmp_path / "human"
    shutil.copytree(GP, specimen)
    toml = specimen / "specimen.toml"
    toml.write_text(toml.read_text().replace('species = "guinea-pig"', 'species = "human"'))
    document, _ = model.specimen_model_input(load_specimen(specimen), tmp_path)
    assert document["acoustics"]["tm_area_effective_mm2"] == species.constant("human", "tm_area_effective_mm2") != 23.9
    cochlea = next(e for e in document["elements"] if e["name"] == "cochlea")
    assert cochlea["damping"][1] == pytest.approx(21.1e9 * (3.32e-6) ** 2, rel=1e-12)  # c = R A^2
    assert cochlea["body_b"] == "stapes" and cochlea["marker"] == "KAR" and not any(cochlea["stiffness"])
    # 60 dB SPL (the seed's usual human level) on the human effective area.
    expected = parameters.force_from_spl(60.0, species.constant("human", "tm_area_effective_mm2"))
    assert document["excitation"]["amplitude"] == pytest.approx(expected, rel=1e-12)


def test_the_cochlear_load_can_be_switched_off_and_is_absent_for_the_guinea_pig(tmp_path):
    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path)
    assert not any(e["name"] == "cochlea" for e in document["elements"])
    assert "no sourced cochlear input resistance" in document["cochlear_load"]["why_not"]
    folder = gp_copy(tmp_path, append="")
    text = (
        (folder / "specimen.toml")
        .read_text()
        .replace(
            "[model]\n",
            "[model]\ncochlear_load = true\ncochlear_resistance_pa_s_per_m3 = 2e10\nfootplate_area_mm2 = 1.0\n",
            1,
        )
    )
    (folder / "specimen.toml").write_text(text)
    given, _ = model.specimen_model_input(load_specimen(folder), tmp_path)
    assert next(e for e in given["elements"] if e["name"] == "cochlea")["damping"][1] == pytest.approx(2e10 * 1e-12)


def test_a_species_without_a_table_needs_its_tm_area(cli, tmp_path):
    folder = gp_copy(
        tmp_path,
        {'species = "guinea-pig"': 'species = "rabbit"', 'parameters = "table-4.6"': 'parameters = "table-4.6"'},
    )
    result = cli("model", "--specimen", folder, "--out-root", tmp_path / "out")
    assert result.status == 2 and "tm_area_mm2" in result.err and "rabbit" in result.err


def test_species_tables_cite_known_sources_with_quotes():
    for name in species.SPECIES:
        rows = species.validation_rows(name)
        assert rows
        for row in rows:
            record = species.sources()[row["source"]]
            assert record["quote"] and record["citation"] and record["short"]
