"""Outputs never destroy inputs or a user's folder, and user files are read safely.

A stage replaces its output folder as a whole; these are the cases where
that would destroy data (the fuzz campaign found them) and must be refused
in one line with nothing changed.
"""

import json
import os

import pytest

from conftest import GP_SEED as GP, SAMPLE, one_line_error

STAPES = SAMPLE / "stapes.stl"


@pytest.fixture
def stapes(tmp_path):
    path = tmp_path / "g.stl"
    path.write_bytes(STAPES.read_bytes())
    return path


def test_output_folder_that_is_the_input_is_refused(cli, stapes, tmp_path):
    before = stapes.read_bytes()
    one_line_error(cli("ingest", stapes, "-o", stapes), "writes a folder")
    assert stapes.read_bytes() == before
    # An existing file of any name is refused too, and left as it was.
    other = tmp_path / "notes"
    other.write_text("x")
    one_line_error(cli("ingest", stapes, "-o", other), "writes a folder")
    assert other.read_text() == "x"


def test_a_users_folder_is_never_replaced(cli, stapes, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    one_line_error(cli("ingest", stapes, "-o", mine), "not an output folder of the pipeline")
    assert (mine / "thesis.tex").read_text() == "years of work"
    # A folder the pipeline wrote (it has a manifest) is replaced.
    assert cli("ingest", stapes, "-o", tmp_path / "out", "--quiet").status == 0
    assert cli("ingest", stapes, "-o", tmp_path / "out", "--quiet").status == 0


def test_a_folder_with_any_file_named_manifest_json_is_not_the_pipelines(cli, stapes, tmp_path):
    # Issue 21's reproduction: a browser extension's folder with its own manifest.json was replaced whole.
    ext = tmp_path / "ext"
    (ext / "src").mkdir(parents=True)
    (ext / "manifest.json").write_text('{"manifest_version": 3}')
    (ext / "src" / "bg.js").write_text("x")
    one_line_error(
        cli("ingest", stapes, "-o", ext),
        "not an output folder of the pipeline",
        "manifest.json is not one the pipeline writes",
    )
    assert (ext / "src" / "bg.js").read_text() == "x"
    # The pipeline's own folder with one file of the user's put into it: not replaced either.
    out = tmp_path / "out"
    assert cli("ingest", stapes, "-o", out, "--quiet").status == 0
    (out / "notes.txt").write_text("mine")
    one_line_error(cli("ingest", stapes, "-o", out), "did not write", "notes.txt")
    assert (out / "notes.txt").read_text() == "mine"
    (out / "notes.txt").unlink()
    assert cli("ingest", stapes, "-o", out, "--quiet").status == 0
    # A manifest that parses and has the pipeline's keys but lists less than the folder holds: refused.
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["outputs"] = manifest["outputs"][1:]
    (out / "manifest.json").write_text(json.dumps(manifest))
    one_line_error(cli("ingest", stapes, "-o", out), "did not write")


def test_a_killed_runs_debris_is_cleaned_by_the_next_run(cli, stapes, tmp_path):
    from pipeline.core import files

    out = tmp_path / "out"
    assert cli("ingest", stapes, "-o", out, "--quiet").status == 0
    dead = 2**22 + 12345  # above the default pid_max: no process has it
    alive = os.getpid()
    for name in (f".out.tmp-{dead}", f".out.old-{dead}", f".out.tmp-{alive}x", f".out.tmp-{os.getppid()}"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "half.stl").write_text("x")
    assert cli("ingest", stapes, "-o", out, "--quiet").status == 0
    left = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".out."))
    # The dead run's two folders are gone; a live process's (the parent's) and a non-pid name are kept.
    assert left == sorted([f".out.tmp-{alive}x", f".out.tmp-{os.getppid()}"])
    assert files.clean_debris(out) == []


