"""Segmentation volumes as input: label maps to bone surfaces in LPS mm.

What a micro-CT user holds is rarely a mesh: it is a segmentation, a volume
of integer labels on the scanner's voxel grid. This module reads three kinds
of them and hands stage 01 one closed surface per bone, in the coordinates
the rest of the pipeline uses (LPS, mm: 3D Slicer's STL exports and the
landmark files):

* a 3D Slicer segmentation ``.seg.nrrd``: segments with names, label values
  and layers in the header fields ``Segment<k>_Name``, ``Segment<k>_LabelValue``
  and ``Segment<k>_Layer``; one layer is a 3-D array, several (overlapping
  segments) a 4-D one whose first axis is the layer;
* a plain NRRD label map (``.nrrd``, ``.nhdr``);
* a NIfTI label map (``.nii``, ``.nii.gz``).

The geometry of a volume is one affine map from voxel indices to physical
coordinates, :func:`nrrd_index_to_lps` and :func:`nifti_index_to_lps`: for
NRRD ``space origin`` (the centre of voxel [0, 0, 0]) and ``space directions``
(one vector per axis, spacing included) in the file's ``space``
(``left-posterior-superior``, ``right-anterior-superior`` or
``left-anterior-superior``), for NIfTI the sform (or, without one, the qform)
affine, which is RAS by definition; both converted to LPS by negating x and y
(:data:`LPS_FROM_SPACE`) and to mm (``space units``, NIfTI ``xyzt_units``).

A bone's surface (:func:`mask_surface`) is extracted the way
:mod:`pipeline.mesh.ct_like` extracts one from a voxelized mesh, with the same
kernel (:func:`pipeline.mesh.voxels.surface_from_voxels`: the mask made
well-composed, padded by one empty voxel so that it closes at the volume's
border, marching cubes at level 0.5, no smoothing), in index units, and then
mapped through the affine. A mirrored voxel grid (an affine of negative
determinant) reverses the winding, so the faces are reversed there: the
surface always has a positive signed volume.

Which label is which bone (:func:`resolve_labels`): the specimen's
``[labels]`` table (``malleus = 1``, ``incus = 2``, ``stapes = 3``, ``mic``
for a fused malleus-incus), or, for a ``.seg.nrrd`` without ``[labels]``, the
segment names (case-insensitive ``malleus``, ``incus``, ``stapes``, ``mic``;
other segments are ignored and listed). Unknown bone names, a label absent
from the volume or naming no segment, a label with no voxels and two bones on
one label are one-line :class:`~pipeline.core.errors.UserError` s naming the file
and the key.

Readers: pynrrd and nibabel, small pure-Python packages (wheels of 23 kB
and 3.3 MB, 0.2 and 13 MB installed; they bring only numpy, packaging,
typing-extensions and importlib-resources). SimpleITK reads both formats
with one API, but it is a 53 MB binary wheel (274 MB unpacked, all of ITK)
for what here is header parsing and a reshape, and it interprets a NIfTI
file's orientation by ITK's rules, whereas nibabel hands over the sform and
the qform with their codes, so the choice between them is made, and
recorded, here. pynrrd also gives the ``Segment<k>_...`` key-value fields of
a ``.seg.nrrd`` as plain strings, which is all the segment table needs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core import files
from . import voxels
from .description import mesh_report
from ..core.errors import UserError, blame, warn
from ..core.specimen_files import BONE_NAMES
from ..core.units import mm_per_unit, normalize_units
import nrrd

if TYPE_CHECKING:
    import os

    import numpy.typing as npt
    from collections.abc import Iterable

#: What to do with a segment that holds several bones (here and in :mod:`pipeline.anatomy.fused`).
REMEDY = "split it in 3D Slicer's Segment Editor ('Islands' or 'Scissors') into malleus, incus and stapes"

#: File name endings read, and the reader of each.

SUFFIXES = {".seg.nrrd": "nrrd", ".nrrd": "nrrd", ".nhdr": "nrrd", ".nii.gz": "nifti", ".nii": "nifti"}

#: Physical space of a NRRD file -> the 3x3 matrix that takes its coordinates to LPS.
LPS_FROM_SPACE = {
    "left-posterior-superior": np.diag([1.0, 1.0, 1.0]),
    "right-anterior-superior": np.diag([-1.0, -1.0, 1.0]),
    "left-anterior-superior": np.diag([1.0, -1.0, 1.0]),
}
_SPACE_ALIASES = {"lps": "left-posterior-superior", "ras": "right-anterior-superior", "las": "left-anterior-superior"}

#: NIfTI spatial units (nibabel's names) -> the pipeline's.
_NIFTI_UNITS = {"mm": "mm", "micron": "um", "meter": "m"}


@dataclass(frozen=True)
class LabelVolume:
    """A label map read from a file, with its geometry.

    Attributes
    ----------
    path : pathlib.Path
    kind : str
        ``"seg.nrrd"`` (3D Slicer segmentation), ``"nrrd"`` or ``"nifti"``.
    layers : (n_layers, ni, nj, nk) array of int
        The labels (float labels of the file rounded); a plain label map has one layer.
    index_to_lps : (4, 4) float64
        Voxel index (i, j, k, 1), the centre of the voxel, to LPS mm.
    segments : tuple of dict
        ``name``, ``label``, ``layer``, ``field`` (``"Segment<k>"``) of every
        segment of a ``.seg.nrrd``; empty for a plain label map.
    space : str
        The coordinate system and geometry the file stated, for the report.
    units : str
        Units of the file's lengths (a key of :data:`pipeline.core.units.MM_PER_UNIT`).
    """

    path: Path
    kind: str
    layers: np.ndarray
    index_to_lps: np.ndarray
    segments: tuple
    space: str
    units: str

    @property
    def voxel_spacing_mm(self) -> npt.NDArray[np.float64]:
        """(3,) float: length of each index axis's step, mm."""
        return np.linalg.norm(self.index_to_lps[:3, :3], axis=0)

    @property
    def mirrored(self) -> bool:
        """True when the voxel grid is a mirror image of LPS (negative determinant)."""
        return bool(np.linalg.det(self.index_to_lps[:3, :3]) < 0)


