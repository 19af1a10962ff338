"""Benchmark: a cohort on a dask scheduler with 1, 2 and 4 workers (issue 22, part 5).

What is measured
----------------
A cohort of ``--specimens`` (default 8) human specimens: openear-alpha
(``raw_ct/openear-alpha``, CC BY 4.0) and copies of it degraded as a scan
degrades them (:mod:`pipeline.mesh.degrade`, as ``benchmarks/bench_robustness.py``
makes its variants): each bone moved by a seeded random rigid motion
(mirrored in every other copy: the other ear), sampled with partial volume at
0.08-0.12 mm voxels, blurred, thresholded at 0.4-0.6 and surfaced
stair-stepped or smoothed; the copies have no hand-placed landmarks, so
stage 05 places them by its rules. Every specimen runs every stage of the
cohort (01-05, 06 with the fit of openear-alpha's ``[fit]``, uq, 07) on a
scheduler and N workers of one thread started on 127.0.0.1 with the dask
command line (:func:`pipeline.cluster.loopback_cluster`, what ``make
cohort`` starts), through ``--scheduler`` (:func:`pipeline.cohort.run`),
for N = 1, 2, 4 in turn, each on a fresh out-root.

Printed: per N the seconds to start the cluster, the seconds of the cohort
(wall clock, the cluster already up), its ratio to the 1-worker time and
the speed-up (1-worker time over it), and whether every output file equals
the 1-worker run's byte for byte. The machine's core count is printed
first: on 2 cores, 4 workers cannot be faster than 2 (each stage is one
task of one thread; the uq chunks are the only finer tasks).

Run: ``.venv/bin/python benchmarks/bench_cohort_workers.py [--specimens 8] [--workers 1 2 4] [--work DIR]``
(about 25 minutes on this 2-core machine). The degraded specimens are built
in ``--work`` (a temporary folder by default) before any timing. Today's
numbers: docs/benchmarks.md.
"""

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pipeline import cohort  # noqa: E402
from pipeline.cluster import loopback_cluster  # noqa: E402
from pipeline.mesh import degrade  # noqa: E402
from pipeline.mesh.stl import load_mesh, write_stl  # noqa: E402

SEED = 20261222
SPECIMEN = REPO / "raw_ct" / "openear-alpha"
BONES = ("malleus", "incus", "stapes")
#: The degradations the copies cycle through: voxel edge (mm), point spread (voxels), threshold, surface.
VOXELS_MM = (0.08, 0.10, 0.12)
SIGMAS_VOXELS = (0.5, 1.0)
LEVELS = (0.4, 0.5, 0.6)
#: Fine centres per voxel edge of the partial volume.
SUPERSAMPLE = 4


def specimen_settings():
    """openear-alpha's specimen.toml for a copy: the same species, units, density and [fit]; no landmarks file."""
    text = (SPECIMEN / "specimen.toml").read_text(encoding="utf-8")
    return "# A degraded copy of raw_ct/openear-alpha (benchmarks/bench_cohort_workers.py).\n" + text


