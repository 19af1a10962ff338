"""The project's fuzz campaign: seeded mutated inputs through the command line.

``python fuzz/campaign.py --cases 3200`` (``make fuzz``) builds, for every
case, a mutated input of one family in a fresh folder, runs the command that
reads it (``pipeline.cli.main`` in-process; the three subprocess families
below run ``python -m pipeline`` through ``fuzz/child.py``) and judges the
outcome:

``traceback``
    an exception other than the CLI's own one-line error escaped (in a
    subprocess: a ``Traceback`` or an exit status other than 0 and 2, such as
    an abort);
``garbage``
    a mutation that must be refused (a wrong type, a number that is not
    finite or beyond docs/errors.md's Limits, a syntax error) exited 0;
``refused_valid``
    a mutation that keeps the input valid exited 2 (a repair of a cavity, the
    second run after a kill, both of two concurrent runs);
``leftover``
    a refused run left its output behind, changed an input file, or wrote
    outside the case's folder; a kill or two concurrent runs left an
    incomplete output folder or ``.NAME.tmp-PID``/``.NAME.old-PID`` debris;
``message``
    a refusal without exactly one ``error:`` line on stderr, or stderr
    lines that are neither ``error:`` nor ``warning:``;
``warning``
    a Python warning (numpy's RuntimeWarning: overflow, invalid value) was raised;
``json``
    an exit-0 run wrote a JSON file that is not strict JSON (NaN, Infinity);
``hang``
    a case ran longer than :data:`CASE_TIMEOUT_S`, a command blocked on a FIFO
    for :data:`FIFO_TIMEOUT_S`, or a subprocess outlived its timeout;
``memory``
    an input claiming an enormous size was refused only because the
    allocation failed (under :data:`MEMORY_LIMIT_AS` of address space), or made
    the process use more than :data:`MEMORY_RSS_MAX`;
``wrong``
    an exit-0 result that is not right: a repaired volume that is not the
    solid's, a mass that is not density x volume, a volume that is not the
    file's polyhedron's.

Families: STL files (ASCII and binary, ingest and massprops), model-input
JSON (model, analyze), specimen.toml (ingest of a small mesh specimen and
model of a model-only one), 3D Slicer markups (model of a model-only
specimen), damaged mesh geometry, command-line edge cases, ``hostile_toml``,
``foreign_out``, and issue 21's last six:

``numbers``
    1e308, -1e308, 1e-308, 5e-324, 1e300, 0, -0.0, 1e-300, 2^63 and 2^64 at a
    seeded place of a model input, a model.json, specimen.toml's numeric
    keys, a targets CSV (value, sd, frequency, phase), a numeric option, or
    the coordinates of an STL or OBJ file;
``memory_bomb``
    headers claiming enormous sizes (NIfTI, NRRD, binary STL, PLY, OFF, VTK,
    VTP, glTF), uq's sample counts, more target rows than the limit,
    ``cohort --workers``, sample-ct's grid: each in a subprocess limited to
    :data:`MEMORY_LIMIT_AS`;
``fifo``
    a FIFO behind every kind of file reference (meshes of every format, model
    inputs, targets, specimen.toml and the files it names, a glTF buffer,
    ``export --meshes`` and ``--frame``); a watchdog opens the FIFO's other end
    after :data:`FIFO_TIMEOUT_S`, so a blocked read ends (as a ``hang``);
``kill_after_swap``
    ingest, decimate or repair in a subprocess, SIGKILLed at a point of the
    output folder's swap (``fuzz/child.py``'s hook) or after a seeded delay,
    then run again: the second run must exit 0, with a complete folder and
    no debris;
``concurrent``
    two runs of one stage on one ``-o``, the second after a seeded stagger or
    run to its end while the first waits at a point of its swap: each exits
    0 or 2 with one line, the folder ends complete, no debris remains;
``cavities``
    a closed mesh with a cavity (a nested sphere wound inward), a nested
    sphere wound outward, a separate piece wound inside out, or an island in
    a cavity, through repair (and massprops of the file as it is): the volume
    must be the solid's, from the pieces' exact polyhedral volumes.

A campaign over several families gives each a share of the cases by
:data:`WEIGHTS` (default 1; the subprocess families, 1-3 s a case, less), in
:func:`schedule`; ``--family F --cases N`` runs N cases of F. Every case is
seeded by (family, index), so a failure is reproduced by
``--family F --index K --keep``.
"""

import argparse
import contextlib
import copy
import csv
import hashlib
import io
import json
import math
import os
import shutil
import signal
import struct
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pipeline.cli import main  # noqa: E402
from pipeline.mesh import triangles  # noqa: E402

#: Longest a case may run, s (a FIFO or /dev/zero must not hang a command).
CASE_TIMEOUT_S = 60
FAMILIES = (
    "stl",
    "model_input",
    "specimen_toml",
    "markups",
    "mesh",
    "options",
    "hostile_toml",
    "foreign_out",
    "numbers",
    "memory_bomb",
    "fifo",
    "kill_after_swap",
    "concurrent",
    "cavities",
)
#: The families of the first campaign (tests/test_fuzz.py slices them; tests/test_fuzz_families.py the last six).
FIRST_FAMILIES = FAMILIES[:8]
GP = REPO / "raw_ct" / "gp-seed"


# --- inputs --------------------------------------------------------------------------------


def icosphere(radius_mm, subdivisions=1):
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_mm)
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)


def ascii_stl(vertices, faces, name="bone"):
    lines = [f"solid {name}"]
    for face, n in zip(faces, triangles.normals(np.asarray(vertices, dtype=float)[faces])):
        a, b, c = vertices[face]
        lines.append(f"  facet normal {n[0]:.6e} {n[1]:.6e} {n[2]:.6e}")
        lines.append("    outer loop")
        for p in (a, b, c):
            lines.append(f"      vertex {p[0]:.6e} {p[1]:.6e} {p[2]:.6e}")
        lines.append("    endloop")
        lines.append("  endfacet")
    lines.append(f"endsolid {name}")
    return "\n".join(lines) + "\n"


def binary_stl(vertices, faces):
    triangles = vertices[faces].astype("<f4")
    out = bytearray(b"fuzz binary".ljust(80, b" "))
    out += struct.pack("<I", len(faces))
    for tri in triangles:
        out += struct.pack("<3f", 0.0, 0.0, 0.0) + tri.tobytes() + b"\0\0"
    return bytes(out)


#: Bone lengths (mm) within the human size check, as sphere diameters.
BONE_DIAMETERS_MM = {"malleus": 8.0, "incus": 6.5, "stapes": 3.4}


def gp_model_input():
    from pipeline.stages import model
    from pipeline.core.specimen import load_specimen

    with tempfile.TemporaryDirectory() as tmp:
        document, _ = model.specimen_model_input(load_specimen(GP), tmp)
    return document


# --- mutations -----------------------------------------------------------------------------

#: Tokens that must never pass for a number.
BAD_NUMBERS = ["nan", "inf", "-inf", "1e39", "1,5", "1_0", "0x10", "\u0661", "1e", "--1", "1.2.3", "\x01", "+-2"]
#: Values of the wrong kind for a JSON or TOML number.
WRONG_KINDS = [[], {}, "x", None, True, "1.0", [1, 2]]


def mutate_stl(rng, folder):
    """A mutated stapes STL: (argv builder, expectation, description)."""
    vertices, faces = icosphere(BONE_DIAMETERS_MM["stapes"] / 2)
    path = folder / "stapes.stl"
    kind = rng.integers(0, 14)
    text = ascii_stl(vertices, faces)
    lines = text.splitlines()
    expect, what = "refuse", ""
    if kind == 0:  # a number replaced by a bad token
        k = int(rng.integers(1, len(lines) - 1))
        while "vertex" not in lines[k]:
            k = int(rng.integers(1, len(lines) - 1))
        parts = lines[k].split()
        token = BAD_NUMBERS[int(rng.integers(len(BAD_NUMBERS)))]
        parts[int(rng.integers(1, 4))] = token
        lines[k] = "      " + " ".join(parts)
        what = f"vertex number -> {token!r}"
    elif kind == 1:  # a junk line between facets
        k = int(rng.integers(1, len(lines) - 1))
        junk = ["hello", "1 2 3", "vertex 1 2 3 4", "\x01\x02", "facet", "endloop", "outer loop"][int(rng.integers(7))]
        lines.insert(k, junk)
        what = f"junk line {junk!r} at {k}"
    elif kind == 2:  # a line deleted
        k = int(rng.integers(1, len(lines) - 1))
        what = f"line {k} deleted ({lines[k].strip()!r})"
        del lines[k]
    elif kind == 3:  # a fourth number
        k = next(i for i in range(int(rng.integers(1, len(lines) - 1)), len(lines)) if "vertex" in lines[i])
        lines[k] += " 1.0"
        what = "vertex with four numbers"
    elif kind in (4, 5, 6):  # valid variants
        expect = "accept"
        variant = ["upper-case keywords", "CRLF and blank lines before solid", "a long UTF-8 solid name"][kind - 4]
        if kind == 4:
            lines = [l.upper().replace("E+", "e+").replace("E-", "e-") for l in lines]
        elif kind == 5:
            lines = ["", "  ", *lines]
        else:
            lines[0] = "solid " + "Knöchelchen " * 400
        what = variant
    if kind <= 6:
        data = ("\r\n" if kind == 5 else "\n").join(lines).encode("utf-8") + b"\n"
    elif kind == 7:  # encodings that are valid
        expect, what = "accept", "UTF-16 with BOM"
        data = text.encode("utf-16")
    elif kind == 8:
        expect, what = "accept", "UTF-8 with BOM"
        data = b"\xef\xbb\xbf" + text.encode("utf-8")
    elif kind == 9:  # binary, truncated
        data = binary_stl(vertices, faces)
        cut = int(rng.integers(1, len(data) - 1))
        what = f"binary truncated at {cut} of {len(data)}"
        data = data[:cut]
    elif kind == 10:  # binary, a byte flipped: may stay valid
        data = bytearray(binary_stl(vertices, faces))
        k = int(rng.integers(84, len(data)))
        data[k] ^= 1 << int(rng.integers(8))
        data = bytes(data)
        expect, what = "either", f"binary byte {k} flipped"
    elif kind == 11:  # binary with a non-finite or float32-overflowing coordinate
        data = bytearray(binary_stl(vertices, faces))
        k = 84 + 50 * int(rng.integers(len(faces))) + 12 + 4 * int(rng.integers(9))
        data[k : k + 4] = struct.pack("<f", [float("nan"), float("inf"), -float("inf")][int(rng.integers(3))])
        data = bytes(data)
        what = "binary non-finite coordinate"
    elif kind == 12:  # a coordinate beyond float32 in ASCII
        k = next(i for i in range(int(rng.integers(1, len(lines) - 1)), len(lines)) if "vertex" in lines[i])
        lines[k] = "      vertex 1e39 0 0"
        data = "\n".join(lines).encode() + b"\n"
        what = "ASCII coordinate beyond float32"
    else:  # random bytes
        data = rng.integers(0, 256, size=int(rng.integers(0, 2000)), dtype=np.uint8).tobytes()
        what = f"{len(data)} random bytes"
    path.write_bytes(data)
    command = (
        ["ingest", str(path), "-o", str(folder / "out"), "--quiet"]
        if rng.random() < 0.7
        else ["massprops", str(path), "--json"]
    )
    return command, expect, what, [folder / "out"]


def _paths(node, prefix=()):
    """Every (path, value) of a JSON tree."""
    yield prefix, node
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, prefix + (key,))
    elif isinstance(node, list):
        for k, value in enumerate(node):
            yield from _paths(value, prefix + (k,))


def _set(node, path, value):
    for key in path[:-1]:
        node = node[key]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value


_DELETE = object()
#: Keys the model reads: a wrong kind of value there must be refused.
USED = ("bodies", "markers", "elements", "excitation")


def _replacement(rng, old):
    choice = int(rng.integers(0, 6))
    if choice == 0:
        return WRONG_KINDS[int(rng.integers(len(WRONG_KINDS)))], "wrong kind"
    if choice == 1:
        return [float("nan"), float("inf"), -float("inf")][int(rng.integers(3))], "not finite"
    if choice == 2:
        return [1e308, -1e308, 1e300, 1e39][int(rng.integers(4))], "huge"
    if choice == 3:
        return _DELETE, "deleted"
    if choice == 4 and isinstance(old, (int, float)) and not isinstance(old, bool):
        return float(old) * float(rng.choice([0.0, -1.0, 2.0, 1e-3])), "rescaled"
    return "x" * int(rng.integers(0, 3)), "string"


