"""The anatomy of stage 05 on degraded copies of openear-alpha: how far the piston axis, the umbo and the side move.

Each variant: every bone voxelized at h with partial volume (a finer (0.025 mm)
binary grid averaged into h voxels), blurred (Gaussian, sigma = 0.5 voxel),
thresholded at 0.5 by marching cubes (skimage), optionally decimated with
fast_simplification (the stapes to ``--stapes-faces``, or every bone to
``--all-faces``), optionally the stapes' obturator foramen
filled (``--fill R``: the h-voxel mask closed by a ball of radius R mm before
blurring; R = 0.8 closes it at h >= 0.2 mm), then moved by a
seeded random rigid motion, mirrored in every other variant. Measured against
the undegraded meshes' own estimates carried by the same motion:

* ``y_deg``: the frame's y (footplate normal) to the reference y;
* ``axis_deg``: the head -> far-end axis to the reference's;
* ``umbo_mm``: KH7 to the reference KH7;
* ``side``: right when the decided side is the reference's mirrored as the variant is;
* the disagreement reasons of :func:`pipeline.anatomy.agreement.frame_credibility`.

Run: ``.venv/bin/python benchmarks/bench_anatomy_degraded.py [--voxels 0.05 0.1 ...]``.
OpenEar ALPHA meshes: CC BY 4.0 (raw_ct/openear-alpha/README.md).
"""

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pipeline.anatomy import agreement, chain, landmark_rules  # noqa: E402
import fast_simplification  # noqa: E402

from pipeline.mesh import voxels  # noqa: E402
from pipeline.mesh.stl import load_mesh  # noqa: E402

BONES = ("malleus", "incus", "stapes")


def degraded(vertices, faces, h, fill_mm=0.0, fine_mm=0.025):
    """Partial-volume voxelization at h, blur, marching cubes at 0.5 (mm)."""
    from scipy import ndimage
    from skimage import measure

    refine = max(2, int(round(h / fine_mm)))
    fine = h / refine
    occupancy, origin = voxels.voxelize(vertices, faces, fine)
    pad = [(0, (-n) % refine) for n in occupancy.shape]
    occupancy = np.pad(occupancy, pad)
    shape = [n // refine for n in occupancy.shape]
    fraction = occupancy.reshape(shape[0], refine, shape[1], refine, shape[2], refine).mean(axis=(1, 3, 5))
    if fill_mm > 0:  # the obturator foramen filled: the solid closed by a ball, at the voxel size h
        r = max(1, int(round(fill_mm / h)))
        grid = np.arange(-r, r + 1) ** 2
        ball = np.add.outer(np.add.outer(grid, grid), grid) <= r * r
        closed = ndimage.binary_closing(np.pad(fraction > 0.5, r), structure=ball)[r:-r, r:-r, r:-r]
        fraction = np.maximum(fraction, closed.astype(float))
    fraction = ndimage.gaussian_filter(np.pad(fraction, 2), 0.5)
    v, f, _, _ = measure.marching_cubes(fraction, 0.5, spacing=(h, h, h))
    v = v + origin + (refine - 1) / 2 * fine - 2 * h
    return v, f[:, ::-1].astype(np.int64)  # skimage's winding is inward for a bright solid


def rotation_of(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    return q if np.linalg.det(q) > 0 else -q


def measure_variant(meshes):
    placed = landmark_rules.place(meshes)
    info = placed["stapes_frame"][2]
    side = agreement.side_record(placed["chirality"], placed["side"])
    block = agreement.disagreement_block(
        agreement.frame_estimates(placed, info), agreement.resolution_of(meshes), side, info["plate_normal_found"]
    )
    return placed, agreement.frame_credibility({"disagreement": block}), block


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--voxels", type=float, nargs="*", default=[0.05, 0.1, 0.15, 0.2, 0.25])
    parser.add_argument("--stapes-faces", type=int, default=0)
    parser.add_argument("--all-faces", type=int, default=0, help="decimate every bone to this many faces")
    parser.add_argument("--fill", type=float, default=0.0)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    root = REPO / "raw_ct" / "openear-alpha"
    meshes = {b: load_mesh(root / f"{b}.stl")[:2] for b in BONES}
    ref, _, _ = measure_variant(meshes)
    ref_y = ref["stapes_frame"][1][1]
    ref_axis = np.asarray(ref["stapes_frame"][2]["axis_head_to_far"])
    rng = np.random.default_rng(args.seed)
    print("h_mm stapes_faces stapes_genus mirror y_deg axis_deg umbo_mm side_ok side_status triple reasons")
    for k, h in enumerate(args.voxels):
        mirror = k % 2 == 1
        matrix = rotation_of(rng) @ (np.diag([-1.0, 1, 1]) if mirror else np.eye(3))
        shift = rng.normal(size=3) * 5
        variant = {}
        for bone, (v, f) in meshes.items():
            dv, df = degraded(v, f, h, args.fill if bone == "stapes" else 0.0)
            target = args.all_faces or (args.stapes_faces if bone == "stapes" else 0)
            if target:
                dv, df = fast_simplification.simplify(dv, df.astype(np.int32), target_count=target)
                df = np.asarray(df, dtype=np.int64)
            dv = dv @ matrix.T + shift
            variant[bone] = (dv, df[:, ::-1].copy() if mirror else df)
        placed, reasons, block = measure_variant(variant)
        y = placed["stapes_frame"][1][1]
        axis = np.asarray(placed["stapes_frame"][2]["axis_head_to_far"])
        umbo = np.linalg.norm(placed["points"]["KH7"] - (matrix @ ref["points"]["KH7"] + shift))
        expected = (
            ref["chirality"]["side"] if not mirror else ("right" if ref["chirality"]["side"] == "left" else "left")
        )
        sf = variant["stapes"][1]
        edges = np.unique(np.sort(np.concatenate([sf[:, [0, 1]], sf[:, [1, 2]], sf[:, [2, 0]]]), axis=1), axis=0)
        genus = (2 - (len(np.unique(sf)) - len(edges) + len(sf))) / 2
        print(
            f"{h:.3f} {len(sf)} {genus:g} {int(mirror)} {chain.angle_deg(y, matrix @ ref_y):.1f} "
            f"{chain.angle_deg(axis, matrix @ ref_axis):.1f} {umbo:.3f} {int(placed['chirality']['side'] == expected)} "
            f"{block['side']['status']} {placed['chirality']['triple_product']:+.2f} | {'; '.join(reasons) or '-'}",
            flush=True,
        )


if __name__ == "__main__":
    main()
