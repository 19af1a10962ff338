"""Command line: ``python -m pipeline <command> ...``.

The CLI only orchestrates: it assembles the commands' parsers (each command
declares its own arguments, :func:`build_parser`), calls a stage's file wrapper and
turns a :class:`~pipeline.core.errors.UserError` into one line on stderr and exit
status 2 (docs/design.md: 0 done, 2 the input is at fault, 1 a check or the tool
failed). A stage that succeeds prints exactly one line on stdout, what it wrote
and its headline figure (:mod:`pipeline.report.stage_lines`); ``--verbose`` adds
its details and the progress bars on stderr (:mod:`pipeline.core.progress`);
warnings (:func:`pipeline.core.errors.warn`, ``logging`` records) always show,
one line each on stderr (:func:`pipeline.core.errors.warnings_to_stderr`).
With ``--json`` a command prints exactly one JSON document on stdout instead
of its line.
"""

import argparse
import importlib
import os
import sys
from pathlib import Path

import numpy as np

from . import __version__
from .core import arguments, files, progress
from .core.arguments import DEFAULT_DENSITY_MG_MM3
from .core.errors import UserError, as_user_error, blame, warn, warnings_to_stderr
from .core.specimen import DEFAULTS, load_specimen
from .core.threads import single_blas_thread

#: The stages in pipeline order: (number, name, one-line description).
STAGES = (
    ("01", "ingest", "read STL/VTK/VTP/OBJ/PLY/OFF/glTF/3MF, merge vertices, convert to mm, report topology"),
    ("02", "decimate", "quadric decimation to a target face count, boundary kept"),
    ("03", "repair", "fill holes, drop fragments, fix winding, verify a closed manifold"),
    ("04", "layers", "cortical shell and trabecular core (t = f cbrt V), two-density mass properties"),
    ("05", "inertia", "model frame, MIC and stapes bodies, landmarks; Tables 4.1-4.3"),
    ("06", "model", "ear side, readings, loads, the linear 9-DOF model M, D, K, h; with [fit] the identified model"),
    ("07", "check", "modes, responses, figures, animations and the check report"),
    ("08", "export", "MJCF for MuJoCo, state space for MATLAB and python-control (.mat, .npz), tables"),
)

TOOLS = (
    ("massprops", "exact mass properties of one closed mesh"),
    ("sample-ct", "build the CT-like specimen raw_ct/openear-alpha-ct from openear-alpha"),
    ("scale", "eq. 4.5: the stiffness scale factor between species (Table 4.5)"),
    ("analyze", "eigenfrequencies and classified modes of a model.json"),
    ("fit", "identify element factors of a model input against measured targets (CSV)"),
    ("summary", "one screen: every specimen's frequencies, lever ratio, check counts"),
    ("uq", "uncertainty and Sobol sensitivity of the headline numbers (a specimen's outputs/<name>/uq/)"),
    ("cohort", "every stage of many specimens as Dask tasks, and the cohort table"),
)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit 2)."""

    def error(self, message):
        raise UserError(self.prog, message)


class _Command(_Parser):
    """A command's parser, whose arguments its module declares when the command is parsed or its help shown.

    ``declare``: the dotted name of the module whose ``add_arguments(parser)`` declares them (imported then,
    so a command imports only its own module: docs/design.md, "Import costs"), or a function of this module.
    """

    def __init__(self, *args, declare=None, **kwargs):
        super().__init__(*args, **kwargs)
        self._declare = declare

    def declared(self):
        """This parser, with its command's arguments declared (once)."""
        declare, self._declare = self._declare, None
        if isinstance(declare, str):
            # lazy: every command's modules together cost 2.1 s at import, ingest's 1.1 s (docs/design.md, Import costs)
            declare = importlib.import_module(declare).add_arguments
        if declare is not None:
            declare(self)
        return self

    def parse_known_args(self, args=None, namespace=None):
        return super(_Command, self.declared()).parse_known_args(args, namespace)

    def format_usage(self):
        return super(_Command, self.declared()).format_usage()

    def format_help(self):
        return super(_Command, self.declared()).format_help()


def _epilog():
    lines = ["stages (python -m pipeline <stage> FILE... -o OUT, or --specimen raw_ct/<name>):"]
    lines += [f"  {nn} {name:<10} {text}" for nn, name, text in STAGES]
    lines += ["tools:"] + [f"     {name:<10} {text}" for name, text in TOOLS]
    return "\n".join(lines)


