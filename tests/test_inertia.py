"""Stage 05 kernels: model frame from a stapes, parallel-axis combination, anatomical assignment."""

import numpy as np
import pytest
import trimesh

from pipeline.anatomy import frame, landmark_rules
from pipeline.dynamics import bodies as body_kernels
from pipeline.mesh import massprops
from pipeline.core import rigidbody
from pipeline.core import seed
from pipeline.mesh.stl import load_mesh

from conftest import SAMPLE, box, random_rotation


def synthetic_stapes(rotation, shift):
    """A footplate (3 x 0.3 x 1.4 mm box, top face at y = 0) with a head post below it (-y).

    In its own frame the footplate's long axis is x, the piston direction +y
    (from the head at y < 0 to the footplate), the footplate centre (0, 0, 0).
    """
    plate = trimesh.creation.box(extents=[3.0, 0.3, 1.4]).apply_translation([0, -0.15, 0])
    post = trimesh.creation.cylinder(radius=0.25, height=2.5, sections=32)
    post.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    post.apply_translation([0, -0.3 - 1.25 + 0.01, 0])
    union = trimesh.boolean.union([plate, post], engine="manifold")
    vertices = np.asarray(union.vertices) @ rotation.T + shift
    return vertices, np.asarray(union.faces, dtype=np.int64)


def synthetic_head(rotation, shift):
    """The head end of :func:`synthetic_stapes`'s post (where an incus would touch it)."""
    return rotation @ np.array([0.0, -0.3 - 2.5 + 0.01, 0.0]) + shift


def openear_head():
    meshes = {bone: load_mesh(SAMPLE / f"{bone}.stl")[:2] for bone in ("incus", "stapes")}
    return landmark_rules.stapes_head(meshes)[0]


def test_frame_recovers_footplate_axes_and_centre():
    rng = np.random.default_rng(3)
    rotation = random_rotation(rng)
    shift = np.array([4.0, -2.0, 7.5])
    vertices, faces = synthetic_stapes(rotation, shift)
    origin, rows, info = frame.stapes_frame(vertices, faces, synthetic_head(rotation, shift))
    np.testing.assert_allclose(origin, shift, atol=1e-9)
    assert rows[1] @ rotation[:, 1] == pytest.approx(1.0, abs=1e-12)  # y: head -> footplate
    assert abs(rows[0] @ rotation[:, 0]) == pytest.approx(1.0, abs=1e-12)  # x: long axis (sign by convention)
    np.testing.assert_allclose(rows @ rows.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rows) == pytest.approx(1.0)
    assert info["footplate_length_mm"] == pytest.approx(3.0, abs=1e-6)
    assert info["footplate_width_mm"] == pytest.approx(
        1.4, abs=7e-8
    )  # float32 corners of the boolean: measured 2.4e-8 (2026-12-14)


def test_frame_of_real_stapes_puts_head_below_the_footplate():
    vertices, faces, _ = load_mesh(SAMPLE / "stapes.stl")
    origin, rows, _ = frame.stapes_frame(vertices, faces, openear_head())
    model = frame.to_model(vertices, origin, rows)
    # The footplate is the top in y; the head is 3-4 mm below; the plate is longer in x than in z.
    assert model[:, 1].max() < 0.2 and model[:, 1].min() < -3.0
    assert np.ptp(model[:, 0]) > 1.5 * np.ptp(model[:, 2])


def test_combining_two_halves_gives_the_whole_box():
    whole = massprops.mass_properties(*box((2.0, 1.0, 0.6), center=(1.0, 0.5, 0.3)), density_mg_mm3=2.5)
    halves = [
        massprops.mass_properties(*box((1.0, 1.0, 0.6), center=(cx, 0.5, 0.3)), density_mg_mm3=2.5) for cx in (0.5, 1.5)
    ]
    combined = body_kernels.combine_bodies(halves)
    assert combined["mass_mg"] == pytest.approx(whole["mass_mg"], rel=1e-12)
    np.testing.assert_allclose(combined["center_of_mass_mm"], whole["center_of_mass_mm"], rtol=1e-12)
    np.testing.assert_allclose(combined["inertia_mg_mm2"], whole["inertia_mg_mm2"], rtol=1e-12, atol=1e-12)


