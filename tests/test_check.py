"""Stage 07 check: the three sections of the report, rows that can fail, and the stage on gp-seed."""

import math
import json
import shutil

import numpy as np
import pytest

from pipeline.dynamics import assembly, parameters
from pipeline.dynamics.modes import undamped_modes
from pipeline.dynamics.response import admittance_zero_crossing_hz, frequency_response, harmonic_response, output_rows
from pipeline.dynamics.summary import modal_summary
from pipeline.stages import model, check
from pipeline.core import seed
from pipeline.report import validation, check_figures, check_rows, consistency, seed_integrity
from pipeline.core.specimen import load_specimen

from conftest import REPO

GP = REPO / "raw_ct" / "gp-seed"


def rows_by_check(rows):
    return {r["check"]: r for r in rows}


def test_table_4_6_data_file_matches_the_printed_table():
    printed = seed_integrity.table_4_6_printed()
    assert printed["CH5X"] == 1083 and printed["DH5X"] == pytest.approx(25e-3)
    assert printed["KTXX"] == pytest.approx(59.16) and printed["KRaY"] == pytest.approx(-2.03e-5)
    (integrity,) = seed_integrity.table_4_6_rows()
    assert integrity["status"] == "consistent", integrity["note"]


def test_integrity_row_catches_a_changed_value(monkeypatch):
    original = seed.load_table

    def tampered(name):
        table = original(name)
        if name == "table_4_6":
            table["elements"]["lig_mallei_anterius"]["stiffness"]["CH5X"] = 1084
        return table

    monkeypatch.setattr(seed, "load_table", tampered)
    (integrity,) = seed_integrity.table_4_6_rows()
    assert integrity["status"] == "defect" and "CH5X" in integrity["note"]


def test_seed_integrity_names_every_defect_and_counts_none(tmp_path):
    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path, readings={"annular_KRYg": "as-printed"})
    rows = rows_by_check(seed_integrity.seed_rows(document))
    assert all(r["section"] == "seed integrity" and not r["counted"] for r in rows.values())
    defects = {name for name, r in rows.items() if r["status"] == "defect"}
    assert defects == {
        "Table 4.3 MIC tensor as printed is a rigid body",
        "Table 4.3 stapes mass / MIC mass as printed",
        "Table 4.6 tympanic membrane 6x6 as printed is passive",
        "Table 4.6 annular ligament (y, alpha, gamma) as printed is passive",
        "isolated stapes with KRYg as printed is statically stable (this geometry)",
        "Table 4.7 amplitude against 94 dB SPL on 23.9 mm^2",
    }
    assert rows["Table 4.3 stapes tensor as printed is a rigid body"]["status"] == "consistent"
    assert "triangle_inequality" in rows["Table 4.3 MIC tensor as printed is a rigid body"]["note"]


def test_tm_passive_interval_is_where_the_smallest_eigenvalue_changes_sign():
    low, high = seed_integrity.tm_passive_interval()
    assert low < -1.8e-5 < high < 1.8e-4  # the 'passive' reading inside, the printed value outside
    element = next(e for e in parameters.table_4_6_elements() if e["name"] == "tympanic_membrane")
    matrix = np.asarray(element["stiffness"], dtype=float)

    def lowest(value):
        m = matrix.copy()
        m[3, 4] = m[4, 3] = value
        return np.linalg.eigvalsh(m).min()

    assert lowest(low) >= 0 and lowest(high) >= 0
    assert lowest(low - 2e-7) < 0 and lowest(high + 2e-7) < 0


def test_power_balance_of_a_one_dof_oscillator_is_the_closed_form():
    # m x'' + c x' + k x = a sin(w t): power in = c w^2 |X|^2 / 2 exactly; the check's residual is rounding.
    M, D, K = np.array([[2e-6]]), np.array([[3e-3]]), np.array([[50.0]])
    assert consistency.power_balance(M, D, K, np.array([1e-6]), 700.0) < 1e-12


