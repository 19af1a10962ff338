"""Convert the OpenEar ALPHA glTF bones to the STL files of raw_ct/openear-alpha/.

Run once by hand (the STL files are committed; raw data stay immutable):

    .venv/bin/python scripts/openear_to_stl.py ../shared/data/openear-alpha raw_ct/openear-alpha

Vertices and faces are taken unchanged from the glTF meshes (units mm). The
three bones use the three STL flavours the ingest stage must read:
malleus binary, incus ASCII, stapes binary with a header that begins with
``solid`` (as 3D Slicer writes it); the tympanic membrane, which the model
does not use as a body, is binary.
"""

import sys
from pathlib import Path

import numpy as np
import trimesh

from pipeline.mesh.stl import write_stl

FLAVOURS = {
    "malleus": dict(binary=True, header="OpenEar ALPHA malleus, CC BY 4.0, Sieber et al. 2019"),
    "incus": dict(binary=False, name="OpenEar_ALPHA_incus_CC-BY-4.0"),
    "stapes": dict(binary=True, header="solid OpenEar ALPHA stapes, CC BY 4.0, Sieber et al. 2019"),
    # Not a bone of the model: the evidence for the seed's ear side (pipeline/anatomy/earside.py, tests/test_earside.py).
    "tympanic_membrane": dict(binary=True, header="OpenEar ALPHA tympanic membrane, CC BY 4.0, Sieber et al. 2019"),
}


def convert(source_dir, target_dir):
    for bone, flavour in FLAVOURS.items():
        name = "_".join(part.capitalize() for part in bone.split("_"))
        scene = trimesh.load(Path(source_dir) / f"{name}.glb", process=False)
        mesh = scene.to_geometry() if hasattr(scene, "to_geometry") else scene
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces, dtype=np.int64)
        write_stl(Path(target_dir) / f"{bone}.stl", vertices, faces, **flavour)
        print(f"{bone}: {len(faces)} faces -> {target_dir}/{bone}.stl")


if __name__ == "__main__":
    convert(sys.argv[1], sys.argv[2])