# --- reading ---------------------------------------------------------------------------


def kind_of(path: os.PathLike | str) -> str:
    """The reader (``"nrrd"`` or ``"nifti"``) for a file name; a UserError for any other."""
    name = Path(path).name.lower()
    for suffix, kind in SUFFIXES.items():
        if name.endswith(suffix):
            return kind
    raise UserError(path, "not a segmentation file: expected .seg.nrrd, .nrrd, .nhdr, .nii or .nii.gz")


def read_volume(path: os.PathLike | str, default_units: str = "mm") -> LabelVolume:
    """Read a segmentation or label map.

    Parameters
    ----------
    path : path
    default_units : str
        Units of the file's lengths when the file states none (NRRD without
        ``space units``, NIfTI with ``unknown`` units).

    Returns
    -------
    LabelVolume

    Raises
    ------
    UserError
        Missing or unreadable file, an unknown suffix, a file the reader
        refuses, no geometry (no NRRD ``space``, no NIfTI qform or sform), a
        coordinate system other than LPS, RAS or LAS, unknown units, a
        singular direction matrix, an array that is not 3-D (or 4-D layers),
        non-integer labels (float labels within
        :data:`LABEL_ROUNDING_TOLERANCE` of integers are rounded:
        :func:`integer_labels`).
    """
    path = Path(path)
    kind = kind_of(path)
    if not path.exists():
        raise UserError(path, "no such file")
    if path.is_dir():
        raise UserError(path, "is a directory, not a segmentation file")
    return read_nrrd(path, default_units) if kind == "nrrd" else read_nifti(path, default_units)


#: Voxels a label map may hold (docs/errors.md, Limits): 2^31, a 2 GB volume of one byte a voxel (1290^3; a
#: cropped micro-CT of the ossicles is far smaller). Checked on the header's sizes before the data is read: a
#: 452-byte NIfTI claiming 1500^3 voxels took 3.4 GB before its refusal (issue 21's fuzz).
LABEL_VOXELS_MAX = 2**31


