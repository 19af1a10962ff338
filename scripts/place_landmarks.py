"""Place the eight landmarks on a specimen's bones by the pipeline's rules, for editing in 3D Slicer.

A thin caller of :func:`pipeline.anatomy.landmark_rules.place` (the rules and their
quality figures are documented there and in docs/landmarks.md). Stage 05
does the same for every specimen without a hand-placed file; this script
writes the result where you choose, so that an anatomist can start from it,
move the points in Slicer and save the file into the specimen folder, where
it then takes precedence:

    .venv/bin/python scripts/place_landmarks.py raw_ct/<specimen> [OUT_DIR]

It reads the specimen's bone meshes (any format stage 01 reads, mm unless
specimen.toml says otherwise), writes OUT_DIR/landmarks.mrk.json (LPS, mm,
the meshes' coordinates), OUT_DIR/landmarks.json (quality figures,
warnings) and OUT_DIR/landmarks_<view>.png, and prints the warnings.
OUT_DIR defaults to outputs/<specimen>/landmarks. It never writes into the
specimen folder.
"""

import argparse
import sys
from pathlib import Path

from pipeline.core import files
from pipeline.anatomy import landmark_rules, landmarks, markups
from pipeline.report import landmark_pictures
from pipeline.core.errors import UserError, warnings_to_stderr
from pipeline.core.specimen import load_specimen
from pipeline.mesh.stl import load_mesh


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("specimen", type=Path, help="specimen folder raw_ct/<name>")
    parser.add_argument("out", type=Path, nargs="?", help="output folder (default outputs/<name>/landmarks)")
    args = parser.parse_args(argv)
    try:
        specimen = load_specimen(args.specimen)
        meshes = {bone: load_mesh(path, specimen.mesh_units)[:2] for bone, path in specimen.bone_paths().items()}
        if "stapes" not in meshes or not ({"malleus", "incus"} <= set(meshes) or "mic" in meshes):
            raise UserError(specimen.root, "needs stapes and malleus + incus (or mic) meshes")
        result = landmark_rules.place(meshes, specimen.settings["species"])
    except UserError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    out = args.out or Path("outputs") / specimen.name / "landmarks"
    descriptions = {
        label: f"{landmarks.ELEMENT_OF_LABEL[label]}; rule: {landmark_rules.RULES[label]}" for label in landmarks.LABELS
    }
    markups.write_markups(
        out / "landmarks.mrk.json",
        result["points"],
        descriptions=descriptions,
        description=f"Placed by the rules of pipeline/anatomy/landmark_rules.py on {specimen.root}; "
        "not by an anatomist",
        name=f"{specimen.name} landmarks",
    )
    files.write_json_atomic(
        out / "landmarks.json", {key: result[key] for key in ("points", "quality", "warnings", "lever_ratio", "side")}
    )
    landmark_pictures.draw(
        meshes, result["points"], {**result["directions"], "origin_mm": result["origin_mm"]}, out, title=specimen.name
    )
    for line in result["warnings"]:
        print(f"warning: {line}", file=sys.stderr)
    print(
        f"{out / 'landmarks.mrk.json'}: lever ratio {result['lever_ratio']['ratio']:.3f}, {result['side']['side']} ear"
    )
    return 0


if __name__ == "__main__":
    with warnings_to_stderr():  # the pipeline's warnings as the command line shows them
        status = main()
    sys.exit(status)
