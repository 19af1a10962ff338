"""A specimen folder ``raw_ct/<name>/`` and its ``specimen.toml``.

The folder holds the bone meshes (malleus, incus and stapes, or mic where
malleus and incus are one mesh; found case-insensitively in any of the mesh
formats of :data:`pipeline.core.specimen_files.MESH_SUFFIXES`, e.g.
``Malleus.STL``), optionally hand-placed landmarks and ``specimen.toml``.
The pipeline never writes into it; its outputs go to
``outputs/<name>/<NN_stage>/``.

``specimen.toml`` (every key optional; defaults below)::

    species = "human"            # or "guinea-pig", ...
    mesh_units = "mm"            # mm, cm, m, um, in
    segmentation = "FILE"        # a label map instead of meshes: .seg.nrrd, .nrrd, .nii, .nii.gz
                                 # (pipeline/mesh/segmentation.py); default "": none

    [bones]                      # bone name -> file in the folder
    malleus = "Malleus_export.stl"   # default: the files named after the bones

    [generate]                   # a specimen make builds (raw_ct/openear-alpha-ct)
    command = "sample-ct"        # python -m pipeline sample-ct SOURCE -o OUTPUT
    source = "../openear-alpha"
    output = "generated"

    [labels]                     # with segmentation: bone -> label value
    malleus = 1                  # (mic for a fused malleus-incus); default for a
    incus = 2                    # .seg.nrrd: its segments' names
    stapes = 3

    [massprops]
    density_mg_mm3 = 2.2         # homogeneous density of the ingest report

    [decimate]
    target_faces = 50000         # faces per bone after stage 02

    [repair]
    min_fragment_fraction = 0.01 # components below this fraction of the
                                 # largest one's area are removed

    [layers]                     # seed eq. 4.2 and Table 4.2, simulation c
    thickness_fraction = 0.10    # cortical thickness t = f * cbrt(V)
    cortical_density_mg_mm3 = 2.8
    trabecular_density_mg_mm3 = 1.5

    [model]                      # stage 06
    parameters = "auto"          # "table-4.6" (guinea pig), "human-x6"; auto: by species
    parameters_ear = "right"     # the ear the parameter set describes (the seed's: right)
    ear = "auto"                 # "left", "right", or auto: from the landmarks' handedness
    bodies = "stage-05"          # or "table-4.3" for a specimen without meshes
    landmarks = "auto"           # the folder's landmarks.mrk.json (or .fcsv) if any, else placed by
                                 # the rules in stage 05; "rules": always placed; or a file name
    landmarks_frame = "mesh"     # or "model" (points already in the model frame)
    excitation = "spl"           # spl_db on the effective TM area; or "table-4.7" (the seed's force)
    spl_db = ...                 # default: the species table's
    tm_area_mm2 = ...            # effective TM area; default: the species table's
    cochlear_load = true         # the cochlea's input resistance as a dashpot on the stapes
    footplate_area_mm2 = ...     # default: the species table's
    cochlear_resistance_pa_s_per_m3 = ...   # default: the species table's
    [model.centers_of_mass_mm]   # for bodies = "table-4.3": MIC = [x, y, z], stapes = [...]

    [fit]                        # parameter identification in stage 06 (pipeline/inference/fit.py); default: none
    targets = "species"          # the species' shipped targets, or a CSV file in the folder
    free = ["lig_annulare.stiffness"]   # ELEMENT, ELEMENT.stiffness or ELEMENT.damping
    hold_out = ["first_resonance_hz"]   # quantities (or "phase") predicted, not fitted
    n_starts = 6                 # optimizer starts (the first: the initial model)

    [uq]                         # the uncertainty stage outputs/<name>/uq/ (pipeline/stages/uq.py)
    run = true                   # false: no UQ (the check report shows no intervals)
    default_budget = true        # the documented default budget (pipeline.inference.uncertainty.default_budget)
    vary = []                    # SPECs over it, e.g. ["lig_annulare.stiffness:lognormal:0.5"]
    samples = 2000               # Monte-Carlo samples of the quantiles
    sobol_base = 256             # Saltelli's N (a power of 2) of the Sobol indices
    seed = 20261215

    [frame]                      # the model frame (pipeline/anatomy/frame.py, docs/landmarks.md)
    from = "auto"                # "landmarks": set by the points below; "meshes": by the stapes and incus
                                 # (hand points then only give x its sense); auto: landmarks when a
                                 # hand-placed file is used, else meshes
    origin = "KAR"               # the origin
    piston = ["KAS", "KAR"]      # y from the first point to the second
    anterior = ["KA1", "KH5"]    # x along first -> second, made perpendicular to y

    [readings]                   # the seed's damaged entries (pipeline.core.seed.READINGS)
    mic_tensor = "second-moment-tenth" # or "second-moment" (suspect: past its umbo), "as-printed" (refused)
    stapes_tensor = "as-printed" # or "second-moment"
    stapes_mass = "nummela"      # 4.958e-7 kg; or "as-printed" (4.958e-6 kg)
    annular_KRYg = "lever-arm"   # -1.57e-2; or "as-printed" (-0.157)
    tm_KTab = "passive"          # -1.8e-5; or "as-printed" (-1.8e-4)

Keys shown with ``...`` default to the species table (``pipeline/core/species_data``).
Every value is checked for its type (a number, a string, true/false, a table).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import copy
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
import re

from .errors import UserError, blame
from .seed import default_readings, LANDMARK_LABELS as LABELS, validated_readings
from .specimen_files import bone_files, not_a_file_phrase, plain_name, validated_paths
from .units import normalize_units

if TYPE_CHECKING:
    import os

#: Known keys of specimen.toml and their defaults.
DEFAULTS = {
    "species": "human",
    "mesh_units": "mm",
    "segmentation": "",
    "bones": {},
    "generate": {},
    "labels": {},
    "massprops": {"density_mg_mm3": 2.2},
    "decimate": {"target_faces": 50_000},
    "repair": {"min_fragment_fraction": 0.01},
    "layers": {"thickness_fraction": 0.10, "cortical_density_mg_mm3": 2.8, "trabecular_density_mg_mm3": 1.5},
    "model": {
        "parameters": "auto",
        "parameters_ear": "right",
        "ear": "auto",
        "bodies": "stage-05",
        "landmarks": "auto",
        "landmarks_frame": "mesh",
        "excitation": "spl",
        "spl_db": None,
        "tm_area_mm2": None,
        "cochlear_load": True,
        "footplate_area_mm2": None,
        "cochlear_resistance_pa_s_per_m3": None,
        "centers_of_mass_mm": {},
    },
    "frame": {"from": "auto", "origin": "KAR", "piston": ["KAS", "KAR"], "anterior": ["KA1", "KH5"]},
    "readings": default_readings(),
    "fit": {"targets": "", "free": [], "hold_out": [], "n_starts": 6},
    "uq": {"run": True, "default_budget": True, "vary": [], "samples": 2000, "sobol_base": 256, "seed": 20261215},
}


#: Keys of earlier versions, and what replaced them.
RENAMED = {
    "model.table_4_3_reading": "[readings] mic_tensor (and stapes_tensor, stapes_mass: docs/design.md, Readings)"
}


@dataclass(frozen=True)
class Specimen:
    """A specimen folder with its settings (defaults filled in)."""

    root: Path
    settings: dict

    @property
    def name(self) -> str:
        return self.root.name

    @property
    def toml_path(self) -> Path:
        return self.root / "specimen.toml"

    @property
    def mesh_units(self) -> str:
        return self.settings["mesh_units"]

    def section(self, name: str) -> dict:
        return self.settings[name]

    @property
    def segmentation_path(self) -> Path | None:
        """The label map the bones come from (``segmentation = FILE``), or None."""
        file = self.settings["segmentation"]
        if not file:
            return None
        path = self.root / file
        if not path.is_file():
            raise UserError(self.toml_path, f"segmentation: file {file} {not_a_file_phrase(path)}")
        return path

    def bone_paths(self) -> dict[str, Path]:
        """Bone name -> mesh path (found case-insensitively, or as ``[bones]`` names them); may be empty."""
        return bone_files(self.root, self.settings["bones"], self.toml_path)


def load_specimen(root: os.PathLike | str) -> Specimen:
    """Read ``root/specimen.toml`` and fill in defaults.

    Raises
    ------
    UserError
        No such folder, no specimen.toml, a TOML syntax error, an unknown
        section or key (a typo would otherwise be ignored silently), or
        unknown mesh units.
    """
    root = Path(root)
    toml_path = root / "specimen.toml"
    if not root.is_dir():
        raise UserError(root, "no such specimen folder")
    plain_name(root.name, "a specimen folder's name", root)  # it names the output folders
    if not toml_path.is_file():
        raise UserError(toml_path, "missing: every specimen folder needs a specimen.toml")
    try:
        given = tomllib.loads(toml_path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        raise UserError(toml_path, f"not valid TOML ({error})") from None
    validated_paths(given, toml_path)  # the strings that name files and commands: make's rule (specimen_files)
    settings = _merge(DEFAULTS, given, toml_path, "")
    with blame(f"{toml_path}: mesh_units"):
        settings["mesh_units"] = normalize_units(settings["mesh_units"])
    if settings["segmentation"] and settings["bones"]:
        raise UserError(toml_path, "give either segmentation = FILE or a [bones] table of meshes, not both")
    if settings["labels"] and not settings["segmentation"]:
        raise UserError(toml_path, "[labels] needs segmentation = FILE (the label map they refer to)")
    _check_values(settings, toml_path)
    return Specimen(root=root, settings=settings)


#: Keys whose value is one of a few words.
CHOICES = {
    "model.parameters": ("auto", "table-4.6", "human-x6"),
    "model.parameters_ear": ("left", "right"),
    "model.ear": ("auto", "left", "right"),
    "model.bodies": ("stage-05", "table-4.3"),
    "model.landmarks_frame": ("mesh", "model"),
    "model.excitation": ("spl", "table-4.7"),
    "frame.from": ("auto", "landmarks", "meshes"),
}

#: Keys naming landmarks, and how many: the ``[frame]`` points (pipeline/anatomy/frame.py, hand_frame).
LANDMARK_KEYS = {"frame.origin": 1, "frame.piston": 2, "frame.anterior": 2}

#: Keys whose number must lie in an interval: (low, high, low inclusive, high inclusive, what).
#: Faces a bone may have in repair and layers, and [decimate] target_faces at most: about 20 s and 1 GB
#: for layers and 24 s for repair at 1.3 million faces here (a sphere, measured), growing with the faces;
#: a CT surface above it is decimated first (stage 02). docs/errors.md, Limits.
FACES_MAX = 2_000_000

RANGES = {
    "massprops.density_mg_mm3": (0, 30, False, True, "a density in mg/mm^3 (= g/cm^3)"),
    "repair.min_fragment_fraction": (0, 1, True, False, "a fraction of the largest component's area"),
    "layers.thickness_fraction": (0, 0.5, False, False, "the fraction f of t = f cbrt(V)"),
    "layers.cortical_density_mg_mm3": (0, 30, False, True, "a density in mg/mm^3"),
    "layers.trabecular_density_mg_mm3": (0, 30, False, True, "a density in mg/mm^3"),
    # 194 dB SPL is a pressure amplitude of one atmosphere: louder is no sound in air.
    "model.spl_db": (-50, 194, True, True, "a sound pressure level in dB SPL"),
    "model.tm_area_mm2": (0, 1000, False, True, "an effective tympanic-membrane area in mm^2"),
    "model.footplate_area_mm2": (0, 100, False, True, "a footplate area in mm^2"),
    "model.cochlear_resistance_pa_s_per_m3": (0, 1e15, False, True, "a cochlear input resistance in Pa*s/m^3"),
}


def range_violation(key: str, value: float) -> str | None:
    """None when ``value`` lies in the interval of :data:`RANGES` ``[key]``, else the phrase that says it does not.

    The one rule for a number with a range, read from specimen.toml or from the
    command line (:func:`pipeline.cli._ranged`).
    """
    low, high, low_in, high_in, what = RANGES[key]
    inside = (
        math.isfinite(value)
        and (low <= value if low_in else low < value)
        and (value <= high if high_in else value < high)
    )
    if inside:
        return None
    interval = f"{'[' if low_in else '('}{low:g}, {high:g}{']' if high_in else ')'}"
    return f"must be {what} in {interval}"


def _strings(node: object, prefix: str = ""):
    """Every (key, string) of the settings, nested tables and lists included."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _strings(value, f"{prefix}{key}.")
    elif isinstance(node, list):
        for value in node:
            yield from _strings(value, prefix)
    elif isinstance(node, str):
        yield prefix[:-1], node


