"""Analysis of the 9-DOF model: closed forms, independent numerical routes, constructed mode shapes."""

import json
import os

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from conftest import random_rotation
from pipeline.dynamics import assembly, excitation, parameters
from pipeline.dynamics.classification import classify_mode
from pipeline.dynamics.modes import damped_modes, normalize_shape, state_matrix, undamped_modes
from pipeline.dynamics.response import frequency_grid, frequency_response, output_rows, time_response
from pipeline.dynamics.summary import modal_summary

MM = 1e-3

#: A guinea-pig-like geometry in the model frame (origin KAR, y into the vestibule), mm. The hinge
#: KH5-KA1 runs roughly along x above the stapes head; the incus tip KAS and the umbo KH7 hang
#: below it (L1 / L2 about 2).
MARKERS_MM = {
    "KAR": (0.0, 0.0, 0.0),
    "KAS": (0.05, -1.3, 0.1),
    "KS2": (0.3, -1.1, 0.0),
    "KH4": (0.3, -1.7, 0.5),
    "KH5": (-1.2, -1.5, 1.0),
    "KH6": (0.1, -2.0, 1.2),
    "KA1": (1.2, -1.4, 1.1),
    "KH7": (0.2, -2.2, -0.9),
}
MIC_CENTER_MM = (0.0, -1.6, 0.7)
STAPES_CENTER_MM = (0.0, -0.45, 0.02)


def inertia_from_radii(mass, radii_m, rotation):
    """A valid inertia tensor: tr(J) 1 - J of a second-moment tensor J = m R diag(r^2) R^T."""
    second = mass * rotation @ np.diag(np.square(radii_m)) @ rotation.T
    return np.trace(second) * np.eye(3) - second


def base_input(rng=None):
    """A model input: Table 4.6 elements, the Table 4.7 excitation, bodies at ossicle scale.

    With ``rng`` the geometry, masses, inertias and every element matrix are perturbed
    randomly (markers by 0.1 mm, masses by +-30 %, element matrices by a log-normal factor
    of spread 0.3, the parameter set Table 4.6 or its human x6 version).
    """
    jitter = (lambda scale, size=3: rng.normal(scale=scale, size=size)) if rng else (lambda scale, size=3: 0.0)
    markers = {name: ((np.array(p) + jitter(0.1)) * MM).tolist() for name, p in MARKERS_MM.items()}
    spread = (lambda: rng.uniform(0.7, 1.3)) if rng else (lambda: 1.0)
    mic_mass, stapes_mass = 5.7e-6 * spread(), 0.4e-6 * spread()
    mic_radii = np.array([0.6, 0.9, 1.2]) * MM * (rng.uniform(0.8, 1.2, 3) if rng else 1.0)
    stapes_radii = np.array([0.35, 0.45, 0.5]) * MM * (rng.uniform(0.8, 1.2, 3) if rng else 1.0)
    rotations = (random_rotation(rng), random_rotation(rng)) if rng else (np.eye(3), np.eye(3))
    parameter_set = rng.choice(["table-4.6", "human-x6"]) if rng else "table-4.6"
    elements = parameters.element_set(str(parameter_set))
    if rng:
        for element in elements:
            for key in ("stiffness", "damping"):
                element[key] = (np.asarray(element[key]) * rng.lognormal(0.0, 0.3)).tolist()
    return {
        "bodies": {
            "MIC": {
                "mass": mic_mass,
                "center_of_mass": ((np.array(MIC_CENTER_MM) + jitter(0.1)) * MM).tolist(),
                "inertia": inertia_from_radii(mic_mass, mic_radii, rotations[0]).tolist(),
            },
            "stapes": {
                "mass": stapes_mass,
                "center_of_mass": ((np.array(STAPES_CENTER_MM) + jitter(0.05)) * MM).tolist(),
                "inertia": inertia_from_radii(stapes_mass, stapes_radii, rotations[1]).tolist(),
            },
        },
        "markers": markers,
        "elements": elements,
        "excitation": excitation.file_form(excitation.standard()),
    }


