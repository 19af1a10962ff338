"""Make the guinea-pig reference specimen's estimated landmarks, from openear-alpha.

There is no guinea-pig CT here. The GP model's bodies come from the seed's
Table 4.3; its landmarks and centres of gravity are ESTIMATES: the human
points of openear-alpha in its model frame (stage 05), scaled bone by bone to
guinea-pig ossicle lengths (malleus 3.53 mm, incus 1.23 mm, stapes 1.38 mm;
Mohammadpour 2011) along the chain, so that the bones stay joined:

* stapes points (KAR, KS2) and the stapes head at the incudo-stapedial joint
  (KAS) scale by the stapes factor about the footplate centre (the origin);
* the incus point KA1 and the incudo-malleolar joint J (the midpoint of the
  closest pair of malleus and incus vertices) scale by the incus factor
  about KAS, after it moved;
* the malleus points (KH4, KH5, KH6, KH7) scale by the malleus factor about J,
  after it moved;
* the MIC's centre of gravity scales about J by the mean of the malleus and
  incus factors, the stapes' about the origin by the stapes factor.

Run after `make all` has made outputs/openear-alpha/05_inertia:

    .venv/bin/python scripts/make_gp_seed.py

It writes raw_ct/gp-seed/landmarks.mrk.json and prints the
[model.centers_of_mass_mm] lines for raw_ct/gp-seed/specimen.toml.
"""

import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from pipeline import frame, landmarks
from pipeline.stl import load_mesh

REPO = Path(__file__).resolve().parents[1]
HUMAN = REPO / "raw_ct" / "openear-alpha"
GP = REPO / "raw_ct" / "gp-seed"
GP_LENGTHS_MM = {"malleus": 3.53, "incus": 1.23, "stapes": 1.38}  # Mohammadpour 2011


def main():
    document = json.loads((REPO / "outputs" / "openear-alpha" / "05_inertia" / "bodies.json").read_text())
    origin = np.asarray(document["frame"]["origin_mm"])
    rotation = np.asarray(document["frame"]["rotation_rows_xyz_in_mesh"])
    meshes = {b: load_mesh(HUMAN / f"{b}.stl")[:2] for b in GP_LENGTHS_MM}
    factor = {b: GP_LENGTHS_MM[b] / landmarks.bone_length_mm(v) for b, (v, _) in meshes.items()}
    points = {k: frame.to_model(v, origin, rotation) for k, v in landmarks.read_landmarks(HUMAN / "landmarks.mrk.json").items()}
    malleus = frame.to_model(meshes["malleus"][0], origin, rotation)
    incus = frame.to_model(meshes["incus"][0], origin, rotation)
    distance, index = cKDTree(incus).query(malleus)
    joint = 0.5 * (malleus[np.argmin(distance)] + incus[index[np.argmin(distance)]])

    gp = {}
    for label in ("KAR", "KS2", "KAS"):
        gp[label] = factor["stapes"] * points[label]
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
    description = ("ESTIMATES for the guinea pig, in the model frame (mm): openear-alpha's human landmarks "
                   "scaled bone by bone to GP ossicle lengths (Mohammadpour 2011) by scripts/make_gp_seed.py")
    landmarks.write_markups(GP / "landmarks.mrk.json", {k: gp[k] for k in landmarks.LABELS if k in gp},
                            description=description)
    print("scale factors (GP / human length):", {b: round(f, 4) for b, f in factor.items()})
    print("lever ratio of the estimates:", landmarks.lever_ratio(gp))
    print("[model.centers_of_mass_mm]")
    for name, center in centers.items():
        print(f"{name} = [{', '.join(f'{c:.6f}' for c in center)}]")


if __name__ == "__main__":
    main()
