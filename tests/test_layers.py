"""Stage 04 layers: cortical shell and trabecular core (seed eq. 4.2) against exact references.

References. A mesh of a sphere or an ellipsoid is a convex polyhedron, and
the inner parallel body of a convex polyhedron (its points at least t from
the surface) is exactly the intersection of its face half-spaces moved in by
t: :func:`inner_parallel_body` builds it with scipy's half-space
intersection, so the layers of the *mesh* have exact reference integrals
("the polyhedral equivalent"), free of the mesh's own faceting error. The
ellipsoid is also compared with the smooth body: its inner parallel body is
bounded by p(s) - t n(s), meshed finely enough to converge
(:func:`smooth_ellipsoid_layers`); there the bone mesh's own faceting error
(its volume deficit, measured) is part of the difference.
"""

import functools
import json
import re

import numpy as np
import pytest
from scipy.spatial import ConvexHull, HalfspaceIntersection

from pipeline.mesh import layers, manifold, massprops, topology
from pipeline.mesh.contour import contour
from distance_oracle import point_triangle_distance2, triangle_table
from pipeline.mesh.distance import surface_distances
from pipeline.mesh.distance_field import crossed_cell_corners, distance_field, snap
from pipeline.stages import layers as layers_stage
from pipeline.core import rigidbody
from pipeline.core.errors import UserError
from pipeline.core.specimen import load_specimen
from pipeline.mesh.stl import load_mesh, write_stl

from conftest import SAMPLE, box, icosphere

RHO_C, RHO_T = 2.8, 1.5
SEMI_AXES = np.array([1.0, 0.8, 0.6])
TOLERANCE = 2e-3  # 0.2 % on combined mass and principal moments


# --- helpers ----------------------------------------------------------------------------


def volume(vertices, faces):
    return massprops.volume_integrals(vertices, faces, np.asarray(vertices).mean(axis=0))[0]


def thickness(vertices, faces, fraction):
    return layers.cortical_thickness_mm(volume(vertices, faces), fraction)


def inner_parallel_body(vertices, faces, t):
    """Exact inner parallel body of a convex polyhedron: its face planes moved in by t."""
    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    offset = np.einsum("ij,ij->i", normal, tri[:, 0])
    corners = HalfspaceIntersection(np.column_stack([normal, t - offset]), vertices.mean(axis=0)).intersections
    hull = ConvexHull(corners)
    core_faces = hull.simplices.copy()
    c = corners[core_faces]
    outward = np.einsum("ij,ij->i", np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), c[:, 0] - corners.mean(axis=0)) > 0
    core_faces[~outward] = core_faces[~outward][:, ::-1]
    return corners, core_faces


def errors(record, reference):
    """Relative errors of the combined mass and of each combined principal moment (max)."""
    mass = record["combined"]["mass_mg"] / reference["combined"]["mass_mg"] - 1
    moments = (
        np.array(record["combined"]["principal_moments_mg_mm2"])
        / np.array(reference["combined"]["principal_moments_mg_mm2"])
        - 1
    )
    return abs(mass), float(np.abs(moments).max())


def solid_problems(vertices, faces):
    """(open edges, non-manifold edges, misoriented edges, pinched vertices, manifold3d status)."""
    n = len(vertices)
    table = topology.EdgeTable(faces, n)
    return (
        int((table.uses == 1).sum()),
        len(topology.nonmanifold_edges(faces, n, table)),
        topology.misoriented_edges(faces, n, table),
        int((topology.vertex_fans(faces, n) > 1).sum()),
        manifold.status(vertices, faces),
    )


CLOSED = (0, 0, 0, 0, "NoError")


def pieces(vertices, faces):
    n, labels = topology.face_components(faces, len(vertices))
    return [topology.remove_unused_vertices(vertices, faces[labels == k]) for k in range(n)]


def ellipsoid_mesh(subdivisions):
    """Icosphere scaled to the semi-axes: a convex polyhedron with its vertices on the ellipsoid."""
    vertices, faces = icosphere(subdivisions)
    return vertices * SEMI_AXES, faces


