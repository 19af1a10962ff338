"""Stage 08 export: MJCF checked with the real MuJoCo, state space against stage 07's analysis, tables, -o FILE / DIR.

The model is the seed's guinea-pig chain (raw_ct/gp-seed, which needs no
meshes); its annular ligament's 6x6 stiffness is not symmetric, so the part
that only the circulatory callback (pipeline.dynamics.mujoco_callback) applies
is present. Meshes are the shipped openear-alpha bones, turned by a made-up
model frame.
"""

import contextlib
import copy
import io
import os
import re
import shutil
import subprocess
import time
import tomllib
import xml.etree.ElementTree as ET
import zipfile

import mujoco
import numpy as np
import pandas as pd
import pytest
import scipy.io
import scipy.linalg
from scipy.spatial import cKDTree

from pipeline.dynamics import mjcf, assembly, statespace, mujoco_callback
from pipeline.dynamics.modes import damped_modes, undamped_modes
from pipeline.dynamics.response import frequency_grid, frequency_response, output_rows
from pipeline.stages import model, export
from pipeline.core import files
from pipeline.report import tables, stage_lines
from pipeline.cli import build_parser
from pipeline.core.specimen import load_specimen

from conftest import REPO, SAMPLE, one_line_error, random_rotation

SEED = REPO / "raw_ct" / "gp-seed"


@pytest.fixture(scope="module")
def seed_model(tmp_path_factory):
    model_input, _ = model.specimen_model_input(load_specimen(SEED), tmp_path_factory.mktemp("none"))
    return model_input, assembly.assemble(model_input)


@pytest.fixture(scope="module")
def seed_xml(seed_model, tmp_path_factory):
    folder = tmp_path_factory.mktemp("mjcf")
    export.write_mjcf_files(folder, "chain.xml", *seed_model, "gp-seed", "test")
    return folder / "chain.xml"


@pytest.fixture(scope="module")
def mesh_xml(seed_model, tmp_path_factory):
    """The shipped openear-alpha bones as geoms, turned into a made-up model frame."""
    folder = tmp_path_factory.mktemp("mesh")
    rotation = random_rotation(np.random.default_rng(14))
    origin = np.array([1.5, -2.0, 0.7])
    meshes_mm, _ = export.bone_meshes_mm(SAMPLE)
    meshes = mjcf.bone_meshes_in_model(meshes_mm, origin, rotation)
    export.write_mjcf_files(folder, "chain.xml", *seed_model, "meshes", "test", meshes, "test bones")
    return folder / "chain.xml", meshes_mm, origin, rotation


def loaded(path):
    mj = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(mj)
    mujoco.mj_forward(mj, data)
    return mj, data


def mujoco_bodies(mj, data):
    """Mass, centre of mass and inertia tensor (model frame) of MuJoCo's loaded bodies."""
    out = {}
    for name in assembly.BODIES:
        k = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, name)
        rotation = data.ximat[k].reshape(3, 3)
        out[name] = (mj.body_mass[k], data.xipos[k].copy(), rotation @ np.diag(mj.body_inertia[k]) @ rotation.T)
    return out


def assert_bodies_equal(mj, data, bodies):
    for name, (mass, center, inertia) in mujoco_bodies(mj, data).items():
        body = bodies[name]
        tensor = np.asarray(body["inertia"])
        errors = (
            abs(mass / body["mass"] - 1),
            np.linalg.norm(center - body["center_of_mass"]) / np.linalg.norm(body["center_of_mass"]),
            np.abs(inertia - tensor).max() / np.abs(tensor).max(),
        )
        print(
            f"{name}: MuJoCo against the model input: mass {errors[0]:.1e}, centre {errors[1]:.1e}, "
            f"inertia {errors[2]:.1e}"
        )
        assert max(errors) <= 1e-9, (name, errors)


def test_mujoco_loads_the_bodies_and_mass_matrix_of_the_model(seed_model, seed_xml):
    model_input, assembled = seed_model
    mj, data = loaded(seed_xml)
    assert_bodies_equal(mj, data, model_input["bodies"])
    assert [mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, k) for k in range(mj.njnt)] == list(assembly.COORDINATES)
    full = np.zeros((mj.nv, mj.nv))
    mujoco.mj_fullM(mj, data, full)
    scale = 1 / np.sqrt(np.diag(assembled["M"]))
    assert np.abs((full - assembled["M"]) * np.outer(scale, scale)).max() <= 1e-12


def test_ellipsoids_have_the_bodies_inertia(seed_model, seed_xml):
    """MuJoCo's own inertia of each ellipsoid geom, given the body's mass, is the body's tensor."""
    tree = ET.parse(seed_xml)
    root = tree.getroot()
    root.find("compiler").set("inertiafromgeom", "true")
    for body in root.iter("body"):
        body.remove(body.find("inertial"))
        body.find("geom").set("mass", repr(float(seed_model[0]["bodies"][body.get("name")]["mass"])))
    mj = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    data = mujoco.MjData(mj)
    mujoco.mj_forward(mj, data)
    for name, (_, center, inertia) in mujoco_bodies(mj, data).items():
        body = seed_model[0]["bodies"][name]
        assert np.abs(inertia - np.asarray(body["inertia"])).max() <= 1e-9 * np.abs(body["inertia"]).max()
        assert np.allclose(center, body["center_of_mass"], rtol=0, atol=1e-15)


def test_mesh_geoms_sit_on_the_bones_and_add_no_inertia(seed_model, mesh_xml):
    path, meshes_mm, origin, rotation = mesh_xml
    mj, data = loaded(path)
    assert_bodies_equal(mj, data, seed_model[0]["bodies"])
    assert mj.ngeom == 3
    for g in range(mj.ngeom):
        bone = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_GEOM, g)
        mesh = mj.geom_dataid[g]
        start, count = mj.mesh_vertadr[mesh], mj.mesh_vertnum[mesh]
        world = mj.mesh_vert[start : start + count] @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        expected = (meshes_mm[bone][0] - origin) @ rotation.T * 1e-3  # docs/design.md: the model frame, m
        distance, _ = cKDTree(expected).query(world)
        back, _ = cKDTree(world).query(expected)
        # float32 STL: 1e-10 m on bones a few mm from the origin.
        assert max(distance.max(), back.max()) < 1e-9, bone
        assert mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_BODY, mj.geom_bodyid[g]) == mjcf.BODY_OF_BONE[bone]


