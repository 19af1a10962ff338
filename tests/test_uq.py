"""Uncertainty and sensitivity: the batched kernel against the stage functions, Sobol indices against known ones.

The physical and statistical truths: the batched assembly and eigenproblems
give what the stages give sample by sample (and agree with 40-digit
arithmetic where the stage's QZ is the less accurate); an undamped frequency
does not depend on damping, so its Sobol indices of damping inputs vanish;
a frequency that is sqrt(stiffness factor / mass factor) has the closed-form
indices of a product of two lognormals; quantiles are those of a plain loop
over the same samples; a seeded run is byte-identical, whatever order its
chunks run in; the two-density bodies are linear in the densities and the
interpolation in f is exact at its nodes and measured between them.
"""

import math

import numpy as np
import pytest

from pipeline.dynamics import assembly
from pipeline.dynamics.classification import classify_mode
from pipeline.dynamics.modes import damped_modes, undamped_modes
from pipeline.dynamics.response import frequency_response, output_rows
from pipeline.stages import model, uq
from pipeline.core import files
from pipeline.inference import batched, layer_bodies, mode_types, readings, sampling, specs, uncertainty
from pipeline.core.specimen import load_specimen
from pipeline.report import uq_markdown

from conftest import REPO, one_line_error

GP = REPO / "raw_ct" / "gp-seed"


@pytest.fixture(scope="module")
def gp_input(tmp_path_factory):
    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path_factory.mktemp("out"))
    return document


def broad_budget(model_input):
    """Every kind of input the seed's model takes (no layer splits)."""
    texts = [f"{e['name']}.stiffness:lognormal:0.3" for e in model_input["elements"]]
    texts += [f"{e['name']}.damping:uniform:0.5:2" for e in model_input["elements"][:3]]
    texts += [f"landmark.{m}:normal_mm:0.1" for m in model_input["markers"]]
    texts += [
        "body.MIC.center:normal_mm:0.1",
        "body.stapes.mass:lognormal:0.2",
        "body.MIC.inertia:lognormal:0.1",
        "reading.stapes_mass:choice",
        "reading.annular_KRYg:choice:lever-arm=0.3,as-printed=0.7",
        "reading.tm_KTab:choice",
        "reading.stapes_tensor:choice",
    ]
    return specs.parse_specs(texts, model_input)


def test_batched_evaluation_equals_the_stage_functions(gp_input):
    inputs = broad_budget(gp_input)
    evaluator = batched.Evaluator(gp_input, inputs)
    u = sampling.monte_carlo_u(16, sum(r["dim"] for r in inputs), 11, 0)
    values = sampling.physical_values(inputs, u)
    batch = evaluator.evaluate(values)
    worst = {"f": 0.0, "zeta": 0.0, "response": 0.0, "lever": 0.0}
    for s in range(len(u)):
        document = evaluator.sample_input(values, s)
        assembled = assembly.assemble(document)
        M, D, K, h = (assembled[k] for k in ("M", "D", "K", "h"))
        frequencies = undamped_modes(M, K)["frequencies_hz"][:3]
        damped = damped_modes(M, D, K)
        oscillatory = [k for k, kind in enumerate(damped["kinds"]) if kind == "oscillatory"]
        response = frequency_response(
            M, D, K, h, evaluator.frequencies_hz, outputs=output_rows(document), tm_area_m2=evaluator.tm_area_m2
        )
        for k in range(3):
            worst["f"] = max(worst["f"], abs(batch[f"f{k + 1}_hz"][s] / frequencies[k] - 1))
            worst["zeta"] = max(
                worst["zeta"], abs(batch[f"damping_ratio_{k + 1}"][s] / damped["damping_ratios"][oscillatory[k]] - 1)
            )
        for point in ("umbo", "footplate"):
            magnitude = response["outputs"][point]["velocity_per_Pa"]["magnitude"]
            worst["response"] = max(
                worst["response"],
                np.max(np.abs(batch[f"{point}_band"][s] / magnitude[1:] - 1)),
                abs(batch[f"{point}_velocity_1khz_db"][s] - 20 * np.log10(magnitude[0])),
            )
        worst["lever"] = max(
            worst["lever"], abs(batch["lever_ratio"][s] / assembly.lever_ratio(document["markers"])["ratio"] - 1)
        )
        label = classify_mode(damped["shapes"][oscillatory[0]], document)["label"]
        assert mode_types.mode_type_label(batch["mode_1_type"][s]) == mode_types.coarse_mode_type(label)
    # The stage's QZ (scipy.linalg.eig(K, M) on the unscaled pencil) errs by a few 1e-10 on these models.
    assert worst["f"] < 1e-9
    assert max(worst["zeta"], worst["response"], worst["lever"]) < 1e-10, worst


