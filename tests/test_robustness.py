"""The degradation kernels of the robustness benchmark (pipeline/mesh/degrade.py, benchmarks/bench_robustness.py).

Physical truths: a sphere sampled with partial volume keeps its volume (the
fractions sum to the solid's volume; the thresholded surface encloses
4/3 pi r^3 within a stated tolerance); a rigid motion with a mirror is the
explicit formula, keeps distances, flips the ear side and keeps surfaces
outward; a closing fills a hole narrower than its ball and not one wider;
the benchmark's variants are the same for the same seed.
"""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from pipeline.anatomy import earside, markups
from pipeline.mesh import degrade, massprops

REPO = Path(__file__).resolve().parents[1]


def icosphere(radius_mm):
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=radius_mm)
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)


def volume(vertices, faces):
    return massprops.volume_integrals(vertices, faces, vertices.mean(axis=0))[0]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_robustness", REPO / "benchmarks" / "bench_robustness.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_partial_volume_sums_to_the_solid_and_the_surface_keeps_the_sphere():
    r, h = 1.0, 0.1
    vertices, faces = icosphere(r)
    vertices = vertices + [0.0123, -0.0377, 0.0291]  # off the lattice
    fraction, origin = degrade.partial_volume(vertices, faces, h, 4)
    assert fraction.min() >= 0 and fraction.max() <= 1
    # Fractions strictly between 0 and 1 exist only at the surface: partial volume, not a binary mask.
    assert ((fraction > 0) & (fraction < 1)).sum() > 0.5 * (fraction == 1).sum() ** (2 / 3)
    # Fine centres counted exactly: the sum estimates the mesh's volume within the fine grid's error.
    assert abs(fraction.sum() * h**3 - volume(vertices, faces)) < 0.01 * volume(vertices, faces)
    sphere = 4 / 3 * math.pi * r**3
    sigma = 0.5  # voxels
    v, f, _ = degrade.degraded_surface(fraction, origin, h, sigma, 0.5)
    # Stated tolerance: 3 % at r = 10 h (marching cubes of a 0/1 mask cuts every corner voxel's corner,
    # about -1.5 % here; the icosphere is 0.2 % below the sphere).
    assert abs(volume(v, f) - sphere) < 0.03 * sphere, volume(v, f)
    assert np.linalg.norm(v.mean(axis=0) - vertices.mean(axis=0)) < 0.1 * h
    # The smoothed surface: the 0.5 level of a blurred ball lies about sigma^2 / r inside it, with the
    # point spread and the smoothing blur adding their variances; within 2 % of that ball.
    v, f, _ = degrade.degraded_surface(fraction, origin, h, sigma, 0.5, smooth=True)
    shrunk = r - ((sigma * h) ** 2 + (degrade.SMOOTH_SIGMA_VOXELS * h) ** 2) / r
    assert abs(volume(v, f) - 4 / 3 * math.pi * shrunk**3) < 0.02 * sphere, volume(v, f)
    assert np.linalg.norm(v.mean(axis=0) - vertices.mean(axis=0)) < 0.1 * h


def test_partial_volume_lattice_is_shared_between_meshes():
    h, s = 0.1, 3
    a = icosphere(0.5)
    b = (a[0] + [1.7123, 0.3311, -0.9457], a[1])
    _, origin_a = degrade.partial_volume(*a, h, s)
    _, origin_b = degrade.partial_volume(*b, h, s)
    steps = (origin_b - origin_a) / h
    assert np.allclose(steps, np.round(steps), atol=1e-9)


def test_rigid_motion_with_mirror_is_the_explicit_formula_and_flips_the_side():
    rng = np.random.default_rng(5)
    linear, shift = degrade.random_rigid_motion(rng, mirror=True)
    rotation = degrade.random_rotation(np.random.default_rng(5))
    # The same draws: the rotation first, then the shift.
    assert np.allclose(linear, rotation @ np.diag([-1.0, 1.0, 1.0]))
    assert np.isclose(np.linalg.det(linear), -1.0) and np.allclose(linear @ linear.T, np.eye(3))
    points = markups.read_landmarks(REPO / "raw_ct" / "openear-alpha" / "landmarks.mrk.json")
    moved = {label: degrade.move_points(p, linear, shift) for label, p in points.items()}
    for label, p in points.items():
        x, y, z = p
        explicit = np.array(
            [rotation[i, 0] * -x + rotation[i, 1] * y + rotation[i, 2] * z + shift[i] for i in range(3)]
        )
        assert np.allclose(moved[label], explicit, atol=1e-12)
    a, b = np.asarray(points["KH7"]), np.asarray(points["KAS"])
    assert np.isclose(np.linalg.norm(moved["KH7"] - moved["KAS"]), np.linalg.norm(a - b))
    assert earside.side_from_landmarks(moved)["side"] != earside.side_from_landmarks(points)["side"]
    plain, plain_shift = degrade.random_rigid_motion(np.random.default_rng(6))
    assert np.isclose(np.linalg.det(plain), 1.0)
    same = {label: degrade.move_points(p, plain, plain_shift) for label, p in points.items()}
    assert earside.side_from_landmarks(same)["side"] == earside.side_from_landmarks(points)["side"]
    # A mirrored mesh stays outward (positive volume), with its volume.
    vertices, faces = icosphere(1.0)
    v, f = degrade.move_mesh(vertices, faces, linear, shift)
    assert np.isclose(volume(v, f), volume(vertices, faces))


