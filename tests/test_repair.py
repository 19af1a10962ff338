"""Stage 03 repair: holes, fragments, duplicates, non-manifold edges, winding -> a verified manifold."""

import numpy as np
import pytest
import trimesh

from pipeline.mesh import massprops, repair, topology
from pipeline.mesh.stl import load_mesh, merge_vertices, write_stl

from conftest import SAMPLE, icosphere, punch, random_rotation, torus


def assert_closed_manifold(vertices, faces):
    import manifold3d

    n = len(vertices)
    table = topology.EdgeTable(faces, n)
    assert (table.uses == 2).all() and not table.unbalanced.any()
    solid = manifold3d.Manifold(
        manifold3d.Mesh64(
            vert_properties=np.ascontiguousarray(vertices, dtype=np.float64),
            tri_verts=np.ascontiguousarray(faces, dtype=np.uint64),
        )
    )
    assert solid.status() == manifold3d.Error.NoError
    return solid


def assert_close_to(reference, vertices, faces, volume_rtol=5e-3, moment_rtol=1e-2):
    after = massprops.mass_properties(vertices, faces)
    assert after["volume_mm3"] == pytest.approx(reference["volume_mm3"], rel=volume_rtol)
    np.testing.assert_allclose(
        after["principal_moments_mg_mm2"], reference["principal_moments_mg_mm2"], rtol=moment_rtol
    )


def cube_at(low, size=0.05):
    mesh = trimesh.creation.box(bounds=[low, np.add(low, size)])
    return np.asarray(mesh.triangles)


def with_fragments(vertices, faces, lows):
    """Append tiny detached cubes (CT noise islands) to a mesh."""
    triangles = np.concatenate([vertices[faces], *[cube_at(low) for low in lows]])
    return merge_vertices(triangles)


def test_sphere_with_holes_fragments_and_duplicates():
    vertices, faces = icosphere(5)
    intact = massprops.mass_properties(vertices, faces)
    holed_v, holed_f = punch(vertices, faces, [[1, 0, 0], [0, 0, 1], [-0.6, 0.8, 0]], 0.12)
    holed_v, holed_f = with_fragments(holed_v, holed_f, [[1.3, 0, 0], [0, -1.4, 0.2]])
    noisy_f = np.concatenate([holed_f, holed_f[:5], [[0, 0, 1]]])  # duplicates and a repeated-vertex face
    v, f, report = repair.repair(holed_v, noisy_f)
    assert_closed_manifold(v, f)
    assert_close_to(intact, v, f)
    assert report["duplicate_faces_removed"] == 5
    assert report["repeated_vertex_faces_removed"] == 1
    assert len(report["fragments_removed"]) == 2
    assert len(report["holes_filled"]) == 3
    assert report["genus"] == 0 and report["components_out"] == 1


def test_torus_keeps_its_tunnel():
    vertices, faces = torus(1.0, 0.35, 160, 60)
    intact = massprops.mass_properties(vertices, faces)
    holed_v, holed_f = punch(vertices, faces, [[1.35, 0, 0], [0, -1.0, 0.35], [-0.65, 0, 0]], 0.1)
    v, f, report = repair.repair(holed_v, holed_f)
    solid = assert_closed_manifold(v, f)
    assert solid.genus() == 1 and report["genus"] == 1
    assert_close_to(intact, v, f)


def test_real_malleus_with_holes_rotated():
    vertices, faces, _ = load_mesh(SAMPLE / "malleus.stl")
    rotation = random_rotation(np.random.default_rng(7))
    vertices = vertices @ rotation.T
    intact = massprops.mass_properties(vertices, faces)
    rng = np.random.default_rng(11)
    centers = vertices[rng.choice(len(vertices), 6, replace=False)]
    holed_v, holed_f = punch(vertices, faces, centers, 0.12)
    assert len(topology.boundary_loops(holed_f, len(holed_v))) >= 4
    v, f, report = repair.repair(holed_v, holed_f)
    assert_closed_manifold(v, f)
    assert_close_to(intact, v, f)


def test_stapes_stays_genus_one():
    vertices, faces, _ = load_mesh(SAMPLE / "stapes.stl")
    v, f, report = repair.repair(vertices, faces)
    assert report["genus"] == 1
    assert report["holes_filled"] == []