def test_tendons_give_the_symmetric_parts_of_k_and_d(seed_model):
    model_input, assembled = seed_model
    tendons, left_out = mjcf.element_tendons(model_input)
    k_tendons, d_tendons = mjcf.tendon_matrices(tendons)
    k_sym, k_skew = mjcf.split_symmetric(assembled["K"])
    assert mjcf.relative_scaled_error(k_tendons, k_sym, assembled["M"]) <= 1e-14
    assert mjcf.relative_scaled_error(d_tendons, mjcf.split_symmetric(assembled["D"])[0], assembled["M"]) <= 1e-14
    # The annular ligament's KRYg / KRgY (-1.57e-2 / -1.6e-2) is the only antisymmetric part; it is named.
    assert [(e["element"], e["matrix"]) for e in left_out] == [("lig_annulare", "stiffness")]
    # (KRYg - KRgY) / 2: the 'lever-arm' reading -1.57e-2 (docs/design.md, Readings) against the printed
    # KRgY of the seed's table; measured 0 (2026-12-14)
    printed = tomllib.loads((REPO / "pipeline" / "core" / "seed_tables" / "table_4_6.toml").read_text())
    annular = printed["elements"]["lig_annulare"]["stiffness_block"]
    assert np.abs(k_skew).max() == pytest.approx(abs(-1.57e-2 - annular["KRgY"]) / 2, rel=1e-14)
    # Diagonal elements are one tendon per component: length G[r] . q, stiffness and damping as given.
    tensor = next(t for t in tendons if t["name"] == "musculus_tensor_tympani_y")
    element = next(e for e in model_input["elements"] if e["name"] == "musculus_tensor_tympani")
    bodies = {n: {"center_of_mass": np.asarray(b["center_of_mass"])} for n, b in model_input["bodies"].items()}
    jacobian = assembly.element_jacobian(element, bodies, {k: np.asarray(v) for k, v in model_input["markers"].items()})
    assert np.array_equal(tensor["coefficients"], jacobian[1])
    assert (tensor["stiffness"], tensor["damping"]) == (element["stiffness"][1], element["damping"][1])


def test_rank_one_terms_are_exact_for_mixed_units_and_indefinite_matrices():
    rng = np.random.default_rng(3)
    scale = np.array([1, 1, 1, 1e-3, 1e-3, 1e-3])  # N/m against N*m/rad: six orders apart
    square = rng.normal(size=(6, 6))
    matrix = (square + square.T) * np.outer(scale, scale)  # indefinite, like a non-passive element
    terms = mjcf.rank_one_terms(matrix)
    assert any(value < 0 for _, _, value in terms)
    rebuilt = sum(value * np.outer(w, w) for _, w, value in terms)
    assert np.abs((rebuilt - matrix) / np.outer(scale, scale)).max() <= 1e-13
    assert all(w[p] == 1.0 for p, w, _ in terms)


def test_mujoco_linearization_has_the_pipelines_eigenfrequencies(seed_model, seed_xml):
    """mjd_transitionFD of the loaded file: continuous poles log(z)/dt against the pipeline's, printed and bounded."""
    model_input, assembled = seed_model
    M, D, K = assembled["M"], assembled["D"], assembled["K"]
    mj, data = loaded(seed_xml)
    n, dt = mj.nv, mj.opt.timestep
    A = np.zeros((2 * n, 2 * n))
    B = np.zeros((2 * n, mj.nu))
    mujoco.mjd_transitionFD(mj, data, 1e-6, True, A, B, None, None)
    poles_mj = np.log(np.linalg.eigvals(A).astype(complex)) / dt
    poles = damped_modes(M, D, K)
    difference, match = mjcf.matched_relative_difference(poles_mj, poles["all_poles"])
    upper = poles_mj.imag >= 0
    print("\nMuJoCo (mjd_transitionFD, log(z)/dt) against the pipeline, gp-seed, timestep", dt, "s")
    for s, p, d in sorted(
        zip(poles_mj[upper], poles["all_poles"][match][upper], difference[upper]), key=lambda t: abs(t[1])
    ):
        print(f"  {abs(s) / 2 / np.pi:9.2f} Hz  {abs(p) / 2 / np.pi:9.2f} Hz  difference {d:.2e}")
    # The Euler map's error is first order in |s| dt: within |s| dt for every pole (dt |s| <= 0.01 by construction).
    assert np.all(difference <= np.abs(poles["all_poles"][match]) * dt)
    assert difference.max() <= 0.01
    # ... and it is all the Euler map's: MuJoCo's poles are the pipeline's model stepped by semi-implicit Euler.
    k_sym, d_sym = mjcf.split_symmetric(K)[0], mjcf.split_symmetric(D)[0]
    stepped, _ = mjcf.matched_relative_difference(
        poles_mj, mjcf.discrete_poles(mjcf.euler_transition(M, d_sym, k_sym, dt), dt)
    )
    assert stepped.max() <= 1e-8
    # The continuous model read back from MuJoCo's matrix: M^-1 K and M^-1 D of the symmetric parts.
    root = np.sqrt(np.diag(M))
    for recovered, exact in (
        (-A[n:, :n] / dt, np.linalg.solve(M, k_sym)),
        ((np.eye(n) - A[n:, n:]) / dt, np.linalg.solve(M, d_sym)),
    ):
        error = np.abs((recovered - exact) * root[:, None] / root[None, :]).max()
        assert error <= 1e-9 * np.abs(exact * root[:, None] / root[None, :]).max()
    # Undamped: MuJoCo's against the pipeline's with the full (non-symmetric) K: the left-out part, as stated.
    undamped_mj = np.sort(np.sqrt(np.linalg.eigvals(-A[n:, :n] / dt).real)) / (2 * np.pi)
    undamped = undamped_modes(M, K)["frequencies_hz"]
    change = np.abs(undamped_mj - undamped) / undamped
    print("  undamped, MuJoCo against the pipeline's full K:", " ".join(f"{c:.1e}" for c in change))
    stated = mjcf.approximation(assembled, mjcf.element_tendons(model_input)[0], dt)["undamped_frequency_change"]
    assert 1e-8 < stated < 1e-6  # the antisymmetric 1.5e-4 N/rad moves the frequencies, a little
    assert change.max() <= 1.1 * stated + 1e-9
    # The actuator is the excitation: MuJoCo's joint-space force per newton is h / amplitude.
    force = M @ (B[n:, 0] / dt)
    expected = assembled["h"] / assembled["excitation"]["amplitude_N"]
    assert np.abs((force - expected) / root).max() <= 1e-9 * np.abs(expected / root).max()


def test_stated_approximation_is_what_the_antisymmetric_part_does(seed_model):
    _, assembled = seed_model
    M, K = assembled["M"], assembled["K"]
    full = undamped_modes(M, K)["frequencies_hz"]
    symmetric = undamped_modes(M, 0.5 * (K + K.T))["frequencies_hz"]
    stated = mjcf.approximation(assembled, mjcf.element_tendons(seed_model[0])[0], 1e-7)
    assert stated["undamped_frequency_change"] == pytest.approx(np.max(np.abs(symmetric - full) / full), rel=1e-3)


# --- the circulatory callback, velocity sensors, mesh inertia ----------------------------------


@pytest.fixture(scope="module")
def strong_model(seed_model):
    """The seed with a circulatory part in K and in D large enough to matter (5-7 % of the forced response).

    The annular ligament's antisymmetric stiffness 30 times the seed's; the incudo-stapedial joint's damping
    gets an antisymmetric y-gamma pair of 0.3 sqrt(C_yy C_gg). Both stay stable (checked by the FRF below).
    """
    model_input = copy.deepcopy(seed_model[0])
    annular = next(e for e in model_input["elements"] if e["name"] == "lig_annulare")
    symmetric, skew = mjcf.split_symmetric(annular["stiffness"])
    annular["stiffness"] = (symmetric + 30 * skew).tolist()
    joint = next(e for e in model_input["elements"] if e["name"] == "incudo_stapedial_joint")
    damping = np.diag(joint["damping"])
    coupling = 0.3 * np.sqrt(damping[1, 1] * damping[5, 5])
    damping[1, 5] += coupling
    damping[5, 1] -= coupling
    joint["damping"] = damping.tolist()
    return model_input, assembly.assemble(model_input)