def _must_refuse(path, value, how, old):
    """Whether a model-input mutation must be refused."""
    if not path or path[0] not in USED:
        return False
    if (
        path[0] == "excitation"
        and len(path) > 1
        and path[1] not in ("marker", "body", "direction", "amplitude", "frequency")
    ):
        return False
    if (
        path[0] == "elements"
        and len(path) > 2
        and path[2] not in ("name", "marker", "body_a", "body_b", "stiffness", "damping")
    ):
        return False
    if path[0] == "bodies" and len(path) > 2 and path[2] not in ("mass", "center_of_mass", "inertia"):
        return False
    if path[0] == "elements" and len(path) == 2 and how == "deleted":
        return False  # a model with one element fewer is a model
    if path[0] == "elements" and len(path) == 3 and path[2] == "name" and how == "string":
        return None  # renamed: valid unless empty
    if path[0] == "markers" and len(path) == 2 and how == "deleted":
        return None  # an unused marker may go
    if how in ("wrong kind", "not finite", "deleted", "string"):
        return not (
            how == "deleted"
            and len(path) == 2
            and path[0] == "markers"
            and path[1] not in {"KH4", "KH5", "KH6", "KH7", "KA1", "KAS", "KS2", "KAR"}
        )
    if how == "huge":
        return True  # nothing an ossicle model holds is 1e39 or beyond in SI without overflowing
    return None  # either


def _replace_somewhere(rng, document):
    """Replace one value of a JSON document, at a seeded random path, in place; (path, old, value, how)."""
    paths = [p for p, _ in _paths(document) if p]
    path = paths[int(rng.integers(len(paths)))]
    old = document
    for key in path:
        old = old[key]
    value, how = _replacement(rng, old)
    _set(document, path, value)
    return path, old, value, how


def mutate_model_input(rng, folder, base):
    document = copy.deepcopy(base)
    path, old, value, how = _replace_somewhere(rng, document)
    refuse = _must_refuse(path, value, how, old)
    if path[0] == "elements" and len(path) >= 2 and how == "rescaled":
        refuse = None
    text = json.dumps(document, allow_nan=True)
    if rng.random() < 0.05:
        text, refuse, how = "[" * 100_000 + "]" * 100_000, True, "nested 100000 deep"
    elif rng.random() < 0.05:
        text, refuse, how = json.dumps([document]), True, "a list at the top"
    source = folder / "model_input.json"
    source.write_text(text)
    if rng.random() < 0.6:
        command = ["model", "--input", str(source), "-o", str(folder / "model.json")]
    else:
        command = [
            "fit",
            "--input",
            str(source),
            "--targets",
            str(REPO / "pipeline/core/species_data/targets/guinea-pig.csv"),
            "--free",
            "lig_annulare.stiffness",
            "-o",
            str(folder / "fit"),
        ]
    expect = {True: "refuse", False: "either", None: "either"}[refuse]
    return (
        command,
        expect,
        f"{'/'.join(map(str, path))} -> {how} ({value!r:.40})",
        [folder / "model.json", folder / "fit"],
    )


def mesh_specimen(folder):
    """A small human mesh specimen: three spheres of ossicle lengths."""
    root = folder / "raw_ct" / "tiny"
    root.mkdir(parents=True)
    for bone, diameter in BONE_DIAMETERS_MM.items():
        vertices, faces = icosphere(diameter / 2)
        (root / f"{bone}.stl").write_bytes(binary_stl(vertices, faces))
    (root / "specimen.toml").write_text('species = "human"\nmesh_units = "mm"\n')
    return root


TOML_KEYS = [
    ("", "species"),
    ("", "mesh_units"),
    ("", "segmentation"),
    ("massprops", "density_mg_mm3"),
    ("decimate", "target_faces"),
    ("repair", "min_fragment_fraction"),
    ("layers", "thickness_fraction"),
    ("layers", "cortical_density_mg_mm3"),
    ("bones", "malleus"),
    ("bones", "stapes"),
    ("model", "ear"),
    ("model", "spl_db"),
    ("model", "tm_area_mm2"),
    ("model", "cochlear_load"),
    ("model", "landmarks"),
    ("readings", "mic_tensor"),
    ("fit", "free"),
    ("fit", "n_starts"),
    ("", "unknown_key"),
    ("model", "typo_key"),
]
TOML_VALUES = [
    '"2.2"',
    "true",
    "[1, 2]",
    "{a = 1}",
    "nan",
    "inf",
    "-1",
    "0",
    "1e308",
    '"../../../escaped.stl"',
    '"a\\u0000b"',
    '"/etc/passwd"',
    '"x"',
    "5",
    '""',
    "1.5",
    '"cm"',
    '"left"',
    '["x"]',
]


def _toml_must_refuse(section, key, value):
    good = {
        ("", "species"): {'"x"', '"cm"', '"left"'},
        ("", "mesh_units"): set(),
        ("massprops", "density_mg_mm3"): {"1.5", "5"},
        ("decimate", "target_faces"): {"5"},
        ("repair", "min_fragment_fraction"): {"0", "1.5"},
        ("layers", "thickness_fraction"): set(),
        ("layers", "cortical_density_mg_mm3"): {"1.5", "5"},
        ("model", "ear"): {'"left"'},
        ("model", "spl_db"): {"0", "1.5", "5", "-1"},
        ("model", "tm_area_mm2"): {"1.5", "5"},
        ("model", "cochlear_load"): {"true"},
        ("fit", "n_starts"): set(),
    }
    if key in ("unknown_key", "typo_key"):
        return True
    allowed = good.get((section, key))
    if allowed is None:
        return None
    return value not in allowed


def mutate_specimen_toml(rng, folder):
    section, key = TOML_KEYS[int(rng.integers(len(TOML_KEYS)))]
    value = TOML_VALUES[int(rng.integers(len(TOML_VALUES)))]
    model_only = section in ("model", "readings", "fit") and rng.random() < 0.7
    if model_only:
        root = folder / "raw_ct" / "gp"
        shutil.copytree(GP, root)
        text = (root / "specimen.toml").read_text()
    else:
        root = mesh_specimen(folder)
        text = (root / "specimen.toml").read_text()
    line = f"{key} = {value}"
    if section:
        header = f"[{section}]"
        lines = text.split("\n")
        found = [k for k, l in enumerate(lines) if l.split("#")[0].strip() == header]
        if found:
            lines.insert(found[0] + 1, line)
        else:
            lines += ["", header, line]
        start = lines.index(line) - 1
        end = next((k for k in range(start + 1, len(lines)) if lines[k].startswith("[")), len(lines))
        same = [k for k in range(start + 2, end) if lines[k].split("=")[0].strip() == key]
        for k in reversed(same):
            del lines[k]
        text = "\n".join(lines)
    else:
        existing = [l for l in text.splitlines() if l.split("=")[0].strip() == key]
        text = text.replace(existing[0], line, 1) if existing else line + "\n" + text
    (root / "specimen.toml").write_text(text)
    stage = "model" if model_only else ["ingest", "decimate"][int(rng.integers(2))]
    if stage == "decimate":
        commands = [
            ["ingest", "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"],
            ["decimate", "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"],
        ]
    else:
        commands = [[stage, "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"]]
    refuse = _toml_must_refuse(section, key, value)
    if model_only and section == "":
        refuse = None
    expect = {True: "refuse", False: "accept", None: "either"}[refuse]
    return commands, expect, f"[{section}] {key} = {value}", [folder / "outputs"]


def mutate_markups(rng, folder):
    root = folder / "raw_ct" / "gp"
    shutil.copytree(GP, root)
    path = root / "landmarks.mrk.json"
    document = json.loads(path.read_text())
    target, old, value, how = _replace_somewhere(rng, document)
    # Positions and labels are what the model reads.
    joined = "/".join(map(str, target))
    reads = (
        "controlPoints" in joined
        and (joined.endswith("position") or "/position/" in joined or joined.endswith("label"))
    ) or joined in ("markups", "markups/0", "markups/0/controlPoints")
    refuse = reads and how in ("wrong kind", "not finite", "huge", "deleted", "string")
    text = json.dumps(document, allow_nan=True)
    if rng.random() < 0.05:
        text, refuse, how = "{" * 50_000 + "}" * 50_000, True, "nested 50000 deep"
    path.write_text(text)
    command = ["model", "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"]
    expect = "refuse" if refuse else "either"
    return [command], expect, f"{joined} -> {how} ({value!r:.40})", [folder / "outputs"]


def mutate_mesh(rng, folder):
    """A stapes-sized closed mesh damaged geometrically, through ingest, repair, decimate or massprops."""
    vertices, faces = icosphere(BONE_DIAMETERS_MM["stapes"] / 2, subdivisions=2)
    kind = int(rng.integers(0, 10))
    expect, warn = "either", False
    if kind == 0:
        vertices = vertices.copy()
        vertices[:, 2] = 0.0
        what, expect = "flattened into a plane", "refuse"
    elif kind == 1:
        extra = faces[rng.integers(0, len(faces), size=int(rng.integers(1, 20)))]
        faces = np.vstack([faces, extra])
        what = f"{len(extra)} duplicate faces"
    elif kind == 2:
        k = rng.integers(0, len(faces), size=int(rng.integers(1, 20)))
        faces = faces.copy()
        faces[k, 2] = faces[k, 1]
        what = f"{len(k)} degenerate faces"
    elif kind == 3:
        keep = np.ones(len(faces), bool)
        keep[rng.integers(0, len(faces), size=int(rng.integers(1, 30)))] = False
        faces = faces[keep]
        what = f"{(~keep).sum()} faces removed (holes)"
    elif kind == 4:
        vertices = rng.normal(size=(int(rng.integers(3, 60)), 3)) * 1.5
        faces = rng.integers(0, len(vertices), size=(int(rng.integers(1, 80)), 3))
        what = "a triangle soup"
    elif kind == 5:
        second = vertices * 0.5 + [4.0, 0, 0]
        faces = np.vstack([faces, faces[:, ::-1] + len(vertices)])
        vertices = np.vstack([vertices, second])
        what, warn = "a second component wound inside out", True
    elif kind == 6:
        second = vertices + [vertices[:, 0].max() - vertices[:, 0].min(), 0, 0]
        faces = np.vstack([faces, faces + len(vertices)])
        vertices = np.vstack([vertices, second])
        what = "two spheres touching"
    elif kind == 7:
        faces = faces[:1]
        what, expect = "one triangle", "refuse"
    elif kind == 8:
        vertices = vertices + rng.normal(size=vertices.shape) * 1e-7
        what = "corners jittered by 1e-7 mm"
    else:
        faces = faces[:, ::-1]
        what, warn = "wound inside out", True
    source = folder / "stapes.stl"
    source.write_bytes(binary_stl(np.asarray(vertices, float), np.asarray(faces)))
    command = int(rng.integers(0, 4))
    if command == 0:
        commands = [["massprops", str(source), "--json", "--no-size-check"]]
    elif command == 1:
        commands = [
            ["ingest", str(source), "-o", str(folder / "01"), "--no-size-check", "--quiet"],
            ["repair", str(folder / "01" / "stapes.stl"), "-o", str(folder / "03"), "--quiet"],
        ]
    elif command == 2:
        commands = [
            [
                "decimate",
                str(source),
                "--target-faces",
                str(int(rng.integers(4, 400))),
                "-o",
                str(folder / "02"),
                "--quiet",
            ]
        ]
    else:
        commands = [["repair", str(source), "-o", str(folder / "03"), "--quiet"]]
    if warn and command in (0,):
        expect = "warn"
    if expect == "refuse" and command == 2:
        expect = "either"  # decimation takes open and flat meshes; repair and massprops judge them
    return commands, expect, what, [folder / "01", folder / "02", folder / "03"]


