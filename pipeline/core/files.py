"""Writing outputs so that an interrupted run never leaves a file that looks done.

Every file is written under a temporary name in the same directory and renamed
into place (:func:`os.replace` is atomic on one file system). A stage builds
its whole folder as a hidden temporary sibling and swaps it in at the end
(:func:`staged_directory`), with ``manifest.json`` (inputs with sha256,
parameters, package versions) written last. JSON is written with a fixed key
order and shortest-round-trip floats, so the same inputs give the same bytes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import contextlib
import contextvars
import functools
import hashlib
import inspect
import json
import os
import shutil
import sys
from importlib import metadata
from pathlib import Path
import stat
import zipfile

import numpy as np

from .. import __version__
from .errors import UserError

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Iterator
    from typing import Any

#: Packages whose versions go into every manifest: every runtime dependency that can change an output's
#: bytes (numbers, meshes, pictures, the cohort's scheduling), trimesh's readers (lxml for 3MF, networkx for
#: its graphs), VTK (it reads .vtk and .vtp models) and Pillow, which encodes the PNGs; mujoco 4 ships its engine as mujoco-core (None under 3.x).
#: tqdm (progress bars on stderr) and mujoco-studio (mujoco 4's viewer) are left out.
#: ``tests/test_lock.py`` holds this list to the package's imports and the declared dependencies.
RECORDED_PACKAGES = (
    "numpy",
    "scipy",
    "pandas",
    "trimesh",
    "lxml",
    "networkx",
    "manifold3d",
    "fast-simplification",
    "scikit-image",
    "matplotlib",
    "pillow",
    "pynrrd",
    "nibabel",
    "mujoco",
    "mujoco-core",
    "SALib",
    "dask",
    "distributed",
    "threadpoolctl",
    "vtk",
    "libigl",
    "edt",
)


def write_bytes_atomic(path: os.PathLike | str, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary name in the same folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def to_jsonable(value: Any) -> Any:
    """Numpy arrays and scalars to plain lists and numbers, recursively."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return value.as_posix()
    return value


def json_text(document: Any) -> str:
    """The canonical JSON text of ``document`` (indent 2, trailing newline)."""
    return json.dumps(to_jsonable(document), indent=2, allow_nan=False) + "\n"


def read_json(path: os.PathLike | str) -> Any:
    """A JSON file written by an earlier stage."""
    return json.loads(Path(path).read_text(encoding="utf-8"))


def read_input_bytes(path: os.PathLike | str, what: str = "file") -> bytes:
    """The bytes of a user's input file; missing, a folder or unreadable is a one-line :class:`UserError`.

    ``what`` names the kind of file expected ("an STL file").
    """
    try:
        mode = os.stat(path).st_mode
        if stat.S_ISDIR(mode):
            raise IsADirectoryError
        if not stat.S_ISREG(mode):
            # A FIFO would block forever, /dev/zero never end.
            raise UserError(path, f"is not a regular file (a pipe or a device), not {what}")
        with open(path, "rb") as handle:
            return handle.read()
    except ValueError:  # an embedded NUL in the name
        raise UserError(repr(str(path)), "a file name cannot hold a NUL character") from None
    except FileNotFoundError:
        raise UserError(path, "no such file") from None
    except IsADirectoryError:
        raise UserError(path, f"is a directory, not {what}") from None
    except OSError as error:
        raise UserError(path, f"cannot be read ({error.strerror})") from None


def _refuse_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def read_json_input(path: os.PathLike | str, expect: type | None = dict) -> Any:
    """A user's JSON file; missing, malformed or of the wrong kind is a one-line :class:`UserError`.

    ``NaN`` and ``Infinity`` (which Python's json module accepts) are refused:
    they are not JSON. ``expect`` is the type of the top level (an object by
    default; None for any).
    """
    data = read_input_bytes(path, "a JSON file")
    try:
        document = json.loads(data.decode("utf-8"), parse_constant=_refuse_constant)
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as error:
        raise UserError(path, f"not valid JSON ({error})") from None
    except RecursionError:
        raise UserError(path, "not valid JSON (nested too deeply)") from None
    if expect is not None and not isinstance(document, expect):
        kind = {dict: "an object", list: "a list"}.get(expect, expect.__name__)
        raise UserError(path, f"must hold {kind} at the top level, got {type(document).__name__}")
    return document


