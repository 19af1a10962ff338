"""3D Slicer markups of the landmarks (:mod:`pipeline.anatomy.landmarks`): read and write.

Files are 3D Slicer markups: ``.mrk.json`` (schema v1.0.3; any number of
markups lists, each with its own ``coordinateSystem`` and
``coordinateUnits``) or the older ``.fcsv`` (comment header, then one CSV row
per point). Slicer stores a point in LPS or RAS patient coordinates; the
meshes have their own convention (Slicer writes STL in LPS since 4.11), so
every reader takes ``mesh_coordinate_system`` and flips x and y where the two
differ (RAS = diag(-1, -1, 1) LPS).

Positions are returned as a dict label -> (3,) float64 in the meshes'
coordinates, in mm, in the fixed order of :data:`pipeline.anatomy.landmarks.LABELS`.
"""

import csv
import io
import json
import os
from pathlib import Path

import numpy as np

from ..core import files
from ..core.errors import UserError
from ..core.units import MM_PER_UNIT
from .landmarks import ELEMENT_OF_LABEL, LABELS
from ..core.files import write_json_atomic, write_text_atomic

SCHEMA_URL = (
    "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/"
    "Markups/Resources/Schema/markups-schema-v1.0.3.json"
)

COORDINATE_SYSTEMS = ("LPS", "RAS")

#: RAS <-> LPS: the signs of x and y flip, z stays (the map is its own inverse).
_FLIP = np.array([-1.0, -1.0, 1.0])

#: Length units of a markups file, in mm.
_MM_PER_UNIT = {key: MM_PER_UNIT[key] for key in ("mm", "um")}

#: Slicer's old numeric codes of the fcsv header (vtkMRMLStorageNode).
_FCSV_NUMERIC_SYSTEMS = {"0": "RAS", "1": "LPS"}

FCSV_COLUMNS = ("id", "x", "y", "z", "ow", "ox", "oy", "oz", "vis", "sel", "lock", "label", "desc", "associatedNodeID")


# --------------------------------------------------------------------------- reading


def read_landmarks(path, mesh_coordinate_system="LPS"):
    """Landmarks of a 3D Slicer markups file, in the meshes' coordinates.

    Parameters
    ----------
    path : str or os.PathLike
        ``.mrk.json`` / ``.json`` (markups JSON) or ``.fcsv``.
    mesh_coordinate_system : {"LPS", "RAS"}
        Convention of the meshes the points belong to; a file in the other
        convention has the signs of x and y flipped.

    Returns
    -------
    dict
        Label -> (3,) float64 position in mm, in the order of :data:`LABELS`
        (only the labels the file holds; see :func:`require_labels`).

    Raises
    ------
    UserError
        Missing or unreadable file, not JSON or bad CSV, no control points,
        unknown coordinate system or units, an unknown, duplicated or unplaced
        label, a position that is not three finite numbers.
    ValueError
        ``mesh_coordinate_system`` is neither LPS nor RAS (a caller's bug).
    """
    mesh_system = _check_system(mesh_coordinate_system)
    path = os.fspath(path)
    text = _read_text(path)
    name = Path(path).name.lower()
    if name.endswith(".json"):
        points = _points_from_json(text, path)
    elif name.endswith(".fcsv"):
        points = _points_from_fcsv(text, path)
    else:
        raise UserError(path, "unknown landmark file type (expected .mrk.json, .json or .fcsv)")
    if not points:
        raise UserError(path, "holds no control points")
    found = {}
    for label, position, system, mm_per_unit in points:
        label = _known_label(label, path)
        if label in found:
            raise UserError(path, f"landmark label {label!r} appears more than once")
        position = _position(position, label, path) * mm_per_unit
        if np.abs(position).max() > MAX_COORDINATE_MM:
            raise UserError(
                path,
                f"landmark {label!r} lies {np.abs(position).max():g} mm from the origin along an "
                f"axis: beyond {MAX_COORDINATE_MM:g} mm, no point of an ossicle",
            )
        found[label] = position * _FLIP if system != mesh_system else position
    return {label: found[label] for label in LABELS if label in found}


def require_labels(landmarks, labels, path=None):
    """Raise unless every label in ``labels`` is present.

    Parameters
    ----------
    landmarks : dict
        Label -> position (as from :func:`read_landmarks`).
    labels : iterable of str
        The labels needed.
    path : str or os.PathLike, optional
        The landmark file, named in the message.

    Raises
    ------
    UserError
        Naming the missing labels and those present.
    """
    missing = [label for label in labels if label not in landmarks]
    if missing:
        present = ", ".join(landmarks) or "none"
        raise UserError(path, f"missing landmarks: {', '.join(missing)} (the file has: {present})")


def _read_text(path):
    data = files.read_input_bytes(path, "a landmark file")
    try:
        # utf-8-sig: Windows editors put a byte-order mark in front.
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise UserError(path, "not a text file (not UTF-8): expected a markups .mrk.json or .fcsv") from None