def _require_voxels_within(sizes: Iterable[int], path: os.PathLike | str):
    """Refuse a header whose sizes multiply to more than :data:`LABEL_VOXELS_MAX` (exact integer product)."""
    total = 1
    for size in sizes:
        total *= int(size)
    if total > LABEL_VOXELS_MAX:
        raise UserError(
            path,
            f"declares {' x '.join(str(int(s)) for s in sizes)} = {total:,} voxels, more than "
            f"the {LABEL_VOXELS_MAX:,} a label map may hold (docs/errors.md, Limits): crop it",
        )


def read_nrrd(path: os.PathLike | str, default_units: str = "mm") -> LabelVolume:
    """A NRRD label map or 3D Slicer ``.seg.nrrd`` (see :func:`read_volume`)."""
    try:
        _require_voxels_within(nrrd.read_header(str(path)).get("sizes", ()), path)
        data, header = nrrd.read(str(path))
    except (nrrd.NRRDError, ValueError, TypeError, KeyError, IndexError, OSError, EOFError, zlib.error) as error:
        raise UserError(path, f"not a readable NRRD file ({_one_line(error)})") from None
    segments = segments_of(header, data.ndim, path)
    matrix = header.get("space directions")
    if matrix is None:
        raise UserError(path, "NRRD file has no 'space directions': the voxel grid's position is unknown")
    matrix = np.asarray(matrix, dtype=np.float64)
    spatial = ~np.isnan(matrix).all(axis=1)
    if data.ndim == 3 and spatial.all():
        layers = data[None]
    elif data.ndim == 4 and spatial.sum() == 3:
        layer_axis = int(np.flatnonzero(~spatial)[0])
        layers = np.moveaxis(data, layer_axis, 0)
    else:
        raise UserError(
            path,
            f"a label map must be a 3-D array (or 4-D: layers of a segmentation), "
            f"got {data.ndim}-D with {int(spatial.sum())} spatial axes",
        )
    units = _nrrd_units(header, default_units, path)
    affine = nrrd_index_to_lps(header.get("space"), matrix[spatial], header.get("space origin"), path)
    affine[:3] *= mm_per_unit(units)
    layers = _require_labels(layers, path)
    space = _canonical_space(header.get("space"), path)
    kind = "seg.nrrd" if segments else "nrrd"
    return LabelVolume(path, kind, layers, affine, segments, f"NRRD space {space}", units)


def nrrd_index_to_lps(
    space: str, directions: npt.ArrayLike, origin: npt.ArrayLike | None, path: os.PathLike | str | None = None
) -> npt.NDArray[np.float64]:
    """The index-to-LPS affine of a NRRD header, in the file's length units.

    Parameters
    ----------
    space : str
        The ``space`` field: ``left-posterior-superior``, ``right-anterior-superior``,
        ``left-anterior-superior`` (or ``LPS``, ``RAS``, ``LAS``).
    directions : (3, 3) float
        The ``space directions`` of the three spatial axes, one row per axis
        (spacing included), in ``space``.
    origin : (3,) float or None
        ``space origin``, the centre of voxel [0, 0, 0] in ``space``; None: 0.
    path : path, optional
        Named in errors.

    Returns
    -------
    (4, 4) float64
        ``p_lps = A[:3, :3] @ (i, j, k) + A[:3, 3]``; the columns of
        ``A[:3, :3]`` are the axes' steps.
    """
    to_lps = LPS_FROM_SPACE[_canonical_space(space, path)]
    directions = np.asarray(directions, dtype=np.float64)
    origin = np.zeros(3) if origin is None else np.asarray(origin, dtype=np.float64)
    if (
        directions.shape != (3, 3)
        or origin.shape != (3,)
        or not (np.isfinite(directions).all() and np.isfinite(origin).all())
    ):
        raise UserError(path, "NRRD 'space directions' and 'space origin' must be finite 3-vectors")
    affine = np.eye(4)
    affine[:3, :3] = to_lps @ directions.T
    affine[:3, 3] = to_lps @ origin
    _require_invertible(affine, path)
    return affine


def _canonical_space(space: str | None, path: os.PathLike | str):
    if space is None:
        raise UserError(path, "NRRD file has no 'space' field: the voxel grid's position in the patient is unknown")
    key = str(space).strip().lower()
    key = _SPACE_ALIASES.get(key, key)
    if key not in LPS_FROM_SPACE:
        raise UserError(
            path,
            f"NRRD space {space!r} is not anatomical: expected left-posterior-superior, "
            "right-anterior-superior or left-anterior-superior",
        )
    return key