def matrices(model_input):
    result = assembly.assemble(model_input)
    return result["M"], result["D"], result["K"], result["h"]


#: Fixed models (the suite is deterministic); ANALYSIS_TEST_SEED=<seed> adds one
#: more to explore. 400 further seeds passed every check with margins of 30 or more.
RANDOM_SEEDS = [101, 202, 303, 404, 505]
FRESH_SEED = int(os.environ.get("ANALYSIS_TEST_SEED", 606))


@pytest.fixture(scope="module", params=RANDOM_SEEDS + [FRESH_SEED])
def random_model(request):
    data = base_input(np.random.default_rng(request.param))
    return request.param, data, matrices(data)


# --- a one-degree-of-freedom oscillator inside the 9-DOF model ----------------------------------


def one_dof_input(k, c, amplitude=2e-6):
    """Only a y spring and a y damper at the stapes' centre; the force along y at that centre."""
    data = base_input()
    data["markers"]["C"] = data["bodies"]["stapes"]["center_of_mass"]
    data["elements"] = [
        {
            "name": "spring",
            "marker": "C",
            "body_a": "ground",
            "body_b": "stapes",
            "stiffness": [0, k, 0, 0, 0, 0],
            "damping": [0, c, 0, 0, 0, 0],
        }
    ]
    data["excitation"] = {
        "marker": "C",
        "body": "stapes",
        "direction": [0, 1, 0],
        "amplitude": amplitude,
        "frequency": 1000.0,
    }
    return data


K_STAPES = 16.0  # N/m, the GP stapes static stiffness (Wada et al. 2001)


def test_one_dof_undamped_frequency_is_sqrt_k_over_m():
    data = one_dof_input(K_STAPES, 0.0)
    M, _, K, _ = matrices(data)
    modes = undamped_modes(M, K)
    m = data["bodies"]["stapes"]["mass"]
    assert len(modes["frequencies_hz"]) == 9  # nothing dropped
    assert modes["status"].count("zero") == 8  # the other coordinates are free
    (k,) = [i for i, s in enumerate(modes["status"]) if s == "real"]
    assert modes["frequencies_hz"][k] == pytest.approx(np.sqrt(K_STAPES / m) / (2 * np.pi), rel=1e-12)
    expected = np.zeros(9)
    expected[6] = 1.0
    assert np.allclose(modes["shapes"][k], expected, rtol=0, atol=1e-12)
    assert "zero" in modes["note"]


@pytest.mark.parametrize("zeta", [0.05, 0.7, 2.0])
def test_one_dof_damped_poles_are_the_closed_form(zeta):
    m = base_input()["bodies"]["stapes"]["mass"]
    c = 2 * zeta * np.sqrt(K_STAPES * m)
    M, D, K, _ = matrices(one_dof_input(K_STAPES, c))
    modes = damped_modes(M, D, K)
    w_n = np.sqrt(K_STAPES / m)
    # The free coordinates give 16 poles at zero (8 defective pairs): kept apart, not called modes.
    assert len(modes["zero_poles"]) == 16
    if zeta < 1:
        assert modes["kinds"] == ["oscillatory"]
        expected = w_n * (-zeta + 1j * np.sqrt(1 - zeta**2))
        assert modes["poles"][0] == pytest.approx(expected, rel=1e-10)
        assert modes["natural_frequencies_hz"][0] == pytest.approx(w_n / (2 * np.pi), rel=1e-10)
        assert modes["damping_ratios"][0] == pytest.approx(zeta, rel=1e-10)
    else:
        # Overdamped: two real poles, each reported as a mode of its own (damping ratio 1).
        assert modes["kinds"] == ["real", "real"]
        expected = np.sort(np.abs(w_n * (-zeta + np.array([1, -1]) * np.sqrt(zeta**2 - 1))))
        assert np.allclose(-modes["poles"].real, expected, rtol=1e-10, atol=0)
        assert np.all(modes["poles"].imag == 0)
        assert np.allclose(modes["damping_ratios"], 1.0, rtol=1e-12)
    for shape in modes["shapes"]:
        assert abs(shape[6]) == pytest.approx(1.0, rel=1e-12)


