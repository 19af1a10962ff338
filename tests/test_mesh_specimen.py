"""Stages 01 -> 07 on a small real mesh specimen: OpenEar ALPHA's bones and landmarks in a tmp folder.

The other end-to-end tests of stages 06 and 07 run gp-seed, which has no
meshes; here the bodies come from stage 05's bodies.json and the landmarks
are turned from the mesh into the model frame (pipeline/stages/model.py),
and the check report reads stages 03 and 05 (pipeline/stages/check.py).

Every expected value is derived here, independently of the pipeline: the
bone volumes from the STL files (trimesh), the densities from the seed's
Table 4.2 simulation c, unit conversions by hand, the MIC by the
parallel-axis theorem, the lever ratio from the landmarks file, the
frequencies by scipy's eigh; and a rigidly moved copy of the specimen must
give the same model.

To keep the run short (about 15-20 s for both specimens on an idle machine)
stage 02 decimates to 2000 faces a bone, stage 04 uses a 0.05 mm grid
(t/2-t/5 instead of t/10; it warns so) and stage 05 the grid pair t/2, t/1
for the Table 4.2 cores; no [uq], no [fit].
"""

import contextlib
import functools
import io
import json
import tomllib

import numpy as np
import pytest
import scipy.linalg
import trimesh

from conftest import REPO, SAMPLE, random_rotation
from pipeline.cli import main
from pipeline.stages import layers

# Stages 01-07 on a mesh specimen, about 60 s of one core: `make test-slow` (docs/testing.md).
pytestmark = pytest.mark.slow

SPECIMEN_TOML = """species = "human"
mesh_units = "mm"

[decimate]
target_faces = 2000

[uq]
run = false
"""
BONES = ("malleus", "incus", "stapes")
VOXEL_MM = 0.05
VOXELS_PER_THICKNESS = 2
#: Floor of a tolerance where only round-off separates the two sides (about 50 ulp): 3x a measured
#: error of 0 or 1 ulp would fail on another platform's summation order.
ROUNDOFF = 1e-14
SIMULATION_C = tomllib.loads((REPO / "pipeline" / "core" / "seed_tables" / "table_4_2.toml").read_text())[
    "simulations"
]["c"]


def rigid_motion(seed=11):
    rotation = random_rotation(np.random.default_rng(seed))
    return rotation, np.array([12.5, -31.0, 4.25])  # mm


def make_specimen(folder, motion=None):
    """The OpenEar bones and landmarks (mesh coordinates, LPS = the meshes'), optionally moved rigidly."""
    folder.mkdir(parents=True)
    for bone in BONES:
        mesh = trimesh.load(SAMPLE / f"{bone}.stl", process=False)
        if motion is not None:
            matrix = np.eye(4)
            matrix[:3, :3], matrix[:3, 3] = motion
            mesh.apply_transform(matrix)
        mesh.export(folder / f"{bone}.stl")
    document = json.loads((SAMPLE / "landmarks.mrk.json").read_text())
    if motion is not None:
        rotation, shift = motion
        for markup in document["markups"]:
            assert markup["coordinateSystem"] == "LPS"
            for point in markup["controlPoints"]:
                point["position"] = (rotation @ np.asarray(point["position"], dtype=float) + shift).tolist()
    (folder / "landmarks.mrk.json").write_text(json.dumps(document))
    (folder / "specimen.toml").write_text(SPECIMEN_TOML)
    return folder


def run_stages(folder, out_root, check=True, printed=None):
    """Stages 01-07 through the command line; ``printed``: stage -> (stdout, stderr) of each, filled in."""
    printed = {} if printed is None else printed

    def cli(*argv):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = main([*argv, "--specimen", str(folder), "--out-root", str(out_root)])
        assert status == 0, (argv, err.getvalue())
        printed[argv[0]] = out.getvalue(), err.getvalue()

    for stage in ("ingest", "decimate", "repair"):
        cli(stage)
    # Stage 04 on a coarser grid than its default (the command line has no option for it).
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(layers, "run_specimen", functools.partial(layers.run_specimen, voxel_mm=VOXEL_MM))
        cli("layers")
    root = out_root / folder.name
    # A coarser grid for the Table 4.2 cores stage 04 did not make (the manifest must record it).
    cli("inertia", "--voxels-per-thickness", str(VOXELS_PER_THICKNESS))
    assert read(root / "05_inertia" / "manifest.json")["parameters"]["voxels_per_thickness"] == VOXELS_PER_THICKNESS
    cli("model")
    if check:
        cli("check")
    return root


