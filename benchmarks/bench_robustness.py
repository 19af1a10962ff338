"""Benchmark: the anatomy of stage 05 on openear-alpha degraded the way real scans are (issue 19, item 6).

What is measured
----------------
The three OpenEar bones of ``raw_ct/openear-alpha`` (CC BY 4.0) are degraded
as a scan and a segmentation degrade them (:mod:`pipeline.mesh.degrade`):
moved by a seeded random rigid motion (mirrored in half of the poses: the
other ear), sampled with partial volume at 0.05-0.25 mm voxels, blurred by a
Gaussian point spread, thresholded, optionally with the stapes' obturator
foramen closed, surfaced (stair-stepped, as stage 01 makes a label map, or
smoothed, as a model export), and for a third of the variants decimated to
300-600 faces a bone (the coarse surfaces users have). Each variant's meshes
then go through the kernels of stages 02 (decimation to the default 50,000
faces, where above), 03 (repair), 05 (the stapes frame, the landmark rules,
the model frame) and 06 (the model, homogeneous bodies at 2.2 mg/mm^3, the
human parameter set, no fit), and are compared with the reference moved by
the same motion:

* piston angle: between the model frame's y and the reference frame's y
  (:func:`pipeline.anatomy.frame.stapes_frame` of the undegraded stapes),
  degrees, 0-180;
* umbo: distance of the rules' KH7 from the specimen's KH7
  (``raw_ct/openear-alpha/landmarks.mrk.json``), mm;
* side: the rules' ear side against the specimen's (flipped by a mirror);
* the lever ratio and f1 (first undamped eigenfrequency of stage 06's
  model) beside the reference's;
* whether the variant is flagged: refused by the pipeline (a one-line error),
  or called suspect by the verdict (:func:`verdict`).

A variant is *right* when its piston angle, umbo distance and side are
within the limits of its class: 15 degrees and 0.5 mm for voxels up to
0.15 mm (full meshes), 30 degrees and 1 mm otherwise, and the side right.
The targets of issue 19 are checked at the end; the script exits 1 when one
fails. ``--quick`` runs one pose per voxel size (20 variants) instead of
three (60); ``--jobs`` processes share the poses (2 by default). Method and
today's numbers: docs/robustness.md.
"""

import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pipeline.anatomy import earside, frame, landmark_rules, landmarks, markups  # noqa: E402
from pipeline.core import seed as seed_tables  # noqa: E402
from pipeline.core.errors import UserError  # noqa: E402
from pipeline.core.specimen import DEFAULTS  # noqa: E402
from pipeline.mesh import decimation, degrade, massprops, repair  # noqa: E402
from pipeline.mesh.stl import load_mesh  # noqa: E402

SEED = 20261221
SPECIMEN = REPO / "raw_ct" / "openear-alpha"
BONES = ("malleus", "incus", "stapes")

#: The scans' voxel edges, mm.
VOXELS_MM = (0.05, 0.10, 0.15, 0.20, 0.25)
#: Supersampling: the fine grid of the partial volume is at most this, mm (s = ceil(h / FINE_MM)).
FINE_MM = 0.025
#: Point spread (voxels), threshold (bone fraction), surface kind and foramen of the processing combinations.
SIGMAS_VOXELS = (0.5, 1.0)
LEVELS = (0.4, 0.5, 0.6)
SURFACES = ("staircase", "smooth")
FORAMEN = ("open", "filled")
#: Voxel edge (mm) of the slice-wise fill that makes the filled-foramen stapes (pipeline.mesh.degrade.filled_in_plane).
FORAMEN_FILL_MM = 0.02
#: Half the thickness (mm) of the film that fills it: a crus is about 0.3 mm thick.
FORAMEN_HALF_THICKNESS_MM = 0.15
#: Poses per voxel size (``--quick``: 1), variants per pose; the last variant of each pose is coarse.
POSES = 3
PER_POSE = 4
#: Coarse meshes: the stapes' target faces, and the range the other bones' targets are drawn from.
COARSE_STAPES_FACES = 300
COARSE_OTHER_FACES = (400, 600)
#: Stage 02's default target (specimen.toml [decimate] target_faces).
PIPELINE_FACES = DEFAULTS["decimate"]["target_faces"]
DENSITY_MG_MM3 = DEFAULTS["massprops"]["density_mg_mm3"]