def euler_characteristic(vertices, faces):
    return len(np.unique(faces)) - len(faces) * 3 // 2 + len(faces)


def test_film_spans_a_flat_ring_exactly_and_nothing_else():
    # A square ring, 4 voxels thick in z, around a 7 x 7 hole: the film is the missing plate.
    mask = np.zeros((30, 30, 12), dtype=bool)
    mask[8:22, 8:22, 4:8] = True
    mask[11:18, 11:18, :] = False
    filled = degrade.fill_between(mask, 2.0, 2)
    assert filled[11:18, 11:18, 4:8].all()
    assert filled.sum() == mask.sum() + 7 * 7 * 4
    # Seen across the ring, nothing is enclosed.
    assert (degrade.fill_between(mask, 2.0, 0) == mask).all()


def test_filled_torus_is_a_disc_and_only_along_its_axis():
    big, small = 1.0, 0.3
    torus = trimesh.creation.torus(major_radius=big, minor_radius=small, major_sections=96, minor_sections=48)
    turn = degrade.random_rotation(np.random.default_rng(3))  # the torus' axis z turned away from the grid's
    axis = turn[:, 2]
    vertices, faces = np.asarray(torus.vertices) @ turn.T, np.asarray(torus.faces)
    torus_volume = 2 * math.pi**2 * big * small**2
    half = 0.1
    v, f = degrade.filled_in_plane(vertices, faces, axis, 0.02, half)
    # Genus 1 -> 0; the film is the plate of the hole's disc, 2 * half thick, in the torus' plane.
    assert euler_characteristic(v, f) == 2
    film = math.pi * (big - small) ** 2 * 2 * half
    assert abs(volume(v, f) - (torus_volume + film)) < 0.03 * (torus_volume + film), volume(v, f)
    # Seen along a direction in its plane, the torus encloses nothing: it stays a torus.
    v, f = degrade.filled_in_plane(vertices, faces, np.cross(axis, [1.0, 0.0, 0.0]), 0.02, half)
    assert euler_characteristic(v, f) == 0
    assert abs(volume(v, f) - torus_volume) < 0.03 * torus_volume


def test_variant_plan_is_deterministic_and_covers_the_issue(bench):
    first, again, other = bench.variant_plan(11), bench.variant_plan(11), bench.variant_plan(12)

    def key(plan):
        return [
            (
                v["name"],
                v["sigma_voxels"],
                v["level"],
                v["surface"],
                v["foramen"],
                v["mirror"],
                v["linear"].tobytes(),
                v["shift_mm"].tobytes(),
                str(v["coarse_faces"]),
            )
            for v in plan
        ]

    assert key(first) == key(again)
    assert key(first) != key(other)
    assert len(first) >= 60
    assert {v["voxel_mm"] for v in first} == {0.05, 0.10, 0.15, 0.20, 0.25}
    assert 0.4 < np.mean([v["mirror"] for v in first]) < 0.6
    coarse = [v for v in first if v["coarse_faces"]]
    assert coarse and all(
        v["coarse_faces"]["stapes"] == 300 and all(300 <= n <= 600 for n in v["coarse_faces"].values()) for v in coarse
    )
    # Every voxel size meets every threshold, both surfaces and both foramen states.
    for h in bench.VOXELS_MM:
        members = [v for v in first if v["voxel_mm"] == h]
        assert {v["level"] for v in members} == set(bench.LEVELS)
        assert {v["surface"] for v in members} == set(bench.SURFACES)
        assert {v["foramen"] for v in members} == set(bench.FORAMEN)