def offset_ellipsoid(subdivisions, t):
    """Inscribed mesh of the inner offset surface p - t n of the ellipsoid."""
    sphere, faces = icosphere(subdivisions)
    p = sphere * SEMI_AXES
    n = p / SEMI_AXES**2
    return p - t * n / np.linalg.norm(n, axis=1)[:, None], faces


def smooth_ellipsoid_layers(t):
    """Converged volume and second moment (about the centre) of the smooth ellipsoid and of its inner parallel body.

    The bone by closed form (V = 4/3 pi abc, J = V/5 diag(a^2, b^2, c^2));
    the core from inscribed meshes of its surface at 2 refinements, whose
    error falls 4 times per refinement (faceting, h^2): Richardson's
    extrapolation removes it.
    """
    bone_volume = 4 / 3 * np.pi * SEMI_AXES.prod()
    bone_second = bone_volume / 5 * np.diag(SEMI_AXES**2)
    coarse, fine = (massprops.volume_integrals(*offset_ellipsoid(k, t), np.zeros(3)) for k in (6, 7))
    core_volume = fine[0] + (fine[0] - coarse[0]) / 3
    core_second = fine[2] + (fine[2] - coarse[2]) / 3
    return (bone_volume, bone_second), (core_volume, core_second), (coarse, fine)


def combined_from(bone, core):
    """Combined mass and principal moments from (volume, second moment) of bone and core, both centred at 0."""
    mass = RHO_C * bone[0] - (RHO_C - RHO_T) * core[0]
    second = RHO_C * bone[1] - (RHO_C - RHO_T) * core[1]
    return mass, np.linalg.eigvalsh(rigidbody.inertia_from_second_moment(second))


# --- thickness --------------------------------------------------------------------------


def test_thickness_is_fraction_times_cube_root_of_volume():
    # Seed eq. 4.2 in one unit: 10 % of a 27 mm^3 bone is 0.3 mm.
    assert layers.cortical_thickness_mm(27.0, 0.10) == pytest.approx(0.3)
    assert layers.cortical_thickness_mm(8.0, 0.05) == pytest.approx(0.1)


# --- the distance field ---------------------------------------------------------------------


def test_exact_distance_matches_brute_force():
    # Points anywhere in and around a decimated-looking mesh (random
    # triangle sizes and orientations): the tree search must find the
    # nearest of all triangles.
    vertices, faces = icosphere(3)
    rng = np.random.default_rng(7)
    vertices = vertices * (1 + 0.2 * rng.random((len(vertices), 1)))
    points = rng.uniform(-1.5, 1.5, size=(300, 3))
    distance = surface_distances(vertices, faces, points)
    table = triangle_table(vertices[faces])
    brute = [np.sqrt(point_triangle_distance2(np.repeat(p[None], len(faces), 0), table).min()) for p in points]
    assert np.allclose(distance, brute, rtol=0, atol=1e-12)
    # An independent closest-point formula (trimesh) on a sample of pairs.
    from trimesh.triangles import closest_point

    pairs = rng.integers(len(faces), size=2000)
    p = points[rng.integers(len(points), size=2000)]
    reference = np.linalg.norm(closest_point(vertices[faces[pairs]], p) - p, axis=1)
    assert np.allclose(np.sqrt(point_triangle_distance2(p, table[pairs])), reference, atol=1e-12)


def test_field_is_exact_at_every_corner_of_every_cell_the_surface_crosses():
    # Marching cubes reads the field only at the corners of the cells whose
    # corners differ in sign: there it must be the exact distance, so the
    # contour is that of a fully exact field.
    from scipy import ndimage

    from pipeline.mesh import voxels

    vertices, faces = icosphere(4)
    t, h = 0.2, 0.02
    field, origin, stats = distance_field(vertices, faces, t, h)
    inside, _ = voxels.voxelize(vertices, faces, h)
    wide = inside & (np.abs(ndimage.distance_transform_edt(inside, sampling=h) - t) < 6 * h)
    exact = field.astype(np.float64)
    exact[wide] = snap(surface_distances(vertices, faces, origin + np.argwhere(wide) * h) - t, h)
    assert ((exact > 0) == (field > 0)).all()
    read = crossed_cell_corners(exact > 0)
    assert read.sum() > 1000 and sum(stats["exact_voxels"]) < wide.sum()
    assert np.abs(field[read] - exact[read]).max() < 1e-7 * h  # float32 storage


