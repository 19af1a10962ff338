"""Benchmark: stage 04 layers (trabecular core, cortical shell, two-density mass properties).

What is measured
----------------
* **CT-like malleus, 50,000 faces**: the OpenEar malleus of
  ``raw_ct/openear-alpha`` (CC BY 4.0) voxelized as a CT segmentation by
  ``pipeline.stages.sample_ct.run`` (0.02 mm, seed 20261213), decimated to 50,000
  faces (``pipeline.stages.decimate``) and repaired (``pipeline.mesh.repair``), in
  memory. Layers at the default settings (f = 0.10, so t = 0.26 mm; h = t/10;
  densities 2.8 / 1.5 mg/mm^3). Its reference is the narrow band
  extrapolated to h = 0 with the h^2 law of marching cubes (Richardson, from
  h = t/10 and t/20); a run at h = t/14, not used in the extrapolation,
  checks the law (its error must be (10/14)^2 = 0.51 of the t/10 run's).
* **Sphere**: icosphere (20,480 faces, R = 1 mm), f = 0.10. Reference: the
  exact layers of the polyhedron (its face planes moved in by t, by scipy's
  half-space intersection), and the smooth sphere's closed form.

Methods (time of the core and the two-density record; best of ``--repeats``):

* ``band``: :func:`pipeline.mesh.layers.core_mesh`, the stage's method: the exact
  parity voxelizer for the sign, a distance transform to bound the distance,
  exact point-to-triangle distances where marching cubes needs them,
  marching cubes.
* ``voxel EDT``: the same grid and marching cubes on the plain Euclidean
  distance transform of the voxel mask (less h/2), no exact distances.
* ``level_set`` (sphere only): ``manifold3d.Manifold.level_set`` on the
  same distance field (the band method's grid, trilinearly interpolated in a
  Python callback), edge length h.

Printed per method: time, error of the core volume, of the shell (cortical)
mass, of the combined mass and the largest of the combined principal
moments. Target: the band method on the 50,000-face malleus under 10 s. A
report, not a test: exits 0 either way.

Results
-------
Measured with this benchmark on 2 cores (the figures that stage 04's method
and defaults rest on; :mod:`pipeline.mesh.layers` points here). Relative
errors of the core volume, the shell mass and the combined mass (2.8/1.5); on a 20,480-face
icosphere (R = 1, f = 0.10, t = 0.161 mm) against the exact layers of the
polyhedron (its face planes moved in by t); on the CT-like malleus of the
benchmark (51,052 faces, t = 0.260 mm) against this method extrapolated to
h = 0 (a run at t/14 confirms the h^2 law: 0.53 of the t/10 error, 0.51
expected):

===========================  =======  =========  =========  =========
sphere                       time s   core       shell      combined
===========================  =======  =========  =========  =========
exact band, h = t/10         1.5      -2.2e-4    +3.1e-4    +8.2e-5
exact band, h = t/20         6.8      -5.5e-5    +7.9e-5    +2.1e-5
plain voxel EDT, h = t/10    0.4      -2.1e-2    +3.1e-2    +8.0e-3
plain voxel EDT, h = t/20    4.1      -1.1e-2    +1.6e-2    +4.3e-3
manifold3d level_set, t/10   4.6      -3.5e-4    +5.0e-4    +1.3e-4
===========================  =======  =========  =========  =========

===========================  =======  =========  =========  =========
CT-like malleus, 51k faces   time s   core       shell      combined
===========================  =======  =========  =========  =========
exact band, h = t/10         3.9      -5.8e-4    +4.4e-4    +1.4e-4
exact band, h = t/20         20       -1.4e-4    +1.1e-4    +3.6e-5
plain voxel EDT, h = t/10    1.4      -1.8e-2    +1.3e-2    +4.4e-3
plain voxel EDT, h = t/20    13.7     -7.3e-3    +5.5e-3    +1.8e-3
===========================  =======  =========  =========  =========

The plain distance transform of the voxel mask (the distance to the nearest
outside voxel centre, less h/2) is biased by 1-2 % on the core and converges
only like h; the exact band converges like h^2 and is 30 to 100 times more
accurate at the same h, for 3 to 4 times the time. ``level_set`` (marching
tetrahedra on a body-centred grid, here on the same field interpolated
trilinearly in a Python callback) is 1.6 times less accurate with 1.8 times
the triangles and costs more than the whole band method. h = t/10 keeps the
combined mass and moments within 2e-4 of converged at 4 s for a 50k-face
bone; t/20 buys a factor 4 for 5 times the time and 4 times the triangles.
The exact search was also tried as a cKDTree over triangle centroids with
centroid-sphere bounds (about 180 exact tests a point on the CT-like
malleus, whose decimated stair steps defeat plane bounds; 28 s) and as a
tree of axis-aligned boxes (7.6 s a bone): the oriented boxes, thin along
the surface's normal, prune best (4.5 s a bone; 12 exact tests a point on
the malleus, 1.1 on the sphere).

At f = 0.05 the grid h = t/10 has 8 times the voxels and the band 4 times
the points: about 20 s and 1.5 GB per OpenEar bone, and cores of 0.7-0.8 M
triangles. Stage 05, which needs such cores only as volume integrals for
Table 4.2, extrapolates them from two coarser grids instead
(:func:`pipeline.mesh.layers.core_integrals`: 4-5 s a bone, 4 times more accurate).
"""

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from shared import best_of

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pipeline.core.specimen import DEFAULTS  # noqa: E402
from pipeline.mesh import distance_field, layers, massprops, triangles  # noqa: E402

