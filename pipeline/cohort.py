"""Cohorts on Dask distributed: every stage of every specimen, and the UQ sample chunks, as tasks.

``python -m pipeline cohort raw_ct/A raw_ct/B ... [--scheduler ADDRESS] [--workers N] [--out-root DIR]``

* **Tasks.** Each stage of each specimen (the generated specimen's
  ``sample-ct`` when its files are missing, 01 ingest ... 05 inertia for a
  specimen with meshes, 06 model, ``uq``, 07 check) is one task that runs
  the stage's own ``run_specimen`` and depends on the specimen's previous
  stage; specimens are independent. The ``uq`` task submits its Monte-Carlo
  and Saltelli chunks (:func:`pipeline.inference.uncertainty.evaluate_task`) as tasks of their
  own from inside the worker (``distributed.worker_client``) and gathers
  them in chunk order.
* **Schedulers.** An existing cluster by ``--scheduler ADDRESS`` (``make
  cohort`` starts a scheduler and workers on 127.0.0.1 with the dask command
  line, :mod:`pipeline.cluster`); its workers must see the same ``raw_ct/``
  and out-root paths, start in the submitting process's working folder
  (the specimens are found, and their files named, from it) and import the
  same ``pipeline`` code and package versions: every stage task checks them
  (:func:`worker_origin`) and fails its specimen otherwise. A
  ``LocalCluster`` on this machine without it (``--workers`` processes of
  one thread each: the figures' matplotlib state is per process), or
  ``--serial``: the same task functions one after the other, without Dask.
* **Paths.** The outputs name their files relative to the out-root
  (:func:`pipeline.core.files.recorded_path`; docs/design.md, "Paths in the
  outputs"), the table's manifest and failure messages too: a cohort on any
  out-root writes the bytes of ``make all``.
* **Determinism.** Every output is written by the same stage functions from
  the same inputs, BLAS on one thread as in every command
  (:func:`pipeline.core.threads.single_blas_thread`: a threaded matrix product sums in
  an order that depends on its threads, and Dask's workers have one); the UQ chunks are fixed slices whose random draws come
  from ``SeedSequence(seed).spawn`` child k (:mod:`pipeline.inference.sampling`) and are
  gathered in chunk order, so the bytes do not depend on the scheduler or
  on which task finished first (``tests/test_cohort.py``: a scheduler and
  two workers of the dask command line against the serial run).
* **Failures.** A stage refused as input at fault (a
  :class:`~pipeline.core.errors.UserError`) ends that specimen's chain with its
  one-line message; the other specimens go on. Any other exception is
  retried (``retries=``) and then reported the same way. A worker killed
  mid-task loses no finished result: every stage folder is built aside and
  swapped in whole (:func:`pipeline.core.files.write_stage`), a finished stage is
  a folder with its manifest, and the scheduler runs the lost task again.
* **Table.** ``OUT_ROOT/cohort/cohort.csv`` and ``cohort.md`` (and
  ``cohort.json``): per specimen the status, the body masses, f1-f3 with
  their 95 % intervals, the lever ratio with its interval and the physical
  check counts; then the cohort's statistics (n, mean, sd, min, max) of every
  number over the specimens that finished, **per species** (a guinea-pig and
  a human ear in one mean describe neither) and **without derived
  specimens**: a specimen whose ``specimen.toml`` generates it from another
  (``[generate] source``, e.g. openear-alpha-ct, the CT-like copy of
  openear-alpha) is the same ear again, shown in the table with what it
  derives from, never counted twice in a statistic.
"""

import functools
from pathlib import Path
import hashlib
import uuid

import numpy as np

from .core import files, progress, units
from .core.errors import UserError, blame, warnings_to_stderr
from .core.threads import single_blas_thread
from .core.specimen import load_specimen
from .core.specimen_files import MODULE_DATA, read_settings
from . import __version__

#: The stages in order: name -> module and whether a specimen without meshes runs it.
STAGES = ("generate", "01_ingest", "02_decimate", "03_repair", "04_layers", "05_inertia", "06_model", "uq", "07_check")
MESH_STAGES = ("01_ingest", "02_decimate", "03_repair", "04_layers", "05_inertia")
#: Retries of a task that raised something other than a UserError (and of a task lost with its worker).
RETRIES = 2


