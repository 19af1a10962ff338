"""Passivity, static stability and the isolated stapes, against closed forms and the seed's readings."""

import numpy as np
import pytest

from pipeline.stages import model
from pipeline.dynamics import model_input
from pipeline.dynamics import parameters, stability
from pipeline.core import seed
from pipeline.core.specimen import load_specimen

from conftest import REPO

GP = REPO / "raw_ct" / "gp-seed"
MM = 1e-3


def test_passivity_of_closed_form_matrices():
    assert stability.passivity(np.diag([1.0, 2.0, 0.0]))["passive"]  # semi-definite counts
    assert not stability.passivity(np.diag([1.0, -1e-6, 3.0]))["passive"]
    # Mixed units: a 1e-5 N*m/rad entry next to a 1e3 N/m one; passivity must not depend on the scale.
    k = np.diag([1e3, 1e-5])
    k[0, 1] = k[1, 0] = 0.99 * np.sqrt(1e3 * 1e-5)
    assert stability.passivity(k)["passive"]
    k[0, 1] = k[1, 0] = 1.01 * np.sqrt(1e3 * 1e-5)
    result = stability.passivity(k)
    assert not result["passive"] and result["min_eigenvalue"] < 0
    # A skew (circulatory) part does no work: it does not make a matrix active.
    skew = np.array([[2.0, 5.0], [-5.0, 2.0]])
    assert stability.passivity(skew)["passive"] and not stability.passivity(skew)["symmetric"]


def test_static_stability_of_a_negative_spring_and_a_flutter_pair():
    M = np.eye(2)
    assert stability.static_stability(np.diag([4.0, 9.0]), M)["stable"]
    unstable = stability.static_stability(np.diag([4.0, -9.0]), M)
    assert (
        not unstable["stable"] and unstable["divergent"] == 1 and unstable["lowest_real_rad2_s2"] == pytest.approx(-9)
    )
    flutter = stability.static_stability(np.array([[4.0, 3.0], [-3.0, 4.0]]), M)
    assert flutter["stable"] and flutter["flutter"] == 2


def stapes_only(ky, kalpha, kgamma, kas_mm):
    """A stapes on one diagonal spring at KAR (origin), its centre of gravity on the piston axis."""
    markers = {label: [0.0, -1.5 * MM, 0.5 * MM] for label in model_input.LABELS}
    markers.update(KAR=[0.0, 0.0, 0.0], KAS=list(np.array(kas_mm) * MM))
    return {
        "bodies": {
            "MIC": {
                "mass": 5e-6,
                "center_of_mass": [0.0, -1.5 * MM, 0.5 * MM],
                "inertia": (1e-11 * np.eye(3)).tolist(),
            },
            "stapes": {"mass": 4e-7, "center_of_mass": [0.0, -0.4 * MM, 0.0], "inertia": (1e-13 * np.eye(3)).tolist()},
        },
        "markers": markers,
        "elements": [
            {
                "name": "ring",
                "marker": "KAR",
                "body_a": "ground",
                "body_b": "stapes",
                "stiffness": [0, ky, 0, kalpha, 0, kgamma],
                "damping": [0] * 6,
            },
            {
                "name": "joint",
                "marker": "KAS",
                "body_a": "MIC",
                "body_b": "stapes",  # removed when isolated
                "stiffness": [1e4] * 3 + [1.0] * 3,
                "damping": [0] * 6,
            },
            {
                "name": "hold",
                "marker": "KH5",
                "body_a": "ground",
                "body_b": "MIC",
                "stiffness": [1e3] * 6,
                "damping": [0] * 6,
            },
        ],
        "excitation": {"marker": "KH7", "body": "MIC", "direction": [0, 1, 0], "amplitude": 1e-6, "frequency": 1000},
    }