def test_batched_frequencies_agree_with_40_digits(gp_input):
    mpmath = pytest.importorskip("mpmath")
    inputs = broad_budget(gp_input)
    evaluator = batched.Evaluator(gp_input, inputs)
    values = sampling.physical_values(inputs, sampling.monte_carlo_u(4, sum(r["dim"] for r in inputs), 5, 0))
    batch = evaluator.evaluate(values, damped=False)
    mpmath.mp.dps = 40
    for s in range(2):
        assembled = assembly.assemble(evaluator.sample_input(values, s))
        w2 = mpmath.eig(
            mpmath.inverse(mpmath.matrix(assembled["M"].tolist())) * mpmath.matrix(assembled["K"].tolist()),
            left=False,
            right=False,
        )
        exact = sorted(float(mpmath.sqrt(abs(v)) / (2 * mpmath.pi)) for v in w2)[:3]
        for k in range(3):
            assert abs(batch[f"f{k + 1}_hz"][s] / exact[k] - 1) < 1e-12


def test_saltelli_design_is_salibs(gp_input):
    inputs = specs.parse_specs(
        ["lig_annulare.stiffness:lognormal:0.3", "landmark.KH5:normal_mm:0.1", "reading.stapes_mass:choice"], gp_input
    )
    assert np.array_equal(sampling.saltelli_u(inputs, 32, 7), sampling.saltelli_u_salib(inputs, 32, 7))


def test_damping_leaves_undamped_frequencies_without_sensitivity(gp_input):
    damping = [f"{e['name']}.damping:lognormal:0.5" for e in gp_input["elements"]]
    only = batched.Evaluator(gp_input, specs.parse_specs(damping, gp_input))
    document = uncertainty.run(only, 100, 16, 3)
    for name, entry in document["sobol"]["f1_hz"].items():
        assert entry["S1"] == entry["ST"] == 0.0, name
    assert document["sobol"]["damping_ratio_1"] is not None
    assert max(e["ST"] for e in document["sobol"]["damping_ratio_1"].values()) > 0.1
    # With a stiffness beside them, SALib's estimates of the damping inputs are 0 and the stiffness takes it all.
    mixed = batched.Evaluator(
        gp_input, specs.parse_specs(damping[:3] + ["lig_incudis_posterius.stiffness:lognormal:0.3"], gp_input)
    )
    indices = uncertainty.run(mixed, 100, 64, 3)["sobol"]["f1_hz"]
    for name in [d.split(":")[0] for d in damping[:3]]:
        assert abs(indices[name]["S1"]) < 1e-12 and abs(indices[name]["ST"]) < 1e-12
    assert indices["lig_incudis_posterius.stiffness"]["ST"] > 0.95


