"""A scan's degradations of a closed bone mesh: pose, partial volume, blur, threshold, a filled foramen.

What a clinical or cone-beam CT makes of an ossicle, deterministically, from
a closed source mesh (the robustness benchmark,
``benchmarks/bench_robustness.py``, and its documentation,
``docs/robustness.md``):

1. :func:`random_rigid_motion` and :func:`move_mesh` put the bone in a
   random pose in the scanner (optionally mirrored: the other ear), before
   it is sampled, so that the voxel lattice meets the anatomy at a random
   angle and phase;
2. :func:`partial_volume` gives each voxel of edge ``h`` the fraction of it
   that is bone, by counting the inside centres of a ``s x s x s``
   supersampling grid (the exact parity voxelizer of
   :mod:`pipeline.mesh.voxels`, the one :mod:`pipeline.mesh.ct_like` uses);
   every bone of a specimen is sampled on the same lattice;
3. :func:`blur` is the scanner's point spread: a Gaussian of ``sigma``
   voxels on the fraction;
4. thresholding (``field > level``) is the segmentation, a label map;
   a segmentation whose stapes has its obturator foramen filled (as users
   often fill it) is made from the source mesh before step 1 by
   :func:`filled_in_plane` (a film spanning the ring of footplate, crura
   and head, :func:`fill_between`);
5. :func:`scan_surface` is the surface a user exports: the stair-stepped
   marching-cubes surface of the label map (what stage 01 makes of a label
   map, :func:`pipeline.mesh.voxels.surface_from_voxels`), or a smoothed
   one (marching cubes of the label map blurred by one voxel, like a
   3D Slicer model export with smoothing).

Units are mm; ``h`` is the voxel edge. Points move as ``p' = p @ L.T + t``
with ``L`` (3, 3) orthogonal (``det L = -1`` for a mirror) and ``t`` (3,).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import massprops
from .voxels import GRID_OFFSET, make_well_composed, surface_from_voxels, voxelize
from skimage import measure

if TYPE_CHECKING:
    import numpy.typing as npt

#: The mirror composed with a rotation for a mirrored pose (any reflection will do; this one flips x).
MIRROR = np.diag([-1.0, 1.0, 1.0])


# --- 1. pose --------------------------------------------------------------------------


def random_rotation(rng: np.random.Generator) -> npt.NDArray[np.float64]:
    """A uniformly random rotation (3, 3): QR of a Gaussian matrix, signs fixed, det +1."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def random_rigid_motion(
    rng: np.random.Generator, mirror: bool = False, shift_mm: float = 10.0
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """A random pose: ``L`` (3, 3), a uniform rotation (times :data:`MIRROR` first when mirrored), and ``t`` (3,) mm.

    Parameters
    ----------
    rng : numpy.random.Generator
    mirror : bool
        Compose with a reflection (``det L = -1``): a left ear from a right one.
    shift_mm : float
        Each component of ``t`` is uniform in [-shift_mm, shift_mm].
    """
    rotation = random_rotation(rng)
    shift = rng.uniform(-shift_mm, shift_mm, size=3)
    return (rotation @ MIRROR if mirror else rotation), shift