@pytest.fixture(scope="module")
def strong_xml(strong_model, tmp_path_factory):
    folder = tmp_path_factory.mktemp("strong")
    export.write_mjcf_files(folder, "chain.xml", *strong_model, "strong", "test")
    return folder / "chain.xml"


def sensor_index(mj, name, component):
    """The sensordata index of one component of a named sensor."""
    return mj.sensor_adr[mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SENSOR, name)] + component


def mujoco_frequency_response(path, frequencies, callback):
    """MuJoCo's own frequency response per newton of ctrl at the umbo and footplate sensors (y), from rest.

    MuJoCo's semi-implicit Euler step is v+ = v + dt qacc(q, v, u): the velocity rows of mjd_transitionFD's
    matrices, less the identity and over dt, are d(qacc)/d(q, v) and d(qacc)/du, MuJoCo's continuous
    dynamics whatever the timestep. H(s) = C (s I - A_c)^-1 B_c with C its sensors' rows.
    """
    mj, data = loaded(path)
    n, dt = mj.nv, mj.opt.timestep
    A, B = np.zeros((2 * n, 2 * n)), np.zeros((2 * n, mj.nu))
    C = np.zeros((mj.nsensordata, 2 * n))
    with mujoco_callback.installed() if callback else contextlib.nullcontext():
        mujoco.mjd_transitionFD(mj, data, 1e-6, True, A, B, C, None)
    A_c = np.block([[np.zeros((n, n)), np.eye(n)], [A[n:, :n] / dt, (A[n:, n:] - np.eye(n)) / dt]])
    b = np.concatenate([np.zeros(n), B[n:, 0] / dt])
    s = 2j * np.pi * frequencies
    states = np.linalg.solve(s[:, None, None] * np.eye(2 * n) - A_c, np.broadcast_to(b, (len(s), 2 * n))[..., None])
    return {
        f"{output}_{kind}": states[..., 0] @ C[sensor_index(mj, f"{output}_{kind}", 1)]
        for output in ("umbo", "footplate")
        for kind in ("position", "velocity")
    }


def relative_frf_errors(model, path, callback):
    """max |H_mujoco - H| / |H| over 100 Hz - 10 kHz per sensor; H the pipeline's response of M, D, K directly."""
    model_input, assembled = model
    frequencies = frequency_grid(100.0, 10_000.0, 2000)
    expected = frequency_response(
        assembled["M"],
        assembled["D"],
        assembled["K"],
        assembled["h"],
        frequencies,
        outputs=output_rows(model_input),
        amplitude_n=assembled["excitation"]["amplitude_N"],
    )["outputs"]
    errors = {}
    for name, values in mujoco_frequency_response(path, frequencies, callback).items():
        output, kind = name.split("_")
        reference = expected[output]["displacement_per_N" if kind == "position" else "velocity_per_N"]["value"]
        relative = np.abs(values - reference) / np.abs(reference)
        errors[name] = (relative.max(), frequencies[relative.argmax()])
    return errors


def stated_forced_response_change(path):
    """What chain.xml's header says the forced response changes without the callback: output -> (relative, Hz)."""
    header = path.read_text().split("-->")[0]
    return {
        name: (float(value), float(hz))
        for value, name, hz in re.findall(r"(\d\.\d\de-\d\d) \((\w+) displacement, at (\d+) Hz\)", header)
    }


def test_mujoco_with_the_circulatory_callback_has_the_models_frequency_response(seed_model, seed_xml):
    """gp-seed: MuJoCo with the callback reproduces the pipeline's FRF to 1e-6; without, it is off as the header says."""
    with_callback = relative_frf_errors(seed_model, seed_xml, callback=True)
    without = relative_frf_errors(seed_model, seed_xml, callback=False)
    print("\nMuJoCo's FRF against the pipeline's (M, D, K), gp-seed, 100 Hz - 10 kHz, max relative:")
    for name in with_callback:
        print(
            f"  {name:20s} with the callback {with_callback[name][0]:.1e}   without {without[name][0]:.2e} "
            f"(at {without[name][1]:.0f} Hz)"
        )
    assert max(value for value, _ in with_callback.values()) <= 1e-6
    # Without it the annular ligament's antisymmetric 1.6e-4 N/rad (of 50 N/m) is a first-order effect:
    # Z - K_a has the response c Z^-1 h + c Z^-1 K_a Z^-1 h + O(K_a^2), Z = K - w^2 M + i w D. ...
    _, assembled = seed_model
    M, D, K, h = (assembled[k] for k in ("M", "D", "K", "h"))
    frequencies = frequency_grid(100.0, 10_000.0, 2000)
    w = 2 * np.pi * frequencies[:, None, None]
    Z = K - w**2 * M + 1j * w * D
    response = np.linalg.solve(Z, np.broadcast_to(h, (len(frequencies), 9))[..., None])
    change = np.linalg.solve(Z, (K - K.T) / 2 @ response)
    row = output_rows(seed_model[0])["footplate"]
    first_order = np.abs(change[..., 0] @ row) / np.abs(response[..., 0] @ row)
    assert 1e-4 <= first_order.max() <= 1e-2
    assert without["footplate_position"][0] == pytest.approx(first_order.max(), rel=1e-2)
    assert without["footplate_position"][1] == frequencies[first_order.argmax()]
    # ... and exactly what the file's header states (3 digits), computed by the pipeline from the tendons' K and D.
    stated = stated_forced_response_change(seed_xml)
    assert set(stated) == {"umbo", "footplate"}
    for output, (value, hz) in stated.items():
        measured, at_hz = without[f"{output}_position"]
        assert abs(measured - value) <= 0.005 * value and abs(at_hz - hz) <= 1, (output, measured, value)


def test_mujoco_callback_applies_the_antisymmetric_stiffness_and_damping(strong_model, strong_xml):
    """A circulatory part in K and in D of 5-7 % of the response: both applied, with the right signs and sides."""
    with_callback = relative_frf_errors(strong_model, strong_xml, callback=True)
    without = relative_frf_errors(strong_model, strong_xml, callback=False)
    print(
        "\nstrong circulatory part: with the callback",
        {k: f"{v[0]:.1e}" for k, v in with_callback.items()},
        "without",
        {k: f"{v[0]:.1e}" for k, v in without.items()},
    )
    assert max(value for value, _ in with_callback.values()) <= 1e-6
    assert without["footplate_position"][0] >= 0.02 and without["umbo_position"][0] >= 0.01
    # The file holds the antisymmetric parts of the assembled K and D exactly (81 numbers each, row-major).
    mj, _ = loaded(strong_xml)
    K_a, D_a = mujoco_callback.circulatory_matrices(mj)
    _, assembled = strong_model
    assert np.array_equal(K_a, (assembled["K"] - assembled["K"].T) / 2)
    assert np.array_equal(D_a, (assembled["D"] - assembled["D"].T) / 2)
    assert np.abs(D_a).max() > 1e-6 * np.abs(assembled["D"]).max()