def specimen_stages(specimen, until=None):
    """The stages a specimen runs, in order (up to and including ``until``)."""
    has_meshes = specimen.section("model")["bodies"] == "stage-05"
    chosen = []
    for stage in STAGES:
        if stage == "generate":
            generate = specimen.section("generate")
            if not generate or all(path.is_file() for path in _generated_paths(specimen)):
                continue
        elif stage in MESH_STAGES and not has_meshes:
            continue
        chosen.append(stage)
        if stage == until:
            break
    return chosen


def _generated_paths(specimen):
    """The generated specimen's marker file (what make's rule for it targets, pipeline/core/specimen_files.py)."""
    generate = specimen.section("generate")
    return [specimen.root / generate.get("output", "generated") / f"{generate['command'].replace('-', '_')}.json"]


def _run_stage(stage, specimen, out_root, map_chunks=None):
    # lazy: a command imports only its own modules (docs/design.md, Import costs)
    from .stages import model, check, decimate, ingest, inertia, layers, repair, uq

    if stage == "generate":
        from .stages import sample_ct  # lazy: a command imports only its own modules (docs/design.md, Import costs)

        generate = specimen.section("generate")
        return sample_ct.run(specimen.root / generate["source"], specimen.root / generate["output"])
    runners = {
        "01_ingest": ingest.run_specimen,
        "02_decimate": decimate.run_specimen,
        "03_repair": repair.run_specimen,
        "04_layers": layers.run_specimen,
        "05_inertia": inertia.run_specimen,
        "06_model": model.run_specimen,
        "07_check": check.run_specimen,
    }
    if stage == "uq":
        return uq.run_specimen(specimen, out_root, map_chunks=map_chunks)
    return runners[stage](specimen, out_root)


def stage_task(stage, root, out_root, previous=None, use_dask=False, origin=None):
    """One stage of one specimen: ``{"specimen", "stage", "status", "error"}``.

    ``previous``: the result of the specimen's previous stage; after a
    failure the stage is skipped and the failure passed on. ``origin``: the
    submitting process's :func:`worker_origin`; a worker that differs (another
    working folder, other code or packages) fails the stage instead of writing other bytes.
    """
    name = Path(root).name
    if previous is not None and previous["status"] != "done":
        return {
            **previous,
            "stage": stage,
            "status": previous["status"] if previous["status"] == "failed" else "skipped",
        }
    progress.set_quiet(True)
    try:
        if origin is not None:
            _require_origin(origin)
        specimen = load_specimen(root)
        # As a command runs it: the same bytes on any worker, its warnings one line each on the worker's stderr, a
        # kernel's ValueError named as cli.main names it.
        with single_blas_thread(), warnings_to_stderr(), files.out_root_of_run(out_root), blame(root):
            _run_stage(stage, specimen, out_root, map_chunks=_dask_map if use_dask else None)
    except UserError as error:
        return {
            "specimen": name,
            "stage": stage,
            "status": "failed",
            "failed_stage": stage,
            "error": _error_text(error, out_root),
        }
    return {"specimen": name, "stage": stage, "status": "done", "error": None}


def _error_text(error, out_root):
    """A UserError's line with its file named as the outputs name files (relative to the out-root below it)."""
    if error.path is None:
        return str(error)
    with files.out_root_of_run(out_root):
        return f"{files.recorded_path(error.path)}: {error.message}"


