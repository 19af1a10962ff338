"""The arguments of ``python -m pipeline ingest`` (stage 01), beside :mod:`pipeline.stages.ingest` (a stage
module holds at most 250 lines); :func:`pipeline.cli.build_parser` assembles the commands."""

from ..core import arguments


def add_arguments(parser):
    """Declare the arguments of ``ingest`` on its parser: FILE... -o DIR or --specimen, and the reading's settings."""
    arguments.stage_io(
        parser, "mesh files: .stl .vtk .vtp .obj .ply .off .glb .gltf .3mf (bone name = file name without suffix)"
    )
    parser.add_argument("--units", help="units of the files (mm, cm, m, um, in); default mm or specimen.toml")
    parser.add_argument(
        "--density",
        type=arguments.ranged("massprops.density_mg_mm3"),
        help=f"homogeneous density for massprops.json, mg/mm^3 (default {arguments.DEFAULT_DENSITY_MG_MM3:g})",
    )
    parser.add_argument(
        "--species",
        help="species of the bones for the size check (human, guinea-pig); "
        "default specimen.toml, or the generic ossicle range in file mode",
    )
    parser.add_argument("--no-size-check", action="store_true", help="accept a mesh whose size is not an ossicle's")
    arguments.merge_tolerance(parser)