def test_mujoco_callback_is_scoped_and_leaves_other_models_and_callbacks_alone(strong_xml):
    """The dispatcher is process-wide: it must touch only models that carry the fields, once, and chain."""
    mj, data = loaded(strong_xml)
    other = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body><joint name="j" type="slide" stiffness="3"/><geom size="0.1"/></body>'
        "</worldbody></mujoco>"
    )
    other_data = mujoco.MjData(other)
    rng = np.random.default_rng(22)
    data.qpos[:] = rng.normal(size=mj.nq) * 1e-6
    data.qvel[:] = rng.normal(size=mj.nv) * 1e-3
    other_data.qpos[:] = [0.2]

    def passive(model, state):
        mujoco.mj_forward(model, state)
        return state.qfrc_passive.copy()

    K_a, D_a = mujoco_callback.circulatory_matrices(mj)
    expected = -(K_a @ data.qpos + D_a @ data.qvel)
    assert np.array_equal(mujoco_callback.circulatory_force(mj, data), expected)
    assert not np.any(mujoco_callback.circulatory_force(other, other_data))
    calls = []

    def users_callback(model, state):
        calls.append(model is other)

    assert mujoco.get_mjcb_passive() is None
    bare, bare_other = passive(mj, data), passive(other, other_data)
    try:
        mujoco.set_mjcb_passive(users_callback)
        with mujoco_callback.installed(), mujoco_callback.installed():  # installed twice: still added once
            rounding = 4 * np.finfo(float).eps * np.abs(bare).max()  # the tendons' forces are 1e6 times larger
            assert np.allclose(passive(mj, data) - bare, expected, rtol=1e-9, atol=rounding)
            assert np.abs(expected).max() > 1e3 * rounding
            assert np.array_equal(passive(other, other_data), bare_other)  # no fields: untouched
            with mujoco_callback.skipped(mj):
                assert np.array_equal(passive(mj, data), bare)
            assert calls == [False, True, False]  # the user's callback still runs, after the force
            # MuJoCo's Python bindings compile no model while a Python callback is installed: said in one line.
            with pytest.raises(
                ValueError,
                match=r"^\S*chain.xml: MuJoCo cannot compile a model while a Python "
                r"passive callback is installed; [^\n]*$",
            ):
                mujoco_callback.load_model(strong_xml)
        assert mujoco.get_mjcb_passive() is users_callback
    finally:
        mujoco.set_mjcb_passive(None)
    assert np.array_equal(passive(mj, data), bare)
    assert mujoco_callback.load_model(strong_xml).nv == 9


def test_mujoco_undamped_frequencies_from_its_m_and_k_are_the_models(seed_model, seed_xml):
    """The check's undamped frequencies: MuJoCo's own M (mj_fullM) and K (its linearization), against the model's."""
    model_input, assembled = seed_model
    expected = undamped_modes(assembled["M"], assembled["K"])["frequencies_hz"]
    mj, data = loaded(seed_xml)
    n, dt = mj.nv, mj.opt.timestep
    mass = np.zeros((n, n))
    mujoco.mj_fullM(mj, data, mass)
    differences = {}
    for callback in (False, True):
        A = np.zeros((2 * n, 2 * n))
        with mujoco_callback.installed() if callback else contextlib.nullcontext():
            mujoco.mjd_transitionFD(mj, data, 1e-6, True, A, None, None, None)
        stiffness = -mass @ A[n:, :n] / dt  # v+ = v - dt M^-1 K q: K = -M (dv+/dq) / dt
        # K - w^2 M: the generalized eigenproblem, solved independently of the pipeline's undamped_modes.
        found = np.sort(np.sqrt(scipy.linalg.eigvals(stiffness, mass).real)) / (2 * np.pi)
        differences[callback] = np.abs(found - expected) / expected
    print(
        f"\nundamped frequencies, MuJoCo against the model: without the callback "
        f"{differences[False].max():.1e}, with it {differences[True].max():.1e}"
    )
    stated = mjcf.approximation(assembled, mjcf.element_tendons(model_input)[0], dt)["undamped_frequency_change"]
    assert differences[False].max() == pytest.approx(stated, rel=0.05)  # the antisymmetric part, 8.6e-8
    assert differences[True].max() <= 1e-9
    check = mjcf.mujoco_check(seed_xml, model_input, assembled)["linearization"]
    assert np.max(check["undamped_frequency_difference"]) == pytest.approx(differences[False].max(), rel=0.05)
    assert np.max(check["undamped_frequency_difference_callback"]) <= 1e-9


def test_mjcf_velocity_sensors_read_the_models_velocities(seed_model, seed_xml):
    model_input, assembled = seed_model
    mj, data = loaded(seed_xml)
    rng = np.random.default_rng(8)
    # At rest: the point's velocity J(P) q' in the world (= model) frame: the state space's velocity outputs.
    velocity = rng.normal(size=mj.nv) * 1e-3
    data.qvel[:] = velocity
    mujoco.mj_forward(mj, data)
    bodies = {name: {"center_of_mass": np.asarray(b["center_of_mass"])} for name, b in model_input["bodies"].items()}
    arrays = statespace.statespace_arrays(model_input, assembled)
    state = np.concatenate([np.zeros(mj.nv), velocity])
    for output, (body, marker, _) in mjcf.OUTPUTS.items():
        jacobian = assembly.body_point_jacobian(body, bodies[body]["center_of_mass"], model_input["markers"][marker])[
            :3
        ]
        reading = data.sensordata[sensor_index(mj, f"{output}_velocity", 0) :][:3]
        assert np.allclose(reading, jacobian @ velocity, rtol=0, atol=1e-12 * np.abs(jacobian @ velocity).max())
        row = arrays["output_names"].index(f"{output}_velocity")
        assert reading[1] == pytest.approx(arrays["C"][row] @ state, rel=1e-12)
    # Away from rest (0.05 rad, 50 um): the time derivative of the position sensor, in the world frame
    # (a velocimeter would read it in the turned site frame, 5e-2 off).
    data.qpos[:] = rng.normal(size=mj.nq) * np.where([name[0] in "xyz" for name in assembly.COORDINATES], 5e-5, 5e-2)
    mujoco.mj_forward(mj, data)
    readings = {name: data.sensordata[sensor_index(mj, f"{name}_velocity", 0) :][:3].copy() for name in mjcf.OUTPUTS}
    step = 1e-4
    positions = []
    for sign in (1, -1):
        moved = mujoco.MjData(mj)
        moved.qpos[:] = data.qpos + sign * step * velocity  # every joint is a slide or hinge: qpos' = qvel
        mujoco.mj_forward(mj, moved)
        positions.append(
            {name: moved.sensordata[sensor_index(mj, f"{name}_position", 0) :][:3].copy() for name in mjcf.OUTPUTS}
        )
    for name, reading in readings.items():
        rate = (positions[0][name] - positions[1][name]) / (2 * step)
        assert np.abs(reading - rate).max() <= 1e-6 * np.abs(rate).max(), name