#: The limits of a right variant: (piston degrees, umbo mm), strict and loose.
STRICT = (15.0, 0.5)
LOOSE = (30.0, 1.0)
STRICT_UP_TO_MM = 0.15


# --- the verdict ------------------------------------------------------------------------

VERDICT_SOURCE = "pipeline.report.credibility.specimen_reasons (frame, species ranges, mesh resolution, lever ratio)"


def verdict(landmark_document, meshes):
    """The reasons (list of one-line str) the specimen is suspect; empty when it is credible.

    ``landmark_document`` is stage 05's ``landmarks.json``
    (:func:`pipeline.anatomy.landmark_record.landmark_record`); ``meshes`` the repaired
    bones. The same verdict as stage 07's, with the volumes and lengths of
    these meshes (the stapes' height is its largest extent here: no frame).
    """
    from pipeline.anatomy.landmarks import bone_length_mm
    from pipeline.core import species
    from pipeline.mesh import triangles
    from pipeline.report import credibility

    volumes, lengths, resolution = {}, {}, {}
    for bone, (vertices, faces) in meshes.items():
        volumes[bone] = float(massprops.mass_properties(vertices, faces, 1.0, check_closed=False)["volume_mm3"])
        lengths[bone] = bone_length_mm(vertices)
        area = float(triangles.area(vertices[faces], sum=True))
        resolution[bone] = {"faces": int(len(faces)), "area_mm2": area, "length_mm": lengths[bone]}
    lengths.pop("stapes", None)  # its height needs the frame; stage 07 measures it
    return credibility.specimen_reasons(
        landmark_document,
        "human",
        species.validation_rows("human"),
        volumes,
        lengths,
        resolution,
        landmark_document["lever_ratio"]["ratio"],
    )


# --- the variants -----------------------------------------------------------------------


def supersample_for(voxel_mm):
    """Fine centres per voxel edge: the fine grid at most :data:`FINE_MM`."""
    return int(np.ceil(voxel_mm / FINE_MM - 1e-9))


def variant_plan(seed=SEED, poses=POSES, per_pose=PER_POSE):
    """The variants, deterministic in ``seed``: list of dict.

    Per voxel size, the 24 processing combinations (sigma x level x surface
    x foramen) are shuffled by ``default_rng([seed, voxel index])``; the
    first ``poses * per_pose`` are dealt to the poses in turn. Pose ``k`` of
    voxel size ``i`` is mirrored when ``i + k`` is odd; its motion is drawn from
    ``default_rng([seed, i, k])``, and the last variant of each pose is
    coarse, with targets drawn from ``default_rng([seed, i, k, 1])``.

    Returns
    -------
    list of dict
        ``name``, ``voxel_mm``, ``supersample``, ``pose`` ((i, k)), ``mirror``,
        ``linear`` (3, 3), ``shift_mm`` (3,), ``sigma_voxels``, ``level``,
        ``surface``, ``foramen``, ``coarse_faces`` (bone -> target, or None).
    """
    combos = list(itertools.product(SIGMAS_VOXELS, LEVELS, SURFACES, FORAMEN))
    if poses * per_pose > len(combos):
        raise ValueError(f"{poses * per_pose} variants per voxel size, only {len(combos)} combinations")
    plan = []
    for i, voxel_mm in enumerate(VOXELS_MM):
        order = np.random.default_rng([seed, i]).permutation(len(combos))
        for k in range(poses):
            mirror = bool((i + k) % 2)
            linear, shift = degrade.random_rigid_motion(np.random.default_rng([seed, i, k]), mirror=mirror)
            draws = np.random.default_rng([seed, i, k, 1]).integers(COARSE_OTHER_FACES[0], COARSE_OTHER_FACES[1] + 1, 2)
            for j in range(per_pose):
                sigma, level, surface, foramen = combos[order[k * per_pose + j]]
                coarse = j == per_pose - 1
                plan.append(
                    {
                        "name": f"h{voxel_mm:.2f}-p{k}-{j}",
                        "voxel_mm": voxel_mm,
                        "supersample": supersample_for(voxel_mm),
                        "pose": (i, k),
                        "mirror": mirror,
                        "linear": linear,
                        "shift_mm": shift,
                        "sigma_voxels": sigma,
                        "level": level,
                        "surface": surface,
                        "foramen": foramen,
                        "coarse_faces": (
                            {"malleus": int(draws[0]), "incus": int(draws[1]), "stapes": COARSE_STAPES_FACES}
                            if coarse
                            else None
                        ),
                    }
                )
    return plan


