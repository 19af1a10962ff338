"""Cohorts on Dask: a 2-worker LocalCluster writes the serial run's bytes, and a failing specimen stops only itself.

Model-only specimens (copies of gp-seed with a small [uq]) keep it fast: no
meshes are processed; stages 06 and uq run, the uq stage's sample chunks as
tasks submitted from inside a worker.
"""

import shutil

import pytest

from pipeline import cohort

from conftest import REPO

GP = REPO / "raw_ct" / "gp-seed"
SMALL_UQ = "\n[uq]\nsamples = 1100\nsobol_base = 16\n"


def specimen_copy(root, name, extra=""):
    target = root / name
    shutil.copytree(GP, target)
    text = (target / "specimen.toml").read_text(encoding="utf-8").replace("n_starts = 6", "")
    text = text.replace('hold_out = []', 'hold_out = []\nn_starts = 1')
    (target / "specimen.toml").write_text(text + SMALL_UQ + extra, encoding="utf-8")
    return target


def tree(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_local_cluster_writes_the_serial_bytes_and_isolates_a_failure(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.chdir(tmp_path)
    raw = tmp_path / "raw_ct"
    good = specimen_copy(raw, "gp-a")
    bad = specimen_copy(raw, "gp-bad")
    text = (bad / "specimen.toml").read_text(encoding="utf-8").replace('landmarks = "landmarks.mrk.json"',
                                                                       'landmarks = "missing.mrk.json"')
    (bad / "specimen.toml").write_text(text, encoding="utf-8")
    roots = [good.relative_to(tmp_path), bad.relative_to(tmp_path)]
    serial = cohort.run(roots, out_root="outputs", serial=True, until="uq")
    assert [s["status"] for s in serial["specimens"]] == ["done", "failed"]
    assert serial["specimens"][1]["failed_stage"] == "06_model" and "missing.mrk.json" in serial["specimens"][1]["error"]
    assert (tmp_path / "outputs" / "gp-a" / "uq" / "manifest.json").is_file()
    assert not (tmp_path / "outputs" / "gp-bad" / "06_model").exists()
    first = tree(tmp_path / "outputs")
    shutil.rmtree(tmp_path / "outputs")
    clustered = cohort.run(roots, out_root="outputs", workers=2, processes=False, until="uq")
    assert clustered["specimens"] == serial["specimens"]
    second = tree(tmp_path / "outputs")
    assert sorted(first) == sorted(second)
    for name in first:
        assert first[name] == second[name], name
    csv = (tmp_path / "outputs" / "cohort" / "cohort.csv").read_text(encoding="utf-8")
    assert "gp-bad" in csv and "failed at 06_model" in csv
