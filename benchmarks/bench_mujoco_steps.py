"""Benchmark: MuJoCo's integrators and timesteps on chain.xml against the model's steady-state response.

What is measured
----------------
The exported MJCF of a specimen (default gp-seed, built from ``raw_ct/gp-seed``
as stage 06 does; ``--model-input`` takes any stage 06 ``model_input.json``),
simulated by MuJoCo with the circulatory callback
(:mod:`pipeline.dynamics.mujoco_callback`) installed, for each integrator
(Euler, implicit, implicitfast, RK4) and each timestep of ``--steps``:

* **stable**: the spectral radius of MuJoCo's own transition matrix
  (``mjd_transitionFD`` with that integrator and step) is at most 1, and a
  short simulation does not diverge (an unstable step is reported, not
  simulated to steady state); after the table, each integrator's largest
  stable step, by bisection on that spectral radius;
* **error, simulated**: the force ``ctrl = F sin(w t)`` at ``--frequency`` (1
  kHz), from the continuous model's steady state at t = 0. The force is
  sampled where each integrator wants it: for Euler, implicit and
  implicitfast at the step's start (``t = data.time``, what a user writes;
  their position update ``q+ = q + dt v+`` makes the step leapfrog-like, and a
  sample at the step's middle measured 3 (Euler) and 2 (implicit) times worse),
  for RK4 at its middle (RK4 holds ctrl over the step: a midpoint sample is
  a box filter of the force, second order, where a sample at the start lags
  by dt / 2, a relative error w dt / 2 = 3e-4 at 1 kHz and 1e-7 s that would
  hide RK4's own). After 5 lifetimes of the slowest mode (what is left of the
  start is then exp(-5) of the integrator's own error) the footplate sensor
  (``footplate_position``, y, less its reading at rest) is fitted with ``a
  sin(w t) + b cos(w t) + c`` over 5 periods; the error is ``|(a + i b) / F - H| / |H|``, H the pipeline's
  :func:`pipeline.dynamics.response.frequency_response` of M, D, K. F is 1e-4
  of the model's excitation, so that MuJoCo's geometric nonlinearity (the
  joints are exact rotations) stays below 1e-9 of the response;
* **error, linearized**: the same from MuJoCo's linearization of one step,
  ``C (z I - A)^-1 B exp(i w s dt)`` with ``z = exp(i w dt)`` and s the
  sample's place in the step (0 or 1/2): the discrete map's exact steady
  state, a check on the simulation. ``mjd_transitionFD`` refuses RK4, so for
  RK4 A and B are the classical RK4 map of MuJoCo's continuous linearization
  (:func:`pipeline.dynamics.mjcf.continuous_from_euler` of its Euler
  linearization): ``A = I + Z + Z^2/2 + Z^3/6 + Z^4/24``, ``B = dt (I + Z/2 +
  Z^2/6 + Z^3/24) B_c``, ``Z = dt A_c``;
* **wall time** of the simulation loop (Python: set ctrl, ``mj_step``; the
  callback runs in every step, in each RK4 stage), per simulated millisecond;
  and, first, the callback's own cost: one ``mj_step`` (Euler) without and
  with it, best of 3 runs of 20,000 steps.

This script reports; it is not a test: the tests assert no timings.
``python benchmarks/bench_mujoco_steps.py [--model-input PATH] [--frequency HZ] [--steps 1e-7,1e-6,...]``.
"""

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

INTEGRATORS = ("Euler", "implicit", "implicitfast", "RK4")
DEFAULT_STEPS = "1e-7,3e-7,1e-6,3e-6,1e-5,1.5e-5,2e-5,3e-5,4e-5,5e-5"
SETTLE_LIFETIMES = 5.0
FIT_PERIODS = 5
FORCE_FRACTION = 1e-4


def model_of(path):
    """The model input and its assembly: a stage 06 file, or gp-seed from raw_ct as stage 06 builds it."""
    from pipeline.core import files
    from pipeline.core.specimen import load_specimen
    from pipeline.dynamics import assembly
    from pipeline.stages import model

    if path is None:
        with tempfile.TemporaryDirectory() as folder:
            model_input, _ = model.specimen_model_input(load_specimen(REPO / "raw_ct" / "gp-seed"), Path(folder))
        name = "gp-seed (raw_ct, as stage 06 builds it)"
    else:
        model_input, name = files.read_json(path), str(path)
    return model_input, assembly.assemble(model_input), name


def sample_place(integrator):
    """Where in the step the force is sampled, as a fraction of dt (see the module's docstring)."""
    return 0.5 if integrator == "RK4" else 0.0


