"""Benchmark: the 5 % cores of Table 4.2 (stage 05), extrapolated from two coarse grids against one fine grid.

What is measured
----------------
Stage 05 needs the volume integrals of the trabecular core at f = 0.05 for
simulations a and d of Table 4.2. The old way: :func:`pipeline.mesh.layers.core_mesh`
at h = t/10 (t = 0.05 cbrt(V)), 8 times stage 04's voxels. The new way:
:func:`pipeline.mesh.layers.core_integrals`, the grids h = cbrt(V)/100 (stage 04's)
and 2h, extrapolated by Richardson's (4 X_h - X_2h) / 3.

Bones: malleus and incus of ``raw_ct/openear-alpha`` (OpenEar ALPHA, CC BY
4.0), as they are (closed). Reference: Richardson of the grids t/7 and t/10
(the old way's own run), independent of the new way's grids. Printed per bone:
time of each (one run each; the old way is 20-30 s a bone), the ratio, and
the relative error against the reference of the combined mass and largest
principal-moment error of the two-density body, for simulation a (2.8/1.5)
and d (2.8/1.0). A report, not a test: exits 0.
"""

import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pipeline.mesh import layers  # noqa: E402
from pipeline.core import rigidbody  # noqa: E402
from pipeline.mesh import massprops  # noqa: E402
from pipeline.mesh.stl import load_mesh  # noqa: E402

DENSITIES = {"a": (2.8, 1.5), "d": (2.8, 1.0)}


def integrals(vertices, faces, thickness, voxel_mm, origin):
    core_v, core_f, _ = layers.core_mesh(vertices, faces, thickness, voxel_mm)
    return massprops.volume_integrals(core_v, core_f, origin)


def combined(bone, core, rho_c, rho_t):
    """Mass and principal moments (ascending) of the two-density body from integrals about one point."""
    mass, first, second = (rho_c * b - (rho_c - rho_t) * c for b, c in zip(bone, core))
    offset = first / mass
    central = second - mass * np.outer(offset, offset)
    return mass, np.linalg.eigvalsh(rigidbody.inertia_from_second_moment(central))


def errors(bone, core, reference):
    out = {}
    for name, (rho_c, rho_t) in DENSITIES.items():
        mass, moments = combined(bone, core, rho_c, rho_t)
        ref_mass, ref_moments = combined(bone, reference, rho_c, rho_t)
        out[name] = (mass / ref_mass - 1, np.abs(moments / ref_moments - 1).max())
    return out


def main():
    print(
        f"{'bone':8} {'old s':>7} {'new s':>7} {'ratio':>6}   errors vs reference: mass, moments "
        f"(a = 2.8/1.5, d = 2.8/1.0)"
    )
    for bone in ("malleus", "incus"):
        vertices, faces, _ = load_mesh(REPO / "raw_ct" / "openear-alpha" / f"{bone}.stl")
        origin = vertices.mean(axis=0)
        whole = massprops.volume_integrals(vertices, faces, origin)
        t = layers.cortical_thickness_mm(whole[0], 0.05)
        start = time.perf_counter()
        old = integrals(vertices, faces, t, t / 10, origin)
        t_old = time.perf_counter() - start
        start = time.perf_counter()
        new = layers.core_integrals(vertices, faces, t, origin)
        t_new = time.perf_counter() - start
        seven = integrals(vertices, faces, t, t / 7, origin)
        r2 = (10 / 7) ** 2
        reference = tuple((r2 * a - b) / (r2 - 1) for a, b in zip(old, seven))
        e_old, e_new = errors(whole, old, reference), errors(whole, new, reference)
        print(
            f"{bone:8} {t_old:7.2f} {t_new:7.2f} {t_old / t_new:6.1f}   "
            + "  ".join(
                f"{s}: old {e_old[s][0]:+.1e}, {e_old[s][1]:.1e}; new {e_new[s][0]:+.1e}, {e_new[s][1]:.1e}"
                for s in DENSITIES
            )
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