def test_one_dof_frequency_response_is_the_closed_form():
    m = base_input()["bodies"]["stapes"]["mass"]
    c = 2 * 0.1 * np.sqrt(K_STAPES * m)
    data = one_dof_input(K_STAPES, c, amplitude=3e-6)
    M, D, K, h = matrices(data)
    rows = output_rows(data)
    response = frequency_response(M, D, K, h, outputs=rows, amplitude_n=3e-6, tm_area_m2=40e-6)
    f = response["frequencies_hz"]
    w = 2 * np.pi * f
    expected = 1.0 / (K_STAPES - m * w**2 + 1j * c * w)
    footplate = response["outputs"]["footplate"]
    assert np.allclose(footplate["displacement_per_N"]["value"], expected, rtol=1e-12, atol=0)
    assert np.allclose(footplate["velocity_per_N"]["value"], 1j * w * expected, rtol=1e-12, atol=0)
    assert np.allclose(footplate["displacement_per_Pa"]["value"], 40e-6 * expected, rtol=1e-12, atol=0)
    assert np.allclose(footplate["velocity_per_Pa"]["magnitude"], 40e-6 * np.abs(w * expected), rtol=1e-12, atol=0)
    # Phase against the force sin(w t): 0 deg well below resonance, -90 at it, towards -180 above.
    phase = footplate["displacement_per_N"]["phase_deg"]
    resonance = np.argmin(np.abs(w - np.sqrt(K_STAPES / m)))
    assert phase[0] == pytest.approx(np.degrees(np.angle(expected[0])), abs=1e-9)
    assert phase[resonance] == pytest.approx(-90.0, abs=1.0)  # the grid's nearest point: measured 0.33 deg (2026-12-14)
    assert np.all(np.diff(phase) <= 1e-9)
    # The umbo is on the MIC, which nothing connects to the stapes.
    assert not response["outputs"]["umbo"]["displacement_per_N"]["value"].any()


def test_default_grid_is_2000_log_spaced_points_from_100_hz_to_20_khz():
    grid = frequency_grid()
    assert grid.shape == (2000,)
    assert grid[0] == pytest.approx(100.0, rel=1e-14) and grid[-1] == pytest.approx(20_000.0, rel=1e-14)
    assert np.allclose(np.diff(np.log(grid)), np.log(200.0) / 1999, rtol=1e-9)
    M, D, K, h = matrices(base_input())
    assert frequency_response(M, D, K, h)["q_per_newton"].shape == (2000, 9)


# --- random realistic models against independent routes -----------------------------------------


def test_undamped_frequencies_match_eigvals_of_m_inverse_k(random_model):
    seed, _, (M, _, K, _) = random_model
    modes = undamped_modes(M, K)
    independent = scipy.linalg.eigvals(np.linalg.solve(M, K))
    # Pair them up as sets (a conjugate pair has one modulus, so an order would be a convention).
    distance = np.abs(modes["eigenvalues_rad2_s2"][:, None] - independent[None, :]) / np.abs(independent)
    rows, columns = scipy.optimize.linear_sum_assignment(distance)
    assert distance[rows, columns].max() < 1e-9, seed
    independent = independent[columns]
    # measured 7.1e-11 (2026-12-14); eigenvalues from two LAPACK paths: a margin (7x) for other platforms
    assert np.allclose(modes["frequencies_hz"], np.sqrt(np.abs(independent)) / (2 * np.pi), rtol=5e-10, atol=0), seed
    assert np.all(np.diff(modes["frequencies_hz"]) >= 0)
    # Each shape is an eigenvector of its eigenvalue.
    for value, shape in zip(modes["eigenvalues_rad2_s2"], modes["shapes"]):
        residual = (K - value * M) @ shape
        assert np.linalg.norm(residual) <= 1e-9 * np.linalg.norm(K) * np.linalg.norm(shape), seed