# --- sphere ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sphere():
    return icosphere(5, radius=1.0)  # 20,480 faces


@functools.lru_cache(maxsize=None)
def sphere_core(fraction, voxels_per_thickness):
    """core_mesh of the 20,480-face sphere at t = f cbrt(V), h = t / n: two tests use f = 0.23 at t/10."""
    vertices, faces = icosphere(5, radius=1.0)
    t = thickness(vertices, faces, fraction)
    return layers.core_mesh(vertices, faces, t, voxel_mm=t / voxels_per_thickness)


@pytest.mark.parametrize("fraction", [0.10, 0.23])
def test_sphere_layers_match_the_exact_polyhedral_layers(sphere, fraction):
    vertices, faces = sphere
    t = thickness(vertices, faces, fraction)
    core_v, core_f, info = sphere_core(fraction, 10)
    assert info["voxel_mm"] == pytest.approx(t / 10)
    assert solid_problems(core_v, core_f) == CLOSED
    assert info["pieces"] == 1 and volume(core_v, core_f) > 0
    # Core radius R - t: between the inradius and the circumradius of the
    # polyhedron, less t (faceting), up to marching cubes' own error (h^2 / R).
    planes = vertices[faces].mean(axis=1)
    inradius = np.linalg.norm(planes, axis=1).min() * 0.9999
    radius = np.linalg.norm(core_v, axis=1)
    h = info["voxel_mm"]
    assert radius.min() > inradius - t - 0.01 * h and radius.max() < 1.0 - t + 0.01 * h
    # Mass properties against the exact layers of the polyhedron: measured
    # 8e-5 (f = 0.10) and 2.7e-4 (f = 0.23) on the mass.
    exact = massprops.two_density_record(vertices, faces, *inner_parallel_body(vertices, faces, t), t, RHO_C, RHO_T)
    record = massprops.two_density_record(vertices, faces, core_v, core_f, t, RHO_C, RHO_T)
    mass_error, moment_error = errors(record, exact)
    assert mass_error < TOLERANCE and moment_error < TOLERANCE
    # Against the smooth sphere's closed form the mesh's own faceting (its
    # volume deficit, 0.05 % here) adds to the error.
    faceting = abs(volume(vertices, faces) / (4 / 3 * np.pi) - 1)
    smooth_mass = RHO_C * 4 / 3 * np.pi - (RHO_C - RHO_T) * 4 / 3 * np.pi * (1 - t) ** 3
    assert abs(record["combined"]["mass_mg"] / smooth_mass - 1) < TOLERANCE + 2 * faceting
    smooth_moment = 2 / 5 * (RHO_C * 4 / 3 * np.pi - (RHO_C - RHO_T) * 4 / 3 * np.pi * (1 - t) ** 5)
    assert np.allclose(record["combined"]["principal_moments_mg_mm2"], smooth_moment, rtol=TOLERANCE + 3 * faceting)


def test_sphere_error_shrinks_with_a_finer_grid(sphere):
    vertices, faces = sphere
    t = thickness(vertices, faces, 0.23)
    exact_core = inner_parallel_body(vertices, faces, t)
    exact = massprops.two_density_record(vertices, faces, *exact_core, t, RHO_C, RHO_T)
    core_errors, mass_errors = [], []
    for n in (10, 20):
        core_v, core_f, _ = sphere_core(0.23, n)
        record = massprops.two_density_record(vertices, faces, core_v, core_f, t, RHO_C, RHO_T)
        core_errors.append(abs(volume(core_v, core_f) / volume(*exact_core) - 1))
        mass_errors.append(errors(record, exact)[0])
    # Marching cubes' error goes like h^2: halving h quarters it (measured
    # 2.0e-3 -> 5.1e-4 on the core); at least halving is required.
    assert core_errors[1] < core_errors[0] / 2
    assert mass_errors[1] < mass_errors[0] / 2


