"""Hole filling (Liepa 2003): patches close the surface and put back what the holes took.

Physical truths against intact meshes: holes are punched into closed meshes
(sphere, torus, the real malleus), filled, and the result must be a closed,
consistently wound 2-manifold of the same topology whose volume and
principal moments match the intact mesh, with patches that follow the
surface's curvature rather than spanning flat membranes.
"""

import numpy as np
import pytest
from scipy import sparse, spatial
from scipy.sparse import csgraph
from scipy.sparse import linalg as sparse_linalg

from pipeline.mesh import holefill, manifold, massprops, topology
from pipeline.core.errors import UserError, blame
from pipeline.mesh.stl import face_normals, load_mesh

from conftest import SAMPLE, icosphere, random_rotation, torus


# --- helpers -------------------------------------------------------------------------


def punch_holes(vertices, faces, centres, radii):
    """Delete around each centre the edge-connected faces whose centroid is within its radius.

    The deleted patch is the connected piece around the face nearest the
    centre (a ball cutting a thin part twice makes one hole, not two). Then
    faces at pinch vertices (two holes meeting at a corner, or one hole
    touching itself) are deleted too, until every boundary vertex has one
    outgoing boundary edge, so that every hole is a simple loop.

    Returns
    -------
    (k, 3) int64
        The faces kept (the vertices are unchanged).
    """
    n = len(vertices)
    centroids = vertices[faces].mean(axis=1)
    adjacency = face_adjacency(faces, n)
    delete = np.zeros(len(faces), dtype=bool)
    for centre, radius in zip(np.atleast_2d(centres), np.broadcast_to(radii, len(np.atleast_2d(centres)))):
        distance = np.linalg.norm(centroids - centre, axis=1)
        near = distance < radius
        near[np.argmin(distance)] = True
        inside = np.flatnonzero(near)
        _, labels = csgraph.connected_components(adjacency[inside][:, inside], directed=False)
        seed = np.searchsorted(inside, np.argmin(distance))
        delete[inside[labels == labels[seed]]] = True
    while True:
        kept = faces[~delete]
        outgoing = np.bincount(topology.boundary_half_edges(kept, n)[:, 0], minlength=n)
        pinched = outgoing > 1
        if not pinched.any():
            return kept
        delete |= pinched[faces].any(axis=1)


def face_adjacency(faces, n_vertices):
    """Sparse (n, n) adjacency of faces sharing an edge."""
    table = topology.EdgeTable(faces, n_vertices)
    order = np.argsort(table.codes, kind="stable")
    same = table.codes[order][1:] == table.codes[order][:-1]
    first, second = order[:-1][same] // 3, order[1:][same] // 3
    return sparse.coo_matrix((np.ones(len(first)), (first, second)), shape=(len(faces),) * 2).tocsr()


def assert_closed_and_wound(vertices, faces):
    """Every edge used once in each direction (EdgeTable), and manifold3d agrees."""
    n = len(vertices)
    table = topology.EdgeTable(faces, n)
    assert (table.uses == 2).all(), "open or non-manifold edges"
    assert not table.unbalanced.any(), "inconsistent winding"
    assert topology.misoriented_edges(faces, n, table) == 0
    assert manifold.status(vertices, faces) == manifold.ACCEPTED


def assert_mass_properties_match(intact, vertices, faces, volume_rtol=5e-3, moment_rtol=1e-2):
    after = massprops.mass_properties(vertices, faces)
    assert after["volume_mm3"] == pytest.approx(intact["volume_mm3"], rel=volume_rtol)
    np.testing.assert_allclose(after["principal_moments_mg_mm2"], intact["principal_moments_mg_mm2"], rtol=moment_rtol)
    return after


def unit_directions(*vectors):
    vectors = np.asarray(vectors, dtype=float)
    return vectors / np.linalg.norm(vectors, axis=1, keepdims=True)


def loop_faces_are_a_disk(patch, loop):
    """The patch uses each loop edge once against the loop, and each chord once each way."""
    n = int(max(patch.max(), max(loop))) + 1
    table = topology.EdgeTable(patch, n)
    boundary = table.half_edges[table.uses == 1]
    expected = np.stack([np.roll(loop, -1), loop], axis=1)  # loop[i + 1] -> loop[i]
    assert {tuple(e) for e in boundary.tolist()} == {tuple(e) for e in expected.tolist()}
    assert (table.uses <= 2).all() and not table.unbalanced[table.uses == 2].any()
    assert topology.euler_characteristic(patch, n) == 1


