"""The arguments of ``python -m pipeline model`` (stage 06), beside :mod:`pipeline.stages.model` (a stage
module holds at most 250 lines); :func:`pipeline.cli.build_parser` assembles the commands."""

from pathlib import Path

from ..core import arguments


def add_arguments(parser):
    """Declare the arguments of ``model`` on its parser: --input FILE -o FILE or --specimen, and the excitation."""
    parser.add_argument("--input", type=Path, help="model_input.json (docs/design.md contract, SI)")
    parser.add_argument(
        "-o",
        "--output",
        type=arguments.output_file,
        metavar="FILE",
        help="model.json to write (one file; a folder is refused)",
    )
    arguments.force(parser)
    arguments.specimen(parser)
    parser.add_argument(
        "--spl-db", type=arguments.ranged("model.spl_db"), help="excitation from this sound pressure level (dB SPL) ..."
    )
    parser.add_argument(
        "--tm-area-mm2",
        type=arguments.ranged("model.tm_area_mm2"),
        help="... on this effective tympanic-membrane area (mm^2)",
    )
    parser.add_argument("--json", action="store_true", help="print model.json as one JSON document")