# --- ellipsoid ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ellipsoid():
    return ellipsoid_mesh(5)


def test_smooth_offset_reference_converges():
    t = layers.cortical_thickness_mm(4 / 3 * np.pi * SEMI_AXES.prod(), 0.10)
    assert t < SEMI_AXES.min() ** 2 / SEMI_AXES.max()  # inside the smallest radius of curvature
    volumes = [massprops.volume_integrals(*offset_ellipsoid(k, t), np.zeros(3))[0] for k in (5, 6, 7)]
    steps = np.diff(volumes)
    # Inscribed meshes: each refinement quarters the (negative) faceting error.
    assert (steps > 0).all() and steps[1] / steps[0] == pytest.approx(0.25, abs=3e-4)  # measured 8.6e-5 (2026-12-14)
    _, core, _ = smooth_ellipsoid_layers(t)
    assert abs(core[0] / volumes[-1] - 1) < 1e-4


def test_ellipsoid_layers_match_the_smooth_body(ellipsoid):
    vertices, faces = ellipsoid
    t = thickness(vertices, faces, 0.10)
    core_v, core_f, info = layers.core_mesh(vertices, faces, t)
    assert solid_problems(core_v, core_f) == CLOSED and info["pieces"] == 1
    record = massprops.two_density_record(vertices, faces, core_v, core_f, t, RHO_C, RHO_T)
    bone, core, _ = smooth_ellipsoid_layers(t)
    mass, moments = combined_from(bone, core)
    assert abs(record["combined"]["mass_mg"] / mass - 1) < TOLERANCE
    assert np.abs(np.array(record["combined"]["principal_moments_mg_mm2"]) / moments - 1).max() < TOLERANCE
    # Each layer: the bone mesh is 0.054 % short of the ellipsoid (faceting),
    # its core about as much more (measured -9.2e-4 on the core volume).
    faceting = abs(volume(vertices, faces) / bone[0] - 1)
    assert faceting < 1e-3
    assert abs(record["trabecular"]["volume_mm3"] / core[0] - 1) < 2 * faceting + 1e-3
    assert abs(record["cortical"]["volume_mm3"] / (bone[0] - core[0]) - 1) < 3 * faceting + 2e-3
    assert record["combined"]["density_mg_mm3"] == {"cortical": RHO_C, "trabecular": RHO_T}
    assert record["combined"]["volume_mm3"] == pytest.approx(volume(vertices, faces), rel=1e-12)
    # Symmetric body: centre of mass at the origin, principal axes the coordinate axes.
    assert np.allclose(record["combined"]["center_of_mass_mm"], 0, atol=2.5e-8)  # measured 7.8e-9 (2026-12-14)
    # Ascending moments: the smallest about the longest axis (x).
    assert np.allclose(
        np.abs(record["combined"]["principal_axes"]), np.eye(3), atol=1e-6
    )  # measured 3.3e-7 (2026-12-14)