def test_record_in_frame_rotates_the_tensor_and_keeps_invariants():
    rng = np.random.default_rng(5)
    rotation = random_rotation(rng)
    record = massprops.mass_properties(*box((3.0, 1.0, 0.5), rotation=rotation.T, center=(1, 2, 3)))
    moved = body_kernels.record_in_frame(record, np.array([1.0, 2.0, 3.0]), rotation)
    np.testing.assert_allclose(moved["center_of_mass_mm"], 0, atol=1e-12)
    # rotation.T took the box's axes to rotation's columns, so in the model frame the box is axis-aligned.
    expected = np.diag([1.0**2 + 0.5**2, 3.0**2 + 0.5**2, 3.0**2 + 1.0**2]) * record["mass_mg"] / 12
    np.testing.assert_allclose(moved["inertia_mg_mm2"], expected, atol=1e-12)


def test_anatomical_assignment_follows_the_model_axes():
    # A rod along z (SI) has its smallest moment about SI.
    record = massprops.mass_properties(*box((0.5, 1.0, 4.0)))
    moments = body_kernels.anatomical_moments(record)
    assert moments["SI"] == pytest.approx(min(record["principal_moments_mg_mm2"]))
    assert moments["AP"] == pytest.approx((1.0**2 + 4.0**2) / 12 * record["mass_mg"])
    assert all(angle < 1e-6 for angle in moments["angle_deg"].values())


def test_seed_tables_keep_printed_values_and_offer_corrections():
    assert seed.table_4_1()["malleus"]["relative"]["mean"]["SI"] == 115.6
    assert seed.table_4_1("corrected")["malleus"]["relative"]["mean"]["SI"] == 1.0
    assert seed.table_4_1("corrected")["malleus"]["moment_mg_mm2"]["model"]["SI"] == pytest.approx(
        95.16 / 6.1, rel=3e-3
    )
    assert seed.table_4_2()["relative"]["malleus"]["SI"]["b"] == 11
    assert seed.table_4_2("corrected")["relative"]["malleus"]["SI"]["b"] == 1
    # The literature means of Table 4.1 are consistent with their own ratios (to print rounding).
    mean = seed.table_4_1()["malleus"]
    assert mean["moment_mg_mm2"]["mean"]["AP"] / mean["moment_mg_mm2"]["mean"]["SI"] == pytest.approx(6.13, abs=0.01)


def test_frame_survives_stair_steps():
    """The same synthetic stapes voxelized at 20 um and surfaced by marching cubes, as a CT export."""
    from pipeline.mesh import voxels

    rotation = random_rotation(np.random.default_rng(8))
    vertices, faces = synthetic_stapes(rotation, np.zeros(3))
    occupancy, origin_mm = voxels.voxelize(vertices, faces, 0.02)
    ct_vertices, ct_faces = voxels.surface_from_voxels(occupancy, origin_mm, 0.02)
    origin, rows, _ = frame.stapes_frame(ct_vertices, ct_faces, synthetic_head(rotation, np.zeros(3)))
    assert np.degrees(np.arccos(rows[1] @ rotation[:, 1])) < 2.0
    assert np.degrees(np.arccos(abs(rows[0] @ rotation[:, 0]))) < 2.0
    assert np.linalg.norm(origin) < 0.03  # mm, the voxel size and a half


