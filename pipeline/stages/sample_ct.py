"""A CT-like specimen made from real anatomy (``python -m pipeline sample-ct``).

The kernels (voxelize, marching cubes, holes, fragments) and why the
specimen looks the way it does are in :mod:`pipeline.mesh.ct_like`.
:func:`build_specimen` (also :func:`run`, the file wrapper of the CLI) runs
them for every bone of a specimen and writes ``<bone>.stl`` and
``sample_ct.json`` into a folder that is swapped into place in one rename.
Units are mm throughout.
"""

from pathlib import Path

import numpy as np

from ..core import arguments, files
from ..mesh import massprops, topology
from ..core.errors import UserError, blame
from ..core.specimen import load_specimen
from ..core.specimen_files import BONE_NAMES
from ..mesh.ct_like import add_fragments, bone_surface, punch_holes
from ..mesh.stl import load_mesh, write_stl
from ..mesh.voxels import GRID_OFFSET, PAD_VOXELS, grid_voxel_count


#: Bones that get holes: the manubrium of the malleus is thin bone that a CT
#: threshold loses first.
HOLED_BONES = ("malleus",)

#: Damage of the generated specimen (keyword arguments of :func:`punch_holes`
#: and :func:`add_fragments`), recorded in ``sample_ct.json``.
HOLES = {
    "n_round": 7,
    "round_diameter_mm": (0.05, 0.3),
    "ragged_diameter_mm": (0.3, 0.5),
    "region": (0.75, 0.95),
    "ragged_amplitude": 0.3,
}
FRAGMENTS = {"n": 4, "gap_mm": (0.1, 0.3), "voxels": (3, 10)}

#: Largest grid accepted (voxels); a bool grid and its int8 step array each
#: take one byte per voxel.
MAX_VOXELS = 600_000_000


def build_specimen(source_root, target_dir, voxel_mm=0.02, seed=20261213):
    """Write a CT-like specimen made from the closed meshes of a specimen folder.

    For each bone (in the order of :data:`pipeline.core.specimen.BONE_NAMES`):
    voxelize at ``voxel_mm``, surface by marching cubes, punch holes (the
    malleus only, :func:`punch_holes`), add noise fragments
    (:func:`add_fragments`), and write ``<bone>.stl`` (binary, mm, header
    beginning with ``solid`` as 3D Slicer writes it). ``sample_ct.json``
    records the settings and, per bone, the grid, counts, volumes, holes and
    fragments. The folder is built under a temporary name and renamed into
    place, so an interrupted run leaves the old folder (or none).

    Parameters
    ----------
    source_root : path
        Specimen folder with ``specimen.toml`` and closed bone meshes.
    target_dir : path
        Output folder (replaced as a whole).
    voxel_mm : float
        Voxel edge, mm.
    seed : int
        Bone ``k`` of :data:`~pipeline.core.specimen.BONE_NAMES` draws from
        ``numpy.random.default_rng(seed + k)``: the same inputs give the same
        bytes, and a bone's damage does not depend on which others exist.

    Returns
    -------
    dict
        The document written to ``sample_ct.json``.

    Raises
    ------
    UserError
        No such specimen folder or no bones in it, a bone mesh that is not
        closed, a voxel size that is not positive or gives too large a grid.
    """
    voxel_mm = _positive_mm(voxel_mm)
    specimen = load_specimen(source_root)
    bone_paths = specimen.bone_paths()
    if not bone_paths:
        raise UserError(specimen.root, "specimen has no bone meshes")
    sources = {}
    for bone, path in bone_paths.items():
        vertices_mm, faces, _ = load_mesh(path, specimen.mesh_units)
        with blame(path):
            massprops.require_closed(vertices_mm, faces)
        count = grid_voxel_count(vertices_mm, voxel_mm)
        if count > MAX_VOXELS:
            raise UserError(
                path,
                f"voxel size {voxel_mm} mm gives a grid of about {count:.3g} voxels "
                f"(more than {MAX_VOXELS:.0e}): choose a larger voxel",
            )
        sources[bone] = (path, vertices_mm, faces)

    bones, meshes = {}, {}
    for bone, (path, vertices_mm, faces) in sources.items():
        index = BONE_NAMES.index(bone) if bone in BONE_NAMES else len(BONE_NAMES) + list(sources).index(bone)
        rng = np.random.default_rng(seed + index)
        source_volume, _, _ = massprops.volume_integrals(vertices_mm, faces, vertices_mm.mean(axis=0))
        surface_vertices, surface_faces, record = bone_surface(vertices_mm, faces, voxel_mm)
        holes = []
        try:
            if bone in HOLED_BONES:
                surface_vertices, surface_faces, holes = punch_holes(surface_vertices, surface_faces, rng, **HOLES)
                surface_vertices, surface_faces = topology.remove_unused_vertices(surface_vertices, surface_faces)
            out_vertices, out_faces, fragments = add_fragments(
                surface_vertices, surface_faces, rng, voxel_mm, origin_mm=record["origin_mm"], **FRAGMENTS
            )
        except ValueError as error:
            # No room for the damage: the voxels are too coarse for this bone.
            raise UserError(path, f"at voxel size {voxel_mm} mm: {error}; choose a smaller voxel") from None
        meshes[bone] = (out_vertices, out_faces)
        try:
            source = (Path(specimen.name) / path.relative_to(specimen.root)).as_posix()
        except ValueError:
            source = files.display_path(path)
        bones[bone] = {
            # Relative to the specimen's parent, so the report does not depend on the working folder.
            "source": source,
            "source_sha256": files.sha256_file(path),
            "source_faces": int(len(faces)),
            "source_volume_mm3": float(abs(source_volume)),
            "seed": int(seed + index),
            **record,
            "faces": int(len(out_faces)),
            "vertices": int(len(out_vertices)),
            "holes": holes,
            "fragments": fragments,
        }
    document = {
        "generator": "python -m pipeline sample-ct (pipeline.stages.sample_ct)",
        "source_specimen": specimen.name,
        "voxel_mm": voxel_mm,
        "seed": int(seed),
        "units": "mm",
        "parameters": {
            "holes": HOLES,
            "holed_bones": list(HOLED_BONES),
            "fragments": FRAGMENTS,
            "pad_voxels": PAD_VOXELS,
            "grid_offset_voxels": GRID_OFFSET,
        },
        "license": f"a derived work of {specimen.name}: its README.md names the source and license",
        "bones": bones,
    }
    name = specimen.name.encode("ascii", "replace").decode("ascii")
    header_note = f"{name} as CT, voxel {voxel_mm:g} mm, seed {seed}"

    with files.staged_directory(Path(target_dir)) as tmp:
        for bone, (out_vertices, out_faces) in meshes.items():
            write_stl(tmp / f"{bone}.stl", out_vertices, out_faces, header=f"solid {bone} {header_note}"[:80])
        files.write_json_atomic(tmp / "sample_ct.json", document)
    return document


