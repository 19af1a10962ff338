"""The one place that talks to manifold3d: a ``Manifold`` of a triangle mesh, its booleans, and a mesh back.

manifold3d takes its arrays in its own types (float64 vertices, uint64
faces, contiguous) and hands out read-only views; these functions are the
one place that converts, both ways.

manifold3d changed how it refuses a mesh between its major versions: 3.x
builds a ``Manifold`` whose ``status()`` names the problem, 4.x raises
``manifold3d.ManifoldError`` (its ``code`` the same ``manifold3d.Error``) from
the constructor and from a boolean whose result is invalid. Both are turned
here into :class:`ManifoldRefused`, a ``ValueError`` that carries the status
name (``"NotManifold"``, ...), so the callers see one behaviour whatever
version is installed (``tests/test_manifold.py`` drives both).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import manifold3d
import numpy as np

if TYPE_CHECKING:
    from collections.abc import Iterable

    import numpy.typing as npt
    from collections.abc import Callable

#: The status name of a mesh manifold3d accepts.
ACCEPTED = "NoError"

#: What manifold3d 4.x raises for an invalid mesh or result; 3.x has no such class (and raises nothing).
MANIFOLD_ERROR = getattr(manifold3d, "ManifoldError", ())


class ManifoldRefused(ValueError):
    """manifold3d refuses a mesh or a boolean's result; ``status`` is its ``manifold3d.Error`` name."""

    def __init__(self, status: object, what: str = "mesh") -> None:
        self.status = str(status)
        super().__init__(f"manifold3d refuses the {what}: {self.status}")


def _status_name(error: object):
    """The ``manifold3d.Error`` name of a status, or of a 4.x ``ManifoldError``'s ``code``."""
    code = getattr(error, "code", error)
    return getattr(code, "name", None) or str(code).split(".")[-1].replace(" ", "")


def _checked(build: Callable[[], manifold3d.Manifold], what: str):
    """``build()``, a ``Manifold``, or :class:`ManifoldRefused` naming its status (3.x status or 4.x exception)."""
    try:
        solid = build()
        status = _status_name(solid.status())  # 4.x evaluates a lazy boolean here, and may raise
    except MANIFOLD_ERROR as error:  # 4.x
        raise ManifoldRefused(_status_name(error), what) from None
    if status != ACCEPTED:  # 3.x
        raise ManifoldRefused(status, what)
    return solid


def from_mesh(vertices: npt.ArrayLike, faces: npt.ArrayLike, what: str = "mesh") -> manifold3d.Manifold:
    """manifold3d ``Manifold`` of a closed mesh.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (n, 3) int
    what : str
        What the mesh is, for the message.

    Returns
    -------
    manifold3d.Manifold

    Raises
    ------
    ManifoldRefused
        manifold3d does not accept the mesh (not closed, not 2-manifold, non-finite corners, ...).
    """
    mesh = manifold3d.Mesh64(
        vert_properties=np.ascontiguousarray(vertices, dtype=np.float64),
        tri_verts=np.ascontiguousarray(faces, dtype=np.uint64),
    )
    return _checked(lambda: manifold3d.Manifold(mesh), what)


def status(vertices: npt.ArrayLike, faces: npt.ArrayLike) -> str:
    """The ``manifold3d.Error`` name manifold3d gives the mesh: ``"NoError"`` when it accepts it."""
    try:
        from_mesh(vertices, faces)
    except ManifoldRefused as refusal:
        return refusal.status
    return ACCEPTED


def union(solids: Iterable[manifold3d.Manifold]) -> manifold3d.Manifold:
    """The boolean union of ``Manifold`` solids (one batch), or :class:`ManifoldRefused`."""
    return _checked(lambda: manifold3d.Manifold.batch_boolean(list(solids), manifold3d.OpType.Add), "union")


def difference(solid: manifold3d.Manifold, other: manifold3d.Manifold) -> manifold3d.Manifold:
    """``solid`` minus ``other``, or :class:`ManifoldRefused`."""
    return _checked(lambda: solid - other, "difference")


def intersection(solid: manifold3d.Manifold, other: manifold3d.Manifold) -> manifold3d.Manifold:
    """``solid`` intersected with ``other``, or :class:`ManifoldRefused`."""
    return _checked(lambda: solid ^ other, "intersection")


def to_mesh(solid: manifold3d.Manifold) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Vertices (m, 3) float64 and faces (n, 3) int64 of a manifold3d ``Manifold``, as writable copies.

    Copies: manifold3d hands out read-only views, which it refuses as input.
    """
    out = solid.to_mesh64()
    return np.array(out.vert_properties[:, :3], dtype=np.float64), np.array(out.tri_verts, dtype=np.int64)