def test_ellipsoid_error_shrinks_with_a_finer_grid(ellipsoid):
    vertices, faces = ellipsoid
    t = thickness(vertices, faces, 0.15)
    exact_core = inner_parallel_body(vertices, faces, t)
    exact = massprops.two_density_record(vertices, faces, *exact_core, t, RHO_C, RHO_T)
    _, smooth_core, _ = smooth_ellipsoid_layers(t)
    polyhedral, smooth = [], []
    for h in (t / 10, t / 20):
        core_v, core_f, _ = layers.core_mesh(vertices, faces, t, voxel_mm=h)
        record = massprops.two_density_record(vertices, faces, core_v, core_f, t, RHO_C, RHO_T)
        polyhedral.append(max(errors(record, exact)))
        smooth.append(abs(volume(core_v, core_f) / smooth_core[0] - 1))
    # Against the exact layers of the polyhedron, the grid's error alone:
    # h^2 (measured 1.6e-4 -> 3.9e-5 on the combined mass and moments).
    assert polyhedral[1] < polyhedral[0] / 2
    # Against the smooth body the faceting of the bone mesh stays (its core
    # is smaller by about as much as the bone): the core's error still
    # shrinks (measured -1.4e-3 -> -9.5e-4). The combined mass need not: its
    # faceting error (bone short) and the grid's (core short) have opposite
    # signs and partly cancel.
    assert smooth[1] < smooth[0] < 2e-3


# --- special shapes ---------------------------------------------------------------------------


def test_thin_body_is_all_cortical(warned):
    # 0.1 mm thick, t = 0.1 cbrt(0.4) = 0.074 mm: nowhere thicker than 2t.
    turn = np.array([[0.8, -0.6, 0.0], [0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])  # about z: the grid stays thin
    vertices, faces = box((2.0, 2.0, 0.1), center=(0.3, -0.2, 0.1), rotation=turn)
    core_v, core_f, shell_v, shell_f, report = layers.layer_bone(vertices, faces, 0.10, RHO_C, RHO_T)
    assert "no trabecular core" in warned()
    assert len(core_f) == 0 and report["core_pieces"] == 0 and report["core_volume_fraction"] == 0
    assert report["trabecular"] is None
    assert np.array_equal(shell_v, vertices) and np.array_equal(shell_f, faces)
    homogeneous = massprops.mass_properties(vertices, faces, RHO_C)
    for key in ("volume_mm3", "mass_mg", "center_of_mass_mm", "inertia_mg_mm2", "principal_moments_mg_mm2"):
        assert np.allclose(report["cortical"][key], homogeneous[key], rtol=1e-12, atol=1e-15)
        assert report["combined"][key] == report["cortical"][key]
    assert report["combined"]["density_mg_mm3"] == {"cortical": RHO_C, "trabecular": RHO_T}


def dumbbell():
    """Two balls (r 0.5, centres x = +-0.75) joined by a rod of radius 0.07 mm: one closed mesh."""
    import manifold3d

    ball = manifold3d.Manifold.sphere(0.5, 96)
    rod = manifold3d.Manifold.cylinder(1.5, 0.07, 0.07, 48, True).rotate((0.0, 90.0, 0.0))
    solid = ball.translate((-0.75, 0.0, 0.0)) + ball.translate((0.75, 0.0, 0.0)) + rod
    mesh = solid.to_mesh64()
    return np.array(mesh.vert_properties[:, :3], dtype=np.float64), np.array(mesh.tri_verts, dtype=np.int64)


def test_core_in_several_pieces():
    vertices, faces = dumbbell()
    assert len(pieces(vertices, faces)) == 1
    t = thickness(vertices, faces, 0.10)
    assert 0.07 < t < 0.5  # the rod is thinner than 2t, the balls are not
    core_v, core_f, shell_v, shell_f, report = layers.layer_bone(vertices, faces, 0.10, RHO_C, RHO_T)
    assert report["core_pieces"] == 2
    assert solid_problems(core_v, core_f) == CLOSED and solid_problems(shell_v, shell_f) == CLOSED
    ball_core = 4 / 3 * np.pi * (0.5 - t) ** 3
    for (piece_v, piece_f), side in zip(sorted(pieces(core_v, core_f), key=lambda p: p[0][:, 0].mean()), (-1, 1)):
        piece_volume, first, _ = massprops.volume_integrals(piece_v, piece_f, np.zeros(3))
        assert piece_volume == pytest.approx(ball_core, rel=0.01)  # the balls are 96-gons: faceting ~0.2 %
        assert np.allclose(first / piece_volume, [0.75 * side, 0, 0], atol=1.5e-4)  # measured 5.2e-5 (2026-12-14)
    # The shell mesh of the boolean has the integrals of bone - core.
    origin = vertices.mean(axis=0)
    bone, core, shell = (
        massprops.volume_integrals(v, f, origin) for v, f in ((vertices, faces), (core_v, core_f), (shell_v, shell_f))
    )
    for k in range(3):
        assert np.allclose(shell[k], bone[k] - core[k], rtol=1e-9, atol=1e-12)
    assert report["cortical"]["volume_mm3"] == pytest.approx(shell[0], rel=1e-9)


def test_ambiguous_marching_cubes_faces_are_retried(monkeypatch):
    # A face-test tie of Lewiner's marching cubes (scikit-image issue 8109)
    # gives duplicate faces; the contour is retried on a jittered field.
    tie = np.array([[[13, -1], [-1, -7]], [[-1, 1], [7, -7]], [[15, -9], [-3, -1]]], dtype=float) * 0.01
    field = np.pad(tie, 3, constant_values=-0.05)
    vertices, faces = contour(field, np.zeros(3), 0.01)
    assert solid_problems(vertices, faces)[1] > 0
    monkeypatch.setattr(layers, "distance_field", lambda *args, **kwargs: (field, np.zeros(3), {}))
    core_v, core_f, info = layers.core_mesh(*icosphere(1), 0.1, voxel_mm=0.01)
    assert info["contour_attempts"] == 2 and solid_problems(core_v, core_f) == CLOSED


# --- the public edge ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "settings, words",
    [
        ({"thickness_fraction": 0.0}, "thickness_fraction must be the fraction f of t = f cbrt(V) in (0, 0.5)"),
        ({"thickness_fraction": 0.5}, "thickness_fraction must be"),
        ({"thickness_fraction": float("nan")}, "thickness_fraction must be a number"),
        ({"cortical_density_mg_mm3": 0.0}, "cortical_density_mg_mm3 must be a density in mg/mm^3 in (0, 30]"),
        ({"trabecular_density_mg_mm3": 31.0}, "trabecular_density_mg_mm3 must be"),
        ({"voxel_mm": -0.01}, "voxel size must be positive"),
    ],
)
def test_bad_settings_are_refused_in_the_kernels_terms(settings, words, tmp_path):
    # The kernel's ValueError names the setting (the ranges of specimen.RANGES); the stage's is one line.
    vertices, faces = icosphere(2)
    with pytest.raises(ValueError) as error:
        layers.layer_bone(vertices, faces, **settings)
    assert str(error.value).startswith(words) and "\n" not in str(error.value)
    write_stl(tmp_path / "bone.stl", vertices, faces)
    with pytest.raises(UserError, match=re.escape(words)):
        layers_stage.run({"bone": tmp_path / "bone.stl"}, tmp_path / "out", **settings)
    assert not (tmp_path / "out").exists()


