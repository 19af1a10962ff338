"""Cohorts on Dask: the same bytes on any out-root and any scheduler, paths that survive a move, a failure isolated.

A scheduler and two workers started with the dask CLI (pipeline/cluster.py)
write the serial run's bytes; a failing specimen stops only itself. Model-only
specimens (copies of gp-seed with a small [uq]) keep it fast: no meshes are
processed; stages 06, uq and 07 run, the uq stage's sample chunks as tasks
submitted from inside a worker.
"""

import json
import math
import shutil
from pathlib import Path

import pytest

from pipeline import cohort
from pipeline.core import files

from conftest import REPO

GP = REPO / "raw_ct" / "gp-seed"
SMALL_UQ = "\n[uq]\nsamples = 1100\nsobol_base = 16\n"
TINY_UQ = "\n[uq]\nsamples = 100\nsobol_base = 16\n"
NO_UQ = "\n[uq]\nrun = false\n"  # the uq folder records its inputs (stage 06's files) and nothing else


def specimen_copy(root, name, extra="", uq=SMALL_UQ):
    target = root / name
    shutil.copytree(GP, target)
    text = (target / "specimen.toml").read_text(encoding="utf-8").replace("n_starts = 6", "")
    text = text.replace("hold_out = []", "hold_out = []\nn_starts = 1")
    (target / "specimen.toml").write_text(text + uq + extra, encoding="utf-8")
    return target