def limits_of(variant):
    """(piston degrees, umbo mm) a right variant stays within."""
    strict = variant["voxel_mm"] <= STRICT_UP_TO_MM + 1e-9 and variant["coarse_faces"] is None
    return STRICT if strict else LOOSE


# --- the reference ----------------------------------------------------------------------


def reference():
    """The undegraded specimen: meshes, landmarks, the stapes frame, side, lever ratio and f1."""
    meshes = {bone: load_mesh(SPECIMEN / f"{bone}.stl")[:2] for bone in BONES}
    points = markups.read_landmarks(SPECIMEN / "landmarks.mrk.json")
    from pipeline.anatomy.landmark_record import chosen_frame

    # The reference piston axis is the undegraded meshes' own frame (the method under degradation); the hand
    # landmarks' KAS -> KAR lies piston_vs_kas_kar_deg from it (printed with the controls).
    head, _ = landmark_rules.stapes_head(meshes)
    stapes = frame.stapes_frame(*meshes["stapes"], head)
    origin, rotation, _ = chosen_frame(landmark_rules.place(meshes, "human", stapes_frame=stapes)["points"], stapes)
    # The crura lie in the plane of the footplate's long axis x and the piston axis y: the foramen's normal is z.
    filled = degrade.filled_in_plane(*meshes["stapes"], rotation[2], FORAMEN_FILL_MM, FORAMEN_HALF_THICKNESS_MM)
    return {
        "meshes": meshes,
        "filled_stapes": filled,
        "filled_stapes_mm3": massprops.volume_integrals(*filled, filled[0].mean(axis=0))[0],
        "stapes_mm3": massprops.volume_integrals(*meshes["stapes"], meshes["stapes"][0].mean(axis=0))[0],
        "points": {k: np.asarray(v, dtype=float) for k, v in points.items()},
        "piston": rotation[1],
        "side": earside.side_from_landmarks(points)["side"],
        "lever_ratio": landmarks.lever_ratio(points)["ratio"],
        "f1_hz": first_frequency_hz(meshes, points, origin, rotation),
        "piston_vs_kas_kar_deg": angle_deg(rotation[1], points["KAR"] - points["KAS"]),
    }


def angle_deg(a, b):
    """Angle (degrees, 0-180) between two vectors."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.degrees(np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


# --- the pipeline's kernels on one variant ------------------------------------------------


def degraded_meshes(variant, ref, cache):
    """Steps 1-5 of :mod:`pipeline.mesh.degrade` for every bone, then the coarse decimation: bone -> (v, f).

    ``cache`` keeps the partial volumes of a pose (voxel size, pose, bone), within one run.
    """
    meshes = {}
    for bone in BONES:
        filled = bone == "stapes" and variant["foramen"] == "filled"
        key = (variant["pose"], bone, filled)
        if key not in cache:
            source = ref["filled_stapes"] if filled else ref["meshes"][bone]
            moved = degrade.move_mesh(*source, variant["linear"], variant["shift_mm"])
            cache[key] = degrade.partial_volume(*moved, variant["voxel_mm"], variant["supersample"])
        fraction, origin = cache[key]
        vertices, faces, _ = degrade.degraded_surface(
            fraction,
            origin,
            variant["voxel_mm"],
            variant["sigma_voxels"],
            variant["level"],
            smooth=variant["surface"] == "smooth",
        )
        if len(faces) == 0:
            raise UserError(bone, "nothing of the bone is above the threshold")
        if variant["coarse_faces"] is not None:
            vertices, faces, _ = decimation.decimate(vertices, faces, variant["coarse_faces"][bone])
        meshes[bone] = vertices, faces
    return meshes


def pipeline_meshes(meshes):
    """Stages 02 and 03's kernels: decimation to the default target where above it, then repair."""
    out = {}
    for bone, (vertices, faces) in meshes.items():
        vertices, faces, _ = decimation.decimate(vertices, faces, PIPELINE_FACES)
        vertices, faces, _ = repair.repair(vertices, faces, path=bone)
        out[bone] = vertices, faces
    return out