def _nrrd_units(header: dict, default_units: str, path: os.PathLike | str):
    stated = header.get("space units")
    if stated is None:
        with blame(path):
            return normalize_units(default_units)
    with blame(f"{path}: space units"):
        units = {normalize_units(unit) for unit in stated}
    if len(units) != 1:
        raise UserError(path, f"NRRD 'space units' differ between axes: {list(stated)}")
    return units.pop()


def segments_of(header: dict, ndim: int, path: os.PathLike | str | None = None) -> tuple[dict, ...]:
    """The segments of a 3D Slicer segmentation header, in field order.

    Parameters
    ----------
    header : dict
        NRRD header; the segment fields are strings (``Segment0_Name`` ...).
    ndim : int
        Dimension of the array: in a 4-D file without ``Segment<k>_Layer``
        fields (Slicer before 4.11) segment k is layer k.
    path : path, optional

    Returns
    -------
    tuple of dict
        ``field`` (``"Segment<k>"``), ``name``, ``label`` (int, default 1),
        ``layer`` (int); empty when the header has no ``Segment0_Name``.
    """
    segments = []
    k = 0
    while f"Segment{k}_Name" in header or f"Segment{k}_ID" in header:
        field = f"Segment{k}"
        name = str(header.get(f"{field}_Name", header.get(f"{field}_ID"))).strip()
        try:
            label = int(str(header.get(f"{field}_LabelValue", "1")).strip())
            layer = int(str(header.get(f"{field}_Layer", k if ndim == 4 else 0)).strip())
        except ValueError:
            raise UserError(path, f"{field}_LabelValue and {field}_Layer must be integers") from None
        if layer < 0:  # numpy would read layer -1 as the last one (issue 21)
            raise UserError(path, f"{field}_Layer = {layer}: a layer is numbered from 0")
        segments.append({"field": field, "name": name, "label": label, "layer": layer})
        k += 1
    return tuple(segments)


def read_nifti(path: os.PathLike | str, default_units: str = "mm") -> LabelVolume:
    """A NIfTI-1 or NIfTI-2 label map (see :func:`read_volume`).

    The sform is used when its code is set, else the qform (nibabel's rule);
    a file with neither is refused, as its voxels have no position.
    """
    # lazy: nibabel (docs/design.md, Import costs)
    import nibabel
    from nibabel.filebasedimages import ImageFileError

    try:
        image = nibabel.load(str(path))
        if not isinstance(image, (nibabel.Nifti1Image, nibabel.Nifti2Image)):
            raise ImageFileError(f"a {type(image).__name__}, not NIfTI")
        _require_voxels_within(image.shape, path)  # from the header, before a byte of the data is read
        data = np.asanyarray(image.dataobj)
    except (ImageFileError, ValueError, TypeError, KeyError, OSError, EOFError, zlib.error) as error:
        raise UserError(path, f"not a readable NIfTI file ({_one_line(error)})") from None
    header = image.header
    sform, sform_code = header.get_sform(coded=True)
    qform, qform_code = header.get_qform(coded=True)
    if sform_code:
        affine_ras, which = sform, "sform"
        if qform_code and not np.allclose(qform, sform, atol=1e-4):
            warn("NIfTI sform and qform disagree; the sform is used", path)
    elif qform_code:
        affine_ras, which = qform, "qform"
    else:
        raise UserError(
            path, "NIfTI file has neither a qform nor an sform (both codes 0): the voxel grid's position is unknown"
        )
    while data.ndim > 3 and data.shape[-1] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise UserError(path, f"a label map must be a 3-D array, got shape {data.shape}")
    unit_name = header.get_xyzt_units()[0]
    with blame(path):
        units = normalize_units(_NIFTI_UNITS[unit_name] if unit_name in _NIFTI_UNITS else default_units)
    affine = nifti_index_to_lps(affine_ras, path)
    affine[:3] *= mm_per_unit(units)
    layers = _require_labels(data[None], path)
    return LabelVolume(path, "nifti", layers, affine, (), f"NIfTI {which} (RAS)", units)


