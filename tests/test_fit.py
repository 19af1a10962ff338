"""Parameter identification: targets files, the fit, its intervals, what it cannot determine, stage 06 and the CLI.

The physical truths: a model made with known factors is recovered from its
own responses (noise-free to 1e-6, the issue's 2 % with margin); with noise
drawn at the targets' own SDs the 95 % intervals cover the true factors
about 95 % of the time (a frequentist property of (J^T J)^-1, tested over
many seeded draws); a fitted stapes reproduces the stiffness it was fitted
to; a target set that does not reach a parameter names it.
"""

import json
import math
import shutil

import numpy as np
import pytest

from pipeline.stages import model
from pipeline.inference import fit, targets
from pipeline.dynamics import stability
from pipeline.core.specimen import load_specimen
from pipeline.report.fit_markdown import fit_markdown

from conftest import REPO, one_line_error

GP = REPO / "raw_ct" / "gp-seed"
HEADER = "quantity,frequency_hz,value,phase_deg,sd,unit,source\n"


@pytest.fixture(scope="module")
def gp_input(tmp_path_factory):
    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path_factory.mktemp("out"))
    return document


def synthetic_targets(model_input, frequencies=(300.0, 800.0, 1500.0, 3000.0), relative_sd=0.05, rng=None):
    """Umbo and footplate velocity per pascal (magnitude and phase) and the isolated-stapes stiffness of a model."""
    rows = [
        {
            "quantity": q,
            "frequency_hz": f,
            "value": 1.0,
            "phase_deg": 0.0,
            "sd": 1.0,
            "phase_sd_deg": None,
            "unit": "m/s/Pa",
            "source": "synthetic",
            "line": k,
        }
        for k, (q, f) in enumerate(
            (q, f) for q in ("umbo_velocity_per_pa", "footplate_velocity_per_pa") for f in frequencies
        )
    ]
    rows.append(
        {
            "quantity": "isolated_stapes_stiffness_n_per_m",
            "frequency_hz": None,
            "value": 1.0,
            "phase_deg": None,
            "sd": 1.0,
            "phase_sd_deg": None,
            "unit": "N/m",
            "source": "synthetic",
            "line": len(rows),
        }
    )
    values = targets.model_values(model_input, targets.matrices_of(model_input), rows, targets.tm_area_m2(model_input))
    for row, value in zip(rows, values):
        magnitude, phase = abs(value), math.degrees(np.angle(value))
        if rng is not None:  # noise at the stated spread: ln-normal magnitude, normal phase
            magnitude *= math.exp(relative_sd * rng.standard_normal())
            if row["phase_deg"] is not None:
                phase += math.degrees(relative_sd) * rng.standard_normal()
        row["value"], row["sd"] = magnitude, relative_sd * magnitude
        if row["phase_deg"] is not None:
            row["phase_deg"] = phase
    return rows


FREE = ["lig_annulare.stiffness", "tympanic_membrane", "lig_incudis_posterius.damping"]
TRUE = [2.0, 0.6, 1.7]


def test_noise_free_targets_recover_known_factors(gp_input):
    truth = fit.scaled_input(gp_input, fit.parse_free(FREE, gp_input), TRUE)
    result, identified = fit.identify(gp_input, synthetic_targets(truth), FREE)
    factors = [p["factor"] for p in result["parameters"]]
    np.testing.assert_allclose(factors, TRUE, rtol=1e-6)
    assert result["cost_final"] < 1e-12 < result["cost_initial"]
    assert not result["undetermined"]
    for p, true in zip(result["parameters"], TRUE):
        assert p["ci95_low"] < true < p["ci95_high"]
    # The identified model input is the initial one with exactly those entries scaled.
    by_name = {e["name"]: e for e in identified["elements"]}
    initial = {e["name"]: e for e in gp_input["elements"]}
    np.testing.assert_allclose(
        by_name["lig_annulare"]["stiffness"], 2.0 * np.asarray(initial["lig_annulare"]["stiffness"])
    )
    np.testing.assert_allclose(by_name["lig_annulare"]["damping"], initial["lig_annulare"]["damping"])
    np.testing.assert_allclose(
        by_name["tympanic_membrane"]["damping"], 0.6 * np.asarray(initial["tympanic_membrane"]["damping"])
    )
    assert result["passivity"]["not_passive"] == [] and all(result["stability"].values())


