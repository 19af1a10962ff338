"""Benchmark: 10,000 UQ samples evaluated in batches against a per-sample loop over the stage functions.

What is measured
----------------
The gp-seed model (seed Tables 4.3 and 4.6 in the default readings, its
estimated geometry) under its default uncertainty budget
(:func:`pipeline.inference.budget.default_budget`: every element's stiffness and damping,
every landmark and both centres of gravity moved, the stapes tensor and mass
readings as choices), so the Jacobians change from sample to sample and the
general batched path runs. Wall clock, best of ``--repeats`` (default 3), of:

* batched: :meth:`pipeline.inference.batched.Evaluator.evaluate` without the damped modes
  on ``--samples`` (default 10,000) samples in chunks of
  :data:`pipeline.inference.sampling.CHUNK`: assembly (M, D, K, h), the Cholesky-reduced
  undamped eigenproblem, responses of the umbo and the footplate at 10
  frequencies (1 kHz and 9 of the band), and the lever ratio;
* the same with everything the uq stage computes (damping ratios and mode-1
  type from the state matrices, 25 band frequencies), for information;
* per-sample loop: :func:`pipeline.dynamics.assembly.assemble`,
  :func:`pipeline.dynamics.modes.undamped_modes` and
  :func:`pipeline.dynamics.response.frequency_response` at the same 10 frequencies,
  one sample at a time on ``--loop-samples`` (default 500) of the same
  samples, their model inputs built beforehand (not timed), scaled to
  ``--samples``.

Target: batched under 5 s for 10,000 samples. Printed: both times, the
ratio loop / batched, and the largest relative difference of f1-f3 between
the two on the looped samples. This script reports; it is not a test.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

TARGET_S = 5.0
ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    sys.path.insert(0, str(ROOT))
    from pipeline.dynamics import assembly
    from pipeline.dynamics.modes import undamped_modes
    from pipeline.dynamics.response import frequency_response, output_rows
    from pipeline.stages import model
    from pipeline.inference import sampling, specs
    from pipeline.inference.batched import Evaluator
    from pipeline.inference import budget as uq_budget
    from pipeline.core.specimen import load_specimen

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10_000)
    parser.add_argument("--loop-samples", type=int, default=500)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        model_input, _ = model.specimen_model_input(load_specimen(ROOT / "raw_ct" / "gp-seed"), tmp)
    budget = uq_budget.default_budget(model_input)
    inputs = specs.parse_specs([entry["spec"] for entry in budget], model_input)
    band = np.geomspace(200.0, 8000.0, 9)
    evaluator = Evaluator(model_input, inputs, band_hz=band)
    full = Evaluator(model_input, inputs)
    d = sum(r["dim"] for r in inputs)
    chunks = sampling.monte_carlo_chunks(args.samples)
    draws = [sampling.monte_carlo_u(stop - start, d, 20261215, k) for k, (start, stop) in enumerate(chunks)]

    def batched(which, damped):
        return [which.evaluate(sampling.physical_values(inputs, u), damped=damped) for u in draws]

    def best(function):
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            result = function()
            times.append(time.perf_counter() - start)
        return min(times), result

    batch_s, results = best(lambda: batched(evaluator, False))
    full_s, _ = best(lambda: batched(full, True))
    values = sampling.physical_values(inputs, draws[0])
    n_loop = min(args.loop_samples, len(draws[0]))
    documents = [evaluator.sample_input(values, s) for s in range(n_loop)]
    frequencies = evaluator.frequencies_hz

    def loop():
        out = []
        for document in documents:
            assembled = assembly.assemble(document)
            modes = undamped_modes(assembled["M"], assembled["K"])
            frequency_response(
                assembled["M"],
                assembled["D"],
                assembled["K"],
                assembled["h"],
                frequencies,
                outputs=output_rows(document),
                tm_area_m2=evaluator.tm_area_m2,
            )
            out.append(modes["frequencies_hz"][:3])
        return out

    loop_s, looped = best(loop)
    loop_scaled = loop_s * args.samples / n_loop
    difference = max(abs(results[0][f"f{k + 1}_hz"][s] / looped[s][k] - 1) for s in range(n_loop) for k in range(3))
    print(
        f"UQ batch, {args.samples} samples of gp-seed's default budget ({len(inputs)} inputs, {d} variables), "
        f"{len(chunks)} chunks of {sampling.CHUNK}"
    )
    print(
        f"  batched, assembly + undamped eigen + response at {len(frequencies)} frequencies: {batch_s:.2f} s "
        f"(target under {TARGET_S:g} s: {'met' if batch_s < TARGET_S else 'NOT met'})"
    )
    print(
        f"  batched, everything the uq stage computes (damped modes, mode-1 type, {len(full.frequencies_hz)} "
        f"frequencies): {full_s:.2f} s"
    )
    print(
        f"  per-sample loop over the stage functions: {loop_s:.2f} s for {n_loop} samples, "
        f"{loop_scaled:.1f} s scaled to {args.samples}"
    )
    print(f"  ratio loop / batched: {loop_scaled / batch_s:.1f}x")
    print(f"  largest relative difference of f1-f3, batched against the loop: {difference:.2g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
