"""The pieces of the commands' arguments: argparse types and the options several commands share.

Each command declares its own arguments next to the code that runs it (an
``add_arguments(parser)`` in its stage module, :mod:`pipeline.cohort`, or
:mod:`pipeline.cli` for its own tools); :func:`pipeline.cli.build_parser` only
assembles them. The types here refuse a bad value as argparse's usage error
(one line, exit status 2): a file name where a folder is written, a folder
where one file is, a number outside its ``specimen.toml`` twin's interval.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING
from pathlib import Path

from .specimen import DEFAULTS, range_violation

if TYPE_CHECKING:
    from collections.abc import Callable

#: The homogeneous density of ingest and massprops, mg/mm^3: specimen.toml's default.
DEFAULT_DENSITY_MG_MM3 = DEFAULTS["massprops"]["density_mg_mm3"]

#: Suffixes of the files the pipeline reads and writes: a folder output (-o DIR) named like one is a typo for a file.
FILE_SUFFIXES = (
    ".stl",
    ".vtk",
    ".vtp",
    ".obj",
    ".ply",
    ".off",
    ".glb",
    ".gltf",
    ".3mf",
    ".json",
    ".csv",
    ".md",
    ".mat",
    ".npz",
    ".xml",
    ".png",
    ".gif",
    ".txt",
    ".nrrd",
    ".nii",
    ".gz",
    ".fcsv",
)


def output_folder(text: str) -> Path:
    """argparse type of ``-o`` for a command that writes a folder: a file's name (out.stl) or a file is refused."""
    path = Path(text)
    if path.suffix.lower() in FILE_SUFFIXES:
        raise argparse.ArgumentTypeError(
            f"{text}: this command writes a folder, not a {path.suffix} file; "
            f"give a folder name (e.g. {path.with_suffix('').as_posix() or 'out'})"
        )
    if path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: is a file; this command writes a folder")
    return path


def output_file(text: str) -> Path:
    """argparse type of ``-o`` for a command that writes one file: a folder (existing, or ending in /) is refused."""
    if text.endswith(("/", "\\")) or Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder; this command writes one file: give its name")
    return Path(text)


def ranged(key: str) -> Callable[[str], float]:
    """argparse type of a number option with a ``specimen.toml`` twin: the same interval, from the one table
    (:data:`pipeline.core.specimen.RANGES`), so ``--density 1e30`` is refused as ``density_mg_mm3 = 1e30`` is."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        violation = range_violation(key, value)
        if violation is not None:
            raise argparse.ArgumentTypeError(f"{violation} (as [{key.replace('.', '] ')} in specimen.toml), got {text}")
        return value

    return parse


def stage_io(parser: argparse.ArgumentParser, files_help: str) -> None:
    """FILE... -o DIR, --specimen, --out-root and --json: the arguments of stages 01-04."""
    parser.add_argument("files", nargs="*", type=Path, metavar="FILE", help=files_help)
    parser.add_argument(
        "-o",
        "--output",
        type=output_folder,
        metavar="DIR",
        help="output folder (file mode); a file name such as out.stl is refused",
    )
    specimen(parser)
    parser.add_argument("--json", action="store_true", help="print the report as one JSON document")


def specimen(
    parser: argparse.ArgumentParser,
    help: str = "run on a specimen folder raw_ct/<name>",
    required: bool = False,
    root_help: str = "outputs root for --specimen",
) -> None:
    """--specimen raw_ct/<name> and --out-root DIR (default ``outputs``)."""
    parser.add_argument("--specimen", type=Path, required=required, help=help)
    parser.add_argument("--out-root", type=Path, default=Path("outputs"), help=root_help)


def force(parser: argparse.ArgumentParser) -> None:
    """--force: replace -o FILE even if the pipeline did not write it."""
    parser.add_argument(
        "--force", action="store_true", help="replace -o FILE even if the pipeline did not write it (docs/errors.md)"
    )


def merge_tolerance(parser: argparse.ArgumentParser) -> None:
    """--merge-tolerance T of the mesh readers (ingest, massprops)."""
    # The default lives in pipeline.mesh.formats (MERGE_TOLERANCE); the help says it.
    parser.add_argument(
        "--merge-tolerance",
        type=float,
        metavar="T",
        help="where the exact merge of corners leaves the mesh open, merge corners of open edges "
        "closer than T times the bounding-box diagonal (default 1e-9; 0: off)",
    )
