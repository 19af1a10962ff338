"""Combinatorial structure of a triangle mesh: edges, boundary loops, components.

All functions take ``faces`` as an (n, 3) integer array of vertex indices and
are vectorized over faces; only the walk along boundary loops is a Python loop
over boundary edges, which CT meshes have few of.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import triangles
from ..core.specimen import FACES_MAX

if TYPE_CHECKING:
    import numpy.typing as npt
    from scipy import sparse

# pandas and scipy.sparse are imported where they are used: together they are
# 0.3 s of the 0.5 s that `python -m pipeline` takes to start, and the model,
# summary and analyze commands never need them.


def directed_edges(faces: npt.ArrayLike) -> npt.NDArray[np.int64]:
    """Half-edges (3n, 2) in winding order: (a, b), (b, c), (c, a) of each face."""
    faces = np.asarray(faces, dtype=np.int64)
    # Column copies, not a fancy index of the columns: 2-3 times faster on 1M faces.
    edges = np.empty((len(faces), 3, 2), dtype=np.int64)
    edges[:, :, 0] = faces
    edges[:, :2, 1] = faces[:, 1:]
    edges[:, 2, 1] = faces[:, 0]
    return edges.reshape(-1, 2)


def edge_keys(edges: npt.ArrayLike, n_vertices: int) -> npt.NDArray[np.int64]:
    """One int64 per undirected edge (order of the two ends ignored)."""
    # Element-wise minimum and maximum of the two columns: a reduction along
    # an axis of length 2 costs 10 times as much (0.2 s on 3M half-edges).
    start, end = edges[:, 0], edges[:, 1]
    return np.minimum(start, end) * np.int64(n_vertices) + np.maximum(start, end)


class EdgeTable:
    """Every half-edge of a mesh with the use count and winding of its edge.

    Computed with one hash pass over the 3n half-edges and shared by the
    queries below, which a report or a closedness check asks together.

    Attributes
    ----------
    half_edges : (3n, 2) int64
        (a, b), (b, c), (c, a) of each face.
    uses : (3n,) int64
        Number of faces using the undirected edge of each half-edge.
    unbalanced : (3n,) bool
        The edge is not traversed equally often in both directions (two faces
        that wind the same way across it).
    """

    def __init__(self, faces: npt.ArrayLike, n_vertices: int) -> None:
        import pandas as pd  # lazy: pandas (docs/design.md, Import costs)

        self.half_edges = directed_edges(faces)
        codes, uniques = pd.factorize(edge_keys(self.half_edges, n_vertices))
        n_edges = len(uniques)
        self.uses = np.bincount(codes, minlength=n_edges)[codes]
        # +1 for a half-edge running from the lower to the higher index, -1
        # otherwise: a consistently wound interior edge sums to zero.
        direction = np.where(self.half_edges[:, 0] < self.half_edges[:, 1], 1.0, -1.0)
        balance = np.bincount(codes, weights=direction, minlength=n_edges)
        self.unbalanced = (balance != 0)[codes]
        self.codes = codes
        self.n_edges = n_edges


def edge_use_counts(faces: npt.ArrayLike, n_vertices: int) -> npt.NDArray[np.int64]:
    """For every half-edge, how many faces use its undirected edge (3n,)."""
    return EdgeTable(faces, n_vertices).uses


def boundary_half_edges(faces: npt.ArrayLike, n_vertices: int, table: EdgeTable | None = None) -> npt.NDArray[np.int64]:
    """Half-edges (k, 2) whose edge is used by exactly one face, in winding order."""
    if table is not None:
        return table.half_edges[table.uses == 1]
    # Without a table at hand, the keys that occur once are found by a sort
    # (the same half-edges, 3-4 times faster than the hash pass of EdgeTable:
    # 0.1 s against 0.4 s on 3M half-edges).
    half = directed_edges(faces)
    keys = edge_keys(half, n_vertices)
    ordered = np.sort(keys)
    repeated = ordered[1:] == ordered[:-1]
    once = np.ones(len(ordered), dtype=bool)
    once[1:] &= ~repeated
    once[:-1] &= ~repeated
    single = ordered[once]
    if not len(single):
        return half[:0]
    where = np.minimum(np.searchsorted(single, keys), len(single) - 1)
    return half[single[where] == keys]


def nonmanifold_edges(faces: npt.ArrayLike, n_vertices: int, table: EdgeTable | None = None) -> npt.NDArray[np.int64]:
    """Undirected edges (k, 2) shared by more than two faces."""
    table = table or EdgeTable(faces, n_vertices)
    many = np.flatnonzero(table.uses > 2)
    _, first = np.unique(table.codes[many], return_index=True)
    return np.sort(table.half_edges[many[first]], axis=1)


def misoriented_edges(faces: npt.ArrayLike, n_vertices: int, table: EdgeTable | None = None) -> int:
    """Number of two-face edges whose faces traverse them in the same direction.

    Zero for a consistently wound 2-manifold.
    """
    table = table or EdgeTable(faces, n_vertices)
    # Each such edge has two half-edges in the table.
    return int(((table.uses == 2) & table.unbalanced).sum() // 2)


def boundary_loops(
    faces: npt.ArrayLike, n_vertices: int, table: EdgeTable | None = None
) -> list[npt.NDArray[np.int64]]:
    """Closed chains of boundary vertices, each in the winding direction.

    Where a vertex lies on several loops (two holes touching at a corner) the
    walk takes the outgoing boundary edges in the order they appear, so each
    edge belongs to exactly one loop.

    Returns
    -------
    list of (k,) int64
        Vertex indices of each loop (first vertex not repeated at the end),
        longest loop first.
    """
    half = boundary_half_edges(faces, n_vertices, table)
    outgoing = {}
    for index, start in enumerate(half[:, 0].tolist()):
        outgoing.setdefault(start, []).append(index)
    used = np.zeros(len(half), dtype=bool)
    loops = []
    for seed in range(len(half)):
        if used[seed]:
            continue
        loop, edge = [], seed
        while not used[edge]:
            used[edge] = True
            loop.append(int(half[edge, 0]))
            candidates = [e for e in outgoing.get(int(half[edge, 1]), ()) if not used[e]]
            if not candidates:
                break
            edge = candidates[0]
        loops.append(np.array(loop, dtype=np.int64))
    loops.sort(key=len, reverse=True)
    return loops


def face_components(faces: npt.ArrayLike, n_vertices: int) -> tuple[int, npt.NDArray[np.int64]]:
    """Label of the connected component of each face (faces sharing a vertex connect).

    Returns
    -------
    n_components : int
    labels : (n,) int64
        Component of each face, numbered by first appearance.
    """
    # lazy: pandas, scipy.sparse (docs/design.md, Import costs)
    import pandas as pd
    from scipy import sparse
    from scipy.sparse import csgraph

    faces = np.asarray(faces, dtype=np.int64)
    rows = np.repeat(np.arange(len(faces)), 3)
    incidence = sparse.coo_matrix(
        (np.ones(rows.size, dtype=np.int8), (faces.ravel(), rows)), shape=(n_vertices, len(faces))
    ).tocsr()
    # Vertices joined through faces: the bipartite graph of vertices and faces.
    graph = sparse.bmat([[None, incidence], [incidence.T, None]], format="csr")
    _, labels = csgraph.connected_components(graph, directed=False)
    face_labels = labels[n_vertices:]
    codes, uniques = pd.factorize(face_labels)
    return len(uniques), codes.astype(np.int64)


def degenerate_faces(vertices: npt.ArrayLike, faces: npt.ArrayLike, rtol: float = 1e-12) -> npt.NDArray[np.bool_]:
    """Mask of faces with a repeated vertex or (relative to the mesh size) zero area.

    Parameters
    ----------
    vertices : (m, 3) float
    faces : (n, 3) int
    rtol : float
        A face is degenerate when twice its area is below ``rtol * L**2``,
        with L the bounding-box diagonal.
    """
    faces = np.asarray(faces)
    repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])
    doubled_area = 2.0 * triangles.area(np.asarray(vertices, dtype=np.float64)[faces])
    diagonal = np.linalg.norm(np.ptp(vertices, axis=0)) if len(vertices) else 0.0
    return repeated | (doubled_area <= rtol * diagonal**2)


def used_vertices(faces: npt.ArrayLike, n_vertices: int) -> npt.NDArray[np.bool_]:
    """Mask (m,) of the vertices that some face uses."""
    used = np.zeros(n_vertices, dtype=bool)
    used[np.asarray(faces).ravel()] = True
    return used


def euler_characteristic(faces: npt.ArrayLike, n_vertices: int, table: EdgeTable | None = None) -> int:
    """V - E + F over the vertices that faces use."""
    table = table or EdgeTable(faces, n_vertices)
    return int(used_vertices(faces, n_vertices).sum() - table.n_edges + len(faces))


def remove_unused_vertices(
    vertices: npt.ArrayLike, faces: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Drop vertices no face uses and renumber the faces, keeping vertex order.

    Returns
    -------
    vertices : (k, 3) float
    faces : (n, 3) int64
    """
    faces = np.asarray(faces, dtype=np.int64)
    used = used_vertices(faces, len(vertices))
    new_index = np.cumsum(used) - 1
    return np.asarray(vertices)[used], new_index[faces]


