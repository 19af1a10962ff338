"""Stage 04 layers: the cortical shell and trabecular core of each bone (seed eq. 4.2).

The file wrapper of :mod:`pipeline.mesh.layers` (eq. 4.2, the core, the
shell, the two-density mass properties): :func:`run` writes
``<bone>_core.stl``, ``<bone>_shell.stl``, ``report.json`` and
``manifest.json``; :func:`run_specimen` reads stage 03.
"""

from pathlib import Path

from ..core import arguments, files, progress
from ..core.errors import blame
from ..core.specimen import DEFAULTS as SPECIMEN_DEFAULTS
from ..mesh import layers
from ..mesh.stl import load_mesh, write_stl

STAGE = "04_layers"

#: Defaults of ``[layers]`` in specimen.toml (seed section 4.2, Table 4.2 case c).
DEFAULTS = SPECIMEN_DEFAULTS["layers"]

UNITS = {"length": "mm", "mass": "mg", "density": "mg/mm^3", "inertia": "mg*mm^2"}


def run(
    bone_paths,
    out_dir,
    thickness_fraction=DEFAULTS["thickness_fraction"],
    cortical_density_mg_mm3=DEFAULTS["cortical_density_mg_mm3"],
    trabecular_density_mg_mm3=DEFAULTS["trabecular_density_mg_mm3"],
    voxel_mm=None,
    extra_inputs=(),
):
    """Layer bones (closed STL in mm, stage 03) into ``out_dir``, atomically with a manifest.

    Writes ``<bone>_core.stl`` (not when the core is empty) and
    ``<bone>_shell.stl`` (binary STL, mm) for every bone, ``report.json`` and
    ``manifest.json`` (stage ``04_layers``).

    Parameters
    ----------
    bone_paths : dict
        Bone name -> STL path (mm).
    out_dir : path
    thickness_fraction, cortical_density_mg_mm3, trabecular_density_mg_mm3, voxel_mm
        See :func:`pipeline.mesh.layers.layer_bone`; the same for every bone.
    extra_inputs : sequence of path
        Further inputs for the manifest (specimen.toml).

    Returns
    -------
    dict
        The document written to ``report.json``: ``units`` and ``bones``
        (bone -> ``source``, ``core_stl`` (file name or None), ``shell_stl``
        and the report of :func:`pipeline.mesh.layers.layer_bone`).
    """
    with blame(None):  # the settings' names are specimen.toml's; the command line checked its own already
        f, rho_c, rho_t, voxel_mm = layers.check_settings(
            thickness_fraction, cortical_density_mg_mm3, trabecular_density_mg_mm3, voxel_mm
        )
    meshes, reports = {}, {}
    for bone, path in progress.steps(bone_paths.items(), "layers", total=len(bone_paths)):
        vertices_mm, faces, _ = load_mesh(path, "mm")
        shown = files.display_path(path)
        with blame(shown):
            core_v, core_f, shell_v, shell_f, report = layers.layer_bone_checked(
                vertices_mm, faces, f, rho_c, rho_t, voxel_mm, path=shown
            )
        meshes[bone] = (core_v, core_f, shell_v, shell_f)
        # An STL without triangles is no valid mesh file (pipeline.mesh.stl refuses
        # one): an empty core gets no file and ``core_stl`` null.
        reports[bone] = {
            "source": files.recorded_path(path),
            "core_stl": f"{bone}_core.stl" if len(core_f) else None,
            "shell_stl": f"{bone}_shell.stl",
            **report,
        }
    document = {"units": UNITS, "bones": reports}

    def write(tmp):
        for bone, (core_v, core_f, shell_v, shell_f) in meshes.items():
            if len(core_f):
                write_stl(tmp / f"{bone}_core.stl", core_v, core_f, header=f"{bone} trabecular core, mm")
            write_stl(tmp / f"{bone}_shell.stl", shell_v, shell_f, header=f"{bone} cortical shell, mm")
        files.write_json_atomic(tmp / "report.json", document)

    parameters = {
        "thickness_fraction": f,
        "cortical_density_mg_mm3": rho_c,
        "trabecular_density_mg_mm3": rho_t,
        "voxel_mm": voxel_mm,
        "voxels_per_thickness": layers.VOXELS_PER_THICKNESS,
    }
    files.write_stage(out_dir, STAGE, [*extra_inputs, *bone_paths.values()], parameters, write)
    return document


@files.specimen_run  # paths recorded relative to out_root (docs/design.md, "Paths in the outputs")
def run_specimen(specimen, out_root="outputs", **overrides):
    """Stage 04 for a specimen: the bones of ``03_repair`` into ``04_layers``.

    Settings come from ``[layers]`` of specimen.toml (``thickness_fraction``,
    ``cortical_density_mg_mm3``, ``trabecular_density_mg_mm3``; the defaults
    of :data:`DEFAULTS` where absent); ``overrides`` with those names or
    ``voxel_mm`` replace them unless None.
    """
    known = {*DEFAULTS, "voxel_mm"}
    unknown = set(overrides) - known
    if unknown:
        raise TypeError(f"unknown layer settings: {', '.join(sorted(unknown))}")
    stage_root = Path(out_root) / specimen.name
    bone_paths = files.stage_bones(stage_root / "03_repair", "repair", specimen.root)
    settings = {**DEFAULTS, "voxel_mm": None, **specimen.section("layers")}
    settings.update({k: v for k, v in overrides.items() if v is not None})
    return run(bone_paths, stage_root / STAGE, extra_inputs=[specimen.toml_path], **settings)


def add_arguments(parser):
    """The arguments of ``python -m pipeline layers`` (:func:`pipeline.cli.build_parser` assembles the commands)."""
    arguments.stage_io(
        parser, "closed STL files in mm (bone name = file name without .stl); without -o one file's record is printed"
    )
    parser.add_argument(
        "--thickness-fraction",
        type=arguments.ranged("layers.thickness_fraction"),
        help=f"f of t = f cbrt(V) (default {DEFAULTS['thickness_fraction']:.2f})",
    )
    parser.add_argument(
        "--cortical-density",
        type=arguments.ranged("layers.cortical_density_mg_mm3"),
        help=f"cortical density, mg/mm^3 (default {DEFAULTS['cortical_density_mg_mm3']:g})",
    )
    parser.add_argument(
        "--trabecular-density",
        type=arguments.ranged("layers.trabecular_density_mg_mm3"),
        help=f"trabecular density, mg/mm^3 (default {DEFAULTS['trabecular_density_mg_mm3']:g})",
    )