@pytest.mark.slow  # a coverage count over many noisy fits, about 12 s
def test_intervals_cover_the_truth_at_their_level(gp_input):
    truth = fit.scaled_input(gp_input, fit.parse_free(FREE, gp_input), TRUE)
    covered = total = 0
    for seed in range(20):
        rows = synthetic_targets(truth, relative_sd=0.1, rng=np.random.default_rng(seed))
        result, _ = fit.identify(gp_input, rows, FREE, n_starts=1)
        for p, true in zip(result["parameters"], TRUE):
            covered += p["ci95_low"] <= true <= p["ci95_high"]
            total += 1
    # 60 intervals at 95 %: 57 expected; fewer than 50 has probability below 1e-3 for correct intervals.
    assert covered >= 50, f"{covered} of {total} intervals cover the truth"


def test_an_unreachable_parameter_is_named(gp_input):
    truth = fit.scaled_input(gp_input, fit.parse_free(["lig_annulare.stiffness"], gp_input), [2.0])
    stiffness_only = [t for t in synthetic_targets(truth) if t["quantity"] == "isolated_stapes_stiffness_n_per_m"]
    # A static stiffness cannot see any damping: the ligament's damping is not determined.
    result, _ = fit.identify(gp_input, stiffness_only, ["lig_annulare.stiffness", "lig_annulare.damping"])
    assert [u["parameters"] for u in result["undetermined"]] == [["lig_annulare.damping"]]
    damping = result["parameters"][1]
    assert damping["ci95_low"] is None and damping["ci95_high"] is None and not damping["determined"]
    assert result["parameters"][0]["factor"] == pytest.approx(2.0, rel=1e-6)
    markdown = fit_markdown(result, "t")
    assert "Not determined by these targets: lig_annulare.damping" in markdown


def test_two_parameters_one_combination_are_named_correlated(gp_input):
    truth = fit.scaled_input(gp_input, fit.parse_free(["lig_annulare.stiffness"], gp_input), [2.0])
    one = [t for t in synthetic_targets(truth) if t["quantity"] == "isolated_stapes_stiffness_n_per_m"]
    # Annular ligament and stapedius both hold the isolated stapes: one number fixes one combination.
    result, _ = fit.identify(gp_input, one, ["lig_annulare.stiffness", "musculus_stapedius.stiffness"])
    named = {name for u in result["undetermined"] for name in u["parameters"]}
    assert "musculus_stapedius.stiffness" in named
    # Along the undetermined direction both move: neither has a bounded interval.
    assert all(p["ci95_low"] is None and not p["determined"] for p in result["parameters"])


def test_fitted_stapes_reproduces_wadas_stiffness(gp_input):
    wada = targets.read_targets(fit.shipped_targets("guinea-pig"))
    result, identified = fit.identify(gp_input, wada, ["lig_annulare.stiffness"])
    assert stability.isolated_stapes_stiffness(identified) == pytest.approx(16.0, rel=1e-6)
    assert stability.isolated_stapes_stiffness(gp_input) > 16.0 * 1.5  # the initial model is stiffer
    (p,) = result["parameters"]
    # One target, one parameter: sigma of ln f is (sd/value) / |d ln k / d ln f|, d ln k / d ln f in (0, 1].
    assert p["sigma_ln"] >= 7.0 / 16.0
    assert p["ci95_low"] < p["factor"] < p["ci95_high"]


def test_the_isolated_stapes_sees_the_annular_ligament_and_not_the_joint(gp_input):
    # Why the shipped human pair (annular ligament, incudo-stapedial joint) is identifiable: with the joint
    # removed the stapes hangs on the annular ligament alone (and the stapedius), so its stiffness is linear in
    # the annular factor when the stapedius is scaled with it, and blind to the joint's factor.
    free = fit.parse_free(
        ["lig_annulare.stiffness", "incudo_stapedial_joint.stiffness", "musculus_stapedius.stiffness"], gp_input
    )
    base = stability.isolated_stapes_stiffness(gp_input)
    for a, b in ((0.4, 1.0), (0.4, 0.06), (2.5, 20.0)):
        scaled = fit.scaled_input(gp_input, free, [a, b, a])
        assert stability.isolated_stapes_stiffness(scaled) == pytest.approx(a * base, rel=1e-12)
    # The whole chain does see the joint: its first eigenfrequency moves with it.
    from pipeline.dynamics import assembly
    from pipeline.dynamics.modes import undamped_modes

    def f1(factors):
        matrices = assembly.assemble(fit.scaled_input(gp_input, free, factors))
        return undamped_modes(matrices["M"], matrices["K"])["frequencies_hz"][0]

    assert f1([1.0, 0.06, 1.0]) < 0.95 * f1([1.0, 1.0, 1.0])


