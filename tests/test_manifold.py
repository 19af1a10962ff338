"""The manifold3d wrapper: one behaviour, a ``ManifoldRefused`` naming the status, under 3.x and 4.x.

manifold3d 3.x returns a ``Manifold`` whose ``status()`` names the problem;
4.x raises ``ManifoldError`` (with the status as ``code``). The installed
version is tested for real; the other version's behaviour is played by a
stand-in ``Manifold`` class, so both paths run whatever is installed.
"""

import manifold3d
import numpy as np
import pytest

from pipeline.mesh import manifold

# A closed, outward tetrahedron (volume 1/6) and the same with one face gone (open: not a manifold).
TETRA_V = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
OPEN_F = TETRA_F[:3]


def test_installed_version_accepts_a_closed_mesh_and_refuses_an_open_one():
    solid = manifold.from_mesh(TETRA_V, TETRA_F)
    assert solid.volume() == pytest.approx(1.0 / 6.0, rel=1e-12)
    assert manifold.status(TETRA_V, TETRA_F) == manifold.ACCEPTED
    with pytest.raises(manifold.ManifoldRefused) as refusal:
        manifold.from_mesh(TETRA_V, OPEN_F, "bone")
    assert refusal.value.status == "NotManifold"
    assert isinstance(refusal.value, ValueError)
    assert str(refusal.value) == "manifold3d refuses the bone: NotManifold"
    assert manifold.status(TETRA_V, OPEN_F) == "NotManifold"


def test_boolean_results_round_trip():
    a = manifold.from_mesh(TETRA_V, TETRA_F)
    b = manifold.from_mesh(TETRA_V + 10.0, TETRA_F)
    union = manifold.union([a, b])
    assert union.volume() == pytest.approx(2.0 / 6.0, rel=1e-12)
    vertices, faces = manifold.to_mesh(manifold.difference(union, b))
    assert vertices.flags.writeable and faces.dtype == np.int64
    assert manifold.from_mesh(vertices, faces).volume() == pytest.approx(1.0 / 6.0, rel=1e-12)


class _Status3x:
    """A 3.x ``Manifold``: built whatever the mesh, its ``status()`` says what is wrong."""

    def __init__(self, mesh):
        self.mesh = mesh

    def status(self):
        return manifold3d.Error.NotManifold


class _Error4x(Exception):
    """A 4.x ``ManifoldError``: the status in ``code``, the message its name."""

    def __init__(self, code):
        self.code = code
        super().__init__(str(code))


class _Raises4x:
    def __init__(self, mesh):
        raise _Error4x(manifold3d.Error.NotManifold)


@pytest.mark.parametrize("fake, error_class", [(_Status3x, ()), (_Raises4x, _Error4x)], ids=["3.x", "4.x"])
def test_both_major_versions_give_the_same_refusal(monkeypatch, fake, error_class):
    monkeypatch.setattr(manifold.manifold3d, "Manifold", fake)
    monkeypatch.setattr(manifold, "MANIFOLD_ERROR", error_class)
    with pytest.raises(manifold.ManifoldRefused) as refusal:
        manifold.from_mesh(TETRA_V, TETRA_F, "repaired mesh")
    assert refusal.value.status == "NotManifold"
    assert manifold.status(TETRA_V, TETRA_F) == "NotManifold"