def _check_values(settings: dict, toml_path: os.PathLike | str):
    """One-line errors for values of the right type but outside what they can be."""
    for key, value in _strings(settings):
        if "\0" in value or any(ord(c) < 32 for c in value):
            raise UserError(toml_path, f"{key} holds a control character: {value!r}")
    if not re.fullmatch(r"[a-z][a-z0-9-]*", settings["species"]):
        raise UserError(
            toml_path, f"species must be a lower-case name such as human or guinea-pig, got {settings['species']!r}"
        )
    for name, options in CHOICES.items():
        section, key = name.split(".")
        value = settings[section][key]
        if value not in options:
            raise UserError(toml_path, f"[{section}] {key} must be one of {', '.join(options)}, got {value!r}")
    for name in RANGES:
        section, key = name.split(".")
        value = settings[section][key]
        violation = None if value is None else range_violation(name, value)
        if violation is not None:
            raise UserError(toml_path, f"[{section}] {key} {violation}, got {value!r}")
    for name, count in LANDMARK_KEYS.items():
        section, key = name.split(".")
        value = settings[section][key]
        names = [value] if count == 1 else value
        if (
            (count == 1 and not isinstance(value, str))
            or (count > 1 and not isinstance(value, list))
            or len(names) != count
            or not all(isinstance(v, str) and v in LABELS for v in names)
            or (count > 1 and names[0] == names[1])
        ):
            what = "a landmark label" if count == 1 else f"a list of {count} different landmark labels"
            raise UserError(toml_path, f"[{section}] {key} must be {what} ({', '.join(LABELS)}), got {value!r}")
    faces = settings["decimate"]["target_faces"]
    if isinstance(faces, bool) or not isinstance(faces, int) or not 4 <= faces <= FACES_MAX:
        raise UserError(
            toml_path,
            f"[decimate] target_faces must be an integer from 4 to {FACES_MAX:,} "
            f"(docs/errors.md, Limits), got {faces!r}",
        )
    for section in ("bones", "labels"):
        for key, value in settings[section].items():
            if section == "bones" and (not isinstance(value, str) or not value or "\0" in value):
                raise UserError(toml_path, f"[bones] {key} must be a file name, got {value!r}")
    starts = settings["fit"]["n_starts"]
    if not 1 <= starts <= 100:
        raise UserError(toml_path, f"[fit] n_starts must be an integer from 1 to 100, got {starts!r}")
    for key in ("free", "hold_out"):
        value = settings["fit"][key]
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            raise UserError(toml_path, f"[fit] {key} must be a list of names, got {value!r}")
    with blame(toml_path):
        validated_readings(settings["readings"])