def decoupled_input():
    """A MIC on one spring and a stiff stapes on another: f1 = sqrt(k_x f_k / (m f_m)) / (2 pi) exactly."""
    labels = ("KH4", "KH5", "KH6", "KA1", "KAS", "KS2", "KAR", "KH7")
    markers = {label: [1e-3 * k, 2e-3 * (k % 3), 1e-3 * (k % 2)] for k, label in enumerate(labels)}
    markers["KAR"] = [0.0, 0.0, 0.0]
    mic_point = [2e-3, 1e-3, 1e-3]
    markers["P"] = mic_point
    return {
        "bodies": {
            "MIC": {
                "mass": 1e-5,
                "center_of_mass": mic_point,
                "inertia": np.diag([1.0e-12, 1.2e-12, 1.5e-12]).tolist(),
            },
            "stapes": {
                "mass": 1e-6,
                "center_of_mass": [0.0, 0.0, 0.0],
                "inertia": np.diag([1e-14, 1.2e-14, 1.5e-14]).tolist(),
            },
        },
        "markers": markers,
        "elements": [
            {
                "name": "spring",
                "marker": "P",
                "body_a": "ground",
                "body_b": "MIC",
                "stiffness": [100.0, 200.0, 300.0, 1.0, 1.2, 1.4],
                "damping": [1e-4] * 6,
            },
            {
                "name": "stapes_spring",
                "marker": "KAR",
                "body_a": "ground",
                "body_b": "stapes",
                "stiffness": [0.0, 1e5, 0.0, 1.0, 0.0, 1.0],
                "damping": [0.0, 1e-3, 0.0, 1e-9, 0.0, 1e-9],
            },
        ],
        "excitation": {"marker": "KH7", "body": "MIC", "direction": [0, 1, 0], "amplitude": 1e-5, "frequency": 1000.0},
    }


def test_sobol_indices_of_a_known_function():
    """f1 = C (f_k / f_m)^(1/2): the indices of a product of lognormals with log-sds s_k = 0.3, s_m = 0.15."""
    model_input = decoupled_input()
    inputs = specs.parse_specs(
        ["spring.stiffness:lognormal:0.6", "body.MIC.mass:lognormal:0.3", "body.MIC.inertia:lognormal:0.2"], model_input
    )
    evaluator = batched.Evaluator(model_input, inputs)
    nominal = evaluator.evaluate([np.ones(1)] * 3, damped=False)["f1_hz"][0]
    assert nominal == pytest.approx(math.sqrt(100.0 / 1e-5) / (2 * math.pi), rel=1e-12)
    document = uncertainty.run(evaluator, 100, 2048, 17)
    sk, sm = 0.3, 0.15
    total = math.expm1(sk**2 + sm**2)
    expected = {
        "spring.stiffness": (math.expm1(sk**2) / total, 1 - math.expm1(sm**2) / total),
        "body.MIC.mass": (math.expm1(sm**2) / total, 1 - math.expm1(sk**2) / total),
        "body.MIC.inertia": (0.0, 0.0),
    }
    indices = document["sobol"]["f1_hz"]
    for name, (s1, st) in expected.items():
        assert abs(indices[name]["S1"] - s1) < max(2 * indices[name]["S1_conf"], 0.03), (name, indices[name], s1)
        assert abs(indices[name]["ST"] - st) < max(2 * indices[name]["ST_conf"], 0.03), (name, indices[name], st)


def test_quantiles_equal_a_per_sample_loop(gp_input, monkeypatch):
    monkeypatch.setattr(sampling, "CHUNK", 128)
    inputs = specs.parse_specs(
        ["lig_incudis_posterius.stiffness:lognormal:0.3", "landmark.KH7:normal_mm:0.2", "reading.stapes_mass:choice"],
        gp_input,
    )
    evaluator = batched.Evaluator(gp_input, inputs)
    n = 300
    document = uncertainty.run(evaluator, n, 16, 9)
    assert len(sampling.monte_carlo_chunks(n)) == 3
    d = sum(r["dim"] for r in inputs)
    assert not np.array_equal(sampling.monte_carlo_u(10, d, 9, 0), sampling.monte_carlo_u(10, d, 9, 1))
    loop = {"f1_hz": [], "f2_hz": [], "f3_hz": [], "lever_ratio": []}
    for k, (start, stop) in enumerate(sampling.monte_carlo_chunks(n)):
        values = sampling.physical_values(inputs, sampling.monte_carlo_u(stop - start, d, 9, k))
        for s in range(stop - start):
            sample = evaluator.sample_input(values, s)
            assembled = assembly.assemble(sample)
            frequencies = undamped_modes(assembled["M"], assembled["K"])["frequencies_hz"]
            for j in range(3):
                loop[f"f{j + 1}_hz"].append(frequencies[j])
            loop["lever_ratio"].append(assembly.lever_ratio(sample["markers"])["ratio"])
    for name, values in loop.items():
        for level in ("2.5", "50", "97.5"):
            assert document["quantiles"][name][level] == pytest.approx(
                np.quantile(values, float(level) / 100), rel=1e-9
            )