def test_open_mesh_is_refused(tmp_path):
    vertices, faces = icosphere(3)
    cap = vertices[faces].mean(axis=1)[:, 2] > 0.9
    write_stl(tmp_path / "open.stl", vertices, faces[~cap])
    with pytest.raises(UserError) as error:
        layers_stage.run({"malleus": tmp_path / "open.stl"}, tmp_path / "out")
    message = str(error.value)
    assert "open.stl" in message and message.endswith("run repair first") and "\n" not in message


def test_trabecular_denser_than_cortical_is_a_warning(warned):
    vertices, faces = icosphere(3)
    _, core_f, _, _, report = layers.layer_bone(vertices, faces, 0.2, 1.5, 2.8)
    assert "trabecular density 2.8 mg/mm^3 is above the cortical 1.5" in warned()
    assert len(core_f) and report["combined"]["mass_mg"] > report["cortical"]["mass_mg"]


# --- the file wrapper ---------------------------------------------------------------------------


def test_run_is_deterministic_and_reads_back(tmp_path):
    sources = tmp_path / "in"
    write_stl(sources / "malleus.stl", *icosphere(4))
    write_stl(sources / "stapes.stl", *dumbbell())
    bone_paths = {"malleus": sources / "malleus.stl", "stapes": sources / "stapes.stl"}
    first = layers_stage.run(bone_paths, tmp_path / "a", thickness_fraction=0.2)
    layers_stage.run(bone_paths, tmp_path / "b", thickness_fraction=0.2)
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == [
        "malleus_core.stl",
        "malleus_shell.stl",
        "manifest.json",
        "report.json",
        "stapes_core.stl",
        "stapes_shell.stl",
    ]
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    document = json.loads((tmp_path / "a" / "report.json").read_text())
    assert document == json.loads(json.dumps(first))
    assert document["units"] == {"length": "mm", "mass": "mg", "density": "mg/mm^3", "inertia": "mg*mm^2"}
    stapes = document["bones"]["stapes"]
    assert set(stapes) == {
        "source",
        "core_stl",
        "shell_stl",
        "thickness_fraction",
        "thickness_mm",
        "voxel_mm",
        "core_pieces",
        "core_volume_fraction",
        "core_faces",
        "shell_faces",
        "cortical",
        "trabecular",
        "combined",
    }
    assert stapes["core_pieces"] == 2 and stapes["thickness_fraction"] == 0.2
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["stage"] == "04_layers" and manifest["parameters"]["cortical_density_mg_mm3"] == 2.8
    # The STL files (float32) read back as closed meshes with the reported volumes.
    for bone in bone_paths:
        core_v, core_f, _ = load_mesh(tmp_path / "a" / f"{bone}_core.stl")
        shell_v, shell_f, _ = load_mesh(tmp_path / "a" / f"{bone}_shell.stl")
        massprops.require_closed(core_v, core_f)
        massprops.require_closed(shell_v, shell_f)
        record = document["bones"][bone]
        assert volume(core_v, core_f) == pytest.approx(record["trabecular"]["volume_mm3"], rel=1e-9)
        assert volume(shell_v, shell_f) == pytest.approx(record["cortical"]["volume_mm3"], rel=1e-6)