def write_json_atomic(path: os.PathLike | str, document: Any) -> None:
    write_bytes_atomic(path, json_text(document).encode("utf-8"))


def write_text_atomic(path: os.PathLike | str, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def sha256_file(path: os.PathLike | str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def display_path(path: os.PathLike | str) -> str:
    """``path`` relative to the working directory when it lies below it (for messages; files record :func:`recorded_path`)."""
    path = Path(path)
    try:
        return path.resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return path.as_posix()


#: The out-root of the specimen run in progress (resolved), or None (a stage on files, -o DIR).
_OUT_ROOT = contextvars.ContextVar("out_root", default=None)


@contextlib.contextmanager
def out_root_of_run(out_root: os.PathLike | str) -> Iterator[None]:
    """Inside: the paths files record (:func:`recorded_path`) are relative to ``out_root`` when below it."""
    token = _OUT_ROOT.set(Path(out_root).resolve())
    try:
        yield
    finally:
        _OUT_ROOT.reset(token)


def specimen_run(function: Callable) -> Callable:
    """Decorator of a stage's ``run_specimen(specimen, out_root, ...)``: it records paths under :func:`out_root_of_run`.

    So the stage writes the same bytes on any out-root, whoever calls it (the
    command line, the cohort, a test).
    """
    signature = inspect.signature(function)

    @functools.wraps(function)
    def run(*args, **kwargs):
        bound = signature.bind(*args, **kwargs)
        bound.apply_defaults()
        with out_root_of_run(bound.arguments["out_root"]):
            return function(*args, **kwargs)

    return run


def recorded_path(path: os.PathLike | str) -> str:
    """How a file the pipeline writes names ``path`` (docs/design.md, "Paths in the outputs").

    Below the out-root of the specimen run in progress: relative to the
    out-root (``gp-seed/uq/uq.json``), so the outputs are the same bytes on
    any out-root and stay valid when the out-root is moved. A file of the
    package itself (a species' targets): relative to the folder holding the
    package (``pipeline/core/species_data/targets/human.csv``), wherever it is
    installed. Anything else (a specimen's own files in ``raw_ct/``, a stage
    on files): as :func:`display_path` names it, relative to the working
    folder.
    """
    try:
        resolved, out_root = Path(path).resolve(), _OUT_ROOT.get()
    except (OSError, ValueError):  # a NUL in the name, a loop of links
        return display_path(path)
    if out_root is not None and resolved.is_relative_to(out_root):
        return resolved.relative_to(out_root).as_posix()
    if resolved.is_relative_to(PACKAGE):
        return resolved.relative_to(PACKAGE.parent).as_posix()
    return display_path(path)


#: The ``pipeline`` package's folder: its own files are recorded as ``pipeline/...``.
PACKAGE = Path(__file__).resolve().parents[1]


def resolve_recorded(recorded: os.PathLike | str, out_root: os.PathLike | str) -> Path:
    """The file a recorded path names (:func:`recorded_path`): below ``out_root`` if it is there, a file of the
    package, else from the working folder (or absolute)."""
    recorded = Path(recorded)
    if recorded.is_absolute():
        return recorded
    if (Path(out_root) / recorded).exists():
        return Path(out_root) / recorded
    if recorded.parts[0] == PACKAGE.name and (PACKAGE.parent / recorded).exists():
        return PACKAGE.parent / recorded
    return recorded


def package_versions() -> dict[str, str | None]:
    versions = {"python": sys.version.split()[0], "middle-ear-pipeline": __version__}
    for name in RECORDED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def manifest(stage: str, inputs: Iterable[os.PathLike | str], parameters: dict, outputs_dir: os.PathLike | str) -> dict:
    """The manifest of a stage folder.

    Parameters
    ----------
    stage : str
        For example ``"01_ingest"``.
    inputs : list of path
        Files read.
    parameters : dict
        Every setting that affects the outputs.
    outputs_dir : path
        The (temporary) folder whose files are listed with their sha256.
    """
    outputs_dir = Path(outputs_dir)
    outputs = sorted(p for p in outputs_dir.rglob("*") if p.is_file() and p.name != "manifest.json")
    return {
        "written_by": WRITTEN_BY,
        "stage": stage,
        "inputs": [{"path": recorded_path(p), "sha256": sha256_file(p)} for p in inputs],
        "parameters": parameters,
        "outputs": [{"path": p.relative_to(outputs_dir).as_posix(), "sha256": sha256_file(p)} for p in outputs],
        "versions": package_versions(),
    }


#: What a manifest names as its writer (``written_by``): a folder is the pipeline's only if its record says so.
WRITTEN_BY = "middle-ear-pipeline"
#: The keys of a stage manifest; one written before ``written_by`` existed has the other five.
MANIFEST_KEYS = ("stage", "inputs", "parameters", "outputs", "versions")


def ownership_reason(folder: os.PathLike | str) -> str | None:
    """None when ``folder`` is the pipeline's to replace, else why not (one phrase).

    The pipeline's: missing, empty, or holding a record the pipeline writes
    that lists every file in it: a stage's ``manifest.json`` (it parses,
    names the pipeline, lists every other file) or a generator's
    ``sample_ct.json`` (its bones' STL files and itself). Anything else, a
    file of the user's beside the pipeline's included, is not replaced.
    """
    folder = Path(folder)
    if not folder.is_dir() or not any(folder.iterdir()):
        return None
    present = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file() or p.is_symlink()}
    manifest_path, generator_path = folder / "manifest.json", folder / "sample_ct.json"
    if manifest_path.is_file():
        record = _json_or_none(manifest_path)
        if (
            not isinstance(record, dict)
            or record.get("written_by", WRITTEN_BY) != WRITTEN_BY
            or not all(key in record for key in MANIFEST_KEYS)
            or not isinstance(record["outputs"], list)
        ):
            return "its manifest.json is not one the pipeline writes"
        listed = {o.get("path") for o in record["outputs"] if isinstance(o, dict)} | {"manifest.json"}
    elif generator_path.is_file():
        record = _json_or_none(generator_path)
        if (
            not isinstance(record, dict)
            or not str(record.get("generator", "")).startswith("python -m pipeline ")
            or not isinstance(record.get("bones"), dict)
        ):
            return "its sample_ct.json is not one the pipeline writes"
        listed = {f"{bone}.stl" for bone in record["bones"]} | {"sample_ct.json"}
    else:
        return "it holds no manifest.json"
    foreign = sorted(present - listed)
    if foreign:
        return f"it holds {len(foreign)} file(s) the pipeline did not write, e.g. {foreign[0]}"
    return None


def _json_or_none(path: os.PathLike | str):
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None


def check_output_folder(final_dir: os.PathLike | str, inputs: Iterable[os.PathLike | str] = ()) -> None:
    """Refuse an output folder the pipeline must not create or replace.

    A stage replaces its output folder as a whole, so the folder must be new,
    empty, or one the pipeline wrote (:func:`ownership_reason`). An
    existing file, the working directory or one of its parents, and a folder
    that holds one of the stage's inputs are refused: replacing them would
    destroy the user's data.
    """
    final_dir = Path(final_dir)
    if "\0" in str(final_dir):
        raise UserError(repr(str(final_dir)), "a folder name cannot hold a NUL character")
    resolved = final_dir.resolve()
    if (
        resolved == Path.cwd().resolve()
        or resolved in Path.cwd().resolve().parents
        or not final_dir.name
        or final_dir.name in (".", "..")
    ):
        raise UserError(final_dir, "is the working folder or above it: give a new output folder")
    if final_dir.is_symlink():
        raise UserError(
            final_dir,
            "is a symbolic link: give the folder itself (a stage replaces its output folder "
            "whole, and would replace the link, not what it points to)",
        )
    if final_dir.exists() and not final_dir.is_dir():
        raise UserError(final_dir, "exists and is not a folder: give a new output folder (stages write folders)")
    for path in inputs:
        try:
            Path(path).resolve().relative_to(resolved)
        except ValueError:
            continue
        raise UserError(final_dir, f"holds the input {display_path(path)}: replacing the folder would delete it")
    reason = ownership_reason(final_dir)
    if reason is not None:
        raise UserError(
            final_dir,
            f"exists and is not an output folder of the pipeline ({reason}): "
            "it is not replaced; give a new output folder",
        )


#: How a single output file says the pipeline wrote it, by suffix: a JSON document's ``written_by``,
#: the XML's opening comment, the MAT-file's header text, the npz's zip comment, the first columns of
#: bodies.csv and elements.csv, the closing comment of bodies.md.
MARK_TEXT = f"written by {WRITTEN_BY}"
CSV_HEADS = ("body,mass_kg,", "name,body_a,body_b,marker,")


def written_by_pipeline(path: os.PathLike | str) -> bool:
    """Whether the file at ``path`` carries the mark of a single output the pipeline writes."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".json":
            document = _json_or_none(path)
            return isinstance(document, dict) and document.get("written_by") == WRITTEN_BY
        if suffix == ".npz":
            with zipfile.ZipFile(path) as archive:
                return archive.comment == MARK_TEXT.encode()
        with open(path, "rb") as handle:
            head = handle.read(4096)
            if suffix == ".md":
                handle.seek(max(0, path.stat().st_size - 200))
                return handle.read().rstrip().endswith(f"<!-- {MARK_TEXT} -->".encode())
    except (OSError, zipfile.BadZipFile, ValueError):
        return False
    if suffix == ".xml":
        return head.startswith(b"<!--") and b"written by python -m pipeline" in head
    if suffix == ".mat":
        return head.startswith(b"MATLAB 5.0 MAT-file, " + MARK_TEXT.encode())
    if suffix == ".csv":
        return head.decode("utf-8", "replace").startswith(CSV_HEADS)
    return False


def check_output_file(path: os.PathLike | str, inputs: Iterable[os.PathLike | str] = (), force: bool = False) -> None:
    """Refuse a single output file that is an input, an existing folder, or a file the pipeline did not write.

    A file the pipeline did not write (:func:`written_by_pipeline`) is replaced only with ``force``.
    """
    path = Path(path)
    if path.is_dir():
        raise UserError(path, "is a folder: this command writes one file (-o FILE)")
    for given in inputs:
        if given is not None and Path(given).resolve() == path.resolve():
            raise UserError(path, "is also an input: writing it would overwrite the input")
    if (path.is_symlink() or path.exists()) and not force:
        if path.is_symlink() or not path.is_file():
            raise UserError(path, "exists and is not a regular file: it is not replaced")
        if not written_by_pipeline(path):
            raise UserError(
                path, "exists and was not written by the pipeline: it is not replaced; add --force to replace it"
            )


@contextlib.contextmanager
def staged_directory(final_dir: os.PathLike | str) -> Iterator[Path]:
    """Build a folder under a temporary name and swap it into place on success.

    On an exception the temporary folder is removed and ``final_dir`` is left
    as it was, so nothing half-written remains.
    """
    final_dir = Path(final_dir)
    check_output_folder(final_dir)
    try:
        final_dir.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise UserError(final_dir, "cannot be created: a part of its path is a file") from None
    tmp = final_dir.with_name(f".{final_dir.name}.tmp-{os.getpid()}")
    old = final_dir.with_name(f".{final_dir.name}.old-{os.getpid()}")
    clean_debris(final_dir)
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        if final_dir.exists():
            os.replace(final_dir, old)
        os.replace(tmp, final_dir)
    except BaseException as error:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not final_dir.exists():
            os.replace(old, final_dir)  # the previous result back in place
        elif old.exists():
            # Another run of this stage swapped its own folder in between our two renames: its complete
            # result stands, and ours (and the old one we set aside) go, leaving no debris (issue 21).
            shutil.rmtree(old, ignore_errors=True)
            if isinstance(error, OSError):
                raise UserError(
                    final_dir,
                    "another run of this stage wrote it at the same moment: that run's "
                    "result is kept, this one's is dropped",
                ) from None
        raise
    shutil.rmtree(old, ignore_errors=True)


def _alive(pid: int):
    """Whether a process of this id runs (on this machine)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def clean_debris(final_dir: os.PathLike | str) -> list[Path]:
    """Remove what killed runs of this folder left: ``.NAME.tmp-PID`` and ``.NAME.old-PID`` of dead processes.

    A process of that id that still runs is another run of the same stage,
    whose folder is left alone (the names are unique per process).

    Returns
    -------
    list of pathlib.Path
        The folders removed.
    """
    final_dir = Path(final_dir)
    removed = []
    if not final_dir.parent.is_dir():
        return removed
    for kind in ("tmp", "old"):
        for path in final_dir.parent.glob(f".{final_dir.name}.{kind}-*"):
            pid = path.name.rpartition("-")[2]
            if pid.isdigit() and path.is_dir() and not path.is_symlink() and not _alive(int(pid)):
                shutil.rmtree(path, ignore_errors=True)
                removed.append(path)
    return removed


def write_stage(
    final_dir: os.PathLike | str,
    stage: str,
    inputs: Iterable[os.PathLike | str],
    parameters: dict,
    write_files: Callable[[Path], object],
) -> Path:
    """Run ``write_files(tmp_dir)``, add ``manifest.json``, swap the folder in.

    Returns
    -------
    pathlib.Path
        ``final_dir``.
    """
    check_output_folder(final_dir, inputs)
    with staged_directory(final_dir) as tmp:
        write_files(tmp)
        write_json_atomic(tmp / "manifest.json", manifest(stage, inputs, parameters, tmp))
    return Path(final_dir)


def require_stage(stage_dir: os.PathLike | str, command: str, specimen_root: os.PathLike | str) -> Path:
    """Raise unless the stage in ``stage_dir`` has finished (its ``manifest.json``, written last, exists).

    Raises
    ------
    UserError
        Naming the command that makes it: ``python -m pipeline <command> --specimen <specimen_root>``.
    """
    stage_dir = Path(stage_dir)
    if not (stage_dir / "manifest.json").is_file():
        raise UserError(stage_dir, f"missing: run `python -m pipeline {command} --specimen {specimen_root}` first")
    changed = stale_input(stage_dir / "manifest.json")
    if changed is not None:
        raise UserError(
            stage_dir,
            f"is stale: its input {changed} changed since it was written (a later run of "
            f"that stage may have refused it); run `python -m pipeline {command} --specimen "
            f"{specimen_root}` again",
        )
    return stage_dir


def stale_input(manifest_path: os.PathLike | str) -> str | None:
    """The first input of a stage whose file no longer has the sha256 its manifest recorded, or None.

    A recorded input names a file below the out-root relative to it, any
    other relative to the working folder (:func:`recorded_path`,
    :func:`resolve_recorded`). Inputs that are not there to hash (another
    working folder, a moved project) are not judged, nor ``specimen.toml``:
    each stage validates its own settings again, and make re-runs a stage
    whose settings file changed.
    """
    record = _json_or_none(manifest_path)
    out_root = Path(manifest_path).parent.parent.parent  # OUT_ROOT/<specimen>/<stage>/manifest.json
    for entry in record.get("inputs", []) if isinstance(record, dict) else []:
        if not isinstance(entry, dict) or not isinstance(entry.get("path"), str):
            continue
        path = resolve_recorded(entry["path"], out_root)
        if path.name == "specimen.toml" or not path.is_file():
            continue
        if sha256_file(path) != entry.get("sha256"):
            return entry["path"]
    return None


def stage_bones(
    stage_dir: os.PathLike | str, previous_command: str, specimen_root: os.PathLike | str
) -> dict[str, Path]:
    """Bone name -> STL path of a finished earlier stage, in the order it wrote them.

    A stage counts as finished when its ``manifest.json`` exists (written last).

    Raises
    ------
    UserError
        The earlier stage has not run.
    """
    stage_dir = require_stage(stage_dir, previous_command, specimen_root)
    report = json.loads((stage_dir / "report.json").read_text(encoding="utf-8"))
    return {bone: stage_dir / f"{bone}.stl" for bone in report["bones"]}