def test_power_balance_counts_the_work_of_a_circulatory_stiffness():
    rng = np.random.default_rng(3)
    n = 4
    A = rng.normal(size=(n, n))
    M = A @ A.T + n * np.eye(n)
    K = 1e3 * (np.eye(n) + 0.3 * rng.normal(size=(n, n)))  # not symmetric
    D = 0.2 * np.eye(n)
    h = rng.normal(size=n)
    assert consistency.power_balance(M, D, K, h, 3.0) < 1e-10
    # Leaving the circulatory work out breaks the balance: the check can fail.
    Q = harmonic_response(M, D, K, h, [3.0])[0]
    w = 2 * np.pi * 3.0
    power_in = 0.5 * np.real(np.conj(1j * w * Q) @ h)
    dissipated = 0.5 * w**2 * np.real(np.conj(Q) @ D @ Q)
    assert abs(power_in - dissipated) / abs(power_in) > 1e-3


def test_mirror_row_fails_when_the_elements_are_not_mirrored(tmp_path):
    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path)
    mirrored = consistency.mirrored_input(document)
    half = {**mirrored, "elements": document["elements"]}  # geometry mirrored, matrices not
    ours = undamped_modes(*(assembly.assemble(document)[k] for k in ("M", "K")))["frequencies_hz"]
    theirs = undamped_modes(*(assembly.assemble(half)[k] for k in ("M", "K")))["frequencies_hz"]
    assert np.max(np.abs(theirs / ours - 1)) > 1e-3
    whole = undamped_modes(*(assembly.assemble(mirrored)[k] for k in ("M", "K")))["frequencies_hz"]
    np.testing.assert_allclose(whole, ours, rtol=1e-12)


@pytest.fixture(scope="module")
def gp_report(tmp_path_factory):
    from pipeline.cli import main

    out = tmp_path_factory.mktemp("outputs")
    assert main(["model", "--specimen", str(GP), "--out-root", str(out)]) == 0
    assert main(["check", "--specimen", str(GP), "--out-root", str(out)]) == 0
    return out, json.loads((out / "gp-seed" / "07_check" / "report.json").read_text())


def test_check_stage_on_gp_seed_has_three_sections(gp_report):
    out, report = gp_report
    sections = {r["section"] for r in report["rows"]}
    assert sections == set(check_rows.SECTIONS)
    physical = [r for r in report["rows"] if r["section"] == "physical validation"]
    # Guinea-pig references only: Wada's stapes stiffness, never a human measurement.
    keys = {r["source_key"] for r in physical}
    assert "wada_2001" in keys and not keys & {"aibara_2001", "ivanovic_2024", "valvik_1994"}
    # Every counted row prints its tolerance and can fail; no seed constant is counted.
    for r in physical:
        if r["counted"]:
            assert r["tolerance"] and r["status"] in ("pass", "warn", "fail")
    assert report["counts"]["numerical consistency"]["fail"] == 0
    folder = out / "gp-seed" / "07_check"
    for name in ("report.md", "bode.png", "time_response.png", "mode_1.gif", "mode_2.gif", "mode_3.gif"):
        assert (folder / name).is_file(), name
    text = (folder / "report.md").read_text()
    for heading in (
        "## Physical validation",
        "## Numerical consistency",
        "## Seed integrity",
        "## Readings",
        "## Bodies",
    ):
        assert heading in text