def _check_system(name, path=None):
    system = str(name).strip().upper()
    if system not in COORDINATE_SYSTEMS:
        if path is None:
            raise ValueError(f"mesh coordinate system must be LPS or RAS, not {name!r}")
        raise UserError(path, f"unknown coordinate system {name!r} (expected LPS or RAS)")
    return system


def _known_label(label, path):
    # Case and surrounding blanks are forgiven: "kh7 " is KH7.
    text = str(label).strip().upper()
    if text not in LABELS:
        raise UserError(path, f"unknown landmark label {str(label)!r} (known: {', '.join(LABELS)})")
    return text


#: Largest coordinate of a landmark, mm: a point 10 m from the origin is no point on an ossicle.
MAX_COORDINATE_MM = 1e4


def _position(position, label, path):
    numbers = isinstance(position, (list, tuple)) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in position
    )
    if not numbers or len(position) != 3:
        raise UserError(path, f"landmark {label!r}: position {position!r} is not three numbers")
    values = np.array(position, dtype=np.float64)
    if not np.isfinite(values).all():
        raise UserError(path, f"landmark {label!r} has a NaN or infinite position {values.tolist()}")
    return values


def _points_from_json(text, path):
    """(label, position, coordinate system, mm per unit) of every control point of a markups JSON."""
    try:
        document = json.loads(text, parse_constant=lambda name: float("nan"))
    except json.JSONDecodeError as error:
        raise UserError(path, f"not JSON (line {error.lineno}, column {error.colno}: {error.msg})") from None
    except RecursionError:
        raise UserError(path, "not JSON (nested too deeply)") from None
    markups = document.get("markups") if isinstance(document, dict) else None
    if not isinstance(markups, list):
        raise UserError(path, "not a 3D Slicer markups file (no 'markups' list)")
    points = []
    for markup in markups:
        if not isinstance(markup, dict):
            raise UserError(path, "not a 3D Slicer markups file (a 'markups' entry is not an object)")
        # Slicer's default, when a file does not say, is LPS (schema v1.0.3).
        system = _check_system(markup.get("coordinateSystem", "LPS"), path)
        mm_per_unit = _json_units(markup.get("coordinateUnits", "mm"), path)
        control_points = markup.get("controlPoints") or []
        if not isinstance(control_points, list):
            raise UserError(path, "not a 3D Slicer markups file ('controlPoints' is not a list)")
        for point in control_points:
            if not isinstance(point, dict):
                raise UserError(path, "a control point is not an object")
            label = point.get("label", "")
            if point.get("positionStatus", "defined") == "undefined":
                raise UserError(path, f"landmark {str(label)!r} is not placed (positionStatus 'undefined')")
            if "position" not in point:
                raise UserError(path, f"landmark {str(label)!r} has no position")
            points.append((label, point["position"], system, mm_per_unit))
    return points


def _json_units(units, path):
    # The schema allows a UCUM code or a [code, scheme, meaning] triple.
    code = units[0] if isinstance(units, list) and units else units
    if not isinstance(code, str) or code not in _MM_PER_UNIT:
        raise UserError(path, f"unknown coordinate units {units!r} (expected 'mm' or 'um')")
    return _MM_PER_UNIT[code]


def _points_from_fcsv(text, path):
    """(label, position, coordinate system, 1.0) of every row of an .fcsv file."""
    # Files without a CoordinateSystem line predate Slicer 4.11's header and
    # are RAS, which is how Slicer itself reads them.
    system = "RAS"
    columns = FCSV_COLUMNS
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        if line.startswith("#"):
            key, sep, value = line[1:].partition("=")
            key, value = key.strip().lower(), value.strip()
            if sep and key == "coordinatesystem":
                system = _check_system(_FCSV_NUMERIC_SYSTEMS.get(value, value), path)
            elif sep and key == "columns":
                columns = tuple(name.strip() for name in value.split(","))
        elif line.strip():
            rows.append((number, line))
    need = [columns.index(name) if name in columns else None for name in ("x", "y", "z", "label")]
    if None in need:
        raise UserError(path, f"bad fcsv header: the columns line {', '.join(columns)!r} lacks x, y, z or label")
    points = []
    for number, line in rows:
        try:
            fields = next(csv.reader(io.StringIO(line)))
        except csv.Error as error:
            raise UserError(path, f"bad CSV at line {number}: {error}") from None
        if len(fields) <= max(need):
            raise UserError(
                path, f"bad CSV at line {number}: {len(fields)} fields, expected {len(columns)} ({', '.join(columns)})"
            )
        x, y, z, label = (fields[i] for i in need)
        try:
            position = [float(x), float(y), float(z)]
        except ValueError:
            raise UserError(
                path, f"bad CSV at line {number}: x, y, z must be numbers, found {x!r}, {y!r}, {z!r}"
            ) from None
        points.append((label, position, system, 1.0))
    return points