@functools.cache  # once per process: the code it imported
def code_fingerprint():
    """sha256 of the imported ``pipeline`` package: every module and the seed's and species' tables, in name order."""
    package = Path(__file__).resolve().parent
    paths = set(package.rglob("*.py"))
    paths.update(p for globs in MODULE_DATA.values() for pattern in globs for p in package.glob(pattern) if p.is_file())
    digest = hashlib.sha256()
    for path in sorted(paths):
        digest.update(path.relative_to(package).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def worker_origin():
    """What a worker must share with the process that submits the cohort: the working folder, the code, the
    versions of Python and the packages a manifest records."""
    return {
        "cwd": str(Path.cwd().resolve()),
        "version": __version__,
        "code": code_fingerprint(),
        "versions": files.package_versions(),
    }


def _require_origin(origin):
    """Refuse to run a stage on a worker in another working folder or with other pipeline code (docs/uq.md)."""
    here = worker_origin()
    if here["cwd"] != origin["cwd"]:
        raise UserError(
            "worker",
            f"runs in {here['cwd']}, the cohort in {origin['cwd']}: start the workers in the "
            "cohort's working folder (the project folder; docs/uq.md, Cohorts on Dask)",
        )
    if here["code"] != origin["code"]:
        raise UserError(
            "worker",
            f"imports other pipeline code ({Path(__file__).resolve().parent}, version "
            f"{here['version']}) than the cohort (version {origin['version']}): give the "
            "workers the same package (PYTHONPATH or the same install)",
        )
    differ = [
        name
        for name in sorted(set(here["versions"]) | set(origin["versions"]))
        if here["versions"].get(name) != origin["versions"].get(name)
    ]
    if differ:
        name = differ[0]
        raise UserError(
            "worker",
            f"has {name} {here['versions'].get(name)}, the cohort {origin['versions'].get(name)} "
            f"({len(differ)} package(s) differ): give the workers the same environment "
            "(requirements.lock)",
        )


def _dask_map(function, arguments):
    """The UQ chunks as tasks of their own, gathered in order (called inside a worker task)."""
    from distributed import worker_client  # lazy: distributed (docs/design.md, Import costs)

    with worker_client() as client:
        evaluator = client.scatter(arguments[0][0], broadcast=False)
        futures = [
            client.submit(_chunk, function, evaluator, what, pure=False, retries=RETRIES) for _, what in arguments
        ]
        return client.gather(futures)


def _chunk(function, evaluator, what):
    """A UQ chunk on a worker, BLAS on one thread (as everywhere else)."""
    with single_blas_thread(), warnings_to_stderr():
        return function(evaluator, what)


def _serial(tasks):
    results = {}
    for key, (function, args) in tasks.items():
        args = tuple(results[a] if isinstance(a, _Ref) else a for a in args)
        try:
            results[key] = function(*args)
        except Exception as error:  # the scheduler's retries exhausted, as a report
            results[key] = _crash(key, error)
    return results


class _Ref(str):
    """The key of an earlier task used as an argument."""


def _crash(key, error):
    specimen, stage = key.split("/", 1)
    return {
        "specimen": specimen,
        "stage": stage,
        "status": "failed",
        "failed_stage": stage,
        "error": f"{type(error).__name__}: {' '.join(str(error).split())}",
    }


def task_graph(roots, out_root, until=None, use_dask=False):
    """Tasks ``"<specimen>/<stage>" -> (function, args)`` in a valid order; the last stage key per specimen."""
    tasks, last = {}, {}
    origin = worker_origin() if use_dask else None
    for root in roots:
        name = Path(root).name
        if name in last:
            raise UserError(root, f"specimen {name!r} is given twice")
        try:
            stages = specimen_stages(load_specimen(root), until)
        except UserError as error:
            key = f"{name}/load"
            tasks[key] = (_refused, (name, str(error)))
            last[name] = key
            continue
        previous = None
        for stage in stages:
            key = f"{name}/{stage}"
            tasks[key] = (stage_task, (stage, str(root), str(out_root), previous, use_dask, origin))
            previous = _Ref(key)
        last[name] = previous
    return tasks, last


def _refused(name, error):
    return {"specimen": name, "stage": "load", "status": "failed", "failed_stage": "load", "error": error}


#: Workers of a LocalCluster at most: each is a Python process of about 150 MB; 32 is 5 GB (docs/errors.md, Limits).
WORKERS_MAX = 32


def run_tasks(tasks, scheduler=None, workers=2, serial=False, processes=True):
    """Every task's result: in order without Dask, else on a Dask cluster (a LocalCluster by default).

    ``processes``: the LocalCluster's workers are processes of one thread
    (the default: matplotlib's style state is per process); False runs them
    as threads of this process (quicker to start, for the tests).
    """
    if serial:
        return _serial(tasks)
    from distributed import Client, LocalCluster  # lazy: distributed (docs/design.md, Import costs)

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=int(workers), threads_per_worker=1, processes=processes, dashboard_address=None
        )
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        futures = {}
        for key, (function, args) in tasks.items():
            args = tuple(futures[a] if isinstance(a, _Ref) else a for a in args)
            futures[key] = client.submit(
                function, *args, key=key.replace("/", "-") + "-" + _token(), pure=False, retries=RETRIES
            )
        results = {}
        for key, future in futures.items():
            try:
                results[key] = future.result()
            except Exception as error:
                results[key] = _crash(key, error)
        return results
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _token():
    return uuid.uuid4().hex[:8]