SEED = 20261213
TARGET_SECONDS = 10.0
RHO_C, RHO_T = DEFAULTS["layers"]["cortical_density_mg_mm3"], DEFAULTS["layers"]["trabecular_density_mg_mm3"]


def ct_malleus(n_faces):
    """The CT-like malleus of the module docstring, closed, in mm."""
    from pipeline.stages import sample_ct
    from pipeline.mesh import decimation, repair
    from pipeline.mesh.stl import load_mesh

    with tempfile.TemporaryDirectory() as tmp:
        sample_ct.run(REPO / "raw_ct" / "openear-alpha", Path(tmp) / "ct", voxel_mm=0.02, seed=SEED)
        vertices, faces, _ = load_mesh(Path(tmp) / "ct" / "malleus.stl")
    vertices, faces, _ = decimation.decimate(vertices, faces, n_faces)
    vertices, faces, _ = repair.repair(vertices, faces)
    return vertices, faces


def inner_parallel_body(vertices, faces, t):
    """Exact inner parallel body of a convex polyhedron: its face planes moved in by t."""
    from scipy.spatial import ConvexHull, HalfspaceIntersection

    tri = vertices[faces]
    normal = triangles.normals(tri)
    offset = np.einsum("ij,ij->i", normal, tri[:, 0])
    corners = HalfspaceIntersection(np.column_stack([normal, t - offset]), vertices.mean(axis=0)).intersections
    core_faces = ConvexHull(corners).simplices.copy()
    c = corners[core_faces]
    outward = np.einsum("ij,ij->i", triangles.cross(c), c[:, 0] - corners.mean(axis=0)) > 0
    core_faces[~outward] = core_faces[~outward][:, ::-1]
    return corners, core_faces


def numbers(bone, core, t):
    """(core volume, shell mass, combined mass, combined principal moments) of a bone and its core."""
    record = massprops.two_density_record(*bone, *core, t, RHO_C, RHO_T)
    volume = record["trabecular"]["volume_mm3"] if record["trabecular"] else 0.0
    return np.array(
        [
            volume,
            record["cortical"]["mass_mg"],
            record["combined"]["mass_mg"],
            *record["combined"]["principal_moments_mg_mm2"],
        ]
    )


def level_set_core(vertices, faces, t, h):
    """manifold3d level_set of the band method's field, trilinearly interpolated (Python callback)."""
    import manifold3d

    field, origin, _ = distance_field.distance_field(vertices, faces, t, h)
    nx, ny, nz = field.shape
    flat = field.ravel().tolist()
    ox, oy, oz = (float(x) for x in origin)
    outside = -2 * h

    def sdf(x, y, z):
        fx, fy, fz = (x - ox) / h, (y - oy) / h, (z - oz) / h
        i, j, k = math.floor(fx), math.floor(fy), math.floor(fz)
        if not (0 <= i < nx - 1 and 0 <= j < ny - 1 and 0 <= k < nz - 1):
            return outside
        u, w, s = fx - i, fy - j, fz - k
        b = (i * ny + j) * nz + k
        c = b + ny * nz
        c00 = flat[b] + (flat[b + 1] - flat[b]) * s
        c01 = flat[b + nz] + (flat[b + nz + 1] - flat[b + nz]) * s
        c10 = flat[c] + (flat[c + 1] - flat[c]) * s
        c11 = flat[c + nz] + (flat[c + nz + 1] - flat[c + nz]) * s
        c0 = c00 + (c01 - c00) * w
        c1 = c10 + (c11 - c10) * w
        return c0 + (c1 - c0) * u

    low, high = vertices.min(axis=0) + t - 2 * h, vertices.max(axis=0) - t + 2 * h
    solid = manifold3d.Manifold.level_set(sdf, [*low, *high], h, 0.0)
    mesh = solid.to_mesh64()
    return np.array(mesh.vert_properties[:, :3], dtype=np.float64), np.array(mesh.tri_verts, dtype=np.int64)


def report(name, seconds, value, reference, faces=None):
    error = value / reference - 1
    moments = np.abs(error[3:]).max()
    count = f"{faces:>9,}" if faces is not None else " " * 9
    print(f"  {name:24s}{seconds:8.2f}{error[0]:+12.2e}{error[1]:+12.2e}{error[2]:+12.2e}{moments:12.2e} {count}")