@pytest.mark.slow  # two whole uq runs, about 12 s
def test_seeded_run_is_byte_identical_whatever_the_chunk_order(gp_input, tmp_path):
    budget = [
        {"spec": "lig_annulare.stiffness:lognormal:0.5", "source": "test"},
        {"spec": "landmark.KAS:normal_mm:0.1", "source": "test"},
        {"spec": "reading.stapes_tensor:choice", "source": "test"},
    ]

    def backwards(function, arguments):
        results = [function(*a) for a in reversed(arguments)]
        return results[::-1]

    one = uq.run_files(tmp_path / "a", gp_input, budget, samples=1100, sobol_base=16, seed_value=5)
    two = uq.run_files(
        tmp_path / "b", gp_input, budget, samples=1100, sobol_base=16, seed_value=5, map_chunks=backwards
    )
    assert files.json_text(one) == files.json_text(two)
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["manifest.json", "uq.json", "uq.md", "uq_band.png", "uq_histograms.png", "uq_sobol.png"]
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    other = uq.compute(gp_input, budget, samples=1100, sobol_base=16, seed_value=6)
    assert other["quantiles"]["f1_hz"] != one["quantiles"]["f1_hz"]


def box_integrals(half, center=(0.0, 0.0, 0.0)):
    """Volume, first and second moments (about the origin) of an axis-aligned box of half-extents ``half``."""
    a = np.asarray(half, dtype=float)
    c = np.asarray(center, dtype=float)
    volume = 8 * a.prod()
    second = volume * (np.diag(a**2 / 3) + np.outer(c, c))
    return {"volume_mm3": volume, "first_mm4": (volume * c).tolist(), "second_mm5": second.tolist()}


def box_splits(fractions=(0.05, 0.10), check=0.075):
    """Layer splits of two box bones, whose cores (the box shrunk by t = f cbrt V) are exact."""
    bones = {"malleus": ((1.0, 0.6, 0.4), (0.5, 0.2, 0.1)), "stapes": ((0.5, 0.3, 0.2), (0.0, -0.5, 0.0))}
    document = {
        "body_of_bone": {"malleus": "MIC", "stapes": "stapes"},
        "bones": {},
        "check": {},
        "layers": {"thickness_fraction": 0.10, "cortical_density_mg_mm3": 2.8, "trabecular_density_mg_mm3": 1.5},
    }

    def core(half, center, f):
        t = f * (8 * np.prod(half)) ** (1 / 3)
        return box_integrals(np.asarray(half) - t, center)

    for name, (half, center) in bones.items():
        document["bones"][name] = {
            "bone": box_integrals(half, center),
            "cores": [{"thickness_fraction": f, **core(half, center, f)} for f in fractions],
        }
        document["check"][name] = {"thickness_fraction": check, "grid": "exact", **core(half, center, check)}
    return document, bones


def two_density_box(half, center, f, rho_c, rho_t):
    t = f * (8 * np.prod(half)) ** (1 / 3)
    whole, inner = box_integrals(half, center), box_integrals(np.asarray(half) - t, center)
    mass = rho_c * (whole["volume_mm3"] - inner["volume_mm3"]) + rho_t * inner["volume_mm3"]
    return mass