def nifti_index_to_lps(affine_ras: npt.ArrayLike, path: os.PathLike | str | None = None) -> npt.NDArray[np.float64]:
    """The index-to-LPS affine of a NIfTI qform or sform (which maps to RAS).

    Parameters
    ----------
    affine_ras : (4, 4) float
    path : path, optional

    Returns
    -------
    (4, 4) float64
    """
    affine = np.diag([-1.0, -1.0, 1.0, 1.0]) @ np.asarray(affine_ras, dtype=np.float64)
    if not np.isfinite(affine).all():
        raise UserError(path, "NIfTI affine is not finite")
    _require_invertible(affine, path)
    return affine


def _require_invertible(affine: npt.NDArray[np.float64], path: os.PathLike | str):
    step = np.linalg.norm(affine[:3, :3], axis=0)
    if not (step > 0).all() or abs(np.linalg.det(affine[:3, :3] / step)) < 1e-6:
        raise UserError(path, "the voxel axes' directions are degenerate (zero spacing or parallel axes)")


def _require_labels(layers: np.ndarray, path: os.PathLike | str):
    """The layers as integer labels (:func:`integer_labels`); a UserError naming ``path`` otherwise."""
    if min(layers.shape[1:]) < 1:
        raise UserError(path, "label map is empty (a zero-length axis)")
    try:
        return integer_labels(layers)
    except ValueError as error:
        raise UserError(path, str(error)) from None


#: A float label is read as the nearest integer when it lies this close to it: resampling and float
#: storage leave 0.999999 for 1, an intensity image has fractions everywhere.
LABEL_ROUNDING_TOLERANCE = 1e-3


def integer_labels(values: npt.ArrayLike, tolerance: float = LABEL_ROUNDING_TOLERANCE) -> np.ndarray:
    """Labels of a label map as integers; float labels rounded when every one is near an integer.

    Parameters
    ----------
    values : ndarray of int, uint, bool or float
        The label map (any shape).
    tolerance : float
        Largest distance of a float value from its nearest integer.

    Returns
    -------
    ndarray
        ``values`` unchanged when of an integer kind; else ``rint(values)``
        as the smallest integer type that holds them (the same
        labels as an integer map would have: the surfaces are the same).

    Raises
    ------
    ValueError
        A NaN or infinite value, a value farther than ``tolerance`` from an
        integer (named, the first in the array's order), a value beyond
        2^31, a type that is neither integer nor float (complex, strings).
    """
    kind = values.dtype.kind
    if kind in "iub":
        return values
    if kind != "f":
        raise ValueError(f"not a label map: its values are {values.dtype}, not integer labels")
    finite = np.isfinite(values)
    if not finite.all():
        raise ValueError(
            f"label map holds NaN or infinite values ({int((~finite).sum())} voxels): "
            "is this an intensity image, not a segmentation?"
        )
    rounded = np.rint(values)
    off = np.abs(values - rounded) > tolerance
    if off.any():
        example = float(values.flat[int(np.flatnonzero(off.ravel())[0])])
        raise ValueError(
            f"label map holds non-integer values, e.g. {example:.6g} "
            f"({int(off.sum())} of {off.size} voxels farther than {tolerance:g} from an integer) - "
            "is this an intensity image, not a segmentation?"
        )
    low, high = (float(rounded.min()), float(rounded.max())) if rounded.size else (0.0, 0.0)
    if low < -(2**31) or high >= 2**31:
        raise ValueError(
            f"label map holds values up to {max(abs(low), abs(high)):.6g}, beyond any label: "
            "is this an intensity image, not a segmentation?"
        )
    return rounded.astype(np.promote_types(np.min_scalar_type(int(low)), np.min_scalar_type(int(high))))


def _one_line(error: BaseException):
    return " ".join(str(error).split()) or type(error).__name__


# --- which label is which bone ----------------------------------------------------------


