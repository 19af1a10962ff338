"""Stage 05 inertia: the bodies of the model in the model frame, and the seed's Tables 4.1-4.3.

Bodies (seed section 4.2): the MIC, malleus and incus as one rigid body
(:func:`pipeline.dynamics.bodies.combine_bodies`, the parallel-axis theorem; or ``mic`` where the
specimen has the two as one mesh), and the stapes. Each is the two-density
body of stage 04 (``combined``: cortical shell at rho_c plus trabecular core
at rho_t), expressed in the model frame of :mod:`pipeline.anatomy.frame`: centre of
mass in model coordinates, inertia about the centre of mass in model axes.
Every tensor written passes the rigid-body validity test.

Anatomical directions (Tables 4.1 and 4.2) come from the model frame, not from
landmarks: x, the footplate's long axis, is taken as anterior-posterior (AP);
y, the piston direction, as lateral-medial (LM); z as superior-inferior (SI).
Each principal axis of a bone is assigned to the model axis it is closest to
(the one-to-one assignment of largest total |cos|), and the angles are
written beside, so a reader sees how well the bone's axes line up.

Table 4.2 needs the cores at the thickness fractions of simulations a-d
(5 % and 10 %); densities enter linearly. The core of stage 04 is used at its
fraction (10 % by default); the others (5 %) are needed only as volume
integrals, which :func:`pipeline.mesh.layers.core_integrals` extrapolates to
h -> 0 from two coarse grids (h = cbrt(V)/100, stage 04's grid, and 2h):
within 3e-5 of converged, where the former single grid at t/10 (8 times
stage 04's voxels, 1.1-1.5 GB and 20-30 s a bone) was within 1.2e-4; a few
seconds a bone.

The tables are :mod:`pipeline.report.seed_layout_tables`'s; this module is
the file wrapper. :func:`run` writes ``frame.json``, ``bodies.json`` (mg/mm
and SI), and ``table_4_1``, ``table_4_2``, ``table_4_3`` as CSV and Markdown,
``layer_splits.json`` (:func:`pipeline.mesh.layer_splits.layer_splits`: the
volume integrals of every bone and of its core at a few thickness fractions,
for the uncertainty stage, :mod:`pipeline.inference.uncertainty`), the
landmarks with their pictures, and ``manifest.json``; :func:`run_specimen`
calls it on a specimen's stage 03 and 04 folders.
"""

from pathlib import Path

import numpy as np

from ..core import arguments, files
from ..anatomy import frame, fused, landmark_rules, landmarks, markups
from ..dynamics.bodies import bodies_document, model_bodies, record_in_frame
from ..core.errors import UserError, warn
from ..mesh.layer_splits import SPLIT_FRACTIONS, core_integrals_at, layer_splits
from ..mesh.stl import load_mesh
from ..report.seed_layout_tables import markdown, stage_tables
from ..anatomy.landmark_record import FRAME_DEFAULTS, chosen_frame, landmark_record, markups_descriptions
from ..report import landmark_pictures

STAGE = "05_inertia"

# --- file wrapper ---------------------------------------------------------------------