def test_vectorized_frequency_response_equals_a_per_frequency_loop(random_model):
    seed, data, (M, D, K, h) = random_model
    rows = output_rows(data)
    response = frequency_response(M, D, K, h, outputs=rows)
    amplitude = data["excitation"]["amplitude"]
    assert response["amplitude_n"] == pytest.approx(amplitude, rel=1e-14)
    loop = np.array(
        [
            np.linalg.solve(K - (2 * np.pi * f) ** 2 * M + 2j * np.pi * f * D, h / amplitude)
            for f in response["frequencies_hz"]
        ]
    )
    assert np.allclose(response["q_per_newton"], loop, rtol=1e-10, atol=0), seed
    for name, row in rows.items():
        assert np.allclose(response["outputs"][name]["displacement_per_N"]["value"], loop @ row, rtol=1e-10, atol=0), (
            seed,
            name,
        )


def test_poles_are_roots_of_the_quadratic_eigenproblem(random_model):
    seed, _, (M, D, K, _) = random_model
    modes = damped_modes(M, D, K)
    oscillatory = np.array(modes["kinds"]) == "oscillatory"
    # One mode per conjugate pair; an overdamped mode (the random damping makes some) gives two real poles.
    assert 2 * oscillatory.sum() + (~oscillatory).sum() == 18 and not len(modes["zero_poles"]), seed
    assert np.all(modes["poles"][oscillatory].imag > 0) and np.all(modes["poles"][~oscillatory].imag == 0)
    # The kept poles and the conjugates of the oscillatory ones are all 18 eigenvalues of the state matrix.
    everything = np.concatenate([modes["poles"], modes["poles"][oscillatory].conj()])
    assert np.allclose(np.sort_complex(everything), np.sort_complex(modes["all_poles"]), rtol=1e-12, atol=0)
    assert np.all(np.diff(modes["natural_frequencies_hz"]) >= 0)
    assert np.all((modes["damping_ratios"][oscillatory] > 0) & (modes["damping_ratios"][oscillatory] < 1))
    assert np.allclose(modes["damping_ratios"][~oscillatory], 1.0, rtol=1e-14)
    # Scaled so that kg and kg*m^2 rows compare: S P S with S = diag(M)^-1/2.
    s = 1.0 / np.sqrt(np.diag(M))
    for pole, shape in zip(modes["poles"], modes["shapes"]):
        pencil = (pole**2 * M + pole * D + K) * np.outer(s, s)
        # Hadamard: |det| <= product of the row norms, with equality for orthogonal rows.
        hadamard = np.abs(np.linalg.det(pencil)) / np.prod(np.linalg.norm(pencil, axis=1))
        assert hadamard < 1e-10, (seed, pole, hadamard)
        singular = np.linalg.svd(pencil, compute_uv=False)
        assert singular[-1] < 1e-12 * singular[0], (seed, pole)
        residual = pencil @ (shape / s)
        assert np.linalg.norm(residual) < 1e-11 * singular[0] * np.linalg.norm(shape / s), (seed, pole)
        # A frequency 1 % away is no root.
        away = ((1.01 * pole) ** 2 * M + 1.01 * pole * D + K) * np.outer(s, s)
        assert np.linalg.svd(away, compute_uv=False)[-1] > 1e-7 * singular[0], (seed, pole)
    # The normalization: largest component real and positive, unit norm.
    for shape in modes["shapes"]:
        k = np.argmax(np.abs(shape))
        assert shape[k].imag == 0 and shape[k].real > 0
        assert np.linalg.norm(shape) == pytest.approx(1.0, rel=1e-14)


