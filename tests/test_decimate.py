"""Stage 02 decimate: face count on target, shape kept, boundary kept."""

import json

import numpy as np
import pytest
import trimesh

from pipeline.stages import decimate
from pipeline.mesh import decimation
from pipeline.mesh import massprops, topology
from pipeline.core.errors import UserError
from pipeline.mesh.stl import load_mesh, write_stl

from conftest import SAMPLE, icosphere, punch, torus


def uv_sphere(count):
    mesh = trimesh.creation.uv_sphere(radius=1.0, count=[count, count])
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)


def voxel_sphere(voxel_mm):
    """Stair-stepped marching-cubes surface of a voxelized unit sphere, as a CT export looks."""
    from skimage.measure import marching_cubes

    n = int(np.ceil(2.2 / voxel_mm))
    x = (np.arange(n) - n / 2 + 0.5) * voxel_mm
    grid = np.stack(np.meshgrid(x, x, x, indexing="ij"))
    occupancy = np.pad(((grid**2).sum(axis=0) <= 1.0).astype(np.float32), 1)
    vertices, faces, _, _ = marching_cubes(occupancy, 0.5, spacing=(voxel_mm,) * 3)
    return vertices - (n / 2 + 0.5) * voxel_mm, np.ascontiguousarray(faces[:, ::-1], dtype=np.int64)


def test_stair_stepped_sphere_lands_on_target_and_keeps_shape():
    vertices, faces = voxel_sphere(0.012)
    assert len(faces) > 200_000
    target = 20_000
    v2, f2, passes = decimation.decimate(vertices, faces, target)
    assert abs(len(f2) / target - 1) <= 0.05
    exact_volume = 4 / 3 * np.pi
    exact_moment = 2 / 5 * exact_volume  # unit density, R = 1
    record = massprops.mass_properties(v2, f2)
    assert abs(record["volume_mm3"] / exact_volume - 1) < 5e-3
    assert np.allclose(record["principal_moments_mg_mm2"], exact_moment, rtol=2e-3)  # measured 7.4e-4 (2026-12-14)
    assert topology.boundary_loops(f2, len(v2)) == []


def test_default_aggressiveness_would_lose_volume():
    """The measurement behind AGGRESSIVENESS: the library default is far worse on the same mesh."""
    import fast_simplification

    vertices, faces = uv_sphere(400)
    v7, f7 = fast_simplification.simplify(vertices, faces.astype(np.int32), target_count=20_000)
    ours, f_ours, _ = decimation.decimate(vertices, faces, 20_000)
    exact = 4 / 3 * np.pi
    loss_default = abs(massprops.volume_integrals(v7, f7, np.zeros(3))[0] / exact - 1)
    loss_ours = abs(massprops.volume_integrals(ours, f_ours, np.zeros(3))[0] / exact - 1)
    assert loss_ours < loss_default


def test_boundary_loops_are_kept_exactly():
    vertices, faces = icosphere(6)
    centers = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]
    vertices, faces = punch(vertices, faces, centers, 0.15)
    loops_in = topology.boundary_loops(faces, len(vertices))
    v2, f2, _ = decimation.decimate(vertices, faces, 5_000)
    loops_out = topology.boundary_loops(f2, len(v2))
    assert len(loops_out) == len(loops_in) == 3
    ring_in = sorted(map(tuple, np.round(np.concatenate([vertices[l] for l in loops_in]), 12)))
    ring_out = sorted(map(tuple, np.round(np.concatenate([v2[l] for l in loops_out]), 12)))
    assert ring_in == ring_out


def test_torus_genus_and_moments_survive():
    vertices, faces = torus(1.0, 0.3, 400, 120)
    before = massprops.mass_properties(vertices, faces)
    v2, f2, _ = decimation.decimate(vertices, faces, 8_000)
    after = massprops.mass_properties(v2, f2)
    assert topology.euler_characteristic(f2, len(v2)) == 0
    assert abs(after["volume_mm3"] / before["volume_mm3"] - 1) < 5e-3
    assert np.allclose(
        after["principal_moments_mg_mm2"], before["principal_moments_mg_mm2"], rtol=3e-3
    )  # measured 1.0e-3 (2026-12-14)


def test_mesh_under_target_passes_through_unchanged():
    vertices, faces = icosphere(3)
    v2, f2, passes = decimation.decimate(vertices, faces, 50_000)
    assert passes == []
    assert np.array_equal(v2, vertices) and np.array_equal(f2, faces)


def test_report_measures_change_against_input():
    vertices, faces, _ = load_mesh(SAMPLE / "malleus.stl")
    v2, f2, report = decimate.decimate_bone(vertices, faces, 2_000)
    before = massprops.mass_properties(vertices, faces)
    after = massprops.mass_properties(v2, f2)
    assert report["relative_change"]["volume_mm3"] == pytest.approx(
        after["volume_mm3"] / before["volume_mm3"] - 1, abs=1e-12
    )
    moments_change = np.array(after["principal_moments_mg_mm2"]) / before["principal_moments_mg_mm2"] - 1
    assert np.allclose(report["relative_change"]["principal_moments_mm5"], moments_change, atol=1e-12)
    assert report["faces_in"] == len(faces) and report["faces_out"] == len(f2)


@pytest.mark.parametrize("target, ratio", [(0, None), (-5, None), (None, 0.0), (None, 1.5), (None, None), (10, 0.5)])
def test_bad_targets_are_user_errors(target, ratio):
    with pytest.raises(UserError):
        decimate.target_from(1000, target, ratio)


def test_cli_decimates_and_is_deterministic(cli, tmp_path):
    vertices, faces = icosphere(6)
    source = tmp_path / "ball.stl"
    write_stl(source, vertices, faces)
    first = cli("decimate", source, "--target-faces", 5000, "-o", tmp_path / "a", "--json")
    second = cli("decimate", source, "--target-faces", 5000, "-o", tmp_path / "b")
    assert first.status == 0 and second.status == 0, first.err + second.err
    bone = first.json()["bones"]["ball"]
    assert abs(bone["faces_out"] / 5000 - 1) <= 0.05
    assert (tmp_path / "a" / "ball.stl").read_bytes() == (tmp_path / "b" / "ball.stl").read_bytes()
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["parameters"]["target_faces"] == 5000


def test_cli_target_zero_is_one_line_error_and_writes_nothing(cli, tmp_path):
    vertices, faces = icosphere(2)
    source = tmp_path / "ball.stl"
    write_stl(source, vertices, faces)
    result = cli("decimate", source, "--target-faces", 0, "-o", tmp_path / "out")
    assert result.status == 2
    assert len(result.err.strip().splitlines()) == 1 and "--target-faces" in result.err
    assert not (tmp_path / "out").exists()
