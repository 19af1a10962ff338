"""Make the guinea-pig reference specimen's estimated landmarks and centres of gravity.

There is no guinea-pig CT here. The GP model's bodies come from the seed's
Table 4.3; its landmarks and centres of gravity are ESTIMATES, built in four
documented steps from the human specimen openear-alpha:

1. **Scale.** openear-alpha's landmarks, in its model frame (stage 05),
   scaled bone by bone to guinea-pig ossicle lengths (malleus 3.53 +- 0.22,
   incus 1.23 +- 0.02, stapes 1.38 +- 0.04 mm; Mohammadpour 2011) along the
   chain, so that the bones stay joined: the stapes points (KAR, KS2) and
   the stapes head at the incudo-stapedial joint (KAS) about the footplate
   centre (the origin); the incus point KA1 and the incudo-malleolar joint J
   (the midpoint of the closest pair of malleus and incus vertices) by the
   incus factor about KAS; the malleus points (KH4, KH5, KH6, KH7) by the
   malleus factor about J; the MIC's centre of gravity about J by the mean
   of the two factors, the stapes' about the origin by the stapes factor.
2. **Mirror to the seed's ear.** openear-alpha is a left ear; the seed's
   tables describe a right one (pipeline.anatomy.earside): z -> -z.
3. **Turn the hinge.** The seed's first mode is the stapes' piston with the
   MIC hinging about KH5-KA1, which needs the incus tip KAS to move along the
   piston axis y when the MIC turns about that line: the plane of the hinge
   axis and the arm from it to KAS must be perpendicular to y. The MIC's
   points (KH4-KH7, KA1, its centre of gravity) are turned rigidly about KAS
   by the smallest rotation that makes it so; KAS stays on the stapes head.
4. **Set the lever.** The MIC's points are moved along the arm, away from
   KAS, until the lever ratio L1/L2 is the seed's 2.045 (L1, the umbo's
   distance from the hinge, does not change; L2, the incus tip's, grows:
   the guinea-pig incus's long process is relatively longer than scaling
   the human one gives).

Run after `make all` has made outputs/openear-alpha/05_inertia:

    .venv/bin/python scripts/make_gp_seed.py

It writes raw_ct/gp-seed/landmarks.mrk.json and prints the
[model.centers_of_mass_mm] lines for raw_ct/gp-seed/specimen.toml, the size
of the adjustments and the lever ratio's sensitivity to the landmarks.
"""

import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from pipeline.anatomy import earside, landmarks, markups
from pipeline.dynamics import assembly
from pipeline.core import species, units
from pipeline.core.errors import warnings_to_stderr
from pipeline.anatomy import frame as model_frame
from pipeline.mesh.stl import load_mesh

REPO = Path(__file__).resolve().parents[1]
HUMAN = REPO / "raw_ct" / "openear-alpha"
GP = REPO / "raw_ct" / "gp-seed"
#: Guinea-pig ossicle lengths (Mohammadpour 2011) and the seed's lever ratio, from the species table.
GP_LENGTHS_MM = {bone: units.reference_length(bone, "guinea-pig")[0] for bone in ("malleus", "incus", "stapes")}
SEED_LEVER_RATIO = next(
    row["mean"] for row in species.validation_rows("guinea-pig") if row["quantity"] == "lever_ratio_anatomical"
)
MIC_POINTS = ("KH4", "KH5", "KH6", "KH7", "KA1")


def scaled_estimates():
    """Step 1: the human points scaled bone by bone (model frame of openear-alpha, mm)."""
    document = json.loads((REPO / "outputs" / "openear-alpha" / "05_inertia" / "bodies.json").read_text())
    origin = np.asarray(document["frame"]["origin_mm"])
    rotation = np.asarray(document["frame"]["rotation_rows_xyz_in_mesh"])
    meshes = {b: load_mesh(HUMAN / f"{b}.stl")[:2] for b in GP_LENGTHS_MM}
    factor = {b: GP_LENGTHS_MM[b] / landmarks.bone_length_mm(v) for b, (v, _) in meshes.items()}
    points = {
        k: model_frame.to_model(v, origin, rotation)
        for k, v in markups.read_landmarks(HUMAN / "landmarks.mrk.json").items()
    }
    malleus = model_frame.to_model(meshes["malleus"][0], origin, rotation)
    incus = model_frame.to_model(meshes["incus"][0], origin, rotation)
    distance, index = cKDTree(incus).query(malleus)
    joint = 0.5 * (malleus[np.argmin(distance)] + incus[index[np.argmin(distance)]])
    gp = {label: factor["stapes"] * points[label] for label in ("KAR", "KS2", "KAS")}
    kas = gp["KAS"]
    gp["KA1"] = kas + factor["incus"] * (points["KA1"] - points["KAS"])
    joint_gp = kas + factor["incus"] * (joint - points["KAS"])
    for label in ("KH4", "KH5", "KH6", "KH7"):
        gp[label] = joint_gp + factor["malleus"] * (points[label] - joint)
    mic_factor = 0.5 * (factor["malleus"] + factor["incus"])
    centers = {
        "MIC": joint_gp + mic_factor * (np.asarray(document["bodies"]["MIC"]["center_of_mass_mm"]) - joint),
        "stapes": factor["stapes"] * np.asarray(document["bodies"]["stapes"]["center_of_mass_mm"]),
    }
    return gp, centers, factor


