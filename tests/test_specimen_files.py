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
    assert {bone: path.name for bone, path in found.items()} == {
        "malleus": "Malleus.STL",
        "incus": "INCUS.glb",
        "stapes": "stapes.Obj",
    }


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
    done = subprocess.run(
        [sys.executable, "-S", "-m", "pipeline.core.specimen_files", str(folder.parent)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={"PYTHONPATH": str(REPO)},
    )
    assert done.returncode == 0, done.stderr
    text = done.stdout
    assert "MESH_SPECIMENS := mine" in text and "SPECIMENS := mine seedlike" in text
    assert f"INPUTS_mine := {folder / 'Malleus.STL'}" in text.replace(str(REPO) + "/", "")  # order of BONE_NAMES


def test_the_generated_specimen_is_declared_in_its_toml():
    fragment = specimen_files.makefile_fragment(REPO / "raw_ct")
    assert "GENERATED += " in fragment and "sample-ct" in fragment
    describe = specimen_files.describe(REPO / "raw_ct" / "openear-alpha-ct")
    assert describe["kind"] == "mesh" and describe["generator"]["command"] == "sample-ct"


#: Strings that make or a shell would read as code, or that leave the specimen folder.
HOSTILE = [
    "g$(shell touch PWNED)",
    "`touch PWNED`",
    "a;touch PWNED",
    "a\\nb",
    "../../../../escaped",
    "/tmp/abs",
    "a b",
    "a:b",
    "a#b",
    "a%b",
    "${HOME}",
    "..",
    ".",
    "",
    "a/../../b",
    "a|b",
    "a'b",
    'a\\"b',
    "a=b",
]
#: Each key that names a file or folder, with the TOML that sets it to VALUE.
PATH_KEYS = {
    "segmentation": 'segmentation = "{}"\n',
    "[bones] malleus": '[bones]\nmalleus = "{}"\n',
    "[model] landmarks": '[model]\nlandmarks = "{}"\n',
    "[fit] targets": '[fit]\ntargets = "{}"\n',
    "[generate] output": '[generate]\ncommand = "sample-ct"\nsource = "../src"\noutput = "{}"\n',
    "[generate] source": '[generate]\ncommand = "sample-ct"\nsource = "{}"\n',
}


@pytest.mark.parametrize("key", PATH_KEYS)
@pytest.mark.parametrize("value", HOSTILE)
def test_no_specimen_string_reaches_make_as_code_or_leaves_its_folder(tmp_path, key, value):
    if value == "" and key in ("segmentation", "[fit] targets"):
        pytest.skip("empty is these keys' 'none'")
    folder = tmp_path / "raw_ct" / "zz"
    folder.mkdir(parents=True)
    (tmp_path / "raw_ct" / "src").mkdir()
    (folder / "specimen.toml").write_text('species = "human"\n' + PATH_KEYS[key].format(value))
    # Both readers refuse it, with the key named: make's (the fragment) and the stages' (load_specimen).
    with pytest.raises(UserError, match=key.replace("[", r"\[").replace("]", r"\]")):
        specimen_files.describe(folder)
    with pytest.raises(UserError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_specimen(folder)


@pytest.mark.parametrize("value", ["../src", "../src/landmarks.mrk.json", "sub/file.csv", "Malleus_2.stl"])
def test_plain_paths_and_a_sibling_specimen_are_accepted(value):
    assert specimen_files.plain_relative_path(value, "x", sibling=True) == value


def _own_make_env():
    """The environment for a make of the test's own: without the flags of a make the tests may run under
    (`make test`), whose jobserver it cannot share."""
    import os

    return {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS", "MAKEOVERRIDES")}


def test_a_hostile_specimen_stops_make_with_one_line_and_runs_nothing(tmp_path):
    # The reproduction of issue 21: make help ran `touch PWNED` from [generate] output. Now the fragment is not
    # written, make stops with the one line, exit status 2, and nothing ran.
    (tmp_path / "Makefile").write_bytes((REPO / "Makefile").read_bytes())
    (tmp_path / "pipeline").symlink_to(REPO / "pipeline")
    folder = tmp_path / "raw_ct" / "zz"
    folder.mkdir(parents=True)
    (folder / "specimen.toml").write_text(
        '[generate]\ncommand="sample-ct"\nsource="../openear-alpha"\noutput="g$(shell touch PWNED)"\n'
    )
    done = subprocess.run(
        ["make", "-s", "help", f"PYTHON={sys.executable}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=_own_make_env(),
    )
    assert done.returncode == 2
    assert not (tmp_path / "PWNED").exists()
    assert not (tmp_path / "outputs" / ".specimens.mk").exists()
    assert done.stderr.splitlines()[0].startswith("error: raw_ct/zz/specimen.toml: [generate] output must be")
    # A specimen folder whose own name is no plain name is refused the same way, by the stages too.
    with pytest.raises(UserError, match="plain name"):
        load_specimen(tmp_path / "raw_ct" / "zz" / "..")


def test_a_kill_just_after_the_swap_leaves_the_new_manifest(tmp_path):
    # Issue 21: make deleted a stage's new manifest.json when killed in the last moments of its recipe,
    # after the folder swap, and every later run refused the folder. The stage stands in as a script that
    # writes its manifest and then has make terminated; the manifest must survive, and the next make must
    # see the stage as done.
    import os
    import shutil
    import signal

    (tmp_path / "Makefile").write_bytes((REPO / "Makefile").read_bytes())
    (tmp_path / "pipeline").symlink_to(REPO / "pipeline")
    shutil.copytree(REPO / "raw_ct" / "gp-seed", tmp_path / "raw_ct" / "gp-seed")
    stage = tmp_path / "stage.sh"
    stage.write_text(
        "#!/bin/sh\nmkdir -p outputs/gp-seed/06_model\necho '{}' > outputs/gp-seed/06_model/manifest.json\n"
        "touch started\nsleep 30\n"
    )
    stage.chmod(0o755)
    target = "outputs/gp-seed/06_model/manifest.json"
    command = ["make", "-s", target, f"PYTHON={sys.executable}", "STAMP=", f"PIPELINE={stage}"]
    make = subprocess.Popen(
        command,
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        env=_own_make_env(),
    )
    try:
        for _ in range(200):
            if (tmp_path / "started").exists():
                break
            make.poll()
            assert make.returncode is None, make.stderr.read()
            import time

            time.sleep(0.05)
        make.send_signal(signal.SIGTERM)
        _, err = make.communicate(timeout=30)
    finally:
        if make.poll() is None:
            os.killpg(make.pid, signal.SIGKILL)
    assert "Deleting file" not in err, err
    assert (tmp_path / target).is_file()
    again = subprocess.run(
        ["make", "-q", target, f"PYTHON={sys.executable}", "STAMP=", f"PIPELINE={stage}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=_own_make_env(),
    )
    assert again.returncode == 0, again.stderr  # up to date: not re-run, not refused
    os.killpg(make.pid, signal.SIGKILL) if make.poll() is None else None