# --------------------------------------------------------------------------- writing


def markups_document(
    landmarks,
    coordinate_system="LPS",
    mesh_coordinate_system="LPS",
    description="",
    descriptions=None,
    name="landmarks",
):
    """The 3D Slicer markups JSON document (one Fiducial list) of ``landmarks``.

    Parameters
    ----------
    landmarks : dict
        Label -> (3,) position in mm in the meshes' coordinates; labels must be
        among :data:`LABELS` and are written in that order.
    coordinate_system : {"LPS", "RAS"}
        Convention of the file.
    mesh_coordinate_system : {"LPS", "RAS"}
        Convention of ``landmarks``.
    description : str
        Free text kept as the list's ``description`` (an extra property the
        schema allows and Slicer ignores): say where the points come from.
    descriptions : dict, optional
        Label -> text of each control point; default :data:`ELEMENT_OF_LABEL`.
    name : str
        The list's name as Slicer shows it.

    Returns
    -------
    dict
    """
    file_system = _check_system(coordinate_system)
    flip = _FLIP if file_system != _check_system(mesh_coordinate_system) else np.ones(3)
    texts = {**ELEMENT_OF_LABEL, **(descriptions or {})}
    points = []
    for number, label in enumerate(_ordered_labels(landmarks), start=1):
        position = np.asarray(landmarks[label], dtype=np.float64) * flip
        if position.shape != (3,) or not np.isfinite(position).all():
            raise ValueError(f"landmark {label}: position must be 3 finite numbers, got {position}")
        points.append(
            {
                "id": str(number),
                "label": label,
                "description": texts[label],
                "associatedNodeID": "",
                "position": [float(value) for value in position],
                "selected": True,
                "locked": True,
                "visibility": True,
                "positionStatus": "defined",
            }
        )
    return {
        "@schema": SCHEMA_URL,
        "markups": [
            {
                "type": "Fiducial",
                "name": name,
                "description": description,
                "coordinateSystem": file_system,
                "coordinateUnits": "mm",
                "locked": True,
                "fixedNumberOfControlPoints": False,
                "labelFormat": "%N-%d",
                "controlPoints": points,
                "measurements": [],
                "display": {
                    "visibility": True,
                    "pointLabelsVisibility": True,
                    "glyphType": "Sphere3D",
                    "glyphScale": 1.0,
                },
            }
        ],
    }


def write_markups(
    path,
    landmarks,
    coordinate_system="LPS",
    mesh_coordinate_system="LPS",
    description="",
    descriptions=None,
    name="landmarks",
):
    """Write ``landmarks`` as a 3D Slicer ``.mrk.json``, atomically.

    See :func:`markups_document` for the parameters. Positions are written
    with shortest round-trip floats, so :func:`read_landmarks` gives them back
    exactly.
    """
    write_json_atomic(
        path, markups_document(landmarks, coordinate_system, mesh_coordinate_system, description, descriptions, name)
    )


def fcsv_text(landmarks, coordinate_system="LPS", mesh_coordinate_system="LPS", descriptions=None):
    """The text of a Slicer ``.fcsv`` (version 4.11 header) of ``landmarks``.

    Parameters as :func:`markups_document`.

    Returns
    -------
    str
    """
    file_system = _check_system(coordinate_system)
    flip = _FLIP if file_system != _check_system(mesh_coordinate_system) else np.ones(3)
    texts = {**ELEMENT_OF_LABEL, **(descriptions or {})}
    out = io.StringIO()
    out.write("# Markups fiducial file version = 4.11\n")
    out.write(f"# CoordinateSystem = {file_system}\n")
    out.write(f"# columns = {','.join(FCSV_COLUMNS)}\n")
    writer = csv.writer(out, lineterminator="\n")
    for number, label in enumerate(_ordered_labels(landmarks)):
        x, y, z = (repr(float(v)) for v in np.asarray(landmarks[label], dtype=np.float64) * flip)
        writer.writerow([f"vtkMRMLMarkupsFiducialNode_{number}", x, y, z, 0, 0, 0, 1, 1, 1, 1, label, texts[label], ""])
    return out.getvalue()


def write_fcsv(path, landmarks, coordinate_system="LPS", mesh_coordinate_system="LPS", descriptions=None):
    """Write ``landmarks`` as a Slicer ``.fcsv``, atomically (see :func:`fcsv_text`)."""
    write_text_atomic(path, fcsv_text(landmarks, coordinate_system, mesh_coordinate_system, descriptions))


def _ordered_labels(landmarks):
    unknown = [label for label in landmarks if label not in LABELS]
    if unknown:
        raise ValueError(f"unknown landmark labels {unknown} (known: {', '.join(LABELS)})")
    return [label for label in LABELS if label in landmarks]
