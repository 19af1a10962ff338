"""Benchmark: stage 02 decimate against the bare fast-simplification call.

What is measured
----------------
A stair-stepped marching-cubes surface of a voxelized unit sphere (what a CT
export looks like) of about 1,000,000 faces (voxel ``--voxel-mm``, default
0.0062 mm; the count is printed), or a given ``--mesh FILE.stl``, written once
as binary STL. Wall clock, best of 3 run interleaved (ours, bare, info,
ours, ...), of:

* ours: the whole stage on files, ``pipeline.stages.decimate.run`` (read the STL,
  merge vertices, decimate with aggressiveness 3 and the boundary kept, the
  report with shape measures, write STL, report and manifest);
* bare: ``fast_simplification.simplify(points, triangles, target_count=50000,
  agg=3, preserve_border=True)`` on the same arrays already in memory;
* for information, the library's default (``agg=7``) on the same arrays.

Target: ours / bare <= 1.5. Volume and principal-moment changes of each are
printed. A report, not a test: exits 0 whether or not the target is met.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TARGET_RATIO = 1.5
REPEATS = 3


def voxel_sphere(voxel_mm):
    """A CT-like stair-stepped sphere: a fine icosphere through the pipeline's own voxelizer and marching cubes."""
    import trimesh

    from pipeline.mesh import voxels

    sphere = trimesh.creation.icosphere(subdivisions=6)
    occupancy, origin = voxels.voxelize(np.asarray(sphere.vertices), np.asarray(sphere.faces), voxel_mm)
    return voxels.surface_from_voxels(occupancy, origin, voxel_mm)


def changes(vertices_in, faces_in, vertices_out, faces_out):
    from pipeline.mesh import massprops

    origin = vertices_in.mean(axis=0)
    before = massprops.shape_measures(vertices_in, faces_in, origin)
    after = massprops.shape_measures(vertices_out, faces_out, origin)
    change = massprops.relative_change(before, after)
    return change["volume_mm3"], max(abs(c) for c in change["principal_moments_mm5"])


def main(argv=None):
    import fast_simplification

    from pipeline.stages import decimate
    from pipeline.mesh import decimation
    from pipeline.mesh.stl import load_mesh, write_stl

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mesh", type=Path, help="binary or ASCII STL in mm instead of the voxel sphere")
    parser.add_argument("--voxel-mm", type=float, default=0.0062)
    parser.add_argument("--target-faces", type=int, default=50_000)
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.mesh:
            vertices, faces, _ = load_mesh(args.mesh)
            what = str(args.mesh)
        else:
            vertices, faces = voxel_sphere(args.voxel_mm)
            what = f"marching-cubes sphere, voxel {args.voxel_mm} mm"
        source = tmp / "bone.stl"
        write_stl(source, vertices, faces)
        vertices, faces, _ = load_mesh(source)  # the float32 round trip the stage sees
        print(f"mesh: {what}, {len(faces):,} faces, target {args.target_faces:,}")

        def bare(agg=decimation.AGGRESSIVENESS):
            return fast_simplification.simplify(
                vertices, faces.astype(np.int32), target_count=args.target_faces, agg=agg, preserve_border=True
            )

        def ours():
            return decimate.run({"bone": source}, tmp / "out", target_faces=args.target_faces)

        rows = []
        methods = (
            ("ours: decimate.run (files, report, manifest)", ours),
            ("bare: fast_simplification.simplify agg=3", bare),
            ("info: fast_simplification default agg=7", lambda: bare(7.0)),
        )
        # Interleaved (ours, bare, info, ours, ...), so that a neighbour's load
        # falls on all of them alike; the best of each.
        timings = {name: [] for name, _ in methods}
        results = {}
        for _ in range(REPEATS):
            for name, function in methods:
                start = time.perf_counter()
                results[name] = function()
                timings[name].append(time.perf_counter() - start)
        for name, _ in methods:
            seconds, result = min(timings[name]), results[name]
            if name.startswith("ours"):
                v_out, f_out, _ = load_mesh(tmp / "out" / "bone.stl")
            else:
                v_out, f_out = result
            d_volume, d_moment = changes(vertices, faces, v_out, np.asarray(f_out, dtype=np.int64))
            rows.append((name, seconds, len(f_out), d_volume, d_moment))

    print(f"\n{'':48} {'time s':>8} {'faces':>8} {'d volume':>10} {'max d moment':>13}")
    for name, seconds, n_faces, d_volume, d_moment in rows:
        print(f"{name:48} {seconds:8.3f} {n_faces:8,} {d_volume:+10.2e} {d_moment:13.2e}")
    ratio = rows[0][1] / rows[1][1]
    verdict = "PASS" if ratio <= TARGET_RATIO else "MISS"
    print(f"\ntarget ours / bare: ratio {ratio:.2f} (need <= {TARGET_RATIO}) {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