def test_mjcf_mesh_assets_give_the_bones_exact_volume(mesh_xml):
    """With geometry inertia on, MuJoCo's mesh volume is the bone's (legacy gave the stapes 4.39 mm^3 for 2.31)."""
    path, meshes_mm, origin, rotation = mesh_xml
    root = ET.parse(path).getroot()
    assert all(mesh.get("inertia") == "exact" for mesh in root.iter("mesh"))
    root.find("compiler").set("inertiafromgeom", "true")
    for body in root.iter("body"):
        body.remove(body.find("inertial"))
        for geom in body.iter("geom"):
            geom.set("density", "1")  # mass in kg = volume in m^3
    text = ET.tostring(root, encoding="unicode").replace('meshdir="meshes"', f'meshdir="{path.parent / "meshes"}"')
    mj = mujoco.MjModel.from_xml_string(text)
    data = mujoco.MjData(mj)
    mujoco.mj_forward(mj, data)
    for body, bones in (("MIC", ("malleus", "incus")), ("stapes", ("stapes",))):
        # The divergence theorem over the bones' triangles (model frame, m): volume and centroid.
        volume, moment = 0.0, np.zeros(3)
        for bone in bones:
            vertices = (meshes_mm[bone][0] - origin) @ rotation.T * 1e-3
            a, b, c = (vertices[meshes_mm[bone][1][:, k]] for k in range(3))
            tetra = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6
            volume += tetra.sum()
            moment += (tetra[:, None] * (a + b + c) / 4).sum(axis=0)
        index = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, body)
        print(f"{body}: MuJoCo {mj.body_mass[index] * 1e9:.4f} mm^3, the bones {volume * 1e9:.4f} mm^3")
        assert mj.body_mass[index] == pytest.approx(volume, rel=1e-5)  # float32 STL
        assert np.abs(data.xipos[index] - moment / volume).max() <= 1e-5 * np.abs(moment / volume).max()


# --- state space ---------------------------------------------------------------------------


def test_poles_of_a_are_the_models(seed_model):
    model_input, assembled = seed_model
    arrays = statespace.statespace_arrays(model_input, assembled)
    M, D, K = assembled["M"], assembled["D"], assembled["K"]
    n = M.shape[0]
    # The quadratic eigenproblem as a pencil, without M^-1: an independent route to the poles. Congruence
    # with S = diag(M)^-1/2 and time in units of 1/w0 keep every block near 1 (QZ does not balance).
    scale = np.diag(1 / np.sqrt(np.diag(M)))
    M_, D_, K_ = (scale @ X @ scale for X in (M, D, K))
    w0 = np.sqrt(np.abs(K_).max())
    left = np.block([[np.zeros((n, n)), np.eye(n)], [-K_ / w0**2, -D_ / w0]])
    right = np.block([[np.eye(n), np.zeros((n, n))], [np.zeros((n, n)), M_]])
    pencil = w0 * scipy.linalg.eigvals(left, right)
    difference, _ = mjcf.matched_relative_difference(np.linalg.eigvals(arrays["A"]), pencil)
    assert difference.max() <= 1e-9


def test_frequency_response_of_the_state_space_is_stage_07s(seed_model):
    model_input, assembled = seed_model
    arrays = statespace.statespace_arrays(model_input, assembled)
    frequencies = frequency_grid(n=200)
    response = frequency_response(
        assembled["M"], assembled["D"], assembled["K"], assembled["h"], frequencies, outputs=output_rows(model_input)
    )
    A, B, C = arrays["A"], arrays["B"], arrays["C"]
    s = 2j * np.pi * frequencies
    transfer = np.linalg.solve(s[:, None, None] * np.eye(A.shape[0]) - A, np.broadcast_to(B, (len(s),) + B.shape))
    values = np.einsum("oi,fi->fo", C, transfer[..., 0]) + arrays["D"][:, 0]
    for k, name in enumerate(arrays["output_names"][:4]):  # displacements and velocities; the rest below
        output, kind = name.rsplit("_", 1)
        expected = response["outputs"][output][f"{kind}_per_N"]["value"]
        assert np.abs(values[:, k] - expected).max() <= 1e-9 * np.abs(expected).max(), name
        assert np.all(np.abs(values[:, k] / expected - 1) <= 1e-9), name


@pytest.fixture(scope="module")
def human_model(seed_model):
    """gp-seed's model input with a footplate area (human's 3.32 mm^2, Sorge 2018 as species/human.toml gives it)."""
    model_input = copy.deepcopy(seed_model[0])
    model_input["acoustics"]["footplate_area_mm2"] = 3.32
    return model_input, assembly.assemble(model_input)


def _transfer(arrays, frequencies, column):
    A, B, C = arrays["A"], arrays["B"], arrays["C"]
    s = 2j * np.pi * np.asarray(frequencies)
    x = np.linalg.solve(
        s[:, None, None] * np.eye(A.shape[0]) - A, np.broadcast_to(B[:, column, None], (len(s), A.shape[0], 1))
    )[..., 0]
    return {name: x @ C[k] for k, name in enumerate(arrays["output_names"])}


def test_per_pascal_input_and_volume_velocity_match_the_response_of_stage_07(human_model):
    """The sound-pressure input against frequency_response's own per-pascal route (tm area), and
    U = A_fp v_footplate (the piston's volume velocity) against it times the footplate area."""
    model_input, assembled = human_model
    arrays = statespace.statespace_arrays(model_input, assembled)
    assert arrays["input_names"] == ["excitation_force", "sound_pressure"] and arrays["input_units"] == ["N", "Pa"]
    frequencies = frequency_grid(100, 10000, n=60)
    tm_area_m2 = model_input["acoustics"]["tm_area_effective_mm2"] * 1e-6
    response = frequency_response(
        assembled["M"],
        assembled["D"],
        assembled["K"],
        assembled["h"],
        frequencies,
        outputs=output_rows(model_input),
        tm_area_m2=tm_area_m2,
    )["outputs"]
    per_pa = _transfer(arrays, frequencies, 1)
    for name in ("umbo", "footplate"):
        expected = np.asarray(response[name]["velocity_per_Pa"]["value"])
        np.testing.assert_allclose(per_pa[f"{name}_velocity"], expected, rtol=1e-9)
    area_m2 = model_input["acoustics"]["footplate_area_mm2"] * 1e-6
    np.testing.assert_allclose(
        per_pa["stapes_volume_velocity"],
        area_m2 * np.asarray(response["footplate"]["velocity_per_Pa"]["value"]),
        rtol=1e-9,
    )


def test_rocking_outputs_are_the_stapes_rotations_of_a_direct_solve(human_model):
    """(K - w^2 M + i w D) q = h / a solved directly: the rocking outputs are its alpha_stapes and gamma_stapes."""
    model_input, assembled = human_model
    arrays = statespace.statespace_arrays(model_input, assembled)
    M, D, K, h = (np.asarray(assembled[k]) for k in ("M", "D", "K", "h"))
    per_newton = _transfer(arrays, [1000.0], 0)
    w = 2 * np.pi * 1000.0
    q = np.linalg.solve(K - w**2 * M + 1j * w * D, h / assembled["excitation"]["amplitude_N"])
    for name, coordinate in (("stapes_rocking_alpha", "alpha_stapes"), ("stapes_rocking_gamma", "gamma_stapes")):
        assert per_newton[name][0] == pytest.approx(q[assembly.COORDINATES.index(coordinate)], rel=1e-9)
    assert arrays["output_units"][-2:] == ["rad", "rad"]
    # Without a footplate area (gp-seed as shipped) there is no volume velocity, and the area is NaN.
    bare = statespace.statespace_arrays(
        model_input | {"acoustics": {**model_input["acoustics"], "footplate_area_mm2": None}}, assembled
    )
    assert "stapes_volume_velocity" not in bare["output_names"] and np.isnan(bare["footplate_area_m2"])