def test_isolated_stapes_stiffness_on_the_axis_is_the_spring():
    document = stapes_only(40.0, 1e-5, 2e-5, [0.0, -1.3, 0.0])
    assert stability.isolated_stapes_stiffness(document) == pytest.approx(40.0, rel=1e-12)


def test_isolated_stapes_stiffness_off_the_axis_adds_the_rocking_compliance():
    # A load at x = 0.3 mm rocks the stapes about z: compliance 1/ky + d^2 / kgamma.
    ky, kgamma, d = 40.0, 2e-5, 0.3 * MM
    document = stapes_only(ky, 1e-5, kgamma, [0.3, -1.3, 0.0])
    expected = 1.0 / (1.0 / ky + d**2 / kgamma)
    assert stability.isolated_stapes_stiffness(document) == pytest.approx(expected, rel=1e-12)


def test_isolating_the_stapes_removes_exactly_the_joint():
    document = stapes_only(40.0, 1e-5, 2e-5, [0.0, -1.3, 0.0])
    reduced = stability.isolated_stapes_input(document)
    assert [e["name"] for e in reduced["elements"]] == ["ring", "hold"]
    assert len(document["elements"]) == 3  # the input is not changed


@pytest.mark.parametrize("reading, stable", [("lever-arm", True), ("as-printed", False)])
def test_seed_isolated_stapes_is_unstable_only_with_kryg_as_printed(tmp_path, reading, stable):
    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path, readings={"annular_KRYg": reading})
    result = stability.static_stability(*stability.isolated_stapes_matrices(document))
    assert result["stable"] is stable
    stiffness = stability.isolated_stapes_stiffness(document)
    assert (stiffness > 0) is stable


@pytest.mark.parametrize("reading, passive", [("passive", True), ("as-printed", False)])
def test_tympanic_membrane_reading_decides_its_passivity(reading, passive):
    element = next(e for e in parameters.table_4_6_elements({"tm_KTab": reading}) if e["name"] == "tympanic_membrane")
    assert stability.passivity(element["stiffness"])["passive"] is passive


@pytest.mark.parametrize("reading, passive", [("lever-arm", True), ("as-printed", False)])
def test_annular_reading_decides_its_passivity(reading, passive):
    element = next(e for e in parameters.table_4_6_elements({"annular_KRYg": reading}) if e["name"] == "lig_annulare")
    assert stability.passivity(element["stiffness"])["passive"] is passive


def test_with_the_default_readings_every_element_and_the_chain_are_passive_and_stable(tmp_path):
    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path)
    credibility = stability.chain_credibility(document)
    assert credibility["not_passive"] == []
    assert all(r["stable"] for r in credibility["static_stability"].values())


def test_readings_change_only_their_entry():
    printed = parameters.table_4_6_elements()
    read = parameters.table_4_6_elements(seed.default_readings())
    for a, b in zip(printed, read):
        difference = np.argwhere(np.asarray(a["stiffness"]) != np.asarray(b["stiffness"]))
        if a["name"] == "tympanic_membrane":
            assert sorted(map(tuple, difference)) == [(3, 4), (4, 3)]
        elif a["name"] == "lig_annulare":
            assert [tuple(d) for d in difference] == [(1, 5)]  # KRYg: row y, column gamma
        else:
            assert difference.size == 0


def test_passivity_of_a_denormal_diagonal_is_decided_without_overflow():
    """A diagonal entry of 5e-324 (issue 21's fuzz: numpy overflowed in the scaling) is still a passive diagonal;
    an off-diagonal far beyond sqrt(d_i d_j) is not passive, and the record stays finite (strict JSON)."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert stability.passivity(np.diag([1.0, 1, 1, 1, 1, 5e-324]))["passive"]
        matrix = np.diag([1.0, 1, 1, 1, 1, 5e-324])
        matrix[0, 5] = matrix[5, 0] = 1e200
        result = stability.passivity(matrix)
    assert not result["passive"] and np.isfinite(result["min_eigenvalue_scaled"])
