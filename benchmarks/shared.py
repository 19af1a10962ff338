"""What the benchmark scripts share: seeded spheres, a random rotation, the best of several timings.

Imported by the scripts beside it (``python benchmarks/bench_*.py`` puts this
folder on ``sys.path``); not a benchmark itself.
"""

import gc
import math
import random
import time

import numpy as np

from pipeline.mesh.degrade import random_rotation

SEED = 20240607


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


def build_sphere(n_faces, rng):
    """Closed, consistently wound unit UV sphere: vertices (m, 3) float64, faces (n, 3) int64."""
    import trimesh

    count, _ = uv_sphere_counts(n_faces)
    mesh = trimesh.creation.uv_sphere(radius=1.0, count=count)
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64) @ random_rotation(rng).T
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    return vertices, faces, count, bool(mesh.is_watertight and mesh.is_winding_consistent)


def best_of(function, repeats=3):
    """Smallest wall-clock time (s) of ``repeats`` calls after a garbage collection, and the last result."""
    best, result = math.inf, None
    for _ in range(repeats):
        gc.collect()
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def announced_sphere(n_faces):
    """Seed everything, build the UV sphere of about ``n_faces`` faces and print what it is; (vertices, faces, rng)."""
    rng = seed_everything()
    vertices, faces, count, closed = build_sphere(n_faces, rng)
    off = (len(faces) - n_faces) / n_faces
    print(
        f"mesh: UV sphere count={count}, {len(faces):,} faces ({off:+.2%} of --faces {n_faces:,}), "
        f"{len(vertices):,} vertices, closed and consistently wound: {closed}"
    )
    if abs(off) > 0.10:
        print("warning: face count more than 10% away from --faces")
    return vertices, faces, rng


def time_once(function):
    """Wall-clock time (s) of one call after a garbage collection, and its result."""
    return best_of(function, 1)