def first_frequency_hz(meshes, points, origin, rotation):
    """f1 of stage 06's model (homogeneous bodies, the human parameter set, no fit), Hz."""
    from pipeline.dynamics import assembly
    from pipeline.dynamics.bodies import model_bodies, model_input_body, record_in_frame, to_si
    from pipeline.dynamics.modes import undamped_modes
    from pipeline.stages import model as model_stage

    records = {
        bone: record_in_frame(massprops.mass_properties(v, f, DENSITY_MG_MM3, check_closed=False), origin, rotation)
        for bone, (v, f) in meshes.items()
    }
    bodies = {name: model_input_body(to_si(body)) for name, body in model_bodies(records).items()}
    markers = model_stage.markers_in_model_m(points, {"origin_mm": origin, "rotation_rows_xyz_in_mesh": rotation})
    provenance = {
        "specimen": "robustness",
        "species": "human",
        "bodies": "homogeneous",
        "bodies_from_seed": False,
        "parameters": "human-x6",
    }
    document = model_stage.build_model_input(
        bodies, markers, dict(DEFAULTS["model"]), "human", seed_tables.validated_readings({}), provenance, quiet=True
    )
    result = assembly.assemble(document)
    return float(undamped_modes(result["M"], result["K"])["frequencies_hz"][0])


def measure(variant, meshes, ref):
    """Stage 05's anatomy and stage 06's f1 on the repaired meshes, against the moved reference: one row."""
    from pipeline.anatomy.landmark_record import landmark_record

    from pipeline.anatomy.landmark_record import chosen_frame

    head, _ = landmark_rules.stapes_head(meshes)
    stapes = frame.stapes_frame(*meshes["stapes"], head, path="stapes")
    placed = landmark_rules.place(meshes, "human", stapes_frame=stapes)
    points = placed["points"]
    origin, rotation, frame_info = chosen_frame(points, stapes)
    document = landmark_record(
        points, placed, meshes, {"kind": "placed by rules", "rules": "landmark_rules"}, frame_info=frame_info
    )
    linear, shift = variant["linear"], variant["shift_mm"]
    expected_side = ref["side"] if not variant["mirror"] else ("left" if ref["side"] == "right" else "right")
    row = {
        "piston_deg": angle_deg(rotation[1], degrade.move_direction(ref["piston"], linear)),
        "umbo_mm": float(np.linalg.norm(points["KH7"] - degrade.move_points(ref["points"]["KH7"], linear, shift))),
        "side": document["side"]["side"],
        "side_right": document["side"]["side"] == expected_side,
        "side_unsure": document["side_status"] != "sure",
        "lever_ratio": float(document["lever_ratio"]["ratio"]),
        "warnings": len(document["warnings"]),
        "reasons": verdict(document, meshes),
        "faces": {bone: int(len(f)) for bone, (_, f) in meshes.items()},
    }
    try:
        row["f1_hz"] = first_frequency_hz(meshes, points, origin, rotation)
    except (UserError, ValueError) as error:  # the stage's one line, or its kernels' refusal in their own terms
        row["f1_hz"] = None
        row["reasons"] = row["reasons"] + [f"stage 06 refused: {getattr(error, 'message', error)}"]
    return row


def run_variant(variant, ref, cache):
    """One row: the measures, or a refusal (a one-line error of a stage's kernel) as the flag."""
    start = time.perf_counter()
    try:
        meshes = pipeline_meshes(degraded_meshes(variant, ref, cache))
        row = measure(variant, meshes, ref)
        row["refused"] = None
    except Exception as error:  # noqa: BLE001 - a refusal (UserError, a kernel's ValueError) or a crash: both recorded
        what = str(error) if isinstance(error, (UserError, ValueError)) else f"crash, {type(error).__name__}: {error}"
        row = {
            "refused": what,
            "reasons": [f"refused: {what}"],
            "piston_deg": np.nan,
            "umbo_mm": np.nan,
            "side": None,
            "side_right": False,
            "side_unsure": True,
            "lever_ratio": np.nan,
            "f1_hz": None,
            "warnings": 0,
            "faces": {},
        }
    row["flagged"] = bool(row["reasons"])
    limit_deg, limit_mm = limits_of(variant)
    row["right"] = bool(
        row["refused"] is None and row["piston_deg"] <= limit_deg and row["umbo_mm"] <= limit_mm and row["side_right"]
    )
    row["seconds"] = time.perf_counter() - start
    return row