def move_points(points_mm: npt.ArrayLike, linear: npt.ArrayLike, shift_mm: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Points (..., 3) moved: ``p @ L.T + t``."""
    return np.asarray(points_mm, dtype=np.float64) @ np.asarray(linear, dtype=np.float64).T + np.asarray(shift_mm)


def move_direction(direction: npt.ArrayLike, linear: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """A direction (..., 3) moved by ``L`` (no shift)."""
    return np.asarray(direction, dtype=np.float64) @ np.asarray(linear, dtype=np.float64).T


def move_mesh(
    vertices_mm: npt.ArrayLike, faces: npt.ArrayLike, linear: npt.ArrayLike, shift_mm: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """A mesh moved; faces reversed under a mirror, so outward stays outward.

    Returns
    -------
    vertices_mm : (m, 3) float64
    faces : (n, 3) int64
    """
    faces = np.asarray(faces, dtype=np.int64)
    if np.linalg.det(linear) < 0:
        faces = faces[:, ::-1].copy()
    return move_points(vertices_mm, linear, shift_mm), faces


# --- 2. partial volume ----------------------------------------------------------------


def partial_volume(
    vertices_mm: npt.ArrayLike, faces: npt.ArrayLike, voxel_mm: float, supersample: int
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float64]]:
    """Bone fraction of each voxel of edge ``h``, from ``supersample**3`` inside tests per voxel.

    The mesh is voxelized at ``h / s`` (:func:`pipeline.mesh.voxels.voxelize`,
    exact parity at the fine centres), and the fine voxels are summed in
    blocks of ``s x s x s``. The blocks are aligned on a lattice that
    depends only on ``h`` and ``s``, not on the mesh, so several bones
    sampled with the same ``h`` and ``s`` share one voxel lattice (as the
    labels of one scan do). The total fraction times ``h**3`` is the fine
    count times ``(h/s)**3``, an unbiased estimate of the volume.

    Parameters
    ----------
    vertices_mm : (m, 3) float
        A closed mesh.
    faces : (n, 3) int
    voxel_mm : float
        The scan's voxel edge h, mm.
    supersample : int
        s >= 1: fine centres per voxel edge.

    Returns
    -------
    fraction : (nx, ny, nz) float32
        In [0, 1], with at least one empty layer on every side.
    origin_mm : (3,) float64
        Centre of voxel [0, 0, 0].
    """
    s = int(supersample)
    if s < 1:
        raise ValueError(f"supersample must be a positive integer, got {supersample}")
    if not voxel_mm > 0:
        raise ValueError(f"voxel edge must be positive, got {voxel_mm}")
    fine_mm = voxel_mm / s
    occupancy, fine_origin = voxelize(vertices_mm, faces, fine_mm)
    # The fine grid's first centre sits at (g0 + GRID_OFFSET) * fine_mm with g0 an integer:
    # pad in front so that blocks start at multiples of s.
    g0 = np.round(fine_origin / fine_mm - GRID_OFFSET).astype(np.int64)
    front = np.mod(g0, s)
    back = (-(np.array(occupancy.shape) + front)) % s
    occupancy = np.pad(occupancy, [(int(a), int(b)) for a, b in zip(front, back)])
    nx, ny, nz = (np.array(occupancy.shape) // s).tolist()
    counts = occupancy.reshape(nx, s, ny, s, nz, s).sum(axis=(1, 3, 5), dtype=np.int32)
    fraction = np.pad(counts.astype(np.float32) / np.float32(s**3), 1)
    start = g0 - front - s  # fine index of the first fine centre of voxel [0, 0, 0] (after the pad of 1)
    origin = (start + GRID_OFFSET + (s - 1) / 2.0) * fine_mm
    return fraction, origin


# --- 3-4. blur, threshold, foramen ------------------------------------------------------


def blur(fraction: npt.ArrayLike, sigma_voxels: float) -> tuple[npt.NDArray[np.float32], int]:
    """The scanner's point spread: a Gaussian of ``sigma_voxels`` voxels, zero outside.

    The field is first padded by ``ceil(4 sigma) + 1`` empty layers so that
    nothing spreads off the grid; returns the padded field and that pad.
    """
    from scipy import ndimage  # lazy: scipy.ndimage (docs/design.md, Import costs)

    pad = int(np.ceil(4 * sigma_voxels)) + 1
    field = np.pad(np.asarray(fraction, dtype=np.float32), pad)
    if sigma_voxels > 0:
        field = ndimage.gaussian_filter(field, sigma_voxels, mode="constant", cval=0.0, truncate=4.0)
    return field, pad


def fill_between(occupancy: npt.ArrayLike, half_thickness_voxels: float, axis: int = 2) -> npt.NDArray[np.bool_]:
    """A film across the openings a ring of bone encloses seen along ``axis``: a filled foramen.

    Seen along the normal of its crura's plane, a stapes is a ring (footplate,
    two crura, head) around the obturator foramen, but the ring is not flat:
    no single slice closes round the foramen, so a slice-wise fill finds no
    hole, and a 3D closing with a ball too big to pass the opening fills
    every other concavity too. Here the opening is the hole of the
    projection along ``axis`` (the background it encloses), and it is
    spanned by a film: the middle height of the bone's columns on the ring
    is carried into the opening by Laplace's equation (a soap film's shape,
    exact sparse solve), and the voxels within ``half_thickness_voxels`` of
    that middle are set (a plate as thick as a crus, so that the filled
    foramen stays filled at the voxels of a scan).

    Parameters
    ----------
    occupancy : (nx, ny, nz) bool
    half_thickness_voxels : float
        Half the film's thickness, voxels (at least half a voxel is used).
    axis : int
        The direction the ring is seen along.

    Returns
    -------
    (nx, ny, nz) bool
        Contains ``occupancy``; equal to it when the projection has no hole.
    """
    # lazy: scipy.ndimage, scipy.sparse (docs/design.md, Import costs)
    from scipy import ndimage, sparse
    from scipy.sparse.linalg import spsolve

    occ = np.moveaxis(np.asarray(occupancy, dtype=bool), axis, 2)
    seen = occ.any(axis=2)
    hole = ndimage.binary_fill_holes(seen) & ~seen
    if not hole.any():
        return np.asarray(occupancy, dtype=bool).copy()
    height = np.arange(occ.shape[2], dtype=np.float64)
    count = occ.sum(axis=2)
    middle = np.where(seen, (occ * height).sum(axis=2) / np.maximum(count, 1), 0.0)
    # The 4-neighbour Laplacian on the hole's pixels; neighbours on the ring are the boundary values
    # (every neighbour of a hole pixel is in the hole or on the ring, which encloses it).
    index = -np.ones(hole.shape, dtype=np.int64)
    cells = np.argwhere(hole)
    index[tuple(cells.T)] = np.arange(len(cells))
    rows, cols, rhs = [np.arange(len(cells))], [np.arange(len(cells))], np.zeros(len(cells))
    values = [np.full(len(cells), 4.0)]
    for step in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        neighbour = cells + step
        inner = index[tuple(neighbour.T)]
        known = inner < 0
        rows.append(np.flatnonzero(~known))
        cols.append(inner[~known])
        values.append(-np.ones((~known).sum()))
        np.add.at(rhs, np.flatnonzero(known), middle[tuple(neighbour[known].T)])
    laplacian = sparse.csr_matrix(
        (np.concatenate(values), (np.concatenate(rows), np.concatenate(cols))), shape=(len(cells), len(cells))
    )
    film = spsolve(laplacian.tocsc(), rhs)
    filled = occ.copy()
    inside = np.abs(height[None, :] - film[:, None]) <= max(float(half_thickness_voxels), 0.5)
    filled[cells[:, 0], cells[:, 1]] |= inside
    return np.moveaxis(filled, 2, axis)


def filled_in_plane(
    vertices_mm: npt.ArrayLike, faces: npt.ArrayLike, normal: npt.ArrayLike, voxel_mm: float, half_thickness_mm: float
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """A closed mesh with the openings it encloses seen along ``normal`` filled (a filled foramen).

    The mesh is turned so that ``normal`` is the z axis, voxelized at
    ``voxel_mm`` (:func:`pipeline.mesh.voxels.voxelize`), its openings seen
    along z spanned by a film (:func:`fill_between`), surfaced by marching cubes
    (:func:`pipeline.mesh.voxels.surface_from_voxels`; cavities the film
    closes against a thin rim are filled) and turned back.

    Parameters
    ----------
    vertices_mm : (m, 3) float
    faces : (n, 3) int
    normal : (3,) float
        Normal of the plane the holes lie in (for a stapes, that of its
        crura: the model frame's z).
    voxel_mm : float
    half_thickness_mm : float
        Half the film's thickness, mm.

    Returns
    -------
    vertices_mm : (k, 3) float64
    faces : (l, 3) int64
        Closed, outward, stair-stepped at ``voxel_mm``.
    """
    normal = np.asarray(normal, dtype=np.float64)
    normal = normal / np.linalg.norm(normal)
    helper = np.eye(3)[np.argmin(np.abs(normal))]
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u)
    turn = np.stack([u, np.cross(normal, u), normal])  # rows: the new x, y, z; det +1
    occupancy, origin = voxelize(np.asarray(vertices_mm, dtype=np.float64) @ turn.T, faces, voxel_mm)
    from scipy import ndimage  # lazy: scipy.ndimage (docs/design.md, Import costs)

    filled, _ = make_well_composed(fill_between(occupancy, half_thickness_mm / voxel_mm, 2))
    # Voxels the film and the bone enclose together (where the film meets a thin rim) are no cavity of the bone.
    vertices, new_faces = surface_from_voxels(ndimage.binary_fill_holes(filled), origin, voxel_mm)
    return vertices @ turn, new_faces


# --- 5. surface -------------------------------------------------------------------------


#: Blur (voxels) of the label map before the smoothed surface's marching cubes.
SMOOTH_SIGMA_VOXELS = 1.0


def scan_surface(
    mask: npt.ArrayLike, origin_mm: npt.ArrayLike, voxel_mm: float, smooth: bool = False
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """The surface of a label map: stair-stepped (as stage 01 makes it) or smoothed.

    Parameters
    ----------
    mask : (nx, ny, nz) bool
        Voxel ``[i, j, k]`` centred at ``origin_mm + h (i, j, k)``.
    origin_mm : (3,) float
    voxel_mm : float
    smooth : bool
        False: :func:`pipeline.mesh.voxels.surface_from_voxels` (marching
        cubes of the 0/1 mask at 0.5, well-composed first: a closed
        2-manifold). True: marching cubes at 0.5 of the mask blurred by
        :data:`SMOOTH_SIGMA_VOXELS` (a rounded surface, as a smoothed model
        export; possibly with a few non-manifold spots, which stage 03
        repairs).

    Returns
    -------
    vertices_mm : (m, 3) float64
    faces : (n, 3) int64
        Outward (positive signed volume).
    """
    if not smooth:
        return surface_from_voxels(mask, origin_mm, voxel_mm)
    field, pad = blur(np.asarray(mask, dtype=np.float32), SMOOTH_SIGMA_VOXELS)
    if not (field > 0.5).any():
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    index, faces, _, _ = measure.marching_cubes(field, level=0.5, allow_degenerate=False)
    vertices = np.asarray(origin_mm, dtype=np.float64) + (index.astype(np.float64) - pad) * voxel_mm
    faces = faces.astype(np.int64)
    volume, _, _ = massprops.volume_integrals(vertices, faces, vertices.mean(axis=0))
    if volume < 0:
        faces = faces[:, ::-1].copy()
    return vertices, faces


def degraded_surface(
    fraction: npt.ArrayLike,
    origin_mm: npt.ArrayLike,
    voxel_mm: float,
    sigma_voxels: float,
    level: float,
    smooth: bool = False,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], int]:
    """Steps 3-5 for one bone: blur, threshold at ``level``, surface.

    Parameters
    ----------
    fraction : (nx, ny, nz) float
        :func:`partial_volume`.
    origin_mm : (3,) float
    voxel_mm : float
    sigma_voxels : float
        Gaussian point spread, voxels.
    level : float
        Threshold of the segmentation, in bone fraction (0.5: the half-way level).
    smooth : bool
        See :func:`scan_surface`.

    Returns
    -------
    vertices_mm : (m, 3) float64
    faces : (n, 3) int64
        Empty when nothing exceeds the threshold.
    voxels : int
        Voxels in the label.
    """
    field, pad = blur(fraction, sigma_voxels)
    mask = field > level
    origin = np.asarray(origin_mm, dtype=np.float64) - pad * voxel_mm
    vertices, faces = scan_surface(mask, origin, voxel_mm, smooth)
    return vertices, faces, int(mask.sum())