def test_inside_out_and_inconsistent_winding_come_out_outward():
    vertices, faces = icosphere(4)
    intact = massprops.mass_properties(vertices, faces)
    holed_v, holed_f = punch(vertices, faces, [[0, 1, 0]], 0.2)
    holed_f = holed_f[:, ::-1].copy()  # inside-out
    holed_f[::7] = holed_f[::7, ::-1]  # and every 7th face flipped back
    v, f, report = repair.repair(holed_v, holed_f)
    assert_closed_manifold(v, f)
    assert massprops.volume_integrals(v, f, np.zeros(3))[0] > 0
    assert report["faces_flipped_for_winding"] > 0
    assert_close_to(intact, v, f)


def test_edge_contact_of_two_cubes_is_unzipped():
    # Two voxels touching along one edge: the edge is used by four faces.
    triangles = np.concatenate([cube_at([0, 0, 0], 1.0), cube_at([1, 1, 0], 1.0)])
    vertices, faces = merge_vertices(triangles)
    assert len(topology.nonmanifold_edges(faces, len(vertices))) == 1
    v, f, report = repair.repair(vertices, faces)
    assert_closed_manifold(v, f)
    assert report["nonmanifold_vertices_split"] == 2
    # The copies moved 1e-3 of the way into their fans (faces of size 1 here): a volume change of that order.
    assert massprops.volume_integrals(v, f, np.zeros(3))[0] == pytest.approx(2.0, rel=1e-3)
    written_v, written_f = repair.as_written(v, f)  # and it stays unzipped in an STL file
    assert len(written_v) == len(v)


def test_duplicate_faces_of_both_windings_cancel():
    faces = np.array([[0, 1, 2], [2, 1, 0], [3, 4, 5], [4, 5, 3], [6, 7, 8]])
    kept, dropped = repair.drop_duplicate_faces(faces)
    assert kept.tolist() == [[3, 4, 5], [6, 7, 8]] and dropped == 3


def test_sliver_is_flipped_away():
    # A square split so that one triangle is a zero-area sliver on the diagonal.
    vertices = np.array([[0, 0, 0], [2, 0, 0], [1, 0, 0], [1, 1, 0], [1, -1, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 2, 4], [2, 1, 4]])
    new_faces, flipped = repair.flip_slivers(vertices, faces)
    assert flipped == 1
    assert not topology.degenerate_faces(vertices, new_faces).any()


@pytest.mark.parametrize("case", ["sheet", "fragments", "wall"])
def test_bad_input_is_one_line_error_nothing_written(cli, tmp_path, case):
    if case == "sheet":  # a hemisphere: an open sheet whose 'hole' is half the surface
        vertices, faces = icosphere(3)
        keep = vertices[faces].mean(axis=1)[:, 2] > 0
        vertices, faces = topology.remove_unused_vertices(vertices, faces[keep])
    elif case == "fragments":
        vertices, faces = merge_vertices(np.concatenate([cube_at([0, 0, 0]), cube_at([1, 0, 0])]))
    else:  # a box with an inner wall on its edges: three faces on each edge of the wall
        vertices, faces = _cube_with_wall()
    source = tmp_path / "bone.stl"
    write_stl(source, vertices, faces)
    result = cli("repair", source, "-o", tmp_path / "out")
    assert result.status == 2, result.err
    assert len(result.err.strip().splitlines()) == 1 and "bone.stl" in result.err
    assert not (tmp_path / "out").exists()