def worst_dihedral(points, patch):
    """Largest angle (rad) between the normals of patch faces sharing an edge."""
    normals = face_normals(points, patch)
    table = topology.EdgeTable(patch, len(points))
    order = np.argsort(table.codes, kind="stable")
    same = table.codes[order][1:] == table.codes[order][:-1]
    a, b = normals[order[:-1][same] // 3], normals[order[1:][same] // 3]
    return float(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1, 1)).max())


def fan(loop, apex_position=0):
    """Fan triangulation of a loop from one of its vertices, wound against the loop."""
    loop = np.roll(np.asarray(loop), -apex_position)
    return np.stack([loop[2:], loop[1:-1], np.full(len(loop) - 2, loop[0])], axis=1)


# --- triangulate_loop ----------------------------------------------------------------


def test_planar_convex_polygon_area_is_exact_and_wound_against_the_loop():
    k = 40
    rng = np.random.default_rng(5)
    angles = np.sort(rng.uniform(0, 2 * np.pi, k))  # irregular, convex: on a circle
    points = np.stack([np.cos(angles) + 3.0, np.sin(angles) - 1.0, np.full(k, 0.25)], axis=1)
    loop = np.arange(k)
    patch = holefill.triangulate_loop(points, loop)
    assert patch.shape == (k - 2, 3)
    loop_faces_are_a_disk(patch, loop)
    x, y = points[:, 0], points[:, 1]
    shoelace = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert holefill.face_areas(points, patch).sum() == pytest.approx(shoelace, rel=1e-12)
    # A counter-clockwise loop is the boundary of a mesh facing -z, so the
    # patch faces -z too: no fold anywhere.
    np.testing.assert_allclose(face_normals(points, patch), np.tile([0.0, 0.0, -1.0], (k - 2, 1)), atol=1e-9)


def test_rotated_polygon_and_the_area_weight():
    rng = np.random.default_rng(8)
    rotation = random_rotation(rng)
    k = 12
    t = 2 * np.pi * np.arange(k) / k
    points = np.stack([2.0 * np.cos(t), np.sin(t), np.zeros(k)], axis=1) @ rotation.T + [5.0, -2.0, 1.0]
    area = k / 2 * 2.0 * 1.0 * np.sin(2 * np.pi / k)  # the affine image of a regular k-gon
    for weight in ("dihedral", "area"):
        patch = holefill.triangulate_loop(points, np.arange(k), weight=weight)
        loop_faces_are_a_disk(patch, np.arange(k))
        assert holefill.face_areas(points, patch).sum() == pytest.approx(area, rel=1e-12)


def test_saddle_loop_is_triangulated_without_folds():
    # A loop on the saddle z = 0.6 (x^2 - y^2) over the unit circle.
    k = 32
    t = 2 * np.pi * np.arange(k) / k
    points = np.stack([np.cos(t), np.sin(t), 0.6 * np.cos(2 * t)], axis=1)
    loop = np.arange(k)
    patch = holefill.triangulate_loop(points, loop)
    assert patch.shape == (k - 2, 3)
    loop_faces_are_a_disk(patch, loop)
    # The patch bends with the saddle: no fold, better than a typical fan.
    # (Liepa's recurrence compares each triangle with the best
    # sub-triangulations only, so it need not beat the best of all fans.)
    ours = worst_dihedral(points, patch)
    fans = [worst_dihedral(points, fan(loop, apex)) for apex in range(k)]
    assert ours < np.radians(30)
    assert ours <= np.median(fans)
    # The loop runs counter-clockwise seen from +z: the patch faces -z.
    assert (face_normals(points, patch)[:, 2] < 0).all()