def edge_mates(table: EdgeTable) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Pairs (k,), (k,) of half-edges on the same undirected edge, consecutive in edge order."""
    order = np.argsort(table.codes, kind="stable")
    codes = table.codes[order]
    same = codes[1:] == codes[:-1]
    return order[:-1][same], order[1:][same]


def face_adjacency(faces: npt.ArrayLike, n_vertices: int) -> sparse.csr_matrix:
    """Faces that share an edge, as a symmetric sparse matrix.

    Parameters
    ----------
    faces : (n, 3) int
    n_vertices : int

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix of int8
        Entry (f, g) is 1 when faces f and g share an edge (every pair of
        faces on an edge, should an edge have more than two).
    """
    from scipy import sparse  # lazy: scipy.sparse (docs/design.md, Import costs)

    first, second = edge_mates(EdgeTable(faces, n_vertices))
    f, g = first // 3, second // 3
    data = np.ones(2 * len(f), dtype=np.int8)
    n = len(faces)
    return sparse.csr_matrix((data, (np.r_[f, g], np.r_[g, f])), shape=(n, n))


def corner_fans(faces: npt.ArrayLike, n_vertices: int, manifold_edges_only: bool = False) -> npt.NDArray[np.int32]:
    """Label of the fan of each face corner: corners of one vertex joined through shared edges.

    Corner 3f + k is vertex ``faces[f, k]``. Two faces on an edge join, at
    each end of the edge, their two corners there. A vertex of a 2-manifold
    has one fan; where two sheets touch it has more.

    Parameters
    ----------
    faces : (n, 3) int
    n_vertices : int
    manifold_edges_only : bool
        Join only through edges that exactly two faces use (so that a
        non-manifold edge separates the sheets that meet on it); otherwise
        through every pair of consecutive faces on an edge.

    Returns
    -------
    (3n,) int
        Component label of each corner.
    """
    # lazy: scipy.sparse (docs/design.md, Import costs)
    from scipy import sparse
    from scipy.sparse import csgraph

    faces = np.asarray(faces, dtype=np.int64)
    table = EdgeTable(faces, n_vertices)
    first, second = edge_mates(table)
    if manifold_edges_only:
        keep = table.uses[first] == 2
        first, second = first[keep], second[keep]

    # Half-edge 3f + k runs from corner 3f + k to corner 3f + (k + 1) % 3.

    def ends(half: npt.NDArray[np.int64]):
        return half, 3 * (half // 3) + (half % 3 + 1) % 3

    start1, end1 = ends(first)
    start2, end2 = ends(second)
    corner_vertex = faces.ravel()
    opposite = corner_vertex[start1] == corner_vertex[end2]
    rows = np.r_[start1, end1]
    cols = np.r_[np.where(opposite, end2, start2), np.where(opposite, start2, end2)]
    n = len(corner_vertex)
    graph = sparse.csr_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))
    return csgraph.connected_components(graph, directed=False)[1]


def vertex_fans(faces: npt.ArrayLike, n_vertices: int) -> npt.NDArray[np.int64]:
    """Number of fans (edge-connected groups of incident faces) around each vertex.

    A vertex of a 2-manifold, with or without boundary, has one fan; a vertex
    where two sheets or two corners of one sheet touch (a pinch) has more.
    Edge-based checks (:func:`nonmanifold_edges`) do not see pinches, and a
    boundary loop through a pinch is not a simple curve.

    Returns
    -------
    (n_vertices,) int64
        0 for a vertex no face uses.
    """
    import pandas as pd  # lazy: pandas (docs/design.md, Import costs)

    faces = np.asarray(faces, dtype=np.int64)
    labels = corner_fans(faces, n_vertices)
    n = 3 * len(faces)
    pairs = pd.unique(faces.ravel() * np.int64(n) + labels)
    return np.bincount(pairs // n, minlength=n_vertices).astype(np.int64)


def require_faces_within(faces: npt.ArrayLike, limit: int | None = None) -> None:
    """Refuse a mesh of more than ``limit`` faces (default :data:`FACES_MAX`: the time and memory budget of
    repair and layers)."""
    limit = FACES_MAX if limit is None else limit
    if len(faces) > limit:
        raise ValueError(
            f"{len(faces):,} faces, more than the {limit:,} that repair and layers take "
            "(docs/errors.md, Limits): decimate first (stage 02, [decimate] target_faces)"
        )
