"""The arguments of ``python -m pipeline check`` (stage 07), beside :mod:`pipeline.stages.check` (a stage
module holds at most 250 lines); :func:`pipeline.cli.build_parser` assembles the commands."""

from ..core import arguments


def add_arguments(parser):
    """Declare the arguments of ``check`` on its parser: --specimen (required), --out-root, --strict, --json."""
    arguments.specimen(parser, "specimen folder raw_ct/<name>", required=True, root_help="outputs root")
    parser.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 when a physical-validation row fails (a numerical-consistency failure always does)",
    )
    parser.add_argument("--json", action="store_true", help="print report.json as one JSON document")
