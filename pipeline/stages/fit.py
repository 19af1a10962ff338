"""The fit files of stage 06 (``06_model/fit/``) and of ``python -m pipeline fit``.

:func:`write_fit_files` writes what :func:`pipeline.inference.fit.run` identified; :func:`write_fit` runs the
fit and writes it as a folder of its own, with a manifest.
"""

from pathlib import Path

from ..core import arguments, files
from ..core.errors import UserError, blame
from ..core.specimen_files import not_a_file_phrase
from ..inference import fit, targets
from ..report.fit_markdown import fit_markdown
from ..report.fit_plot import fit_plot


def write_fit_files(directory, model_input, result, identified, title):
    """``fit.json``, ``model_input.json`` (identified), ``fit.md`` and ``fit.png`` into an existing folder."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    curves, points, scalars = fit.plot_data(model_input, identified, result["targets"] + result["hold_out"])
    files.write_json_atomic(directory / "fit.json", result)
    files.write_json_atomic(directory / "model_input.json", identified)
    files.write_text_atomic(directory / "fit.md", fit_markdown(result, title))
    fit_plot(directory / "fit.png", curves, points, scalars, title)


def write_fit(
    out_dir,
    model_input,
    target_list,
    free_names,
    hold_out=(),
    n_starts=None,
    title="Fit",
    inputs=(),
    parameters=None,
    source=None,
):
    """Identify and write the fit files into ``out_dir``, built as a temporary sibling with a manifest.

    A failed fit leaves nothing. ``n_starts`` None: :data:`pipeline.inference.fit.N_STARTS`.
    Returns the fit result (``fit.json``).
    """
    n_starts = fit.N_STARTS if n_starts is None else n_starts
    with blame(source):
        result, identified = fit.run(model_input, target_list, free_names, hold_out, n_starts)
    files.write_stage(
        out_dir,
        "fit",
        list(inputs),
        {"free": list(free_names), "hold_out": list(hold_out), "n_starts": int(n_starts), **(parameters or {})},
        lambda tmp: write_fit_files(tmp, model_input, result, identified, title),
    )
    return result


def add_arguments(parser):
    """The arguments of ``python -m pipeline fit`` (:func:`pipeline.cli.build_parser` assembles the commands)."""
    parser.add_argument("--input", type=Path, help="model_input.json to start from (stage 06's, SI)")
    parser.add_argument(
        "--targets", type=Path, help="targets CSV: quantity,frequency_hz,value,phase_deg,sd,unit,source"
    )
    parser.add_argument(
        "--free",
        nargs="+",
        metavar="NAME",
        help="free parameters: ELEMENT, ELEMENT.stiffness or ELEMENT.damping (element names of the input)",
    )
    parser.add_argument(
        "--hold-out",
        nargs="+",
        default=[],
        metavar="QUANTITY",
        help="quantities (or 'phase') predicted by the identified model, not fitted",
    )
    parser.add_argument(
        "--starts", type=int, metavar="N", help="optimizer starts, the first the initial model (default 6)"
    )
    parser.add_argument(
        "-o",
        "--output",
        type=arguments.output_folder,
        metavar="DIR",
        help="folder to write fit.json, model_input.json (identified), fit.md, fit.png "
        "(a file name such as fit.json is refused)",
    )
    arguments.specimen(parser, "run stage 06 of raw_ct/<name>, whose [fit] writes outputs/<name>/06_model/fit/")
    parser.add_argument("--json", action="store_true", help="print fit.json as one JSON document")


def specimen_fit(specimen):
    """The ``[fit]`` of a specimen, checked: None without targets, else a dict.

    ``free``, ``hold_out`` and ``n_starts`` are checked by
    :func:`pipeline.core.specimen.load_specimen`; here what needs the targets.

    Returns
    -------
    dict or None
        ``targets_path``, ``targets`` (parsed), ``free``, ``hold_out``, ``n_starts``.
    """
    settings = specimen.section("fit")
    source = specimen.toml_path
    if not settings["targets"]:
        for key in ("free", "hold_out"):
            if settings[key]:
                raise UserError(source, f'[fit] {key} without targets: set [fit] targets = "species" or a CSV file')
        return None
    if not settings["free"]:
        raise UserError(
            source, "[fit] free is empty: name the parameters to identify (ELEMENT, ELEMENT.stiffness, ELEMENT.damping)"
        )
    n_starts = settings["n_starts"]  # its type and range checked where specimen.toml is read
    if settings["targets"] == "species":
        path = fit.shipped_targets(specimen.settings["species"])
        if path is None:
            raise UserError(
                source,
                f'[fit] targets = "species": no shipped targets for species '
                f"{specimen.settings['species']!r} (give a CSV file)",
            )
    else:
        path = specimen.root / settings["targets"]
        if not path.is_file():
            raise UserError(
                source, f"[fit] targets: file {settings['targets']} {not_a_file_phrase(path)} in {specimen.root}"
            )
    return {
        "targets_path": path,
        "targets": targets.read_targets(path),
        "free": list(settings["free"]),
        "hold_out": list(settings["hold_out"]),
        "n_starts": n_starts,
    }
