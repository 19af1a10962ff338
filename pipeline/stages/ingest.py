"""Stage 01 ingest: read the bone meshes, merge vertices, convert to mm, report.

Bones are read by :func:`pipeline.mesh.formats.read_mesh_file` (STL, VTK and
VTP as 3D Slicer saves models, OBJ, PLY, OFF, glTF/GLB, 3MF; corners merged exactly, and within a tolerance where the exact
merge leaves the mesh open). Kernels: :func:`pipeline.mesh.description.mesh_report`
(what a mesh is made of), :func:`pipeline.anatomy.fused.check_chain` and
:func:`pipeline.anatomy.fused.check_sizes`. File wrapper: :func:`run` writes, per bone, a binary STL in mm (so every
later stage reads STL) and, for all bones,
``report.json`` (faces, vertices, boundary edges and loops, components,
degenerate faces, non-manifold and misoriented edges, signed volume and
orientation, bounding box, units), ``massprops.json`` (homogeneous mass
properties of every closed bone at the specimen's density) and
``manifest.json``.

A bone's size is checked against its units and its species: each bone's
length (the largest distance between two of its points) must lie within half
to twice its species' reference length (:func:`pipeline.core.units.check_chain_units`);
a bone that fits only another unit is an error that names it, and a chain
whose bones imply different units is refused. Without a species reference
(an unknown species or bone name) the generic ossicle range applies.
"""

from pathlib import Path

from ..core import files
from ..core.errors import UserError, blame
from ..core.specimen import DEFAULTS, range_violation
from ..anatomy.fused import check_chain, check_sizes
from ..mesh.description import stage_documents, stage_parameters
from ..mesh.massprops import closed_mass_properties
from ..mesh.formats import MERGE_TOLERANCE, check_merge_tolerance, read_bone
from ..mesh.stl import write_stl
from ..core.units import normalize_units
from ..core.specimen_files import missing_bones_message
from ..mesh.segmentation import read_segmentation, segment_names, segment_reports, stage_record

STAGE = "01_ingest"


def run(
    bone_paths,
    out_dir,
    units="mm",
    density_mg_mm3=DEFAULTS["massprops"]["density_mg_mm3"],
    check_size=True,
    extra_inputs=(),
    species=None,
    merge_tolerance=None,
    chain_of=None,
):
    """Ingest bones into ``out_dir`` (written atomically with a manifest).

    Parameters
    ----------
    bone_paths : dict
        Bone name -> mesh path (any suffix of :data:`pipeline.mesh.formats.SUPPORTED_SUFFIXES`).
    out_dir : path
    units : str
        Units of the files.
    density_mg_mm3 : float
        Homogeneous density for ``massprops.json``.
    check_size : bool
        Refuse bones whose size does not fit the units (and the species).
    species : str, optional
        The specimen's species, for the bones' plausible lengths; None: the
        generic ossicle range.
    extra_inputs : sequence of path
        Further files the result depends on (``specimen.toml``), for the manifest.
    merge_tolerance : float, optional
        Corners on open edges closer than this fraction of the bounding-box
        diagonal are merged when the exact merge leaves a bone open (default
        :data:`pipeline.mesh.formats.MERGE_TOLERANCE`).
    chain_of : path, optional
        A specimen's ``specimen.toml``: refuse bones that cannot make the
        model (:func:`check_chain`); None (files given one by one): any bones.

    Returns
    -------
    dict
        The report.
    """
    with blame("--units"):
        units = normalize_units(units)
    merge_tolerance = check_merge_tolerance(MERGE_TOLERANCE if merge_tolerance is None else merge_tolerance)
    bones, reports = {}, {}
    for bone, path in bone_paths.items():
        vertices_mm, faces, reports[bone] = read_bone(path, units, merge_tolerance)
        bones[bone] = (vertices_mm, faces)
    return write_bones(
        bones,
        reports,
        out_dir,
        units,
        density_mg_mm3,
        check_size,
        species,
        bone_paths,
        inputs=[*extra_inputs, *bone_paths.values()],
        extra_parameters={"merge_tolerance": merge_tolerance},
        chain_of=chain_of,
    )