def test_two_density_bodies_linear_in_densities_exact_at_nodes_and_measured_between():
    splits, bones = box_splits()
    assert layer_bodies.split_fractions(splits) == [0.0, 0.05, 0.10]
    rho_c, rho_t = np.array([2.8, 2.0, 3.1]), np.array([1.5, 1.0, 2.8])
    for f in (0.0, 0.05, 0.10):
        mass, center, inertia = layer_bodies.bodies_from_splits(splits, rho_c, rho_t, np.full(3, f))
        for b, bone in ((0, "malleus"), (1, "stapes")):
            expected = [two_density_box(*bones[bone], f, c, t) for c, t in zip(rho_c, rho_t)]
            np.testing.assert_allclose(mass[:, b], np.array(expected) * 1e-6, rtol=1e-13)
            np.testing.assert_allclose(center[:, b], np.tile(bones[bone][1], (3, 1)) * 1e-3, atol=1e-15)
    # Between the nodes the core of a box is cubic in t; the interpolation's error is what the check measures.
    error = layer_bodies.thickness_interpolation_error(splits)
    mass, _, _ = layer_bodies.bodies_from_splits(splits, [2.8], [1.5], [0.075])
    truth = two_density_box(*bones["stapes"], 0.075, 2.8, 1.5) * 1e-6
    assert error["per_body"]["stapes"]["mass"] == pytest.approx(mass[0, 1] / truth - 1, rel=1e-9)
    assert 0 < abs(error["per_body"]["stapes"]["mass"]) < 1e-2


def test_refused_specs_are_one_line(cli, tmp_path, gp_input):
    path = tmp_path / "model_input.json"
    files.write_json_atomic(path, gp_input)
    out = tmp_path / "out"
    for spec, fragment in (
        ("lig_bogus.stiffness:lognormal:0.3", "unknown input"),
        ("lig_annulare.stifness:lognormal:0.3", "stifness"),
        ("lig_annulare:lognormal", "lognormal:SIGMA"),
        ("lig_annulare:lognormal:-1", "positive"),
        ("lig_annulare:normal_mm:0.1", "takes lognormal or uniform"),
        ("landmark.KX9:normal_mm:0.1", "no marker"),
        ("density.trabecular:uniform:1:2.8", "meshes"),
        ("reading.mic_tensor:choice:second-moment,as-printed", "gives no model"),
        ("reading.stapes_mass:choice:nummela", "nothing to choose"),
        ("lig_annulare", "NAME:DIST"),
    ):
        result = cli("uq", "--input", path, "--vary", spec, "-o", out)
        one_line_error(result, spec.split(":")[0] if fragment != "NAME:DIST" else "NAME:DIST", fragment)
        assert not out.exists()
    one_line_error(
        cli(
            "uq",
            "--input",
            path,
            "--vary",
            "lig_annulare:lognormal:0.1",
            "lig_annulare.damping:lognormal:0.1",
            "-o",
            out,
        ),
        "already free",
    )
    one_line_error(
        cli("uq", "--input", path, "--vary", "lig_annulare:lognormal:0.1", "--sobol-base", "100", "-o", out),
        "power of 2",
    )
    assert not out.exists()


def test_uq_cli_on_a_model_input(cli, tmp_path, gp_input):
    path = tmp_path / "model_input.json"
    files.write_json_atomic(path, gp_input)
    result = cli(
        "uq",
        "--input",
        path,
        "--vary",
        "lig_incudis_posterius.stiffness:lognormal:0.3",
        "landmark.KH5:normal_mm:0.2",
        "--samples",
        "200",
        "--sobol-base",
        "16",
        "--seed",
        "3",
        "-o",
        tmp_path / "out",
        "--json",
    )
    assert result.status == 0, result.err
    document = result.json()
    assert set(document["quantiles"]["f1_hz"]) >= {"2.5", "50", "97.5"}
    assert set(document["sobol"]["f1_hz"]["landmark.KH5"]) >= {"S1", "S1_conf", "ST", "ST_conf"}
    assert (
        document["quantiles"]["f1_hz"]["2.5"]
        < document["quantiles"]["f1_hz"]["50"]
        < document["quantiles"]["f1_hz"]["97.5"]
    )