def test_mesh_faces_along_the_loop_steer_the_triangulation():
    # A quad with one corner raised: alone, the diagonal (1, 3) folds less.
    # When the mesh faces around the loop slope like the two halves of the
    # other diagonal, only more steeply, the folds against them decide for (0, 2).
    points = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0.3], [0, 1, 0]])
    loop = np.arange(4)

    def diagonal(patch):
        edges = {tuple(sorted(e)) for e in topology.directed_edges(patch).tolist()}
        return edges - {(0, 1), (1, 2), (2, 3), (0, 3)}

    assert diagonal(holefill.triangulate_loop(points, loop)) == {(1, 3)}
    halves = face_normals(points, np.array([[2, 1, 0], [3, 2, 0]])) * [2.0, 2.0, 1.0]
    halves /= np.linalg.norm(halves, axis=1, keepdims=True)
    edge_normals = halves[[0, 0, 1, 1]]  # edges 0-1, 1-2 on one half; 2-3, 3-0 on the other
    assert diagonal(holefill.triangulate_loop(points, loop, edge_normals=edge_normals)) == {(0, 2)}


def test_existing_mesh_edge_is_never_a_chord():
    # Delete all but one face (c, a, b) of the star of a vertex c: the loop
    # runs a -> ... -> b -> c -> a, and the kept face's edge (a, b) is still
    # inside the mesh, so a patch with the chord (a, b) would make it
    # non-manifold: it is a forbidden chord.
    vertices, faces = icosphere(3)
    centre = 0
    star = np.flatnonzero((faces == centre).any(axis=1))
    a, b = [v for v in faces[star[0]] if v != centre]
    holed = np.delete(faces, star[1:], axis=0)
    (loop,) = topology.boundary_loops(holed, len(vertices))
    chords = holefill.chords_among(holefill.unique_edges(holed, len(vertices)), loop, len(vertices))
    assert (min(a, b), max(a, b)) in {tuple(e) for e in chords.tolist()}

    def edges_of(patch):
        return {tuple(sorted(e)) for e in topology.directed_edges(patch).tolist()}

    for weight in ("area", "dihedral"):
        patch = holefill.triangulate_loop(vertices, loop, forbidden=chords, weight=weight)
        assert (min(a, b), max(a, b)) not in edges_of(patch)
        assert_closed_and_wound(vertices, np.concatenate([holed, patch]))
    filled_v, filled_f, _ = holefill.fill_holes(vertices, holed)
    assert_closed_and_wound(filled_v, filled_f)
    # On a square, forbidding one diagonal leaves the other; both, nothing.
    square = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    assert (1, 3) in edges_of(holefill.triangulate_loop(square, np.arange(4), forbidden=np.array([[2, 0]])))
    with pytest.raises(ValueError, match="existing mesh edge"):
        holefill.triangulate_loop(square, np.arange(4), forbidden=np.array([[0, 2], [1, 3]]))


def test_long_wavy_loop_triangulates_to_a_disk():
    # Speed is the benchmarks' business (benchmarks/bench_repair.py); here only the result.
    k = 300
    t = 2 * np.pi * np.arange(k) / k
    points = np.stack([np.cos(t), np.sin(t), 0.2 * np.cos(3 * t)], axis=1)
    patch = holefill.triangulate_loop(points, np.arange(k))
    loop_faces_are_a_disk(patch, np.arange(k))