def test_gp_seed_report_says_why_mode_1_is_not_the_hinge(gp_report):
    """The seed's ideal mode 1, the MIC turning about KH5-KA1 with the stapes following the incus tip in piston, built
    here from rigid-body kinematics (dr = u x (P - KH5)): its Rayleigh quotient lies above the model's second undamped
    frequency, so by Rayleigh-Ritz mode 1 cannot be that motion, and the report must say so and why."""
    out, report = gp_report
    model_input = json.loads((out / "gp-seed" / "06_model" / "model_input.json").read_text())
    document = json.loads((out / "gp-seed" / "06_model" / "model.json").read_text())
    markers = {k: np.asarray(v, dtype=float) for k, v in model_input["markers"].items()}
    u = (markers["KA1"] - markers["KH5"]) / np.linalg.norm(markers["KA1"] - markers["KH5"])
    centre = np.asarray(model_input["bodies"]["MIC"]["center_of_mass"], dtype=float)
    motion = np.concatenate(
        [np.cross(u, centre - markers["KH5"]), u, [np.cross(u, markers["KAS"] - markers["KH5"])[1], 0.0, 0.0]]
    )
    M, K = np.asarray(document["M"]), np.asarray(document["K"])
    hinge_hz = np.sqrt(motion @ (K + K.T) / 2 @ motion / (motion @ M @ motion)) / (2 * np.pi)
    undamped_hz = np.sqrt(np.sort(np.linalg.eigvals(np.linalg.solve(M, (K + K.T) / 2)).real)) / (2 * np.pi)
    assert hinge_hz > undamped_hz[1]  # the physics of gp-seed's model, not the report's words
    mode_1 = next(r for r in report["rows"] if r["check"] == "mode 1 type")
    assert mode_1["status"] == "info" and not mode_1["counted"]  # the seed's model is no measurement
    assert "would be fail" in mode_1["note"]
    explanation = report["mode_1_explanation"]
    assert "Rayleigh quotient" in explanation and f"{hinge_hz:.0f} Hz" in explanation


def test_gp_seed_lists_each_reading_with_its_as_printed_model(gp_report):
    _, report = gp_report
    readings = report["readings"]
    others = {
        f"{key}.{option}"
        for key, reading in seed.READINGS.items()
        for option in reading.options
        if option not in (reading.default, "as-printed")
    }
    assert others == {"mic_tensor.second-moment", "stapes_tensor.second-moment"}
    assert set(readings) == set(seed.READINGS) | {"all-as-printed", "parameters-other-ear"} | others
    # The MIC's earlier reading, J as printed, reaches past the umbo: its variant says so beside the used one.
    radius_mm, reach_mm = readings["mic_tensor.second-moment"]["as_printed"]["mic_gyration_mm"]
    assert radius_mm > 0.8 * reach_mm
    radius_mm, reach_mm = readings["all-as-printed"]["as_printed"]["mic_gyration_mm"]  # the MIC kept as used
    assert radius_mm <= 0.8 * reach_mm
    # The other ear's parameters change the model: the side is no detail.
    other = readings["parameters-other-ear"]["as_printed"]["first_three_frequencies_hz"]
    assert abs(other[0] / report["first_three_frequencies_hz"][0] - 1) > 1e-3
    assert "not that of a rigid body" in readings["mic_tensor"]["refused"]
    assert readings["annular_KRYg"]["as_printed"]["isolated_stapes_stable"] is False
    assert "tympanic_membrane stiffness" in readings["tm_KTab"]["as_printed"]["not_passive"]
    assert report["cochlear_load"]["included"] is False and "guinea-pig" in report["cochlear_load"]["why_not"]


def _no_figures(*args):
    """Stands in for check._figures where a test is about exit status (the figures take 4 of its 5 s)."""


def test_a_failing_numerical_row_exits_1_after_writing(cli, monkeypatch, tmp_path):
    monkeypatch.setattr(consistency, "STEADY_RTOL", -1.0)  # every time-response row now fails: a real failure
    monkeypatch.setattr(check, "_figures", _no_figures)
    out = tmp_path / "outputs"
    assert cli("model", "--specimen", GP, "--out-root", out).status == 0
    result = cli("check", "--specimen", GP, "--out-root", out)
    assert result.status == 1 and "numerical-consistency" in result.err
    report = json.loads((out / "gp-seed" / "07_check" / "report.json").read_text())
    assert report["numerical_failures"] == 2  # written, with the failures in it


