"""CT-like specimen: exact parity voxelizer, manifold marching cubes (pipeline.mesh.voxels), holes, fragments, build."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pipeline.mesh import ct_like, massprops, topology, voxels, winding
from pipeline.stages import sample_ct
from pipeline.core.errors import UserError
from pipeline.mesh.stl import load_mesh, write_stl

from conftest import SAMPLE, box, icosphere, random_rotation


def area(vertices, faces):
    tri = vertices[faces]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()


def volume(vertices, faces):
    return massprops.volume_integrals(vertices, faces, vertices.mean(axis=0))[0]


def centres(occupancy, origin, h):
    return origin + np.argwhere(np.ones(occupancy.shape, dtype=bool)) * h


def octahedron():
    """|x| + |y| + |z| <= 1, outward winding."""
    vertices = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
    faces = []
    for x in (0, 1):
        for y in (2, 3):
            for z in (4, 5):
                normal = np.cross(vertices[y] - vertices[x], vertices[z] - vertices[x])
                faces.append([x, y, z] if normal @ vertices[[x, y, z]].sum(axis=0) > 0 else [x, z, y])
    return vertices, np.array(faces, dtype=np.int64)


def closed_manifold(vertices, faces):
    """(boundary edges, non-manifold edges, misoriented edges, pinched vertices)."""
    n = len(vertices)
    table = topology.EdgeTable(faces, n)
    return (
        int((table.uses == 1).sum()),
        len(topology.nonmanifold_edges(faces, n, table)),
        topology.misoriented_edges(faces, n, table),
        int((topology.vertex_fans(faces, n) > 1).sum()),
    )


# --- voxelize -------------------------------------------------------------------------


def test_every_voxel_matches_the_winding_number():
    # The parity test is exact: each centre is inside iff the (independent)
    # generalized winding number says so.
    vertices, faces = icosphere(3, radius=1.0)
    vertices = vertices + np.array([0.013, -0.021, 0.007])
    occupancy, origin = voxels.voxelize(vertices, faces, 0.1)
    inside = winding.winding_numbers(vertices, faces, centres(occupancy, origin, 0.1)) > 0.5
    assert occupancy.sum() > 3000
    assert np.array_equal(occupancy.ravel(), inside)
    # Two empty layers on every side.
    for axis in range(3):
        assert not np.moveaxis(occupancy, axis, 0)[:2].any() and not np.moveaxis(occupancy, axis, 0)[-2:].any()


def test_aligned_box_count_is_the_lattice_count():
    # An axis-aligned box holds exactly the centres in its three intervals.
    extents, center = np.array([0.93, 0.61, 0.37]), np.array([0.31, -0.12, 0.05])
    h = 0.05
    occupancy, origin = voxels.voxelize(*box(extents, center), h)
    low, high = center - extents / 2, center + extents / 2
    per_axis = [
        int(
            (
                (origin[k] + h * np.arange(occupancy.shape[k]) > low[k])
                & (origin[k] + h * np.arange(occupancy.shape[k]) < high[k])
            ).sum()
        )
        for k in range(3)
    ]
    assert occupancy.sum() == np.prod(per_axis)
    assert np.all(np.abs(np.array(per_axis) * h - extents) < h)


def test_columns_through_vertices_and_edges_count_once(monkeypatch):
    # Without the grid offset and with a power-of-two voxel, columns run
    # exactly through vertices and edges and centres lie on faces. The tie
    # rule must still pair the crossings: the octahedron holds exactly the
    # centres strictly inside (|x| + |y| + |z| < 1; on a slanted face is out).
    monkeypatch.setattr(voxels, "GRID_OFFSET", np.zeros(3))
    vertices, faces = octahedron()
    for h in (0.5, 0.25, 0.125):
        occupancy, origin = voxels.voxelize(vertices, faces, h)
        points = centres(occupancy, origin, h)
        assert np.array_equal(occupancy.ravel(), np.abs(points).sum(axis=1) < 1 - 1e-9)
    # Box [0, 1] x [0, 0.75] x [0, 0.5] at h = 1/8: columns on the planes x = 0
    # and y = 0 count (moved inwards by the tie rule), those on x = 1, y = 0.75
    # do not; centres on z = 0 and z = 0.5 are on a face: 8 * 6 * 3.
    occupancy, _ = voxels.voxelize(*box((1.0, 0.75, 0.5), center=(0.5, 0.375, 0.25)), 0.125)
    assert occupancy.sum() == 8 * 6 * 3


@pytest.mark.parametrize("shape", ["rotated box", "sphere"])
def test_voxel_volume_is_unbiased_and_converges(shape):
    # Tolerance: the count error is the sum, over the ~A/h^2 voxels the
    # surface cuts, of (inside fraction - centre inside) h^3: terms in
    # [-1, 1] of zero mean and standard deviation below 0.5, so the error has
    # a standard deviation below 0.5 sqrt(A) h^2; 2 sqrt(A) h^2 is 4 of them.
    # It shrinks like h^2: no surface-layer bias, which would be O(A h).
    rng = np.random.default_rng(17)
    for h in (0.1, 0.05, 0.025):
        errors = []
        for _ in range(4):
            if shape == "sphere":
                vertices, faces = icosphere(4, radius=1.0)
                vertices = vertices + rng.random(3) * h
            else:
                vertices, faces = box((0.93, 0.61, 0.37), center=rng.random(3), rotation=random_rotation(rng))
            exact = volume(vertices, faces)
            occupancy, _ = voxels.voxelize(vertices, faces, h)
            errors.append(occupancy.sum() * h**3 - exact)
        assert np.abs(errors).max() < 2 * np.sqrt(area(vertices, faces)) * h**2


def test_open_mesh_is_refused():
    vertices, faces = icosphere(2)
    cap = vertices[faces].mean(axis=1)[:, 2] > 0.8
    with pytest.raises(ValueError, match="odd number"):
        voxels.voxelize(vertices, faces[~cap], 0.1)


# --- marching cubes -------------------------------------------------------------------


def test_sphere_surface_is_a_closed_outward_manifold():
    vertices, faces = icosphere(4, radius=1.0)
    exact = volume(vertices, faces)
    h = 0.05
    occupancy, origin = voxels.voxelize(vertices, faces, h)
    surface_vertices, surface_faces = voxels.surface_from_voxels(occupancy, origin, h)
    assert closed_manifold(surface_vertices, surface_faces) == (0, 0, 0, 0)
    n_components, _ = topology.face_components(surface_faces, len(surface_vertices))
    assert n_components == 1
    assert topology.euler_characteristic(surface_faces, len(surface_vertices)) == 2
    # Vertices on lattice-edge midpoints: stair steps, no smoothing.
    half_steps = (surface_vertices - origin) / (h / 2)
    assert np.allclose(half_steps, np.round(half_steps), atol=1e-6)
    # Outward (positive volume). Marching cubes cuts the voxel corners, about
    # (h / R)^2 of the volume on a sphere of radius R, on top of the count error.
    surface_volume = volume(surface_vertices, surface_faces)
    assert surface_volume > 0
    assert abs(surface_volume - exact) / exact < 2 * h**2 + 2 * np.sqrt(4 * np.pi) * h**2 / exact


def test_diagonal_contacts_are_resolved_into_a_manifold():
    # Random voxel noise is the worst case: marching cubes on it has
    # non-manifold edges (voxels touching only along an edge or a corner);
    # after make_well_composed the surface is a closed 2-manifold.
    from skimage import measure

    rng = np.random.default_rng(3)
    noise = np.pad(rng.random((16, 16, 16)) < 0.4, 2)
    raw_vertices, raw_faces, _, _ = measure.marching_cubes(noise.astype(np.float32), 0.5, allow_degenerate=False)
    assert closed_manifold(raw_vertices, raw_faces)[1] > 0
    mask, added = voxels.make_well_composed(noise)
    assert added > 0 and (mask >= noise).all()
    assert voxels.make_well_composed(mask)[1] == 0
    vertices, faces = voxels.surface_from_voxels(noise, np.zeros(3), 1.0)
    assert closed_manifold(vertices, faces) == (0, 0, 0, 0)
    assert volume(vertices, faces) > 0


def test_vertex_fans_see_a_pinch():
    # Two tetrahedra sharing one vertex: every edge is fine, the vertex is not.
    from conftest import unit_tetrahedron

    vertices, faces = unit_tetrahedron()
    both = np.concatenate([vertices, -vertices[1:]])
    faces = np.concatenate([faces, np.where(faces == 0, 0, faces + 3)[:, ::-1]])
    fans = topology.vertex_fans(faces, len(both))
    assert fans[0] == 2 and (fans[1:] == 1).all()
    assert closed_manifold(both, faces) == (0, 0, 0, 1)


# --- holes and fragments on a real malleus ----------------------------------------------


@pytest.fixture(scope="module")
def coarse_malleus():
    """The OpenEar malleus voxelized at 0.05 mm and surfaced."""
    vertices, faces, _ = load_mesh(SAMPLE / "malleus.stl")
    occupancy, origin = voxels.voxelize(vertices, faces, 0.05)
    surface_vertices, surface_faces = voxels.surface_from_voxels(occupancy, origin, 0.05)
    return vertices, faces, occupancy, origin, surface_vertices, surface_faces


def test_holes_are_separate_disks_on_the_handle(coarse_malleus):
    source_vertices, source_faces, occupancy, origin, vertices, faces = coarse_malleus
    round_range, ragged_range = (0.1, 0.3), (0.3, 0.5)
    holed_vertices, holed_faces, holes = ct_like.punch_holes(
        vertices,
        faces,
        np.random.default_rng(5),
        n_round=7,
        round_diameter_mm=round_range,
        ragged_diameter_mm=ragged_range,
    )
    n = len(holed_vertices)
    assert [hole["kind"] for hole in holes] == ["ragged"] + ["round"] * 7
    # Exactly one simple boundary loop per hole, the bone still one piece.
    loops = topology.boundary_loops(holed_faces, n)
    assert len(loops) == len(holes)
    assert sorted(len(loop) for loop in loops) == sorted(hole["boundary_loop_length"] for hole in holes)
    assert closed_manifold(holed_vertices, holed_faces)[1:] == (0, 0, 0)
    assert topology.face_components(holed_faces, n)[0] == 1
    assert len(faces) - len(holed_faces) == sum(hole["faces_removed"] for hole in holes)
    # Each loop surrounds its own centre; loops stay several edges apart.
    centers = np.array([hole["center_mm"] for hole in holes])
    loop_owner = [int(np.argmin(np.linalg.norm(centers - holed_vertices[loop].mean(axis=0), axis=1))) for loop in loops]
    assert sorted(loop_owner) == list(range(len(holes)))
    for a in range(len(loops)):
        for b in range(a):
            gap = cKDTree(holed_vertices[loops[a]]).query(holed_vertices[loops[b]])[0].min()
            assert gap > 3 * 0.05 / np.sqrt(2)
    # Sizes: asked diameters in range; the removed area (projected on the
    # plane of the hole) is that of the asked disk to within a voxel.
    for hole in holes:
        low, high = ragged_range if hole["kind"] == "ragged" else round_range
        assert low <= hole["diameter_mm"] <= high
        assert abs(hole["measured_diameter_mm"] - hole["diameter_mm"]) < 0.05
    ragged = holes[0]
    assert ragged["radius_range_mm"][1] - ragged["radius_range_mm"][0] > 0.2 * ragged["diameter_mm"]
    # On the thin end: along the source's principal axis, every centre lies
    # in the end third holding less bone (the manubrium, not the head).
    inside = origin + np.argwhere(occupancy) * 0.05
    mean = inside.mean(axis=0)
    axis = np.linalg.eigh(np.cov((inside - mean).T))[1][:, -1]
    along = (inside - mean) @ axis
    low, high = along.min(), along.max()
    third = (high - low) / 3
    first_third, last_third = (along < low + third).sum(), (along > high - third).sum()
    thin_end = (centers - mean) @ axis
    if first_third < last_third:
        assert (thin_end < low + third).all()
    else:
        assert (thin_end > high - third).all()


def test_holes_are_reproducible(coarse_malleus):
    *_, vertices, faces = coarse_malleus
    first = ct_like.punch_holes(vertices, faces, np.random.default_rng(8), n_round=3)
    second = ct_like.punch_holes(vertices, faces, np.random.default_rng(8), n_round=3)
    assert np.array_equal(first[1], second[1]) and first[2] == second[2]


def test_fragments_are_closed_islands_off_the_bone(coarse_malleus):
    *_, origin, vertices, faces = coarse_malleus
    out_vertices, out_faces, fragments = ct_like.add_fragments(
        vertices, faces, np.random.default_rng(9), 0.05, n=4, origin_mm=origin
    )
    assert len(fragments) == 4
    n = len(out_vertices)
    n_components, labels = topology.face_components(out_faces, n)
    assert n_components == 5
    assert np.array_equal(out_faces[: len(faces)], faces)
    assert closed_manifold(out_vertices, out_faces) == (0, 0, 0, 0)
    bone = cKDTree(vertices)
    for label, record in zip(range(1, 5), fragments):
        piece = out_faces[labels == label]
        piece_vertices = out_vertices[np.unique(piece)]
        # Not touching: at least 0.1 mm from every bone vertex, less at most an
        # edge (0.05 mm) between a vertex and the surface.
        gap = bone.query(piece_vertices)[0].min()
        assert 0.1 <= gap <= 0.3 and gap == pytest.approx(record["gap_mm"])
        assert abs(winding.winding_numbers(vertices, faces, piece_vertices)).max() < 0.1
        assert len(piece) == record["faces"]
        assert volume(out_vertices, piece) == pytest.approx(record["volume_mm3"])
        assert 0 < record["volume_mm3"] <= record["voxels"] * 0.05**3
        # On the bone's voxel lattice (half-step vertices).
        steps = (piece_vertices - origin) / 0.025
        assert np.allclose(steps, np.round(steps), atol=1e-6)


# --- the specimen -------------------------------------------------------------------------


def test_build_is_byte_identical_and_atomic(tmp_path, monkeypatch):
    first, second = tmp_path / "first", tmp_path / "second"
    report = sample_ct.run(SAMPLE, first, voxel_mm=0.08, seed=11)
    sample_ct.build_specimen(SAMPLE, second, voxel_mm=0.08, seed=11)
    names = sorted(p.name for p in first.iterdir())
    assert names == ["incus.stl", "malleus.stl", "sample_ct.json", "stapes.stl"]
    for name in names:
        assert (first / name).read_bytes() == (second / name).read_bytes(), name
    assert report["bones"]["malleus"]["holes"] and not report["bones"]["incus"]["holes"]
    for bone, record in report["bones"].items():
        vertices, faces, fmt = load_mesh(first / f"{bone}.stl")
        assert fmt == "binary" and len(faces) == record["faces"]
        assert len(record["fragments"]) == 4
        assert abs(record["voxel_volume_mm3"] / record["source_volume_mm3"] - 1) < 0.02
        loops = topology.boundary_loops(faces, len(vertices))
        assert len(loops) == len(record["holes"])
    # Another seed, other damage.
    sample_ct.build_specimen(SAMPLE, second, voxel_mm=0.08, seed=12)
    assert (first / "malleus.stl").read_bytes() != (second / "malleus.stl").read_bytes()
    # An interrupted build leaves the previous folder as it was, and no other.
    before = {p.name: p.read_bytes() for p in first.iterdir()}

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sample_ct, "add_fragments", interrupted)
    with pytest.raises(KeyboardInterrupt):
        sample_ct.build_specimen(SAMPLE, first, voxel_mm=0.08, seed=13)
    assert {p.name: p.read_bytes() for p in first.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["first", "second"]


@pytest.mark.parametrize("voxel_mm", [0, -0.02, float("nan"), "fine"])
def test_voxel_size_must_be_positive(tmp_path, voxel_mm):
    with pytest.raises(UserError, match="voxel size must be a positive number"):
        sample_ct.build_specimen(SAMPLE, tmp_path / "out", voxel_mm=voxel_mm)
    assert not (tmp_path / "out").exists()


def test_missing_source_folder(tmp_path):
    with pytest.raises(UserError, match="no such specimen folder"):
        sample_ct.build_specimen(tmp_path / "nowhere", tmp_path / "out", voxel_mm=0.1)


def test_open_bone_mesh_is_a_user_error(tmp_path):
    source = tmp_path / "open"
    source.mkdir()
    (source / "specimen.toml").write_text('mesh_units = "mm"\n')
    vertices, faces = icosphere(3, radius=2.0)
    write_stl(source / "incus.stl", vertices, faces[:-2])
    with pytest.raises(UserError, match="not closed") as error:
        sample_ct.build_specimen(source, tmp_path / "out", voxel_mm=0.1)
    assert "incus.stl" in str(error.value)
    assert not (tmp_path / "out").exists()


def test_generated_specimen_folder_is_described():
    import tomllib

    folder = SAMPLE.parent / "openear-alpha-ct"
    settings = tomllib.loads((folder / "specimen.toml").read_text())
    assert settings["bones"] == {bone: f"generated/{bone}.stl" for bone in ("malleus", "incus", "stapes")}
    readme = (folder / "README.md").read_text()
    assert "CC BY 4.0" in readme and "10.1038/sdata.2018.297" in readme and "sample-ct" in readme


@pytest.mark.parametrize("voxel_mm, message", [(0.001, "choose a larger voxel"), (0.5, "choose a smaller voxel")])
def test_voxel_size_must_suit_the_bones(tmp_path, voxel_mm, message):
    # Too fine: the grid would not fit in memory; too coarse: no room for the holes.
    with pytest.raises(UserError, match=message):
        sample_ct.build_specimen(SAMPLE, tmp_path / "out", voxel_mm=voxel_mm)
    assert not (tmp_path / "out").exists()