def test_run_specimen_reads_stage_03(tmp_path):
    root = tmp_path / "raw" / "demo"
    root.mkdir(parents=True)
    (root / "specimen.toml").write_text('species = "human"\n')
    repaired = tmp_path / "outputs" / "demo" / "03_repair"
    repaired.mkdir(parents=True)
    write_stl(repaired / "incus.stl", *icosphere(3))
    (repaired / "report.json").write_text(json.dumps({"bones": {"incus": {}}}))
    (repaired / "manifest.json").write_text("{}")
    document = layers_stage.run_specimen(load_specimen(root), out_root=tmp_path / "outputs", thickness_fraction=0.2)
    assert document["bones"]["incus"]["thickness_fraction"] == 0.2
    assert (tmp_path / "outputs" / "demo" / "04_layers" / "incus_shell.stl").is_file()
    with pytest.raises(UserError, match="run `python -m pipeline repair"):
        layers_stage.run_specimen(load_specimen(root), out_root=tmp_path / "elsewhere")


def test_empty_core_writes_no_core_file(tmp_path, capsys):
    write_stl(tmp_path / "plate.stl", *box((2.0, 2.0, 0.1)))
    document = layers_stage.run({"stapes": tmp_path / "plate.stl"}, tmp_path / "out")
    assert document["bones"]["stapes"]["core_stl"] is None
    assert not (tmp_path / "out" / "stapes_core.stl").exists()
    assert (tmp_path / "out" / "stapes_shell.stl").is_file()


# --- the real bones ------------------------------------------------------------------------------