def run(roots, out_root="outputs", scheduler=None, workers=2, serial=False, table_dir=None, until=None, processes=True):
    """Run a cohort and write its table. Returns the cohort document (``cohort.json``).

    ``until``: the last stage to run (e.g. ``"uq"``); default every stage.
    """
    roots = [Path(r) for r in roots]
    if not roots:
        raise UserError(None, "no specimens: give raw_ct/<name> ...")
    if not 1 <= workers <= WORKERS_MAX:
        raise UserError(
            "--workers", f"must be from 1 to {WORKERS_MAX} (docs/errors.md, Limits: about 150 MB each), got {workers}"
        )
    if until is not None and until not in STAGES:
        raise UserError("--until", f"unknown stage {until!r}; stages: {', '.join(STAGES)}")
    tasks, last = task_graph(roots, out_root, until, use_dask=not serial)
    results = run_tasks(tasks, scheduler, workers, serial, processes)
    statuses = []
    for root in roots:
        name = root.name
        result = results[last[name]] if last[name] else {"status": "done", "error": None}
        statuses.append(
            {
                "specimen": name,
                "status": result["status"] if result["status"] != "skipped" else "failed",
                "failed_stage": result.get("failed_stage"),
                "error": result.get("error"),
            }
        )
    table_dir = Path(table_dir) if table_dir else Path(out_root) / "cohort"
    document = cohort_document(statuses, out_root, {root.name: specimen_origin(root) for root in roots})
    with files.out_root_of_run(out_root):  # the table's manifest names the specimens' files relative to the out-root
        write_table(table_dir, document, [Path(out_root) / s["specimen"] for s in statuses if s["status"] == "done"])
    document["table"] = files.display_path(table_dir / "cohort.md")
    return document


# --- the cohort table ----------------------------------------------------------------------------

COLUMNS = (
    "specimen",
    "species",
    "derived_from",
    "status",
    "verdict",
    "mic_mass_mg",
    "stapes_mass_mg",
    "f1_hz",
    "f1_low_hz",
    "f1_high_hz",
    "f2_hz",
    "f2_low_hz",
    "f2_high_hz",
    "f3_hz",
    "f3_low_hz",
    "f3_high_hz",
    "lever_ratio",
    "lever_low",
    "lever_high",
    "physical_pass",
    "physical_warn",
    "physical_fail",
    "physical_info",
)
NUMBERS = COLUMNS[5:]


def specimen_origin(root):
    """``(species, derived_from)`` of a specimen folder from its specimen.toml (None where it cannot be read)."""
    settings = read_settings(Path(root) / "specimen.toml")
    generator = settings.get("generate") if isinstance(settings.get("generate"), dict) else None
    source = generator.get("source") if generator else None
    species = settings.get("species", "human") if settings else None
    return (
        species if isinstance(species, str) else None,
        Path(source).name if isinstance(source, str) and source else None,
    )