@pytest.mark.parametrize("frequency_hz", [1000.0, None])
def test_time_response_settles_to_the_frequency_response(frequency_hz):
    data = base_input(np.random.default_rng(RANDOM_SEEDS[0]))
    M, D, K, h = matrices(data)
    if frequency_hz is None:  # at the first resonance, where the transient beats longest
        frequency_hz = float(damped_modes(M, D, K)["natural_frequencies_hz"][0])
    rows = output_rows(data)
    result = time_response(M, D, K, h, frequency_hz, outputs=rows)
    slowest = min(-np.linalg.eigvals(state_matrix(M, D, K)).real)
    assert result["slowest_decay_rate_1_s"] == pytest.approx(slowest, rel=1e-9)
    assert result["t_end_s"] >= 10 / slowest and not result["capped"]
    assert result["q"].shape == (len(result["t_s"]), 9)
    assert not result["q"][0].any()  # from rest
    w = 2 * np.pi * frequency_hz
    direct = np.linalg.solve(K - w**2 * M + 1j * w * D, h)  # no code of the module
    for name, row in rows.items():
        out = result["outputs"][name]
        # measured 6.6e-8 (2026-12-14) (DOP853 at the module's tolerances)
        assert out["steady_amplitude_m"] == pytest.approx(abs(direct @ row), rel=2e-7), name
        assert abs(out["steady"] - direct @ row) <= 2e-7 * abs(direct @ row), name
        assert out["relative_difference"] < 0.01


def test_time_response_agrees_with_a_stiff_method():
    data = base_input(np.random.default_rng(RANDOM_SEEDS[1]))
    M, D, K, h = matrices(data)
    rows = output_rows(data)
    explicit = time_response(M, D, K, h, 1500.0, outputs=rows)
    stiff = time_response(M, D, K, h, 1500.0, outputs=rows, method="LSODA", t_end=explicit["t_end_s"])
    for name in rows:
        # measured 2.2e-9 (2026-12-14)
        assert stiff["outputs"][name]["steady"] == pytest.approx(explicit["outputs"][name]["steady"], rel=6e-9)


# --- classification of constructed shapes ----------------------------------------------------------


def points(data, *names):
    return [np.asarray(data["markers"][name]) for name in names]


def test_pure_stapes_translation_is_pure_piston():
    shape = np.zeros(9)
    shape[6] = 1e-9
    result = classify_mode(shape, base_input())
    assert result["piston_share"] == 1.0
    assert result["footplate_rocking"] == 0.0
    assert result["rim_half_axes_m"] == [1.5e-3, 0.7e-3]
    assert "default" in result["rim_half_axes_source"]
    assert result["screw_axis"]["direction"] is None  # the MIC does not move
    assert result["lever_ratio_dynamic"] is None
    assert result["label"] == "stapes piston + MIC still"
    # Rounding noise on the MIC is no motion with a screw axis.
    shape[3:6] = 1e-25
    assert classify_mode(shape, base_input())["label"] == "stapes piston + MIC still"


def test_rocking_about_the_footplate_centre_has_no_piston_and_the_rim_closed_form():
    data = base_input()
    center = np.asarray(data["bodies"]["stapes"]["center_of_mass"])
    (footplate,) = points(data, "KAR")
    alpha, gamma = 2e-6, -1e-6
    arm = footplate - center
    shape = np.zeros(9)
    # Cancel the centre's y motion so that KAR itself stays put: dy = y + gamma arm_x - alpha arm_z.
    shape[6], shape[7], shape[8] = alpha * arm[2] - gamma * arm[0], alpha, gamma
    a, b = 1.2e-3, 0.5e-3
    result = classify_mode(shape, data, footplate_half_length_m=a, footplate_half_width_m=b)
    assert result["piston_share"] == pytest.approx(0.0, abs=1e-12)
    assert result["rim_half_axes_source"] == "parameter"
    # Shapes are normalized, so compare the ratio to the piston of a known mix instead of absolutes.
    norm = np.linalg.norm(shape)
    assert result["footplate_rocking"] == pytest.approx(np.hypot(gamma * a, alpha * b) / norm, rel=1e-12)
    piston = 3e-9
    shape[6] += piston
    mixed = classify_mode(shape, data, footplate_half_length_m=a, footplate_half_width_m=b)
    rocking = np.hypot(gamma * a, alpha * b)
    assert mixed["piston_share"] == pytest.approx(piston / (piston + rocking), rel=1e-10)


