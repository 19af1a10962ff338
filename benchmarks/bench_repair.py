"""Benchmark: stage 03 repair of a holed bone, against MeshFix (pymeshfix).

What is measured
----------------
The real malleus of ``raw_ct/openear-alpha`` (OpenEar, CC BY 4.0), refined by
midpoint subdivision to about 64,000 faces and decimated to ``--faces``
(default 50,000): the intact mesh. Ten holes are punched into it (the faces
of a connected patch around ten seeded random surface points, 0.06 to 0.3 mm
across), and a second case adds three noise islands. For each case, best of
3 wall clock of:

* ours: :func:`pipeline.mesh.repair.repair` (clean, fragments, non-manifold,
  winding, Liepa hole filling with refinement and fairing, orientation,
  manifold3d verification);
* peer: ``pymeshfix.MeshFix(v, f).repair()`` (MeshFix, Attene 2010), on the
  same arrays.

Printed for each: time, watertight (every edge used twice, consistently),
manifold3d status, volume and principal-moment errors against the intact
mesh. Target: ours under 5 s. A report, not a test: exits 0 either way.
Needs the ``bench`` extra (``make benchmark`` installs it).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from shared import best_of

REPO = Path(__file__).resolve().parents[1]
SEED = 20261213
TARGET_SECONDS = 5.0
REPEATS = 3


def intact_bone(n_faces):
    import fast_simplification
    import trimesh

    from pipeline.mesh.stl import load_mesh

    vertices, faces, _ = load_mesh(REPO / "raw_ct" / "openear-alpha" / "malleus.stl")
    mesh = trimesh.Trimesh(vertices, faces, process=False).subdivide().subdivide()
    v, f = fast_simplification.simplify(
        np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int32), target_count=n_faces, agg=3
    )
    return np.asarray(v, dtype=float), np.asarray(f, dtype=np.int64)


def punch_patches(vertices, faces, rng, n_holes=10, diameters_mm=(0.06, 0.3)):
    """Delete a connected patch of faces (centroid within r, reached through shared edges) per hole."""
    from scipy import sparse
    from scipy.sparse import csgraph

    from pipeline.mesh import topology

    centroids = vertices[faces].mean(axis=1)
    table = topology.EdgeTable(faces, len(vertices))
    order = np.argsort(table.codes, kind="stable")
    pairs = order.reshape(-1, 2) // 3  # closed input: every edge has two half-edges
    removed = np.zeros(len(faces), dtype=bool)
    punched = 0
    while punched < n_holes:
        radius = rng.uniform(*diameters_mm) / 2
        center = int(rng.integers(len(faces)))
        near = np.linalg.norm(centroids - centroids[center], axis=1) < radius
        if (
            removed[near].any()
            or np.linalg.norm(centroids[removed][:, None] - centroids[center], axis=2).min(initial=9) < 0.4
        ):
            continue
        keep_pairs = near[pairs[:, 0]] & near[pairs[:, 1]]
        graph = sparse.coo_matrix((np.ones(keep_pairs.sum()), tuple(pairs[keep_pairs].T)), shape=(len(faces),) * 2)
        _, labels = csgraph.connected_components(graph, directed=False)
        removed |= near & (labels == labels[center])
        punched += 1
    return topology.remove_unused_vertices(vertices, faces[~removed])


def with_islands(vertices, faces, rng, n=3):
    import trimesh

    from pipeline.mesh.stl import merge_vertices

    low, high = vertices.min(axis=0), vertices.max(axis=0)
    cubes = [
        trimesh.creation.box(extents=[0.04] * 3)
        .apply_translation(np.where(rng.random(3) < 0.5, low - 0.2, high + 0.2))
        .triangles
        for _ in range(n)
    ]
    return merge_vertices(np.concatenate([vertices[faces], *cubes]))


def evaluate(intact, vertices, faces):
    import manifold3d

    from pipeline.mesh import massprops, topology

    table = topology.EdgeTable(faces, len(vertices))
    watertight = bool((table.uses == 2).all() and not table.unbalanced.any())
    status = (
        manifold3d.Manifold(
            manifold3d.Mesh64(
                vert_properties=np.ascontiguousarray(vertices, dtype=np.float64),
                tri_verts=np.ascontiguousarray(faces, dtype=np.uint64),
            )
        )
        .status()
        .name
    )
    after = massprops.shape_measures(vertices, faces, intact["origin"])
    d_volume = after["volume_mm3"] / intact["volume_mm3"] - 1
    d_moment = np.max(np.abs(np.divide(after["principal_moments_mm5"], intact["principal_moments_mm5"]) - 1))
    return watertight, status, d_volume, d_moment


def main(argv=None):
    import pymeshfix

    from pipeline.mesh import massprops, repair, topology

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--faces", type=int, default=50_000)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(SEED)
    vertices, faces = intact_bone(args.faces)
    intact = massprops.shape_measures(vertices, faces, vertices.mean(axis=0))
    intact["origin"] = vertices.mean(axis=0)
    holed = punch_patches(vertices, faces, rng)
    cases = {"10 holes": holed, "10 holes + 3 islands": with_islands(*holed, rng)}
    print(f"intact malleus: {len(faces):,} faces; volume {intact['volume_mm3']:.4f} mm^3")
    print(
        f"\n{'case':22} {'method':9} {'time s':>7} {'loops':>5} {'watertight':>10} {'manifold3d':>11} "
        f"{'d volume':>10} {'max d moment':>12}"
    )
    for case, (v, f) in cases.items():
        loops = len(topology.boundary_loops(f, len(v)))

        def ours():
            return repair.repair(v, f)[:2]

        def meshfix():
            fixer = pymeshfix.MeshFix(v.copy(), f.astype(np.int32))
            fixer.repair()
            return np.asarray(fixer.points, dtype=float), np.asarray(fixer.faces, dtype=np.int64)

        for method, function in (("ours", ours), ("MeshFix", meshfix)):
            seconds, (v_out, f_out) = best_of(function, REPEATS)
            watertight, status, d_volume, d_moment = evaluate(intact, v_out, f_out)
            mark = ""
            if method == "ours":
                mark = "  PASS" if seconds < TARGET_SECONDS else "  MISS"
            print(
                f"{case:22} {method:9} {seconds:7.3f} {loops:5d} {str(watertight):>10} {status:>11} "
                f"{d_volume:+10.2e} {d_moment:12.2e}{mark}"
            )
    print(f"\ntarget: ours under {TARGET_SECONDS} s per bone")
    return 0


if __name__ == "__main__":
    sys.exit(main())