def options_case(rng, folder):
    """Command-line edge cases: output paths, special files, option values."""
    vertices, faces = icosphere(BONE_DIAMETERS_MM["stapes"] / 2)
    source = folder / "stapes.stl"
    source.write_bytes(binary_stl(vertices, faces))
    (folder / "afile").write_text("x")
    (folder / "mine").mkdir()
    (folder / "mine" / "keep.txt").write_text("keep")
    fifo = folder / "fifo.stl"
    os.mkfifo(fifo)
    cases = [
        (["ingest", str(source), "-o", str(source)], "refuse", "-o the input file"),
        (["ingest", str(source), "-o", str(folder / "afile" / "sub")], "refuse", "-o below a file"),
        (["ingest", str(source), "-o", str(folder / "mine")], "refuse", "-o a user's folder"),
        (["ingest", str(source), "-o", str(folder)], "refuse", "-o the folder holding the input"),
        (["massprops", str(source), "-o", str(source)], "refuse", "massprops -o the input"),
        (["massprops", str(source), "-o", str(folder / "mine")], "refuse", "massprops -o a folder"),
        (["massprops", str(fifo)], "refuse", "a FIFO"),
        (["massprops", "/dev/zero"], "refuse", "/dev/zero"),
        (["massprops", str(source), "--density", "0"], "refuse", "--density 0"),
        (["massprops", str(source), "--density", "nan"], "refuse", "--density nan"),
        (["massprops", str(source), "--units", "furlong"], "refuse", "unknown units"),
        (["ingest", str(source), "-o", str(folder / "o"), "--merge-tolerance", "1"], "refuse", "merge tolerance 1"),
        (["decimate", str(source), "--target-faces", "0", "-o", str(folder / "o")], "refuse", "--target-faces 0"),
        (["decimate", str(source), "--ratio", "2", "-o", str(folder / "o")], "refuse", "--ratio 2"),
        (
            [
                "model",
                "--specimen",
                str(GP),
                "--spl-db",
                "1e308",
                "--tm-area-mm2",
                "20",
                "--out-root",
                str(folder / "outputs"),
            ],
            "refuse",
            "--spl-db 1e308",
        ),
        (["ingest", str(folder / "a\x00b.stl"), "-o", str(folder / "o")], "refuse", "NUL in a file name"),
        (["layers", str(source), "--json", "--thickness-fraction", "-1"], "refuse", "negative thickness fraction"),
    ]
    command, expect, what = cases[int(rng.integers(len(cases)))]
    return [command], expect, what, [folder / "o", folder / "outputs"]


#: Strings make or a shell reads as code, or that leave the specimen folder (issue 21), for hostile_toml.
HOSTILE_STRINGS = [
    "g$(shell touch PWNED)",
    "`touch PWNED`",
    "a;touch PWNED",
    "$(PWNED)",
    "../../../../escaped",
    "/tmp/escaped",
    "a b",
    "a:b",
    "a#b",
    "a%b",
    "${HOME}",
    "..",
    "a/../../b",
    "a|b",
    "a'b",
    "x\\nPWNED",
    "a=b",
    "*",
    "?",
    "[a]",
    "~/x",
    "-rf",
]
#: The keys of specimen.toml that name files or commands, as TOML lines with VALUE in them.
HOSTILE_KEYS = [
    'segmentation = "{}"',
    '[bones]\nmalleus = "{}"',
    '[model]\nlandmarks = "{}"',
    '[fit]\ntargets = "{}"',
    '[generate]\ncommand = "sample-ct"\nsource = "../src"\noutput = "{}"',
    '[generate]\ncommand = "sample-ct"\nsource = "{}"',
    '[generate]\ncommand = "{}"\nsource = "../src"',
]


def hostile_toml_case(rng, folder):
    """A specimen.toml string that make or a shell would read as code: every stage must refuse it."""
    value = HOSTILE_STRINGS[int(rng.integers(len(HOSTILE_STRINGS)))]
    key = HOSTILE_KEYS[int(rng.integers(len(HOSTILE_KEYS)))]
    root = folder / "raw_ct" / "zz"
    root.mkdir(parents=True)
    (folder / "raw_ct" / "src").mkdir()
    (root / "specimen.toml").write_text('species = "human"\n' + key.format(value) + "\n")
    stage = ["ingest", "model", "uq"][int(rng.integers(3))]
    command = [stage, "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"]
    return [command], "refuse", f"{key.splitlines()[-1].split(' =')[0]} = {value!r}", [folder / "outputs"]


def foreign_out_case(rng, folder):
    """-o at a folder the pipeline did not write (or one it wrote, with a user's file in it): refused, unchanged."""
    vertices, faces = icosphere(BONE_DIAMETERS_MM["stapes"] / 2)
    source = folder / "stapes.stl"
    source.write_bytes(binary_stl(vertices, faces))
    target = folder / "target"
    target.mkdir()
    kind = int(rng.integers(6))
    if kind == 0:  # a browser extension's folder
        (target / "manifest.json").write_text('{"manifest_version": 3}')
        (target / "bg.js").write_text("x")
    elif kind == 1:  # a manifest with the pipeline's keys that lists less than the folder holds
        (target / "manifest.json").write_text(
            json.dumps(
                {
                    "written_by": "middle-ear-pipeline",
                    "stage": "01_ingest",
                    "inputs": [],
                    "parameters": {},
                    "outputs": [],
                    "versions": {},
                }
            )
        )
        (target / "thesis.tex").write_text("years of work")
    elif kind == 2:  # a manifest that does not parse
        (target / "manifest.json").write_text("{")
        (target / "data.csv").write_text("1,2")
    elif kind == 3:  # a manifest naming another writer
        (target / "manifest.json").write_text(
            json.dumps(
                {
                    "written_by": "someone-else",
                    "stage": "x",
                    "inputs": [],
                    "parameters": {},
                    "outputs": [],
                    "versions": {},
                }
            )
        )
    elif kind == 4:  # a symbolic link to the user's folder
        (folder / "mine").mkdir()
        (folder / "mine" / "keep.txt").write_text("keep")
        target.rmdir()
        target.symlink_to(folder / "mine")
    else:  # a file of the user's below
        (target / "sub").mkdir()
        (target / "sub" / "notes.md").write_text("mine")
    stage = ["ingest", "decimate", "repair"][int(rng.integers(3))]
    return [[stage, str(source), "-o", str(target), "--quiet"]], "refuse", f"{stage} -o foreign folder kind {kind}", []


# --- numbers: huge and tiny numbers in every file and option (issue 21) ---------------------

#: The numbers of the ``numbers`` family: each case puts one of them at one seeded place.
NUMBERS = (1e308, -1e308, 1e-308, 5e-324, 1e300, 0, -0.0, 1e-300, 2**63, 2**64)


def _number_text(value):
    """A number as files and command lines spell it: a float's repr (1e+308, 5e-324, -0.0), an int's digits."""
    return repr(value) if isinstance(value, float) else str(value)


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _get(node, path):
    for key in path:
        node = node[key]
    return node


def _massprops_check(density=None):
    """A check of a ``massprops --json`` record: finite, positive, and mass = density x volume."""

    def check(status, out, err, case):
        if status != 0:
            return []
        try:
            record = json.loads(out)
        except ValueError:
            return [f"message: massprops --json printed no JSON ({out[:60]!r})"]
        volume, mass = record.get("volume_mm3"), record.get("mass_mg")
        if not (_is_number(volume) and _is_number(mass) and volume > 0 and mass > 0):
            return [f"wrong: massprops reports volume {volume!r} mm^3 and mass {mass!r} mg"]
        rho = record.get("density_mg_mm3") if density is None else density
        # Where density x volume is a normal float the record must say it (a subnormal product is inexact).
        if _is_number(rho) and rho * volume >= 1e-300 and not math.isclose(mass, rho * volume, rel_tol=1e-12):
            return [f"wrong: mass {mass!r} mg is not density {rho!r} x volume {volume!r}"]
        return []

    return check


#: specimen.toml's numeric keys: (section, key, stage that reads it, mesh or model-only specimen).
NUMERIC_TOML_KEYS = [
    ("massprops", "density_mg_mm3", "ingest"),
    ("decimate", "target_faces", "decimate"),
    ("repair", "min_fragment_fraction", "repair"),
    ("layers", "thickness_fraction", "layers"),
    ("layers", "cortical_density_mg_mm3", "layers"),
    ("layers", "trabecular_density_mg_mm3", "layers"),
    ("model", "spl_db", "model"),
    ("model", "tm_area_mm2", "model"),
    ("model", "footplate_area_mm2", "model"),
    ("model", "cochlear_resistance_pa_s_per_m3", "model"),
    ("model.centers_of_mass_mm", "MIC", "model"),
    ("model.centers_of_mass_mm", "stapes", "model"),
    ("fit", "n_starts", "model"),
    ("uq", "samples", "uq"),
    ("uq", "sobol_base", "uq"),
    ("uq", "seed", "uq"),
]


def _integer_in(value, low, high):
    return isinstance(value, int) and not isinstance(value, bool) and low <= value <= high


def _toml_number_valid(section, key, value):
    """True/False where docs/errors.md (Limits) and specimen.toml's rules decide the value, None where they do not."""
    from pipeline.core.specimen import RANGES, range_violation

    name = f"{section}.{key}"
    if name in RANGES:
        return range_violation(name, float(value)) is None
    if name == "decimate.target_faces":
        return _integer_in(value, 4, float("inf"))
    if name == "fit.n_starts":
        return _integer_in(value, 1, 100)
    if name == "uq.samples":
        return _integer_in(value, 100, 1_000_000)
    if name == "uq.sobol_base":
        return _integer_in(value, 16, 2**16) and not value & (value - 1)
    if name == "uq.seed":
        return _integer_in(value, 1, 2**63 - 1)
    return None


def _gp_specimen(folder, keep_fit=False):
    """A copy of the guinea-pig seed specimen (model only); without its [fit] unless asked (the fit takes seconds)."""
    root = folder / "raw_ct" / "gp"
    shutil.copytree(GP, root)
    if not keep_fit:
        text = (root / "specimen.toml").read_text()
        (root / "specimen.toml").write_text(text[: text.index("[fit]")])
    return root


def _set_toml_number(root, section, key, value, rng):
    """Put ``key = value`` into ``[section]`` of root/specimen.toml (a coordinate of a list for the centres)."""
    path = root / "specimen.toml"
    lines = path.read_text().split("\n")
    text = _number_text(value)
    header = f"[{section}]"
    found = [k for k, l in enumerate(lines) if l.split("#")[0].strip() == header]
    if section == "model.centers_of_mass_mm":
        k = next(i for i in range(found[0] + 1, len(lines)) if lines[i].split("=")[0].strip() == key)
        numbers = [p.strip() for p in lines[k].split("#")[0].split("=", 1)[1].strip()[1:-1].split(",")]
        numbers[int(rng.integers(3))] = text
        lines[k] = f"{key} = [{', '.join(numbers)}]"
    elif found:
        end = next((i for i in range(found[0] + 1, len(lines)) if lines[i].startswith("[")), len(lines))
        lines = [l for i, l in enumerate(lines) if not (found[0] < i < end and l.split("=")[0].strip() == key)]
        lines.insert(found[0] + 1, f"{key} = {text}")
    else:
        lines += ["", header, f"{key} = {text}"]
    path.write_text("\n".join(lines))


#: A targets file the guinea-pig model input fits (``fit --targets``): a scalar, a response with a phase, a ratio.
TARGETS_CSV = (
    "quantity,frequency_hz,value,phase_deg,sd,unit,source\n"
    'isolated_stapes_stiffness_n_per_m,,16,,7,N/m,"Wada et al. 2001, 16+-7 N/m"\n'
    "umbo_velocity_per_pa,1000,2e-4,30,5e-5,m/s/Pa,fuzz\n"
    "footplate_to_umbo_velocity,800,0.5,,0.1,1,fuzz\n"
)


def _target_row_valid(fields):
    """Whether a targets row keeps docs/errors.md's limits (value 1e-30..1e30, sd/value 1e-6..1e3, frequency <= 1 MHz)."""
    value, sd = float(fields["value"]), float(fields["sd"])
    if not (value > 0 and sd > 0 and 1e-30 <= value <= 1e30 and 1e-6 <= sd / value <= 1e3):
        return False
    if fields["frequency_hz"]:
        frequency = float(fields["frequency_hz"])
        if not 0 < frequency <= 1e6:
            return False
    if fields["phase_deg"] and not math.isfinite(float(fields["phase_deg"])):
        return False
    return True


def _mi_path(folder, base):
    path = folder / "model_input.json"
    path.write_text(json.dumps(base))
    return path


