"""Stage 06 for a specimen: the ossicular chain's model input, then the linear model.

The model input of docs/design.md (SI, model frame) is put together from

* the bodies: stage 05's MIC and stapes (``bodies.json``, ``bodies_si``), or,
  for a specimen without meshes (``[model] bodies = "table-4.3"``), the seed's
  Table 4.3 in the readings the specimen selects (``[readings]``: the MIC
  tensor, the stapes tensor and the stapes mass; :data:`pipeline.core.seed.READINGS`)
  with the centres of gravity given in ``[model.centers_of_mass_mm]``;
* the markers: the landmarks file, in mesh coordinates turned into the model
  frame of stage 05 (``[model] landmarks_frame = "mesh"``), or already in the
  model frame (``"model"``, as the guinea-pig estimates are); mm to m here;
* the force elements of the parameter set (:mod:`pipeline.dynamics.parameters`), with
  the readings of the damaged Table 4.6 entries, **mirrored** when the
  specimen is the other ear than the one the set describes
  (:mod:`pipeline.anatomy.earside`; ``[model] ear``, ``parameters_ear``);
* the cochlear load (``[model] cochlear_load``, on by default): a dashpot on
  the stapes' piston from the species' cochlear input resistance and
  footplate area (:func:`pipeline.dynamics.parameters.cochlear_element`); a species
  without sourced values gets none, and the provenance says so;
* the excitation: a sound pressure level on the species' effective
  tympanic-membrane area (``excitation = "spl"``, the default), or the seed's
  Table 4.7 force (``"table-4.7"``).

Species constants come from :mod:`pipeline.core.species` unless ``[model]`` sets
them; a human specimen never gets a guinea-pig constant, nor the reverse.

:func:`run_specimen` writes ``model_input.json``, ``model.json`` (from :func:`pipeline.dynamics.assembly.assemble`)
and ``lever_ratio.json`` into ``outputs/<name>/06_model/``; a model that is not passive is said so in one line on
stderr. :func:`run` is the file mode: the ``model.json`` of a given model input file.
"""

from pathlib import Path

from ..anatomy import markups
from ..core import files, seed
from . import fit as fit_stage
from ..dynamics import assembly, stability
from ..dynamics import excitation as excitations
from ..dynamics.bodies import model_input_body
from ..dynamics.model_input import (
    LABELS,
    build_model_input,
    check_x_anterior,
    markers_in_model_m,
    model_provenance,
    record_measured_footplate,
    stage_parameters,
    table_4_3_bodies,
    table_4_3_source,
)
from ..core.errors import UserError, blame
from ..inference.readings import variant_requests
from ..inference import fit

STAGE = "06_model"


def landmark_source(path):
    """Where the landmarks of a model come from: stage 05's record (hand-placed or placed by rules), or the file."""
    record = Path(path).with_name("landmarks.json")
    if record.is_file():
        document = files.read_json(record)
        return {**document["source"], "warnings": document["warnings"], "record": files.recorded_path(record)}
    return {"kind": "file", "file": files.recorded_path(path), "warnings": []}


def specimen_model_input(
    specimen, out_root="outputs", spl_db=None, tm_area_mm2=None, readings=None, settings_override=None
):
    """The model input of a specimen and the files it was made from.

    ``readings`` (key -> option) overrides the specimen's ``[readings]``,
    ``settings_override`` keys of its ``[model]`` (stage 06 builds the
    as-printed and other-ear variants this way, without warnings).
    """
    settings = specimen.section("model")
    source = specimen.toml_path
    chosen = seed.validated_readings({**specimen.section("readings"), **(readings or {})})  # checked in load_specimen
    stage_root = Path(out_root) / specimen.name
    landmark_path = _landmark_path(specimen, settings, stage_root)
    points = markups.read_landmarks(landmark_path)
    markups.require_labels(points, LABELS, landmark_path)
    inputs = [specimen.toml_path, landmark_path]
    bodies, body_source, frame_document = _bodies(settings, chosen, stage_root, source, inputs)
    markers = markers_in_model_m(points, None if settings["landmarks_frame"] == "model" else frame_document)
    with blame(landmark_path):
        check_x_anterior(markers)
    provenance = model_provenance(
        specimen, body_source, files.recorded_path(landmark_path), landmark_source(landmark_path)
    )
    model_settings = {**settings, **(settings_override or {})}
    with blame(source):
        document = build_model_input(
            bodies,
            markers,
            model_settings,
            specimen.settings["species"],
            chosen,
            provenance,
            spl_db=spl_db,
            tm_area_mm2=tm_area_mm2,
            source=source,
            quiet=readings is not None or settings_override is not None,
        )
    record_measured_footplate(document, None if frame_document is None else frame_document.get("footplate_area_mm2"))
    return document, inputs


def _landmark_path(specimen, settings, stage_root):
    """The landmarks file of the model: stage 05's (with its bodies), or the specimen folder's."""
    if settings["bodies"] == "stage-05":
        # Stage 05 wrote the landmarks it used: the folder's hand-placed file, or its rules' placement.
        landmark_path = stage_root / "05_inertia" / "landmarks.mrk.json"
    elif settings["landmarks"] in ("auto", "rules"):
        landmark_path = specimen.root / "landmarks.mrk.json"
        if settings["landmarks"] == "rules" or not landmark_path.is_file():
            raise UserError(
                specimen.toml_path,
                "[model] bodies = 'table-4.3' has no meshes to place landmarks on: give [model] landmarks = FILE",
            )
    else:
        landmark_path = specimen.root / settings["landmarks"]
    if settings["bodies"] == "stage-05":
        files.require_stage(stage_root / "05_inertia", "inertia", specimen.root)
    return landmark_path


