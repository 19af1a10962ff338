"""Benchmark: reading an STL file and merging its vertices (stage 01 ingest).

What is measured
----------------
A closed UV sphere of about ``--faces`` triangles (default 2,000,000; the
actual count is printed), turned by a seeded random rotation so that its
coordinates are generic rather than aligned with the axes, is written once as
binary and once as ASCII STL with :func:`pipeline.mesh.stl.write_stl`. On those same
files, in the same run, each reader is timed (wall clock, best of 3 repeats
for binary and of 2 for ASCII, the repeats of the readers interleaved):

* ours:  :func:`pipeline.mesh.stl.read_stl` then :func:`pipeline.mesh.stl.merge_vertices`
  (read + merge; the split between the two is printed too),
* peer:  ``trimesh.load(path)`` with default arguments (reads, then merges
  vertices because ``process=True`` is its default),
* for information only (binary): numpy-stl ``stl.mesh.Mesh.from_file(path)``
  (read only, no merge) and the bare ``numpy.frombuffer`` of the binary
  records after reading the file's bytes.

Targets
-------
* binary: trimesh time / our read+merge time >= 2.5
* ASCII:  trimesh time / our read+merge time >= 2.0

Sanity (printed, not asserted): our merged vertex count and face count
against trimesh's ``len(mesh.vertices)`` and ``len(mesh.faces)``.

This script reports; it is not a test: it exits with status 0 whether or not
a target is met. Run small for a smoke check with ``--faces 200000``.
"""

import argparse
import os
import sys
import tempfile
import time

import numpy as np

from shared import announced_sphere, time_once

TARGETS = {"binary": 2.5, "ascii": 2.0}
REPEATS = {"binary": 3, "ascii": 2}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--faces", type=int, default=2_000_000, help="approximate face count (default 2,000,000)")
    args = parser.parse_args(argv)

    import stl.mesh
    import trimesh

    from pipeline.mesh.stl import BINARY_RECORD, HEADER_BYTES, merge_vertices, read_stl, write_stl

    vertices, faces, rng = announced_sphere(args.faces)

    def ours(path):
        start = time.perf_counter()
        triangles, _ = read_stl(path)
        mid = time.perf_counter()
        merged = merge_vertices(triangles)
        end = time.perf_counter()
        return (mid - start, end - mid), merged

    def bare_frombuffer(path):
        with open(path, "rb") as handle:
            data = handle.read()
        count = int.from_bytes(data[80:84], "little")
        return np.frombuffer(data, dtype=BINARY_RECORD, count=count, offset=HEADER_BYTES)

    results = {}
    with tempfile.TemporaryDirectory(prefix="bench_ingest_") as tmp:
        paths = {"binary": os.path.join(tmp, "sphere_binary.stl"), "ascii": os.path.join(tmp, "sphere_ascii.stl")}
        for fmt, path in paths.items():
            seconds, _ = time_once(lambda: write_stl(path, vertices, faces, binary=(fmt == "binary")))
            print(f"wrote {fmt:6s} STL: {os.path.getsize(path) / 1e6:8.1f} MB in {seconds:6.2f} s")

        for fmt, path in paths.items():
            readers = {
                "ours": lambda: ours(path),
                "trimesh": lambda: trimesh.load(path),
            }
            if fmt == "binary":
                readers["numpy-stl"] = lambda: stl.mesh.Mesh.from_file(path)
                readers["frombuffer"] = lambda: bare_frombuffer(path)
            best = {name: None for name in readers}
            kept = {}
            for _ in range(REPEATS[fmt]):
                for name, reader in readers.items():
                    seconds, value = time_once(reader)
                    if name == "ours":
                        split, value = value
                    if best[name] is None or seconds < best[name][0]:
                        best[name] = (seconds, split if name == "ours" else None)
                    if name in ("ours", "trimesh"):
                        kept[name] = value
                    del value
            (our_v, our_f), peer = kept["ours"], kept["trimesh"]
            results[fmt] = {
                "times": best,
                "vertices": (len(our_v), len(peer.vertices)),
                "faces": (len(our_f), len(peer.faces)),
                "peer_type": type(peer).__name__,
            }
            del kept, our_v, our_f, peer

    def cell(fmt, name, part=None):
        entry = results[fmt]["times"].get(name)
        if entry is None:
            return f"{'n/a':>10s}"
        seconds = entry[0] if part is None else entry[1][part]
        return f"{seconds:10.3f}"

    print()
    print(f"best wall time (s), {REPEATS['binary']} repeats binary, {REPEATS['ascii']} ASCII")
    print(f"{'':44s}{'binary':>10s}{'ascii':>10s}")
    rows = [
        ("ours: read_stl + merge_vertices", "ours", None),
        ("  of which read_stl", "ours", 0),
        ("  of which merge_vertices", "ours", 1),
        ("peer: trimesh.load (reads and merges)", "trimesh", None),
        ("info: numpy-stl Mesh.from_file (no merge)", "numpy-stl", None),
        ("info: read bytes + np.frombuffer", "frombuffer", None),
    ]
    for label, name, part in rows:
        print(f"{label:44s}{cell('binary', name, part)}{cell('ascii', name, part)}")

    print()
    for fmt in ("binary", "ascii"):
        r = results[fmt]
        (ov, tv), (of, tf) = r["vertices"], r["faces"]
        print(
            f"sanity {fmt:6s}: vertices ours {ov:,} trimesh {tv:,} equal {ov == tv}; "
            f"faces ours {of:,} trimesh {tf:,} equal {of == tf}; trimesh.load returned {r['peer_type']}"
        )
    print()
    for fmt in ("binary", "ascii"):
        times = results[fmt]["times"]
        ratio = times["trimesh"][0] / times["ours"][0]
        need = TARGETS[fmt]
        verdict = "PASS" if ratio >= need else "FAIL"
        print(f"target {fmt} read+merge vs trimesh.load: ratio {ratio:.2f} (need >= {need:.2f}) {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