#: Command-line numeric options: (command, option, whether a value may be accepted by docs/errors.md's bounds).
NUMBER_OPTIONS = [
    ("massprops", "--density", lambda x: 0 < x <= 30),
    ("ingest", "--density", lambda x: 0 < x <= 30),
    ("repair", "--min-fragment-fraction", lambda x: 0 <= x < 1),
    ("layers", "--thickness-fraction", lambda x: 0 < x < 0.5),
    ("layers", "--cortical-density", lambda x: 0 < x <= 30),
    ("layers", "--trabecular-density", lambda x: 0 < x <= 30),
    ("ingest", "--merge-tolerance", lambda x: 0 <= x <= 1e-3),
    ("massprops", "--merge-tolerance", lambda x: 0 <= x <= 1e-3),
    ("decimate", "--target-faces", lambda x: x >= 4),
    ("decimate", "--ratio", lambda x: 0 < x <= 1),
    ("model", "--spl-db", lambda x: -50 <= x <= 194),
    ("model", "--tm-area-mm2", lambda x: 0 < x <= 1000),
    ("uq", "--samples", lambda x: 100 <= x <= 1_000_000),
    ("uq", "--sobol-base", lambda x: 16 <= x <= 2**16 and not x & (x - 1)),
    ("uq", "--seed", lambda x: 1 <= x <= 2**63 - 1),
    ("fit", "--starts", lambda x: 1 <= x <= 100),
    # 1e-4 mm voxels on a 8 mm bone are 5e14 of them, past sample-ct's 6e8.
    ("sample-ct", "--voxel-mm", lambda x: x >= 1e-4),
    ("sample-ct", "--seed", lambda x: x >= 0),
    ("inertia", "--voxels-per-thickness", lambda x: 0 < x <= 100),
]
#: The options argparse reads with int(): 1e+308 and -0.0 are refused there.
INT_OPTIONS = ("--target-faces", "--samples", "--sobol-base", "--seed", "--starts")


def _option_argv(command, option, text, folder, base):
    """The command line of a numeric-option case (option given as --option=VALUE, so -1e+308 is a value)."""
    stapes = folder / "stapes.stl"
    vertices, faces = icosphere(BONE_DIAMETERS_MM["stapes"] / 2)
    stapes.write_bytes(binary_stl(vertices, faces))
    given = f"{option}={text}"
    if command == "massprops":
        return ["massprops", str(stapes), "--json", given]
    if command in ("ingest", "repair", "decimate"):
        return [command, str(stapes), "-o", str(folder / "out"), "--quiet", given]
    if command == "layers":
        return ["layers", str(stapes), "--json", given]
    if command == "model":
        other = "--tm-area-mm2=23.9" if option == "--spl-db" else "--spl-db=94"
        return ["model", "--input", str(_mi_path(folder, base)), "-o", str(folder / "model.json"), given, other]
    if command == "uq":
        return [
            "uq",
            "--input",
            str(_mi_path(folder, base)),
            "--vary",
            "lig_annulare.stiffness:lognormal:0.3",
            "-o",
            str(folder / "out"),
            "--quiet",
            given,
        ]
    if command == "fit":
        return [
            "fit",
            "--input",
            str(_mi_path(folder, base)),
            "--targets",
            str(REPO / "pipeline/core/species_data/targets/guinea-pig.csv"),
            "--free",
            "lig_annulare.stiffness",
            "-o",
            str(folder / "out"),
            given,
        ]
    if command == "sample-ct":
        source = mesh_specimen(folder)
        voxel = [] if option == "--voxel-mm" else ["--voxel-mm=0.25"]
        return ["sample-ct", str(source), "-o", str(folder / "out"), "--quiet", given, *voxel]
    (folder / "d03").mkdir()
    (folder / "d04").mkdir()
    return ["inertia", str(folder / "d03"), str(folder / "d04"), "-o", str(folder / "out"), given]


def _volume(vertices, faces):
    """The signed volume of a mesh as the pipeline's own integrals give it (reference: the mean vertex)."""
    from pipeline.mesh.massprops import volume_integrals

    vertices = np.asarray(vertices, dtype=np.float64)
    with np.errstate(all="ignore"):
        return float(volume_integrals(vertices, faces, vertices.mean(axis=0))[0])


def _coordinates_case(rng, folder):
    """A stapes sphere as ASCII STL, OBJ or binary STL with one coordinate, or all, changed by a number."""
    vertices, faces = icosphere(BONE_DIAMETERS_MM["stapes"] / 2)
    value = NUMBERS[int(rng.integers(len(NUMBERS)))]
    mode = ["one coordinate", "scaled by", "moved by"][int(rng.integers(3))]
    vertices = vertices.astype(object) if isinstance(value, int) and mode == "one coordinate" else vertices.copy()
    with np.errstate(all="ignore"):
        if mode == "one coordinate":
            vertices[int(rng.integers(len(vertices))), int(rng.integers(3))] = value
        elif mode == "scaled by":
            vertices = vertices * float(value)
        else:
            vertices = vertices + np.eye(3)[int(rng.integers(3))] * float(value)
    kind = ["ascii", "obj", "binary"][int(rng.integers(3))]
    if kind == "binary":
        with np.errstate(all="ignore"):
            stored = np.asarray(vertices, dtype=np.float64).astype(np.float32).astype(np.float64)
        path = folder / "stapes.stl"
        path.write_bytes(binary_stl(stored, faces))
    else:
        stored = np.asarray([[float(c) for c in row] for row in vertices])
        path = folder / ("stapes.stl" if kind == "ascii" else "stapes.obj")
        texts = [[_number_text(c if isinstance(c, int) else float(c)) for c in row] for row in vertices]
        if kind == "ascii":
            lines = ["solid fuzz"]
            for face in faces:
                lines += ["  facet normal 0 0 0", "    outer loop"]
                lines += [f"      vertex {' '.join(texts[k])}" for k in face]
                lines += ["    endloop", "  endfacet"]
            path.write_text("\n".join(lines + ["endsolid fuzz"]) + "\n")
        else:
            path.write_text(
                "".join(f"v {' '.join(t)}\n" for t in texts)
                + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in faces)
            )
    finite = np.isfinite(stored).all()
    largest = float(np.abs(stored).max()) if finite else float("inf")
    volume = _volume(stored, faces) if finite else float("nan")
    if not finite or largest > 1e9:
        expect = "refuse"  # docs/errors.md, Limits: a coordinate of at most 1e9 in the file's units
    elif not volume >= 1e-290:
        expect = "refuse"  # a sphere shrunk below float's range encloses no volume the integrals can hold
    else:
        expect = "either"
    what = f"{kind} {path.suffix}: {mode} {_number_text(value)}"
    if rng.random() < 0.6:
        argv = ["massprops", str(path), "--json", "--no-size-check"]
        check = _massprops_check(2.2)

        def volume_check(status, out, err, case, base_check=check):
            problems = base_check(status, out, err, case)
            if status == 0 and not problems and expect == "either":
                reported = json.loads(out)["volume_mm3"]
                if not math.isclose(reported, abs(volume), rel_tol=1e-9):
                    problems.append(f"wrong: volume {reported!r} mm^3, the file's polyhedron has {abs(volume)!r}")
            return problems

        return [argv], expect, what, [folder / "out"], volume_check
    if expect == "refuse" and finite and largest <= 1e9:
        expect = "either"  # ingest reports a mesh that encloses nothing (closed: false); repair refuses it
    return (
        [["ingest", str(path), "-o", str(folder / "out"), "--no-size-check", "--quiet"]],
        expect,
        what,
        [folder / "out"],
        None,
    )


_BASE_MODEL_JSON = {}


def _base_model_json(base):
    """The model.json of the guinea-pig model input (stage 06's assembly), made once."""
    if "text" not in _BASE_MODEL_JSON:
        with tempfile.TemporaryDirectory() as tmp:
            source = Path(tmp) / "model_input.json"
            source.write_text(json.dumps(base))
            status = run_command(["model", "--input", str(source), "-o", str(Path(tmp) / "model.json")])[0]
            assert status == 0, "the base model input does not assemble"
            _BASE_MODEL_JSON["text"] = (Path(tmp) / "model.json").read_text()
    return json.loads(_BASE_MODEL_JSON["text"])


def numbers_case(rng, folder, base):
    """One of NUMBERS at a seeded place of a model input, model.json, specimen.toml, a targets CSV, an option or a mesh.

    Expected: exit 0 with a result that looks right (strict JSON, a mass that is density x volume, the file's
    volume) or exit 2 with one error line; out-of-bounds values (docs/errors.md, Limits) refused.
    """
    value = NUMBERS[int(rng.integers(len(NUMBERS)))]
    text = _number_text(value)
    where = ["model_input", "model_input", "model_json", "toml", "toml", "targets", "option", "option", "coordinates"][
        int(rng.integers(9))
    ]
    if where == "coordinates":
        return _coordinates_case(rng, folder)
    if where in ("model_input", "model_json"):
        document = copy.deepcopy(base) if where == "model_input" else _base_model_json(base)
        numeric = [p for p, v in _paths(document) if p and _is_number(v)]
        path = numeric[int(rng.integers(len(numeric)))]
        old = _get(document, path)
        _set(document, path, value)
        name = "model_input.json" if where == "model_input" else "model.json"
        source = folder / name
        source.write_text(json.dumps(document))
        joined = "/".join(map(str, path))
        if where == "model_json":
            command = ["analyze", str(source), "--input", str(_mi_path(folder, base)), "--json"]
            return [command], "either", f"model.json {joined} = {text} (was {old!r})", [], None
        refuse = _must_refuse(path, value, "huge" if abs(value) > 1e12 else "rescaled", old)
        if rng.random() < 0.85:
            command = ["model", "--input", str(source), "-o", str(folder / "model.json")]
        else:
            command = [
                "fit",
                "--input",
                str(source),
                "--targets",
                str(REPO / "pipeline/core/species_data/targets/guinea-pig.csv"),
                "--free",
                "lig_annulare.stiffness",
                "--starts",
                "1",
                "-o",
                str(folder / "fit"),
            ]
        expect = "refuse" if refuse else "either"
        return (
            [command],
            expect,
            f"model input {joined} = {text} (was {old!r})",
            [folder / "model.json", folder / "fit"],
            None,
        )
    if where == "toml":
        section, key, stage = NUMERIC_TOML_KEYS[int(rng.integers(len(NUMERIC_TOML_KEYS)))]
        out = folder / "outputs"
        if stage in ("model", "uq"):
            root = _gp_specimen(folder, keep_fit=section == "fit")
            _set_toml_number(root, section, key, value, rng)
            commands = [["model", "--specimen", str(root), "--out-root", str(out), "--quiet"]]
            if stage == "uq":
                commands.append(["uq", "--specimen", str(root), "--out-root", str(out), "--quiet"])
        else:
            root = mesh_specimen(folder)
            _set_toml_number(root, section, key, value, rng)
            chain = ["ingest", "decimate", "repair", "layers"]
            commands = [
                [s, "--specimen", str(root), "--out-root", str(out), "--quiet"] for s in chain[: chain.index(stage) + 1]
            ]
        valid = _toml_number_valid(section, key, value)
        expect = {True: "either", False: "refuse", None: "either"}[valid]
        return commands, expect, f"specimen.toml [{section}] {key} = {text}", [out], None
    if where == "targets":
        lines = TARGETS_CSV.splitlines()
        header = lines[0].split(",")
        k = int(rng.integers(1, len(lines)))
        fields = dict(zip(header, next(csv.reader([lines[k]]))))
        choices = [c for c in ("value", "sd", "frequency_hz", "phase_deg") if fields[c]]
        column = choices[int(rng.integers(len(choices)))]
        fields[column] = text
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="").writerow([fields[c] for c in header])
        lines[k] = buffer.getvalue()
        targets = folder / "targets.csv"
        targets.write_text("\n".join(lines) + "\n")
        command = [
            "fit",
            "--input",
            str(_mi_path(folder, base)),
            "--targets",
            str(targets),
            "--free",
            "lig_annulare.stiffness",
            "--starts",
            "1",
            "-o",
            str(folder / "fit"),
        ]
        expect = "either" if _target_row_valid(fields) else "refuse"
        return [command], expect, f"targets line {k + 1} {column} = {text}", [folder / "fit"], None
    command, option, rule = NUMBER_OPTIONS[int(rng.integers(len(NUMBER_OPTIONS)))]
    valid = isinstance(value, int) and rule(value) if option in INT_OPTIONS else rule(float(value))
    expect = "either" if valid else "refuse"
    argv = _option_argv(command, option, text, folder, base)
    check = None
    if command == "massprops" and option == "--density" and valid:
        check = _massprops_check(float(value))
    return [argv], expect, f"{command} {option}={text}", [folder / "out", folder / "model.json"], check