def run(
    repair_dir,
    layers_dir,
    out_dir,
    voxels_per_thickness=None,
    landmarks_path=None,
    extra_inputs=(),
    species="human",
    title=None,
    frame_spec=None,
):
    """Stage 05 from the repaired bones (stage 03) and their layers (stage 04).

    ``voxels_per_thickness`` sets the finer of the two grids of the Table 4.2
    cores that stage 04 did not make, h = t / voxels_per_thickness (default
    that of :func:`pipeline.mesh.layers.core_integrals`, cbrt(V)/100, i.e. t/5 at 5 %).
    ``landmarks_path``: a hand-placed landmarks file (mesh coordinates); without
    it the landmarks are placed by the rules of :mod:`pipeline.anatomy.landmark_rules`.
    ``frame_spec``: the ``[frame]`` table of specimen.toml (:func:`pipeline.anatomy.landmark_record.chosen_frame`;
    default: the hand-placed points set the frame, else the meshes do).
    The landmarks are written, with their quality figures, the disagreement of independent
    estimates (:mod:`pipeline.anatomy.agreement`) and pictures for review, into ``out_dir``.

    Returns
    -------
    dict
        The contents of ``bodies.json``.
    """
    repair_dir, layers_dir = Path(repair_dir), Path(layers_dir)
    layer_report = files.read_json(layers_dir / "report.json")["bones"]
    meshes = {bone: load_mesh(repair_dir / f"{bone}.stl", "mm")[:2] for bone in layer_report}
    missing = fused.missing_bones(meshes)
    if missing:
        raise UserError(repair_dir, missing)
    placed, points, source, (origin, rotation, frame_info), landmark_document = _frame_and_landmarks(
        meshes, repair_dir, species, landmarks_path, frame_spec, out_dir
    )
    records = {bone: record_in_frame(entry["combined"], origin, rotation) for bone, entry in layer_report.items()}
    bodies = model_bodies(records, repair_dir)
    core_integrals = core_integrals_at(meshes, _stage_04_cores(layers_dir, layer_report), voxels_per_thickness)
    tables = stage_tables(records, meshes, (origin, rotation), core_integrals, bodies)
    document = bodies_document(origin, rotation, frame_info, records, bodies)
    picture_frame = {**placed["directions"], "origin_mm": placed["origin_mm"]}
    splits = layer_splits(meshes, layer_report, (origin, rotation), core_integrals)
    descriptions = markups_descriptions(source)

    def write(tmp):
        files.write_json_atomic(tmp / "layer_splits.json", splits)
        files.write_json_atomic(tmp / "bodies.json", document)
        files.write_json_atomic(tmp / "frame.json", document["frame"])
        markups.write_markups(
            tmp / "landmarks.mrk.json", points, name=f"{title or 'specimen'} landmarks", **descriptions
        )
        files.write_json_atomic(tmp / "landmarks.json", landmark_document)
        landmark_pictures.draw(meshes, points, picture_frame, tmp, title=title or "specimen")
        for name, (table, heading) in tables.items():
            files.write_text_atomic(tmp / f"{name}.csv", table.to_csv(index=False))
            files.write_text_atomic(tmp / f"{name}.md", markdown(table, heading))

    inputs = [
        *extra_inputs,
        *([landmarks_path] if landmarks_path else []),
        layers_dir / "report.json",
        *(repair_dir / f"{b}.stl" for b in meshes),
        *(layers_dir / f"{b}_core.stl" for b in meshes if (layers_dir / f"{b}_core.stl").exists()),
    ]
    files.write_stage(out_dir, STAGE, inputs, _parameters(voxels_per_thickness, frame_spec), write)
    return document


def _frame_and_landmarks(meshes, repair_dir, species, landmarks_path, frame_spec, out_dir):
    """The rules' placement, the landmarks used and their source, the chosen frame, and ``landmarks.json`` (warned)."""
    head, _ = landmark_rules.stapes_head(meshes)
    stapes = frame.stapes_frame(*meshes["stapes"], head, path=repair_dir / "stapes.stl")
    placed = landmark_rules.place(meshes, species, stapes_frame=stapes)
    points, source = _landmarks(placed, landmarks_path)
    chosen = chosen_frame(points, stapes, frame_spec, landmarks_path)
    landmark_document = landmark_record(points, placed, meshes, source, frame_spec=frame_spec, frame_info=chosen[2])
    where = files.display_path(Path(out_dir) / "landmarks.json")
    for line in landmark_document["warnings"]:
        warn(line, where)
    return placed, points, source, chosen, landmark_document


def _parameters(voxels_per_thickness, frame_spec):
    """The manifest's parameters of stage 05."""
    return {
        "table_4_2_fractions": [0.05, 0.10],
        "voxels_per_thickness": voxels_per_thickness,
        "table_4_2_cores": "stage 04's core at its fraction; others extrapolated from grids h and 2h "
        "(pipeline.mesh.layers.core_integrals)",
        "layer_splits": {"fractions": list(SPLIT_FRACTIONS)},
        "frame": {**FRAME_DEFAULTS, **(frame_spec or {})},
    }