def test_element_arrays_rebuild_k_and_d_and_carry_the_rigid_motion(seed_model):
    """sum G' K_e G = K and sum G' C_e G = D_damping from the file's arrays alone; G q is the rigid motion
    t + theta x (P - c) of body_b's point relative to body_a's, an independent small-motion derivation."""
    model_input, assembled = seed_model
    arrays = statespace.statespace_arrays(model_input, assembled)
    G, Ke, Ce = arrays["element_G"], arrays["element_K"], arrays["element_C"]
    np.testing.assert_allclose(
        np.einsum("eji,ejk,ekl->il", G, Ke, G), assembled["K"], rtol=0, atol=1e-12 * np.abs(assembled["K"]).max()
    )
    np.testing.assert_allclose(
        np.einsum("eji,ejk,ekl->il", G, Ce, G), assembled["D"], rtol=0, atol=1e-12 * np.abs(assembled["D"]).max()
    )
    q = np.random.default_rng(22).normal(size=9) * 1e-6
    bodies = model_input["bodies"]

    def motion(body, point):
        if body == "ground":
            return np.zeros(6)
        if body == "MIC":
            t, theta = q[0:3], q[3:6]
        else:  # the stapes: piston y, rocking alpha (x) and gamma (z)
            t, theta = np.array([0, q[6], 0]), np.array([q[7], 0, q[8]])
        return np.concatenate([t + np.cross(theta, point - np.asarray(bodies[body]["center_of_mass"])), theta])

    for k, name in enumerate(arrays["element_names"]):
        point = arrays["element_point_m"][k]
        expected = motion(arrays["element_body_b"][k], point) - motion(arrays["element_body_a"][k], point)
        np.testing.assert_allclose(G[k] @ q, expected, rtol=1e-12, atol=1e-18, err_msg=name)
    assert "body_b relative to body_a" in arrays["element_convention"]


def test_mat_and_npz_hold_the_model_and_are_deterministic(seed_model, monkeypatch):
    arrays = statespace.statespace_arrays(*seed_model)
    mat, npz = statespace.mat_bytes(arrays), statespace.npz_bytes(arrays)
    # What scipy and numpy would stamp: the date in the MAT header, the time of each zip entry.
    monkeypatch.setattr(time, "asctime", lambda *a: "Sat Jan  1 00:00:00 2050")
    monkeypatch.setattr(time, "time", lambda: 2.5e9)
    monkeypatch.setattr(time, "localtime", lambda *a: time.gmtime(2.5e9))
    assert statespace.mat_bytes(arrays) == mat and statespace.npz_bytes(arrays) == npz
    assert mat[:116].decode("ascii").rstrip() == statespace.MAT_HEADER
    assert {info.date_time for info in zipfile.ZipFile(io.BytesIO(npz)).infolist()} == {statespace.ZIP_DATE}
    loaded_mat = scipy.io.loadmat(io.BytesIO(mat))
    loaded_npz = np.load(io.BytesIO(npz), allow_pickle=False)
    for key in ("A", "B", "C", "D", "M", "D_damping", "K"):
        assert np.array_equal(loaded_mat[key], arrays[key]) and np.array_equal(loaded_npz[key], arrays[key]), key
    assert np.array_equal(loaded_mat["h"][:, 0], arrays["h"]) and np.array_equal(loaded_npz["h"], arrays["h"])
    assert [c[0] for c in loaded_mat["state_names"][:, 0]] == arrays["state_names"]
    assert list(loaded_npz["output_names"]) == arrays["output_names"]
    assert loaded_mat["units"]["K"][0, 0]["rotation_rotation"][0, 0][0] == "N*m/rad"
    assert arrays["output_units"] == ["m", "m", "m/s", "m/s", "rad", "rad"]  # gp-seed: no footplate area
    for key in ("element_K", "element_C", "element_G", "element_point_m"):
        assert np.array_equal(loaded_mat[key], arrays[key]) and np.array_equal(loaded_npz[key], arrays[key]), key
    assert [c[0] for c in loaded_mat["element_names"][:, 0]] == arrays["element_names"]


# --- tables -------------------------------------------------------------------------------------


def test_tables_hold_the_bodies_and_elements(seed_model, tmp_path):
    model_input, _ = seed_model
    export.write_bodies(tmp_path / "bodies.csv", model_input["bodies"], "t")
    export.write_elements(tmp_path / "elements.csv", model_input)
    bodies = pd.read_csv(tmp_path / "bodies.csv").set_index("body")
    for name, body in model_input["bodies"].items():
        row = bodies.loc[name]
        assert row["mass_kg"] == body["mass"]
        assert [row[f"center_of_mass_{a}_m"] for a in "xyz"] == body["center_of_mass"]
        inertia = np.asarray(body["inertia"])
        assert row["inertia_xz_kg_m2"] == inertia[0, 2] and row["inertia_yy_kg_m2"] == inertia[1, 1]
        axes = np.array([[row[f"principal_axis_{k}_{a}"] for a in "xyz"] for k in (1, 2, 3)])
        moments = np.array([row[f"principal_moment_{k}_kg_m2"] for k in (1, 2, 3)])
        assert np.allclose(axes.T @ np.diag(moments) @ axes, inertia, rtol=0, atol=1e-12 * np.abs(inertia).max())
        assert np.linalg.det(axes) == pytest.approx(1.0)
    elements = pd.read_csv(tmp_path / "elements.csv").set_index("name")
    for element in model_input["elements"]:
        row = elements.loc[element["name"]]
        assert [row[f"point_{a}_m"] for a in "xyz"] == model_input["markers"][element["marker"]]
        for kind, letter in (("stiffness", "K"), ("damping", "C")):
            columns = [c for c in elements.columns if c.startswith(f"{letter}_")]
            assert len(columns) == 36
            assert np.array_equal(
                row[columns].to_numpy(float).reshape(6, 6), assembly.element_matrix(element[kind], kind)
            )
    assert "K_x_alpha_N_per_rad" in elements.columns and "C_gamma_gamma_N_m_s_per_rad" in elements.columns
    markdown = tables.bodies_markdown(tables.bodies_table(model_input["bodies"]), "t")
    assert "| MIC | 5.738 |" in markdown  # Table 4.3's 5.738e-6 kg in mg


# --- the stage and the command line ------------------------------------------------------------


@pytest.fixture
def seed_stage(seed_model, tmp_path):
    """outputs/gp-seed/06_model as stage 06 leaves it, in two roots."""
    model_input, assembled = seed_model
    roots = []
    for name in ("a", "b"):
        folder = tmp_path / name / "gp-seed" / "06_model"

        def write(tmp):
            files.write_json_atomic(tmp / "model_input.json", model_input)
            files.write_json_atomic(tmp / "model.json", assembly.model_document(model_input, assembled))

        files.write_stage(folder, "06_model", [], {}, write)
        roots.append(tmp_path / name)
    return roots


