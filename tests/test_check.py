"""Stage 07 check: the report's rows against what they claim, and the stage on gp-seed."""

import numpy as np
import pytest

from pipeline import chain, check, model, parameters, seed
from pipeline.specimen import load_specimen

from conftest import REPO

GP = REPO / "raw_ct" / "gp-seed"


def rows_by_check(rows):
    return {r["check"]: r for r in rows}


def test_table_4_6_data_file_matches_the_printed_table():
    printed = check.table_4_6_printed()
    assert printed["CH5X"] == 1083 and printed["DH5X"] == pytest.approx(25e-3)
    assert printed["KTXX"] == pytest.approx(59.16) and printed["KRaY"] == pytest.approx(-2.03e-5)
    (integrity,) = check.table_4_6_rows()
    assert integrity["status"] == "pass", integrity["note"]


def test_integrity_row_catches_a_changed_value(monkeypatch):
    original = seed.load_table

    def tampered(name):
        table = original(name)
        if name == "table_4_6":
            table["elements"]["lig_mallei_anterius"]["stiffness"]["CH5X"] = 1084
        return table

    monkeypatch.setattr(seed, "load_table", tampered)
    (integrity,) = check.table_4_6_rows()
    assert integrity["status"] == "fail" and "CH5X" in integrity["note"]


def test_seed_defects_are_flagged_not_tool_failures():
    rows = rows_by_check(check.seed_rows())
    as_printed = rows["Table 4.3 MIC tensor as printed is a rigid body"]
    assert as_printed["status"] == "fail" and as_printed["kind"] == "seed defect"
    assert "triangle_inequality" in as_printed["note"]
    assert rows["Table 4.3 MIC, second-moment reading tr(J) 1 - J"]["status"] == "pass"
    amplitude = rows["Table 4.7 amplitude against 94 dB SPL on 23.9 mm^2"]
    assert amplitude["status"] == "fail" and amplitude["kind"] == "seed defect"
    assert rows["eq. 4.5 scale factor human / guinea pig"]["status"] == "pass"
    passive = rows["Table 4.6 annular ligament is passive (symmetric part positive semi-definite)"]
    assert passive["kind"] == "seed defect" and passive["value"] < 0
    assert not any(r["status"] == "fail" and r["kind"] == "tool" for r in rows.values())


def test_stapes_static_stiffness_of_a_single_spring():
    """A y spring k at the footplate centre alone holds the stapes: the footplate stiffness is k."""
    k = 16.0
    document, _ = chain.specimen_model_input(load_specimen(GP), REPO / "outputs")
    elements = [
        {"name": "annulus", "marker": "KAR", "body_a": "ground", "body_b": "stapes",
         "stiffness": [0, k, 0, 1e-5, 0, 1e-5], "damping": [0] * 6},
        {"name": "hold_mic", "marker": "KH5", "body_a": "ground", "body_b": "MIC",
         "stiffness": [100.0] * 3 + [1e-4] * 3, "damping": [0] * 6},
    ]
    document["elements"] = elements
    K = model.assemble(document)["K"]
    assert check.stapes_static_stiffness(document, K) == pytest.approx(k, rel=1e-9)


def test_check_stage_on_gp_seed(cli, tmp_path):
    out = tmp_path / "outputs"
    assert cli("model", "--specimen", GP, "--out-root", out).status == 0
    result = cli("check", "--specimen", GP, "--out-root", out, "--json")
    assert result.status == 0, result.err
    report = result.json()
    names = {r["check"] for r in report["rows"]}
    for expected in ("stapes mass / MIC mass", "first undamped eigenfrequency (Hz)",
                     "stapes static stiffness at the footplate (N/m)", "Table 4.6 data file against the seed"):
        assert expected in names
    assert any(name.startswith("lever ratio") for name in names)
    assert any(name.startswith("mode 1") for name in names)
    steady = [r for r in report["rows"] if r["check"].startswith("time response")]
    assert steady and all(r["status"] == "pass" for r in steady)
    folder = out / "gp-seed" / "07_check"
    for name in ("report.md", "bode.png", "time_response.png", "mode_1.gif", "mode_2.gif", "mode_3.gif"):
        assert (folder / name).is_file(), name
    assert "| check | value |" in (folder / "report.md").read_text()
    summary = cli("summary", "--out-root", out)
    assert summary.status == 0 and "gp-seed" in summary.out


def test_analyze_cli_matches_an_independent_eigensolve(cli, tmp_path):
    import json

    import scipy.linalg

    out = tmp_path / "outputs"
    assert cli("model", "--specimen", GP, "--out-root", out).status == 0
    model_path = out / "gp-seed" / "06_model" / "model.json"
    result = cli("analyze", model_path, "--json")
    assert result.status == 0, result.err
    document = json.loads(model_path.read_text())
    w2 = scipy.linalg.eigvals(np.linalg.solve(document["M"], document["K"]))
    expected = np.sort(np.sqrt(np.abs(w2)) / (2 * np.pi))
    np.testing.assert_allclose(result.json()["undamped_frequencies_hz"], expected, rtol=1e-9)
    modes = result.json()["modes"]
    assert modes and all(0 <= m["damping_ratio"] <= 1 for m in modes)
    assert "screw_axis" in modes[0]["classification"]


def test_a_failing_tool_check_exits_1_after_writing(cli, monkeypatch, tmp_path):
    from pipeline import check as check_module

    monkeypatch.setattr(check_module, "run_specimen",
                        lambda specimen, out_root: {"specimen": "x", "counts": {"pass": 0, "warn": 0, "fail": 1},
                                                    "tool_failures": 1})
    result = cli("check", "--specimen", GP, "--out-root", tmp_path)
    assert result.status == 1 and "failed" in result.err