def test_strict_exits_1_on_a_physical_failure_and_plain_check_does_not(cli, gp_report, tmp_path, monkeypatch):
    monkeypatch.setattr(check, "_figures", _no_figures)  # the fixture's check drew them
    _, report = gp_report
    assert report["physical_failures"] > 0  # gp-seed fails Wada's stiffness (see the report)
    out = tmp_path / "outputs"  # the fixture's plain check exited 0 on the same failures
    # gp-seed is also suspect (its Table 4.3 MIC inertia), which --strict reports first: set that
    # reason aside here, where the physical failure's exit is the subject.
    from pipeline.report import credibility

    monkeypatch.setattr(credibility, "gyration_reasons", lambda model_input, **_: [])
    assert cli("model", "--specimen", GP, "--out-root", out).status == 0
    strict = cli("check", "--specimen", GP, "--out-root", out, "--strict")
    assert strict.status == 1 and "physical-validation" in strict.err


def test_summary_lists_the_failing_physical_rows(cli, gp_report):
    out, report = gp_report
    summary = cli("summary", "--out-root", out)
    failed = [r["check"] for r in report["rows"] if r["section"] == "physical validation" and r["status"] == "fail"]
    assert summary.status == 0 and "gp-seed" in summary.out
    assert all(name in summary.out for name in failed)


def test_analyze_cli_matches_an_independent_eigensolve_and_reports_passivity(cli, tmp_path):
    import scipy.linalg

    out = tmp_path / "outputs"
    assert cli("model", "--specimen", GP, "--out-root", out).status == 0
    model_path = out / "gp-seed" / "06_model" / "model.json"
    result = cli("analyze", model_path, "--json")
    assert result.status == 0, result.err
    document = json.loads(model_path.read_text())
    w2 = scipy.linalg.eigvals(np.linalg.solve(document["M"], document["K"]))
    expected = np.sort(np.sqrt(np.abs(w2)) / (2 * np.pi))
    # measured 8e-12 (2026-12-14); two LAPACK paths (eig of M^-1 K against the pencil): a margin (12x) for other platforms
    np.testing.assert_allclose(result.json()["undamped_frequencies_hz"], expected, rtol=1e-10)
    summary = result.json()
    assert summary["passivity"]["elements"]["tympanic_membrane"]["stiffness"]["passive"] is True
    assert summary["static_stability"]["isolated_stapes"]["stable"] is True
    assert "min_eigenvalue" in summary["passivity"]["K"]


def test_a_model_that_is_not_passive_is_said_so_in_one_line(cli, tmp_path):
    specimen = tmp_path / "gp-seed"
    shutil.copytree(GP, specimen)
    toml = specimen / "specimen.toml"
    toml.write_text(toml.read_text().replace('tm_KTab = "passive"', 'tm_KTab = "as-printed"'))
    result = cli("model", "--specimen", specimen, "--out-root", tmp_path / "out")
    assert result.status == 0
    lines = [line for line in result.err.splitlines() if "not passive" in line]
    assert len(lines) == 1 and "tympanic_membrane stiffness" in lines[0]
    analyzed = cli("analyze", tmp_path / "out" / "gp-seed" / "06_model" / "model.json", "--json")
    assert analyzed.json()["passivity"]["elements"]["tympanic_membrane"]["stiffness"]["passive"] is False
    assert "not passive" in analyzed.err


def test_validation_rates_by_the_reference_spread():
    row = {"tolerance": "sd", "mean": 10.0, "sd": 1.0}
    assert validation.rate(row, 11.9)[0] == "pass" and validation.rate(row, 12.1)[0] == "fail"
    row = {"tolerance": "db", "mean": 1.0, "spread_db": 10.0}
    assert validation.rate(row, 3.0)[0] == "pass" and validation.rate(row, 3.3)[0] == "fail"
    row = {"tolerance": "deg", "mean": 170.0, "spread_deg": 15.0}
    assert validation.rate(row, -178.0)[0] == "pass"  # 12 degrees away across the wrap
    row = {"tolerance": "range", "low": 1.6, "high": 5.45}
    assert validation.rate(row, 5.5)[0] == "fail" and validation.rate(row, 1.6)[0] == "pass"
    assert validation.rate({"tolerance": "none", "mean": 2.0}, 3.0)[0] == "info"