def hinge_rotation(data, angle=1e-5):
    """The MIC rotating by ``angle`` about the line KH5-KA1, the stapes still."""
    kh5, ka1 = points(data, "KH5", "KA1")
    center = np.asarray(data["bodies"]["MIC"]["center_of_mass"])
    theta = angle * (ka1 - kh5) / np.linalg.norm(ka1 - kh5)
    shape = np.zeros(9)
    shape[0:3], shape[3:6] = np.cross(theta, center - kh5), theta
    return shape


def test_rotation_about_the_hinge_has_its_screw_axis_on_kh5_ka1_and_the_geometric_lever_ratio(random_model):
    seed, data, _ = random_model
    result = classify_mode(hinge_rotation(data), data)
    axis = result["screw_axis"]
    length = np.linalg.norm(np.subtract(*points(data, "KA1", "KH5")))
    # measured 1.2e-6 deg (2026-12-14): an eigenvector's direction (LAPACK), so a margin (3.3x)
    assert axis["angle_to_reference_deg"] == pytest.approx(0.0, abs=4e-6), seed
    assert axis["distance_KH5_m"] <= 1e-9 * length and axis["distance_KA1_m"] <= 1e-9 * length, seed
    assert abs(axis["pitch_m_per_rad"]) <= 1e-9 * length
    geometric = assembly.lever_ratio(data["markers"])["ratio"]
    assert result["lever_ratio_dynamic"] == pytest.approx(geometric, rel=1e-10), seed
    assert result["lever_ratio_geometric"] == pytest.approx(geometric, rel=1e-14)
    assert result["label"] == "stapes still + MIC hinge about KH5-KA1"


def test_screw_axis_of_a_helical_motion_about_another_line():
    data = base_input()
    center = np.asarray(data["bodies"]["MIC"]["center_of_mass"])
    point, direction, pitch = np.array([1e-3, -2e-3, 0.5e-3]), np.array([0.0, 0.6, 0.8]), 2e-4
    theta = 3e-6 * direction
    shape = np.zeros(9)
    shape[0:3] = np.cross(theta, center - point) + pitch * theta
    shape[3:6] = theta
    axis = classify_mode(shape, data)["screw_axis"]
    assert np.allclose(axis["direction"], direction, rtol=0, atol=1e-12)
    assert axis["pitch_m_per_rad"] == pytest.approx(pitch, rel=1e-9)
    # The reported point lies on the line through `point` along `direction`.
    offset = np.asarray(axis["point_m"]) - point
    assert np.linalg.norm(np.cross(offset, direction)) <= 1e-12
    kh5, ka1 = points(data, "KH5", "KA1")
    hinge = (ka1 - kh5) / np.linalg.norm(ka1 - kh5)
    assert axis["angle_to_reference_deg"] == pytest.approx(np.degrees(np.arccos(abs(hinge @ direction))), abs=1e-9)
    assert axis["distance_KH5_m"] == pytest.approx(np.linalg.norm(np.cross(kh5 - point, direction)), rel=1e-9)