def tree(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def recorded_paths(document):
    """Every string of a JSON document that names a file (a path with a suffix), with where it is."""
    found = []

    def walk(value, where):
        if isinstance(value, dict):
            for key, item in value.items():
                walk(item, f"{where}.{key}")
        elif isinstance(value, list):
            for k, item in enumerate(value):
                walk(item, f"{where}[{k}]")
        elif isinstance(value, str) and "/" in value and " " not in value and Path(value).suffix in PATH_SUFFIXES:
            found.append((where, value))

    walk(document, "")
    return found


PATH_SUFFIXES = (".json", ".stl", ".md", ".csv", ".png", ".gif", ".toml")


def manifests_resolve(out_root):
    """Every input of every manifest below ``out_root``: found (relative to the out-root or the working folder) with
    its recorded sha256; no stage reads as stale."""
    manifests = sorted(out_root.rglob("manifest.json"))
    assert manifests
    for manifest in manifests:
        for entry in files.read_json(manifest)["inputs"]:
            assert not Path(entry["path"]).is_absolute(), (manifest, entry["path"])
            found = files.resolve_recorded(entry["path"], out_root)
            assert found.is_file() and files.sha256_file(found) == entry["sha256"], (manifest, entry["path"])
        if manifest.parent.parent.parent == out_root:  # a stage's (the cohort table's is one level up)
            assert files.stale_input(manifest) is None, manifest
    return manifests


def test_a_recorded_path_is_relative_to_the_out_root_of_the_run(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "deep" / "out"
    inside, raw = out / "gp" / "uq" / "uq.json", tmp_path / "raw_ct" / "gp" / "specimen.toml"
    assert files.recorded_path(inside) == "deep/out/gp/uq/uq.json"  # no run: as a message names it
    with files.out_root_of_run(Path("deep") / "out"):
        assert files.recorded_path(inside) == "gp/uq/uq.json"
        assert files.recorded_path(Path("deep/out/gp/uq/uq.json")) == "gp/uq/uq.json"
        assert files.recorded_path(raw) == "raw_ct/gp/specimen.toml"  # outside the out-root: the working folder's
        assert files.recorded_path(Path("/elsewhere/x.json")) == "/elsewhere/x.json"
    assert files.recorded_path(inside) == "deep/out/gp/uq/uq.json"
    inside.parent.mkdir(parents=True)
    inside.write_text("{}")
    assert files.resolve_recorded("gp/uq/uq.json", out) == out / "gp" / "uq" / "uq.json"
    assert files.resolve_recorded("raw_ct/gp/specimen.toml", out) == Path("raw_ct/gp/specimen.toml")


def test_the_stages_write_the_same_bytes_on_any_out_root_and_their_manifests_resolve_after_a_move(
    cli, tmp_path, monkeypatch
):
    # Issue 22, part 4: `cohort --out-root ROOT` wrote ROOT/gp-seed/06_model/model_input.json into uq.json and the
    # manifests, where make all wrote outputs/gp-seed/...: the same run differed by its out-root, and a moved
    # outputs folder pointed nowhere. Here the commands make runs (out-root outputs/, relative) against a serial
    # cohort on an absolute out-root three folders deeper; 06 and a uq folder that names stage 06's files (uq.json's
    # model input, 07 and the cohort table's rows: the slow test below, on a real cluster).
    monkeypatch.chdir(tmp_path)
    specimen = specimen_copy(tmp_path / "raw_ct", "gp-a", uq=NO_UQ)
    for command in ("model", "uq"):
        assert cli(command, "--specimen", specimen.relative_to(tmp_path), "--quiet").status == 0
    made = tree(tmp_path / "outputs")
    elsewhere = tmp_path / "elsewhere" / "one" / "two" / "out"
    document = cohort.run([specimen.relative_to(tmp_path)], out_root=elsewhere, serial=True, until="uq")
    assert [s["status"] for s in document["specimens"]] == ["done"]
    clustered = tree(elsewhere)
    assert sorted(made) == sorted(name for name in clustered if not name.startswith("cohort/"))
    for name in made:
        assert made[name] == clustered[name], name
    uq_inputs = [e["path"] for e in files.read_json(elsewhere / "gp-a" / "uq" / "manifest.json")["inputs"]]
    assert uq_inputs == ["raw_ct/gp-a/specimen.toml", "gp-a/06_model/model_input.json", "gp-a/06_model/fit/fit.json"]
    # Moved whole, the out-root still names its files: every manifest input is found with its sha256.
    moved = tmp_path / "moved"
    shutil.move(elsewhere, moved)
    manifests_resolve(moved)
    cohort_inputs = [e["path"] for e in files.read_json(moved / "cohort" / "manifest.json")["inputs"]]
    assert cohort_inputs == ["gp-a/06_model/model_input.json", "gp-a/uq/uq.json"]
    # ... and in the moved folder, not where it was: a changed input there makes the later stage stale.
    model_input = moved / "gp-a" / "06_model" / "model_input.json"
    model_input.write_bytes(model_input.read_bytes().replace(b"\n}", b"\n }"))
    assert files.stale_input(moved / "gp-a" / "uq" / "manifest.json") == "gp-a/06_model/model_input.json"


def test_a_worker_in_another_folder_or_with_other_code_fails_the_stage_instead_of_writing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    specimen_copy(tmp_path / "raw_ct", "gp-a", uq=TINY_UQ)
    origin = cohort.worker_origin()
    elsewhere = {**origin, "cwd": str(tmp_path / "other")}
    result = cohort.stage_task("06_model", "raw_ct/gp-a", "outputs", use_dask=False, origin=elsewhere)
    assert result["status"] == "failed" and "start the workers in the cohort's working folder" in result["error"]
    other_code = {**origin, "code": "0" * 64}
    result = cohort.stage_task("06_model", "raw_ct/gp-a", "outputs", use_dask=False, origin=other_code)
    assert result["status"] == "failed" and "imports other pipeline code" in result["error"]
    other_numpy = {**origin, "versions": {**origin["versions"], "numpy": "0.0.1"}}
    result = cohort.stage_task("06_model", "raw_ct/gp-a", "outputs", use_dask=False, origin=other_numpy)
    assert result["status"] == "failed" and "has numpy" in result["error"] and "0.0.1" in result["error"]
    assert not (tmp_path / "outputs").exists()  # refused before anything was written
    assert cohort.stage_task("06_model", "raw_ct/gp-a", "outputs", origin=origin)["status"] == "done"
    assert (tmp_path / "outputs" / "gp-a" / "06_model" / "manifest.json").is_file()


def alive(pids):
    """The processes of ``pids`` that still run (not gone, not a zombie)."""
    import psutil

    running = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                running.append(pid)
        except psutil.NoSuchProcess:
            pass
    return running


def started_processes(cluster):
    """The cluster's processes and their children (a worker's nanny starts the worker process)."""
    import psutil

    pids = set(cluster.pids)
    for pid in cluster.pids:
        pids.update(child.pid for child in psutil.Process(pid).children(recursive=True))
    return sorted(pids)


@pytest.mark.slow  # a dask scheduler and two workers (the dask CLI) over whole specimens, about a minute
def test_a_scheduler_and_workers_write_the_serial_bytes_on_another_out_root_and_isolate_a_failure(
    tmp_path, monkeypatch
):
    pytest.importorskip("distributed")
    from distributed import Client

    from pipeline.cluster import loopback_cluster

    monkeypatch.chdir(tmp_path)
    raw = tmp_path / "raw_ct"
    good = specimen_copy(raw, "gp-a")
    bad = specimen_copy(raw, "gp-bad")
    text = (
        (bad / "specimen.toml")
        .read_text(encoding="utf-8")
        .replace('landmarks = "landmarks.mrk.json"', 'landmarks = "missing.mrk.json"')
    )
    (bad / "specimen.toml").write_text(text, encoding="utf-8")
    roots = [good.relative_to(tmp_path), bad.relative_to(tmp_path)]
    serial = cohort.run(roots, out_root="outputs", serial=True)
    assert [s["status"] for s in serial["specimens"]] == ["done", "failed"]
    assert (
        serial["specimens"][1]["failed_stage"] == "06_model" and "missing.mrk.json" in serial["specimens"][1]["error"]
    )
    assert (tmp_path / "outputs" / "gp-a" / "07_check" / "manifest.json").is_file()
    assert not (tmp_path / "outputs" / "gp-bad" / "06_model").exists()
    first = tree(tmp_path / "outputs")
    elsewhere = tmp_path / "elsewhere" / "deeper" / "out"
    with loopback_cluster(2) as cluster:
        assert cluster.address.startswith("tcp://127.0.0.1:")
        processes = started_processes(cluster)
        assert len(cluster.pids) == 3 and len(processes) >= 5  # the scheduler, two nannies and their workers
        clustered = cohort.run(roots, out_root=elsewhere, scheduler=cluster.address)
        with Client(cluster.address) as client:  # the tasks ran there: the stages and the uq chunks
            prefixes = client.run_on_scheduler(lambda dask_scheduler: sorted(dask_scheduler.task_prefixes))
    assert not alive(processes)
    assert {"gp-a", "gp-a-uq", "chunk"} <= set(prefixes), prefixes  # the keys' prefixes: stages, uq, its chunks
    assert clustered["specimens"] == serial["specimens"]
    second = tree(elsewhere)
    assert sorted(first) == sorted(second)
    for name in first:  # every file, the cohort table too
        assert first[name] == second[name], name
    csv = (elsewhere / "cohort" / "cohort.csv").read_text(encoding="utf-8")
    assert "gp-bad" in csv and "failed at 06_model" in csv
    # The report of the moved outputs: its paths lead to the moved files (or to the specimen folder's).
    moved = tmp_path / "moved"
    shutil.move(elsewhere, moved)
    report = files.read_json(moved / "gp-a" / "07_check" / "report.json")
    named = recorded_paths(report)
    assert "gp-a/uq/uq.json" in [value for _, value in named]
    for where, value in named:
        assert files.resolve_recorded(value, moved).is_file(), (where, value)
    manifests_resolve(moved)


@pytest.mark.slow  # a dask scheduler and a worker started and stopped, about 5 s
def test_the_cluster_is_stopped_when_its_user_fails(tmp_path):
    pytest.importorskip("distributed")
    from pipeline.cluster import loopback_cluster

    with pytest.raises(RuntimeError, match="the cohort failed"):
        with loopback_cluster(1) as cluster:
            processes = started_processes(cluster)
            raise RuntimeError("the cohort failed")
    assert len(processes) >= 3 and not alive(processes)


def _fake_specimen(out_root, name, mic_kg, f1_hz):
    stage = out_root / name
    (stage / "06_model").mkdir(parents=True)
    (stage / "07_check").mkdir(parents=True)
    (stage / "06_model" / "model_input.json").write_text(
        json.dumps({"bodies": {"MIC": {"mass": mic_kg}, "stapes": {"mass": mic_kg / 10}}})
    )
    counts = {"pass": 1, "warn": 0, "fail": 0, "info": 0}
    (stage / "07_check" / "report.json").write_text(
        json.dumps(
            {
                "first_three_frequencies_hz": [f1_hz, 2 * f1_hz, 3 * f1_hz],
                "lever_ratio": 2.0,
                "counts": {"physical validation": counts},
            }
        )
    )


def test_statistics_are_per_species_and_count_each_ear_once(tmp_path):
    # Two human ears, one of them again as a derived (CT-like) copy, and a guinea pig: a mean over
    # all four would mix species and count one ear twice.
    for name, mic, f1 in (("h1", 80e-6, 600.0), ("h2", 90e-6, 700.0), ("h1-ct", 81e-6, 610.0), ("gp", 6e-6, 900.0)):
        _fake_specimen(tmp_path, name, mic, f1)
    statuses = [
        {"specimen": n, "status": "done", "failed_stage": None, "error": None} for n in ("h1", "h2", "h1-ct", "gp")
    ]
    origins = {"h1": ("human", None), "h2": ("human", None), "h1-ct": ("human", "h1"), "gp": ("guinea-pig", None)}
    document = cohort.cohort_document(statuses, tmp_path, origins)
    human, guinea_pig = document["statistics"]["human"], document["statistics"]["guinea-pig"]
    assert human["f1_hz"]["n"] == 2 and human["f1_hz"]["mean"] == pytest.approx(650.0, rel=1e-15)
    assert human["mic_mass_mg"]["mean"] == pytest.approx(85.0, rel=1e-12)
    assert human["f1_hz"]["sd"] == pytest.approx(math.sqrt(2) * 50.0, rel=1e-12)
    assert guinea_pig["f1_hz"]["n"] == 1 and guinea_pig["f1_hz"]["sd"] is None
    assert document["not_counted"] == ["h1-ct"]
    markdown = cohort.table_markdown(document)
    assert "h1-ct (derived from h1)" in markdown and "Cohort statistics: guinea-pig" in markdown
    csv_text = cohort.table_csv(document)
    assert "human,mean," in csv_text and "guinea-pig,n,1" in csv_text


def test_the_origin_of_a_specimen_comes_from_its_toml(tmp_path):
    (tmp_path / "ct").mkdir()
    (tmp_path / "ct" / "specimen.toml").write_text(
        'species = "human"\n[generate]\ncommand = "sample-ct"\nsource = "../openear-alpha"\n'
    )
    assert cohort.specimen_origin(tmp_path / "ct") == ("human", "openear-alpha")
    assert cohort.specimen_origin(REPO / "raw_ct" / "gp-seed") == ("guinea-pig", None)


@pytest.mark.slow  # a dask scheduler started and stopped, about 3 s
def test_a_worker_that_does_not_start_is_one_line_and_the_scheduler_is_stopped(monkeypatch):
    pytest.importorskip("distributed")
    import sys

    from pipeline import cluster as loopback

    real_dask, real_start, started = loopback._dask, loopback._start, []

    def dask(*arguments):
        if arguments[0] == "worker":
            return [sys.executable, "-c", "import sys; print('no worker here'); sys.exit(3)"]
        return real_dask(*arguments)

    def start(command, log_path):
        started.append(real_start(command, log_path))
        return started[-1]

    monkeypatch.setattr(loopback, "_dask", dask)
    monkeypatch.setattr(loopback, "_start", start)
    with pytest.raises(loopback.ClusterError) as raised:
        with loopback.loopback_cluster(1):
            pass
    message = str(raised.value)
    assert "\n" not in message and "worker-0 exited with status 3 (no worker here; log " in message
    assert len(started) == 2 and not alive([process.pid for process in started])
    shutil.rmtree(Path(message.rsplit("log ", 1)[1].rstrip(")")).parent)  # the log kept for the user
