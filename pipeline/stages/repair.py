"""Stage 03 repair: the bones of ``02_decimate`` repaired to verified closed 2-manifolds.

The kernel, its steps and their measured choices are in :mod:`pipeline.mesh.repair`
(:func:`~pipeline.mesh.repair.repair`). This stage writes, atomically with
``manifest.json``: one binary STL per bone, ``report.json`` (what each step
changed per bone, the fragments removed among it: the stage's one line counts
them, ``--verbose`` names them per bone) and ``massprops.json`` at the
specimen's homogeneous density.
"""

from pathlib import Path

from ..core import arguments, files
from ..core.errors import blame
from ..core.specimen import DEFAULTS
from ..mesh import massprops
from ..mesh.repair import MAX_PATCH_FRACTION, MIN_BONE_EXTENT_MM, MIN_FRAGMENT_FRACTION, repair
from ..mesh.stl import load_mesh, write_stl

STAGE = "03_repair"


def run(
    bone_paths,
    out_dir,
    min_fragment_fraction=MIN_FRAGMENT_FRACTION,
    density_mg_mm3=DEFAULTS["massprops"]["density_mg_mm3"],
    extra_inputs=(),
):
    """Repair bones (STL in mm) into ``out_dir``, atomically with a manifest.

    Returns
    -------
    dict
        The report.
    """
    meshes, reports, props = {}, {}, {}
    for bone, path in bone_paths.items():
        vertices_mm, faces, _ = load_mesh(path, "mm")
        shown = files.display_path(path)
        with blame(shown):
            vertices_mm, faces, report = repair(vertices_mm, faces, min_fragment_fraction, path=shown)
        meshes[bone] = vertices_mm, faces
        reports[bone] = {"source": files.recorded_path(path), **report}
        with blame(path):
            props[bone] = massprops.mass_properties(vertices_mm, faces, density_mg_mm3, path=path, check_closed=False)
    document = {"units": "mm", "bones": reports}
    mass_document = {"density_mg_mm3": density_mg_mm3, "note": "homogeneous density", "bones": props}

    def write(tmp):
        for bone, (vertices_mm, faces) in meshes.items():
            write_stl(tmp / f"{bone}.stl", vertices_mm, faces)
        files.write_json_atomic(tmp / "report.json", document)
        files.write_json_atomic(tmp / "massprops.json", mass_document)

    parameters = {
        "min_fragment_fraction": min_fragment_fraction,
        "min_bone_extent_mm": MIN_BONE_EXTENT_MM,
        "max_patch_fraction": MAX_PATCH_FRACTION,
        "density_mg_mm3": density_mg_mm3,
    }
    files.write_stage(out_dir, STAGE, [*extra_inputs, *bone_paths.values()], parameters, write)
    return document


@files.specimen_run  # paths recorded relative to out_root (docs/design.md, "Paths in the outputs")
def run_specimen(specimen, out_root="outputs", min_fragment_fraction=None):
    """Stage 03 for a specimen: the bones of ``02_decimate`` into ``03_repair``."""
    stage_root = Path(out_root) / specimen.name
    bone_paths = files.stage_bones(stage_root / "02_decimate", "decimate", specimen.root)
    if min_fragment_fraction is None:
        min_fragment_fraction = specimen.section("repair")["min_fragment_fraction"]
    return run(
        bone_paths,
        stage_root / STAGE,
        min_fragment_fraction=min_fragment_fraction,
        density_mg_mm3=specimen.section("massprops")["density_mg_mm3"],
        extra_inputs=[specimen.toml_path],
    )


def add_arguments(parser):
    """The arguments of ``python -m pipeline repair`` (:func:`pipeline.cli.build_parser` assembles the commands)."""
    arguments.stage_io(parser, "STL files in mm (bone name = file name without .stl)")
    parser.add_argument(
        "--min-fragment-fraction",
        type=arguments.ranged("repair.min_fragment_fraction"),
        help="drop components smaller than this fraction of the largest one's area "
        f"(default {DEFAULTS['repair']['min_fragment_fraction']:g})",
    )