def test_shipped_human_targets_hold_two_kinds_of_measurement():
    # The human fit is asked to satisfy a frequency response and a static stiffness at once (issue 20).
    rows = targets.read_targets(fit.shipped_targets("human"))
    kinds = {row["quantity"] for row in rows}
    assert {"footplate_volume_velocity_per_pa", "isolated_stapes_stiffness_n_per_m", "first_resonance_hz"} <= kinds
    (stapes,) = [row for row in rows if row["quantity"] == "isolated_stapes_stiffness_n_per_m"]
    # "about 120 N/m" as a factor 2 either way at 95 %: 60-240 N/m, a derived spread, never an SD.
    assert stapes["value"] == 120 and stapes["sd"] == pytest.approx(120 * math.log(2) / 2, rel=2e-3)
    assert stapes["sd_kind"] == "derived" and targets.spread_label(stapes) == "derived spread"


def test_held_out_phases_are_predicted_not_fitted(gp_input):
    truth = fit.scaled_input(gp_input, fit.parse_free(["tympanic_membrane"], gp_input), [0.5])
    rows = [t for t in synthetic_targets(truth) if t["quantity"] == "umbo_velocity_per_pa"]
    fit_rows, held = targets.split_hold_out(rows, ["phase"])
    assert all(t["phase_deg"] is None for t in fit_rows) and all(t["phase_only"] for t in held)
    result, _ = fit.identify(gp_input, fit_rows, ["tympanic_membrane"], held)
    assert result["parameters"][0]["factor"] == pytest.approx(0.5, rel=1e-6)
    # The identified model is the true one, so its phases match the held-out ones.
    assert all(abs(row["z_phase"]) < 1e-6 and row["status"] == "pass" for row in result["hold_out"])


@pytest.mark.parametrize(
    "line, word",
    [
        ("stapes_speed,1000,1e-4,,1e-5,m/s/Pa,x", "unknown quantity"),
        ("footplate_velocity_per_pa,1000,1e-4,,1e-5,m/s/N,x", "does not match"),
        ("footplate_velocity_per_pa,1000,1e-4,,-1e-5,m/s/Pa,x", "sd must be positive"),
        ("footplate_velocity_per_pa,1000,nan,,1e-5,m/s/Pa,x", "not a finite number"),
        ("footplate_velocity_per_pa,,1e-4,,1e-5,m/s/Pa,x", "needs frequency_hz"),
        ("first_resonance_hz,1000,1000,,100,Hz,x", "scalar"),
        ("footplate_velocity_per_pa,1000,1e-4,,1e-5,m/s/Pa,", "source is missing"),
        ("footplate_velocity_per_pa,1000,1_0,,1e-5,m/s/Pa,x", "not a finite number"),
    ],
)
def test_bad_rows_are_refused_with_their_line(tmp_path, line, word):
    path = tmp_path / "t.csv"
    path.write_text("# a comment\n" + HEADER + "first_resonance_hz,,1049,,261,Hz,ok\n" + line + "\n")
    with pytest.raises(Exception) as error:
        targets.read_targets(path)
    assert "line 4: " in str(error.value) and word in str(error.value) and str(path) in str(error.value)


def test_shipped_targets_parse_and_cite():
    for name in ("human", "guinea-pig"):
        rows = targets.read_targets(fit.shipped_targets(name))
        assert rows and all(r["source"] for r in rows)
    human = targets.read_targets(fit.shipped_targets("human"))
    # 6.8e-5 mm^3/Pa (6.8e-14 m^3/Pa) of volume displacement, times 2 pi f: a volume velocity.
    assert human[0]["quantity"] == "footplate_volume_velocity_per_pa"
    assert human[0]["value"] == pytest.approx(2 * math.pi * 250 * 6.8e-14, rel=1e-3)