def test_a_folder_holding_the_input_or_the_working_folder_is_refused(cli, stapes, tmp_path, monkeypatch):
    one_line_error(cli("ingest", stapes, "-o", tmp_path), "holds the input")
    assert stapes.is_file()
    monkeypatch.chdir(tmp_path)
    one_line_error(cli("ingest", stapes, "-o", "."), "working folder")


def test_an_output_below_a_file_is_refused(cli, stapes, tmp_path):
    (tmp_path / "afile").write_text("x")
    one_line_error(cli("ingest", stapes, "-o", tmp_path / "afile" / "sub"), "a part of its path is a file")


def test_single_file_output_onto_its_input_is_refused(cli, stapes, tmp_path):
    before = stapes.read_bytes()
    one_line_error(cli("massprops", stapes, "-o", stapes), "also an input")
    assert stapes.read_bytes() == before
    (tmp_path / "d").mkdir()
    one_line_error(cli("massprops", stapes, "-o", tmp_path / "d"), "is a folder")


def test_a_fifo_is_refused_without_blocking(cli, tmp_path):
    fifo = tmp_path / "pipe.stl"
    os.mkfifo(fifo)
    one_line_error(cli("massprops", fifo), "not a regular file")


def test_json_input_must_be_strict_json_of_the_right_kind(cli, tmp_path):
    path = tmp_path / "model_input.json"
    for text, word in (
        ('{"bodies": NaN}', "not valid JSON"),
        ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
        ("[1, 2]", "an object at the top level"),
    ):
        path.write_text(text)
        one_line_error(cli("model", "--input", path, "-o", tmp_path / "m.json"), word)
        assert not (tmp_path / "m.json").exists()


def test_a_number_beyond_any_ossicle_model_is_refused(cli, tmp_path):
    from pipeline.stages import model
    from pipeline.core.specimen import load_specimen

    document, _ = model.specimen_model_input(load_specimen(GP), tmp_path / "o")
    document["excitation"]["direction"] = [0.0, 1e300, 0.0]  # normalizing it would overflow to h = 0
    path = tmp_path / "model_input.json"
    path.write_text(json.dumps(document))
    one_line_error(cli("model", "--input", path, "-o", tmp_path / "m.json"), "excitation direction", "beyond")
    document["excitation"]["direction"] = [0.0, 1.0, 0.0]
    document["bodies"]["stapes"]["center_of_mass"][2] = True  # numpy would take True for 1
    path.write_text(json.dumps(document))
    one_line_error(cli("model", "--input", path, "-o", tmp_path / "m.json"), "center_of_mass", "must be numbers")


def test_a_failed_specimen_stage_leaves_the_previous_result(cli, tmp_path):
    import shutil

    root = tmp_path / "raw_ct" / "x"
    root.mkdir(parents=True)
    shutil.copy(STAPES, root / "stapes.stl")
    shutil.copy(SAMPLE / "malleus.stl", root / "malleus.stl")
    shutil.copy(SAMPLE / "incus.stl", root / "incus.stl")
    (root / "specimen.toml").write_text('species = "human"\n')
    out = tmp_path / "outputs"
    assert cli("ingest", "--specimen", root, "--out-root", out, "--quiet").status == 0
    before = {p.name: p.read_bytes() for p in (out / "x" / "01_ingest").iterdir()}
    (root / "specimen.toml").write_text('species = "human"\nmesh_units = "cm"\n')
    one_line_error(cli("ingest", "--specimen", root, "--out-root", out, "--quiet"), "probably mm")
    assert {p.name: p.read_bytes() for p in (out / "x" / "01_ingest").iterdir()} == before
    assert sorted(p.name for p in (out / "x").iterdir()) == ["01_ingest"]