def specimen_row(stage_root, status, origin=(None, None)):
    """One row of the cohort table from a specimen's stage folders (empty numbers where a stage is missing)."""
    stage_root = Path(stage_root)
    row = {column: None for column in COLUMNS}
    row.update(
        specimen=stage_root.name,
        species=origin[0],
        derived_from=origin[1],
        status=status["status"]
        if status["status"] == "done"
        else f"failed at {status['failed_stage']}: {status['error']}",
    )
    if status["status"] != "done":
        return row
    model_input = stage_root / "06_model" / "model_input.json"
    if model_input.is_file():
        bodies = files.read_json(model_input)["bodies"]
        row["mic_mass_mg"] = units.kg_to_mg(bodies["MIC"]["mass"])
        row["stapes_mass_mg"] = units.kg_to_mg(bodies["stapes"]["mass"])
    report = stage_root / "07_check" / "report.json"
    if report.is_file():
        document = files.read_json(report)
        for k, value in enumerate(document["first_three_frequencies_hz"], 1):
            row[f"f{k}_hz"] = value
        row["lever_ratio"] = document["lever_ratio"]
        verdict = document.get("credibility", {})
        row["verdict"] = (
            "suspect: " + verdict["reasons"][0] if verdict.get("status") == "suspect" else verdict.get("status")
        )
        physical = document["counts"]["physical validation"]
        for key in ("pass", "warn", "fail", "info"):
            row[f"physical_{key}"] = physical[key]
    from .stages import uq  # lazy: a command imports only its own modules (docs/design.md, Import costs)

    intervals = uq.report_intervals(stage_root)
    if intervals:
        for k in (1, 2, 3):
            entry = intervals["quantiles"][f"f{k}_hz"]
            row[f"f{k}_low_hz"], row[f"f{k}_high_hz"] = entry["2.5"], entry["97.5"]
        entry = intervals["quantiles"]["lever_ratio"]
        row["lever_low"], row["lever_high"] = entry["2.5"], entry["97.5"]
    return row


def cohort_statistics(rows):
    """Per number column: n, mean, sd (n - 1), min, max over the rows that have it."""
    statistics = {}
    for column in NUMBERS:
        values = np.array([r[column] for r in rows if r[column] is not None], dtype=float)
        statistics[column] = {
            "n": int(values.size),
            "mean": float(values.mean()) if values.size else None,
            "sd": float(values.std(ddof=1)) if values.size > 1 else None,
            "min": float(values.min()) if values.size else None,
            "max": float(values.max()) if values.size else None,
        }
    return statistics


def cohort_document(statuses, out_root, origins=None):
    """The cohort document: a row per specimen, and statistics per species over the independent ones.

    ``origins``: specimen name -> ``(species, derived_from)`` (:func:`specimen_origin`).
    """
    origins = origins or {}
    rows = [specimen_row(Path(out_root) / s["specimen"], s, origins.get(s["specimen"], (None, None))) for s in statuses]
    counted = [
        r
        for r, s in zip(rows, statuses)
        if s["status"] == "done" and r["derived_from"] is None and not str(r["verdict"] or "").startswith("suspect")
    ]
    species = sorted({r["species"] or "unknown" for r in counted})
    statistics = {
        name: cohort_statistics([r for r in counted if (r["species"] or "unknown") == name]) for name in species
    }
    return {
        "specimens": statuses,
        "rows": rows,
        "statistics": statistics,
        "not_counted": [r["specimen"] for r in rows if r["derived_from"] is not None],
        "suspect": [r["specimen"] for r in rows if str(r["verdict"] or "").startswith("suspect")],
        "failed": sum(s["status"] != "done" for s in statuses),
        "columns": list(COLUMNS),
        "units": {"mass": "mg", "frequency": "Hz", "intervals": "95 % (2.5-97.5 % quantiles of the uq stage)"},
    }


def _cell(value, digits=4):
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.{digits}g}" if not float(value).is_integer() or abs(value) < 1e4 else f"{value:.0f}"
    return str(value).replace("|", "/").replace(",", ";") if isinstance(value, str) else str(value)


def table_csv(document):
    lines = [",".join(COLUMNS)]
    for row in document["rows"]:
        lines.append(",".join(_csv(row[c]) for c in COLUMNS))
    lines.append("")
    lines.append("species,statistic," + ",".join(NUMBERS))
    for species, statistics in document["statistics"].items():
        for key in ("n", "mean", "sd", "min", "max"):
            lines.append(f"{species},{key}," + ",".join(_csv(statistics[c][key]) for c in NUMBERS))
    return "\n".join(lines) + "\n"


def _csv(value):
    if value is None:
        return ""
    if isinstance(value, str):
        return '"' + value.replace('"', '""') + '"'
    return repr(float(value)) if isinstance(value, float) else str(value)