def test_stage_writes_every_file_and_the_same_bytes_twice(seed_stage):
    specimen = load_specimen(SEED)
    documents = [export.run_specimen(specimen, root) for root in seed_stage]
    first, second = (root / "gp-seed" / export.STAGE for root in seed_stage)
    names = sorted(p.name for p in first.iterdir())
    assert names == [
        "bodies.csv",
        "bodies.csv-metadata.json",
        "bodies.md",
        "chain.mat",
        "chain.npz",
        "chain.xml",
        "elements.csv",
        "elements.csv-metadata.json",
        "export.json",
        "manifest.json",
    ]
    for name in names[:-1]:
        assert (first / name).read_bytes() == (second / name).read_bytes(), name
    check = documents[0]["mujoco_check"]
    assert max(v for body in check["bodies"].values() for v in body.values()) <= 1e-9
    assert check["max_euler_pole_difference"] <= 0.01
    assert check["max_frequency_response_difference"]["with_callback"] <= 1e-6
    assert "APPROXIMATED WITHOUT THE CALLBACK" in (first / "chain.xml").read_text()
    # The stage's line speaks of undamped frequencies (the model's M and K), not of the Euler map's poles
    # (an overdamped real pole moved by the step was read as a 'natural frequency' 3.2e-3 off).
    line = stage_lines.HEADLINES[export.STAGE](documents[0], {})
    assert re.search(r"MuJoCo's undamped frequencies within \d\.\de-0[78] of the model's", line), line
    assert re.search(r"Euler poles at the timestep 1e-07 s within", line), line
    assert "natural" not in line


def test_stage_with_meshes_compares_mujoco_with_stage_05(seed_stage, seed_model, tmp_path):
    """The mesh path of the stage: bones turned by frame.json, MuJoCo's bodies against bodies.json, refused if off."""
    model_input, _ = seed_model
    frame_path, bodies_path = tmp_path / "frame.json", tmp_path / "bodies.json"
    files.write_json_atomic(
        frame_path,
        {"origin_mm": [1.0, 2.0, 3.0], "rotation_rows_xyz_in_mesh": random_rotation(np.random.default_rng(5))},
    )
    stage_05 = {
        name: {"mass_kg": b["mass"], "center_of_mass_m": b["center_of_mass"], "inertia_kg_m2": b["inertia"]}
        for name, b in model_input["bodies"].items()
    }
    files.write_json_atomic(bodies_path, {"bodies_si": stage_05})
    out = tmp_path / "08"
    document = export.run(seed_stage[0] / "gp-seed" / "06_model", out, SAMPLE, frame_path, bodies_path)
    assert document["mujoco_check"]["reference_bodies"] == "stage 05 bodies.json"
    assert max(v for body in document["mujoco_check"]["bodies"].values() for v in body.values()) <= 1e-9
    assert sorted(p.name for p in (out / "meshes").iterdir()) == ["incus.stl", "malleus.stl", "stapes.stl"]
    inputs = [entry["path"] for entry in files.read_json(out / "manifest.json")["inputs"]]
    assert any(path.endswith("frame.json") for path in inputs) and any(path.endswith("stapes.stl") for path in inputs)
    stage_05["stapes"]["mass_kg"] *= 1 + 1e-7  # stage 05 and the model input disagree: the tool's failure
    files.write_json_atomic(bodies_path, {"bodies_si": stage_05})
    with pytest.raises(RuntimeError, match="stapes mass differs"):
        export.run(seed_stage[0] / "gp-seed" / "06_model", tmp_path / "08b", SAMPLE, frame_path, bodies_path)
    assert not (tmp_path / "08b").exists()


def test_stage_refuses_a_model_that_is_not_its_input(seed_stage, seed_model):
    model_input, assembled = seed_model
    folder = seed_stage[0] / "gp-seed" / "06_model"
    document = files.read_json(folder / "model.json")
    document["K"][0][0] *= 2
    files.write_json_atomic(folder / "model.json", document)
    with pytest.raises(Exception, match="K is not the assembly"):
        export.run_specimen(load_specimen(SEED), seed_stage[0])
    assert not (seed_stage[0] / "gp-seed" / export.STAGE).exists()


def test_export_file_mode(cli, seed_stage, tmp_path):
    source = seed_stage[0] / "gp-seed" / "06_model" / "model_input.json"
    result = cli(
        "export",
        "mjcf",
        "--input",
        source,
        "-o",
        tmp_path / "x" / "chain.xml",
        "--meshes",
        SAMPLE,
        "--frame",
        REPO / "docs" / "missing.json",
    )
    one_line_error(result, "missing.json", "no such file")
    assert not (tmp_path / "x" / "chain.xml").exists()
    assert cli("export", "statespace", "--input", source, "-o", tmp_path / "chain.npz").status == 0
    assert np.load(tmp_path / "chain.npz")["A"].shape == (18, 18)
    one_line_error(
        cli("export", "statespace", "--input", source, "-o", tmp_path / "chain.txt"), "chain.txt", ".mat or .npz"
    )
    one_line_error(cli("export", "bodies", "--input", source, "-o", tmp_path), "is a folder")
    one_line_error(cli("export", "--input", source, "-o", tmp_path / "a.csv"), "give what to export")
    one_line_error(cli("export", "--specimen", SEED, "-o", tmp_path / "a.xml"), "-o with --specimen")
    assert not (tmp_path / "chain.txt").exists() and not (tmp_path / "a.csv").exists()


def test_export_mjcf_never_writes_its_assets_over_a_users_meshes(cli, seed_stage, tmp_path):
    # Issue 21: --meshes P/meshes -o P/chain.xml rewrote the user's meshes in metres.
    import json
    import shutil

    source = seed_stage[0] / "gp-seed" / "06_model" / "model_input.json"
    frame = tmp_path / "frame.json"
    frame.write_text(json.dumps({"origin_mm": [0, 0, 0], "rotation_rows_xyz_in_mesh": np.eye(3).tolist()}))
    project = tmp_path / "P"
    shutil.copytree(SAMPLE, project / "meshes", ignore=shutil.ignore_patterns("*.json", "*.md"))
    before = {p.name: p.read_bytes() for p in (project / "meshes").iterdir()}
    one_line_error(
        cli(
            "export",
            "mjcf",
            "--input",
            source,
            "-o",
            project / "chain.xml",
            "--meshes",
            project / "meshes",
            "--frame",
            frame,
        ),
        "is an input (--meshes)",
    )
    # Meshes of the user's beside another -o, not given as input: not replaced either.
    other = tmp_path / "Q"
    shutil.copytree(SAMPLE, other / "meshes", ignore=shutil.ignore_patterns("*.json", "*.md"))
    one_line_error(
        cli("export", "mjcf", "--input", source, "-o", other / "chain.xml", "--meshes", SAMPLE, "--frame", frame),
        "was not written by the pipeline",
    )
    assert {p.name: p.read_bytes() for p in (project / "meshes").iterdir()} == before
    assert not (project / "chain.xml").exists() and not (other / "chain.xml").exists()
    # Its own assets it replaces: the same export twice.
    fresh = tmp_path / "R" / "chain.xml"
    for _ in range(2):
        assert cli("export", "mjcf", "--input", source, "-o", fresh, "--meshes", SAMPLE, "--frame", frame).status == 0
    assert (fresh.parent / "meshes" / "stapes.stl").read_bytes().startswith(export.MESH_ASSET_HEADER)


@pytest.mark.parametrize(
    "command",
    [
        ["repair", SAMPLE / "stapes.stl"],
        ["decimate", SAMPLE / "stapes.stl"],
        ["ingest", SAMPLE / "stapes.stl"],
        ["layers", SAMPLE / "stapes.stl"],
        ["sample-ct", SAMPLE],
        ["inertia", SAMPLE, SAMPLE],
    ],
)
def test_folder_commands_refuse_a_file_name(cli, tmp_path, command):
    result = cli(*command, "-o", tmp_path / "out.stl")
    one_line_error(result, "out.stl", "writes a folder")
    assert not (tmp_path / "out.stl").exists()
    (tmp_path / "plain").write_text("x")
    one_line_error(cli(*command, "-o", tmp_path / "plain"), "is a file")