def read(path):
    return json.loads(path.read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("mesh_specimen")
    printed = {}
    original = run_stages(make_specimen(base / "raw" / "alpha"), base / "out", printed=printed)
    moved = run_stages(make_specimen(base / "raw" / "alpha-moved", rigid_motion()), base / "out", check=False)
    return {"original": original, "moved": moved, "printed": printed}


def landmarks_mm(root):
    """Label -> position (mm, mesh coordinates) read from the specimen's file without the pipeline."""
    document = read(root.parents[1] / "raw" / root.name / "landmarks.mrk.json")
    return {p["label"]: np.asarray(p["position"], dtype=float) for m in document["markups"] for p in m["controlPoints"]}


def distance_to_line(point, a, b):
    u = (b - a) / np.linalg.norm(b - a)
    r = point - a
    return np.linalg.norm(r - (r @ u) * u)


def combine(records):
    """Mass, centre of mass and inertia about it of rigidly joined bodies (mg, mm, mg*mm^2): parallel axes."""
    mass = sum(r["mass_mg"] for r in records)
    center = sum(r["mass_mg"] * np.asarray(r["center_of_mass_mm"]) for r in records) / mass
    tensor = np.zeros((3, 3))
    for r in records:
        d = np.asarray(r["center_of_mass_mm"]) - center
        tensor += np.asarray(r["inertia_mg_mm2"]) + r["mass_mg"] * (d @ d * np.eye(3) - np.outer(d, d))
    return mass, center, tensor


def undamped_frequencies_hz(model_path):
    """sqrt(w^2) / 2 pi of K v = w^2 M v (K may be non-symmetric: the general eigenproblem), ascending."""
    model = read(model_path)
    w2 = scipy.linalg.eigvals(np.asarray(model["K"]), np.asarray(model["M"]))
    assert np.all(np.abs(w2.imag) <= 1e-9 * np.abs(w2)) and np.all(w2.real > 0)
    return np.sort(np.sqrt(w2.real)) / (2 * np.pi)


def test_bone_masses_are_two_densities_on_the_stage_03_and_04_volumes(runs):
    root = runs["original"]
    bones = read(root / "05_inertia" / "bodies.json")["bones"]
    assert set(bones) == set(BONES)
    rho_c, rho_t = SIMULATION_C["cortical_density_mg_mm3"], SIMULATION_C["trabecular_density_mg_mm3"]
    assert rho_t < rho_c
    for bone in BONES:
        whole = trimesh.load(root / "03_repair" / f"{bone}.stl")
        core = trimesh.load(root / "04_layers" / f"{bone}_core.stl")
        assert whole.is_watertight and core.is_watertight and 0 < core.volume < whole.volume
        mass = rho_c * (whole.volume - core.volume) + rho_t * core.volume
        # measured 4.4e-16 (2026-12-14): both read the same float32 STL; ROUNDOFF, not 3x, since the
        # summation order differs between trimesh and the pipeline
        assert bones[bone]["mass_mg"] == pytest.approx(mass, rel=ROUNDOFF), bone
        assert bones[bone]["volume_mm3"] == pytest.approx(whole.volume, rel=ROUNDOFF), bone


def test_mic_is_malleus_and_incus_joined(runs):
    document = read(runs["original"] / "05_inertia" / "bodies.json")
    mass, center, tensor = combine([document["bones"]["malleus"], document["bones"]["incus"]])
    mic = document["bodies"]["MIC"]
    # measured 0 (2026-12-14)
    assert mic["mass_mg"] == pytest.approx(mass, rel=ROUNDOFF)
    np.testing.assert_allclose(mic["center_of_mass_mm"], center, rtol=0, atol=ROUNDOFF * np.abs(center).max())
    np.testing.assert_allclose(mic["inertia_mg_mm2"], tensor, rtol=0, atol=ROUNDOFF * np.abs(tensor).max())
    stapes = document["bodies"]["stapes"]
    assert stapes["mass_mg"] == pytest.approx(document["bones"]["stapes"]["mass_mg"], rel=ROUNDOFF)


def test_model_bodies_are_stage_05s_in_si(runs):
    root = runs["original"]
    bodies = read(root / "05_inertia" / "bodies.json")["bodies"]
    model_bodies = read(root / "06_model" / "model_input.json")["bodies"]
    assert set(model_bodies) == {"MIC", "stapes"}
    for name, body in bodies.items():
        si = model_bodies[name]
        assert si["mass"] == pytest.approx(body["mass_mg"] * 1e-6, rel=1e-14)  # mg -> kg
        np.testing.assert_allclose(
            si["center_of_mass"], np.asarray(body["center_of_mass_mm"]) * 1e-3, rtol=1e-14, atol=0
        )
        # mg*mm^2 -> kg*m^2: 1e-6 * (1e-3)^2
        np.testing.assert_allclose(si["inertia"], np.asarray(body["inertia_mg_mm2"]) * 1e-12, rtol=1e-14, atol=1e-30)
    assembled = read(root / "06_model" / "model.json")
    M = np.asarray(assembled["M"])
    assert np.diag(M)[:3] == pytest.approx([model_bodies["MIC"]["mass"]] * 3, rel=1e-14)


def test_markers_are_the_landmarks_turned_into_the_model_frame(runs):
    root = runs["original"]
    model_frame = read(root / "05_inertia" / "bodies.json")["frame"]
    origin = np.asarray(model_frame["origin_mm"])
    rows = np.asarray(model_frame["rotation_rows_xyz_in_mesh"])
    np.testing.assert_allclose(rows @ rows.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rows) == pytest.approx(1.0, abs=1e-12)  # proper: the ear side survives
    markers = read(root / "06_model" / "model_input.json")["markers"]
    points = landmarks_mm(root)
    for label, position in markers.items():
        expected = rows @ (points[label] - origin) * 1e-3  # mm -> m
        # measured 0 (2026-12-14)
        np.testing.assert_allclose(position, expected, rtol=0, atol=ROUNDOFF * 1e-2, err_msg=label)  # ~1e-2 m
    # The frame is the stapes': the footplate centre (KAR) near the origin, the head (KAS) up the piston axis -y.
    assert np.linalg.norm(markers["KAR"]) < 0.1e-3
    head = np.asarray(markers["KAS"]) - np.asarray(markers["KAR"])
    assert head[1] < 0 and abs(head[1]) > 0.9 * np.linalg.norm(head)
    assert markers["KH5"][0] > markers["KA1"][0]  # x anterior: KA1 -> KH5


def test_check_report_masses_and_moments_are_stage_05s(runs):
    root = runs["original"]
    document = read(root / "05_inertia" / "bodies.json")
    report = read(root / "07_check" / "report.json")
    bones, bodies = document["bones"], document["bodies"]
    table = {entry["name"]: entry for entry in report["bodies"]}
    for bone in BONES:
        assert table[bone]["mass_mg"] == pytest.approx(bones[bone]["mass_mg"], rel=1e-12)
    for name in ("MIC", "stapes"):
        assert table[f"{name} (model body)"]["mass_mg"] == pytest.approx(bodies[name]["mass_mg"], rel=1e-12)
    rows = {}
    for row in report["rows"]:
        rows.setdefault(row["check"], []).append(row)
    four_digits = 5e-4  # the report's values are rounded to 4 significant digits
    seen = 0
    for bone in BONES:
        whole = trimesh.load(root / "03_repair" / f"{bone}.stl")
        for row in rows.get(f"{bone} mass (mg)", []):
            assert row["value"] == pytest.approx(bones[bone]["mass_mg"], rel=four_digits), bone
            seen += 1
        for row in rows.get(f"{bone} volume (mm^3)", []):
            assert row["value"] == pytest.approx(whole.volume, rel=four_digits), bone
            seen += 1
    assert seen >= 4  # the human table has masses and volumes of the three bones
    mic_smallest = np.linalg.eigvalsh(np.asarray(bodies["MIC"]["inertia_mg_mm2"])).min()
    (row,) = rows["MIC smallest principal moment (mg*mm^2)"]
    assert row["value"] == pytest.approx(mic_smallest, rel=four_digits)
    (row,) = rows["stapes mass / MIC mass"]
    assert row["value"] == pytest.approx(bodies["stapes"]["mass_mg"] / bodies["MIC"]["mass_mg"], rel=four_digits)
    assert report["numerical_failures"] == 0


def test_lever_ratio_is_the_landmarks_distances_from_the_hinge(runs):
    root = runs["original"]
    points = landmarks_mm(root)
    # docs/design.md: the hinge is the line through KH5 (lig. mallei anterius) and KA1 (lig. incudis
    # posterius); L1 the umbo's (KH7) distance from it, L2 the incus tip's (KAS, on the stapes head).
    l1 = distance_to_line(points["KH7"], points["KH5"], points["KA1"])
    l2 = distance_to_line(points["KAS"], points["KH5"], points["KA1"])
    lever = read(root / "06_model" / "lever_ratio.json")
    # measured 2.2e-16 (2026-12-14): rotation and mm -> m only
    assert lever["L1_m"] == pytest.approx(l1 * 1e-3, rel=ROUNDOFF)
    assert lever["L2_m"] == pytest.approx(l2 * 1e-3, rel=ROUNDOFF)
    report = read(root / "07_check" / "report.json")
    assert report["lever_ratio"] == pytest.approx(l1 / l2, rel=ROUNDOFF)
    (row,) = [r for r in report["rows"] if r["check"] == "lever ratio L1/L2 (anatomical)"]
    assert row["value"] == pytest.approx(l1 / l2, rel=5e-4)


def test_report_frequencies_are_the_undamped_pencils(runs):
    root = runs["original"]
    report = read(root / "07_check" / "report.json")
    expected = undamped_frequencies_hz(root / "06_model" / "model.json")[:3]
    # measured 0 (2026-12-14: the same LAPACK routine); an eigensolver's round-off depends on the
    # platform's LAPACK, so a margin of 1e-12 is left
    np.testing.assert_allclose(report["first_three_frequencies_hz"], expected, rtol=1e-12)


def test_a_rigidly_moved_specimen_gives_the_same_model(runs):
    original, moved = runs["original"], runs["moved"]
    ours = undamped_frequencies_hz(original / "06_model" / "model.json")
    theirs = undamped_frequencies_hz(moved / "06_model" / "model.json")
    # Stage 04's grid is axis-aligned: turned, the bone falls on other voxels, and the cores differ by
    # their discretization error (h = 0.05 mm here). measured 1.27e-5 (2026-12-14)
    np.testing.assert_allclose(theirs[:3], ours[:3], rtol=4e-5)
    a = read(original / "06_model" / "model_input.json")
    b = read(moved / "06_model" / "model_input.json")
    for name in ("MIC", "stapes"):
        # measured 2.7e-5 (stapes), 1.3e-5 (MIC) (2026-12-14)
        assert b["bodies"][name]["mass"] == pytest.approx(a["bodies"][name]["mass"], rel=8e-5)
        # the principal moments: measured 1.1e-4 (stapes), 3.7e-5 (MIC) (2026-12-14)
        np.testing.assert_allclose(
            np.linalg.eigvalsh(b["bodies"][name]["inertia"]),
            np.linalg.eigvalsh(a["bodies"][name]["inertia"]),
            rtol=3e-4,
        )
    # the landmarks move exactly with the meshes: measured 2.2e-16 (2026-12-14)
    assert read(moved / "06_model" / "lever_ratio.json")["ratio"] == pytest.approx(
        read(original / "06_model" / "lever_ratio.json")["ratio"], rel=ROUNDOFF
    )
    # In the model frame (the stapes' own) the markers are where they were: measured 4.6e-10 m (2026-12-14),
    # the frame fitted to the turned stapes mesh
    for label, position in a["markers"].items():
        np.testing.assert_allclose(b["markers"][label], position, rtol=0, atol=1.4e-9, err_msg=label)
    assert b["ear"]["side"] == a["ear"]["side"]


def test_uq_on_the_mesh_specimen_the_trabecular_density_alone(runs, tmp_path):
    # Only rho_t varies, uniform 1.0-2.8 mg/mm^3 (Table 4.2's range): the bodies are linear in it
    # (layer splits of stages 04/05, completed by the uq stage), f1 falls monotonically as the
    # bones get heavier, so the nominal model (stage 04's 1.5) lies inside the 95 % interval,
    # and rho_t carries all of f1's variance (S1 = ST = 1 up to the estimator's noise).
    root = runs["original"]
    folder = root.parents[1] / "raw" / root.name
    out = tmp_path / "uq"
    assert (
        main(
            [
                "uq",
                "--specimen",
                str(folder),
                "--out-root",
                str(root.parent),
                "--vary",
                "density.trabecular:uniform:1.0:2.8",
                "--samples",
                "256",
                "--sobol-base",
                "64",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    document = read(out / "uq.json")
    f1 = document["quantiles"]["f1_hz"]
    nominal = undamped_frequencies_hz(root / "06_model" / "model.json")[0]
    assert f1["2.5"] < nominal < f1["97.5"]
    sobol = document["sobol"]["f1_hz"]["density.trabecular"]
    assert sobol["S1"] == pytest.approx(1.0, abs=max(0.05, 2 * sobol["S1_conf"]))
    assert sobol["ST"] == pytest.approx(1.0, abs=max(0.05, 2 * sobol["ST_conf"]))
    # The lever ratio is the landmarks' alone: no density moves it.
    lever = read(root / "07_check" / "report.json")["lever_ratio"]
    for key in ("2.5", "50", "97.5"):
        assert document["quantiles"]["lever_ratio"][key] == pytest.approx(lever, rel=ROUNDOFF)
    # The interpolation of the core in f, checked at a split it never uses (f = 7.5 %, on these coarse
    # test grids): measured 1.2e-3 of a principal moment and 5.6e-5 of f1-f3 (2026-12-15).
    checked = document["thickness_interpolation"]
    assert checked["largest"] < 3e-3
    assert checked["frequencies"]["largest_relative"] < 1.5e-4


# --- what a newcomer sees: one line per stage, --verbose, the report's assumptions --------------------------

STAGE_FOLDERS = {
    "ingest": "01_ingest",
    "decimate": "02_decimate",
    "repair": "03_repair",
    "layers": "04_layers",
    "inertia": "05_inertia",
    "model": "06_model",
    "check": "07_check",
}


def test_each_stage_prints_one_line_with_its_folder_and_headline_and_only_warnings_besides(runs):
    root = runs["original"]
    printed = runs["printed"]
    assert set(printed) == set(STAGE_FOLDERS)
    lines = {}
    for command, (out, err) in printed.items():
        assert out.count("\n") == 1 and out.endswith("\n"), (command, out)
        lines[command] = out.strip()
        stage = STAGE_FOLDERS[command]
        assert lines[command].startswith(f"{stage[:2]} {stage[3:]} alpha: {(root / stage).as_posix()}"), lines[command]
        # Nothing else without --verbose: a warning is one line, and nothing but warnings reaches stderr.
        assert all(line.startswith("warning: ") for line in err.splitlines()), (command, err)
    faces_in = sum(len(trimesh.load(SAMPLE / f"{bone}.stl", process=False).faces) for bone in BONES)
    assert f"3 bones (malleus, incus, stapes), {faces_in:,} faces, 3 of 3 closed" in lines["ingest"]
    faces_out = sum(len(trimesh.load(root / "02_decimate" / f"{bone}.stl", process=False).faces) for bone in BONES)
    assert f"{faces_in:,} -> {faces_out:,} faces" in lines["decimate"]
    # The headline figures, derived here: f1 from scipy's pencil, the lever ratio from the landmarks file.
    points = landmarks_mm(root)
    ratio = distance_to_line(points["KH7"], points["KH5"], points["KA1"]) / distance_to_line(
        points["KAS"], points["KH5"], points["KA1"]
    )
    f1 = undamped_frequencies_hz(root / "06_model" / "model.json")[0]
    assert f"(f1 {f1:.0f} Hz, lever ratio {ratio:.3f})" in lines["model"]
    assert lines["check"].endswith("fail)") and "07_check/report.md" in lines["check"]


def test_verbose_adds_the_details_and_keeps_the_one_line(runs, cli, tmp_path):
    folder = runs["original"].parents[1] / "raw" / "alpha"
    plain = cli("ingest", "--specimen", folder, "--out-root", tmp_path / "plain")
    loud = cli("--verbose", "ingest", "--specimen", folder, "--out-root", tmp_path / "loud")
    assert plain.status == loud.status == 0
    assert plain.err == "" and plain.out.count("\n") == 1
    assert loud.out.replace("/loud/", "/plain/") == plain.out  # the same one line on stdout
    details = loud.err.splitlines()
    for bone in BONES:
        faces = len(trimesh.load(SAMPLE / f"{bone}.stl", process=False).faces)
        assert any(line.startswith(f"{bone}: {faces:,} faces") for line in details), details
    assert any(line.startswith("wrote 5 file(s): ") for line in details)  # 3 STL, report.json, massprops.json
    as_json = cli("ingest", "--json", "--specimen", folder, "--out-root", tmp_path / "json")
    assert as_json.err == "" and set(as_json.json()["bones"]) == set(BONES)


def test_report_states_its_assumptions_with_the_model_inputs_values(runs):
    root = runs["original"]
    report = read(root / "07_check" / "report.json")
    rows = {row["name"]: row for row in report["assumptions"]}
    model_input = read(root / "06_model" / "model_input.json")
    human = tomllib.loads((REPO / "pipeline" / "core" / "species_data" / "human.toml").read_text())["constants"]
    # The membrane: the species table's effective area (17 x the footplate), the one the model input used.
    membrane = rows["effective tympanic-membrane area"]
    area_mm2 = human["tm_area_effective_mm2"]["value"]
    assert membrane["value"] == area_mm2 == model_input["acoustics"]["tm_area_effective_mm2"]
    assert membrane["unit"] == "mm^2" and "17 (effective TM area / footplate area)" in membrane["source"]
    footplate = rows["footplate area"]
    assert footplate["value"] == human["footplate_area_mm2"]["value"] and footplate["unit"] == "mm^2"
    assert "sorge_2018" in footplate["source"]
    # The densities and the cortical thickness: the seed's Table 4.2, simulation c (this specimen sets no [layers]).
    for name, key in (
        ("cortical bone density", "cortical_density_mg_mm3"),
        ("trabecular bone density", "trabecular_density_mg_mm3"),
        ("cortical thickness fraction f (t = f cbrt V)", "thickness_fraction"),
    ):
        assert rows[name]["value"] == SIMULATION_C[key] and "Table 4.2, simulation c" in rows[name]["source"], name
    # The human set: Table 4.6 x 6; eq. 4.5 with Table 4.5 gives 5.84 (sums of the four inertias).
    table_4_5 = tomllib.loads((REPO / "pipeline" / "core" / "seed_tables" / "table_4_5.toml").read_text())
    h, gp = table_4_5["human"], table_4_5["guinea-pig"]
    eq_4_5 = (
        (h["first_frequency_Hz"] / gp["first_frequency_Hz"]) ** 2
        * sum(h["inertia_kg_m2"].values())
        / sum(gp["inertia_kg_m2"].values())
    )
    assert (
        rows["parameter set"]["value"] == "human-x6"
        and "Table 4.6 (guinea pig) times 6" in rows["parameter set"]["source"]
    )
    assert rows["factor on Table 4.6"]["value"] == 6.0 and f"{eq_4_5:.3g}" in rows["factor on Table 4.6"]["source"]
    # The excitation: 60 dB SPL is 20 uPa x 10^3 = 0.02 Pa rms; the sine's peak is sqrt(2) times it, on the membrane.
    rms_pa = 20e-6 * 10 ** (60 / 20)
    pressure_pa = np.sqrt(2) * rms_pa
    assert rows["sound pressure level"]["value"] == human["default_spl_db"]["value"] == 60
    assert rows["pressure (rms)"]["value"] == pytest.approx(rms_pa, rel=ROUNDOFF)
    assert rows["pressure amplitude (peak)"]["value"] == pytest.approx(pressure_pa, rel=ROUNDOFF)
    force_n = pressure_pa * area_mm2 * 1e-6
    assert rows["excitation force amplitude (peak)"]["value"] == pytest.approx(force_n, rel=ROUNDOFF)
    assert model_input["excitation"]["amplitude"] == pytest.approx(force_n, rel=ROUNDOFF)
    # The readings of the damaged Table 4.6 entries that a mesh specimen uses (the Table 4.3 ones do not apply).
    assert rows["reading: Table 4.6 lig. annulare KRYgamma"]["value"] == -1.57e-2
    assert rows["reading: Table 4.6 tympanic membrane KTalphabeta"]["value"] == -1.8e-5
    assert not any("Table 4.3" in name for name in rows)
    # report.md: the title, the headline, then the assumptions, before any result.
    lines = (root / "07_check" / "report.md").read_text().splitlines()
    assert lines[0] == "# Check report: alpha (human): credible" and lines[2].startswith("**Physical validation:")
    assert lines[4] == "## Assumptions behind these numbers"
    assert lines.index("## Results") > lines.index(
        "| effective tympanic-membrane area | 56.44 | mm^2 | " + membrane["source"] + " |"
    )