def table_markdown(document):
    def interval(row, key, low, high, digits=4):
        if row[key] is None:
            return ""
        text = _cell(row[key], digits)
        if row[low] is not None:
            text += f" ({_cell(row[low], digits)}-{_cell(row[high], digits)})"
        return text

    lines = [
        "# Cohort",
        "",
        f"{len(document['rows'])} specimens, {document['failed']} failed. Frequencies and lever ratio with their "
        "95 % intervals (the uq stage's default budget); physical check counts pass / warn / fail (info).",
        "",
        "| specimen | species | status | MIC (mg) | stapes (mg) | f1 (Hz) | f2 (Hz) | f3 (Hz) | lever L1/L2 | physical |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in document["rows"]:
        physical = (
            ""
            if row["physical_pass"] is None
            else f"{row['physical_pass']} / {row['physical_warn']} / {row['physical_fail']} ({row['physical_info']})"
        )
        name = row["specimen"] + (f" (derived from {row['derived_from']})" if row["derived_from"] else "")
        lines.append(
            f"| {_cell(name)} | {_cell(row['species'])} | {_cell(row['status'])} | {_cell(row['mic_mass_mg'])} | "
            f"{_cell(row['stapes_mass_mg'])} | {interval(row, 'f1_hz', 'f1_low_hz', 'f1_high_hz')} | "
            f"{interval(row, 'f2_hz', 'f2_low_hz', 'f2_high_hz')} | "
            f"{interval(row, 'f3_hz', 'f3_low_hz', 'f3_high_hz')} | "
            f"{interval(row, 'lever_ratio', 'lever_low', 'lever_high')} | {physical} |"
        )
    for species, statistics in document["statistics"].items():
        lines += [
            "",
            f"## Cohort statistics: {species} (independent specimens that finished)",
            "",
            "| quantity | n | mean | sd | min | max |",
            "|---|---|---|---|---|---|",
        ]
        for column in NUMBERS:
            s = statistics[column]
            lines.append(
                f"| {column} | {s['n']} | {_cell(s['mean'])} | {_cell(s['sd'])} | {_cell(s['min'])} | "
                f"{_cell(s['max'])} |"
            )
    if document["not_counted"]:
        lines += [
            "",
            "Not counted in the statistics (derived from another specimen of the cohort or elsewhere): "
            + ", ".join(document["not_counted"])
            + ".",
        ]
    if document.get("suspect"):
        lines += [
            "",
            "Listed but not counted in the statistics, SUSPECT (their check report's first line says why): "
            + ", ".join(document["suspect"])
            + ".",
        ]
    return "\n".join(lines) + "\n"


def write_table(table_dir, document, stage_roots):
    """``cohort.json``, ``cohort.csv``, ``cohort.md`` (built aside, with a manifest)."""
    inputs = []
    for root in stage_roots:
        for relative in ("06_model/model_input.json", "07_check/report.json", "uq/uq.json"):
            if (root / relative).is_file():
                inputs.append(root / relative)

    def write(tmp):
        files.write_json_atomic(tmp / "cohort.json", {k: v for k, v in document.items() if k != "table"})
        files.write_text_atomic(tmp / "cohort.csv", table_csv(document))
        files.write_text_atomic(tmp / "cohort.md", table_markdown(document))

    files.write_stage(table_dir, "cohort", inputs, {"specimens": [s["specimen"] for s in document["specimens"]]}, write)


def add_arguments(parser):
    """Declare the arguments of ``python -m pipeline cohort`` on its parser (:func:`pipeline.cli.build_parser`)."""
    parser.add_argument("specimens", nargs="+", type=Path, metavar="SPECIMEN", help="specimen folders raw_ct/<name>")
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler (tcp://host:8786); default a LocalCluster on this machine",
    )
    parser.add_argument("--workers", type=int, default=2, help="workers of the LocalCluster (default 2)")
    parser.add_argument("--serial", action="store_true", help="no Dask: run the same tasks one after the other")
    parser.add_argument("--out-root", type=Path, default=Path("outputs"), help="outputs root of the specimens' stages")
    parser.add_argument("--until", metavar="STAGE", help="the last stage to run (e.g. uq, 06_model); default 07_check")
    parser.add_argument(
        "--table", type=Path, metavar="DIR", help="folder of the cohort table (default OUT_ROOT/cohort)"
    )
    parser.add_argument("--json", action="store_true", help="print the cohort document as one JSON document")