def build_parser():
    """The command line: the options of every command, then each command's parser (:data:`COMMANDS`).

    Each command's arguments are declared by its own module (``add_arguments(parser)``), on first use of
    its parser (:class:`_Command`); this only assembles them.
    """
    parser = _Parser(
        prog="python -m pipeline",
        description="CT surface meshes of the middle-ear ossicles to mass properties and a 9-DOF model.",
        epilog=_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    common = _Parser(add_help=False)
    for target, default in ((parser, False), (common, argparse.SUPPRESS)):
        target.add_argument(
            "--quiet", action="store_true", default=default, help="no progress bars (even with --verbose)"
        )
        target.add_argument(
            "--verbose",
            action="store_true",
            default=default,
            help="a stage's details on stderr, and progress bars on a terminal (default: one line)",
        )
    commands = parser.add_subparsers(dest="command", metavar="command", parser_class=_Command)
    for name, declare, handler, text in COMMANDS:
        commands.add_parser(name, parents=[common], help=text, declare=declare).set_defaults(handler=handler)
    return parser


def _files_or_specimen(args):
    """Validate the two ways of calling a stage; returns the loaded specimen or None."""
    if args.specimen and args.files:
        raise UserError(args.specimen, "give either FILE... -o OUT or --specimen, not both")
    if args.specimen:
        return load_specimen(args.specimen)
    if not args.files:
        raise UserError(None, "no input: give FILE... -o OUT or --specimen raw_ct/<name>")
    if args.output is None:
        raise UserError(args.files[0], "no output folder: add -o DIR")
    return None


def _stage_done(args, stage, document, folder, specimen=None, extra=None):
    """The stage's result: its document for ``--json``, else its one line on stdout and, with --verbose, its details.

    ``folder``: what the stage wrote (a folder, or one file); ``extra``: numbers read beside the document
    (:func:`pipeline.report.stage_lines.line`).
    """
    if getattr(args, "json", False):
        return document
    from .report import stage_lines  # lazy: make's CODE_<stage> lists follow it (docs/design.md, Import costs)

    folder = Path(folder)
    print(stage_lines.line(stage, None if specimen is None else specimen.name, folder, document, extra))
    if progress.verbose():
        stage_folder = folder if folder.is_dir() else folder.parent if folder.name == "report.md" else None
        manifest = None if stage_folder is None else stage_folder / "manifest.json"
        written = (
            [entry["path"] for entry in files.read_json(manifest)["outputs"]]
            if manifest is not None and manifest.is_file()
            else [files.display_path(folder)]
        )
        for text in stage_lines.details(stage, document, written):
            progress.info(text)
    return None


def _stage_folder(args, specimen, stage):
    """Where a stage wrote: outputs/<name>/<NN_stage>/ with --specimen, else -o."""
    return Path(args.out_root) / specimen.name / stage if specimen is not None else Path(args.output)


def _bone_name(path):
    return Path(path).name.rsplit(".", 1)[0].lower()


def _ingest(args):
    from .stages import ingest  # lazy: a command imports only its own modules (docs/design.md, Import costs)

    specimen = _files_or_specimen(args)
    if specimen is not None:
        report = ingest.run_specimen(
            specimen,
            args.out_root,
            units=args.units,
            density_mg_mm3=args.density,
            check_size=not args.no_size_check,
            merge_tolerance=args.merge_tolerance,
        )
    else:
        report = ingest.run(
            _named_files(args),
            args.output,
            units=args.units or "mm",
            density_mg_mm3=DEFAULT_DENSITY_MG_MM3 if args.density is None else args.density,
            check_size=not args.no_size_check,
            species=args.species,
            merge_tolerance=args.merge_tolerance,
        )
    return _stage_done(args, ingest.STAGE, report, _stage_folder(args, specimen, ingest.STAGE), specimen)


def _named_files(args):
    names = [_bone_name(p) for p in args.files]
    if len(set(names)) != len(names):
        raise UserError(args.files[0], "two input files have the same name; bone names must differ")
    return dict(zip(names, args.files))


def _decimate(args):
    from .stages import decimate  # lazy: a command imports only its own modules (docs/design.md, Import costs)

    specimen = _files_or_specimen(args)
    if specimen is not None:
        report = decimate.run_specimen(specimen, args.out_root, target_faces=args.target_faces, ratio=args.ratio)
    else:
        target = (
            args.target_faces
            if args.target_faces is not None or args.ratio is not None
            else DEFAULTS["decimate"]["target_faces"]
        )
        report = decimate.run(_named_files(args), args.output, target_faces=target, ratio=args.ratio)
    return _stage_done(args, decimate.STAGE, report, _stage_folder(args, specimen, decimate.STAGE), specimen)


def _repair(args):
    from .stages import repair  # lazy: a command imports only its own modules (docs/design.md, Import costs)

    specimen = _files_or_specimen(args)
    if specimen is not None:
        report = repair.run_specimen(specimen, args.out_root, min_fragment_fraction=args.min_fragment_fraction)
    else:
        fraction = repair.MIN_FRAGMENT_FRACTION if args.min_fragment_fraction is None else args.min_fragment_fraction
        report = repair.run(_named_files(args), args.output, min_fragment_fraction=fraction)
    return _stage_done(args, repair.STAGE, report, _stage_folder(args, specimen, repair.STAGE), specimen)


def _layer_settings(args, specimen=None):
    settings = dict(specimen.section("layers") if specimen else DEFAULTS["layers"])
    for key, value in (
        ("thickness_fraction", args.thickness_fraction),
        ("cortical_density_mg_mm3", args.cortical_density),
        ("trabecular_density_mg_mm3", args.trabecular_density),
    ):
        if value is not None:
            settings[key] = value
    return settings


def _layers(args):
    # lazy: a command imports only its own modules (docs/design.md, Import costs)
    from .mesh.layers import layer_bone
    from .mesh.stl import load_mesh
    from .stages import layers

    if args.specimen is None and args.files and args.output is None:
        if len(args.files) != 1:
            raise UserError(args.files[0], "without -o give one mesh, whose record is printed")
        vertices_mm, faces, _ = load_mesh(args.files[0], "mm")
        with blame(args.files[0]):
            record = layer_bone(vertices_mm, faces, **_layer_settings(args), path=args.files[0])[4]
        if not args.json:
            print(f"cortical thickness {record['thickness_mm']:.6g} mm")
            for part in ("cortical", "trabecular", "combined"):
                if record[part] is None:
                    print(f"{part:<10} none (the bone is thinner than twice the thickness)")
                else:
                    print(
                        f"{part:<10} {record[part]['mass_mg']:.6g} mg, principal moments "
                        + " ".join(f"{m:.6g}" for m in record[part]["principal_moments_mg_mm2"])
                        + " mg*mm^2"
                    )
            return None
        return record
    specimen = _files_or_specimen(args)
    if specimen is not None:
        report = layers.run_specimen(specimen, args.out_root, **_layer_settings(args, specimen))
    else:
        report = layers.run(_named_files(args), args.output, **_layer_settings(args))
    return _stage_done(args, layers.STAGE, report, _stage_folder(args, specimen, layers.STAGE), specimen)


def _inertia(args):
    from .stages import inertia  # lazy: a command imports only its own modules (docs/design.md, Import costs)

    if args.specimen and args.stage_dirs:
        raise UserError(args.specimen, "give either DIR DIR -o OUT or --specimen, not both")
    if args.voxels_per_thickness is not None and not 0 < args.voxels_per_thickness <= 100:
        raise UserError("--voxels-per-thickness", f"must lie in (0, 100], got {args.voxels_per_thickness:g}")
    if args.specimen:
        specimen = load_specimen(args.specimen)
        document = inertia.run_specimen(specimen, args.out_root, voxels_per_thickness=args.voxels_per_thickness)
        return _stage_done(args, inertia.STAGE, document, _stage_folder(args, specimen, inertia.STAGE), specimen)
    if len(args.stage_dirs) != 2 or args.output is None:
        raise UserError(None, "give the stage 03 and stage 04 folders and -o OUT, or --specimen raw_ct/<name>")
    for folder in args.stage_dirs:
        if not (folder / "manifest.json").is_file():
            raise UserError(folder, "not a finished stage folder (no manifest.json)")
    document = inertia.run(*args.stage_dirs, args.output, voxels_per_thickness=args.voxels_per_thickness)
    return _stage_done(args, inertia.STAGE, document, Path(args.output))


def _model(args):
    from .stages import model  # lazy: a command imports only its own modules (docs/design.md, Import costs)

    if args.specimen:
        if args.input:
            raise UserError(args.specimen, "give either --input FILE -o OUT or --specimen, not both")
        specimen = load_specimen(args.specimen)
        document = model.run_specimen(specimen, args.out_root, args.spl_db, args.tm_area_mm2)
        folder = Path(args.out_root) / specimen.name / model.STAGE
        fit_path = folder / "fit" / "fit.json"
        extra = {
            "lever_ratio": files.read_json(folder / "lever_ratio.json")["ratio"],
            "identified": [f"{p['name']} x {p['factor']:.3g}" for p in files.read_json(fit_path)["parameters"]]
            if fit_path.is_file()
            else None,
        }
        return _stage_done(args, model.STAGE, document, folder, specimen, extra)
    if args.input is None or args.output is None:
        raise UserError(None, "give --input model_input.json -o model.json, or --specimen raw_ct/<name>")
    if (args.spl_db is None) != (args.tm_area_mm2 is None):
        raise UserError("--spl-db", "give both --spl-db and --tm-area-mm2, or neither (Table 4.7)")
    document = model.run(args.input, args.output, args.spl_db, args.tm_area_mm2, args.force)
    return _stage_done(args, model.STAGE, document, Path(args.output))


def _fit(args):
    # lazy: a command imports only its own modules (docs/design.md, Import costs)
    from .inference import fit, targets
    from .stages import fit as fit_stage, model

    if args.specimen:
        given = [
            name
            for name, value in (
                ("--input", args.input),
                ("--targets", args.targets),
                ("--free", args.free),
                ("--hold-out", args.hold_out),
                ("--starts", args.starts),
                ("-o", args.output),
            )
            if value
        ]
        if given:
            raise UserError(args.specimen, f"{', '.join(given)} with --specimen: set [fit] in specimen.toml instead")
        specimen = load_specimen(args.specimen)
        if fit_stage.specimen_fit(specimen) is None:
            raise UserError(specimen.toml_path, "no [fit] targets: set [fit] targets, free (and hold_out)")
        model.run_specimen(specimen, args.out_root)
        result = files.read_json(Path(args.out_root) / specimen.name / model.STAGE / "fit" / "fit.json")
    else:
        missing = [
            name
            for name, value in (
                ("--input", args.input),
                ("--targets", args.targets),
                ("--free", args.free),
                ("-o", args.output),
            )
            if not value
        ]
        if missing:
            raise UserError(None, f"give {', '.join(missing)} (or --specimen raw_ct/<name> with [fit])")
        starts = fit.N_STARTS if args.starts is None else args.starts
        if not 1 <= starts <= 100:
            raise UserError("--starts", f"must be from 1 to 100, got {starts}")
        model_input = files.read_json_input(args.input)
        result = fit_stage.write_fit(
            args.output,
            model_input,
            targets.read_targets(args.targets),
            args.free,
            args.hold_out,
            starts,
            title=f"Fit: {args.input}",
            inputs=[args.input, args.targets],
            source=args.input,
        )
    if args.json:
        return result
    for p in result["parameters"]:
        interval = (
            f"{p['ci95_low']:.3g}-{p['ci95_high']:.3g}"
            if p["ci95_low"] is not None and p["ci95_high"] is not None
            else "unbounded"
        )
        print(f"{p['name']}: factor {p['factor']:.4g} (95 % {interval})")
    for u in result["undetermined"]:
        print("not determined by the targets: " + ", ".join(u["parameters"]))
    print(f"cost {result['cost_initial']:.4g} -> {result['cost_final']:.4g}")
    for row in result["hold_out"]:
        print(
            f"hold-out {row['target']}: z {row['z_magnitude'] if row['z_magnitude'] is not None else row.get('z_phase'):+.2f} "
            f"({row['status']})"
        )
    return None


def _analyze_arguments(parser):
    """Declare the arguments of ``analyze`` on its parser: a model.json, its model input, --json."""
    parser.add_argument("model", type=Path, help="model.json (stage 06)")
    parser.add_argument(
        "--input", type=Path, help="its model_input.json (default: beside model.json), for the geometry"
    )
    parser.add_argument("--json", action="store_true", help="print the modes as one JSON document")


def _analyze(args):
    # lazy: a command imports only its own modules (docs/design.md, Import costs)
    from .dynamics import stability
    from .dynamics.summary import modal_summary

    document = files.read_json_input(args.model)
    input_path = args.input or args.model.with_name("model_input.json")
    model_input = files.read_json_input(input_path) if input_path.is_file() or args.input else None
    for key in ("M", "D", "K"):
        if np.shape(document.get(key)) != (9, 9):
            raise UserError(args.model, f"{key} must be a 9x9 matrix")
    summary = modal_summary(*(np.asarray(document[k], dtype=float) for k in ("M", "D", "K")), model_input)
    summary["passivity"], summary["static_stability"], line = stability.model_credibility(document, model_input)
    # Per element: from the model input where it is known, else as model.json recorded it when it was built.
    summary["elements"] = (
        stability.element_passivity(summary["passivity"])
        if model_input is not None
        else document.get("element_passivity")
    )
    if model_input is None and summary["elements"]:
        bad = [f"{name} {part}" for name, e in summary["elements"].items() for part, r in e.items() if not r["passive"]]
        if bad:
            line = "; ".join(
                filter(None, [line, stability.problems_line({"not_passive": bad, "static_stability": {}})])
            )
    if line:
        warn(line, args.model)
    if args.json:
        return summary
    print("undamped frequencies (Hz): " + ", ".join(f"{f:.1f}" for f in summary["undamped_frequencies_hz"]))
    if summary.get("complex_eigenvalues"):
        print(summary["complex_eigenvalues"])
    for k, mode in enumerate(summary["modes"], 1):
        label = mode.get("classification", {}).get("label", "") if mode.get("classification") else ""
        print(f"mode {k}: {mode['natural_frequency_hz']:.1f} Hz, damping ratio {mode['damping_ratio']:.3g} {label}")
    return None


def _check(args):
    from .stages import check  # lazy: a command imports only its own modules (docs/design.md, Import costs)

    specimen = load_specimen(args.specimen)
    document = check.run_specimen(specimen, args.out_root)
    report = args.out_root / document["specimen"] / check.STAGE / "report.md"
    if args.json:
        sys.stdout.write(files.json_text(document))
    else:
        _stage_done(args, check.STAGE, document, report, specimen)
    if document["numerical_failures"]:
        print(
            f"error: {document['numerical_failures']} numerical-consistency checks failed; see {report}",
            file=sys.stderr,
        )
        args.exit_status = 1  # a check of the tool failed: status 1, after the report is written
    elif document["credibility"].get("status") == "suspect" and args.strict:
        print(
            f"error: {document['specimen']} is suspect (--strict): {document['credibility']['reasons'][0]}; "
            f"see {report}",
            file=sys.stderr,
        )
        args.exit_status = 1
    elif document["physical_failures"] and args.strict:
        print(
            f"error: {document['physical_failures']} physical-validation rows failed (--strict); see {report}",
            file=sys.stderr,
        )
        args.exit_status = 1
    return None


def _export(args):
    # lazy: a command imports only its own modules (docs/design.md, Import costs)
    from .stages import export, export_file

    if args.specimen:
        given = [
            name
            for name, value in (
                ("--input", args.input),
                ("--model", args.model),
                ("--meshes", args.meshes),
                ("--frame", args.frame),
                ("-o", args.output),
            )
            if value
        ]
        if given:
            raise UserError(
                args.specimen,
                f"{', '.join(given)} with --specimen: the stage reads stages 03, 05 and 06 "
                "and writes outputs/<name>/08_export/",
            )
        specimen = load_specimen(args.specimen)
        document = export.run_specimen(specimen, args.out_root)
        return _stage_done(args, export.STAGE, document, Path(args.out_root) / specimen.name / export.STAGE, specimen)
    if args.kind == "all":
        raise UserError(
            None,
            "give what to export (mjcf, statespace, bodies, elements) with --input FILE -o FILE, "
            "or --specimen raw_ct/<name> for all of them",
        )
    if args.input is None or args.output is None:
        raise UserError(
            None, f"export {args.kind}: give --input model_input.json -o FILE (or --specimen raw_ct/<name>)"
        )
    result = export_file.export_file(
        args.kind, args.input, args.output, args.model, args.meshes, args.frame, args.force
    )
    if args.json:
        return result
    print(f"wrote {result['output']}" + (f" and {', '.join(result['meshes'])}" if result.get("meshes") else ""))


def _uq(args):
    # lazy: a command imports only its own modules (docs/design.md, Import costs)
    from .inference import specs
    from .stages import uq

    if bool(args.input) == bool(args.specimen):
        raise UserError(None, "give either --input model_input.json or --specimen raw_ct/<name>")
    if args.specimen and args.output is None:
        given = [
            name
            for name, value in (
                ("--vary", args.vary),
                ("--samples", args.samples),
                ("--sobol-base", args.sobol_base),
                ("--seed", args.seed),
            )
            if value
        ]
        if given:
            raise UserError(
                args.specimen, f"{', '.join(given)} without -o: set [uq] in specimen.toml, or add -o OUT_DIR"
            )
        specimen = load_specimen(args.specimen)
        document = uq.run_specimen(specimen, args.out_root)
        out = args.out_root / specimen.name / uq.STAGE
    else:
        if args.output is None:
            raise UserError(args.input, "no output folder: add -o OUT_DIR")
        defaults = load_specimen(args.specimen).section("uq") if args.specimen else DEFAULTS["uq"]
        samples = defaults["samples"] if args.samples is None else args.samples
        base = defaults["sobol_base"] if args.sobol_base is None else args.sobol_base
        seed_value = defaults["seed"] if args.seed is None else args.seed
        uq.check_counts(samples, base, seed_value, "--samples/--sobol-base/--seed")
        if args.specimen:
            specimen = load_specimen(args.specimen)
            # The --vary spreads are checked before any stage output is read (validation at the edge).
            for spec in args.vary or ():
                specs.check_spread(spec, "--vary")
            overrides = uq.budget_with_overrides([], args.vary) if args.vary else None
            context = uq.specimen_context(specimen, args.out_root)
            settings = uq.specimen_settings(specimen)
            budget = (
                overrides
                if overrides is not None
                else uq.specimen_budget(context, settings["vary"], settings["default_budget"])
            )
            model_input, splits, inputs = context["model_input"], context["splits"], context["inputs"]
            path, source = context["model_input_path"], "--vary"
        else:
            if not args.vary:
                raise UserError(args.input, "nothing to vary: give --vary SPEC ...")
            model_input, splits, inputs, path, source = (
                files.read_json_input(args.input),
                None,
                [args.input],
                args.input,
                "--vary",
            )
            budget = uq.budget_with_overrides([], args.vary)
        provenance = {"model_input": files.recorded_path(path), "model_input_sha256": files.sha256_file(path)}
        document = uq.run_files(
            args.output,
            model_input,
            budget,
            splits,
            samples,
            base,
            seed_value,
            inputs,
            f"Uncertainty: {files.display_path(path)}",
            provenance,
            source=source,
        )
        out = args.output
    return _stage_done(args, uq.STAGE, document, out, specimen if args.specimen else None)


def _cohort(args):
    from . import cohort  # lazy: a command imports only its own modules (docs/design.md, Import costs)

    document = cohort.run(
        args.specimens,
        out_root=args.out_root,
        scheduler=args.scheduler,
        workers=args.workers,
        serial=args.serial,
        table_dir=args.table,
        until=args.until,
    )
    if args.json:
        return document
    for entry in document["specimens"]:
        print(f"{entry['specimen']}: {entry['status']}" + (f" ({entry['error']})" if entry.get("error") else ""))
    print(f"cohort table: {document['table']}")
    if document["failed"]:
        args.exit_status = 1
    return None


def _summary_arguments(parser):
    """Declare the arguments of ``summary`` on its parser: --out-root."""
    parser.add_argument("--out-root", type=Path, default=Path("outputs"), help="outputs root")


def _summary(args):
    reports = sorted(args.out_root.glob("*/07_check/report.json"))
    if not reports:
        raise UserError(args.out_root, "no check reports yet: run make all")
    lines = [
        f"{'specimen':<18} {'ear':<6} {'f1, f2, f3 (Hz)':<20} {'lever':>6}  {'physical p/w/f (info)':<22} "
        f"{'numerical':<10} report"
    ]
    for path in reports:
        document = files.read_json_input(path)
        try:
            lines += _summary_lines(document, path)
        except (KeyError, IndexError, TypeError, ValueError, AttributeError) as error:
            raise UserError(
                path,
                f"not a check report this pipeline writes ({type(error).__name__}: {error}); "
                "run its specimen's check again",
            ) from None
    print("\n".join(lines))  # all or nothing: a malformed report leaves no half table
    return None


def _summary_lines(document, path):
    """The summary's lines of one check report (its verdict, first three frequencies, counts, failed rows)."""
    freqs = ", ".join(f"{float(f):.0f}" for f in document["first_three_frequencies_hz"])
    physical = document["counts"]["physical validation"]
    numerical = document["counts"]["numerical consistency"]
    cell = f"{physical['pass']}/{physical['warn']}/{physical['fail']} ({physical['info']})"
    status = "ok" if not numerical["fail"] else f"{numerical['fail']} FAIL"
    verdict = document["credibility"].get("status", "credible")
    status += "" if verdict == "credible" else " SUSPECT"
    lines = [
        f"{document['specimen']:<18} {document['ear']['side']:<6} {freqs:<20} {float(document['lever_ratio']):6.3f}  "
        f"{cell:<22} {status:<10} {path.with_suffix('.md')}"
    ]
    failed = [r["check"] for r in document["rows"] if r["section"] == "physical validation" and r["status"] == "fail"]
    if verdict != "credible":
        lines.append(f"{'':<18} SUSPECT: {document['credibility']['reasons'][0]}")
    if failed:
        lines.append(f"{'':<18} fails: " + "; ".join(failed))
    return lines


def _scale_arguments(parser):
    """Declare the arguments of ``scale`` on its parser: --from and --to species, --json."""
    parser.add_argument("--from", dest="from_species", default="human", help="human or guinea-pig (default human)")
    parser.add_argument(
        "--to", dest="to_species", default="guinea-pig", help="human or guinea-pig (default guinea-pig)"
    )
    parser.add_argument("--json", action="store_true", help="print the factors as one JSON document")


def _scale(args):
    from .dynamics import parameters  # lazy: a command imports only its own modules (docs/design.md, Import costs)

    with blame("--from/--to"):
        result = parameters.scale_factor(args.from_species, args.to_species)
    if args.json:
        return result
    print(
        f"stiffness scale factor c_{result['from']} / c_{result['to']} = {result['factor']:.4g} "
        f"(seed eq. 4.5, Table 4.5; the seed rounds to {result['seed_rounds_to']:.4g})"
    )
    print(
        f"  = (w_{result['from']} / w_{result['to']})^2 = {result['frequency_ratio_squared']:.4g}"
        f"  times  I_{result['from']} / I_{result['to']} = {result['inertia_ratio']:.4g} (sums of the four inertias)"
    )
    print("per element (the same ratio from each inertia alone):")
    for name, value in result["per_element"].items():
        print(f"  {name:<18} {value:.4g}")
    return None


def _sample_ct(args):
    from .stages import sample_ct  # lazy: a command imports only its own modules (docs/design.md, Import costs)

    report = sample_ct.run(args.source, args.output, voxel_mm=args.voxel_mm, seed=args.seed)
    return _stage_done(args, "sample-ct", report, Path(args.output))


def _massprops_arguments(parser):
    """Declare the arguments of ``massprops`` on its parser: one mesh, its density, units and reading, -o FILE."""
    parser.add_argument("mesh", type=Path, help="closed mesh: .stl .vtk .vtp .obj .ply .off .glb .gltf .3mf")
    parser.add_argument(
        "--density",
        type=arguments.ranged("massprops.density_mg_mm3"),
        default=DEFAULT_DENSITY_MG_MM3,
        help=f"density in mg/mm^3 (default {DEFAULT_DENSITY_MG_MM3:g}, as ingest)",
    )
    parser.add_argument("--units", default="mm", help="units of the file: mm (default), cm, m, um, in")
    parser.add_argument("--species", help="species of the bone for the size check (the bone is named by the file)")
    parser.add_argument("--no-size-check", action="store_true", help="accept a mesh whose size is not an ossicle's")
    arguments.merge_tolerance(parser)
    parser.add_argument("--json", action="store_true", help="print the record as one JSON document")
    parser.add_argument(
        "-o",
        "--output",
        type=arguments.output_file,
        metavar="FILE",
        help="also write the record to this JSON file (one file; a folder is refused)",
    )
    arguments.force(parser)


def _massprops(args):
    # lazy: a command imports only its own modules (docs/design.md, Import costs)
    from .anatomy import fused
    from .core.units import normalize_units
    from .mesh import massprops
    from .mesh.formats import MERGE_TOLERANCE, read_mesh

    with blame("--units"):
        units = normalize_units(args.units)
    tolerance = MERGE_TOLERANCE if args.merge_tolerance is None else args.merge_tolerance
    vertices_mm, faces, _ = read_mesh(args.mesh, units, tolerance)
    with blame(args.mesh):
        if not args.no_size_check:
            bone = _bone_name(args.mesh)
            fused.check_sizes({bone: (vertices_mm, faces)}, units, args.species, {bone: args.mesh})
        record = massprops.mass_properties(vertices_mm, faces, args.density, path=args.mesh)
    if args.output:
        files.check_output_file(args.output, [args.mesh], args.force)
        files.write_json_atomic(args.output, {"written_by": files.WRITTEN_BY, **record})
    if not args.json:
        _print_record(record)
        return None
    return record


def _print_record(record):
    print(f"volume           {record['volume_mm3']:.6g} mm^3")
    print(f"mass             {record['mass_mg']:.6g} mg at {record['density_mg_mm3']} mg/mm^3")
    print("centre of mass   " + " ".join(f"{v:.6g}" for v in record["center_of_mass_mm"]) + " mm")
    print("principal moments " + " ".join(f"{v:.6g}" for v in record["principal_moments_mg_mm2"]) + " mg*mm^2")


#: The commands in the order of the help: (name, the module whose ``add_arguments`` declares its arguments or
#: this module's function that does, the handler that runs it, its line in the help).
COMMANDS = (
    ("ingest", "pipeline.stages.ingest_arguments", _ingest, "stage 01: read meshes, merge, units to mm, report"),
    ("decimate", "pipeline.stages.decimate", _decimate, "stage 02: quadric decimation, boundary kept"),
    ("repair", "pipeline.stages.repair", _repair, "stage 03: fill holes, drop fragments, verify a closed manifold"),
    ("layers", "pipeline.stages.layers", _layers, "stage 04: cortical shell and trabecular core"),
    ("inertia", "pipeline.stages.inertia", _inertia, "stage 05: MIC and stapes in the model frame, Tables 4.1-4.3"),
    ("model", "pipeline.stages.model_arguments", _model, "stage 06: the linear 9-DOF model from a model input"),
    (
        "fit",
        "pipeline.stages.fit",
        _fit,
        "identify element factors against measured targets (stage 06 runs it for a specimen's [fit])",
    ),
    ("analyze", _analyze_arguments, _analyze, "undamped frequencies and damped, classified modes of a model"),
    ("check", "pipeline.stages.check_arguments", _check, "stage 07: modes, responses, figures, the check report"),
    (
        "export",
        "pipeline.stages.export_arguments",
        _export,
        "stage 08: MJCF (MuJoCo), state space (.mat, .npz), bodies and elements tables",
    ),
    (
        "uq",
        "pipeline.stages.uq_arguments",
        _uq,
        "uncertainty and sensitivity: quantiles and Sobol indices of the headline numbers",
    ),
    ("cohort", "pipeline.cohort", _cohort, "every stage of every specimen (and the UQ chunks) as Dask tasks"),
    ("summary", _summary_arguments, _summary, "one screen over every specimen's check report"),
    ("scale", _scale_arguments, _scale, "eq. 4.5 stiffness scale factor between species (Table 4.5)"),
    (
        "sample-ct",
        "pipeline.stages.sample_ct",
        _sample_ct,
        "CT-like specimen: voxelize, marching cubes, holes, fragments",
    ),
    ("massprops", _massprops_arguments, _massprops, "exact mass properties of a closed mesh"),
)


def _what_was_read(args):
    """The input a command was given, for a message: --specimen, --input, the first positional path, or the command."""
    for name in ("specimen", "input", "mesh", "source", "inputs", "meshes_dir", "repair_dir"):
        value = getattr(args, name, None) if args is not None else None
        if isinstance(value, (list, tuple)):
            value = value[0] if value else None
        if value:
            return value
    return f"python -m pipeline {getattr(args, 'command', '') or ''}".strip()


def main(argv=None):
    """Entry point; returns the exit status."""
    parser = build_parser()
    args = None
    try:
        args = parser.parse_args(argv)
        progress.set_quiet(getattr(args, "quiet", False))
        progress.set_verbose(getattr(args, "verbose", False))
        if args.command is None:
            parser.print_help()
            return 2
        with single_blas_thread(), warnings_to_stderr():
            result = args.handler(args)
        if getattr(args, "json", False) and result is not None:
            sys.stdout.write(files.json_text(result))
        return getattr(args, "exit_status", 0)
    except UserError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader of stdout went away (`... | head`): nothing more to say, and nothing to say it to.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as error:
        # The file system's refusal (a full or read-only disk, a name too long, a dangling link, a path
        # through a file): the file and the reason, in one line.
        where = error.filename if error.filename is not None else _what_was_read(args)
        print(f"error: {where}: {error.strerror or error}", file=sys.stderr)
        return 2
    except MemoryError:
        print(
            f"error: {_what_was_read(args)}: not enough memory for this input (see docs/errors.md, Limits)",
            file=sys.stderr,
        )
        return 2
    except (ValueError, ArithmeticError) as error:
        # A kernel's own refusal in its own terms (ValueError; numpy's LinAlgError is one), or numbers past
        # what float arithmetic holds: the input it came from, and the kernel's words, in one line.
        if isinstance(error, ValueError) and str(error):
            print(f"error: {as_user_error(error, _what_was_read(args))}", file=sys.stderr)
        else:
            print(
                f"error: {_what_was_read(args)}: {' '.join(str(error).split()) or type(error).__name__}",
                file=sys.stderr,
            )
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
