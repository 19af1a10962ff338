"""Specimen folders: bones found case-insensitively, by the stages and by make alike."""

import subprocess
import sys

import pytest

from conftest import REPO, SAMPLE, one_line_error, run_module
from pipeline.core import specimen_files
from pipeline.core.errors import UserError
from pipeline.core.specimen import load_specimen


def folder_with(tmp_path, names, toml='species = "human"\n'):
    folder = tmp_path / "raw_ct" / "mine"
    folder.mkdir(parents=True)
    for name in names:
        (folder / name).write_bytes((SAMPLE / "stapes.stl").read_bytes())
    (folder / "specimen.toml").write_text(toml)
    return folder


def test_bones_are_found_whatever_their_case_and_format(tmp_path):
    folder = folder_with(tmp_path, ["Malleus.STL", "INCUS.glb", "stapes.Obj", "notes.txt", "Tympanic_Membrane.glb"])
    found = load_specimen(folder).bone_paths()
    assert {bone: path.name for bone, path in found.items()} == {"malleus": "Malleus.STL", "incus": "INCUS.glb",
                                                                 "stapes": "stapes.Obj"}


def test_two_files_for_one_bone_are_refused(tmp_path):
    folder = folder_with(tmp_path, ["malleus.stl", "Malleus.glb"])
    with pytest.raises(UserError, match="two files for the malleus"):
        load_specimen(folder).bone_paths()


def test_a_folder_without_bones_names_the_expected_files_and_the_option(tmp_path):
    folder = folder_with(tmp_path, ["hammer.stl"])
    result = run_module("ingest", "--specimen", folder, "--out-root", tmp_path / "out")
    one_line_error(result, "no bone meshes", "malleus", "[bones]", "Malleus.STL", "hammer.stl")


def test_make_sees_the_same_bones(tmp_path):
    folder = folder_with(tmp_path, ["Malleus.STL", "Incus.STL", "Stapes.STL"])
    (folder.parent / "seedlike").mkdir()
    (folder.parent / "seedlike" / "specimen.toml").write_text('species = "guinea-pig"\n[model]\nbodies = "table-4.3"\n')
    # A bare interpreter, no packages: the Makefile runs it before the venv exists.
    done = subprocess.run([sys.executable, "-S", "-m", "pipeline.core.specimen_files", str(folder.parent)],
                          capture_output=True, text=True, cwd=REPO, env={"PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stderr
    text = done.stdout
    assert "MESH_SPECIMENS := mine" in text and "SPECIMENS := mine seedlike" in text
    assert f"INPUTS_mine := {folder / 'Malleus.STL'}" in text.replace(str(REPO) + "/", "")  # order of BONE_NAMES


def test_the_generated_specimen_is_declared_in_its_toml():
    fragment = specimen_files.makefile_fragment(REPO / "raw_ct")
    assert "GENERATED += " in fragment and "sample-ct" in fragment
    describe = specimen_files.describe(REPO / "raw_ct" / "openear-alpha-ct")
    assert describe["kind"] == "mesh" and describe["generator"]["command"] == "sample-ct"