def test_degenerate_loops_are_refused():
    collinear = np.stack([np.linspace(0, 1, 5), np.zeros(5), np.zeros(5)], axis=1)
    with pytest.raises(ValueError, match="no area"):
        holefill.triangulate_loop(collinear, np.arange(5))
    # A zero-length loop edge (coincident vertices, as decimated meshes have)
    # forces one zero-area triangle; the rest is triangulated as usual.
    square = np.array([[0.0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    patch = holefill.triangulate_loop(square, np.arange(5))
    assert len(patch) == 3
    assert holefill.face_areas(square, patch).sum() == pytest.approx(1.0, rel=1e-12)


# --- refine and fair --------------------------------------------------------------------


def test_refinement_matches_the_surrounding_edge_length():
    vertices, faces = icosphere(4)
    holed = punch_holes(vertices, faces, unit_directions([0, 0, 1]), 0.5)
    (loop,) = topology.boundary_loops(holed, len(vertices))
    scale = holefill.vertex_scale(vertices, holed)
    patch = holefill.triangulate_loop(vertices, loop)
    refined_v, refined_f, refined_scale = holefill.refine_patch(vertices, patch, scale)
    assert len(refined_v) > len(vertices) + 20 and len(refined_scale) == len(refined_v)
    loop_faces_are_a_disk(refined_f, loop)
    patch_edges = holefill.unique_edges(refined_f, len(refined_v))
    patch_length = np.linalg.norm(refined_v[patch_edges[:, 0]] - refined_v[patch_edges[:, 1]], axis=1).mean()
    assert patch_length == pytest.approx(scale[loop].mean(), rel=0.3)
    # Relaxed: no interior edge is left with its opposite vertex inside the circumsphere.
    np.testing.assert_array_equal(holefill.relax_edges(refined_v, refined_f), refined_f)


def test_fairing_bulges_like_the_sphere_where_a_membrane_stays_flat():
    vertices, faces = icosphere(4)
    holed = punch_holes(vertices, faces, unit_directions([1, 1, 1]), 0.45)
    flat_v, flat_f, _ = holefill.fill_holes(vertices, holed, fair=False)
    free = np.arange(len(vertices), len(flat_v))
    assert len(free) > 20
    faired = holefill.fair_patch(flat_v, flat_f, free)
    membrane = membrane_fair(flat_v, flat_f, free)

    def off_sphere(points):
        return np.abs(np.linalg.norm(points[free], axis=1) - 1.0).mean()

    assert off_sphere(faired) < 1.5e-3
    assert off_sphere(faired) < 0.1 * off_sphere(membrane)
    # The membrane is a minimal surface: about as flat as no fairing at all.
    assert off_sphere(membrane) > 0.5 * off_sphere(flat_v)
    # Fixed vertices stay put.
    np.testing.assert_array_equal(faired[: len(vertices)], flat_v[: len(vertices)])


def membrane_fair(vertices, faces, free):
    """The plain-Laplacian fairing (L x = 0 over the free vertices), for comparison."""
    operator = holefill.laplacian(vertices, faces, "cotangent")
    fixed = np.setdiff1d(np.arange(len(vertices)), free)
    rhs = -(operator[free][:, fixed] @ vertices[fixed])
    out = vertices.copy()
    out[free] = sparse_linalg.spsolve(operator[free][:, free].tocsc(), rhs)
    return out


# --- fill_holes on closed meshes --------------------------------------------------------


def sphere_holes():
    """Four holes in the unit sphere, 0.1 to 0.2 across; the last three discs overlap into one irregular hole."""
    centres = unit_directions([1, 0, 0], [0, 0, 1], [-0.6, 0.8, 0], [0, -1, -0.3], [0.05, -1, -0.2], [-0.05, -1, -0.42])
    radii = np.array([0.05, 0.075, 0.1, 0.07, 0.06, 0.065])
    return centres, radii


def test_sphere_holes_filled_closed_with_intact_mass_properties():
    vertices, faces = icosphere(5)
    intact = massprops.mass_properties(vertices, faces)
    centres, radii = sphere_holes()
    holed = punch_holes(vertices, faces, centres, radii)
    loops = topology.boundary_loops(holed, len(vertices))
    assert len(loops) == 4
    assert manifold.status(vertices, holed) != manifold.ACCEPTED
    filled_v, filled_f, report = holefill.fill_holes(vertices, holed)
    assert_closed_and_wound(filled_v, filled_f)
    assert topology.face_components(filled_f, len(filled_v))[0] == 1
    assert topology.euler_characteristic(filled_f, len(filled_v)) == 2
    # Far inside the 0.5 % / 1 % asked for: the patches follow the sphere.
    assert_mass_properties_match(intact, filled_v, filled_f, volume_rtol=1e-5, moment_rtol=2e-5)

    # The report adds up.
    assert report["holes"] == 4
    assert [entry["loop_vertices"] for entry in report["loops"]] == [len(loop) for loop in loops]
    assert report["faces_added"] == len(filled_f) - len(holed) == sum(e["faces_added"] for e in report["loops"])
    assert report["vertices_added"] == len(filled_v) - len(vertices)
    removed_area = holefill.face_areas(vertices, faces).sum() - holefill.face_areas(vertices, holed).sum()
    assert report["patch_area"] == pytest.approx(removed_area, rel=1.5e-5)  # measured 5.4e-6 (2026-12-14)

    # Faired patch vertices lie on the sphere; the same patches unfaired do not.
    new = np.arange(len(vertices), len(filled_v))
    flat_v, _, _ = holefill.fill_holes(vertices, holed, fair=False)
    faired_error = np.abs(np.linalg.norm(filled_v[new], axis=1) - 1.0).mean()
    flat_error = np.abs(np.linalg.norm(flat_v[new], axis=1) - 1.0).mean()
    assert faired_error < 2e-4
    assert faired_error < 0.1 * flat_error


def test_fill_commutes_with_rigid_motion():
    vertices, faces = icosphere(4)
    holed = punch_holes(vertices, faces, *sphere_holes())
    rotation = random_rotation(np.random.default_rng(11))
    shift = np.array([12.0, -3.0, 40.0])
    v1, f1, _ = holefill.fill_holes(vertices, holed)
    v2, f2, _ = holefill.fill_holes(vertices @ rotation.T + shift, holed)
    a = massprops.mass_properties(v1, f1)
    b = massprops.mass_properties(v2, f2)
    assert b["volume_mm3"] == pytest.approx(a["volume_mm3"], rel=1e-9)
    np.testing.assert_allclose(b["principal_moments_mg_mm2"], a["principal_moments_mg_mm2"], rtol=1e-8)


def test_torus_holes_keep_genus_one_and_mass_properties():
    vertices, faces = torus(1.0, 0.35, 160, 60)
    intact = massprops.mass_properties(vertices, faces)
    # Outer equator, inner (saddle) equator, top, and an irregular pair.
    centres = np.array([[1.35, 0, 0], [0, -0.65, 0], [-1.0, 0, 0.35], [0.55, 0.55, -0.3], [0.64, 0.45, -0.3]])
    radii = np.array([0.12, 0.1, 0.08, 0.08, 0.07])
    holed = punch_holes(vertices, faces, centres, radii)
    assert len(topology.boundary_loops(holed, len(vertices))) == 4
    filled_v, filled_f, report = holefill.fill_holes(vertices, holed)
    assert_closed_and_wound(filled_v, filled_f)
    assert topology.face_components(filled_f, len(filled_v))[0] == 1
    assert topology.euler_characteristic(faces, len(vertices)) == 0
    assert topology.euler_characteristic(filled_f, len(filled_v)) == 0
    assert_mass_properties_match(intact, filled_v, filled_f, volume_rtol=5e-5, moment_rtol=1e-4)
    # On the torus too (saddle region included), fairing brings the patch
    # back onto the surface.
    new = np.arange(len(vertices), len(filled_v))
    flat_v, _, _ = holefill.fill_holes(vertices, holed, fair=False)

    def off_torus(points):
        ring = np.hypot(points[:, 0], points[:, 1]) - 1.0
        return np.abs(np.hypot(ring, points[:, 2]) - 0.35).mean()

    assert off_torus(filled_v[new]) < 0.1 * off_torus(flat_v[new])


def test_real_malleus_with_seven_holes():
    vertices, faces, _ = load_mesh(SAMPLE / "malleus.stl")
    intact = massprops.mass_properties(vertices, faces)
    rng = np.random.default_rng(3)
    centres = vertices[rng.choice(len(vertices), 7, replace=False)]
    holed = punch_holes(vertices, faces, centres, rng.uniform(0.25, 0.5, 7))
    loops = topology.boundary_loops(holed, len(vertices))
    assert 5 <= len(loops) <= 8
    assert len(faces) - len(holed) > 150
    filled_v, filled_f, report = holefill.fill_holes(vertices, holed)
    assert_closed_and_wound(filled_v, filled_f)
    assert topology.face_components(filled_f, len(filled_v))[0] == 1
    assert topology.euler_characteristic(filled_f, len(filled_v)) == 2
    assert_mass_properties_match(intact, filled_v, filled_f)
    assert report["holes"] == len(loops)


def decimated_malleus():
    """The malleus subdivided then decimated to 12k faces: needles and coincident vertex pairs, as CT pipelines make."""
    import fast_simplification
    import trimesh

    vertices, faces, _ = load_mesh(SAMPLE / "malleus.stl")
    vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    vertices, faces = fast_simplification.simplify(
        vertices.astype(np.float32), faces.astype(np.int32), target_reduction=0.25, agg=3
    )
    return topology.remove_unused_vertices(vertices.astype(np.float64), faces.astype(np.int64))


def distance_to_surface(points, vertices, faces, per_side=8):
    """Distance (approximate, to a grid of points on every face) from each point to a mesh."""
    u, w = np.meshgrid(np.arange(per_side + 1), np.arange(per_side + 1), indexing="ij")
    keep = u + w <= per_side
    u, w = u[keep] / per_side, w[keep] / per_side
    a, b, c = (vertices[faces[:, k]][:, None] for k in range(3))
    samples = a * (1 - u - w)[:, None] + b * u[:, None] + c * w[:, None]
    return spatial.cKDTree(samples.reshape(-1, 3)).query(points)[0]


@pytest.mark.parametrize("seed", [0, 2, 4])
def test_decimated_mesh_with_coincident_vertices_on_the_loops(seed):
    # Zero-length loop edges and needles at the rim once made the cotangent
    # fairing throw patch vertices millimetres away from a sub-millimetre hole.
    vertices, faces = decimated_malleus()
    intact = massprops.mass_properties(vertices, faces)
    rng = np.random.default_rng(seed)
    centres = vertices[rng.choice(len(vertices), 8, replace=False)]
    holed = punch_holes(vertices, faces, centres, rng.uniform(0.25, 0.5, 8))
    loops = topology.boundary_loops(holed, len(vertices))
    shortest = min(np.linalg.norm(vertices[loop] - vertices[np.roll(loop, -1)], axis=1).min() for loop in loops)
    assert shortest < 1e-9  # the case in point
    filled_v, filled_f, report = holefill.fill_holes(vertices, holed)
    assert_closed_and_wound(filled_v, filled_f)
    assert_mass_properties_match(intact, filled_v, filled_f)
    new = np.arange(len(vertices), len(filled_v))
    mean_edge = holefill.vertex_scale(vertices, faces).mean()
    assert distance_to_surface(filled_v[new], vertices, faces).max() < 1.5 * mean_edge


def test_closed_mesh_passes_through():
    vertices, faces = icosphere(2)
    out_v, out_f, report = holefill.fill_holes(vertices, faces)
    np.testing.assert_array_equal(out_v, vertices)
    np.testing.assert_array_equal(out_f, faces)
    assert report == {"holes": 0, "faces_added": 0, "vertices_added": 0, "patch_area": 0.0, "loops": []}


def test_bare_triangulation_closes_too():
    vertices, faces = icosphere(3)
    holed = punch_holes(vertices, faces, unit_directions([0, 1, 0], [0, -1, 0]), 0.3)
    out_v, out_f, report = holefill.fill_holes(vertices, holed, refine=False, fair=False)
    assert len(out_v) == len(vertices) and report["vertices_added"] == 0
    assert_closed_and_wound(out_v, out_f)


# --- errors -------------------------------------------------------------------------------


def test_two_vertex_loop_is_a_one_line_user_error():
    vertices, faces = icosphere(2)
    with pytest.raises(UserError) as caught, blame("bone.stl"):  # as the repair stage names the file
        holefill.fill_holes(vertices, faces, loops=[np.array([0, 1])])
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith("bone.stl: hole 0 (2 boundary vertices at (")
    x, y, z = vertices[0]
    assert f"{x:.6g}, {y:.6g}, {z:.6g}" in message
    with pytest.raises(ValueError, match=r"^hole 0 \(2 boundary vertices"):
        holefill.fill_holes(vertices, faces, loops=[[0, 1]])


def test_self_touching_long_and_reversed_loops_are_user_errors():
    vertices, faces = icosphere(3)
    holed = punch_holes(vertices, faces, unit_directions([0, 0, 1]), 0.4)
    (loop,) = topology.boundary_loops(holed, len(vertices))
    with pytest.raises(ValueError, match=r"hole 0 .* touches itself"):
        holefill.fill_holes(vertices, holed, loops=[np.concatenate([loop, loop[:1], loop[3:5]])])
    with pytest.raises(ValueError, match=rf"hole 0 \({len(loop)} boundary vertices.*longer than the limit of 5"):
        holefill.fill_holes(vertices, holed, max_loop_vertices=5)
    with pytest.raises(ValueError, match="not a boundary loop"):
        holefill.fill_holes(vertices, holed, loops=[loop[::-1]])
    flat = vertices.copy()
    flat[loop] = flat[loop[0]]  # every loop vertex at one point
    with pytest.raises(ValueError, match=r"hole 0 .*no area"):
        holefill.fill_holes(flat, holed)