def test_a_stage_whose_inputs_changed_is_not_read_as_if_current(cli, tmp_path):
    # Issue 21: `model --specimen` reused a stale 05_inertia after `inertia` had refused new landmarks. A later
    # stage now checks the sha256 its predecessor's manifest recorded: here check after model, with gp-seed's
    # landmarks moved in between.
    import shutil

    specimen = tmp_path / "gp-seed"
    shutil.copytree(GP, specimen)
    out = tmp_path / "out"
    assert cli("model", "--specimen", specimen, "--out-root", out, "--quiet").status == 0
    landmarks = specimen / "landmarks.mrk.json"
    landmarks.write_text(landmarks.read_text().replace('"locked": true', '"locked": false'))
    one_line_error(
        cli("check", "--specimen", specimen, "--out-root", out),
        "is stale",
        "landmarks.mrk.json",
        "python -m pipeline model",
    )
    assert not (out / "gp-seed" / "07_check").exists()


def test_a_gltf_whose_buffer_is_a_fifo_is_refused_without_blocking(cli, tmp_path):
    # Issue 21: trimesh's resolver opened the buffer whatever it was, and a FIFO blocked for ever.
    os.mkfifo(tmp_path / "buf.bin")
    document = {
        "asset": {"version": "2.0"},
        "buffers": [{"uri": "buf.bin", "byteLength": 36}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "max": [1, 1, 0], "min": [0, 0, 0]}
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
        "scene": 0,
    }
    (tmp_path / "stapes.gltf").write_text(json.dumps(document))
    one_line_error(cli("massprops", tmp_path / "stapes.gltf"), "buf.bin", "not a regular file")


@pytest.mark.parametrize(
    "matrix, refused",
    [
        (None, False),
        ([2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1], False),  # column-major, a scale of 2
        ([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0], True),  # bottom row 0 0 0 0 (issue 21)
        ([1, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1], True),  # a projective row
        ([0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1], True),  # singular
    ],
)
def test_a_gltf_node_transform_must_be_affine_and_invertible(cli, tmp_path, matrix, refused):
    import base64
    import struct

    points, faces = [0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1], [0, 2, 1, 0, 1, 3, 1, 2, 3, 0, 3, 2]
    data = struct.pack("12f", *points) + struct.pack("12H", *faces)
    node = {"mesh": 0} if matrix is None else {"mesh": 0, "matrix": matrix}
    document = {
        "asset": {"version": "2.0"},
        "buffers": [
            {"uri": "data:application/octet-stream;base64," + base64.b64encode(data).decode(), "byteLength": len(data)}
        ],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 24},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "max": [1, 1, 1], "min": [0, 0, 0]},
            {"bufferView": 1, "componentType": 5123, "count": 12, "type": "SCALAR"},
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "nodes": [node],
        "scenes": [{"nodes": [0]}],
        "scene": 0,
    }
    (tmp_path / "stapes.gltf").write_text(json.dumps(document))
    result = cli("massprops", tmp_path / "stapes.gltf", "--no-size-check", "--json")
    if refused:
        one_line_error(result, "affine")
    else:
        # The tetrahedron's volume 1/6, times 8 under the scale of 2: the transform is applied, not only checked.
        scale = 1 if matrix is None else 2
        assert result.status == 0
        assert json.loads(result.out)["volume_mm3"] == pytest.approx(scale**3 / 6, rel=1e-12)


def test_an_obj_face_index_0_is_refused_with_its_line(cli, tmp_path):
    # OBJ counts vertices from 1; index 0 was read as the last vertex (issue 21).
    body = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf {} 3 2\nf 1 2 4\nf 2 3 4\nf 1 4 3\n"
    (tmp_path / "bad.obj").write_text(body.format("0/1"))
    one_line_error(cli("massprops", tmp_path / "bad.obj", "--no-size-check"), "line 5: face index 0")
    (tmp_path / "good.obj").write_text(body.format("1"))
    result = cli("massprops", tmp_path / "good.obj", "--no-size-check", "--json")
    assert result.status == 0 and json.loads(result.out)["volume_mm3"] == pytest.approx(1 / 6, rel=1e-12)