def controls(ref, seed=SEED):
    """The measurement on the undegraded meshes, as given and mirrored in a random pose: (name, row) pairs.

    Each must read 0 degrees, 0 mm (up to the rules against the landmarks file) and the right side;
    otherwise the measurement, not the anatomy, is at fault.
    """
    out = []
    for name, mirror in (("undegraded, as given", None), ("undegraded, moved and mirrored", True)):
        if mirror is None:
            linear, shift = np.eye(3), np.zeros(3)
        else:
            linear, shift = degrade.random_rigid_motion(np.random.default_rng([seed, 99]), mirror=True)
        variant = {"linear": linear, "shift_mm": shift, "mirror": bool(mirror)}
        meshes = {bone: degrade.move_mesh(*ref["meshes"][bone], linear, shift) for bone in BONES}
        out.append((name, measure(variant, meshes, ref)))
    return out


def run_pose(variants, ref):
    """The rows of the variants of one pose, its partial volumes computed once (the cache lives for the pose only)."""
    from threadpoolctl import threadpool_limits

    cache = {}
    with threadpool_limits(1):  # one thread each, whatever --jobs: the same sums, the same bits
        return [run_variant(variant, ref, cache) for variant in variants]


def row_line(variant, row):
    """One variant as one line."""
    f1 = "-" if row["f1_hz"] is None else f"{row['f1_hz']:.0f}"
    return (
        f"{variant['name']:12} mirror={int(variant['mirror'])} sigma={variant['sigma_voxels']:.1f} "
        f"level={variant['level']:.1f} {variant['surface']:9} {variant['foramen']:6} "
        f"{'coarse' if variant['coarse_faces'] else 'full  '} piston {row['piston_deg']:6.1f} deg  "
        f"umbo {row['umbo_mm']:5.2f} mm  side {str(row['side']):5} lever {row['lever_ratio']:5.2f}  f1 {f1:>4}  "
        f"{'right' if row['right'] else 'WRONG'}{'  FLAGGED' if row['flagged'] else ''}"
        f"{'  ' + row['refused'] if row['refused'] else ''}  ({row['seconds']:.1f} s)"
        f"{'  first reason: ' + row['reasons'][0] if row['flagged'] and not row['refused'] else ''}"
    )


# --- the table and the targets ------------------------------------------------------------


def group_of(variant):
    return "coarse" if variant["coarse_faces"] is not None else f"{variant['voxel_mm']:.2f} mm"


def _range(values, fmt):
    values = [v for v in values if v is not None and np.isfinite(v)]
    return f"{fmt.format(min(values))}-{fmt.format(max(values))}" if values else "-"


def _stat(values, how, fmt):
    values = [v for v in values if v is not None and np.isfinite(v)]
    return fmt.format(how(values)) if values else "-"


