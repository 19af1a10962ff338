"""Shared fixtures: closed-form solids as meshes, and a CLI runner."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from pipeline.cli import main

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "raw_ct" / "openear-alpha"
GP_SEED = REPO / "raw_ct" / "gp-seed"


def box(extents=(1.0, 1.0, 1.0), center=(0.0, 0.0, 0.0), rotation=None):
    """Closed box mesh (12 triangles), optionally rotated about its centre."""
    mesh = trimesh.creation.box(extents=extents)
    vertices = np.asarray(mesh.vertices, dtype=float)
    if rotation is not None:
        vertices = vertices @ np.asarray(rotation).T
    return vertices + np.asarray(center, dtype=float), np.asarray(mesh.faces, dtype=np.int64)


def unit_tetrahedron():
    """The tetrahedron (0, e_x, e_y, e_z), outward winding."""
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int64)
    return vertices, faces


def icosphere(subdivisions, radius=1.0):
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)


def torus(major, minor, n_major, n_minor):
    """Torus about z with vertices on the surface (an inscribed polyhedron)."""
    u = 2 * np.pi * np.arange(n_major) / n_major
    v = 2 * np.pi * np.arange(n_minor) / n_minor
    uu, vv = np.meshgrid(u, v, indexing="ij")
    ring = major + minor * np.cos(vv)
    vertices = np.stack([ring * np.cos(uu), ring * np.sin(uu), minor * np.sin(vv)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    a = i * n_minor + j
    b = ((i + 1) % n_major) * n_minor + j
    c = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    d = i * n_minor + (j + 1) % n_minor
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return vertices, faces.astype(np.int64)


def punch(vertices, faces, centers, radius):
    """Delete the faces whose centroid lies within ``radius`` of any centre (holes in a convex-ish mesh)."""
    from pipeline.mesh import topology

    centroids = vertices[faces].mean(axis=1)
    distance = np.linalg.norm(centroids[:, None, :] - np.asarray(centers, dtype=float)[None], axis=2)
    return topology.remove_unused_vertices(vertices, faces[(distance > radius).all(axis=1)])


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


class CliResult:
    def __init__(self, status, out, err):
        self.status, self.out, self.err = status, out, err

    def json(self):
        return json.loads(self.out)


@pytest.fixture
def cli(capsys):
    """Run ``python -m pipeline`` in-process: ``cli("massprops", path, "--json")``."""

    def run(*argv):
        status = main([str(a) for a in argv])
        captured = capsys.readouterr()
        return CliResult(status, captured.out, captured.err)

    return run


@pytest.fixture
def warned(caplog):
    """The pipeline's warnings (``logging`` records of :func:`pipeline.core.errors.warn`) since the last call, as text."""

    def read():
        text = "\n".join(record.getMessage() for record in caplog.records if record.name == "pipeline")
        caplog.clear()
        return text

    return read


def run_module(*argv, cwd=None):
    """Run ``python -m pipeline`` in a subprocess (to see exit status and tracebacks)."""
    done = subprocess.run(
        [sys.executable, "-m", "pipeline", *map(str, argv)],
        capture_output=True,
        text=True,
        cwd=cwd or REPO,
    )
    return CliResult(done.returncode, done.stdout, done.stderr)


def one_line_error(result, *fragments):
    assert result.status == 2, (result.out, result.err)
    assert "Traceback" not in result.err
    lines = result.err.strip().splitlines()
    assert len([l for l in lines if l.startswith("error:")]) == 1
    error = next(l for l in lines if l.startswith("error:"))
    for fragment in fragments:
        assert fragment in error, error
    assert result.out == ""
