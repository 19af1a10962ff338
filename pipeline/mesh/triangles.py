"""Functions on arrays of triangles (after trimesh's ``triangles.py``).

Every function takes the corners of n triangles as one (n, 3, 3) float array,
``triangles[i, k]`` the k-th corner of triangle i (``vertices[faces]``), in
any consistent length unit L, and is vectorized over the triangles. The
right-hand rule orients them: corners counter-clockwise seen from the side
the normal points to.

One kernel each for the cross product of the edges from the first corner,
the areas and the unit normals, so that every module that needs them gets
the same numbers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import numpy.typing as npt


def cross(triangles: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Cross product of the two edges from the first corner of each triangle.

    Parameters
    ----------
    triangles : (n, 3, 3) float
        Corners, L.

    Returns
    -------
    (n, 3) float
        ``(b - a) x (c - a)``, L^2: along the normal, with length twice the
        area; NaN or infinite for non-finite corners, without a warning (the
        readers refuse such files in one line; a writer still writes them).
    """
    triangles = np.asarray(triangles)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])


def area(
    triangles: npt.ArrayLike | None = None, crosses: npt.ArrayLike | None = None, sum: bool = False
) -> npt.NDArray[np.float64] | float:
    """Area of each triangle, or their total.

    Parameters
    ----------
    triangles : (n, 3, 3) float, optional
        Corners, L.
    crosses : (n, 3) float, optional
        :func:`cross` of the triangles, if already computed (then
        ``triangles`` is not used).
    sum : bool
        Return the total instead of the areas.

    Returns
    -------
    (n,) float or float
        L^2. The total is taken from the square roots of the row dot products
        (three times faster than the norm on 1M faces); it may differ from
        ``area(...).sum()`` in the last bit.
    """
    if crosses is None:
        crosses = cross(triangles)
    if sum:
        return 0.5 * float(np.sqrt(np.einsum("ij,ij->i", crosses, crosses)).sum())
    return 0.5 * np.linalg.norm(crosses, axis=1)


def normals(triangles: npt.ArrayLike | None = None, crosses: npt.ArrayLike | None = None) -> npt.NDArray[np.float64]:
    """Unit normal of each triangle by the right-hand rule.

    Parameters
    ----------
    triangles : (n, 3, 3) float, optional
        Corners, L.
    crosses : (n, 3) float, optional
        :func:`cross` of the triangles, if already computed (then
        ``triangles`` is not used).

    Returns
    -------
    (n, 3) float
        Unit vectors (dimensionless); zero for a degenerate triangle (zero
        area, or non-finite corners).
    """
    if crosses is None:
        crosses = cross(triangles)
    with np.errstate(invalid="ignore", over="ignore"):
        length = np.linalg.norm(crosses, axis=1, keepdims=True)
        return np.divide(crosses, length, out=np.zeros_like(crosses), where=length > 0)


def centroid(triangles: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Centroid (n, 3) of each triangle, L: the mean of its corners."""
    return np.asarray(triangles).mean(axis=1)
