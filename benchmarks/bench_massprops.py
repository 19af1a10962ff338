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
import sys

import numpy as np

from shared import announced_sphere, time_once

TARGET = 1.0
REPEATS = 3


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


def rel_diff(x, y):
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return float(np.abs(x - y).max() / np.abs(y).max())


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--faces", type=int, default=2_000_000, help="approximate face count (default 2,000,000)")
    args = parser.parse_args(argv)

    import trimesh

    from pipeline.mesh.massprops import mass_properties

    vertices, faces, rng = announced_sphere(args.faces)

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
            seconds, value = time_once(fn)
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
    print(
        f"ours: volume {volume:.12g}, centre of mass {np.array2string(np.asarray(center), precision=3)}, "
        f"trace(I) {np.trace(np.asarray(inertia)):.12g}; check_closed=True gives the same record: {same_checked}"
    )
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