def test_file_commands_refuse_a_folder(cli, tmp_path):
    one_line_error(cli("model", "--input", tmp_path / "in.json", "-o", tmp_path), "is a folder")
    one_line_error(cli("massprops", SAMPLE / "stapes.stl", "-o", f"{tmp_path / 'new'}/"), "is a folder")
    assert not (tmp_path / "new").exists()


def test_help_says_file_or_folder():
    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    for name in ("massprops", "model", "export"):
        assert "-o FILE" in commands[name].format_help(), name
    for name in ("ingest", "decimate", "repair", "layers", "inertia", "fit", "sample-ct"):
        assert "-o DIR" in commands[name].format_help(), name


@pytest.mark.parametrize(
    "command, name",
    [
        (["export", "mjcf"], "chain.xml"),
        (["export", "statespace"], "chain.mat"),
        (["export", "statespace"], "chain.npz"),
        (["export", "bodies"], "bodies.csv"),
        (["export", "bodies"], "bodies.md"),
        (["export", "elements"], "elements.csv"),
        (["model"], "model.json"),
    ],
)
def test_a_single_output_file_the_pipeline_did_not_write_needs_force(cli, seed_model, tmp_path, command, name):
    """-o FILE over a user's file is refused, unchanged; over the pipeline's own it is replaced; --force replaces any."""
    source = tmp_path / "model_input.json"
    files.write_json_atomic(source, seed_model[0])
    target = tmp_path / "out" / name
    target.parent.mkdir()
    target.write_text("my own notes, years of work\n")
    refused = cli(*command, "--input", source, "-o", target)
    assert refused.status == 2 and refused.err.count("error:") == 1 and "add --force" in refused.err, refused.err
    assert target.read_text() == "my own notes, years of work\n"
    assert cli(*command, "--input", source, "-o", target, "--force").status == 0
    assert files.written_by_pipeline(target)
    again = cli(*command, "--input", source, "-o", target)  # its own file: replaced without --force
    assert again.status == 0, again.err


def test_massprops_replaces_only_its_own_record(cli, tmp_path):
    target = tmp_path / "r.json"
    target.write_text('{"mine": 1}')
    mesh = SAMPLE / "stapes.stl"
    assert "add --force" in cli("massprops", mesh, "-o", target).err
    assert cli("massprops", mesh, "-o", target, "--force").status == 0
    assert cli("massprops", mesh, "-o", target).status == 0
    assert files.read_json(target)["written_by"] == files.WRITTEN_BY


def test_export_mjcf_cleans_what_a_killed_export_left(cli, seed_model, tmp_path):
    """A SIGKILL mid-export leaves .chain.xml.tmp-PID; the next export of that file removes it (issue 21)."""
    source = tmp_path / "model_input.json"
    files.write_json_atomic(source, seed_model[0])
    dead = tmp_path / f".chain.xml.tmp-{2**22 + 4242}"  # above the default pid_max: no process has it
    dead.mkdir()
    (dead / "chain.xml").write_text("half")
    assert cli("export", "mjcf", "--input", source, "-o", tmp_path / "chain.xml").status == 0
    assert not dead.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".chain.xml.")]


def _octave_snippet():
    """The MATLAB/Octave block of docs/exports.md's State space section, as a user would copy it."""
    text = (REPO / "docs" / "exports.md").read_text()
    section = text[text.index("In MATLAB or GNU Octave") :]
    return section[
        section.index("```matlab\n") + len("```matlab\n") : section.index("```", section.index("```matlab") + 3)
    ]


@pytest.mark.skipif(
    shutil.which("octave-cli") is None and os.environ.get("REQUIRE_OCTAVE") != "1",
    reason="GNU Octave is not installed (.ci/run installs it and sets REQUIRE_OCTAVE=1)",
)
def test_the_docs_octave_snippet_gives_the_npz_response(cli, human_model, tmp_path):
    """docs/exports.md's snippet, run by Octave on chain.mat: the 1 kHz footplate velocity per pascal of chain.npz."""
    source = tmp_path / "model_input.json"
    files.write_json_atomic(source, human_model[0])
    for name in ("chain.mat", "chain.npz"):
        assert cli("export", "statespace", "--input", source, "-o", tmp_path / name).status == 0
    (tmp_path / "snippet.m").write_text(_octave_snippet())
    run = subprocess.run(
        ["octave-cli", "--quiet", "--no-init-file", "snippet.m"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    real, imag = (float(v) for v in run.stdout.split())
    z = np.load(tmp_path / "chain.npz")
    names, inputs = list(z["output_names"]), list(z["input_names"])
    x = np.linalg.solve(2j * np.pi * 1000 * np.eye(18) - z["A"], z["B"][:, inputs.index("sound_pressure")])
    expected = z["C"][names.index("footplate_velocity")] @ x
    assert abs(complex(real, imag) - expected) <= 1e-9 * abs(expected)


def test_csv_sidecars_describe_every_column_and_the_tensor_sign(cli, seed_model, tmp_path):
    """bodies.csv-metadata.json (W3C CSVW) names each column in order with its unit; the products of inertia it
    calls -int x y dm are the tensor's: I e = I_xx e_x + I_xy e_y + I_xz e_z for the tensor rebuilt from the CSV."""
    source = tmp_path / "model_input.json"
    files.write_json_atomic(source, seed_model[0])
    for kind, name in (("bodies", "bodies.csv"), ("elements", "elements.csv")):
        assert cli("export", kind, "--input", source, "-o", tmp_path / name).status == 0
        table = pd.read_csv(tmp_path / name)
        meta = files.read_json(tmp_path / f"{name}-metadata.json")
        assert meta["@context"] == "http://www.w3.org/ns/csvw" and meta["url"] == name
        columns = meta["tableSchema"]["columns"]
        assert [c["name"] for c in columns] == list(table.columns)
        for column in columns:  # a unit where the name carries one
            if column["name"].endswith(("_kg", "_m", "_kg_m2", "_N_per_m", "_N_s_per_m")):
                assert column.get("schema:unitText"), column["name"]
    bodies = pd.read_csv(tmp_path / "bodies.csv").set_index("body")
    row = bodies.loc["MIC"]
    tensor = np.array([[row[f"inertia_{min(a, b)}{max(a, b)}_kg_m2"] for b in "xyz"] for a in "xyz"])
    np.testing.assert_allclose(tensor, seed_model[0]["bodies"]["MIC"]["inertia"], rtol=1e-15)
    meta = files.read_json(tmp_path / "bodies.csv-metadata.json")
    described = {c["name"]: c["dc:description"] for c in meta["tableSchema"]["columns"]}
    assert "-int x y dm" in described["inertia_xy_kg_m2"] and "[Iyz Izx Ixy]" in meta["dc:description"]
    # A user's own file where the sidecar goes is kept unless --force.
    (tmp_path / "elements.csv-metadata.json").write_text('{"mine": true}')
    assert "add --force" in cli("export", "elements", "--input", source, "-o", tmp_path / "elements.csv").err