def resolve_labels(volume: LabelVolume, labels: dict, toml_path: os.PathLike | str) -> tuple[dict, str, list[str]]:
    """Bone -> (layer, label value), from ``[labels]`` or from the segment names.

    Parameters
    ----------
    volume : LabelVolume
    labels : dict
        The specimen's ``[labels]`` table, bone -> label value; empty: match a
        ``.seg.nrrd``'s segment names.
    toml_path : path
        ``specimen.toml``, named in errors about ``[labels]``.

    Returns
    -------
    chosen : dict
        Bone -> ``{"label": int, "layer": int, "segment": str or None}``, in
        the order of :data:`pipeline.core.specimen.BONE_NAMES`.
    labels_from : str
        ``"[labels] of specimen.toml"`` or ``"segment names"``.
    ignored : list of str
        Segments that name no bone (segment names only).

    Raises
    ------
    UserError
        An unknown bone, a label that is not a positive integer, two bones on
        one label, a label absent from the volume (or naming no segment of a
        ``.seg.nrrd``), a label whose voxels are empty; without ``[labels]``,
        a plain label map, no segment named after a bone, or two segments of
        one name.
    """
    file = volume.path.name
    if labels:
        chosen = _from_table(volume, labels, toml_path)
        labels_from, ignored = "[labels] of specimen.toml", []
    else:
        if volume.kind != "seg.nrrd":
            raise UserError(
                toml_path,
                f"segmentation {file} is a plain label map without segment names: "
                "add a [labels] table (malleus = 1, incus = 2, stapes = 3)",
            )
        chosen, ignored = _from_names(volume)
        labels_from = "segment names"
    for bone, choice in chosen.items():
        if not (volume.layers[choice["layer"]] == choice["label"]).any():
            where = (
                f"labels.{bone} = {choice['label']}"
                if labels
                else f"segment {choice['segment']!r} ({choice['field']}_Name)"
            )
            raise UserError(
                toml_path if labels else volume.path,
                f"{where}: the label has no voxels in {file} (the segment is empty)"
                if volume.kind == "seg.nrrd"
                else f"{where}: the label is absent from the volume {file} (labels present: {_present(volume)})",
            )
    ordered = {bone: chosen[bone] for bone in BONE_NAMES if bone in chosen}
    return {bone: {k: c[k] for k in ("label", "layer", "segment")} for bone, c in ordered.items()}, labels_from, ignored


def _from_table(volume: LabelVolume, labels: dict, toml_path: os.PathLike | str):
    file = volume.path.name
    chosen, owner = {}, {}
    for bone, value in labels.items():
        key = f"labels.{bone}"
        if bone not in BONE_NAMES:
            raise UserError(toml_path, f"{key}: unknown bone {bone!r} (known: {', '.join(BONE_NAMES)})")
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise UserError(toml_path, f"{key} must be a positive integer label value, got {value!r}")
        if value in owner:
            raise UserError(
                toml_path,
                f"{key} = {value}: two bones on one label (labels.{owner[value]} = {value}); "
                f"if the label holds both bones, {REMEDY}",
            )
        owner[value] = bone
        if volume.kind == "seg.nrrd":
            named = [s for s in volume.segments if s["label"] == value]
            if not named:
                listed = ", ".join(f"{s['name']!r} = {s['label']}" for s in volume.segments)
                raise UserError(
                    toml_path,
                    f"{key} = {value}: the label is absent from {file}, no segment has it (segments: {listed})",
                )
            if len({s["layer"] for s in named}) > 1:
                listed = ", ".join(f"{s['name']!r} (layer {s['layer']})" for s in named)
                raise UserError(
                    toml_path,
                    f"{key} = {value}: the label is ambiguous in {file}, used in several "
                    f"layers by {listed}; remove [labels] to match by segment name",
                )
            segment = named[0]
            if segment["layer"] >= len(volume.layers):
                raise UserError(
                    volume.path,
                    f"{segment['field']}_Layer = {segment['layer']}, but the file has {len(volume.layers)} layers",
                )
            chosen[bone] = {
                "label": value,
                "layer": segment["layer"],
                "segment": segment["name"],
                "field": segment["field"],
            }
        else:
            chosen[bone] = {"label": value, "layer": 0, "segment": None, "field": None}
    return chosen