def write_bones(
    bones,
    reports,
    out_dir,
    units,
    density_mg_mm3,
    check_size,
    species,
    paths,
    inputs,
    units_in_file=None,
    extra_document=None,
    extra_parameters=None,
    chain_of=None,
    names=None,
):
    """Check the chain's sizes, then write stage 01: ``<bone>.stl`` (mm), ``report.json``, ``massprops.json``.

    Parameters
    ----------
    bones : dict
        Bone -> (vertices_mm, faces), already in mm.
    reports : dict
        Bone -> its :func:`mesh_report` (with ``source``, ``format``); the
        size check adds ``length_mm``.
    units : str
        The units the lengths were stated in (what the size check judges).
    paths : dict
        Bone -> its file or source, named in messages.
    inputs : list of path
        Files the result depends on, for the manifest.
    units_in_file, extra_document, extra_parameters
        Recorded as given (the segmentation route's file and labels).
    chain_of : path, optional
        A specimen's ``specimen.toml`` (or file): the bones must make the
        model's chain (:func:`check_chain`), and a missing bone is named
        against it. None: any bones (files given one by one).
    names : dict, optional
        Bone -> how a message names its source (``"segment 'Bones' of
        x.seg.nrrd"``); default the file in ``paths``.
    """
    violation = range_violation("massprops.density_mg_mm3", density_mg_mm3)
    if violation is not None:
        raise UserError("--density", f"{violation}, got {density_mg_mm3}")
    with blame(None):  # the kernels name the bone's file (InputError)
        check_chain(bones, reports, species, paths, names, chain_of, check_size)
        for bone, length in (check_sizes(bones, units, species, paths) if check_size else {}).items():
            reports[bone]["length_mm"] = length
    props = {}
    for bone, (vertices_mm, faces) in bones.items():
        with blame(paths.get(bone)):
            props[bone] = closed_mass_properties(
                vertices_mm, faces, density_mg_mm3, reports[bone]["closed"], paths.get(bone)
            )
    document, mass_document = stage_documents(reports, props, density_mg_mm3, units, units_in_file, extra_document)

    def write(tmp):
        for bone, (vertices_mm, faces) in bones.items():
            write_stl(tmp / f"{bone}.stl", vertices_mm, faces)
        files.write_json_atomic(tmp / "report.json", document)
        files.write_json_atomic(tmp / "massprops.json", mass_document)

    parameters = stage_parameters(units, density_mg_mm3, check_size, species, extra_parameters)
    files.write_stage(out_dir, STAGE, inputs, parameters, write)
    return document


@files.specimen_run  # paths recorded relative to out_root (docs/design.md, "Paths in the outputs")
def run_specimen(specimen, out_root="outputs", units=None, density_mg_mm3=None, check_size=True, merge_tolerance=None):
    """Stage 01 for a specimen: ``outputs/<name>/01_ingest/``.

    ``units`` and ``density_mg_mm3`` override specimen.toml when given;
    ``merge_tolerance`` defaults to :data:`pipeline.mesh.formats.MERGE_TOLERANCE`. A
    specimen with ``segmentation = FILE`` has its bones surfaced from that
    label map (:func:`ingest_segmentation`), and ``units``
    are then those of a file that states none.
    """
    out_dir = Path(out_root) / specimen.name / STAGE
    density = specimen.section("massprops")["density_mg_mm3"] if density_mg_mm3 is None else density_mg_mm3
    if specimen.segmentation_path is not None:
        return ingest_segmentation(specimen, out_dir, units=units, density_mg_mm3=density, check_size=check_size)
    bone_paths = specimen.bone_paths()
    if not bone_paths:
        raise UserError(specimen.root, missing_bones_message(specimen.root))
    return run(
        bone_paths,
        out_dir,
        units=units or specimen.mesh_units,
        density_mg_mm3=density,
        check_size=check_size,
        extra_inputs=[specimen.toml_path],
        species=specimen.settings["species"],
        merge_tolerance=merge_tolerance,
        chain_of=specimen.toml_path,
    )


def ingest_segmentation(
    specimen, out_dir, units=None, density_mg_mm3=DEFAULTS["massprops"]["density_mg_mm3"], check_size=True
):
    """Stage 01 for a specimen whose bones come from ``segmentation = FILE``.

    Writes what :func:`run` writes for meshes (through the same
    :func:`write_bones`: ``<bone>.stl``, ``report.json``,
    ``massprops.json``, ``manifest.json``, atomically, after the same
    species-aware size check), so the later stages run unchanged;
    ``report.json`` also holds ``segmentation`` (the record of
    :func:`pipeline.mesh.segmentation.read_segmentation`: file, label values, voxel spacing, geometry).

    Parameters
    ----------
    specimen : pipeline.core.specimen.Specimen
    out_dir : path
    units : str, optional
        Lengths of a file that states no units; default ``mesh_units``.
    density_mg_mm3 : float
    check_size : bool

    Returns
    -------
    dict
        The report.
    """
    path = specimen.segmentation_path
    with blame("--units"):
        default_units = normalize_units(units or specimen.mesh_units)
    surfaces, record = read_segmentation(path, specimen.section("labels"), specimen.toml_path, default_units)
    reports = segment_reports(surfaces, record)
    where, names = segment_names(surfaces, record, path)
    # The surfaces are in mm already (the header's units were applied): checked as mm.
    return write_bones(
        surfaces,
        reports,
        out_dir,
        "mm",
        density_mg_mm3,
        check_size,
        specimen.settings["species"],
        where,
        chain_of=specimen.toml_path,
        names=names,
        inputs=[specimen.toml_path, path],
        **stage_record(record),
    )
