"""Outputs never destroy inputs or a user's folder, and user files are read safely.

A stage replaces its output folder as a whole; these are the cases where
that would destroy data (the fuzz campaign found them) and must be refused
in one line with nothing changed.
"""

import json
import os

import numpy as np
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
    for text, word in (('{"bodies": NaN}', "not valid JSON"), ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
                       ("[1, 2]", "an object at the top level")):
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