def test_classification_does_not_depend_on_the_scale_or_phase_of_the_shape(random_model):
    seed, data, (M, D, K, _) = random_model
    shape = damped_modes(M, D, K)["shapes"][0]
    reference = classify_mode(shape, data)
    turned = classify_mode(shape * 3.7 * np.exp(1.1j), data)
    assert turned["piston_share"] == pytest.approx(reference["piston_share"], rel=1e-10)
    assert turned["lever_ratio_dynamic"] == pytest.approx(reference["lever_ratio_dynamic"], rel=1e-10)
    assert np.allclose(turned["screw_axis"]["point_m"], reference["screw_axis"]["point_m"], rtol=1e-8, atol=0)


def test_pure_mic_translation_has_no_screw_axis():
    shape = np.zeros(9)
    shape[1] = 1e-9
    result = classify_mode(shape, base_input())
    assert result["screw_axis"]["direction"] is None
    assert result["lever_ratio_dynamic"] == pytest.approx(1.0, rel=1e-12)  # every point moves alike
    assert "MIC translation" in result["label"]


def test_missing_marker_is_named():
    data = base_input()
    del data["markers"]["KAS"]
    # The explicit check's message, not a bare KeyError('KAS') (which would match "KAS" too).
    with pytest.raises(ValueError, match=r"mode classification needs marker\(s\) KAS, which the model input lacks"):
        classify_mode(np.ones(9), data)


# --- what is not real and positive is reported, not dropped ----------------------------------------


def test_negative_stiffness_is_reported_unstable():
    data = one_dof_input(-K_STAPES, 1e-4)
    M, D, K, _ = matrices(data)
    undamped = undamped_modes(M, K)
    assert undamped["status"].count("negative") == 1 and len(undamped["frequencies_hz"]) == 9
    assert "negative" in undamped["note"]
    damped = damped_modes(M, D, K)
    assert damped["unstable"].sum() == 1
    assert damped["damping_ratios"][damped["unstable"]][0] == pytest.approx(-1.0)
    with pytest.raises(ValueError, match="unstable"):
        time_response(M, D, K, matrices(data)[3], 1000.0)


def test_circulatory_stiffness_gives_a_reported_complex_pair():
    data = base_input()
    M, D, _, _ = matrices(data)
    assert M[7, 8] == 0  # the stapes' principal axes are the model axes here
    # Distinct w^2 per coordinate, except alpha_stapes and gamma_stapes, which a skew (circulatory)
    # coupling s turns into the flutter pair w0^2 +- i s / sqrt(M77 M88).
    w2 = (2 * np.pi * np.array([500, 700, 900, 1100, 1300, 1500, 1700, 2000, 2000.0])) ** 2
    K = np.diag(np.diag(M) * w2)
    s = 0.1 * w2[7] * np.sqrt(M[7, 7] * M[8, 8])
    K[7, 8], K[8, 7] = s, -s
    undamped = undamped_modes(M, K)
    assert undamped["complex"].sum() == 2 and len(undamped["frequencies_hz"]) == 9
    pair = undamped["eigenvalues_rad2_s2"][undamped["complex"]]
    assert np.allclose(pair, w2[7] * (1 + np.array([-0.1j, 0.1j])), rtol=1e-12, atol=0)
    assert np.allclose(undamped["eigenvalues_rad2_s2"][~undamped["complex"]], w2[:7], rtol=1e-12, atol=0)
    assert "2 complex" in undamped["note"]
    summary = modal_summary(M, D, K)
    assert summary["undamped_status"].count("complex") == 2
    json.dumps(summary, allow_nan=False)


# --- the summary -----------------------------------------------------------------------------------