def test_admittance_zero_crossing_of_a_one_dof_oscillator_is_its_natural_frequency():
    m, c, k = 2e-6, 1e-3, 80.0
    f = np.geomspace(100, 20000, 4000)
    w = 2 * np.pi * f
    velocity = 1j * w / (k - w**2 * m + 1j * w * c)
    crossing = admittance_zero_crossing_hz(f, np.degrees(np.angle(velocity)))
    assert crossing == pytest.approx(
        np.sqrt(k / m) / (2 * np.pi), rel=1e-7
    )  # log-f interpolation: measured 4.1e-8 (2026-12-14)


# --- the model's side of the validation rows, against independent derivations ------------------------


@pytest.fixture(scope="module")
def human_gp_geometry(tmp_path_factory):
    """gp-seed's geometry as a human specimen: human acoustics and cochlear load, the table-4.3 bodies."""
    folder = tmp_path_factory.mktemp("human") / "human"
    shutil.copytree(GP, folder)
    toml = folder / "specimen.toml"
    toml.write_text(
        toml.read_text()
        .replace('species = "guinea-pig"', 'species = "human"')
        .replace('parameters = "table-4.6"', 'parameters = "human-x6"')
    )
    document, _ = model.specimen_model_input(load_specimen(folder), folder)
    assembled = assembly.assemble(document)
    return document, assembled


def test_stapes_velocity_per_pascal_uses_the_species_area_and_leads_the_pressure(human_gp_geometry):
    document, assembled = human_gp_geometry
    M, D, K, h = (assembled[k] for k in ("M", "D", "K", "h"))
    area = 56.44e-6  # the human effective area, as human.toml derives it
    context = {"model_input": document, "model_document": assembled}
    row = {"quantity": "stapes_velocity_per_pa", "frequency_hz": 1000.0}
    q = np.linalg.solve(K - (2 * np.pi * 1e3) ** 2 * M + 2j * np.pi * 1e3 * D, h / np.linalg.norm(h[:3]))
    footplate = (
        assembly.body_point_jacobian(
            "stapes", document["bodies"]["stapes"]["center_of_mass"], document["markers"]["KAR"]
        )[1]
        @ q
    )
    expected = abs(2j * np.pi * 1e3 * footplate * area)
    assert validation.model_value(row, context)[0] == pytest.approx(expected, rel=1e-9)
    # Far below resonance the chain is a spring: velocity leads the pressure by 90 degrees.
    phase, _ = validation.model_value({"quantity": "stapes_velocity_phase_deg", "frequency_hz": 5.0}, context)
    assert phase == pytest.approx(90.0, abs=1.0)  # measured 0.39 deg (2026-12-14)


def test_the_tympanometric_crossing_is_where_the_umbo_admittance_is_real(human_gp_geometry):
    document, assembled = human_gp_geometry
    M, D, K, h = (assembled[k] for k in ("M", "D", "K", "h"))
    response = frequency_response(M, D, K, h, outputs=output_rows(document), tm_area_m2=56.44e-6)
    crossing, _ = validation.model_value(
        {"quantity": "tympanometric_resonance_hz"},
        {"model_input": document, "model_document": assembled, "response": response},
    )
    w = 2 * np.pi * crossing
    q = np.linalg.solve(K - w**2 * M + 1j * w * D, h / np.linalg.norm(h[:3]))
    umbo = (
        assembly.body_point_jacobian("MIC", document["bodies"]["MIC"]["center_of_mass"], document["markers"]["KH7"])[1]
        @ q
    )
    assert abs(np.degrees(np.angle(1j * w * umbo))) < 1.0  # velocity in phase with the force: a real admittance


