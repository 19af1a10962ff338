"""Numbers past what an ear or float arithmetic can hold, and file systems that refuse: one line, exit 2.

Issue 21's reproductions, each refused by the bound docs/errors.md, Limits states (the
same on the command line and in the files), with nothing written.
"""

import os

import pytest

from conftest import GP_SEED, REPO, SAMPLE, one_line_error
from pipeline.core.errors import UserError
from pipeline.inference import targets

HEADER = "quantity,frequency_hz,value,phase_deg,sd,unit,source\n"


@pytest.mark.parametrize(
    "row, words",
    [
        ("isolated_stapes_stiffness_n_per_m,,1e200,,1e-200,N/m,x", "value must lie within"),
        ("isolated_stapes_stiffness_n_per_m,,16,,1e-20,N/m,x", "sd must lie within"),
        ("isolated_stapes_stiffness_n_per_m,,1e300,,1e299,N/m,x", "value must lie within"),
        ("isolated_stapes_stiffness_n_per_m,,\u0661\u0666,,7,N/m,x", "ASCII digits"),  # Arabic-Indic 16
        ("isolated_stapes_stiffness_n_per_m,,\uff11\uff16,,7,N/m,x", "ASCII digits"),  # fullwidth 16
        ("isolated_stapes_stiffness_n_per_m,,1_0,,7,N/m,x", "ASCII digits"),
        ("footplate_velocity_per_pa,1e300,1e-4,,1e-4,m/s/Pa,x", "frequency_hz must be at most"),
    ],
)
def test_target_numbers_past_their_bounds_are_refused(row, words):
    with pytest.raises(UserError, match=words):
        targets.parse_targets(HEADER + row + "\n", "t.csv")


def test_one_measurement_given_twice_is_refused():
    # 50 copies of Wada's row narrowed the fitted interval from 1.06-46.7 to 5.37-9.18 (issue 21).
    row = "isolated_stapes_stiffness_n_per_m,,16,,7,N/m,Wada 2001\n"
    with pytest.raises(UserError, match="line 3: repeats line 2"):
        targets.parse_targets(HEADER + row * 2, "t.csv")
    # Two measurements of one quantity (two sources, as the shipped resonances) stay two rows.
    other = "isolated_stapes_stiffness_n_per_m,,18,,6,N/m,another lab\n"
    assert len(targets.parse_targets(HEADER + row + other, "t.csv")) == 2


@pytest.mark.parametrize(
    "spec, words",
    [
        ("lig_annulare.stiffness:lognormal:1000", "a log-sd of at most 3"),
        ("lig_annulare.stiffness:uniform:1e-300:1e300", "within 1e-06 to 1e+06"),
        ("body.MIC.center:normal_mm:1e10", "at most 10 mm"),
        ("body.MIC.mass:uniform:1e-9:2", "within 1e-06 to 1e+06"),
    ],
)
def test_uq_spreads_past_their_bounds_are_refused(cli, tmp_path, spec, words):
    result = cli(
        "uq", "--specimen", GP_SEED, "--vary", spec, "-o", tmp_path / "u", "--samples", 100, "--sobol-base", 16
    )
    one_line_error(result, words)
    assert not (tmp_path / "u").exists()


@pytest.mark.parametrize(
    "option, value, words",
    [
        ("--sobol-base", 2**30, "from 16 to 65536"),
        ("--sobol-base", 2**62, "from 16 to 65536"),
        ("--samples", 10**9, "from 100 to 1000000"),
        ("--seed", 2**64, "below 2^63"),
    ],
)
def test_uq_counts_past_their_bounds_are_refused(cli, tmp_path, option, value, words):
    one_line_error(cli("uq", "--specimen", GP_SEED, option, value, "-o", tmp_path / "u"), words)
    assert not (tmp_path / "u").exists()