@pytest.mark.parametrize("bone", ["malleus", "incus", "stapes"])
def test_real_bones(bone):
    vertices, faces, _ = load_mesh(SAMPLE / f"{bone}.stl")
    core_v, core_f, shell_v, shell_f, report = layers.layer_bone(vertices, faces)
    assert solid_problems(core_v, core_f) == CLOSED
    assert solid_problems(shell_v, shell_f) == CLOSED
    origin = vertices.mean(axis=0)
    whole, core, shell = (
        massprops.volume_integrals(v, f, origin) for v, f in ((vertices, faces), (core_v, core_f), (shell_v, shell_f))
    )
    for k in range(3):
        assert np.allclose(shell[k], whole[k] - core[k], rtol=1e-9, atol=1e-12)
    total = report["combined"]["mass_mg"]
    assert total == pytest.approx(report["cortical"]["mass_mg"] + report["trabecular"]["mass_mg"], rel=1e-12)
    assert RHO_T * whole[0] < total < RHO_C * whole[0]
    # At f = 0.10 the crura of the stapes are thinner than 2t = 0.26 mm over
    # part of their length: its core falls apart into a piece at either end.
    assert report["core_pieces"] == (2 if bone == "stapes" else 1)
    assert 0.25 < report["core_volume_fraction"] < 0.5


def _spheres(*pieces):
    """One mesh of icospheres (radius mm, centre, wound inward?)."""
    vertices, faces = [], []
    for radius, centre, inward in pieces:
        v, f = icosphere(4)
        faces.append((f[:, ::-1] if inward else f) + sum(len(x) for x in vertices))
        vertices.append(radius * v + centre)
    return np.vstack(vertices), np.vstack(faces)


def test_a_hollow_bone_has_the_core_between_its_two_offset_surfaces():
    """Concentric spheres R = 1.5, r = 0.6 mm, the inner wound inward (a cavity): the core is r + t < |x| < R - t."""
    v, f = _spheres((1.5, [0, 0, 0], False), (0.6, [0, 0, 0], True))
    # f = 0.1 (t = 0.24 mm): a grid 8 times smaller than at f = 0.05 (10.6 s -> 2.7 s), the cavity still 3.5 t across.
    report = layers.layer_bone_checked(v, f, 0.1, 2.0, 1.0, None)[4]
    t = report["thickness_mm"]
    bone = 4 / 3 * np.pi * (1.5**3 - 0.6**3)
    core = 4 / 3 * np.pi * ((1.5 - t) ** 3 - (0.6 + t) ** 3)
    # The icosphere(4) polyhedra lie inside their spheres (volume 0.1 % short); measured core error -0.12 %
    # (2026-12-22); a filled cavity would be 29 % off.
    assert report["core_volume_fraction"] == pytest.approx(core / bone, rel=1e-2)


@pytest.mark.parametrize(
    "pieces, words",
    [
        # Two spheres overlapping (issue 21): the parity of crossings would make the lens between them a void.
        ([(1.0, [0, 0, 0], False), (1.0, [1.2, 0, 0], False)], "overlap"),
        # A sphere inside another, wound the same way: bone inside bone.
        ([(1.5, [0, 0, 0], False), (0.6, [0.2, 0, 0], False)], "bone inside bone"),
    ],
)
def test_pieces_the_parity_voxelizer_would_misread_are_refused(pieces, words):
    v, f = _spheres(*pieces)
    with pytest.raises(ValueError, match=words):
        layers.layer_bone_checked(v, f, 0.1, 2.0, 1.0, None, path="two.stl")


def test_overlapping_spheres_repaired_have_a_core():
    """After repair's union the two overlapping spheres (each 10 t thick) are one solid with a core."""
    from pipeline.mesh import repair

    v, f = _spheres((1.0, [0, 0, 0], False), (1.0, [1.2, 0, 0], False))
    rv, rf, _ = repair.repair(v, f)
    report = layers.layer_bone_checked(rv, rf, 0.1, 2.0, 1.0, None)[4]
    t = report["thickness_mm"]
    # The core holds each sphere's own core, radius 1 - t (before the fix: no core at all).
    assert (
        report["core_volume_fraction"] * massprops.mass_properties(rv, rf)["volume_mm3"] > 4 / 3 * np.pi * (1 - t) ** 3
    )