# --- fifo: a FIFO behind every kind of file reference --------------------------------------

#: Longest a command may wait on a FIFO, s, before the watchdog opens the FIFO's other end (a ``hang`` finding).
FIFO_TIMEOUT_S = 5
#: Mesh suffixes a FIFO is named with.
FIFO_MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".vtk", ".vtp", ".glb", ".gltf", ".3mf")


class FifoWatchdog:
    """After ``timeout`` s, keep opening both ends of every FIFO below ``folder`` (non-blocking), so that a command
    blocked on one, in Python or in a C library, gets EOF and returns; ``fired`` says it had to."""

    def __init__(self, folder, timeout=None):
        import threading

        self.folder, self.fired = Path(folder), False
        self.timeout = FIFO_TIMEOUT_S if timeout is None else timeout
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    def _fifos(self):
        import stat

        found = []
        for path in self.folder.rglob("*"):
            try:
                if stat.S_ISFIFO(os.lstat(path).st_mode):
                    found.append(path)
            except OSError:
                continue
        return found

    def _run(self):
        if self._stop.wait(self.timeout):
            return
        self.fired = True
        while not self._stop.is_set():
            for path in self._fifos():
                for flags in (os.O_RDONLY | os.O_NONBLOCK, os.O_WRONLY | os.O_NONBLOCK):
                    try:
                        os.close(os.open(path, flags))
                    except OSError:
                        pass  # ENXIO: no reader waits on it
            self._stop.wait(0.05)


def _gltf_with_buffer(folder, buffer_name):
    """A stapes sphere as .gltf whose one buffer is the external file ``buffer_name`` (not written here)."""
    vertices, faces = icosphere(BONE_DIAMETERS_MM["stapes"] / 2)
    data = vertices.astype("<f4").tobytes() + faces.astype("<u4").tobytes()
    document = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": len(data), "uri": buffer_name}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(vertices) * 12},
            {"buffer": 0, "byteOffset": len(vertices) * 12, "byteLength": faces.size * 4},
        ],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": len(vertices),
                "type": "VEC3",
                "min": vertices.min(axis=0).tolist(),
                "max": vertices.max(axis=0).tolist(),
            },
            {"bufferView": 1, "componentType": 5125, "count": int(faces.size), "type": "SCALAR"},
        ],
    }
    path = folder / "stapes.gltf"
    path.write_text(json.dumps(document))
    return path, data


def _repair_folder(folder):
    """A folder of three repaired bones as stage 03 writes them (report.json names them) and a frame.json."""
    from pipeline.mesh.stl import write_stl

    bones = folder / "03"
    bones.mkdir()
    for bone, diameter in BONE_DIAMETERS_MM.items():
        vertices, faces = icosphere(diameter / 2)
        write_stl(bones / f"{bone}.stl", vertices, faces)
    (bones / "report.json").write_text(json.dumps({"units": "mm", "bones": {b: {} for b in BONE_DIAMETERS_MM}}))
    frame = folder / "frame.json"
    frame.write_text(json.dumps({"origin_mm": [0.0, 0.0, 0.0], "rotation_rows_xyz_in_mesh": np.eye(3).tolist()}))
    return bones, frame


def fifo_case(rng, folder, base):
    """A FIFO where a command reads a file: refused in one line within FIFO_TIMEOUT_S, never blocking."""
    kind = int(rng.integers(0, 22))
    out = folder / "out"
    expect = "refuse"
    mi = _mi_path(folder, base)
    if kind <= 4:  # the mesh argument of a stage or of massprops, in every mesh format
        suffix = FIFO_MESH_SUFFIXES[int(rng.integers(len(FIFO_MESH_SUFFIXES)))]
        fifo = folder / f"stapes{suffix}"
        os.mkfifo(fifo)
        argv = [
            [["ingest", str(fifo), "-o", str(out), "--quiet"]],
            [["massprops", str(fifo), "--json"]],
            [["repair", str(fifo), "-o", str(out), "--quiet"]],
            [["decimate", str(fifo), "--target-faces", "40", "-o", str(out), "--quiet"]],
            [["layers", str(fifo), "--json"]],
        ][kind]
        what = f"{argv[0][0]} of a FIFO named {fifo.name}"
    elif kind == 5:  # a symbolic link to a FIFO
        os.mkfifo(folder / "pipe")
        (folder / "stapes.stl").symlink_to(folder / "pipe")
        argv, what = [["massprops", str(folder / "stapes.stl")]], "massprops of a link to a FIFO"
    elif kind == 6:
        fifo = folder / "model_input.json"
        mi.unlink()
        os.mkfifo(fifo)
        argv, what = [["model", "--input", str(fifo), "-o", str(folder / "model.json")]], "model --input FIFO"
    elif kind == 7:  # analyze: the model.json, or its --input
        fifo = folder / "pipe.json"
        os.mkfifo(fifo)
        if rng.random() < 0.5:
            argv, what = [["analyze", str(fifo), "--input", str(mi)]], "analyze FIFO"
        else:
            model = folder / "base_model.json"
            model.write_text(json.dumps(_base_model_json(base)))
            argv, what = [["analyze", str(model), "--input", str(fifo)]], "analyze --input FIFO"
    elif kind == 8:  # fit: the targets or the input
        fifo = folder / "pipe.csv"
        os.mkfifo(fifo)
        targets = str(REPO / "pipeline/core/species_data/targets/guinea-pig.csv")
        if rng.random() < 0.5:
            argv, what = (
                [
                    [
                        "fit",
                        "--input",
                        str(mi),
                        "--targets",
                        str(fifo),
                        "--free",
                        "lig_annulare.stiffness",
                        "-o",
                        str(out),
                    ]
                ],
                "fit --targets FIFO",
            )
        else:
            argv, what = (
                [
                    [
                        "fit",
                        "--input",
                        str(fifo),
                        "--targets",
                        targets,
                        "--free",
                        "lig_annulare.stiffness",
                        "-o",
                        str(out),
                    ]
                ],
                "fit --input FIFO",
            )
    elif kind == 9:
        fifo = folder / "pipe.json"
        os.mkfifo(fifo)
        argv, what = (
            [["uq", "--input", str(fifo), "--vary", "lig_annulare.stiffness:lognormal:0.3", "-o", str(out), "--quiet"]],
            "uq --input FIFO",
        )
    elif kind == 10:
        fifo = folder / "pipe.json"
        os.mkfifo(fifo)
        kind_ = ["bodies", "elements", "statespace", "mjcf"][int(rng.integers(4))]
        suffix = {"bodies": ".csv", "elements": ".csv", "statespace": ".npz", "mjcf": ".xml"}[kind_]
        argv, what = (
            [["export", kind_, "--input", str(fifo), "-o", str(folder / f"chain{suffix}")]],
            f"export {kind_} --input FIFO",
        )
    elif (
        kind == 11
    ):  # export mjcf --meshes: a bone that is a FIFO, the folder a FIFO, the frame a FIFO, an asset target
        bones, frame = _repair_folder(folder)
        which = int(rng.integers(4))
        meshes = bones
        if which == 0:
            bone = list(BONE_DIAMETERS_MM)[int(rng.integers(3))]
            (bones / f"{bone}.stl").unlink()
            os.mkfifo(bones / f"{bone}.stl")
            what = f"export --meshes with {bone}.stl a FIFO"
        elif which == 1:
            meshes = folder / "pipe"
            os.mkfifo(meshes)
            what = "export --meshes FIFO"
        elif which == 2:
            frame.unlink()
            os.mkfifo(frame)
            what = "export --frame FIFO"
        else:
            (folder / "x" / "meshes").mkdir(parents=True)
            os.mkfifo(folder / "x" / "meshes" / "stapes.stl")
            what = "export mjcf: meshes/stapes.stl beside -o is a FIFO"
        xml = folder / "x" / "chain.xml"
        argv = [["export", "mjcf", "--input", str(mi), "-o", str(xml), "--meshes", str(meshes), "--frame", str(frame)]]
    elif kind == 12:  # specimen.toml's segmentation
        suffix = [".nii", ".nii.gz", ".nrrd", ".seg.nrrd"][int(rng.integers(4))]
        root = folder / "raw_ct" / "zz"
        root.mkdir(parents=True)
        os.mkfifo(root / f"seg{suffix}")
        (root / "specimen.toml").write_text(f'species = "human"\nsegmentation = "seg{suffix}"\n')
        argv = [["ingest", "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"]]
        what = f"segmentation = seg{suffix}, a FIFO"
    elif kind == 13:  # [model] landmarks
        root = _gp_specimen(folder)
        suffix = [".mrk.json", ".fcsv"][int(rng.integers(2))]
        os.mkfifo(root / f"points{suffix}")
        text = (
            (root / "specimen.toml")
            .read_text()
            .replace('landmarks = "landmarks.mrk.json"', f'landmarks = "points{suffix}"')
        )
        (root / "specimen.toml").write_text(text)
        argv = [["model", "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"]]
        what = f"[model] landmarks = points{suffix}, a FIFO"
    elif kind == 14:  # the folder's own landmarks.mrk.json, found by its name
        root = _gp_specimen(folder)
        (root / "landmarks.mrk.json").unlink()
        os.mkfifo(root / "landmarks.mrk.json")
        argv = [["model", "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"]]
        what = "landmarks.mrk.json of the specimen a FIFO"
    elif kind == 15:  # [fit] targets
        root = _gp_specimen(folder, keep_fit=True)
        os.mkfifo(root / "targets.csv")
        text = (root / "specimen.toml").read_text().replace('targets = "species"', 'targets = "targets.csv"')
        (root / "specimen.toml").write_text(text)
        argv = [["model", "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"]]
        what = "[fit] targets = targets.csv, a FIFO"
    elif kind == 16:  # [bones] names a FIFO
        root = mesh_specimen(folder)
        os.mkfifo(root / "pipe.stl")
        (root / "specimen.toml").write_text(
            'species = "human"\nmesh_units = "mm"\n\n[bones]\nmalleus = "malleus.stl"\n'
            'incus = "incus.stl"\nstapes = "pipe.stl"\n'
        )
        (root / "stapes.stl").unlink()
        argv = [["ingest", "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"]]
        what = "[bones] stapes = pipe.stl, a FIFO"
    elif kind == 17:  # a bone found by its name is a FIFO
        root = mesh_specimen(folder)
        bone = list(BONE_DIAMETERS_MM)[int(rng.integers(3))]
        (root / f"{bone}.stl").unlink()
        os.mkfifo(root / f"{bone}.stl")
        argv = [["ingest", "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"]]
        what = f"specimen {bone}.stl a FIFO"
    elif kind == 18:  # specimen.toml itself
        root = folder / "raw_ct" / "zz"
        root.mkdir(parents=True)
        os.mkfifo(root / "specimen.toml")
        stage = ["ingest", "model", "uq"][int(rng.integers(3))]
        argv = [[stage, "--specimen", str(root), "--out-root", str(folder / "outputs"), "--quiet"]]
        what = f"{stage}: specimen.toml a FIFO"
    elif kind == 19:  # a glTF's external buffer
        path, _ = _gltf_with_buffer(folder, "buffer.bin")
        os.mkfifo(folder / "buffer.bin")
        argv = [[["massprops", str(path)], ["ingest", str(path), "-o", str(out), "--quiet"]][int(rng.integers(2))]]
        what = f"{argv[0][0]} of a glTF whose buffer is a FIFO"
    elif kind == 20:  # a stage folder's bone replaced by a FIFO between two stages
        root = mesh_specimen(folder)
        outputs = folder / "outputs"
        argv = [
            ["ingest", "--specimen", str(root), "--out-root", str(outputs), "--quiet"],
            lambda: (
                os.unlink(outputs / "tiny" / "01_ingest" / "stapes.stl"),
                os.mkfifo(outputs / "tiny" / "01_ingest" / "stapes.stl"),
            ),
            ["decimate", "--specimen", str(root), "--out-root", str(outputs), "--quiet"],
        ]
        what = "decimate of a stage 01 folder whose stapes.stl became a FIFO"
    else:  # the output file is a FIFO: replaced or refused, never opened
        fifo = folder / "pipe.json"
        os.mkfifo(fifo)
        stapes = folder / "stapes.stl"
        vertices, faces = icosphere(BONE_DIAMETERS_MM["stapes"] / 2)
        stapes.write_bytes(binary_stl(vertices, faces))
        argv = [
            [["massprops", str(stapes), "-o", str(fifo)], ["model", "--input", str(mi), "-o", str(fifo)]][
                int(rng.integers(2))
            ]
        ]
        what, expect = f"{argv[0][0]} -o FIFO", "either"
    return argv, expect, what, [out, folder / "outputs", folder / "x" / "chain.xml", folder / "model.json"], None


