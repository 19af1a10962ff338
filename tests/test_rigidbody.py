"""The rigid-body validity test on closed forms and on the seed's Table 4.3."""

import tomllib

import numpy as np
import pytest

from pipeline.core import rigidbody
from pipeline.core import seed

from conftest import REPO

SEED_TABLES = REPO / "pipeline" / "core" / "seed_tables"


def test_solid_box_is_valid():
    m, a, b, c = 2.0, 3.0, 2.0, 1.0
    inertia = m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    extent = 0.5 * np.sqrt(a * a + b * b + c * c)
    check = rigidbody.check_inertia(inertia, mass=m, extent=extent)
    assert check["valid"] and check["failed"] == []
    assert set(check["details"]) == set(rigidbody.TESTS)


def test_thin_plate_sits_on_the_triangle_equality():
    # A lamina in the xy plane: I_z = I_x + I_y exactly, still a rigid body.
    m, a, b = 1.0, 2.0, 1.0
    inertia = m / 12 * np.diag([b * b, a * a, a * a + b * b])
    assert rigidbody.check_inertia(inertia)["valid"]


def test_each_failure_is_named():
    good = np.diag([2.0, 3.0, 4.0])
    asym = good.copy()
    asym[0, 1] = 0.5
    assert rigidbody.check_inertia(asym)["failed"] == ["symmetric"]
    assert "positive_definite" in rigidbody.check_inertia(np.diag([-1.0, 3.0, 4.0]))["failed"]
    assert rigidbody.check_inertia(np.diag([1.0, 1.0, 3.0]))["failed"] == ["triangle_inequality"]
    # A unit mass with radius of gyration 2 cannot fit inside a ball of radius 1.
    assert rigidbody.check_inertia(np.diag([4.0, 4.0, 4.0]), mass=1.0, extent=1.0)["failed"] == ["radius_of_gyration"]
    assert rigidbody.check_inertia(np.full((3, 3), np.nan))["valid"] is False


def test_require_valid_raises_with_the_test_name():
    with pytest.raises(ValueError, match="triangle_inequality"):
        rigidbody.require_valid(np.diag([1.0, 1.0, 3.0]), what="test tensor")


def test_table_4_3_mic_as_printed_is_no_rigid_body():
    mass, inertia = seed.table_4_3("as-printed")["MIC"]
    assert inertia[1, 1] + inertia[2, 2] < inertia[0, 0]  # the defect docs/design.md names
    check = rigidbody.check_inertia(inertia, mass=mass)
    assert not check["valid"]
    assert check["failed"] == ["triangle_inequality"]
    # The eigenvalues of the printed components, read from the seed table here: measured 0 (2026-12-14)
    printed = tomllib.loads((SEED_TABLES / "table_4_3.toml").read_text())["MIC"]
    tensor = np.array(
        [
            [printed["Ixx"], printed["Ixy"], printed["Ixz"]],
            [printed["Ixy"], printed["Iyy"], printed["Iyz"]],
            [printed["Ixz"], printed["Iyz"], printed["Izz"]],
        ]
    )
    assert check["principal_moments"] == pytest.approx(np.linalg.eigvalsh(tensor), rel=1e-14)
    moments = np.sort(check["principal_moments"])
    assert moments[0] + moments[1] < moments[2]  # what the triangle inequality refuses


def test_table_4_3_second_moment_reading_is_valid():
    bodies = seed.table_4_3("second-moment")
    for name, (mass, inertia) in bodies.items():
        assert rigidbody.check_inertia(inertia, mass=mass)["valid"], name
    _, inertia = bodies["MIC"]
    printed = seed.tensor_from_components(seed.load_table("table_4_3")["MIC"])
    assert np.allclose(inertia, np.trace(printed) * np.eye(3) - printed)


def test_table_4_3_tenth_reading_is_a_tenth_of_the_second_moment_reading():
    # tr(J) 1 - J is linear in J: J / 10 gives a tenth of the inertia, the same axes, valid; the file is untouched.
    printed_before = seed.load_table("table_4_3")
    tenth = seed.table_4_3("second-moment-tenth", "second-moment-tenth")
    whole = seed.table_4_3("second-moment", "second-moment")
    for name in ("MIC", "stapes"):
        assert tenth[name][0] == whole[name][0]
        np.testing.assert_allclose(tenth[name][1], 0.1 * whole[name][1], rtol=1e-14, atol=0)
        assert rigidbody.check_inertia(tenth[name][1], mass=tenth[name][0])["valid"], name
    assert seed.load_table("table_4_3") == printed_before


def test_gp_mic_readings_against_the_reach_of_its_umbo():
    # The seed's argument in numbers: the largest radius of gyration sqrt(I_max / m) of each reading against the
    # distance from the MIC's centre of mass to the umbo, both from gp-seed's own files (estimated landmarks).
    import json

    specimen = REPO / "raw_ct" / "gp-seed"
    center = np.array(tomllib.loads((specimen / "specimen.toml").read_text())["model"]["centers_of_mass_mm"]["MIC"])
    points = {
        p["label"]: np.array(p["position"])
        for p in json.loads((specimen / "landmarks.mrk.json").read_text())["markups"][0]["controlPoints"]
    }
    reach_mm = np.linalg.norm(points["KH7"] - center)
    assert reach_mm == pytest.approx(2.54, abs=0.005)

    def radius_mm(reading):
        mass_kg, inertia = seed.table_4_3(reading)["MIC"]
        return 1e3 * np.sqrt(np.linalg.eigvalsh(inertia).max() / mass_kg)

    assert radius_mm("second-moment") == pytest.approx(2.68, abs=0.005)  # past the umbo: a rod 8.6 mm long
    assert radius_mm("second-moment") > 0.8 * reach_mm
    assert radius_mm("second-moment-tenth") == pytest.approx(radius_mm("second-moment") / np.sqrt(10), rel=1e-14)
    assert radius_mm("second-moment-tenth") / reach_mm == pytest.approx(0.33, abs=0.005)
    assert seed.READINGS["mic_tensor"].default == "second-moment-tenth"


def test_table_4_3_stapes_as_printed_passes_but_is_small():
    mass, inertia = seed.table_4_3("as-printed")["stapes"]
    check = rigidbody.check_inertia(inertia, mass=mass, extent=1.4e-3)
    assert check["valid"]
    radius_mm = np.sqrt(np.linalg.eigvalsh(inertia).max() / mass) * 1e3
    # Small: a homogeneous ball as wide as the stapes (1.4 mm) has a radius of gyration
    # sqrt(2/5) * 0.7 mm = 0.44 mm; the printed mass (ten times Nummela's 4.958e-7 kg) makes it a third of that.
    ball_mm = np.sqrt(2 / 5) * 1.4 / 2
    assert radius_mm < ball_mm / 2
    nummela = seed.table_4_3("as-printed", stapes_mass="nummela")["stapes"]
    assert np.sqrt(np.linalg.eigvalsh(nummela[1]).max() / nummela[0]) * 1e3 == pytest.approx(
        radius_mm * np.sqrt(mass / nummela[0]), rel=1e-14
    )  # r ~ 1/sqrt(m) at a fixed tensor