def _from_names(volume: LabelVolume):
    chosen, ignored = {}, []
    for segment in volume.segments:
        bone = segment["name"].casefold()
        if bone not in BONE_NAMES:
            ignored.append(segment["name"])
            continue
        if bone in chosen:
            raise UserError(
                volume.path,
                f"{segment['field']}_Name: two segments are named {bone!r} "
                f"({chosen[bone]['field']} and {segment['field']})",
            )
        if segment["layer"] >= len(volume.layers):
            raise UserError(
                volume.path,
                f"{segment['field']}_Layer = {segment['layer']}, but the file has {len(volume.layers)} layers",
            )
        chosen[bone] = {
            "label": segment["label"],
            "layer": segment["layer"],
            "segment": segment["name"],
            "field": segment["field"],
        }
    taken = {}
    for bone, choice in chosen.items():
        key = (choice["layer"], choice["label"])
        if key in taken:
            raise UserError(
                volume.path,
                f"{choice['field']}_LabelValue = {choice['label']}: two bones on one label ({taken[key]} and {bone})",
            )
        taken[key] = bone
    if not chosen:
        chain = next((s for s in volume.segments if names_several_bones(s["name"])), None)
        if chain is not None:
            raise UserError(
                volume.path,
                f"segment {chain['name']!r} ({chain['field']}_Name) looks like several "
                f"bones in one segment: {REMEDY}, one segment each",
            )
        names = ", ".join(repr(s["name"]) for s in volume.segments) or "none"
        raise UserError(
            volume.path,
            f"no segment is named malleus, incus, mic or stapes (segments: {names}): "
            "rename them or add a [labels] table to specimen.toml",
        )
    return chosen, ignored


def names_several_bones(name: str) -> bool:
    """True when a segment's name says it holds several ossicles (``"Ossicles"``, ``"chain"``, ``"malleus+incus"``)."""
    words = name.casefold()
    return "ossic" in words or "chain" in words or sum(bone in words for bone in ("malleus", "incus", "stapes")) > 1


def _present(volume: LabelVolume, limit: int = 12):
    values = np.unique(volume.layers)
    values = values[values != 0]
    text = ", ".join(str(int(v)) for v in values[:limit])
    return (text + ", ...") if len(values) > limit else (text or "none")


# --- surfaces -------------------------------------------------------------------------------