def _cube_with_wall():
    """A 2x1x1 box as two unit cubes sharing the face x = 1, kept as an inner wall."""
    left = trimesh.creation.box(bounds=[[0, 0, 0], [1, 1, 1]])
    right = trimesh.creation.box(bounds=[[1, 0, 0], [2, 1, 1]])
    triangles = np.concatenate([left.triangles, right.triangles])
    vertices, faces = merge_vertices(triangles)
    # Drop one copy of each doubled wall triangle so the wall stays once.
    centroids = vertices[faces].mean(axis=1)
    on_wall = np.isclose(centroids[:, 0], 1.0)
    wall = np.flatnonzero(on_wall)
    keep = np.ones(len(faces), dtype=bool)
    keep[wall[len(wall) // 2 :]] = False
    return vertices, faces[keep]


def test_cli_repairs_a_file(cli, tmp_path):
    vertices, faces = icosphere(4)
    holed_v, holed_f = punch(vertices, faces, [[1, 0, 0]], 0.2)
    source = tmp_path / "ball.stl"
    write_stl(source, holed_v, holed_f)
    result = cli("repair", source, "-o", tmp_path / "out", "--json")
    assert result.status == 0, result.err
    bone = result.json()["bones"]["ball"]
    assert bone["manifold3d_status"] == "NoError" and len(bone["holes_filled"]) == 1
    v, f, _ = load_mesh(tmp_path / "out" / "ball.stl")
    assert_closed_manifold(v, f)


def test_a_closed_mesh_wound_inside_out_is_turned_outward():
    # Consistent but inward: winding repair has nothing to do, so only the component flip can fix it.
    vertices, faces = icosphere(3)
    intact = massprops.mass_properties(vertices, faces)
    v, f, report = repair.repair(vertices, faces[:, ::-1].copy())
    assert report["faces_flipped_for_winding"] == 0 and report["components_turned_outward"] == 1
    assert massprops.volume_integrals(v, f, np.zeros(3))[0] > 0
    # Only the union's and float32's rounding differ from the intact sphere (measured 1.6e-8).
    assert_close_to(intact, v, f, volume_rtol=5e-8, moment_rtol=5e-8)


def test_a_large_hole_is_filled_following_the_curvature_at_the_mesh_resolution():
    """Refinement gives the patch the surrounding edge length; fairing bends it like the sphere.

    A flat patch over this 29-degree cap would miss about 1.1 % of the volume;
    the faired, refined one misses less than 0.1 %, with edges at most 2.5
    times the mesh's median (measured 1.9; Liepa's density factor sqrt 2 and
    the relaxation allow that); an unrefined patch spans the hole with chords
    of up to 13 times it.
    """
    vertices, faces = icosphere(4)
    intact = massprops.mass_properties(vertices, faces)
    holed_v, holed_f = punch(vertices, faces, [[0.0, 0.0, 1.0]], 0.5)
    v, f, report = repair.repair(holed_v, holed_f)
    assert len(report["holes_filled"]) == 1
    after = massprops.mass_properties(v, f)
    assert after["volume_mm3"] == pytest.approx(intact["volume_mm3"], rel=6e-4)  # measured 2.1e-4 (2026-12-14)
    edges = np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2)
    mesh_edges = np.linalg.norm(vertices[faces] - vertices[np.roll(faces, 1, axis=1)], axis=2)
    patch = v[f].mean(axis=1)[:, 2] > 0.9  # the faces over the cap
    assert edges[patch].max() < 2.5 * np.median(mesh_edges)


def _pieces(*pieces):
    """One mesh of icospheres (radius, centre, wound inward?) and each one's exact polyhedron volume."""
    vertices, faces, volumes = [], [], []
    for radius, centre, inward in pieces:
        v, f = icosphere(3, radius)
        faces.append((f[:, ::-1] if inward else f) + sum(len(x) for x in vertices))
        vertices.append(v + centre)
        volumes.append(massprops.volume_integrals(v, f, np.zeros(3))[0])
    return np.vstack(vertices), np.vstack(faces), volumes


# Sphere of 1.5 mm with 0.7 and 0.3 mm inner spheres, as in issue 21 (12.59 -> 14.02 mm^3 when the cavity was filled).
@pytest.mark.parametrize(
    "pieces, expected, cavities, turned, merged",
    [
        # a cavity wound inward, as marching cubes winds it: kept hollow
        ([(1.5, [0, 0, 0], False), (0.7, [0.2, 0, 0], True)], lambda o, c: o - c, 1, 0, 0),
        # a separate piece wound inside out: turned outward and counted
        ([(1.5, [0, 0, 0], False), (0.7, [3.0, 0, 0], True)], lambda o, p: o + p, 0, 1, 0),
        # a piece inside the bone wound outward: bone, merged by the union
        ([(1.5, [0, 0, 0], False), (0.7, [0.2, 0, 0], False)], lambda o, p: o, 0, 0, 1),
        # an island of bone inside a cavity
        (
            [(1.5, [0, 0, 0], False), (0.9, [0, 0, 0], True), (0.3, [0.1, 0, 0], False)],
            lambda o, c, i: o - c + i,
            1,
            0,
            0,
        ),
        # the whole hollow bone wound inside out (a mirrored export): read in its mirror winding, still hollow
        ([(1.5, [0, 0, 0], True), (0.7, [0.2, 0, 0], False)], lambda o, c: o - c, 1, 1, 0),
    ],
)
def test_cavities_are_kept_and_separate_inside_out_pieces_turned_by_the_winding_number(
    pieces, expected, cavities, turned, merged
):
    vertices, faces, volumes = _pieces(*pieces)
    v, f, report = repair.repair(vertices, faces)
    assert_closed_manifold(v, f)
    # STL's float32 corners move the exact polyhedron volume by about 2e-8 (measured 7.5e-9 to 1.5e-8).
    assert massprops.volume_integrals(v, f, np.zeros(3))[0] == pytest.approx(expected(*volumes), rel=1e-7)
    assert len(report["cavities_kept"]) == cavities
    assert report["components_turned_outward"] == turned
    assert report["nested_pieces_merged"] == merged


def test_a_kept_cavity_moves_with_the_bone():
    """Mirrored and moved, the hollow bone repairs to the same volume and the mirrored centre of mass."""
    vertices, faces, volumes = _pieces((1.5, [0, 0, 0], False), (0.7, [0.5, 0.2, 0], True))
    rotation = random_rotation(np.random.default_rng(21))
    mirror = np.diag([-1.0, 1.0, 1.0])
    records = []
    for transform, shift, f in ((np.eye(3), 0.0, faces), (mirror @ rotation, [3.0, -2.0, 1.0], faces[:, ::-1])):
        v, rf, _ = repair.repair(vertices @ transform.T + shift, f)
        records.append((massprops.mass_properties(v, rf), transform, shift))
    (a, _, _), (b, transform, shift) = records
    assert b["volume_mm3"] == pytest.approx(a["volume_mm3"], rel=1e-7)
    assert b["volume_mm3"] == pytest.approx(volumes[0] - volumes[1], rel=1e-7)
    np.testing.assert_allclose(b["center_of_mass_mm"], transform @ a["center_of_mass_mm"] + shift, atol=1e-6)


def _tube(n, length_mm, rings=4):
    """An open tube of radius 1 mm: two rims of ``n`` vertices, no interior to close."""
    angles = 2 * np.pi * np.arange(n) / n
    vertices = np.vstack(
        [np.c_[np.cos(angles), np.sin(angles), np.full(n, z)] for z in np.linspace(0, length_mm, rings)]
    )
    i = np.arange(n)
    j = (i + 1) % n
    faces = np.vstack(
        [
            np.r_[np.c_[r * n + i, r * n + j, (r + 1) * n + j], np.c_[r * n + i, (r + 1) * n + j, (r + 1) * n + i]]
            for r in range(rings - 1)
        ]
    )
    return vertices, faces


def test_an_open_sheet_is_refused_by_its_rims_vector_area_before_any_fill(monkeypatch):
    """A tube 1 mm long: each rim spans at least pi mm^2, half the surface, whatever the patch."""
    from pipeline.mesh import holefill

    def no_fill(*args, **kwargs):
        raise AssertionError("a rim was triangulated")

    monkeypatch.setattr(holefill, "triangulate_loop", no_fill)
    vertices, faces = _tube(300, 1.0)
    with pytest.raises(ValueError, match=r"spans at least 3.14 mm\^2, 50% of the surface"):
        repair.repair(vertices, faces)


def test_holes_past_the_work_budget_are_refused_before_any_fill(monkeypatch):
    """Two rims of 800 vertices: 2 * 800^3 > 1000^3, the cost of the longest loop allowed."""
    from pipeline.mesh import holefill

    monkeypatch.setattr(holefill, "triangulate_loop", lambda *a, **k: (_ for _ in ()).throw(AssertionError("filled")))
    vertices, faces = _tube(800, 6.0)  # long enough that neither rim's vector area is a quarter of the surface
    with pytest.raises(ValueError, match="more work than one hole of 1000"):
        repair.repair(vertices, faces)
