"""Mass properties: exact on polyhedra, second-order on curved solids, agree with trimesh."""

import numpy as np
import pytest
import trimesh

from pipeline.mesh import massprops
from pipeline.mesh.stl import write_stl

from conftest import box, icosphere, random_rotation, torus, unit_tetrahedron

EXACT = 1e-12


def rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.abs(a - b).max() / np.abs(b).max()


def test_cube_is_exact():
    vertices, faces = box((2.0, 2.0, 2.0), center=(0.5, -0.25, 3.0))
    record = massprops.mass_properties(vertices, faces, density_mg_mm3=2.5)
    mass = 2.5 * 8.0
    assert rel(record["volume_mm3"], 8.0) < EXACT
    assert rel(record["mass_mg"], mass) < EXACT
    assert rel(record["center_of_mass_mm"], [0.5, -0.25, 3.0]) < EXACT
    assert rel(record["inertia_mg_mm2"], np.eye(3) * mass * 8.0 / 12.0) < EXACT


def test_unit_tetrahedron_is_exact():
    # int_T x^2 dV = 1/60 and int_T x y dV = 1/120 over (0, e_x, e_y, e_z).
    vertices, faces = unit_tetrahedron()
    record = massprops.mass_properties(vertices, faces, 1.0, check_closed=True)
    volume = 1 / 6
    second = np.full((3, 3), 1 / 120) + np.eye(3) * (1 / 60 - 1 / 120)
    com = np.full(3, 0.25)
    second_central = second - volume * np.outer(com, com)
    inertia = np.trace(second_central) * np.eye(3) - second_central
    assert rel(record["volume_mm3"], volume) < EXACT
    assert rel(record["center_of_mass_mm"], com) < EXACT
    assert rel(record["inertia_mg_mm2"], inertia) < EXACT


def test_rotated_translated_box_is_exact():
    rng = np.random.default_rng(7)
    rotation = random_rotation(rng)
    a, b, c = 3.0, 1.5, 0.7
    center = np.array([120.0, -45.0, 8.0])
    vertices, faces = box((a, b, c), center=center, rotation=rotation)
    record = massprops.mass_properties(vertices, faces, 1.9)
    mass = 1.9 * a * b * c
    body = mass / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    assert rel(record["mass_mg"], mass) < EXACT
    assert rel(record["center_of_mass_mm"], center) < EXACT
    assert rel(record["inertia_mg_mm2"], rotation @ body @ rotation.T) < EXACT
    assert rel(record["principal_moments_mg_mm2"], np.sort(np.diag(body))) < EXACT
    axes = np.array(record["principal_axes"])
    assert np.allclose(axes @ axes.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(axes) == pytest.approx(1.0)


def observed_orders(errors):
    errors = np.asarray(errors)
    return np.log2(errors[:-1] / errors[1:])


def test_sphere_converges_at_second_order():
    radius = 1.7
    exact_volume = 4 / 3 * np.pi * radius**3
    exact_moment = 2 / 5 * exact_volume * radius**2
    errors_v, errors_i = [], []
    for level in range(2, 6):  # each level halves the edge length
        record = massprops.mass_properties(*icosphere(level, radius), 1.0)
        errors_v.append(abs(record["volume_mm3"] / exact_volume - 1))
        errors_i.append(np.abs(np.array(record["principal_moments_mg_mm2"]) / exact_moment - 1).max())
    assert np.all(np.abs(observed_orders(errors_v) - 2) < 0.1)
    assert np.all(np.abs(observed_orders(errors_i) - 2) < 0.1)
    assert errors_v[-1] < 1e-3


def test_ellipsoid_converges_at_second_order():
    semi = np.array([2.0, 1.2, 0.6])
    exact_volume = 4 / 3 * np.pi * semi.prod()
    exact = (
        exact_volume
        / 5
        * np.array([semi[1] ** 2 + semi[2] ** 2, semi[0] ** 2 + semi[2] ** 2, semi[0] ** 2 + semi[1] ** 2])
    )
    errors = []
    for level in range(2, 6):
        vertices, faces = icosphere(level)
        record = massprops.mass_properties(vertices * semi, faces, 1.0)
        inertia = np.array(record["inertia_mg_mm2"])
        errors.append(max(abs(record["volume_mm3"] / exact_volume - 1), np.abs(np.diag(inertia) / exact - 1).max()))
        assert np.abs(inertia - np.diag(np.diag(inertia))).max() < 1e-12 * exact.max()
    assert np.all(np.abs(observed_orders(errors) - 2) < 0.1)


def test_torus_converges_at_second_order():
    major, minor = 3.0, 1.0
    volume = 2 * np.pi**2 * major * minor**2
    exact = volume * np.array([major**2 / 2 + 5 / 8 * minor**2] * 2 + [major**2 + 3 / 4 * minor**2])
    errors = []
    for n in (16, 32, 64, 128):
        record = massprops.mass_properties(*torus(major, minor, 2 * n, n), 1.0)
        errors.append(
            max(
                abs(record["volume_mm3"] / volume - 1),
                np.abs(np.array(record["principal_moments_mg_mm2"]) / exact - 1).max(),
            )
        )
    assert np.all(np.abs(observed_orders(errors) - 2) < 0.1)


def test_inside_out_mesh_gives_same_record_and_warns(warned):
    vertices, faces = icosphere(3)
    vertices = vertices * [1.0, 0.8, 0.6] + [1.0, 2.0, 3.0]
    outward = massprops.mass_properties(vertices, faces, 2.0)
    inward = massprops.mass_properties(vertices, faces[:, ::-1], 2.0, path="flipped.stl")
    assert "inside-out" in warned()
    assert inward["volume_mm3"] > 0
    for key in ("volume_mm3", "mass_mg", "center_of_mass_mm", "inertia_mg_mm2"):
        assert rel(inward[key], outward[key]) < EXACT


@pytest.mark.parametrize("seed", range(4))
def test_agrees_with_trimesh_on_random_convex_solids(seed):
    # trimesh's implementation (Eberly's face integrals) is independent of ours.
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(60, 3)) * rng.uniform(0.5, 3.0, size=3) + rng.uniform(-50, 50, size=3)
    hull = trimesh.convex.convex_hull(points)
    record = massprops.mass_properties(hull.vertices, hull.faces, 1.3)
    hull.density = 1.3
    assert rel(record["volume_mm3"], hull.volume) < 1e-10
    assert rel(record["center_of_mass_mm"], hull.center_mass) < 1e-10
    assert rel(record["inertia_mg_mm2"], hull.moment_inertia) < 1e-9