def test_nummela_regression_is_the_published_one():
    assert validation.nummela_stapes_share(1.0) == 0.054
    assert validation.nummela_stapes_share(5.738) == pytest.approx(0.054 * 5.738**-0.007, rel=1e-12)


def test_only_measurements_are_counted(gp_report):
    _, report = gp_report
    counted = [r for r in report["rows"] if r["section"] == "physical validation" and r["counted"]]
    assert counted and all(r.get("source_key") for r in counted)  # no law of physics, no seed statement counted
    keys = {r["source_key"] for r in counted}
    assert "seed" not in keys


def test_overdamped_motions_are_no_modes():
    # Two masses, one so heavily damped that its pole pair is real: it must not be "mode 1".
    M = np.diag([1e-6, 1e-6])
    K = np.diag([40.0, 160.0])
    D = np.diag([1.0, 1e-4])  # the first far beyond critical (2 sqrt(k m) = 0.013)
    summary = modal_summary(M, D, K)
    oscillatory = validation.oscillatory_modes(summary)
    assert len(oscillatory) == 1 and oscillatory[0]["natural_frequency_hz"] == pytest.approx(
        np.sqrt(160 / 1e-6) / (2 * np.pi), rel=1e-3
    )
    assert any(m["kind"] == "real" for m in summary["modes"])


def test_gp_seed_assumptions_are_its_model_inputs_with_their_sources(tmp_path):
    import tomllib

    from pipeline.report.assumptions import assumptions

    specimen = load_specimen(GP)
    document, _ = model.specimen_model_input(specimen, tmp_path)
    variants, _ = model.reading_variants(specimen, document, tmp_path)
    rows = {row["name"]: row for row in assumptions(document, variants)}
    table = tomllib.loads((REPO / "pipeline" / "core" / "species_data" / "guinea-pig.toml").read_text())["constants"]
    area_mm2, level_db = table["tm_area_effective_mm2"]["value"], table["default_spl_db"]["value"]
    assert rows["effective tympanic-membrane area"]["value"] == area_mm2 == 23.9  # the seed's reference [5]
    assert rows["parameter set"]["value"] == "table-4.6" and rows["factor on Table 4.6"]["value"] == 1.0
    assert rows["footplate area"]["value"] is None and rows["cochlear input resistance"]["value"] is None
    assert "no sourced cochlear input resistance" in rows["cochlear input resistance"]["source"]
    # 94 dB SPL: p_rms = 20 uPa x 10^4.7 = 1.002 Pa; the sine's peak is sqrt(2) p_rms; F = peak x A.
    rms_pa = 20e-6 * 10 ** (level_db / 20)
    assert rows["pressure (rms)"]["value"] == pytest.approx(rms_pa, rel=1e-14)
    assert rows["pressure amplitude (peak)"]["value"] == pytest.approx(np.sqrt(2) * rms_pa, rel=1e-14)
    assert "rms" in rows["pressure (rms)"]["source"]
    assert rows["excitation force amplitude (peak)"]["value"] == pytest.approx(
        np.sqrt(2) * rms_pa * area_mm2 * 1e-6, rel=1e-14
    )
    assert "along +y" in rows["excitation force amplitude (peak)"]["source"]
    # Bodies from the seed's Table 4.3: no densities, and its three readings apply (the stapes mass one digit less).
    assert not any("density" in name for name in rows)
    assert (
        rows["reading: Table 4.3 stapes mass"]["value"] == 4.958e-7
        and rows["reading: Table 4.3 stapes mass"]["unit"] == "kg"
    )
    assert rows["reading: Table 4.3 MIC tensor"]["value"] == "second-moment-tenth"
    assert all(set(row) == {"name", "value", "unit", "source"} and row["source"] for row in rows.values())