def _landmarks(placed, landmarks_path):
    """The landmarks used (mesh coordinates, mm) and where they come from: the hand-placed file, or the rules."""
    if landmarks_path is None:
        return placed["points"], {"kind": "placed by rules", "rules": "pipeline/anatomy/landmark_rules.py"}
    points = markups.read_landmarks(landmarks_path)
    markups.require_labels(points, landmarks.LABELS, landmarks_path)
    return points, {"kind": "hand-placed", "file": files.recorded_path(landmarks_path)}


def _stage_04_cores(layers_dir, layer_report):
    """Bone -> (fraction, core vertices, core faces) of the cores stage 04 wrote (empty where a bone has none)."""
    cores = {}
    for bone, entry in layer_report.items():
        core_file = entry.get("core_stl")
        empty = (np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
        core_v, core_f = load_mesh(Path(layers_dir) / core_file, "mm")[:2] if core_file else empty
        cores[bone] = (entry["thickness_fraction"], core_v, core_f)
    return cores


def landmarks_file_for(specimen):
    """The hand-placed landmarks file of a specimen, or None when the rules place them.

    ``[model] landmarks``: ``"auto"`` (default) takes ``landmarks.mrk.json`` or
    ``landmarks.fcsv`` from the specimen folder when there is one; ``"rules"``
    always places them; any other value names a file in the folder, which
    must exist.
    """
    setting = specimen.section("model")["landmarks"]
    if setting == "rules":
        return None
    if setting == "auto":
        for name in ("landmarks.mrk.json", "landmarks.fcsv"):
            if (specimen.root / name).is_file():
                return specimen.root / name
        return None
    path = specimen.root / setting
    if not path.is_file():
        raise UserError(
            specimen.toml_path,
            f"[model] landmarks = {setting!r}: no such file in {specimen.root} "
            "(use 'auto' or 'rules' to have the pipeline place them)",
        )
    return path


@files.specimen_run  # paths recorded relative to out_root (docs/design.md, "Paths in the outputs")
def run_specimen(specimen, out_root="outputs", voxels_per_thickness=None):
    """Stage 05 for a specimen: ``outputs/<name>/05_inertia/`` (``voxels_per_thickness``: see :func:`run`)."""
    stage_root = Path(out_root) / specimen.name
    for stage, command in (("03_repair", "repair"), ("04_layers", "layers")):
        files.require_stage(stage_root / stage, command, specimen.root)
    landmarks_path = landmarks_file_for(specimen)
    return run(
        stage_root / "03_repair",
        stage_root / "04_layers",
        stage_root / STAGE,
        landmarks_path=landmarks_path,
        extra_inputs=[specimen.toml_path],
        species=specimen.settings["species"],
        title=specimen.name,
        voxels_per_thickness=voxels_per_thickness,
        frame_spec=specimen.section("frame"),
    )


def add_arguments(parser):
    """The arguments of ``python -m pipeline inertia`` (:func:`pipeline.cli.build_parser` assembles the commands)."""
    parser.add_argument(
        "stage_dirs",
        nargs="*",
        type=Path,
        metavar="DIR",
        help="the folders of stage 03 (repaired bones) and stage 04 (layers), in that order",
    )
    parser.add_argument(
        "-o",
        "--output",
        type=arguments.output_folder,
        metavar="DIR",
        help="output folder (file mode); a file name such as out.json is refused",
    )
    arguments.specimen(parser)
    parser.add_argument(
        "--voxels-per-thickness",
        type=float,
        help="finer of the two grids of the Table 4.2 cores stage 04 did not make: voxels per cortical "
        "thickness (default: h = cbrt(V)/100, i.e. 5 at f = 0.05)",
    )
    parser.add_argument("--json", action="store_true", help="print bodies.json as one JSON document")