def test_fit_cli_writes_the_four_files_and_refuses_unknown_elements(cli, gp_input, tmp_path):
    model_input = tmp_path / "model_input.json"
    model_input.write_text(json.dumps(gp_input))
    out = tmp_path / "fit"
    result = cli(
        "fit",
        "--input",
        str(model_input),
        "--targets",
        str(fit.shipped_targets("guinea-pig")),
        "--free",
        "lig_annulare.stiffness",
        "-o",
        str(out),
        "--json",
    )
    assert result.status == 0
    assert sorted(p.name for p in out.iterdir()) == [
        "fit.json",
        "fit.md",
        "fit.png",
        "manifest.json",
        "model_input.json",
    ]
    assert result.json()["parameters"][0]["factor"] == pytest.approx(
        json.loads((out / "fit.json").read_text())["parameters"][0]["factor"]
    )
    bad = cli(
        "fit",
        "--input",
        str(model_input),
        "--targets",
        str(fit.shipped_targets("guinea-pig")),
        "--free",
        "lig_annulare_typo",
        "-o",
        str(tmp_path / "bad"),
    )
    one_line_error(bad, "lig_annulare_typo", "elements:")
    assert not (tmp_path / "bad").exists()


def test_stage_06_runs_the_specimen_fit(tmp_path):
    specimen = tmp_path / "gp"
    shutil.copytree(GP, specimen)
    model.run_specimen(load_specimen(specimen), tmp_path / "outputs")
    fit_dir = tmp_path / "outputs" / "gp" / "06_model" / "fit"
    document = json.loads((fit_dir / "fit.json").read_text())
    identified = json.loads((fit_dir / "model_input.json").read_text())
    assert stability.isolated_stapes_stiffness(identified) == pytest.approx(16.0, rel=1e-6)
    assert document["hold_out"] == []
    # A typo in [fit] is one line naming specimen.toml.
    toml = specimen / "specimen.toml"
    toml.write_text(toml.read_text().replace('free = ["lig_annulare.stiffness"]', 'free = "lig_annulare"'))
    with pytest.raises(Exception, match=r"\[fit\] free must be a list"):
        model.run_specimen(load_specimen(specimen), tmp_path / "outputs")


def test_model_values_are_the_frequency_response_of_the_analysis(gp_input):
    """Each response target is the analysis' own response (an independent code path), per newton and per pascal."""
    from pipeline.dynamics import assembly
    from pipeline.dynamics.response import frequency_response, output_rows

    assembled = assembly.assemble(gp_input)
    area = targets.tm_area_m2(gp_input)
    frequencies = np.array([300.0, 1000.0, 4000.0])
    response = frequency_response(
        assembled["M"],
        assembled["D"],
        assembled["K"],
        assembled["h"],
        frequencies,
        outputs=output_rows(gp_input),
        tm_area_m2=area,
    )
    for quantity, output, kind in (
        ("umbo_velocity_per_pa", "umbo", "velocity_per_Pa"),
        ("footplate_velocity_per_pa", "footplate", "velocity_per_Pa"),
        ("footplate_velocity_per_n", "footplate", "velocity_per_N"),
        ("umbo_displacement_per_n", "umbo", "displacement_per_N"),
    ):
        rows = [{"quantity": quantity, "frequency_hz": f} for f in frequencies]
        values = targets.model_values(gp_input, targets.matrices_of(gp_input), rows, area)
        np.testing.assert_allclose(values, response["outputs"][output][kind]["value"], rtol=1e-12)
    # 23.9 mm^2 of the guinea pig's eardrum: a pascal is 23.9e-6 N at the umbo.
    assert area == pytest.approx(23.9e-6)