def test_a_small_sample_is_rated_by_its_t_prediction_interval():
    # Mean and SD from n = 3 ears: one more ear lies within mean +- t(0.975, 2)
    # sqrt(1 + 1/3) SD with 95 % probability; for 2 degrees of freedom the t
    # quantile is closed-form, (2p - 1) / sqrt(2 p (1 - p)) = 4.303, so the band
    # is 4.97 SD, where "mean +- 2 SD" would fail an ordinary ear 3 SD away.
    from pipeline.report import validation

    p = 0.975
    expected = (2 * p - 1) / math.sqrt(2 * p * (1 - p)) * math.sqrt(1 + 1 / 3)
    small = {"tolerance": "sd", "mean": 100.0, "sd": 10.0, "n": 3}
    assert validation.band_sds(small) == pytest.approx(expected, rel=1e-12)
    assert validation.rate(small, 130.0)[0] == "pass" and validation.rate(small, 150.0)[0] == "fail"
    unknown = {"tolerance": "sd", "mean": 100.0, "sd": 10.0}
    assert validation.band_sds(unknown) == 2.0 and validation.rate(unknown, 130.0)[0] == "fail"
    assert "n = 3" in validation.reference_text(small) and "n = 3" in validation.tolerance_text(small)
    assert "n not given" in validation.reference_text(unknown)
    # Large n: the interval tends to the normal's 1.96 SD.
    assert validation.band_sds({**small, "n": 10_000}) == pytest.approx(1.96, abs=2e-3)


def test_the_headline_energy_shares_are_whole_and_the_peak_sits_in_its_band(gp_report):
    # Energy is conserved in the split: the kinetic shares of each mode (M is
    # block-diagonal by motion) and the strain shares over the elements each sum
    # to 1; the peak lies inside its half-power band, and Q is f / bandwidth.
    out, report = gp_report
    block = report["headline"]
    assert len(block["modes"]) == 3
    for mode in block["modes"]:
        assert sum(mode["kinetic"].values()) == pytest.approx(1.0, abs=1e-12)
        assert sum(mode["strain"].values()) == pytest.approx(1.0, abs=1e-12)
        assert mode["largest_strain"] == max(mode["strain"], key=mode["strain"].get)
    peak = block["footplate_velocity_peak"]
    assert peak["per"] == "Pa" and peak["low_hz"] < peak["peak_hz"] < peak["high_hz"]
    assert peak["q"] == pytest.approx(peak["peak_hz"] / (peak["high_hz"] - peak["low_hz"]), rel=1e-12)
    text = (out / "gp-seed" / "07_check" / "report.md").read_text()
    assert "- Driven resonance: footplate-velocity peak" in text and "Mode 1 (" in text


def test_the_bode_references_of_a_volume_velocity_target_are_over_the_models_footplate_area():
    # A footplate volume velocity U' (m^3/s/Pa) is drawn as U' / A_fp on the velocity panel,
    # with A_fp the model's one footplate area; its band is measured +- 2 spreads.
    identification = {
        "targets": [
            {
                "quantity": "footplate_volume_velocity_per_pa",
                "frequency_hz": 250.0,
                "target": "footplate volume velocity at 250 Hz",
                "measured": 1.0e-10,
                "sd": 2.0e-11,
                "sd_kind": "derived",
                "used_for": "fit",
            }
        ],
        "hold_out": [
            {
                "quantity": "first_resonance_hz",
                "frequency_hz": None,
                "target": "resonance",
                "measured": 1000.0,
                "sd": 200.0,
                "used_for": "hold-out",
            }
        ],
    }
    (point,) = check_figures.target_points(identification, {"acoustics": {"footplate_area_mm2": 2.5}})
    assert point["value"] == pytest.approx(1.0e-10 / 2.5e-6, rel=1e-12)
    assert point["high"] - point["value"] == pytest.approx(2 * 2.0e-11 / 2.5e-6, rel=1e-12)
    assert "derived spread" in point["label"] and point["unit"] == "m/(s*Pa)"