# --- cavities: nested and inside-out pieces, and the volume repair must give ------------------


def _rotation(rng):
    """A seeded rotation matrix."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


#: A cavity piece (its vertices at most this fraction of the enclosing piece's radius from its centre) lies
#: inside the enclosing polyhedron: an icosphere of 1 subdivision holds the ball of 0.93 of its radius.
NESTED_REACH = 0.85


def cavity_pieces(rng):
    """The pieces of one cavities case: (kind, [(radius, centre, wound inward, subdivisions)], what).

    Kinds: ``a`` a cavity (a nested sphere wound inward), ``b`` a nested sphere wound outward, ``c`` a
    separate sphere wound inside out, ``d`` an island inside a cavity.
    """
    kind = "abcd"[int(rng.integers(4))]
    radius = float(rng.uniform(1.5, 2.5))
    subdivisions = [int(rng.integers(1, 3)) for _ in range(3)]

    def inside(outer_radius, inner_radius):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        room = NESTED_REACH * outer_radius - inner_radius
        return direction * float(rng.uniform(0, 0.9)) * room

    pieces = [(radius, np.zeros(3), False, subdivisions[0])]
    if kind in ("a", "b"):
        inner = radius * float(rng.uniform(0.3, 0.6))
        pieces.append((inner, inside(radius, inner), kind == "a", subdivisions[1]))
        what = f"nested sphere {inner / radius:.2f} R wound {'inward (a cavity)' if kind == 'a' else 'outward'}"
    elif kind == "c":
        other = radius * float(rng.uniform(0.3, 0.8))
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        centre = direction * (radius + other) * float(rng.uniform(1.2, 2.0))
        pieces.append((other, centre, True, subdivisions[1]))
        what = f"separate sphere {other / radius:.2f} R wound inside out"
    else:
        cavity = radius * float(rng.uniform(0.45, 0.65))
        centre = inside(radius, cavity)
        island = cavity * float(rng.uniform(0.3, 0.6))
        pieces.append((cavity, centre, True, subdivisions[1]))
        pieces.append((island, centre + inside(cavity, island), False, subdivisions[2]))
        what = f"island {island / radius:.2f} R in a cavity {cavity / radius:.2f} R"
    return kind, pieces, what


def cavity_mesh(rng, pieces):
    """The pieces as one binary STL's corners (float32, as the file holds them), faces and each piece's volume.

    Returns
    -------
    vertices : (m, 3) float64
    faces : (n, 3) int64
    volumes : list of float
        Each piece's volume, wound outward, of its float32 corners (:func:`pipeline.mesh.massprops.volume_integrals`).
    """
    from pipeline.mesh.massprops import volume_integrals

    all_vertices, all_faces, volumes, offset = [], [], [], 0
    order = rng.permutation(len(pieces))
    rotation = _rotation(rng)
    for k in order:
        radius, centre, inward, subdivisions = pieces[k]
        vertices, faces = icosphere(radius, subdivisions)
        vertices = (vertices @ _rotation(rng).T + centre) @ rotation.T
        vertices = vertices.astype(np.float32).astype(np.float64)
        volumes.append((k, float(volume_integrals(vertices, faces, vertices.mean(axis=0))[0])))
        all_vertices.append(vertices)
        all_faces.append((faces[:, ::-1] if inward else faces) + offset)
        offset += len(vertices)
    volumes = [v for _, v in sorted(volumes)]
    return np.vstack(all_vertices), np.vstack(all_faces), volumes


def expected_volume(kind, volumes):
    """The volume of the solid the pieces bound (mm^3), by kind (:func:`cavity_pieces`)."""
    if kind == "a":
        return volumes[0] - volumes[1]
    if kind == "b":
        return volumes[0]
    if kind == "c":
        return volumes[0] + volumes[1]
    return volumes[0] - volumes[1] + volumes[2]


#: Largest relative error of a repaired volume (the pieces' volumes are exact up to float rounding).
VOLUME_RTOL = 1e-6


def cavities_case(rng, folder):
    """Cavities and inside-out pieces through repair (and massprops of the file as it is); ``wrong`` when the volume
    is not the solid's."""
    kind, pieces, what = cavity_pieces(rng)
    vertices, faces, volumes = cavity_mesh(rng, pieces)
    expected = expected_volume(kind, volumes)
    source = folder / "stapes.stl"
    source.write_bytes(binary_stl(vertices, faces))
    what = f"({kind}) {what}: expected {expected:.6g} mm^3"
    if rng.random() < 0.7:
        out = folder / "out"

        def check(status, stdout, err, case):
            if status != 0:
                return []
            record = json.loads((out / "massprops.json").read_text())["bones"]["stapes"]
            reported = json.loads((out / "report.json").read_text())["bones"]["stapes"]["after"]["volume_mm3"]
            problems = []
            if abs(record["volume_mm3"] - expected) > VOLUME_RTOL * expected:
                problems.append(
                    f"wrong: repair ({kind}) gives {record['volume_mm3']:.9g} mm^3, the solid has {expected:.9g}"
                )
            elif abs(reported - expected) > VOLUME_RTOL * expected:
                problems.append(
                    f"wrong: repair's report ({kind}) says {reported:.9g} mm^3, the solid has {expected:.9g}"
                )
            return problems

        return [["repair", str(source), "-o", str(out), "--quiet"]], "accept", f"repair {what}", [out], check

    def check_massprops(status, stdout, err, case):
        if status != 0:
            return []
        volume = json.loads(stdout)["volume_mm3"]
        warned = any(line.startswith("warning:") for line in err.splitlines())
        if abs(volume - expected) > VOLUME_RTOL * expected and not warned:
            return [
                f"wrong: massprops ({kind}) gives {volume:.9g} mm^3 without a warning, the solid has {expected:.9g}"
            ]
        return []

    return [["massprops", str(source), "--json", "--no-size-check"]], "either", f"massprops {what}", [], check_massprops


# --- subprocess families: memory bombs, kills after the swap, concurrent runs ------------------

CHILD = Path(__file__).resolve().with_name("child.py")
#: Address space of a memory-bomb child (``--limit-as``): a stage needs under 0.5 GB.
MEMORY_LIMIT_AS = 2 << 30
#: A memory-bomb child whose peak resident memory passes this allocated what the input claimed.
MEMORY_RSS_MAX = 1 << 30
#: Longest a memory-bomb case may run, s (a refusal takes about one: the interpreter's start).
MEMORY_BOMB_TIMEOUT_S = 20
#: Longest one run of a stage of the kill and concurrent families may take, s.
STAGE_TIMEOUT_S = 60
#: Phrases of a refusal that came from a failed allocation rather than a bound checked first.
ALLOCATION_PHRASES = (
    "not enough memory",
    "unable to allocate",
    "memoryerror",
    "cannot allocate",
    "bad_alloc",
    "out of memory",
)


