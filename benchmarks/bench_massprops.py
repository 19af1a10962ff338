"""Benchmark: mass properties (volume, centre of mass, inertia) of a closed mesh.

What is measured
----------------
A closed UV sphere of about ``--faces`` triangles (default 2,000,000; the
actual count is printed), unit radius, turned by a seeded random rotation,
held in memory as float64 vertices and int64 faces. Wall clock, best of 3
repeats (the repeats of the methods interleaved), of:

* ours: :func:`pipeline.mesh.massprops.mass_properties` with density 1 and
  ``check_closed=False`` (the integrals only), and with ``check_closed=True``
  (the default, which first runs the closed / 2-manifold / winding check);
* peer: trimesh's own mass properties: a fresh
  ``trimesh.Trimesh(vertices, faces, process=False)`` is built outside the
  timer for every repeat (trimesh caches), and only the access to its
  ``.mass_properties`` is timed (it includes trimesh's gathering of the
  triangles and their cross products);
* plain numpy: :func:`plain_numpy_mass_properties` below, the same
  signed-tetrahedron integrals as one vectorized ``np.einsum`` evaluation
  over all faces at once (no chunking, reference point the coordinate
  origin), for information.

Targets
-------
* trimesh time / our time (``check_closed=False``) >= 1.0, i.e. ours is no
  slower than trimesh. The ratio with ``check_closed=True`` is printed too,
  without a target.

Agreement (printed, not asserted): the largest relative difference of the
volume, and of the inertia tensor about the centre of mass (max over the nine
entries of ``|I_a - I_b|``, divided by the largest ``|I_b|`` entry, since the
off-diagonal entries of a sphere are near zero), between ours, trimesh
(``mass_properties['inertia']``, density 1, about the centre of mass) and
plain numpy.

This script reports; it is not a test: it exits with status 0 whether or not
the target is met. Run small for a smoke check with ``--faces 200000``.
"""

import argparse
import gc
import random
import sys
import time

import numpy as np

SEED = 20240607
TARGET = 1.0
REPEATS = 3


def seed_everything(seed=SEED):
    """Seed every random generator this script (or a library it calls) might use."""
    random.seed(seed)
    np.random.seed(seed)
    return np.random.default_rng(seed)