def test_check_report_shows_intervals_of_the_current_model_only(gp_input, tmp_path):
    root = tmp_path / "outputs" / "gp"
    files.write_json_atomic(root / "06_model" / "model_input.json", gp_input)
    budget = [{"spec": "lig_incudis_posterius.stiffness:lognormal:0.3", "source": "test"}]
    provenance = {"model_input_sha256": files.sha256_file(root / "06_model" / "model_input.json")}
    uq.run_files(root / "uq", gp_input, budget, samples=200, sobol_base=16, seed_value=2, provenance=provenance)
    intervals = uq.report_intervals(root)
    q = intervals["quantiles"]
    assert q["f1_hz"]["2.5"] < q["f1_hz"]["50"] < q["f1_hz"]["97.5"]
    text = uq_markdown.frequency_interval_text(intervals)
    assert text.startswith(" (95 %: ") and text.count("-") == 3
    assert intervals["top_f1"][0]["input"] == "lig_incudis_posterius.stiffness"
    document = {"uq": intervals, "lever_ratio": 2.045}
    assert "95 %" in uq_markdown.lever_interval_text(document["uq"])
    assert any("Most influential inputs of f1" in line for line in uq_markdown.report_lines(intervals))
    # Another model input than the one the intervals were made from: none shown.
    files.write_json_atomic(root / "06_model" / "model_input.json", {**gp_input, "note": "changed"})
    assert uq.report_intervals(root) is None
    assert uq_markdown.frequency_interval_text(None) == "" and uq_markdown.report_lines(None) == []


def test_distributions_and_choices_map_uniform_draws_as_specified(gp_input):
    inputs = specs.parse_specs(
        [
            "lig_annulare.stiffness:lognormal:0.3",
            "lig_annulare.damping:uniform:0.5:2",
            "landmark.KH5:normal_mm:0.2",
            "reading.stapes_mass:choice:nummela=0.3,as-printed=0.7",
        ],
        gp_input,
    )
    u = sampling.monte_carlo_u(20000, 6, 1, 0)
    factor, uniform, moved, option = sampling.physical_values(inputs, u)
    assert np.median(factor) == pytest.approx(1.0, abs=0.01)
    assert np.std(np.log(factor)) == pytest.approx(0.3, rel=0.02)
    assert uniform.min() >= 0.5 and uniform.max() <= 2.0
    assert np.std(moved, axis=0) == pytest.approx([0.2e-3] * 3, rel=0.03)  # mm -> m
    np.testing.assert_array_equal(option, (u[:, 5] >= 0.3).astype(int))


def test_a_reading_as_the_chain_makes_it(gp_input, tmp_path):
    """The reading's variant of the uq kernel is the model input the chain builds with that reading.

    Both elements carry a factor 6 (as the human set or a fit would), which the re-read entry keeps.
    """
    from pipeline.inference import fit

    free = fit.parse_free(["lig_annulare.stiffness", "tympanic_membrane.stiffness"], gp_input)
    scaled = fit.scaled_input(gp_input, free, [6.0, 6.0])
    for key in ("annular_KRYg", "tm_KTab", "stapes_mass", "stapes_tensor"):
        option = "as-printed" if key != "stapes_tensor" else "second-moment"
        ours = readings.reading_variant(scaled, key, option)
        theirs, _ = model.specimen_model_input(load_specimen(GP), tmp_path, readings={key: option})
        theirs = fit.scaled_input(theirs, free, [6.0, 6.0])
        for a, b in zip(ours["elements"], theirs["elements"]):
            np.testing.assert_allclose(
                assembly.element_matrix(a["stiffness"], "s"),
                assembly.element_matrix(b["stiffness"], "s"),
                rtol=1e-14,
                atol=0,
            )
        for body in assembly.BODIES:
            assert ours["bodies"][body]["mass"] == theirs["bodies"][body]["mass"]
            np.testing.assert_allclose(ours["bodies"][body]["inertia"], theirs["bodies"][body]["inertia"], rtol=1e-14)


def test_the_default_budget_samples_only_readings_the_project_accepts(tmp_path):
    # The as-printed stapes mass (4.958e-6 kg, 86 % of the MIC) gives a passive, stable
    # model, but its reading's argument rejects it: the default budget leaves it out.
    from pipeline.core import seed
    from pipeline.core.specimen import load_specimen
    from pipeline.inference.budget import default_budget
    from pipeline.inference.readings import credible_options
    from pipeline.stages import model

    model_input, _ = model.specimen_model_input(load_specimen(REPO / "raw_ct" / "gp-seed"), tmp_path)
    assert "as-printed" in seed.READINGS["stapes_mass"].rejected
    assert credible_options(model_input, "stapes_mass") == ["nummela"]
    specs = [entry["spec"] for entry in default_budget(model_input)]
    assert not any(spec.startswith("reading.stapes_mass") for spec in specs)
    # J as printed makes the MIC's largest radius of gyration longer than its reach to the umbo: passive and
    # stable, but no malleus-incus; only J / 10 is a MIC within its bone, and no MIC reading is left to sample.
    assert credible_options(model_input, "mic_tensor") == ["second-moment-tenth"]
    assert not any(spec.startswith("reading.mic_tensor") for spec in specs)