def test_modal_summary_is_json_with_the_promised_keys():
    data = base_input()
    M, D, K, _ = matrices(data)
    summary = modal_summary(M, D, K, data)
    parsed = json.loads(json.dumps(summary, allow_nan=False))
    assert {"undamped_frequencies_hz", "complex_eigenvalues", "modes"} <= set(parsed)
    assert parsed["coordinates"] == list(assembly.COORDINATES)
    assert len(parsed["undamped_frequencies_hz"]) == 9
    assert parsed["complex_eigenvalues"].startswith("all 9 eigenvalues")
    assert len(parsed["modes"]) == 9
    first = parsed["modes"][0]
    assert {"natural_frequency_hz", "damping_ratio", "shape", "classification"} <= set(first)
    assert np.shape(first["shape"]) == (9, 2)
    assert 0 <= first["classification"]["piston_share"] <= 1
    frequencies = [mode["natural_frequency_hz"] for mode in parsed["modes"]]
    assert frequencies == sorted(frequencies)
    # With Rayleigh damping D = a M + b K the modes are the undamped ones: |s_k| = w_k exactly and the damping
    # ratio is a / (2 w_k) + b w_k / 2 (the closed form of proportional damping), for every underdamped mode.
    w = 2 * np.pi * np.asarray(parsed["undamped_frequencies_hz"])
    a, b = 0.05 * w[0], 0.05 / w[-1]
    rayleigh = modal_summary(M, a * M + b * K, K, data)
    np.testing.assert_allclose([m["natural_frequency_hz"] for m in rayleigh["modes"]], w / (2 * np.pi), rtol=1e-9)
    np.testing.assert_allclose([m["damping_ratio"] for m in rayleigh["modes"]], a / (2 * w) + b * w / 2, rtol=1e-9)


def test_normalize_shape_is_unique_up_to_a_complex_factor():
    rng = np.random.default_rng(9)
    shape = rng.normal(size=9) + 1j * rng.normal(size=9)
    normalized = normalize_shape(shape)
    assert np.allclose(normalize_shape(shape * (-2.5 + 0.3j)), normalized, rtol=0, atol=1e-15)
    k = np.argmax(np.abs(shape))
    assert normalized[k].imag == 0 and normalized[k].real > 0
    assert np.linalg.norm(normalized) == pytest.approx(1.0, rel=1e-15)


def test_an_element_that_delivers_energy_is_flagged_by_model_and_analyze(cli, tmp_path):
    """Issue 22's reproduction: lig_mallei_anterius's rotational block [[2e-5, 1.5e-4], [1.5e-4, 3e-5]] N*m/rad has
    a negative eigenvalue, 2.5e-5 - sqrt(0.5e-5^2 + 1.5e-4^2), though the assembled K stays passive."""
    import copy

    from pipeline.core.specimen import load_specimen
    from pipeline.stages import model

    from conftest import GP_SEED

    model_input = copy.deepcopy(model.specimen_model_input(load_specimen(GP_SEED), tmp_path / "none")[0])
    element = next(e for e in model_input["elements"] if e["name"] == "lig_mallei_anterius")
    K = np.diag(np.asarray(element["stiffness"], dtype=float))
    K[3:5, 3:5] = [[2e-5, 1.5e-4], [1.5e-4, 3e-5]]
    element["stiffness"] = K.tolist()
    source = tmp_path / "bad.json"
    source.write_text(json.dumps(model_input))
    built = cli("model", "--input", source, "-o", tmp_path / "m.json")
    assert built.status == 0
    warnings = [line for line in built.err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "lig_mallei_anterius stiffness" in warnings[0], built.err
    expected = 2.5e-5 - np.hypot(0.5e-5, 1.5e-4)
    for argv in (
        ["analyze", tmp_path / "m.json", "--json"],  # no model input beside: model.json's record
        ["analyze", tmp_path / "m.json", "--input", source, "--json"],
    ):
        result = cli(*argv)
        assert result.status == 0 and result.err.count("warning:") == 1 and "lig_mallei_anterius" in result.err
        stiffness = result.json()["elements"]["lig_mallei_anterius"]["stiffness"]
        assert stiffness["passive"] is False
        assert stiffness["min_eigenvalue"] == pytest.approx(expected, rel=1e-9)
        assert result.json()["elements"]["lig_annulare"]["stiffness"]["passive"] is True
        assert result.json()["static_stability"]["chain"]["stable"] is True
