"""The arguments of ``python -m pipeline export`` (stage 08), beside :mod:`pipeline.stages.export` (a stage
module holds at most 250 lines); :func:`pipeline.cli.build_parser` assembles the commands."""

from pathlib import Path

from ..core import arguments


def add_arguments(parser):
    """Declare the arguments of ``export`` on its parser: KIND --input FILE -o FILE, or --specimen (every kind)."""
    parser.description = (
        "With --specimen: stage 08, every kind into outputs/<name>/08_export/ (chain.xml and "
        "meshes/, chain.mat, chain.npz, bodies.csv, bodies.md, elements.csv, export.json). In file "
        "mode: one kind of one model input to one file, -o FILE (mjcf also writes its mesh assets "
        "into meshes/ beside FILE when --meshes is given)."
    )
    parser.add_argument(
        "kind",
        nargs="?",
        default="all",
        choices=("mjcf", "statespace", "bodies", "elements", "all"),
        help="mjcf: chain.xml for MuJoCo; statespace: A, B, C, D, M, D_damping, K, h (.mat for "
        "MATLAB, .npz); bodies: .csv or .md; elements: .csv; all (the default): only with "
        "--specimen",
    )
    parser.add_argument("--input", type=Path, help="model_input.json (file mode), e.g. stage 06's or fit/'s")
    parser.add_argument(
        "--model", type=Path, help="its model.json, checked against it (default: model.json beside the input, if there)"
    )
    parser.add_argument(
        "--meshes",
        type=Path,
        metavar="DIR",
        help="mjcf: the repaired bones (a stage 03 folder, mesh coordinates, mm) as mesh geoms; "
        "without it the geoms are inertia-equivalent ellipsoids",
    )
    parser.add_argument("--frame", type=Path, help="mjcf with --meshes: stage 05's frame.json (mesh -> model frame)")
    parser.add_argument(
        "-o",
        "--output",
        type=arguments.output_file,
        metavar="FILE",
        help="the one file to write (file mode): .xml (mjcf), .mat or .npz (statespace), "
        ".csv or .md (bodies), .csv (elements); a folder is refused",
    )
    arguments.force(parser)
    arguments.specimen(parser, "run stage 08 on raw_ct/<name> (writes every kind)")
    parser.add_argument("--json", action="store_true", help="print export.json (file mode: what was written) as JSON")