def uv_sphere_counts(n_faces):
    """``count`` for :func:`trimesh.creation.uv_sphere` giving close to ``n_faces`` faces.

    trimesh rounds ``count = [a, b]`` up to even numbers and doubles ``b``;
    a sphere of ``a'`` latitude lines and ``b'`` sections has
    ``2 b' (a' - 2)`` faces. Sections are chosen about twice the latitude
    lines, so that the quads are roughly square.
    """
    best = None
    a = max(4, 2 * int(round(np.sqrt(n_faces / 4.0) / 2.0)))  # a' even, b' ~ 2 a'
    for a_even in range(max(4, a - 6), a + 8, 2):
        sections = n_faces / (2.0 * (a_even - 2))
        b_even = max(4, 4 * int(round(sections / 4.0)))  # b' = 2 * even
        faces = 2 * b_even * (a_even - 2)
        if best is None or abs(faces - n_faces) < abs(best[2] - n_faces):
            best = (a_even, b_even // 2, faces)
    return [best[0], best[1]], best[2]


def random_rotation(rng):
    """A uniformly random rotation matrix (QR of a Gaussian matrix, sign-fixed)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def build_sphere(n_faces, rng):
    """Closed, consistently wound unit UV sphere: vertices (m, 3) float64, faces (n, 3) int64."""
    import trimesh

    count, _ = uv_sphere_counts(n_faces)
    mesh = trimesh.creation.uv_sphere(radius=1.0, count=count)
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64) @ random_rotation(rng).T
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    return vertices, faces, count, bool(mesh.is_watertight and mesh.is_winding_consistent)


def plain_numpy_mass_properties(vertices, faces):
    """Volume, centre of mass and inertia about it (density 1), all faces at once.

    With ``det = a . (b x c)`` per face: ``V = sum det / 6``,
    ``S = sum det (a + b + c) / 24``,
    ``J = sum det (a a^T + b b^T + c c^T + s s^T) / 120`` (``s = a + b + c``),
    all about the coordinate origin; then ``d = S / V``,
    ``J_c = J - V d d^T`` and ``I = tr(J_c) 1 - J_c``.
    """
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    s = a + b + c
    volume = det.sum() / 6.0
    first = np.einsum("i,ij->j", det, s) / 24.0
    second = sum(np.einsum("i,ij,ik->jk", det, p, p, optimize=True) for p in (a, b, c, s)) / 120.0
    center = first / volume
    second_central = second - volume * np.outer(center, center)
    inertia = np.trace(second_central) * np.eye(3) - second_central
    return volume, center, inertia


def timed(fn):
    gc.collect()
    start = time.perf_counter()
    result = fn()
    return time.perf_counter() - start, result


def rel_diff(x, y):
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return float(np.abs(x - y).max() / np.abs(y).max())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--faces", type=int, default=2_000_000, help="approximate face count (default 2,000,000)")
    args = parser.parse_args(argv)

    rng = seed_everything()
    import trimesh

    from pipeline.mesh.massprops import mass_properties

    vertices, faces, count, closed = build_sphere(args.faces, rng)
    off = (len(faces) - args.faces) / args.faces
    print(f"mesh: UV sphere count={count}, {len(faces):,} faces ({off:+.2%} of --faces {args.faces:,}), "
          f"{len(vertices):,} vertices, closed and consistently wound: {closed}")
    if abs(off) > 0.10:
        print("warning: face count more than 10% away from --faces")

    methods = {
        "ours_unchecked": lambda: mass_properties(vertices, faces, 1.0, check_closed=False),
        "ours_checked": lambda: mass_properties(vertices, faces, 1.0, check_closed=True),
        "trimesh": None,  # needs a fresh mesh built outside the timer
        "plain": lambda: plain_numpy_mass_properties(vertices, faces),
    }
    best, kept = {}, {}
    for _ in range(REPEATS):
        for name, fn in methods.items():
            if name == "trimesh":
                fresh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
                fn = lambda mesh=fresh: mesh.mass_properties
            seconds, value = timed(fn)
            best[name] = min(seconds, best.get(name, np.inf))
            kept[name] = value
            del value, fn
        fresh = None

    ours = kept["ours_unchecked"]
    peer = kept["trimesh"]
    plain_volume, plain_center, plain_inertia = kept["plain"]
    summary = {
        "ours": (ours["volume_mm3"], ours["center_of_mass_mm"], ours["inertia_mg_mm2"]),
        "trimesh": (float(peer["volume"]), np.asarray(peer["center_mass"]), np.asarray(peer["inertia"])),
        "plain numpy": (plain_volume, plain_center, plain_inertia),
    }
    checked = kept["ours_checked"]
    same_checked = checked["volume_mm3"] == ours["volume_mm3"] and checked["inertia_mg_mm2"] == ours["inertia_mg_mm2"]

    print()
    print(f"best wall time (s) of {REPEATS} repeats")
    labels = {
        "ours_unchecked": "ours: mass_properties(check_closed=False)",
        "ours_checked": "ours: mass_properties(check_closed=True)",
        "trimesh": "peer: trimesh Trimesh.mass_properties",
        "plain": "info: plain numpy einsum, unchunked",
    }
    for name, label in labels.items():
        print(f"{label:46s}{best[name]:10.3f}")
    print(f"{'  (closed check alone, difference)':46s}{best['ours_checked'] - best['ours_unchecked']:10.3f}")

    print()
    volume, center, inertia = summary["ours"]
    print(f"ours: volume {volume:.12g}, centre of mass {np.array2string(np.asarray(center), precision=3)}, "
          f"trace(I) {np.trace(np.asarray(inertia)):.12g}; check_closed=True gives the same record: {same_checked}")
    print(f"{'max relative difference':28s}{'volume':>12s}{'inertia':>12s}")
    names = list(summary)
    for i, first in enumerate(names):
        for second in names[i + 1 :]:
            dv = rel_diff(summary[first][0], summary[second][0])
            di = rel_diff(summary[first][2], summary[second][2])
            print(f"{first + ' vs ' + second:28s}{dv:12.2e}{di:12.2e}")

    print()
    ratio_checked = best["trimesh"] / best["ours_checked"]
    print(f"info: mass_properties(check_closed=True) vs trimesh: ratio {ratio_checked:.2f} (no target)")
    ratio = best["trimesh"] / best["ours_unchecked"]
    verdict = "PASS" if ratio >= TARGET else "FAIL"
    print(f"target mass_properties(check_closed=False) vs trimesh: ratio {ratio:.2f} (need >= {TARGET:.2f}) {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
