"""Units: the species-aware size check names the unit that fits, and refuses chains that disagree."""

import tomllib

import numpy as np
import pytest

from conftest import REPO, SAMPLE, one_line_error, run_module
from pipeline.core import units
from pipeline.core.errors import UserError, blame
from pipeline.mesh.stl import load_mesh, write_stl

HUMAN_MM = {"malleus": 8.9, "incus": 6.8, "stapes": 3.9}


def check(lengths, stated, species="human"):
    """The kernel's refusal as the edge shows it: the bone's file (its InputError's) and the remedy in flags."""
    with blame(None):
        units.check_chain_units(lengths, stated, species, {bone: f"{bone}.stl" for bone in lengths})


def test_cm_is_a_unit_and_spellings_normalize():
    assert units.mm_per_unit("cm") == 10.0
    assert units.normalize_units("Centimetre") == "cm" and units.normalize_units("µm") == "um"


@pytest.mark.parametrize("unit, factor", [("cm", 0.1), ("m", 1e-3), ("um", 1e3), ("in", 1 / 25.4)])
def test_a_human_chain_in_other_units_is_refused_with_the_unit_that_fits(unit, factor):
    lengths = {bone: length * factor for bone, length in HUMAN_MM.items()}
    with pytest.raises(UserError, match=rf"probably {unit} "):
        check(lengths, "mm")
    check(lengths, unit)  # stated right, it passes


def test_the_message_says_the_length_the_species_range_and_the_source():
    with pytest.raises(UserError) as error:
        check({"malleus": 0.82, "incus": 0.68, "stapes": 0.39}, "mm")
    text = str(error.value)
    # the range: half to twice the species table's reference length (Godson's 8.05 mm), read here
    table = tomllib.loads((REPO / "pipeline" / "core" / "species_data" / "human.toml").read_text())
    (godson,) = [
        row["mean"]
        for row in table["validation"]
        if row["quantity"] == "bone_length_mm" and row.get("bone") == "malleus"
    ]
    assert text.startswith(
        "malleus.stl: malleus is 0.82 mm long in the stated units (mm); "
        f"a human malleus is {godson / 2:.3g}-{godson * 2:.3g} mm"
    )
    assert "probably cm" in text and "Godson" in text


def test_a_guinea_pig_chain_is_checked_against_guinea_pig_lengths():
    check({"malleus": 3.5, "incus": 1.3, "stapes": 1.4}, "mm", "guinea-pig")
    with pytest.raises(UserError, match="is the species right"):
        check({"malleus": 3.5, "incus": 1.3, "stapes": 1.4}, "mm", "human")  # 3.5 mm is no human malleus in any unit


def test_bones_that_imply_different_units_are_refused():
    with pytest.raises(UserError, match=r"disagree in the units they imply \(malleus cm, incus mm, stapes mm\)"):
        check({"malleus": 0.89, "incus": 6.8, "stapes": 3.9}, "mm")


def test_without_a_species_reference_the_generic_range_applies(warned):
    check({"ossicle": 12.0}, "mm", "rabbit")  # 12 mm: outside 0.5-10, inside 0.3-30: a warning
    assert "not the 0.5-10 mm of an ossicle" in warned()
    with pytest.raises(UserError, match="probably in m "):
        check({"ossicle": 0.005}, "mm", "rabbit")  # 0.005 mm is no ossicle; 0.005 m is


def test_ingest_of_a_specimen_in_cm_declared_mm_is_refused_and_accepted_as_cm(tmp_path):
    folder = tmp_path / "specimen"
    folder.mkdir()
    for bone in ("malleus", "incus", "stapes"):
        vertices, faces, _ = load_mesh(SAMPLE / f"{bone}.stl")
        write_stl(folder / f"{bone.capitalize()}.STL", vertices / 10.0, faces)  # written in cm, named by hand
    (folder / "specimen.toml").write_text('species = "human"\nmesh_units = "mm"\n')
    one_line_error(
        run_module("ingest", "--specimen", folder, "--out-root", tmp_path / "out"), "Malleus.STL", "probably cm"
    )
    assert not (tmp_path / "out" / "specimen").exists()
    (folder / "specimen.toml").write_text('species = "human"\nmesh_units = "cm"\n')
    result = run_module("ingest", "--specimen", folder, "--out-root", tmp_path / "out", "--json")
    assert result.status == 0, result.err
    extent = np.array(result.json()["bones"]["malleus"]["bounding_box_mm"]["extent"])
    assert 7.5 < extent.max() < 9.5  # back in mm


def test_conversion_helpers_repeat_the_inline_arithmetic():
    """Each helper multiplies by one constant: the same bits as the inline factor, scalars keep their type."""
    values = np.array([0.1, 1.0 / 3.0, 2.7e-5, 123.456])
    for helper, factor in (
        (units.mm_to_m, 1e-3),
        (units.m_to_mm, 1e3),
        (units.mg_to_kg, 1e-6),
        (units.kg_to_mg, 1e6),
        (units.mm2_to_m2, 1e-6),
        (units.kg_m2_to_mg_mm2, 1e12),
        (units.mg_mm2_to_kg_m2, 1e-12),
        (units.s_to_ms, 1e3),
    ):
        assert np.array_equal(helper(values), values * factor)
        assert np.array_equal(helper(values.tolist()), values * factor)
        assert type(helper(0.3)) is float and helper(0.3) == 0.3 * factor
        assert type(helper(np.float64(0.3))) is np.float64
    assert units.period_ms(24) == 1000.0 / 24
    assert dict(units.UNITS_PER_M)["um"] == 1e6
