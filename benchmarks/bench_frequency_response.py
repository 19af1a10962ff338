"""Benchmark: the 2,000-point frequency response of the 9-DOF model in one vectorized solve.

What is measured
----------------
A realistic guinea-pig model: the force elements of seed Table 4.6 (the
annular ligament non-symmetric, as printed), the excitation of Table 4.7, the
bodies of Table 4.3 (the MIC read as the second-moment tensor, docs/design.md; the
stapes as printed), on a plausible geometry in the model frame (markers in mm
below). The grid is the default of :func:`pipeline.dynamics.response.frequency_grid`:
2,000 log-spaced points from 100 Hz to 20 kHz. Wall clock, best of
``--repeats`` (default 7; the loop: best of 3), of:

* ours: :func:`pipeline.dynamics.response.frequency_response` with the umbo and
  footplate outputs: builds the (2000, 9, 9) batch of ``K - w^2 M + i w D``,
  solves it in one ``numpy.linalg.solve`` call and forms displacement,
  velocity, per newton and per pascal, magnitude and unwrapped phase;
* ours, solve only: :func:`pipeline.dynamics.response.harmonic_response` (batch and
  solve, no outputs);
* plain loop: one ``numpy.linalg.solve`` per frequency on the same matrices
  and grid, in a Python loop.

Target: ours under 50 ms. The ratio loop / ours is printed, and the largest
relative difference between ours and the loop (max over frequencies and
coordinates of ``|q_ours - q_loop| / |q_loop|``).

This script reports; it is not a test: it exits with status 0 whether or not
the target is met.
"""

import argparse
import sys

import numpy as np

from shared import best_of

TARGET_S = 0.050

#: Model-frame markers (origin KAR, y into the vestibule), mm: the hinge KH5-KA1 runs along x
#: above the stapes head, the incus tip KAS and the umbo KH7 hang below it.
MARKERS_MM = {
    "KAR": (0.0, 0.0, 0.0),
    "KAS": (0.05, -1.3, 0.1),
    "KS2": (0.3, -1.1, 0.0),
    "KH4": (0.3, -1.7, 0.5),
    "KH5": (-1.2, -1.5, 1.0),
    "KH6": (0.1, -2.0, 1.2),
    "KA1": (1.2, -1.4, 1.1),
    "KH7": (0.2, -2.2, -0.9),
}
CENTERS_MM = {"MIC": (0.0, -1.6, 0.7), "stapes": (0.0, -0.45, 0.02)}


def realistic_input():
    """Model input: Tables 4.3 (second-moment reading), 4.6, 4.7 on the geometry above."""
    from pipeline.dynamics import excitation, parameters
    from pipeline.core import seed

    bodies = {
        name: {
            "mass": mass,
            "center_of_mass": (np.array(CENTERS_MM[name]) * 1e-3).tolist(),
            "inertia": np.asarray(inertia).tolist(),
        }
        for name, (mass, inertia) in seed.table_4_3("second-moment").items()
    }
    return {
        "bodies": bodies,
        "markers": {name: (np.array(p) * 1e-3).tolist() for name, p in MARKERS_MM.items()},
        "elements": parameters.element_set("table-4.6"),
        "excitation": excitation.file_form(excitation.standard()),
    }


def plain_loop(M, D, K, h, frequencies_hz):
    return np.array([np.linalg.solve(K - (2 * np.pi * f) ** 2 * M + 2j * np.pi * f * D, h) for f in frequencies_hz])


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7, help="repeats of the vectorized solve (default 7)")
    parser.add_argument("--points", type=int, default=2000, help="frequencies (default 2000)")
    args = parser.parse_args(argv)

    from pipeline.dynamics import assembly
    from pipeline.dynamics.response import frequency_grid, frequency_response, harmonic_response, output_rows

    data = realistic_input()
    assembled = assembly.assemble(data)
    M, D, K, h = (assembled[key] for key in ("M", "D", "K", "h"))
    rows = output_rows(data)
    grid = frequency_grid(n=args.points)
    amplitude = assembled["excitation"]["amplitude_N"]

    ours, response = best_of(lambda: frequency_response(M, D, K, h, grid, outputs=rows), args.repeats)
    solve_only, _ = best_of(lambda: harmonic_response(M, D, K, h / amplitude, grid), args.repeats)
    loop, reference = best_of(lambda: plain_loop(M, D, K, h / amplitude, grid), 3)
    difference = float(np.max(np.abs(response["q_per_newton"] - reference) / np.abs(reference)))

    print(
        f"model: Table 4.6 elements, Table 4.3 bodies (MIC second-moment reading), {len(grid)} frequencies "
        f"{grid[0]:g}-{grid[-1]:g} Hz, log-spaced; numpy {np.__version__}"
    )
    print(f"frequency_response (batch + solve + outputs): {ours * 1e3:8.2f} ms  (best of {args.repeats})")
    print(f"harmonic_response (batch + solve only):       {solve_only * 1e3:8.2f} ms  (best of {args.repeats})")
    print(f"plain per-frequency loop of numpy.linalg.solve: {loop * 1e3:6.2f} ms  (best of 3)")
    print(f"ratio loop / frequency_response: {loop / ours:.1f}x;  loop / harmonic_response: {loop / solve_only:.1f}x")
    print(f"largest relative difference to the loop: {difference:.2e}")
    verdict = "met" if ours < TARGET_S else "NOT met"
    print(f"target: frequency_response under {TARGET_S * 1e3:.0f} ms -> {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