#: Voxel edges sample-ct takes, mm: above 1 mm an ossicle (1-8 mm long) leaves no surface; below 0.1 um
#: no CT scans it (and the grid bound refuses the bone long before).
VOXEL_RANGE_MM = (1e-4, 1.0)


def _positive_mm(voxel_mm):
    """``voxel_mm`` as a float, or a UserError unless it is a finite positive number."""
    try:
        value = float(voxel_mm)
    except (TypeError, ValueError):
        value = float("nan")
    if isinstance(voxel_mm, bool) or not (np.isfinite(value) and value > 0):
        raise UserError("--voxel-mm", f"voxel size must be a positive number of mm, got {voxel_mm!r}")
    if not VOXEL_RANGE_MM[0] <= value <= VOXEL_RANGE_MM[1]:
        raise UserError(
            "--voxel-mm",
            f"voxel size must lie within {VOXEL_RANGE_MM[0]:g} to {VOXEL_RANGE_MM[1]:g} mm "
            f"(docs/errors.md, Limits), got {voxel_mm!r}",
        )
    return value


def run(source_root, target_dir, voxel_mm=0.02, seed=20261213):
    """File wrapper for the CLI (``python -m pipeline sample-ct``): see :func:`build_specimen`."""
    return build_specimen(source_root, target_dir, voxel_mm=voxel_mm, seed=seed)


def add_arguments(parser):
    """The arguments of ``python -m pipeline sample-ct`` (:func:`pipeline.cli.build_parser` assembles the commands)."""
    parser.add_argument("source", type=Path, help="specimen folder with closed bone meshes (raw_ct/openear-alpha)")
    parser.add_argument(
        "-o",
        "--output",
        type=arguments.output_folder,
        required=True,
        metavar="DIR",
        help="folder for the generated STL files (raw_ct/openear-alpha-ct/generated); a file name is refused",
    )
    parser.add_argument("--voxel-mm", type=float, default=0.02, help="voxel edge in mm (default 0.02)")
    parser.add_argument("--seed", type=int, default=20261213, help="random seed of holes and fragments")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON document")