def hinge_arm(points):
    """Unit hinge direction, the foot of the perpendicular from KAS on the hinge line, and that arm (KAS - foot)."""
    a, b = points["KH5"], points["KA1"]
    axis = (b - a) / np.linalg.norm(b - a)
    foot = a + ((points["KAS"] - a) @ axis) * axis
    return axis, foot, points["KAS"] - foot


def rotation_taking(u, v):
    """The smallest rotation matrix that turns unit vector u onto unit vector v (Rodrigues)."""
    axis = np.cross(u, v)
    s, c = np.linalg.norm(axis), float(u @ v)
    if s < 1e-15:
        return np.eye(3)
    k = assembly.skew(axis / s)
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def turn_hinge(points, centers):
    """Step 3: rotate the MIC about KAS so that the plane (hinge, arm to KAS) is perpendicular to y."""
    axis, _, arm = hinge_arm(points)
    normal = np.cross(axis, arm / np.linalg.norm(arm))
    y = np.array([0.0, 1.0, 0.0])
    target = y if normal @ y > 0 else -y
    rotation = rotation_taking(normal, target)
    kas = points["KAS"]
    turned = dict(points)
    for label in MIC_POINTS:
        turned[label] = kas + rotation @ (points[label] - kas)
    centers = dict(centers)
    centers["MIC"] = kas + rotation @ (centers["MIC"] - kas)
    angle = float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1, 1))))
    return turned, centers, angle


def set_lever(points, centers, ratio=SEED_LEVER_RATIO):
    """Step 4: move the MIC along the arm so that L1 / L2 = ratio."""
    lever = landmarks.lever_ratio(points)
    _, _, arm = hinge_arm(points)
    unit = arm / np.linalg.norm(arm)
    shift = -(lever["L1_mm"] / ratio - lever["L2_mm"]) * unit  # away from KAS: the axis moves, KAS stays
    moved = dict(points)
    for label in MIC_POINTS:
        moved[label] = points[label] + shift
    centers = dict(centers)
    centers["MIC"] = centers["MIC"] + shift
    return moved, centers, float(np.linalg.norm(shift))


def lever_sensitivity(points, step_mm=0.1):
    """Largest change of the lever ratio when one landmark moves by step_mm along a model axis."""
    base = landmarks.lever_ratio(points)["ratio"]
    worst = 0.0
    for label in ("KH5", "KA1", "KH7", "KAS"):
        for axis in np.eye(3):
            for sign in (1, -1):
                moved = dict(points)
                moved[label] = points[label] + sign * step_mm * axis
                worst = max(worst, abs(landmarks.lever_ratio(moved)["ratio"] - base))
    return worst


def main():
    scaled, centers, factor = scaled_estimates()
    mirrored = {label: earside.mirror_point(p) for label, p in scaled.items()}
    centers = {name: earside.mirror_point(c) for name, c in centers.items()}
    turned, centers, angle = turn_hinge(mirrored, centers)
    final, centers, shift = set_lever(turned, centers)
    axis, foot, arm = hinge_arm(final)
    velocity = np.cross(axis, arm)
    umbo_motion = np.cross(axis, final["KH7"] - foot)
    description = (
        "ESTIMATES for the guinea pig, in the model frame of a right ear (mm): openear-alpha's human "
        "landmarks scaled bone by bone to GP ossicle lengths (Mohammadpour 2011), mirrored to the "
        "seed's right ear, the MIC turned about KAS so that KAS moves along y under the hinge rotation, "
        "and moved along the arm to the seed's lever ratio 2.045, by scripts/make_gp_seed.py"
    )
    markups.write_markups(
        GP / "landmarks.mrk.json", {k: np.round(final[k], 6) for k in landmarks.LABELS}, description=description
    )
    print("scale factors (GP / human length):", {b: round(f, 4) for b, f in factor.items()})
    print(
        f"lever ratio scaled: {landmarks.lever_ratio(scaled)['ratio']:.4f}, final: "
        f"{landmarks.lever_ratio(final)['ratio']:.4f}"
    )
    print(f"MIC turned about KAS by {angle:.2f} deg, moved along the arm by {shift:.4f} mm")
    print("KAS velocity direction under the hinge rotation:", np.round(velocity / np.linalg.norm(velocity), 6))
    print("umbo velocity direction under the hinge rotation:", np.round(umbo_motion / np.linalg.norm(umbo_motion), 3))
    print(f"lever ratio change for 0.1 mm of one landmark: up to {lever_sensitivity(final):.3f}")
    print("[model.centers_of_mass_mm]")
    for name, center in centers.items():
        print(f"{name} = [{', '.join(f'{c:.6f}' for c in center)}]")


if __name__ == "__main__":
    with warnings_to_stderr():  # the pipeline's warnings as the command line shows them
        main()