def header(title):
    print(f"\n{title}")
    print(
        f"  {'method':24s}{'time s':>8s}{'core vol':>12s}{'shell mass':>12s}{'comb mass':>12s}"
        f"{'max moment':>12s}{'faces':>10s}"
    )


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--faces", type=int, default=50_000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--fraction", type=float, default=DEFAULTS["layers"]["thickness_fraction"])
    args = parser.parse_args(argv)

    # --- the sphere ---------------------------------------------------------------
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=5, radius=1.0)
    sphere = (np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64))
    volume = massprops.volume_integrals(*sphere, np.zeros(3))[0]
    t = layers.cortical_thickness_mm(volume, args.fraction)
    exact = numbers(sphere, inner_parallel_body(*sphere, t), t)
    header(
        f"sphere: icosphere R = 1 mm, {len(sphere[1]):,} faces, t = {t:.4f} mm; "
        "errors against the exact layers of the polyhedron"
    )
    for label, div, exact_band in (
        ("band h=t/10 (default)", 10, True),
        ("band h=t/20", 20, True),
        ("voxel EDT h=t/10", 10, False),
        ("voxel EDT h=t/20", 20, False),
    ):
        seconds, (core_v, core_f, _) = best_of(
            lambda: layers._core_mesh(*sphere, t, t / div, exact=exact_band), args.repeats
        )
        report(label, seconds, numbers(sphere, (core_v, core_f), t), exact, len(core_f))
    seconds, core = best_of(lambda: level_set_core(*sphere, t, t / 10), 1)
    report("level_set h=t/10", seconds, numbers(sphere, core, t), exact, len(core[1]))
    smooth = np.array(
        [
            4 / 3 * np.pi * (1 - t) ** 3,
            RHO_C * 4 / 3 * np.pi * (1 - (1 - t) ** 3),
            RHO_C * 4 / 3 * np.pi - (RHO_C - RHO_T) * 4 / 3 * np.pi * (1 - t) ** 3,
            *[2 / 5 * (RHO_C * 4 / 3 * np.pi - (RHO_C - RHO_T) * 4 / 3 * np.pi * (1 - t) ** 5)] * 3,
        ]
    )
    print("  (the exact polyhedral layers against the smooth sphere's closed form:")
    report("  polyhedron itself", 0.0, exact, smooth)
    print("   the mesh's own faceting, common to every method)")

    # --- the CT-like malleus ------------------------------------------------------------
    start = time.perf_counter()
    bone = ct_malleus(args.faces)
    print(f"\nCT-like malleus: {len(bone[1]):,} faces (built in {time.perf_counter() - start:.1f} s)")
    volume = massprops.volume_integrals(*bone, bone[0].mean(axis=0))[0]
    t = layers.cortical_thickness_mm(volume, args.fraction)
    results = {}
    for label, div, exact_band in (
        ("band h=t/10 (default)", 10, True),
        ("band h=t/14", 14, True),
        ("band h=t/20", 20, True),
        ("voxel EDT h=t/10", 10, False),
        ("voxel EDT h=t/20", 20, False),
    ):
        repeats = args.repeats if div == 10 else 1
        seconds, (core_v, core_f, _) = best_of(lambda: layers._core_mesh(*bone, t, t / div, exact=exact_band), repeats)
        results[label] = (seconds, numbers(bone, (core_v, core_f), t), len(core_f))
    reference = (4 * results["band h=t/20"][1] - results["band h=t/10 (default)"][1]) / 3
    header(f"  V = {volume:.4f} mm^3, t = {t:.4f} mm; errors against the band method extrapolated to h = 0")
    for label, (seconds, value, faces) in results.items():
        report(label, seconds, value, reference, faces)
    # The t/14 run is not in the extrapolation: if the h^2 law holds, its
    # error is (10/14)^2 = 0.51 of the t/10 run's.
    ratio = (results["band h=t/14"][1] / reference - 1) / (results["band h=t/10 (default)"][1] / reference - 1)
    print(
        f"  check of the h^2 law: error(t/14) / error(t/10) = {ratio[0]:.2f} (core), {ratio[2]:.2f} (combined "
        f"mass); 0.51 expected"
    )

    seconds, (_, core_f, _, shell_f, bone_report) = best_of(
        lambda: layers.layer_bone(*bone, args.fraction, RHO_C, RHO_T), args.repeats
    )
    print(
        f"\nlayer_bone (core, shell by manifold3d difference, records) at the default settings: "
        f"{seconds:.2f} s; core {len(core_f):,} faces in {bone_report['core_pieces']} piece(s), "
        f"shell {len(shell_f):,} faces; core volume fraction {bone_report['core_volume_fraction']:.4f}; "
        f"combined mass {bone_report['combined']['mass_mg']:.4f} mg"
    )
    verdict = "PASS" if seconds < TARGET_SECONDS else "MISS"
    print(f"target: layer_bone on {len(bone[1]):,} faces under {TARGET_SECONDS:.0f} s: {seconds:.2f} s {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