def _bodies(settings, chosen, stage_root, source, inputs):
    """The bodies (SI), their provenance and stage 05's frame (None for Table 4.3); appends the file read to ``inputs``."""
    if settings["bodies"] == "table-4.3":
        with blame(source):
            return table_4_3_bodies(chosen, settings["centers_of_mass_mm"]), table_4_3_source(chosen), None
    # "stage-05" ([model] bodies is one of the two, checked where specimen.toml is read)
    bodies_path = stage_root / "05_inertia" / "bodies.json"
    document = files.read_json(bodies_path)
    inputs.append(bodies_path)
    bodies = {name: model_input_body(b) for name, b in document["bodies_si"].items()}
    return bodies, "stage 05 (two-density bodies from the meshes)", document["frame"]


def reading_variants(specimen, document, out_root="outputs", spl_db=None, tm_area_mm2=None):
    """The model input with each damaged seed entry as printed (the others as chosen), all as printed, each
    reading's other options (``key.option``), and the parameter set taken as the other ear's.

    The list and what each entry says are :func:`pipeline.inference.readings.variant_requests`; this builds
    each variant's model input from the specimen's files.

    Returns
    -------
    variants : dict
        Name (a reading key, or ``all-as-printed``) -> {``used``: the option
        chosen, ``value_used`` / ``value_as_printed`` (for one-number
        readings), ``applies`` (bool), ``argument``, ``file`` (the variant's
        model input under ``variants/``, or None), ``refused`` (the one-line
        reason the variant is no model, or None)}.
    documents : dict
        File name -> variant model input, to be written under ``variants/``.
    """
    settings = specimen.section("model")
    variants, documents = {}, {}
    for name, entry, readings, override, file_name, label in variant_requests(
        document["readings"], settings["bodies"] == "table-4.3", settings["parameters_ear"], variants
    ):
        if readings is not None or override is not None:
            try:
                variant, _ = specimen_model_input(
                    specimen, out_root, spl_db, tm_area_mm2, readings=readings, settings_override=override
                )
                with blame(label):
                    assembly.assemble(variant)
                entry["file"] = f"variants/{file_name}.json"
                documents[entry["file"]] = variant
            except UserError as error:
                entry["refused"] = str(error)
        variants[name] = entry
    return variants, documents


def run(input_path, out_path, spl_db=None, tm_area_mm2=None, force=False):
    """Stage 06 in file mode: the model (``model.json``) of a model input file, written to ``out_path``.

    ``spl_db`` or ``tm_area_mm2`` replace the input's excitation by that of a
    sound pressure level on the tympanic membrane, along +y at Table 4.7's
    frequency (:func:`pipeline.dynamics.excitation.with_level`, at the
    input's marker and body, KH7 on the MIC by default); without them the
    excitation is the input's, as given.

    Returns
    -------
    dict
        The contents of ``model.json`` (:func:`pipeline.dynamics.assembly.model_document`).
    """
    document = files.read_json_input(input_path)
    if not isinstance(document.get("excitation", {}), dict):
        raise UserError(input_path, f"excitation must be an object with {', '.join(excitations.FILE_KEYS)}")
    with blame(input_path):
        document["excitation"] = excitations.file_mode(document.get("excitation", {}), spl_db, tm_area_mm2)
    files.check_output_file(out_path, [input_path], force)
    with blame(input_path):
        assembled = assembly.assemble(document)
    result = assembly.model_document(document, assembled)
    result["element_passivity"] = stability.warned_element_passivity(document, assembled, input_path)
    files.write_json_atomic(out_path, {"written_by": files.WRITTEN_BY, **result})
    return result


@files.specimen_run  # paths recorded relative to out_root (docs/design.md, "Paths in the outputs")
def run_specimen(specimen, out_root="outputs", spl_db=None, tm_area_mm2=None):
    """Stage 06: ``model_input.json``, ``model.json``, ``lever_ratio.json``, ``readings.json``, ``variants/``.

    With ``[fit]`` in specimen.toml, also ``fit/`` (:mod:`pipeline.inference.fit`,
    :func:`pipeline.stages.fit.write_fit_files`): the identified model input, ``fit.json``, ``fit.md`` and ``fit.png``.
    """
    document, inputs = specimen_model_input(specimen, out_root, spl_db, tm_area_mm2)
    with blame(f"{specimen.root} (model input)"):
        result = assembly.assemble(document)
        lever = assembly.lever_ratio(document["markers"])
    model_document = assembly.model_document(document, result)
    lever_document = {**lever, "axis": "KH5-KA1", "units": "m"}
    out_dir = Path(out_root) / specimen.name / STAGE
    model_document["element_passivity"] = stability.warned_element_passivity(
        document, result, files.display_path(out_dir)
    )
    variants, variant_documents = reading_variants(specimen, document, out_root, spl_db, tm_area_mm2)
    fit_settings = fit_stage.specimen_fit(specimen)
    if fit_settings is not None:
        inputs.append(fit_settings["targets_path"])
        with blame(specimen.toml_path):
            fitted = fit.run(document, *(fit_settings[k] for k in ("targets", "free", "hold_out", "n_starts")))

    def write(tmp):
        if fit_settings is not None:
            fit_stage.write_fit_files(tmp / "fit", document, *fitted, f"Fit: {specimen.name}")
        files.write_json_atomic(tmp / "model_input.json", document)
        files.write_json_atomic(tmp / "model.json", model_document)
        files.write_json_atomic(tmp / "lever_ratio.json", lever_document)
        files.write_json_atomic(tmp / "readings.json", variants)
        for name, variant in variant_documents.items():
            files.write_json_atomic(tmp / name, variant)

    files.write_stage(out_dir, STAGE, inputs, stage_parameters(document, fit_settings), write)
    return model_document
