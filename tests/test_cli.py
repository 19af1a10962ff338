"""The command line: help, stages, and bad input (one line, exit 2, nothing written)."""

import numpy as np
import pytest

from pipeline.mesh import stl

from conftest import SAMPLE, icosphere, one_line_error, run_module


def test_help_lists_the_stages():
    result = run_module("--help")
    assert result.status == 0
    assert "01 ingest" in result.out and "massprops" in result.out


def test_ingest_files_to_folder(cli, tmp_path):
    out = tmp_path / "out"
    result = cli("ingest", SAMPLE / "malleus.stl", SAMPLE / "stapes.stl", "-o", out, "--json")
    assert result.status == 0, result.err
    assert set(result.json()["bones"]) == {"malleus", "stapes"}
    assert (out / "malleus.stl").exists() and (out / "manifest.json").exists()


@pytest.fixture
def bad_files(tmp_path):
    vertices, faces = icosphere(3, radius=2.0)
    good = stl.stl_bytes(vertices, faces)
    nan = vertices.copy()
    nan[faces[3, 0]] = np.nan
    files = {
        "empty.stl": b"",
        "truncated.stl": good[:-50],
        "nan.stl": stl.stl_bytes(nan, faces),
        "syntax.stl": b"solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0\n",
        "open.stl": stl.stl_bytes(vertices, faces[1:]),
        "micrometres.stl": stl.stl_bytes(vertices * 1000.0, faces),
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    return tmp_path


@pytest.mark.parametrize(
    "name, fragments",
    [
        ("missing.stl", ["missing.stl", "no such file"]),
        ("empty.stl", ["empty.stl", "empty"]),
        ("truncated.stl", ["truncated.stl", "truncated binary STL", "1280 triangles"]),
        ("nan.stl", ["nan.stl", "NaN or infinite"]),
        ("syntax.stl", ["syntax.stl", "line 5"]),
        ("open.stl", ["open.stl", "not closed", "run repair"]),
        ("micrometres.stl", ["micrometres.stl", "probably in um"]),
    ],
)
def test_massprops_bad_input(cli, bad_files, name, fragments):
    # In this process (a traceback would escape main and fail the test); the subprocess route, exit status and
    # stderr of a real interpreter, is test_usage_errors_are_one_line's and test_bone_in_metres_said_mm's.
    one_line_error(cli("massprops", bad_files / name, "--json"), *fragments)


def test_unknown_units(bad_files):
    one_line_error(run_module("massprops", SAMPLE / "incus.stl", "--units", "furlong"), "unknown units 'furlong'")


def test_bone_in_metres_said_mm(tmp_path):
    vertices, faces = icosphere(2, radius=2.0)
    path = tmp_path / "metres.stl"
    stl.write_stl(path, vertices * 1e-3, faces)
    one_line_error(run_module("ingest", path, "-o", tmp_path / "out"), "metres.stl", "probably in m")
    assert run_module("ingest", path, "-o", tmp_path / "out", "--units", "m").status == 0


@pytest.mark.parametrize("name", ["empty.stl", "truncated.stl", "nan.stl", "syntax.stl", "micrometres.stl"])
def test_ingest_writes_nothing_on_bad_input(cli, bad_files, name):
    out = bad_files / "out"
    result = cli("ingest", SAMPLE / "malleus.stl", bad_files / name, "-o", out)
    one_line_error(result, name)
    assert not out.exists()
    assert not [p for p in bad_files.iterdir() if p.name.startswith(".")]


def test_ingest_keeps_previous_output_on_failure(cli, bad_files):
    out = bad_files / "out"
    assert cli("ingest", SAMPLE / "malleus.stl", "-o", out).status == 0
    before = (out / "report.json").read_bytes()
    assert cli("ingest", SAMPLE / "malleus.stl", bad_files / "nan.stl", "-o", out).status == 2
    assert (out / "report.json").read_bytes() == before


def test_usage_errors_are_one_line(tmp_path):
    one_line_error(run_module("ingest"), "no input")
    one_line_error(run_module("massprops", SAMPLE / "incus.stl", "--density", "heavy"), "--density")
    one_line_error(run_module("massprops", SAMPLE / "incus.stl", "--density", "-1"), "--density", "(0, 30]")
    one_line_error(run_module("ingest", "--specimen", tmp_path / "nowhere"), "no such specimen folder")


def test_specimen_toml_typo_is_named(tmp_path):
    folder = tmp_path / "spec"
    folder.mkdir()
    (folder / "specimen.toml").write_text('mesh_unit = "mm"\n')
    one_line_error(run_module("ingest", "--specimen", folder), "specimen.toml", "unknown key 'mesh_unit'")


# --- warnings: logging records for a library user, one stderr line for the command line -------------


INSIDE_OUT = "mesh is wound inside-out (negative signed volume); its mirror winding is used"


@pytest.fixture
def inside_out(tmp_path):
    vertices, faces = icosphere(3, radius=2.0)
    path = tmp_path / "flipped.stl"
    path.write_bytes(stl.stl_bytes(vertices, faces[:, ::-1]))
    return path


def test_a_warning_is_a_logging_record_a_library_user_captures_or_silences(inside_out, caplog, capsys):
    import logging

    from pipeline.mesh import massprops

    vertices, faces = icosphere(3, radius=2.0)
    faces = faces[:, ::-1]
    massprops.mass_properties(vertices, faces, path=inside_out)
    [record] = [r for r in caplog.records if r.name == "pipeline"]
    assert record.levelno == logging.WARNING and record.path == str(inside_out)
    assert record.getMessage() == f"{inside_out}: {INSIDE_OUT}"
    assert capsys.readouterr().err == ""  # a library call prints nothing itself
    caplog.clear()
    logging.getLogger("pipeline").setLevel(logging.ERROR)
    try:
        massprops.mass_properties(vertices, faces, path=inside_out)
    finally:
        logging.getLogger("pipeline").setLevel(logging.NOTSET)
    assert not [r for r in caplog.records if r.name == "pipeline"]


def test_the_command_line_shows_a_warning_as_one_stderr_line(inside_out, cli, caplog):
    expected = f"warning: {inside_out}: {INSIDE_OUT}\n"
    result = run_module("massprops", inside_out, "--json")
    assert result.status == 0 and result.err == expected and result.json()["volume_mm3"] > 0
    # In-process, with pytest's handlers on the root logger: the same one line, and nothing on stdout but the JSON.
    result = cli("massprops", inside_out, "--json")
    assert result.status == 0 and result.err == expected and result.json()["volume_mm3"] > 0
    assert not [r for r in caplog.records if r.name == "pipeline"]  # shown once, not passed on to the root logger