def test_the_batched_driven_resonance_equals_each_samples_own_on_the_fine_grid(gp_input):
    # The uq stage's per-sample peak (100 points, a parabola) against the stage's own
    # driven_resonance of each sample's frequency response on a 4,000-point grid.
    from pipeline.dynamics.response import driven_resonance, frequency_response, output_rows
    from pipeline.report import validation

    inputs = specs.parse_specs(["lig_annulare.stiffness:lognormal:0.5", "tympanic_membrane:lognormal:0.3"], gp_input)
    evaluator = batched.Evaluator(gp_input, inputs)
    values = sampling.physical_values(inputs, sampling.monte_carlo_u(6, sum(r["dim"] for r in inputs), 5, 0))
    peaks = evaluator.evaluate(values, damped=False)["footplate_peak_hz"]
    grid = np.geomspace(200.0, 8000.0, 4000)
    for s in range(6):
        sample = evaluator.sample_input(values, s)
        assembled = assembly.assemble(sample)
        response = frequency_response(
            assembled["M"],
            assembled["D"],
            assembled["K"],
            assembled["h"],
            grid,
            outputs=output_rows(sample),
            tm_area_m2=validation.per_pascal(sample),
        )
        own = driven_resonance(grid, response["outputs"]["footplate"]["velocity_per_Pa"]["magnitude"])["peak_hz"]
        assert peaks[s] == pytest.approx(own, rel=1e-2)


def test_the_eq_4_5_factor_is_one_input_on_every_table_4_6_element(gp_input):
    # One common factor v on every element's K and D (the guinea pig has no cochlea): with the masses kept,
    # K -> v K scales every undamped eigenfrequency by sqrt(v) exactly, and D -> v D with it.
    inputs = specs.parse_specs(["parameters.eq_4_5:lognormal:0.5"], gp_input)
    assert inputs[0]["kind"] == "common_factor" and "cochlea" not in inputs[0]["elements"]
    evaluator = batched.Evaluator(gp_input, inputs)
    base = assembly.assemble(gp_input)
    f0 = undamped_modes(base["M"], base["K"])["frequencies_hz"]
    for v in (0.25, 3.0):
        sample = evaluator.sample_input([np.array([v])], 0)
        assembled = assembly.assemble(sample)
        np.testing.assert_allclose(assembled["K"], v * np.asarray(base["K"]), rtol=1e-13, atol=0)
        np.testing.assert_allclose(assembled["D"], v * np.asarray(base["D"]), rtol=1e-13, atol=0)
        np.testing.assert_allclose(
            undamped_modes(assembled["M"], assembled["K"])["frequencies_hz"], np.sqrt(v) * np.asarray(f0), rtol=1e-9
        )


def test_the_eq_4_5_factor_is_in_the_guinea_pig_budget_only(gp_input, tmp_path):
    # Table 4.6 is the human data over the eq. 4.5 factor: the guinea-pig set carries its uncertainty as one
    # correlated input; human-x6 multiplies the factor back out and does not.
    from pipeline.inference.budget import EQ_4_5_LOG_SD, default_budget

    specs_gp = [entry["spec"] for entry in default_budget(gp_input)]
    assert f"parameters.eq_4_5:lognormal:{EQ_4_5_LOG_SD:.4g}" in specs_gp
    assert EQ_4_5_LOG_SD == pytest.approx(2 * 261 / 1049)  # Valvik's SD over mean, for a squared frequency
    human = {**gp_input, "provenance": {**gp_input["provenance"], "parameters": "human-x6"}}
    assert not any(spec.startswith("parameters.eq_4_5") for spec in (entry["spec"] for entry in default_budget(human)))