def test_mic_by_parallel_axis_equals_the_two_bones_as_one_mesh():
    """Independent check: the union of two disjoint closed meshes integrates to the combined body."""
    malleus = load_mesh(SAMPLE / "malleus.stl")[:2]
    incus = load_mesh(SAMPLE / "incus.stl")[:2]
    records = [massprops.mass_properties(v, f, 2.2) for v, f in (malleus, incus)]
    combined = body_kernels.combine_bodies(records)
    both_v = np.concatenate([malleus[0], incus[0]])
    both_f = np.concatenate([malleus[1], incus[1] + len(malleus[0])])
    one = massprops.mass_properties(both_v, both_f, 2.2, check_closed=False)
    assert combined["mass_mg"] == pytest.approx(one["mass_mg"], rel=1e-12)
    np.testing.assert_allclose(combined["center_of_mass_mm"], one["center_of_mass_mm"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(combined["inertia_mg_mm2"], one["inertia_mg_mm2"], rtol=1e-10, atol=1e-9)


@pytest.mark.slow  # stage 05 on openear-alpha, about 16 s
def test_stage_05_on_openear_alpha(cli, tmp_path):
    bones = [SAMPLE / f"{b}.stl" for b in ("malleus", "incus", "stapes")]
    assert cli("repair", *bones, "-o", tmp_path / "03").status == 0
    assert (
        cli(
            "layers", *[tmp_path / "03" / f"{b}.stl" for b in ("malleus", "incus", "stapes")], "-o", tmp_path / "04"
        ).status
        == 0
    )
    # A coarse grid for the 5 % cores keeps the test short; the default is the benchmarks' business.
    result = cli(
        "inertia", tmp_path / "03", tmp_path / "04", "-o", tmp_path / "05", "--voxels-per-thickness", 4, "--json"
    )
    assert result.status == 0, result.err
    document = result.json()
    rotation = np.array(document["frame"]["rotation_rows_xyz_in_mesh"])
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    bodies = document["bodies"]
    bones_model = document["bones"]
    assert bodies["MIC"]["mass_mg"] == pytest.approx(
        bones_model["malleus"]["mass_mg"] + bones_model["incus"]["mass_mg"]
    )
    for body in bodies.values():
        assert rigidbody.check_inertia(body["inertia_mg_mm2"], body["mass_mg"])["valid"]
    import pandas as pd

    t42 = pd.read_csv(tmp_path / "05" / "table_4_2.csv")
    t41 = pd.read_csv(tmp_path / "05" / "table_4_1.csv")
    layers_report = __import__("json").loads((tmp_path / "04" / "report.json").read_text())["bones"]
    for bone in ("malleus", "incus"):
        row_c = t42[(t42.bone == bone) & (t42.simulation == "c")].iloc[0]
        # Simulation c is the stage-04 default (2.8/1.5 at 10 %): the same body twice.
        assert row_c.mass_mg == pytest.approx(layers_report[bone]["combined"]["mass_mg"], rel=1e-9)
        row_b = t42[(t42.bone == bone) & (t42.simulation == "b")].iloc[0]
        assert row_b.mass_mg == pytest.approx(2.8 * layers_report[bone]["combined"]["volume_mm3"], rel=1e-12)
        mass_row = t41[(t41.bone == bone) & (t41.quantity == "mass_mg")].iloc[0]
        assert mass_row.ours == pytest.approx(layers_report[bone]["combined"]["mass_mg"], rel=1e-12)
    t43 = pd.read_csv(tmp_path / "05" / "table_4_3.csv")
    mic_mass = t43[(t43.body == "MIC") & (t43.quantity == "mass_kg")].ours.iloc[0]
    assert mic_mass == pytest.approx(bodies["MIC"]["mass_mg"] * 1e-6, rel=1e-12)
    assert (tmp_path / "05" / "table_4_1.md").read_text().startswith("# Table 4.1")


def test_frame_of_a_real_stapes_does_not_depend_on_how_it_lies():
    """The footplate fit is a fixed-point iteration; where it cycles, the answer must not depend on the entry point."""
    vertices, faces, _ = load_mesh(SAMPLE / "stapes.stl")
    head = openear_head()
    origin, rows, _ = frame.stapes_frame(vertices, faces, head)
    rng = np.random.default_rng(5)
    for k in range(4):
        rotation = random_rotation(rng) @ (np.diag([-1.0, 1, 1]) if k % 2 else np.eye(3))
        moved = vertices @ rotation.T + rng.normal(size=3)
        shift = moved.mean(axis=0) - vertices.mean(axis=0) @ rotation.T
        o, r, _ = frame.stapes_frame(moved, faces[:, ::-1] if k % 2 else faces, rotation @ head + shift)
        np.testing.assert_allclose(rotation.T @ r[1], rows[1], atol=1e-9)
        np.testing.assert_allclose(
            rotation.T @ (o - (moved.mean(axis=0) - vertices.mean(axis=0) @ rotation.T)), origin, atol=1e-9
        )


@pytest.mark.parametrize("entry", [0, 1, 2])
def test_a_cycling_refinement_settles_on_the_union_whatever_its_entry(entry):
    sets = [np.array([1, 1, 0, 0, 0], bool), np.array([0, 1, 1, 0, 0], bool), np.array([0, 0, 1, 1, 0], bool)]

    def step(mask):  # a 3-cycle A -> B -> C -> A
        k = next(i for i, s in enumerate(sets) if np.array_equal(s, mask))
        return sets[(k + 1) % 3]

    np.testing.assert_array_equal(frame.settle(sets[entry], step, 10), [1, 1, 1, 1, 0])
    fixed = np.array([0, 0, 0, 1, 1], bool)
    np.testing.assert_array_equal(frame.settle(fixed, lambda m: fixed, 10), fixed)  # a fixed point stays