def table(plan, rows):
    """The per-group table as Markdown lines."""
    lines = [
        "| group | n | piston max (deg) | piston median (deg) | umbo max (mm) | side right | lever ratio | "
        "f1 (Hz) | right | warned | flagged | refused |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    groups = [f"{h:.2f} mm" for h in VOXELS_MM] + ["coarse", "all"]
    for name in groups:
        members = [r for v, r in zip(plan, rows) if name == "all" or group_of(v) == name]
        if not members:
            continue
        lines.append(
            f"| {name} | {len(members)} | {_stat([r['piston_deg'] for r in members], max, '{:.1f}')} | "
            f"{_stat([r['piston_deg'] for r in members], np.median, '{:.1f}')} | "
            f"{_stat([r['umbo_mm'] for r in members], max, '{:.2f}')} | "
            f"{100 * np.mean([r['side_right'] for r in members]):.0f} % | "
            f"{_range([r['lever_ratio'] for r in members], '{:.2f}')} | {_range([r['f1_hz'] for r in members], '{:.0f}')} | "
            f"{sum(r['right'] for r in members)} | {sum(r['warnings'] > 0 for r in members)} | "
            f"{sum(r['flagged'] for r in members)} | "
            f"{sum(r['refused'] is not None for r in members)} |"
        )
    return lines


def targets(plan, rows):
    """The four targets of issue 19: list of (name, passed, one-line detail)."""
    pairs = list(zip(plan, rows))
    fine = [r for v, r in pairs if v["coarse_faces"] is None and v["voxel_mm"] <= STRICT_UP_TO_MM + 1e-9]
    coarse_voxels = [r for v, r in pairs if v["coarse_faces"] is None and v["voxel_mm"] > STRICT_UP_TO_MM + 1e-9]
    coarse_meshes = [r for v, r in pairs if v["coarse_faces"] is not None]
    out = []
    wrong = sum(not r["right"] for r in fine)
    out.append(
        (
            "(a) voxels <= 0.15 mm: piston <= 15 deg, umbo <= 0.5 mm, side right in 100 %",
            bool(fine) and wrong == 0,
            f"{len(fine) - wrong} of {len(fine)} right",
        )
    )
    for name, members in (
        ("(b) voxels 0.2-0.25 mm: within 30 deg and 1 mm (side right), or flagged", coarse_voxels),
        ("(c) coarse meshes (300-600 faces a bone): right, or flagged", coarse_meshes),
    ):
        silent = sum(not r["right"] and not r["flagged"] for r in members)
        out.append(
            (
                name,
                bool(members) and silent == 0,
                f"{sum(r['right'] for r in members)} right, {sum(r['flagged'] for r in members)} flagged, "
                f"{silent} wrong and unflagged of {len(members)}",
            )
        )
    silent = sum(not r["right"] and not r["flagged"] for r in rows)
    out.append(
        (
            "(d) all variants: none outside its limits while credible",
            silent == 0,
            f"{silent} of {len(rows)} outside their limits and not flagged",
        )
    )
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="one pose per voxel size (20 variants) instead of 3 (60)")
    parser.add_argument("--jobs", type=int, default=2, help="processes (poses run in parallel; same rows)")
    parser.add_argument("--rows", action="store_true", help="also print one line per variant")
    parser.add_argument("--seed", type=int, default=SEED)
    args = parser.parse_args(argv)

    start = time.perf_counter()
    plan = variant_plan(args.seed, poses=1 if args.quick else POSES)
    ref = reference()
    print(
        f"openear-alpha (CC BY 4.0): {ref['side']} ear, lever ratio {ref['lever_ratio']:.2f}, f1 {ref['f1_hz']:.0f} Hz; "
        f"reference piston axis {ref['piston_vs_kas_kar_deg']:.1f} deg from KAS->KAR; stapes {ref['stapes_mm3']:.2f} mm^3, "
        f"with the foramen filled {ref['filled_stapes_mm3']:.2f} mm^3"
    )
    print(f"verdict: {VERDICT_SOURCE}")
    for name, row in controls(ref, args.seed):
        print(
            f"control, {name}: piston {row['piston_deg']:.2f} deg, umbo {row['umbo_mm']:.3f} mm, side {row['side']} "
            f"({'right' if row['side_right'] else 'WRONG'}), lever ratio {row['lever_ratio']:.2f}, f1 {row['f1_hz']:.0f} Hz"
        )
    print(f"{len(plan)} variants, seed {args.seed}\n")
    poses = {}
    for index, variant in enumerate(plan):
        poses.setdefault(variant["pose"], []).append(index)
    rows = [None] * len(plan)
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            done = pool.map(run_pose, [[plan[i] for i in members] for members in poses.values()], [ref] * len(poses))
            for members, pose_rows in zip(poses.values(), done):
                for i, row in zip(members, pose_rows):
                    rows[i] = row
    else:
        for members in poses.values():
            for i, row in zip(members, run_pose([plan[i] for i in members], ref)):
                rows[i] = row
    if args.rows:
        for variant, row in zip(plan, rows):
            print(row_line(variant, row))
    print("\n".join(table(plan, rows)))
    print()
    failed = 0
    for name, passed, detail in targets(plan, rows):
        failed += not passed
        print(f"{'PASS' if passed else 'FAIL'}  {name}: {detail}")
    import resource

    cpu = sum(
        getattr(resource.getrusage(who), field)
        for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
        for field in ("ru_utime", "ru_stime")
    )
    print(
        f"\n{len(plan)} variants in {time.perf_counter() - start:.0f} s wall, {cpu:.0f} s CPU "
        f"({args.jobs} process{'es' if args.jobs > 1 else ''})"
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
