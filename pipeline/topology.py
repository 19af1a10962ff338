"""Combinatorial structure of a triangle mesh: edges, boundary loops, components.

All functions take ``faces`` as an (n, 3) integer array of vertex indices and
are vectorized over faces; only the walk along boundary loops is a Python loop
over boundary edges, which CT meshes have few of.
"""

import numpy as np
import pandas as pd
from scipy import sparse
from scipy.sparse import csgraph


def directed_edges(faces):
    """Half-edges (3n, 2) in winding order: (a, b), (b, c), (c, a) of each face."""
    faces = np.asarray(faces, dtype=np.int64)
    return faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)


def edge_keys(edges, n_vertices):
    """One int64 per undirected edge (order of the two ends ignored)."""
    low = edges.min(axis=1)
    high = edges.max(axis=1)
    return low * np.int64(n_vertices) + high


def edge_use_counts(faces, n_vertices):
    """For every half-edge, how many faces use its undirected edge.

    Returns
    -------
    (3n,) int64
    """
    keys = edge_keys(directed_edges(faces), n_vertices)
    codes, uniques = pd.factorize(keys)
    return np.bincount(codes, minlength=len(uniques))[codes]


def boundary_half_edges(faces, n_vertices):
    """Half-edges (k, 2) whose edge is used by exactly one face, in winding order."""
    edges = directed_edges(faces)
    return edges[edge_use_counts(faces, n_vertices) == 1]


def nonmanifold_edges(faces, n_vertices):
    """Undirected edges (k, 2) shared by more than two faces."""
    edges = directed_edges(faces)
    many = edge_use_counts(faces, n_vertices) > 2
    keys = edge_keys(edges[many], n_vertices)
    _, first = np.unique(keys, return_index=True)
    return np.sort(edges[many][first], axis=1)


def misoriented_edges(faces, n_vertices):
    """Number of interior edges whose two faces traverse them in the same direction.

    Zero for a consistently wound 2-manifold.
    """
    edges = directed_edges(faces)
    interior = edge_use_counts(faces, n_vertices) == 2
    directed_key = edges[interior, 0] * np.int64(n_vertices) + edges[interior, 1]
    codes, uniques = pd.factorize(directed_key)
    return int((np.bincount(codes, minlength=len(uniques)) > 1).sum())


def boundary_loops(faces, n_vertices):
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
    half = boundary_half_edges(faces, n_vertices)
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


def face_components(faces, n_vertices):
    """Label of the connected component of each face (faces sharing a vertex connect).

    Returns
    -------
    n_components : int
    labels : (n,) int64
        Component of each face, numbered by first appearance.
    """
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


def degenerate_faces(vertices, faces, rtol=1e-12):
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
    tri = np.asarray(vertices, dtype=np.float64)[faces]
    doubled_area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    diagonal = np.linalg.norm(np.ptp(vertices, axis=0)) if len(vertices) else 0.0
    return repeated | (doubled_area <= rtol * diagonal**2)


def euler_characteristic(faces, n_vertices):
    """V - E + F over the vertices that faces use."""
    faces = np.asarray(faces, dtype=np.int64)
    used = np.unique(faces).size
    edges = np.unique(edge_keys(directed_edges(faces), n_vertices)).size
    return int(used - edges + len(faces))