def linearized_error(mj, data, frequency_hz, reference, integrator):
    """Spectral radius of MuJoCo's transition matrix, and the relative error of its discrete steady state."""
    import mujoco
    from pipeline.dynamics import mjcf

    dt = mj.opt.timestep
    if integrator == "RK4":
        mj.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
        A, B, C = mjcf.linearize(mj, data)
        mj.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
        A_c, B_c = mjcf.continuous_from_euler(A, B, dt)
        Z = dt * A_c
        eye = np.eye(len(Z))
        A = eye + Z @ (eye + Z @ (eye / 2 + Z @ (eye / 6 + Z / 24)))
        B = dt * (eye + Z @ (eye / 2 + Z @ (eye / 6 + Z / 24))) @ B_c
    else:
        A, B, C = mjcf.linearize(mj, data)
    radius = float(np.abs(np.linalg.eigvals(A)).max())
    z = np.exp(2j * np.pi * frequency_hz * dt)
    state = np.linalg.solve(z * np.eye(A.shape[0]) - A, B[:, 0]) * np.exp(
        2j * np.pi * frequency_hz * dt * sample_place(integrator)
    )
    row = mj.sensor_adr[mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SENSOR, "footplate_position")] + 1
    return radius, abs(C[row] @ state - reference) / abs(reference)


def simulate(mj, frequency_hz, force_n, start, n_steps, fit_from_step, place):
    """Run ``n_steps`` of ``mj_step`` from ``start`` ((q, q')); the fitted phasor of footplate y per newton and the wall time."""
    import mujoco

    data = mujoco.MjData(mj)
    mujoco.mj_forward(mj, data)
    row = mj.sensor_adr[mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SENSOR, "footplate_position")] + 1
    rest = float(data.sensordata[row])  # the site's y at rest (1e-5 m; the motion is 1e-11 m)
    data.qpos[:], data.qvel[:] = start
    mujoco.mj_forward(mj, data)
    dt = mj.opt.timestep
    w = 2 * np.pi * frequency_hz
    times = np.empty(n_steps - fit_from_step)
    values = np.empty_like(times)
    ctrl, sensordata, step = data.ctrl, data.sensordata, mujoco.mj_step
    begin = time.perf_counter()
    for k in range(n_steps):
        ctrl[0] = force_n * math.sin(w * (k + place) * dt)
        step(mj, data)
        if k >= fit_from_step:  # the sensors of mj_step are those of the state it started from, at k dt
            times[k - fit_from_step] = k * dt
            values[k - fit_from_step] = sensordata[row] - rest
    wall = time.perf_counter() - begin
    if not np.all(np.isfinite(values)) or any(data.warning[i].number for i in range(len(data.warning))):
        return None, wall
    design = np.column_stack([np.sin(w * times), np.cos(w * times), np.ones_like(times)])
    (a, b, _), *_ = np.linalg.lstsq(design, values, rcond=None)
    return complex(a, b) / force_n, wall


def diverges(mj, start, n_steps=20_000):
    """A short unforced run from the start: True when MuJoCo warns or the motion grows a thousandfold."""
    import mujoco

    data = mujoco.MjData(mj)
    data.qpos[:], data.qvel[:] = start
    size = np.abs(start[0]).max()
    for _ in range(n_steps):  # unforced: the start's own motion must not grow
        mujoco.mj_step(mj, data)
        if any(data.warning[i].number for i in range(len(data.warning))) or not np.abs(data.qpos).max() < 1e3 * size:
            return True
    return False


def stability_limit_s(mj, integrator, low=1e-7, high=1e-3, halvings=30):
    """The largest stable timestep, s: bisection (in log dt) on the spectral radius of one step's map."""
    import mujoco
    from pipeline.dynamics import mujoco_callback

    with mujoco_callback.installed():
        for _ in range(halvings):
            middle = math.sqrt(low * high)
            mj.opt.timestep = middle
            data = mujoco.MjData(mj)
            mujoco.mj_forward(mj, data)
            radius, _ = linearized_error(mj, data, 1.0, 1.0, integrator)
            low, high = (middle, high) if radius <= 1.0 else (low, middle)
    return low


