"""Which files a specimen folder holds: bone meshes, segmentation, landmarks, a generator.

Plain Python (the standard library only), so that ``make`` can ask it before
any package is installed: ``python3 -m pipeline.core.specimen_files raw_ct``
prints a makefile fragment (the Makefile includes it) that lists every
specimen, which of them have meshes (or a segmentation, or a generator), and
the files each stage of each specimen reads. The same functions find the
bones for the pipeline itself (:meth:`pipeline.core.specimen.Specimen.bone_paths`),
so make and the stages never disagree about a folder.

Bone files are found case-insensitively by name and suffix: ``Malleus.STL``,
``incus.glb`` and ``STAPES.vtk`` are the malleus, incus and stapes. A
``[bones]`` table in specimen.toml names them otherwise.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import ast
import re
import sys
import tomllib
from pathlib import Path
import os

from .errors import UserError

if TYPE_CHECKING:
    import os


def not_a_file_phrase(path: os.PathLike | str) -> str:
    """Why ``path`` is no file to read, as a phrase: "does not exist" or "is not a regular file (...)"."""
    return "is not a regular file (a folder, a pipe or a device)" if os.path.lexists(path) else "does not exist"


#: Standard bone names, in the order the pipeline treats them.
BONE_NAMES = ("malleus", "incus", "mic", "stapes")

#: Mesh file suffixes the pipeline reads (stage 01), lower case.
MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf", ".3mf", ".vtk", ".vtp")

#: Landmark files the pipeline looks for in a specimen folder ([model] landmarks = "auto").
LANDMARK_NAMES = ("landmarks.mrk.json", "landmarks.fcsv")


#: One component of a path make may see: letters, digits and ``. _ + -``, not starting with a dot. Nothing that
#: make or a shell reads as code or as a separator ($, `, ;, quotes, spaces, :, #, =, %, \, *, ?, [, newlines).
SAFE_COMPONENT = re.compile(r"[A-Za-z0-9_+-][A-Za-z0-9._+-]*")
#: The generator commands a specimen may name (``[generate] command``).
GENERATORS = ("sample-ct",)


def plain_name(value: object, what: str, toml_path: os.PathLike | str | None = None) -> str:
    """``value`` if it is one :data:`SAFE_COMPONENT` (a specimen folder's or a file's name), else a UserError."""
    if not isinstance(value, str) or not SAFE_COMPONENT.fullmatch(value):
        raise UserError(
            toml_path,
            f"{what} must be a plain name (letters, digits and . _ + -, not starting with a dot), got {_shown(value)}",
        )
    return value


def plain_relative_path(
    value: object, what: str, toml_path: os.PathLike | str | None = None, sibling: bool = False
) -> str:
    """``value`` as a plain relative path inside the specimen folder, or a UserError naming ``what``.

    Components separated by ``/``, each a :data:`SAFE_COMPONENT`: no ``..``,
    no absolute path, nothing make or a shell reads as code. With
    ``sibling``, one leading ``../`` is allowed: another specimen folder
    beside this one (``[generate] source = "../openear-alpha"``, ``[model] landmarks =
    "../openear-alpha/landmarks.mrk.json"``): still below the specimens' folder.
    """
    text = value if isinstance(value, str) else None
    if sibling and text is not None and text.startswith("../"):
        text = text[3:]
    parts = text.split("/") if text else []
    if not parts or not all(SAFE_COMPONENT.fullmatch(part) for part in parts):
        where = "inside the specimen folder" + (" (or ../NAME, a specimen folder beside it)" if sibling else "")
        raise UserError(
            toml_path,
            f"{what} must be a plain relative path {where}: letters, digits and . _ + - "
            f"separated by /, no .., got {_shown(value)}",
        )
    return value


def _shown(value: object):
    """A value for an error message, shortened (the message is one line)."""
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def validated_paths(settings: dict, toml_path: os.PathLike | str | None = None) -> None:
    """Every string of specimen.toml that names a file, a folder or a command, checked: the one rule for make
    and the stages (:func:`plain_relative_path`, :func:`plain_name`). Raises UserError on the first bad one."""
    if isinstance(settings.get("segmentation"), str) and settings["segmentation"]:
        plain_relative_path(settings["segmentation"], "segmentation", toml_path, sibling=True)
    if isinstance(settings.get("bones"), dict):
        for bone, name in settings["bones"].items():
            plain_relative_path(name, f"[bones] {bone}", toml_path)
    model = settings.get("model") if isinstance(settings.get("model"), dict) else {}
    if model.get("landmarks", "auto") not in ("auto", "rules"):
        plain_relative_path(model["landmarks"], "[model] landmarks", toml_path, sibling=True)
    fit = settings.get("fit") if isinstance(settings.get("fit"), dict) else {}
    if fit.get("targets", "") not in ("", "species"):
        plain_relative_path(fit["targets"], "[fit] targets", toml_path, sibling=True)
    generate = settings.get("generate")
    if generate:
        if not isinstance(generate, dict):
            raise UserError(toml_path, "[generate] must be a table")
        unknown = set(generate) - {"command", "source", "output"}
        if unknown:
            raise UserError(
                toml_path, f"[generate]: unknown key {sorted(unknown)[0]!r} (known: command, source, output)"
            )
        if generate.get("command") not in GENERATORS:
            raise UserError(
                toml_path,
                f"[generate] command must be one of {', '.join(GENERATORS)}, got {_shown(generate.get('command'))}",
            )
        plain_relative_path(generate.get("source"), "[generate] source", toml_path, sibling=True)
        plain_relative_path(generate.get("output", "generated"), "[generate] output", toml_path)


def mesh_suffix(path: os.PathLike | str) -> str | None:
    """The mesh suffix of a file name (lower case), or None."""
    suffix = Path(path).suffix.lower()
    return suffix if suffix in MESH_SUFFIXES else None


def bone_files(
    root: os.PathLike | str, named: dict[str, str] | None = None, toml_path: os.PathLike | str | None = None
) -> dict[str, Path]:
    """Bone name -> mesh file of a specimen folder.

    Parameters
    ----------
    root : path
        The specimen folder.
    named : dict, optional
        ``[bones]`` of specimen.toml (bone -> file name, relative to the folder).
    toml_path : path, optional
        Named in error messages.

    Raises
    ------
    UserError
        A named file that does not exist, or two files for one bone.
    """
    root = Path(root)
    if named:
        paths = {}
        for bone, name in named.items():
            if bone not in BONE_NAMES:
                raise UserError(toml_path, f"[bones]: unknown bone {bone!r} (known: {', '.join(BONE_NAMES)})")
            if not isinstance(name, str) or not name or "\0" in name:
                raise UserError(toml_path, f"[bones] {bone} must be a file name, got {name!r}")
            path = root / name
            if not path.is_file():
                raise UserError(toml_path, f"[bones] {bone}: file {name} {not_a_file_phrase(path)} in {root}")
            paths[bone] = path
        return paths
    found = {}
    for path in sorted(root.iterdir()) if root.is_dir() else []:
        if not path.is_file() or mesh_suffix(path) is None:
            continue
        bone = path.name[: -len(path.suffix)].lower()
        if bone in BONE_NAMES:
            if bone in found:
                raise UserError(
                    root,
                    f"two files for the {bone}: {found[bone].name} and {path.name} "
                    "(name one in [bones] of specimen.toml)",
                )
            found[bone] = path
    return {bone: found[bone] for bone in BONE_NAMES if bone in found}


def missing_bones_message(root: os.PathLike | str) -> str:
    """The one line for a folder without bone meshes: the expected names and the [bones] option."""
    root = Path(root)
    present = sorted(p.name for p in root.iterdir() if p.is_file()) if root.is_dir() else []
    suffixes = "/".join(s[1:] for s in MESH_SUFFIXES)
    return (
        f"no bone meshes: expected malleus, incus (or mic, where they are one bone) and stapes as "
        f"<bone>.{{{suffixes}}} in any case (e.g. Malleus.STL), or name the files in [bones] of specimen.toml, "
        f"or give a label map as segmentation = FILE; the folder holds: {', '.join(present) or 'nothing'}"
    )


def read_settings(toml_path: os.PathLike | str) -> dict:
    """The raw specimen.toml (no defaults, no checks: for make); {} when it does not parse."""
    try:
        return tomllib.loads(Path(toml_path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return {}


def describe(root: os.PathLike | str) -> dict:
    """What make needs to know of one specimen folder.

    Returns
    -------
    dict
        ``name``, ``kind`` ("mesh" or "model": without meshes the pipeline
        starts at stage 06), ``inputs`` (the files stage 01 reads),
        ``landmarks`` (a hand-placed landmarks file, or None), ``generator``
        (``command``, ``source``, ``output`` of a generated specimen, or None),
        ``fit_targets`` (the targets file of ``[fit]``, or None).
    """
    root = Path(root)
    plain_name(root.name, "a specimen folder's name", root)
    settings = read_settings(root / "specimen.toml")
    validated_paths(settings, root / "specimen.toml")
    generator = settings.get("generate")
    if generator:  # the source folder's file names reach the fragment too
        source = root / generator["source"]
        for path in sorted(source.iterdir()) if source.is_dir() else []:
            if mesh_suffix(path):
                plain_name(path.name, f"mesh file {path.name!r} of [generate] source", root / "specimen.toml")
    named = settings.get("bones") if isinstance(settings.get("bones"), dict) else None
    segmentation = settings.get("segmentation")
    inputs = []
    if isinstance(segmentation, str):
        inputs.append(root / segmentation)
    elif generator is None:
        try:
            inputs = list(bone_files(root, named).values())
        except UserError:
            inputs = []  # the stage itself says what is wrong
    model = settings.get("model") if isinstance(settings.get("model"), dict) else {}
    kind = "mesh" if inputs or generator or named else "model"
    landmarks = model.get("landmarks", "auto")
    if landmarks == "auto":
        landmark_file = next((root / n for n in LANDMARK_NAMES if (root / n).is_file()), None)
    elif landmarks == "rules":
        landmark_file = None
    else:
        landmark_file = root / landmarks
    fit = settings.get("fit") if isinstance(settings.get("fit"), dict) else {}
    targets = fit.get("targets")
    if isinstance(targets, str) and targets == "species":
        species = settings.get("species", "human")
        fit_file = Path(__file__).with_name("species_data") / "targets" / f"{species}.csv"
        fit_file = fit_file.relative_to(Path.cwd()) if fit_file.is_relative_to(Path.cwd()) else fit_file
    elif isinstance(targets, str) and targets:
        fit_file = root / targets
    else:
        fit_file = None
    if fit_file is not None and not fit_file.is_file():
        fit_file = None  # the stage says what is wrong
    return {
        "name": root.name,
        "kind": kind,
        "inputs": inputs,
        "landmarks": landmark_file,
        "generator": generator,
        "fit_targets": fit_file,
    }


#: The package's folder (pipeline/).
PACKAGE = Path(__file__).resolve().parents[1]
#: Data folders read by a module, as globs below the package.
MODULE_DATA = {
    "pipeline.core.seed": ("core/seed_tables/*",),
    "pipeline.core.species": ("core/species_data/*.toml", "core/species_data/targets/*.csv"),
}
#: The commands make runs, by the module that does each (pipeline/stages/).
STAGE_COMMANDS = ("sample_ct", "ingest", "decimate", "repair", "layers", "inertia", "model", "uq", "check", "export")


def _module_file(dotted: str):
    """The file of a module of the package (``pipeline.mesh.stl`` -> pipeline/mesh/stl.py), or None."""
    parts = dotted.split(".")
    if parts[0] != "pipeline":
        return None
    path = PACKAGE.joinpath(*parts[1:])
    for candidate in (path.with_suffix(".py"), path / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def imported_modules(dotted: str, lazy: bool = True) -> set[str]:
    """The package's modules that module ``dotted`` imports (with ``lazy``, also inside functions).

    Parameters
    ----------
    dotted : str
        A module of the package, e.g. ``pipeline.stages.inertia``.
    lazy : bool
        Count the imports inside functions too (a heavy library, and the
        command line's per-command modules, are imported where they are used:
        docs/design.md, "Import costs").
    """
    path = _module_file(dotted)
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = dotted.split(".") if path.name == "__init__.py" else dotted.split(".")[:-1]
    nodes = ast.walk(tree) if lazy else tree.body
    found = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return {name for name in found if _module_file(name) is not None}


#: Modules whose function-level imports are the other commands (only their own top-level imports count).
_DISPATCHERS = ("pipeline.cli", "pipeline.__main__", "pipeline.cohort")


def code_files(command: str) -> list[str]:
    """Every file of the package that ``python -m pipeline COMMAND`` can read, sorted, relative to the project.

    The command line's own imports, then the stage module (and the module of
    its arguments, ``<stage>_arguments.py``, where it has one of its own) and everything it
    imports, transitively (inside functions too), each package's
    ``__init__.py``, and the data folders of :data:`MODULE_DATA`. Make lists
    them as the stage's prerequisites, so an edit of any code or table a
    stage reads re-runs it, and of nothing else.
    """
    seen = set()
    todo = [(f"pipeline.stages.{command}", True), ("pipeline.cli", False), ("pipeline.__main__", False)]
    if _module_file(f"pipeline.stages.{command}_arguments") is not None:  # its arguments, beside a full stage module
        todo.append((f"pipeline.stages.{command}_arguments", True))
    while todo:
        dotted, lazy = todo.pop()
        if (dotted, lazy) in seen:
            continue
        seen.add((dotted, lazy))
        parents = dotted.split(".")
        todo.extend((".".join(parents[:k]), False) for k in range(1, len(parents)))
        todo.extend((name, name not in _DISPATCHERS) for name in imported_modules(dotted, lazy))
    paths = {_module_file(dotted) for dotted, _ in seen}
    for dotted, globs in MODULE_DATA.items():
        if any(name == dotted for name, _ in seen):
            paths.update(p for pattern in globs for p in PACKAGE.glob(pattern) if p.is_file())
    return sorted(_relative(p) for p in paths)


def _relative(full: Path):
    """A project file as make sees it: relative to the working folder when the project is in it."""
    try:
        return full.relative_to(Path.cwd()).as_posix()
    except ValueError:
        return full.as_posix()


def makefile_fragment(raw_dir: os.PathLike | str = "raw_ct") -> str:
    """The makefile fragment for every specimen folder under ``raw_dir`` (see the module docstring)."""
    # describe() refuses a folder name or a specimen.toml string that is no plain path (UserError): then no
    # fragment is written at all, and make stops with the one line (nothing of it is ever make code).
    specimens = [describe(toml.parent) for toml in sorted(Path(raw_dir).glob("*/specimen.toml"))]
    lines = [
        "# Written by `python3 -m pipeline.core.specimen_files`; do not edit.",
        "SPECIMENS := " + " ".join(s["name"] for s in specimens),
        "MESH_SPECIMENS := " + " ".join(s["name"] for s in specimens if s["kind"] == "mesh"),
    ]
    lines += [f"CODE_{command} := {' '.join(code_files(command))}" for command in STAGE_COMMANDS]
    for s in specimens:
        name = s["name"]
        inputs = [p.as_posix() for p in s["inputs"]]
        generator = s["generator"]
        if generator:
            root = Path(raw_dir) / name
            # A generator command writes <command>.json into its output folder last (sample-ct: sample_ct.json).
            marker = (
                root / generator.get("output", "generated") / f"{generator['command'].replace('-', '_')}.json"
            ).as_posix()
            source = (root / generator.get("source", "")).resolve()
            try:
                source = source.relative_to(Path.cwd())
            except ValueError:
                pass
            source_files = sorted(p.as_posix() for p in Path(source).glob("*") if mesh_suffix(p))
            lines.append(f"GENERATED += {marker}")
            lines.append(
                f"{marker}: {' '.join(source_files)} $(STAMP) $(CODE_{generator['command'].replace('-', '_')})"
            )
            lines.append(
                f"\t$(Q)$(PIPELINE) {generator['command']} {Path(source).as_posix()} "
                f"-o {(root / generator.get('output', 'generated')).as_posix()}"
            )
            inputs = [marker]
        lines.append(f"INPUTS_{name} := {' '.join(inputs)}")
        lines.append(f"LANDMARKS_{name} := {s['landmarks'].as_posix() if s['landmarks'] else ''}")
        lines.append(f"FIT_{name} := {s['fit_targets'].as_posix() if s['fit_targets'] else ''}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Print the fragment; a refused specimen: its one line on stderr, exit status 2, nothing on stdout."""
    argv = sys.argv[1:] if argv is None else argv
    try:
        text = makefile_fragment(argv[0] if argv else "raw_ct")
    except UserError as error:
        sys.stderr.write(f"error: {error}\n")
        return 2
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