def _merge(defaults: dict, given: dict, toml_path: os.PathLike | str, prefix: str):
    merged = {}
    for key in given:
        if f"{prefix}{key}" in RENAMED:
            raise UserError(toml_path, f"'{prefix}{key}' is now {RENAMED[prefix + key]}")
        if key not in defaults:
            known = ", ".join(defaults) or "none"
            raise UserError(toml_path, f"unknown key '{prefix}{key}' (known: {known})")
    for key, default in defaults.items():
        if key not in given:
            merged[key] = copy.deepcopy(default)
            continue
        value = given[key]
        if isinstance(default, dict) and default and isinstance(value, dict):
            value = _merge(default, value, toml_path, f"{prefix}{key}.")
        elif isinstance(default, dict) and not isinstance(value, dict):
            raise UserError(toml_path, f"{prefix}{key} must be a table")
        else:
            _check_type(value, default, toml_path, f"{prefix}{key}")
        merged[key] = value
    return merged


def _check_type(value: object, default: object, toml_path: os.PathLike | str, name: str):
    """A one-line UserError unless ``value`` has the kind of ``default`` (None: a finite number)."""
    if isinstance(default, bool):
        ok, kind = isinstance(value, bool), "true or false"
    elif isinstance(default, int):
        ok, kind = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif isinstance(default, str):
        ok, kind = isinstance(value, str), "a string"
    elif isinstance(default, (int, float)) or default is None:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        kind = "a finite number"
    else:
        return
    if not ok:
        raise UserError(toml_path, f"{name} must be {kind}, got {value!r}")