def test_cohort_workers_are_bounded(cli, tmp_path):
    one_line_error(cli("cohort", GP_SEED, "--workers", 1000, "--out-root", tmp_path / "o"), "from 1 to 32")


def test_refusals_of_the_file_system_are_one_line(cli, tmp_path):
    stapes = SAMPLE / "stapes.stl"
    (tmp_path / "afile").write_text("x")
    # Below a file, a name too long, a dangling link: the file and the reason, nothing written.
    one_line_error(cli("massprops", stapes, "--json", "-o", tmp_path / "afile" / "r.json"), "afile")
    one_line_error(cli("ingest", stapes, "-o", tmp_path / ("a" * 300)), "File name too long")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere" / "x")
    one_line_error(cli("ingest", stapes, "-o", tmp_path / "dangling"), "symbolic link")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "dangling"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_a_read_only_folder_is_one_line(cli, tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        one_line_error(cli("ingest", SAMPLE / "stapes.stl", "-o", locked / "out"), "Permission denied")
    finally:
        locked.chmod(0o700)


@pytest.mark.parametrize("text", ['{"specimen": 3}', '{"first_three_frequencies_hz": "abc"}', "[1, 2]", "{"])
def test_summary_over_a_malformed_report_is_one_line_and_prints_no_half_table(cli, tmp_path, text):
    folder = tmp_path / "x" / "07_check"
    folder.mkdir(parents=True)
    (folder / "report.json").write_text(text)
    result = cli("summary", "--out-root", tmp_path)
    one_line_error(result, "report.json")
    assert result.out == ""


@pytest.mark.parametrize("mass", [1e-300, 0.0, 5.0])
def test_a_body_mass_no_ossicle_has_is_refused_by_every_reader(cli, tmp_path, mass):
    import json

    from conftest import GP_SEED
    from pipeline.core.specimen import load_specimen
    from pipeline.stages import model

    document, _ = model.specimen_model_input(load_specimen(GP_SEED), tmp_path)
    document["bodies"]["MIC"]["mass"] = mass
    path = tmp_path / "mi.json"
    path.write_text(json.dumps(document))
    one_line_error(cli("export", "mjcf", "--input", path, "-o", tmp_path / "c.xml"), "mass must lie within")
    one_line_error(cli("model", "--input", path, "-o", tmp_path / "m.json"), "mass must lie within")
    assert not (tmp_path / "c.xml").exists() and not (tmp_path / "m.json").exists()


def test_command_line_numbers_have_their_specimen_toml_bounds(cli, tmp_path):
    # One table of ranges (pipeline.core.specimen.RANGES) for both: --density 1e30 was taken where
    # density_mg_mm3 = 1e30 is refused, and model took a membrane area of 0 (issue 21).
    from conftest import GP_SEED
    from pipeline.core.specimen import load_specimen
    from pipeline.stages import model

    stapes = SAMPLE / "stapes.stl"
    one_line_error(cli("massprops", stapes, "--density", "1e30"), "--density", "(0, 30]")
    one_line_error(cli("ingest", stapes, "--density", "-1", "-o", tmp_path / "i"), "(0, 30]")
    one_line_error(cli("layers", stapes, "--thickness-fraction", "0.9", "-o", tmp_path / "l"), "(0, 0.5)")
    document, _ = model.specimen_model_input(load_specimen(GP_SEED), tmp_path)
    import json

    path = tmp_path / "mi.json"
    path.write_text(json.dumps(document))
    for area in ("0", "-5", "1e9", "nan"):
        one_line_error(
            cli("model", "--input", path, "--spl-db", "94", "--tm-area-mm2", area, "-o", tmp_path / "m.json"),
            "--tm-area-mm2",
        )
    one_line_error(
        cli("model", "--input", path, "--spl-db", "500", "--tm-area-mm2", "20", "-o", tmp_path / "m.json"),
        "--spl-db",
        "194",
    )
    assert not (tmp_path / "m.json").exists()


def test_names_and_repeats_that_were_silently_taken_are_refused(cli, tmp_path):
    import json

    from conftest import GP_SEED
    from pipeline.core.specimen import load_specimen
    from pipeline.stages import model

    document, _ = model.specimen_model_input(load_specimen(GP_SEED), tmp_path)
    path = tmp_path / "mi.json"
    path.write_text(json.dumps(document))
    wada = REPO / "pipeline" / "core" / "species_data" / "targets" / "guinea-pig.csv"
    one_line_error(
        cli("fit", "--input", path, "--targets", wada, "--free", "lig_annulare.", "-o", tmp_path / "f"),
        "nothing after the dot",
    )
    # A --vary given twice: both kept by argparse now, and the repeated name refused (the first was dropped).
    one_line_error(
        cli(
            "uq",
            "--input",
            path,
            "--vary",
            "lig_annulare.stiffness:lognormal:0.3",
            "--vary",
            "lig_annulare.stiffness:lognormal:0.5",
            "-o",
            tmp_path / "u",
            "--samples",
            100,
            "--sobol-base",
            16,
        ),
        "varied twice",
    )
    one_line_error(
        cli(
            "uq",
            "--input",
            path,
            "--vary",
            "lig_annulare.stiffness:lognormal:0.3",
            "-o",
            tmp_path / "result.json",
            "--samples",
            100,
            "--sobol-base",
            16,
        ),
        "writes a folder",
    )
    assert not (tmp_path / "result.json").exists() and not (tmp_path / "u").exists()


@pytest.mark.parametrize("command", ["massprops", "ingest"])
def test_a_coordinate_past_any_ossicle_is_one_line_and_no_numpy_warning(cli, tmp_path, command):
    # A 1e308 coordinate overflowed in the size check and the inertia into RuntimeWarnings (issue 21).
    import warnings

    corners = [(0, 0, 0), (1e308, 0, 0), (0, 1, 0), (0, 0, 1)]
    faces = [(0, 2, 1), (0, 1, 3), (1, 2, 3), (0, 3, 2)]
    text = (
        "solid x\n"
        + "".join(
            "facet normal 0 0 0\nouter loop\n"
            + "".join(f"vertex {corners[i][0]!r} {corners[i][1]!r} {corners[i][2]!r}\n" for i in face)
            + "endloop\nendfacet\n"
            for face in faces
        )
        + "endsolid x\n"
    )
    (tmp_path / "stapes.stl").write_text(text)
    argv = [command, tmp_path / "stapes.stl"] + (["-o", tmp_path / "out"] if command == "ingest" else [])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy warning fails the test instead of passing on stderr
        one_line_error(cli(*argv), "no ossicle in any unit")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["repair", "layers"])
def test_a_mesh_past_the_face_budget_is_refused_in_one_line(cli, tmp_path, monkeypatch, command):
    """The budget is read when the stage runs (FACES_MAX lowered here to 1000 for a 1280-face sphere)."""
    from pipeline.mesh import topology
    from pipeline.mesh.stl import write_stl
    from conftest import icosphere

    monkeypatch.setattr(topology, "FACES_MAX", 1000)
    path = tmp_path / "stapes.stl"
    write_stl(path, *icosphere(3))
    argv = [command, path] + (["-o", tmp_path / "out"] if command == "repair" else ["--json"])
    one_line_error(cli(*argv), "stapes.stl", "1,280 faces, more than the 1,000", "decimate first")
    assert not (tmp_path / "out").exists()


def test_target_faces_past_the_budget_is_refused(tmp_path):
    from pipeline.core.specimen import FACES_MAX, load_specimen

    root = tmp_path / "zz"
    root.mkdir()
    (root / "specimen.toml").write_text(f'species = "human"\n[decimate]\ntarget_faces = {FACES_MAX + 1}\n')
    with pytest.raises(UserError, match="target_faces must be an integer from 4 to 2,000,000"):
        load_specimen(root)