def _child_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH")])])
    env.update(MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return env


class Child:
    """One ``python fuzz/child.py -- ARGV`` process, its output in files beside the case folder."""

    def __init__(self, argv, case, tag, limit_as=None, at=None, do="kill"):
        import subprocess

        hook = ["--at", at, "--do", do] if at else []
        memory = ["--limit-as", str(limit_as)] if limit_as else []
        self.stdout_path = case.parent / f"{tag}.stdout"
        self.stderr_path = case.parent / f"{tag}.stderr"
        with open(self.stdout_path, "wb") as out, open(self.stderr_path, "wb") as err:
            self.process = subprocess.Popen(
                [sys.executable, str(CHILD), *memory, *hook, "--", *argv],
                cwd=case,
                env=_child_env(),
                stdout=out,
                stderr=err,
                stdin=subprocess.DEVNULL,
            )
        self.started = time.monotonic()
        self.status = self.usage = None
        self.timed_out = False

    def poll(self):
        if self.status is None:
            pid, status, usage = os.wait4(self.process.pid, os.WNOHANG)
            if pid:
                self._reaped(status, usage)
        return self.status

    def _reaped(self, status, usage):
        self.status = self.process.returncode = os.waitstatus_to_exitcode(status)
        self.usage, self.elapsed = usage, time.monotonic() - self.started

    def kill(self):
        if self.poll() is None:
            self.process.kill()
            _, status, usage = os.wait4(self.process.pid, 0)
            self._reaped(status, usage)

    def wait(self, timeout):
        deadline = self.started + timeout
        while self.poll() is None:
            if time.monotonic() > deadline:
                self.timed_out = True
                self.kill()
                break
            time.sleep(0.01)
        return self.status

    @property
    def stderr(self):
        return self.stderr_path.read_text(errors="replace")

    @property
    def stdout(self):
        return self.stdout_path.read_text(errors="replace")

    @property
    def max_rss_bytes(self):
        return self.usage.ru_maxrss * 1024


def judge_child(child, name="the run"):
    """Problems of one finished child's stderr and status: a traceback, a warning, stray lines, not one error line."""
    problems = []
    lines = [l for l in child.stderr.splitlines() if l.strip()]
    if child.timed_out:
        return [f"hang: {name} ran longer than its timeout"]
    if any(l.startswith("Traceback") for l in lines) or child.status not in (0, 2):
        problems.append(f"traceback: {name} exited {child.status}: " + (lines[-1][:120] if lines else ""))
    stray = [l for l in lines if not l.startswith(("error:", "warning:"))]
    if stray and not problems:
        problems.append(("warning: " if "Warning" in stray[0] else "message: stray stderr ") + stray[0][:120])
    if child.status == 2 and sum(l.startswith("error:") for l in lines) != 1:
        problems.append(f"message: {name} refused without exactly one error line")
    return problems


def _write_nifti(path, shape, version=1, dtype=np.uint8):
    """A NIfTI header claiming ``shape`` with a few voxels of data after it (gzip for .nii.gz)."""
    import gzip

    import nibabel

    header = (nibabel.Nifti1Header if version == 1 else nibabel.Nifti2Header)()
    header.set_data_dtype(dtype)
    header.set_data_shape(shape)
    header.set_sform(np.eye(4), code=1)
    header.set_qform(np.eye(4), code=1)
    data = header.binaryblock + b"\0\0\0\0" + b"\1" * 64
    path.write_bytes(gzip.compress(data) if path.name.endswith(".gz") else data)


def _write_nrrd(path, sizes, encoding="raw", layers=False):
    import gzip

    dims = len(sizes)
    directions = "(1,0,0) (0,1,0) (0,0,1)" if not layers else "none (1,0,0) (0,1,0) (0,0,1)"
    header = (
        f"NRRD0004\ntype: uint8\ndimension: {dims}\nspace: left-posterior-superior\nsizes: "
        f"{' '.join(map(str, sizes))}\nspace directions: {directions}\nspace origin: (0,0,0)\n"
        f"encoding: {encoding}\n"
    )
    if layers:
        header += "Segment0_Name:=stapes\nSegment0_LabelValue:=1\nSegment0_Layer:=0\n"
    data = b"\1" * 64
    path.write_bytes(header.encode() + b"\n" + (gzip.compress(data) if encoding == "gzip" else data))


#: Sizes a header claims: astronomic (refused by any allocator) and a few GB (allocated on a large machine).
CLAIMED_SIDES = (30000, 1500, 2000, 4000)


def memory_bomb_case(rng, case, base):
    """An input that claims an enormous size: (argv, expectation, description)."""
    kind = int(rng.integers(0, 15))
    side = CLAIMED_SIDES[int(rng.integers(len(CLAIMED_SIDES)))]
    stapes = case / "stapes.stl"
    vertices, faces = icosphere(BONE_DIAMETERS_MM["stapes"] / 2)
    if kind <= 3:  # a label map's header
        root = case / "raw_ct" / "zz"
        root.mkdir(parents=True)
        if kind == 0:
            name = ["seg.nii", "seg.nii.gz"][int(rng.integers(2))]
            _write_nifti(root / name, (side, side, side))
            what = f"NIfTI-1 {name} claiming {side}^3 voxels"
        elif kind == 1:
            name = "seg.nii"
            _write_nifti(root / name, (2**40, 2**40, 2**40), version=2)
            what = "NIfTI-2 claiming (2^40)^3 voxels"
        elif kind == 2:
            name = ["seg.nrrd", "seg.seg.nrrd"][int(rng.integers(2))]
            encoding = ["raw", "gzip"][int(rng.integers(2))]
            sizes = (side, side, side) if name == "seg.nrrd" else (1, side, side, side)
            _write_nrrd(root / name, sizes, encoding, layers=name != "seg.nrrd")
            what = f"{name} ({encoding}) claiming {side}^3 voxels"
        else:
            name = "seg.nii.gz"
            dtype = [np.int16, np.float64][int(rng.integers(2))]
            _write_nifti(root / name, (side, side, side // 2), dtype=dtype)
            what = f"NIfTI-1 .nii.gz claiming {side}x{side}x{side // 2} of {np.dtype(dtype).name}"
        (root / "specimen.toml").write_text(f'species = "human"\nsegmentation = "{name}"\n')
        return ["ingest", "--specimen", str(root), "--out-root", str(case / "outputs"), "--quiet"], "refuse", what
    count = [2**31, 2**32 - 1, 2**31 - 1, 10**9][int(rng.integers(4))]
    if kind == 4:  # binary STL triangle count
        data = bytearray(binary_stl(vertices, faces))
        data[80:84] = struct.pack("<I", count)
        stapes.write_bytes(bytes(data))
        command = (
            ["massprops", str(stapes)]
            if rng.random() < 0.5
            else ["ingest", str(stapes), "-o", str(case / "out"), "--quiet"]
        )
        return command, "refuse", f"binary STL claiming {count} triangles"
    if kind in (5, 6):  # PLY and OFF headers
        body_v = "".join(f"{x} {y} {z}\n" for x, y, z in vertices)
        body_f = "".join(f"3 {a} {b} {c}\n" for a, b, c in faces)
        if kind == 5:
            fmt = ["ascii", "binary_little_endian"][int(rng.integers(2))]
            header = (
                f"ply\nformat {fmt} 1.0\nelement vertex {count}\nproperty float x\nproperty float y\n"
                f"property float z\nelement face {count}\nproperty list uchar int vertex_indices\nend_header\n"
            )
            body = (body_v + body_f).encode() if fmt == "ascii" else vertices.astype("<f4").tobytes()
            path = case / "stapes.ply"
            path.write_bytes(header.encode() + body)
            what = f"PLY ({fmt}) claiming {count} vertices and faces"
        else:
            path = case / "stapes.off"
            path.write_text(f"OFF\n{count} {count} 0\n" + body_v + body_f)
            what = f"OFF claiming {count} vertices and faces"
        return ["massprops", str(path)], "refuse", what
    if kind == 7:  # VTK legacy and XML counts
        body_v = "".join(f"{x} {y} {z}\n" for x, y, z in vertices)
        body_f = "".join(f"3 {a} {b} {c}\n" for a, b, c in faces)
        if rng.random() < 0.5:
            points, polygons = (count, len(faces)) if rng.random() < 0.5 else (len(vertices), count)
            path = case / "stapes.vtk"
            path.write_text(
                f"# vtk DataFile Version 3.0\nfuzz\nASCII\nDATASET POLYDATA\nPOINTS {points} float\n"
                f"{body_v}POLYGONS {polygons} {4 * polygons}\n{body_f}"
            )
            what = f"VTK claiming {points} points and {polygons} polygons"
        else:
            path = case / "stapes.vtp"
            path.write_text(
                '<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian">\n'
                f'<PolyData><Piece NumberOfPoints="{count}" NumberOfPolys="{len(faces)}">\n'
                f'<Points><DataArray type="Float32" NumberOfComponents="3" format="ascii">{body_v}</DataArray>'
                '</Points>\n<Polys><DataArray type="Int64" Name="connectivity" format="ascii">'
                + " ".join(map(str, faces.ravel()))
                + '</DataArray>\n<DataArray type="Int64" Name="offsets" '
                'format="ascii">'
                + " ".join(str(3 * (k + 1)) for k in range(len(faces)))
                + "</DataArray></Polys>\n</Piece></PolyData></VTKFile>\n"
            )
            what = f"VTP claiming {count} points"
        return ["massprops", str(path)], "refuse", what
    if kind == 8:  # glTF accessor counts, or a buffer's byteLength (ignored: the data is what it is)
        path, data = _gltf_with_buffer(case, "buffer.bin")
        (case / "buffer.bin").write_bytes(data)
        document = json.loads(path.read_text())
        if rng.random() < 0.7:
            document["accessors"][int(rng.integers(2))]["count"] = count
            expect, what = "refuse", f"glTF accessor claiming {count} elements"
        else:
            document["buffers"][0]["byteLength"] = 2**40
            expect, what = "either", "glTF buffer claiming 2^40 bytes"
        path.write_text(json.dumps(document))
        return ["massprops", str(path)], expect, what
    if kind in (9, 10):  # uq's counts
        mi = _mi_path(case, base)
        option, value = [
            ("--sobol-base", 2**30),
            ("--sobol-base", 2**17),
            ("--samples", 10**9),
            ("--samples", 1_000_001),
        ][int(rng.integers(4))]
        return (
            [
                "uq",
                "--input",
                str(mi),
                "--vary",
                "lig_annulare.stiffness:lognormal:0.3",
                option,
                str(value),
                "-o",
                str(case / "out"),
                "--quiet",
            ],
            "refuse",
            f"uq {option} {value}",
        )
    if kind == 11:  # more target rows than the limit
        rows = ["quantity,frequency_hz,value,phase_deg,sd,unit,source"]
        rows += [
            f"umbo_velocity_per_pa,{100 + k * 0.5},2e-4,,5e-5,m/s/Pa,fuzz"
            for k in range(10_001 + int(rng.integers(50)))
        ]
        (case / "targets.csv").write_text("\n".join(rows) + "\n")
        return (
            [
                "fit",
                "--input",
                str(_mi_path(case, base)),
                "--targets",
                str(case / "targets.csv"),
                "--free",
                "lig_annulare.stiffness",
                "-o",
                str(case / "out"),
            ],
            "refuse",
            f"targets with {len(rows) - 1} rows",
        )
    if kind == 12:  # cohort workers
        workers = [1000, 33, 10**6][int(rng.integers(3))]
        return (
            ["cohort", str(GP), "--workers", str(workers), "--out-root", str(case / "outputs")],
            "refuse",
            f"cohort --workers {workers}",
        )
    if kind == 13:  # sample-ct grids
        source = mesh_specimen(case)
        voxel = [1e-4, 1e-3, 5e-3][int(rng.integers(3))]
        return (
            ["sample-ct", str(source), "-o", str(case / "out"), "--voxel-mm", repr(voxel), "--quiet"],
            "refuse",
            f"sample-ct --voxel-mm {voxel}",
        )
    # a binary STL whose count says 2^31 and whose size agrees with it is no claim: a truncated file of 2^31 - 1 faces
    data = bytearray(binary_stl(vertices, faces))
    data[80:84] = struct.pack("<I", 2**32 - 1)
    stapes.write_bytes(bytes(data) + bytes(50 * int(rng.integers(1, 1000))))
    return (
        ["ingest", str(stapes), "-o", str(case / "out"), "--quiet"],
        "refuse",
        "binary STL claiming 2^32 - 1 triangles, zero-padded",
    )


def run_memory_bomb(rng, case, base):
    argv, expect, what = memory_bomb_case(rng, case, base)
    child = Child(argv, case, "bomb", limit_as=MEMORY_LIMIT_AS)
    child.wait(MEMORY_BOMB_TIMEOUT_S)
    problems = judge_child(child)
    if child.timed_out:
        return problems, what
    lines = [l for l in child.stderr.splitlines() if l.startswith("error:")]
    if child.status == 0 and expect == "refuse":
        problems.append("garbage: accepted")
    if child.status == 2 and lines and any(p in lines[0].lower() for p in ALLOCATION_PHRASES):
        problems.append(
            f"memory: refused only when the allocation failed ({MEMORY_LIMIT_AS >> 30} GiB address space): "
            + lines[0][:160]
        )
    if child.max_rss_bytes > MEMORY_RSS_MAX:
        problems.append(f"memory: peak resident memory {child.max_rss_bytes / 2**30:.1f} GiB")
    if child.status == 2:
        left = [p.name for p in (case / "out", case / "outputs") if p.exists() and any(p.rglob("*.json"))]
        if left:
            problems.append(f"leftover: output left {left[0]}")
    return problems, what


def _complete(folder):
    """None when ``folder`` holds a complete stage result (its manifest lists every file with its sha256), else why."""
    manifest = folder / "manifest.json"
    if not manifest.is_file():
        return "no manifest.json"
    try:
        record = json.loads(manifest.read_text())
    except ValueError as error:
        return f"manifest.json does not parse ({error})"
    listed = {o["path"]: o["sha256"] for o in record.get("outputs", [])}
    present = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()} - {"manifest.json"}
    if present != set(listed):
        extra, missing = sorted(present - set(listed)), sorted(set(listed) - present)
        return f"files {extra[:2]} not in the manifest, {missing[:2]} missing"
    for name, digest in listed.items():
        if hashlib.sha256((folder / name).read_bytes()).hexdigest() != digest:
            return f"{name} is not the file the manifest lists"
        if name.endswith(".json"):
            try:
                json.loads((folder / name).read_text())
            except ValueError:
                return f"{name} does not parse"
    return None


def _debris(out):
    return sorted(p.name for p in out.parent.glob(f".{out.name}.*-*"))


#: Where kill_after_swap kills a run: the events of fuzz/child.py, or a seeded delay (None).
KILL_POINTS = (
    "swap-old.before",
    "swap-old.after",
    "swap-new.before",
    "swap-new.after",
    "rmtree-old.before",
    "rmtree-old.after",
    "manifest.before",
    "manifest.after",
    "replace.before:1",
    "replace.after:1",
    "replace.after:2",
    "replace.before:3",
    None,
    None,
    None,
    None,
    None,
    None,
)


def _stage_argv(rng, case):
    """A small stage run on a stapes sphere: ingest, decimate or repair with -o OUT (OUT: case/out)."""
    vertices, faces = icosphere(BONE_DIAMETERS_MM["stapes"] / 2, subdivisions=int(rng.integers(1, 3)))
    source = case / "stapes.stl"
    source.write_bytes(binary_stl(vertices, faces))
    stage = ["ingest", "decimate", "repair"][int(rng.integers(3))]
    extra = ["--target-faces", str(int(rng.integers(40, 300)))] if stage == "decimate" else []
    return [stage, str(source), "-o", str(case / "out"), "--quiet", *extra], stage


def run_kill_after_swap(rng, case, base):
    """SIGKILL a stage at a seeded point (at the swap, or after a seeded delay), then run it again to completion."""
    argv, stage = _stage_argv(rng, case)
    out = case / "out"
    point = KILL_POINTS[int(rng.integers(len(KILL_POINTS)))]
    # A previous result in OUT, as a re-run meets it (always where the kill point is its removal).
    previous = rng.random() < 0.6 or (point or "").startswith(("swap-old", "rmtree-old"))
    if previous:
        status, *_ = run_command(argv)
        assert status == 0, f"the previous run of {argv} failed"
    delay = float(rng.uniform(0.3, 2.0))  # the interpreter starts in about 0.8 s, the stage ends by about 1.8 s
    what = f"{stage}{' over a previous result' if previous else ''}, killed " + (
        f"at {point}" if point else f"after {delay:.2f} s"
    )
    first = Child(argv, case, "killed", at=point)
    if point is None:
        first.wait(delay)  # times out, i.e. killed, at the delay unless it finished before
        first.timed_out = False
    else:
        first.wait(STAGE_TIMEOUT_S)
    problems = []
    if first.status not in (0, -signal.SIGKILL):
        problems += judge_child(first, "the killed run")
    if out.exists():
        reason = _complete(out)
        if reason:
            problems.append(f"leftover: the kill left {out.name}/ incomplete: {reason}")
    second = Child(argv, case, "again")
    second.wait(STAGE_TIMEOUT_S)
    problems += judge_child(second, "the second run")
    if second.status == 2:
        lines = [l for l in second.stderr.splitlines() if l.startswith("error:")]
        problems.append("refused_valid: the second run: " + (lines[0][:160] if lines else ""))
    if second.status == 0:
        reason = _complete(out) if out.is_dir() else "missing"
        if reason:
            problems.append(f"leftover: {out.name}/ after the second run: {reason}")
    debris = _debris(out)
    if debris:
        problems.append(f"leftover: debris after the second run: {debris[0]}")
    return problems, what


#: Where the first of two concurrent runs waits (fuzz/child.py ``wait:``) while the second runs to its end, or a
#: plain stagger (None).
PAUSE_POINTS = (
    "swap-old.after",
    "swap-new.before",
    "swap-new.after",
    "manifest.before",
    "rmtree-old.before",
    None,
    None,
    None,
    None,
)


def run_concurrent(rng, case, base):
    """Two runs of one stage on one -o: the second after a seeded stagger, or while the first waits at a point of its
    swap (the interleaving then is the same on any machine)."""
    argv, stage = _stage_argv(rng, case)
    out = case / "out"
    point = PAUSE_POINTS[int(rng.integers(len(PAUSE_POINTS)))]
    previous = rng.random() < 0.5 or (point or "").startswith(("swap-old", "rmtree-old"))
    if previous:
        status, *_ = run_command(argv)
        assert status == 0, f"the previous run of {argv} failed"
    stagger = float(rng.uniform(0.0, 1.2))
    if point:
        resume = case.parent / "resume"
        first = Child(argv, case, "first", at=point, do=f"wait:{resume}")
        while (
            not Path(f"{resume}.reached").exists()
            and first.poll() is None
            and time.monotonic() - first.started < STAGE_TIMEOUT_S
        ):
            time.sleep(0.01)
        second = Child(argv, case, "second")
        second.wait(STAGE_TIMEOUT_S)
        resume.touch()
        what = f"{stage}{' over a previous result' if previous else ''}: a second run while the first waits at {point}"
    else:
        first = Child(argv, case, "first")
        time.sleep(stagger)
        second = Child(argv, case, "second")
        what = f"{stage}{' over a previous result' if previous else ''}: two runs, the second {stagger:.2f} s later"
    first.wait(STAGE_TIMEOUT_S)
    second.wait(STAGE_TIMEOUT_S)
    problems = judge_child(first, "the first run") + judge_child(second, "the second run")
    if first.status != 0 and second.status != 0 and not problems:
        lines = [l for c in (first, second) for l in c.stderr.splitlines() if l.startswith("error:")]
        problems.append("refused_valid: both runs refused: " + (lines[0][:160] if lines else ""))
    if out.exists() or 0 in (first.status, second.status):
        reason = _complete(out) if out.is_dir() else "missing"
        if reason:
            problems.append(f"leftover: {out.name}/ after both runs: {reason}")
    debris = _debris(out)
    if debris:
        problems.append(f"leftover: debris after both runs exited: {debris[0]}")
    return problems, what


SUBPROCESS_FAMILIES = {
    "memory_bomb": run_memory_bomb,
    "kill_after_swap": run_kill_after_swap,
    "concurrent": run_concurrent,
}


# --- running and judging -------------------------------------------------------------------


class Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise Timeout()


def _snapshot(folder):
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def run_command(argv):
    """main(argv) in-process: (status, stdout, stderr, warnings, traceback text or None)."""
    out, err = io.StringIO(), io.StringIO()
    caught = None
    with (
        warnings.catch_warnings(record=True) as recorded,
        contextlib.redirect_stdout(out),
        contextlib.redirect_stderr(err),
    ):
        warnings.simplefilter("always")
        try:
            status = main(argv)
        except SystemExit as exit_:
            status = exit_.code if isinstance(exit_.code, int) else 2
        except Timeout:
            raise
        except BaseException:  # noqa: BLE001 - every escape is a finding
            status, caught = None, traceback.format_exc()
    return status, out.getvalue(), err.getvalue(), [str(w.message) for w in recorded], caught


def run_case(family, index, base_input, keep=False):
    """One case: (problems list, description)."""
    rng = np.random.default_rng([FAMILIES.index(family), index])
    folder = Path(tempfile.mkdtemp(prefix=f"fuzz-{family}-{index}-"))
    try:
        (folder / "case").mkdir()
        case = folder / "case"
        if family == "stl":
            command, expect, what, outputs = mutate_stl(rng, case)
            commands = [command]
        elif family == "model_input":
            command, expect, what, outputs = mutate_model_input(rng, case, base_input)
            commands = [command]
        elif family == "specimen_toml":
            made = mutate_specimen_toml(rng, case)
            if made is None:
                return [], "skipped"
            commands, expect, what, outputs = made
        elif family == "markups":
            commands, expect, what, outputs = mutate_markups(rng, case)
        elif family == "mesh":
            commands, expect, what, outputs = mutate_mesh(rng, case)
        elif family == "hostile_toml":
            commands, expect, what, outputs = hostile_toml_case(rng, case)
        elif family == "foreign_out":
            commands, expect, what, outputs = foreign_out_case(rng, case)
        elif family == "options":
            commands, expect, what, outputs = options_case(rng, case)
        elif family in SUBPROCESS_FAMILIES:
            return SUBPROCESS_FAMILIES[family](rng, case, base_input)
        elif family == "numbers":
            commands, expect, what, outputs, check = numbers_case(rng, case, base_input)
        elif family == "fifo":
            commands, expect, what, outputs, check = fifo_case(rng, case, base_input)
        elif family == "cavities":
            commands, expect, what, outputs, check = cavities_case(rng, case)
        else:
            raise ValueError(f"unknown family {family!r}")
        if family not in ("numbers", "fifo", "cavities"):
            check = None
        before = _snapshot(case)
        problems = []
        signal.signal(signal.SIGALRM, _alarm)
        signal.alarm(CASE_TIMEOUT_S)
        # A command that blocks on a FIFO is a hang after FIFO_TIMEOUT_S, whatever blocks (Python or a C library).
        watchdog = (
            FifoWatchdog(case)
            if family == "fifo" or any(p.is_fifo() for p in case.rglob("*"))
            else contextlib.nullcontext()
        )
        try:
            with watchdog:
                for argv in commands:
                    if callable(argv):  # a step between two commands (a file replaced)
                        argv()
                        continue
                    status, out, err, recorded, caught = run_command(argv)
                    if status != 0:
                        break
        except Timeout:
            return ["hang"], what
        finally:
            signal.alarm(0)
        if getattr(watchdog, "fired", False):
            problems.append(f"hang: blocked on a FIFO for more than {watchdog.timeout} s")
        if caught:
            problems.append("traceback: " + caught.strip().splitlines()[-1])
        if recorded:
            problems.append("warning: " + recorded[0])
        lines = [l for l in err.splitlines() if l.strip()]
        stray = [l for l in lines if not l.startswith(("error:", "warning:"))]
        if stray and not caught:
            problems.append("message: stray stderr " + stray[0][:80])
        if expect == "warn" and status == 0 and not any(l.startswith("warning:") for l in lines):
            problems.append("garbage: accepted without a warning")
        if status == 2:
            if sum(l.startswith("error:") for l in lines) != 1:
                problems.append("message: not one error line")
            if expect == "accept":
                problems.append("refused_valid: " + (lines[-1] if lines else ""))
            after = _snapshot(case)
            changed = [k for k in before if before[k] != after.get(k)]
            left = [str(o.relative_to(case)) for o in outputs if o.exists() and len(commands) == 1]
            if changed:
                problems.append(f"leftover: input changed {changed[0]}")
            if left:
                problems.append(f"leftover: output left {left[0]}")
        elif status == 0:
            if expect == "refuse":
                problems.append("garbage: accepted")
            after = _snapshot(case)
            for p in (case / k for k in after if k.endswith(".json") and before.get(k) != after[k]):
                try:
                    json.loads(p.read_text(), parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))
                except (ValueError, UnicodeDecodeError) as error:
                    problems.append(f"json: {p.name} {error}")
                    break
        elif status is not None and status != 0 and not (status == 1 and commands[-1][0] == "check"):
            problems.append(f"traceback: exit status {status}")
        if check is not None and not caught:
            problems += check(status, out, err, case)
        outside = [p for p in folder.rglob("*") if not p.is_relative_to(case)]
        escaped = [p for p in outside if p.name == "escaped.stl"] + [p for p in folder.parent.glob("escaped*")]
        escaped += [p for p in folder.rglob("PWNED*")] + [p for p in Path.cwd().glob("PWNED*")]
        if escaped:
            problems.append(f"leftover: wrote outside {escaped[0]}")
        return problems, what
    finally:
        if not keep:
            shutil.rmtree(folder, ignore_errors=True)
        else:
            print(f"kept {folder}")


#: The finding classes, in the order the table prints them.
KINDS = ("traceback", "garbage", "refused_valid", "leftover", "message", "warning", "json", "hang", "memory", "wrong")
#: A family's share of the cases of a campaign over several families, relative to 1 (the default): a case of
#: the subprocess families costs what 10 to 25 in-process cases do (one to three interpreters of 1 s each).
WEIGHTS = {"memory_bomb": 0.25, "kill_after_swap": 0.12, "concurrent": 0.12}


def schedule(cases, families=FAMILIES, start=0):
    """The (family, index) of a campaign of ``cases`` cases: one family takes them all; several share them by
    :data:`WEIGHTS` (largest remainders), each family's indices from ``start`` on, interleaved evenly."""
    weights = [WEIGHTS.get(f, 1.0) if len(families) > 1 else 1.0 for f in families]
    exact = [cases * w / sum(weights) for w in weights]
    counts = [int(x) for x in exact]
    for k in sorted(range(len(families)), key=lambda k: (counts[k] - exact[k], k))[: cases - sum(counts)]:
        counts[k] += 1
    order = sorted(((i + 0.5) / counts[k], k, i) for k in range(len(families)) for i in range(counts[k]))
    return [(families[k], start + i) for _, k, i in order]


#: Seconds each family took in the last :func:`campaign`.
SECONDS = {}


def campaign(cases, families=FAMILIES, start=0, verbose=False):
    """Run ``cases`` cases over ``families`` (:func:`schedule`); returns {problem class: [(family, index, what,
    problem)]} and the cases per family."""
    base = gp_model_input()
    findings = {}
    counts = {family: 0 for family in families}
    SECONDS.clear()
    for family, index in schedule(cases, families, start):
        started = time.monotonic()
        problems, what = run_case(family, index, base)
        SECONDS[family] = SECONDS.get(family, 0.0) + time.monotonic() - started
        counts[family] += 1
        for problem in problems:
            findings.setdefault(problem.split(":")[0], []).append((family, index, what, problem))
            if verbose:
                print(f"{family} {index}: {what}: {problem}", flush=True)
    return findings, counts


def main_cli(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=2000)
    parser.add_argument("--family", choices=FAMILIES)
    parser.add_argument("--index", type=int, help="run one case (with --family)")
    parser.add_argument("--start", type=int, default=0, help="the first index of each family (default 0)")
    parser.add_argument("--keep", action="store_true", help="keep the case's folder")
    parser.add_argument("-v", "--verbose", action="store_true")
    args = parser.parse_args(argv)
    os.environ.setdefault("MPLBACKEND", "Agg")
    if args.index is not None:
        problems, what = run_case(args.family, args.index, gp_model_input(), keep=args.keep)
        print(what, problems)
        return 1 if problems else 0
    families = (args.family,) if args.family else FAMILIES
    started = time.monotonic()
    findings, counts = campaign(args.cases, families, start=args.start, verbose=args.verbose)
    print(
        f"cases: {sum(counts.values())} in {time.monotonic() - started:.0f} s ("
        + ", ".join(f"{f} {n} in {SECONDS.get(f, 0):.0f} s" for f, n in counts.items())
        + ")"
    )
    kinds = KINDS
    print("findings per family and class:")
    print(f"    {'family':<14}" + "".join(f"{k:>14}" for k in kinds))
    for family in families:
        print(f"    {family:<14}" + "".join(f"{sum(f == family for f, *_ in findings.get(k, [])):>14}" for k in kinds))
    for kind in kinds:
        found = findings.get(kind, [])
        print(f"{kind}: {len(found)}")
        for family, index, what, problem in found[:5]:
            print(f"    {family} {index}: {what}: {problem}")
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main_cli())