def mask_surface(
    mask: npt.ArrayLike, index_to_lps: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Closed, outward marching-cubes surface of a binary mask, in LPS mm.

    Parameters
    ----------
    mask : (ni, nj, nk) bool
        Voxels of one bone (at least one set).
    index_to_lps : (4, 4) float
        Voxel index (centre) to LPS mm.

    Returns
    -------
    vertices_mm : (m, 3) float64
        LPS, mm.
    faces : (n, 3) int64
        Counter-clockwise seen from outside (positive signed volume), also on
        a mirrored grid (``det index_to_lps[:3, :3] < 0``).
    """
    mask = np.asarray(mask, dtype=bool)
    present = [np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis))) for axis in range(3)]
    low = np.array([p[0] for p in present])
    high = np.array([p[-1] for p in present]) + 1
    box = mask[tuple(slice(a, b) for a, b in zip(low, high))]
    # Index units (origin at the box's first voxel, unit spacing): the kernel's
    # vertices are exact half-integers, outward in index space.
    vertices, faces = voxels.surface_from_voxels(box, low.astype(np.float64), 1.0)
    linear = np.asarray(index_to_lps, dtype=np.float64)[:3, :3]
    vertices_mm = vertices @ linear.T + np.asarray(index_to_lps, dtype=np.float64)[:3, 3]
    if np.linalg.det(linear) < 0:
        faces = faces[:, ::-1].copy()  # a mirrored grid turns the surface inside out
    return vertices_mm, faces


def bone_surfaces(volume: LabelVolume, chosen: dict) -> tuple[dict, dict]:
    """One surface per chosen bone.

    Parameters
    ----------
    volume : LabelVolume
    chosen : dict
        From :func:`resolve_labels`.

    Returns
    -------
    surfaces : dict
        Bone -> (vertices_mm (m, 3), faces (n, 3)).
    voxel_counts : dict
        Bone -> ``{"voxels": int, "voxel_volume_mm3": float}`` (labelled voxels).
    """
    cell = abs(np.linalg.det(volume.index_to_lps[:3, :3]))
    surfaces, counts = {}, {}
    for bone, choice in chosen.items():
        mask = volume.layers[choice["layer"]] == choice["label"]
        vertices_mm, faces = mask_surface(mask, volume.index_to_lps)
        surfaces[bone] = (vertices_mm, faces)
        counts[bone] = {"voxels": int(mask.sum()), "voxel_volume_mm3": float(mask.sum() * cell)}
    return surfaces, counts


def read_segmentation(
    path: os.PathLike | str, labels: dict, toml_path: os.PathLike | str, default_units: str = "mm"
) -> tuple[dict, dict]:
    """The bones of a segmentation file as surfaces, with the record for stage 01's report.

    Parameters
    ----------
    path : path
        ``.seg.nrrd``, ``.nrrd``, ``.nhdr``, ``.nii`` or ``.nii.gz``.
    labels : dict
        ``[labels]`` of specimen.toml (bone -> label value); empty: segment names.
    toml_path : path
        Named in errors about ``[labels]``.
    default_units : str
        Lengths of a file that states no units.

    Returns
    -------
    surfaces : dict
        Bone -> (vertices_mm (m, 3) LPS, faces (n, 3) outward).
    record : dict
        ``file``, ``format``, ``space`` (as stated), ``output_space``,
        ``units_in_file``, ``shape``, ``layers``, ``voxel_spacing_mm``,
        ``index_to_lps_mm`` (4x4), ``mirrored_grid``, ``labels_from``,
        ``labels`` (bone -> label, layer, segment, voxels, voxel volume),
        ``segments_ignored``.
    """
    volume = read_volume(path, default_units)
    chosen, labels_from, ignored = resolve_labels(volume, labels, toml_path)
    surfaces, counts = bone_surfaces(volume, chosen)
    formats = {"seg.nrrd": "3D Slicer segmentation (.seg.nrrd)", "nrrd": "NRRD label map", "nifti": "NIfTI label map"}
    record = {
        "file": files.recorded_path(volume.path),
        "format": formats[volume.kind],
        "space": volume.space,
        "output_space": "LPS, mm",
        "units_in_file": volume.units,
        "shape": list(volume.layers.shape[1:]),
        "layers": int(volume.layers.shape[0]),
        "voxel_spacing_mm": volume.voxel_spacing_mm.tolist(),
        "index_to_lps_mm": volume.index_to_lps.tolist(),
        "mirrored_grid": volume.mirrored,
        "labels_from": labels_from,
        "labels": {bone: {**choice, **counts[bone]} for bone, choice in chosen.items()},
        "segments_ignored": ignored,
    }
    return surfaces, record


def segment_reports(surfaces: dict, record: dict) -> dict:
    """Bone -> stage 01's report of its surface from the label map of ``record`` (:func:`read_segmentation`)."""
    reports = {}
    for bone, (vertices_mm, faces) in surfaces.items():
        choice = record["labels"][bone]
        reports[bone] = {
            "source": f"{record['file']} label {choice['label']}"
            + (f" (segment {choice['segment']!r})" if choice["segment"] else ""),
            "format": record["format"],
            "units_in_file": record["units_in_file"],
            **mesh_report(vertices_mm, faces),
        }
    return reports


def segment_names(surfaces: dict, record: dict, path: os.PathLike | str) -> tuple[dict, dict]:
    """Bone -> where its surface comes from (file, bone, label), and bone -> how a message names its segment."""
    where = {bone: f"{path} (bone {bone}, label {record['labels'][bone]['label']})" for bone in surfaces}
    file = Path(path).name
    names = {
        bone: (
            f"segment {choice['segment']!r} of {file}" if choice["segment"] else f"label {choice['label']} of {file}"
        )
        + f" (taken as the {bone})"
        for bone, choice in record["labels"].items()
    }
    return where, names


def stage_record(record: dict) -> dict:
    """What stage 01 records of a label map (:func:`read_segmentation`'s ``record``): the units in the file,
    the record in ``report.json``, the file and labels in the manifest."""
    return {
        "units_in_file": record["units_in_file"],
        "extra_document": {"segmentation": record},
        "extra_parameters": {
            "segmentation": record["file"],
            "labels": {b: c["label"] for b, c in record["labels"].items()},
        },
    }