def test_a_hold_out_is_rated_in_the_units_of_its_printed_tolerance():
    # "measured +- 2 SD" is a linear statement: a model 45 % above a target of
    # 100 +- 20 N/m lies (145 - 100) / 20 = 2.25 SD away and fails, although
    # the fit's ln residual, ln(1.45) / 0.2 = 1.86, would pass it.
    target = targets.parse_targets(
        "quantity,frequency_hz,value,phase_deg,sd,unit,source\nisolated_stapes_stiffness_n_per_m,,100,,20,N/m,a bench\n"
    )
    (row,) = fit.target_rows(np.array([145.0]), target, "hold-out")
    assert row["z_magnitude"] == pytest.approx(2.25, rel=1e-12)
    assert row["fit_residual"] == pytest.approx(math.log(1.45) / 0.2, rel=1e-12)
    assert fit.hold_out_status(row) == "fail"
    (row,) = fit.target_rows(np.array([60.0]), target, "hold-out")  # (60 - 100) / 20 = -2.0: on the edge, inside
    assert row["z_magnitude"] == pytest.approx(-2.0, rel=1e-12) and fit.hold_out_status(row) == "pass"


def test_a_derived_spread_is_printed_as_derived_never_as_an_sd():
    text = (
        "quantity,frequency_hz,value,phase_deg,sd,unit,source,sd_kind\n"
        "isolated_stapes_stiffness_n_per_m,,100,,20,N/m,a bench,derived\n"
        "first_resonance_hz,,1000,,250,Hz,a clinic,\n"
    )
    derived, measured = targets.parse_targets(text)
    assert (derived["sd_kind"], measured["sd_kind"]) == ("derived", "measured")
    rows = fit.target_rows(np.array([110.0, 900.0]), [derived, measured], "hold-out")
    for row in rows:
        row["status"] = fit.hold_out_status(row)
    from pipeline.report.check_rows import hold_out_rows

    printed = hold_out_rows({"hold_out": rows, "targets": []})
    assert "(derived spread)" in printed[0]["reference"] and "SD" not in printed[0]["reference"]
    assert printed[1]["reference"].endswith("(SD)")
    with pytest.raises(Exception, match="sd_kind 'guessed'"):
        targets.parse_targets(text.replace(",derived\n", ",guessed\n"))


def test_a_volume_velocity_target_uses_the_models_one_footplate_area(gp_input):
    # The footplate's volume velocity is its velocity times the model's footplate area, the
    # area the cochlear load uses: doubling that area doubles the model's value and leaves
    # the velocity alone; without an area the target cannot be computed.
    rows = targets.parse_targets(
        "quantity,frequency_hz,value,phase_deg,sd,unit,source\n"
        "footplate_velocity_per_pa,500,1e-5,,1e-5,m/s/Pa,x\n"
        "footplate_volume_velocity_per_pa,500,1e-10,,1e-10,m^3/s/Pa,x\n"
    )
    matrices, area = targets.matrices_of(gp_input), targets.tm_area_m2(gp_input)
    values = {}
    for plate_mm2 in (2.0, 4.0):
        model_input = {**gp_input, "acoustics": {**gp_input["acoustics"], "footplate_area_mm2": plate_mm2}}
        values[plate_mm2] = targets.model_values(model_input, matrices, rows, area)
        assert values[plate_mm2][1] == pytest.approx(values[plate_mm2][0] * plate_mm2 * 1e-6, rel=1e-12)
    assert values[2.0][0] == values[4.0][0] and values[4.0][1] == pytest.approx(2 * values[2.0][1], rel=1e-12)

    with pytest.raises(ValueError, match="footplate area"):
        targets.model_values(
            {**gp_input, "acoustics": {**gp_input["acoustics"], "footplate_area_mm2": None}}, matrices, rows, area
        )


def test_identifiability_of_many_rows_needs_no_m_by_m_matrix():
    # 200,000 residuals of 2 parameters: the full SVD would build a 200,000^2 U (298 GiB); the economy one
    # gives the same singular values and directions as the 2 x 2 normal equations.
    rng = np.random.default_rng(21)
    J = rng.normal(size=(200_000, 2)) * [1.0, 1e-3]
    result = fit.identifiability(J, ["a", "b"])
    normal = np.linalg.eigvalsh(J.T @ J)[::-1]
    np.testing.assert_allclose(np.square(result["singular_values"]), normal, rtol=1e-9)
    # Fewer rows than parameters: the null-space direction is still found, and named undetermined.
    one = fit.identifiability(np.array([[1.0, 1.0]]), ["a", "b"])
    assert one["undetermined"] and set(one["undetermined"][0]["parameters"]) == {"a", "b"}