def step_cost_us(mj, callback, steps=20_000, repeats=3):
    """Best wall time of one mj_step, us, over ``repeats`` runs of ``steps`` steps from rest."""
    import contextlib
    import mujoco
    from pipeline.dynamics import mujoco_callback

    best = math.inf
    with mujoco_callback.installed() if callback else contextlib.nullcontext():
        for _ in range(repeats):
            data = mujoco.MjData(mj)
            begin = time.perf_counter()
            for _ in range(steps):
                mujoco.mj_step(mj, data)
            best = min(best, (time.perf_counter() - begin) / steps * 1e6)
    return best


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model-input", type=Path, help="a stage 06 model_input.json (default: gp-seed)")
    parser.add_argument("--frequency", type=float, default=1000.0, help="Hz (default 1000)")
    parser.add_argument("--steps", default=DEFAULT_STEPS, help=f"timesteps, s (default {DEFAULT_STEPS})")
    args = parser.parse_args(argv)

    import mujoco
    from pipeline.dynamics import mujoco_callback
    from pipeline.dynamics.modes import damped_modes
    from pipeline.dynamics.response import frequency_response, harmonic_response, output_rows
    from pipeline.stages import export

    model_input, assembled, name = model_of(args.model_input)
    M, D, K, h = (assembled[k] for k in ("M", "D", "K", "h"))
    amplitude = float(assembled["excitation"]["amplitude_N"])
    f = args.frequency
    reference = frequency_response(M, D, K, h, [f], outputs=output_rows(model_input), amplitude_n=amplitude)["outputs"][
        "footplate"
    ]["displacement_per_N"]["value"][0]
    force = FORCE_FRACTION * amplitude
    q = harmonic_response(M, D, K, h / amplitude * force, [f])[0]
    start = (q.imag.copy(), (2 * np.pi * f * q.real).copy())  # q(t) = Im(Q exp(i w t)) at t = 0
    slowest = float(damped_modes(M, D, K)["decay_rates_1_s"].min())
    settle_s = SETTLE_LIFETIMES / slowest
    fit_s = FIT_PERIODS / f
    folder = Path(tempfile.mkdtemp())
    export.write_mjcf_files(folder, "chain.xml", model_input, assembled, "bench", name)
    print(
        f"model: {name}; footplate response at {f:g} Hz: |H| = {abs(reference):.4g} m/N; slowest decay "
        f"{slowest:.4g} 1/s: {settle_s * 1e3:.1f} ms to settle + {fit_s * 1e3:.1f} ms fitted; "
        f"MuJoCo {mujoco.__version__}, circulatory callback installed"
    )
    mj = mujoco_callback.load_model(folder / "chain.xml")
    print(
        f"one mj_step (Euler, {mj.opt.timestep:g} s), Python loop: {step_cost_us(mj, False):.1f} us without the "
        f"callback, {step_cost_us(mj, True):.1f} us with it"
    )
    print()
    print(
        "| integrator (force sampled at) | timestep (s) | stable | steps per period | footplate error at "
        f"{f:g} Hz, simulated | linearized | wall time per simulated ms (s) |"
    )
    print("|---|---|---|---|---|---|---|")
    steps = [float(s) for s in args.steps.split(",")]
    for integrator in INTEGRATORS:
        for dt in steps:
            mj = mujoco_callback.load_model(folder / "chain.xml")  # loaded before the callback is installed
            mj.opt.timestep = dt
            mj.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
            with mujoco_callback.installed():
                data = mujoco.MjData(mj)
                mujoco.mj_forward(mj, data)
                radius, predicted = linearized_error(mj, data, f, reference, integrator)
                row = f"| {integrator} ({'middle' if sample_place(integrator) else 'start'}) | {dt:g} |"
                per_period = f"{1 / (f * dt):.4g}"
                if radius > 1.0 or diverges(mj, start):
                    print(f"{row} no (spectral radius {radius:.4g}) | {per_period} | - | - | - |")
                    sys.stdout.flush()
                    continue
                fit_from = int(math.ceil(settle_s / dt))
                n_steps = fit_from + int(round(fit_s / dt))
                phasor, wall = simulate(mj, f, force, start, n_steps, fit_from, sample_place(integrator))
                if phasor is None:
                    print(f"{row} diverged in simulation | {per_period} | - | {predicted:.2e} | - |")
                    continue
                error = abs(phasor - reference) / abs(reference)
                print(f"{row} yes | {per_period} | {error:.2e} | {predicted:.2e} | {wall / (n_steps * dt * 1e3):.3g} |")
                sys.stdout.flush()
    print()
    limits = []
    for integrator in INTEGRATORS:
        mj = mujoco_callback.load_model(folder / "chain.xml")
        mj.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
        limits.append(f"{integrator} {stability_limit_s(mj, integrator):.3g} s")
    print("largest stable timestep (spectral radius of one step's map at most 1): " + ", ".join(limits))
    return 0


if __name__ == "__main__":
    sys.exit(main())