def test_cli_json_record_in_other_units(cli, tmp_path):
    # A 2 x 3 x 4 mm box written in metres, ASCII.
    vertices, faces = box((2.0, 3.0, 4.0), center=(10.0, 0.0, 0.0))
    path = tmp_path / "box_m.stl"
    write_stl(path, vertices / 1000.0, faces, binary=False)
    result = cli("massprops", path, "--units", "m", "--density", "2.0", "--json")
    assert result.status == 0, result.err
    record = result.json()
    assert set(record) >= {
        "volume_mm3",
        "mass_mg",
        "center_of_mass_mm",
        "inertia_mg_mm2",
        "principal_moments_mg_mm2",
        "principal_axes",
        "density_mg_mm3",
    }
    assert record["volume_mm3"] == pytest.approx(24.0, rel=1e-6)
    assert record["mass_mg"] == pytest.approx(48.0, rel=1e-6)
    assert record["principal_moments_mg_mm2"] == pytest.approx(
        sorted(48.0 / 12 * np.array([9 + 16, 4 + 16, 4 + 9])), rel=1e-6
    )
    assert record["principal_moments_mg_mm2"] == sorted(record["principal_moments_mg_mm2"])


def test_cli_matches_trimesh_on_real_bone(cli, tmp_path):
    from conftest import SAMPLE

    path = SAMPLE / "incus.stl"
    result = cli("massprops", path, "--density", "2.2", "--json")
    assert result.status == 0, result.err
    mesh = trimesh.load(path)
    mesh.density = 2.2
    record = result.json()
    assert rel(record["mass_mg"], mesh.mass) < 1e-9
    assert rel(record["inertia_mg_mm2"], mesh.moment_inertia) < 1e-9


@pytest.mark.parametrize("units, factor", [("mm", 1.0), ("m", 1e-3), ("um", 1e3), ("in", 1 / 25.4)])
@pytest.mark.parametrize("binary", [True, False])
def test_cli_agrees_with_trimesh_in_any_units_and_flavour(cli, tmp_path, units, factor, binary):
    rng = np.random.default_rng(int(factor * 1000) % 97 + binary)
    vertices, faces = torus(2.0, 0.6, 30, 14)
    vertices = vertices * rng.uniform(0.6, 1.2, size=3) @ random_rotation(rng).T + rng.uniform(-20, 20, size=3)
    path = tmp_path / f"shape_{units}.stl"
    write_stl(path, vertices * factor, faces, binary=binary)
    result = cli("massprops", path, "--units", units, "--density", "1.7", "--json")
    assert result.status == 0, result.err
    record = result.json()
    mesh = trimesh.load(path)
    mesh.apply_scale(1.0 / factor)
    mesh.density = 1.7
    assert rel(record["mass_mg"], mesh.mass) < 1e-9
    assert rel(record["center_of_mass_mm"], mesh.center_mass) < 1e-9
    assert rel(record["inertia_mg_mm2"], mesh.moment_inertia) < 1e-9


def test_a_cavity_is_subtracted_and_a_separate_inside_out_piece_is_refused(warned):
    """The winding number tells them apart: a nested inward piece is a cavity; a separate one is an error."""
    v, f = icosphere(3)
    small = 0.3 * v + [0.2, 0.0, 0.0]  # a cavity, as a CT segmentation may give
    both_v = np.vstack([v, small])
    both_f = np.vstack([f, f[:, ::-1] + len(v)])
    record = massprops.mass_properties(both_v, both_f, path="two.stl")
    outer = massprops.mass_properties(v, f)["volume_mm3"]
    assert record["volume_mm3"] == pytest.approx(outer * (1 - 0.3**3), rel=1e-12)  # the hollow sphere
    assert "component" not in warned()  # right, so said nothing of
    # The same small sphere moved out of the big one: its volume must not be subtracted.
    apart_v = np.vstack([v, small + [1.5, 0.0, 0.0]])  # centre 1.7, radius 0.3: outside the unit sphere
    with pytest.raises(ValueError, match="component 1 .* separate piece wound inside out"):
        massprops.mass_properties(apart_v, both_f, path="two.stl")
    # Unchecked (ingest's record of the raw file), it is a warning that says which case it is.
    massprops.mass_properties(apart_v, both_f, path="two.stl", check_closed=False)
    assert "separate piece wound inside out" in warned()
    # The inner piece wound outward too, as bone inside bone: its volume would count twice (issue 21's fuzz).
    with pytest.raises(ValueError, match="component 1 .* wound the same way: its .* would be counted twice"):
        massprops.mass_properties(both_v, np.vstack([f, f + len(v)]), path="two.stl")
    # Two pieces apart, both outward: no warning.
    massprops.mass_properties(apart_v, np.vstack([f, f + len(v)]))
    assert "component" not in warned()