def variant_plan(count, seed=SEED):
    """``count - 1`` degraded copies: name, voxel, sigma, level, surface, mirror and the seed of the pose."""
    plan = []
    for k in range(count - 1):
        plan.append(
            {
                "name": f"openear-alpha-degraded-{k + 1}",
                "voxel_mm": VOXELS_MM[k % len(VOXELS_MM)],
                "sigma_voxels": SIGMAS_VOXELS[k % len(SIGMAS_VOXELS)],
                "level": LEVELS[(k // 2) % len(LEVELS)],
                "smooth": k % 3 == 2,
                "mirror": k % 2 == 1,
                "pose_seed": [seed, k],
            }
        )
    return plan


def build_variant(variant, target):
    """The degraded copy's folder: its three bones as STL and its specimen.toml (nothing when it is there)."""
    if (target / "specimen.toml").is_file():
        return target
    tmp = target.with_name(target.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    linear, shift = degrade.random_rigid_motion(np.random.default_rng(variant["pose_seed"]), mirror=variant["mirror"])
    for bone in BONES:
        vertices, faces = load_mesh(SPECIMEN / f"{bone}.stl")[:2]
        moved = degrade.move_mesh(vertices, faces, linear, shift)
        fraction, origin = degrade.partial_volume(*moved, variant["voxel_mm"], SUPERSAMPLE)
        v, f, _ = degrade.degraded_surface(
            fraction, origin, variant["voxel_mm"], variant["sigma_voxels"], variant["level"], smooth=variant["smooth"]
        )
        write_stl(tmp / f"{bone}.stl", v, f)
    (tmp / "specimen.toml").write_text(specimen_settings(), encoding="utf-8")
    tmp.rename(target)
    return target


def build_cohort(work, count):
    """openear-alpha and ``count - 1`` degraded copies under ``work/raw_ct``: their folders."""
    raw = work / "raw_ct"
    raw.mkdir(parents=True, exist_ok=True)
    original = raw / "openear-alpha"
    if not original.is_dir():
        shutil.copytree(SPECIMEN, original)
    roots = [original]
    for variant in variant_plan(count):
        start = time.perf_counter()
        built = (raw / variant["name"] / "specimen.toml").is_file()
        roots.append(build_variant(variant, raw / variant["name"]))
        if not built:
            faces = sum(len(load_mesh(roots[-1] / f"{b}.stl")[1]) for b in BONES)
            print(
                f"built {variant['name']}: h {variant['voxel_mm']} mm, sigma {variant['sigma_voxels']}, "
                f"level {variant['level']}, {'smooth' if variant['smooth'] else 'stair-stepped'}, "
                f"{'mirrored, ' if variant['mirror'] else ''}{faces:,} faces ({time.perf_counter() - start:.1f} s)",
                flush=True,
            )
    return roots


def tree(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(Path(root).rglob("*")) if p.is_file()}


def _raise_exit(signal_number, frame):
    raise SystemExit(128 + signal_number)


def main(argv=None):
    import os
    import signal

    signal.signal(signal.SIGTERM, _raise_exit)  # a kill stops the cluster too (pipeline.cluster.loopback_cluster)

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--specimens", type=int, default=8, help="openear-alpha and this many minus one copies")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    parser.add_argument("--work", type=Path, help="folder for the specimens and the outputs (default: temporary)")
    args = parser.parse_args(argv)
    if args.specimens < 2 or 1 not in args.workers:
        parser.error("give at least 2 specimens and 1 among --workers (the reference)")
    work = args.work or Path(tempfile.mkdtemp(prefix="bench-cohort-"))
    work.mkdir(parents=True, exist_ok=True)
    os.chdir(work)  # the workers start here: the specimens are raw_ct/<name>, as in the project folder
    roots = [root.relative_to(work) for root in build_cohort(work, args.specimens)]
    print(
        f"cohort: {len(roots)} specimens (openear-alpha and {len(roots) - 1} degraded copies) in {work}; "
        f"cores: {os.cpu_count()}; one thread per worker",
        flush=True,
    )
    rows, reference = [], None
    for workers in sorted(args.workers):
        out_root = work / f"outputs-{workers}"
        shutil.rmtree(out_root, ignore_errors=True)
        start = time.perf_counter()
        with loopback_cluster(workers) as cluster:
            started = time.perf_counter() - start
            start = time.perf_counter()
            document = cohort.run(roots, out_root=out_root, scheduler=cluster.address)
            seconds = time.perf_counter() - start
        done = sum(s["status"] == "done" for s in document["specimens"])
        for entry in document["specimens"]:
            if entry["status"] != "done":
                print(f"  {entry['specimen']}: {entry['status']} at {entry['failed_stage']}: {entry['error']}")
        outputs = tree(out_root)
        if workers == 1:
            reference = outputs
        same = "-" if workers == 1 else ("yes" if outputs == reference else "NO")
        rows.append((workers, started, seconds, done, same))
        print(
            f"{workers} worker(s): cluster up in {started:.1f} s, cohort {seconds:.1f} s, {done}/{len(roots)} done",
            flush=True,
        )
    one = next(seconds for workers, _, seconds, _, _ in rows if workers == 1)
    print()
    print("| workers | cluster start (s) | cohort (s) | time / 1 worker | speed-up | done | same bytes as 1 worker |")
    print("|---|---|---|---|---|---|---|")
    for workers, started, seconds, done, same in rows:
        print(
            f"| {workers} | {started:.1f} | {seconds:.1f} | {seconds / one:.2f} | {one / seconds:.2f} | "
            f"{done}/{len(roots)} | {same} |"
        )
    return 0 if all(same in ("-", "yes") for *_, same in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
