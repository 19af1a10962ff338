"""Benchmark: the footplate search of the model frame, coarse to fine against the full direction grid.

What is measured
----------------
:func:`pipeline.anatomy.frame.stapes_frame` finds the footplate as the largest flat
end face over the 4,000 directions of a Fibonacci grid, then refines it by
plane fits. The search now scores 400 coarse directions and only the fine
directions near the good coarse ones (``pipeline.anatomy.frame._largest_end_face``);
the old way scores all 4,000 (:func:`full_search`, kept here as the peer).
On each stapes below, in ``--poses`` poses (the first as given, the others
random rotations plus a shift, every second one mirrored with its faces
turned), both are run and compared:

* the start direction (the fine grid's best direction) and the final frame
  (origin, rotation) must be the same, bit for bit;
* time of the search alone and of the whole :func:`stapes_frame`, best of
  ``--repeats``.

Stapes: the OpenEar stapes of ``raw_ct/openear-alpha`` (2,000 faces, CC BY
4.0); the CT-like copy of it that stage 05 sees (``pipeline.stages.sample_ct`` at
0.02 mm, seed 20261213, decimated to 50,000 faces and repaired, in memory);
the synthetic stapes of ``tests/test_inertia.py`` (a 3 x 0.3 x 1.4 mm plate
with a post), smooth and, tilted, voxelized at 0.02 mm. A report, not a test: exits 1
only when a frame differs.
"""

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from shared import best_of

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pipeline.anatomy import frame  # noqa: E402

SEED = 20261213


def full_search(vertices, normals, areas, centroids, depth_mm):
    """The old search: every direction of the fine grid scored."""
    directions = frame.fibonacci_directions()
    return directions[np.argmax(frame.end_face_scores(vertices, normals, areas, centroids, depth_mm, directions))]


def synthetic_stapes():
    """The footplate box with a head post of tests/test_inertia.py, in its own frame."""
    import trimesh

    plate = trimesh.creation.box(extents=[3.0, 0.3, 1.4]).apply_translation([0, -0.15, 0])
    post = trimesh.creation.cylinder(radius=0.25, height=2.5, sections=32)
    post.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    post.apply_translation([0, -0.3 - 1.25 + 0.01, 0])
    union = trimesh.boolean.union([plate, post], engine="manifold")
    return np.asarray(union.vertices, dtype=float), np.asarray(union.faces, dtype=np.int64)


def stapes_meshes():
    from pipeline.stages import sample_ct
    from pipeline.mesh import decimation, repair
    from pipeline.mesh import voxels
    from pipeline.mesh.stl import load_mesh

    meshes = {"OpenEar stapes": load_mesh(REPO / "raw_ct" / "openear-alpha" / "stapes.stl")[:2]}
    with tempfile.TemporaryDirectory() as tmp:
        sample_ct.run(REPO / "raw_ct" / "openear-alpha", Path(tmp) / "ct", voxel_mm=0.02, seed=SEED)
        vertices, faces, _ = load_mesh(Path(tmp) / "ct" / "stapes.stl")
    vertices, faces, _ = decimation.decimate(vertices, faces, 50_000)
    vertices, faces, _ = repair.repair(vertices, faces)
    meshes["CT-like stapes, 50k"] = (vertices, faces)
    smooth = synthetic_stapes()
    meshes["synthetic stapes"] = smooth
    tilted = smooth[0] @ random_rotation(np.random.default_rng(8)).T  # not aligned with the voxels
    occupancy, origin = voxels.voxelize(tilted, smooth[1], 0.02)
    meshes["synthetic, voxelized"] = voxels.surface_from_voxels(occupancy, origin, 0.02)
    return meshes


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--poses", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    rng = np.random.default_rng(11)
    new_search = frame._largest_end_face
    differing = 0
    print(f"{'stapes':24} {'pose':>4} {'faces':>7} {'full s':>8} {'coarse s':>8} {'ratio':>6} "
          f"{'frame full s':>12} {'frame new s':>11}  same start / frame")
    for name, (vertices0, faces0) in stapes_meshes().items():
        for pose in range(args.poses):
            if pose == 0:
                vertices, faces = vertices0, faces0
            else:
                mirror = np.diag([-1.0, 1.0, 1.0]) if pose % 2 else np.eye(3)
                vertices = vertices0 @ (random_rotation(rng) @ mirror).T + rng.normal(size=3)
                faces = faces0[:, ::-1].copy() if pose % 2 else faces0
            normals = frame.smoothed_normals(vertices, faces)
            _, areas, centroids = frame.face_normals_areas(vertices, faces)
            depth = frame.plate_depth_mm(vertices)
            arguments = (vertices, normals, areas, centroids, depth)
            t_full, d_full = best_of(lambda: full_search(*arguments), args.repeats)
            t_new, d_new = best_of(lambda: new_search(*arguments), args.repeats)
            frame._largest_end_face = full_search
            try:
                f_full, old = best_of(lambda: frame.stapes_frame(vertices, faces), 1)
            finally:
                frame._largest_end_face = new_search
            f_new, new = best_of(lambda: frame.stapes_frame(vertices, faces), 1)
            same_start = np.array_equal(d_full, d_new)
            same_frame = np.array_equal(old[0], new[0]) and np.array_equal(old[1], new[1])
            differing += not same_frame
            print(f"{name:24} {pose:4d} {len(faces):7,} {t_full:8.3f} {t_new:8.3f} {t_full / t_new:6.1f} "
                  f"{f_full:12.3f} {f_new:11.3f}  {same_start} / {same_frame}")
    print(f"\nframes differing from the full search: {differing}")
    return 1 if differing else 0


if __name__ == "__main__":
    sys.exit(main())
