"""The arguments of ``python -m pipeline uq`` (the uq stage), beside :mod:`pipeline.stages.uq` (a stage
module holds at most 250 lines); :func:`pipeline.cli.build_parser` assembles the commands."""

from pathlib import Path

from ..core import arguments


def add_arguments(parser):
    """Declare the arguments of ``uq`` on its parser: --input or --specimen, the --vary specs, the counts, -o."""
    parser.add_argument("--input", type=Path, help="model_input.json (SI) to perturb")
    parser.add_argument(
        "--specimen",
        type=Path,
        help="raw_ct/<name>: its stage 06 model input and layer splits; without -o runs its uq stage",
    )
    parser.add_argument(
        "--vary",
        nargs="+",
        action="extend",
        default=[],
        metavar="SPEC",
        help="NAME:DIST[:PARAM...], e.g. lig_incudis_posterius.stiffness:lognormal:0.3, "
        "landmark.KH5:normal_mm:0.2, density.trabecular:uniform:1.0:2.8, "
        "reading.stapes_mass:choice",
    )
    parser.add_argument("--samples", type=int, help="Monte-Carlo samples of the quantiles (default 2000)")
    parser.add_argument("--sobol-base", type=int, help="Saltelli's N, a power of 2 (default 256)")
    parser.add_argument("--seed", type=int, help="seed of the samples and the bootstrap (default 20261215)")
    parser.add_argument(
        "-o",
        "--output",
        type=arguments.output_folder,
        metavar="OUT_DIR",
        help="folder for uq.json, uq.md and the figures",
    )
    parser.add_argument("--out-root", type=Path, default=Path("outputs"), help="outputs root for --specimen")
    parser.add_argument("--json", action="store_true", help="print uq.json as one JSON document")
