"""A Dask scheduler and workers on the loopback interface, started with distributed's ``dask`` CLI and always stopped.

``python -m pipeline.cluster [--workers N] -- COMMAND ...`` (``make cohort``;
:func:`loopback_cluster` in ``tests/test_cohort.py`` and
``benchmarks/bench_cohort_workers.py``):

* starts ``dask scheduler --host 127.0.0.1 --port 0``: the system gives it a
  free port, and the scheduler writes the address it bound to its
  ``--scheduler-file`` (no port is guessed, so none can be taken in between);
* starts N ``dask worker ADDRESS --nthreads 1 --host 127.0.0.1`` (their ports
  free ones too), each in this process's working folder and with
  ``PYTHONPATH`` leading first to the ``pipeline`` package this process
  imports: the workers run the same code on the same relative paths
  (:func:`pipeline.cohort.worker_origin` checks both in every stage task);
* waits until the N workers are connected, then runs COMMAND with
  ``{scheduler}`` replaced by the address (``tcp://127.0.0.1:PORT``);
* stops every process it started, whatever happened (COMMAND failed, the
  cluster did not come up, Ctrl-C, SIGTERM): SIGTERM to each one's process
  group (a worker's nanny and its worker process), SIGKILL after
  :data:`STOP_GRACE_S`. Should this process itself be killed with SIGKILL,
  the scheduler closes after :data:`IDLE_TIMEOUT` without a task and the
  workers with it.

The exit status is COMMAND's; the cluster's own failures are one line on
stderr (status 1), naming the log kept for it. Each process logs to its
own file in a temporary folder, removed at the end (kept when the cluster
failed to start).
"""

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
import shutil
import argparse

#: Seconds the scheduler and the workers have to come up.
START_TIMEOUT_S = 120.0
#: Seconds between SIGTERM and SIGKILL when stopping.
STOP_GRACE_S = 15.0
#: The scheduler closes after this long without any task (only matters if this process was SIGKILLed).
IDLE_TIMEOUT = "30 minutes"
LOOPBACK = "127.0.0.1"


class ClusterError(RuntimeError):
    """The scheduler or a worker did not start; ``str()`` is one line."""


class LoopbackCluster:
    """What :func:`loopback_cluster` yields: ``address``, ``processes`` (the started ``Popen``), ``log_dir``."""

    def __init__(self, address, processes, log_dir):
        self.address, self.processes, self.log_dir = address, processes, Path(log_dir)

    @property
    def pids(self):
        """The ids of the processes started (the scheduler's first); their children are in their process groups."""
        return [process.pid for process in self.processes]


def _dask(*arguments):
    """distributed's ``dask`` command line, run by this interpreter (``python -m dask`` is the ``dask`` script)."""
    return [sys.executable, "-m", "dask", *arguments]


def worker_environment(environment=None):
    """``environment`` (default ``os.environ``) with ``PYTHONPATH`` leading to the imported ``pipeline`` package."""
    environment = dict(os.environ if environment is None else environment)
    package_parent = str(Path(__file__).resolve().parent.parent)
    rest = [p for p in environment.get("PYTHONPATH", "").split(os.pathsep) if p and p != package_parent]
    environment["PYTHONPATH"] = os.pathsep.join([package_parent, *rest])
    return environment


def _start(command, log_path):
    with open(log_path, "wb") as log:
        return subprocess.Popen(
            command,
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=worker_environment(),
            cwd=Path.cwd(),
            start_new_session=True,
        )


def _last_line(log_path):
    try:
        lines = [line.strip() for line in Path(log_path).read_text(errors="replace").splitlines() if line.strip()]
    except OSError:
        return "no log"
    return lines[-1] if lines else "nothing logged"


def _require_running(processes, logs):
    for process, log in zip(processes, logs):
        if process.poll() is not None:
            raise ClusterError(
                f"{Path(log).stem} exited with status {process.returncode} ({_last_line(log)}; log {log})"
            )


def _wait_for_address(scheduler_file, processes, logs, deadline):
    while True:
        _require_running(processes, logs)
        try:
            return json.loads(Path(scheduler_file).read_text())["address"]
        except (OSError, ValueError, KeyError):
            pass
        if time.monotonic() > deadline:
            raise ClusterError(f"the dask scheduler wrote no address in {START_TIMEOUT_S:g} s (log {logs[0]})")
        time.sleep(0.1)


def _wait_for_workers(address, count, processes, logs, deadline):
    from distributed import Client  # lazy: distributed (docs/design.md, Import costs)

    with Client(address, timeout=max(1.0, deadline - time.monotonic())) as client:
        while len(client.scheduler_info(n_workers=-1)["workers"]) < count:
            _require_running(processes, logs)
            if time.monotonic() > deadline:
                raise ClusterError(
                    f"{len(client.scheduler_info(n_workers=-1)['workers'])} of {count} dask workers "
                    f"connected in {START_TIMEOUT_S:g} s (logs in {Path(logs[0]).parent})"
                )
            time.sleep(0.1)


def _signal_group(process, signal_number):
    """``signal_number`` to the process group ``process`` leads (start_new_session: its id is the process's)."""
    try:
        os.killpg(process.pid, signal_number)
    except (ProcessLookupError, PermissionError):
        pass


def stop(processes, grace_s=STOP_GRACE_S):
    """Stop the started processes and their groups: the workers first, SIGTERM, then SIGKILL after ``grace_s``."""
    for process in reversed(processes):
        _signal_group(process, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for process in reversed(processes):
        try:
            process.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for process in reversed(processes):
        _signal_group(process, signal.SIGKILL)  # what is left of the group: a worker process after its nanny
        process.wait()
    # SIGKILL is delivered, not yet done: return when no member of the groups is left (a few ms; at most grace_s).
    deadline = time.monotonic() + grace_s
    for process in processes:
        while time.monotonic() < deadline:
            try:
                os.killpg(process.pid, 0)
            except (ProcessLookupError, PermissionError):
                break
            time.sleep(0.02)


@contextlib.contextmanager
def loopback_cluster(workers=2):
    """A scheduler and ``workers`` workers of one thread on 127.0.0.1 while inside; stopped on leaving, always."""
    if not 1 <= int(workers) <= 32:
        raise ValueError(f"workers must be from 1 to 32, got {workers}")
    log_dir = Path(tempfile.mkdtemp(prefix="pipeline-dask-"))
    processes, logs, failed = [], [], True
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        scheduler_file = log_dir / "scheduler.json"
        logs.append(log_dir / "scheduler.log")
        processes.append(
            _start(
                _dask(
                    "scheduler",
                    "--host",
                    LOOPBACK,
                    "--port",
                    "0",
                    "--no-dashboard",
                    "--scheduler-file",
                    str(scheduler_file),
                    "--idle-timeout",
                    IDLE_TIMEOUT,
                ),
                logs[-1],
            )
        )
        address = _wait_for_address(scheduler_file, processes, logs, deadline)
        for k in range(int(workers)):
            logs.append(log_dir / f"worker-{k}.log")
            processes.append(
                _start(
                    _dask(
                        "worker",
                        address,
                        "--nthreads",
                        "1",
                        "--host",
                        LOOPBACK,
                        "--no-dashboard",
                        "--name",
                        f"worker-{k}",
                        "--local-directory",
                        str(log_dir / f"worker-{k}"),
                    ),
                    logs[-1],
                )
            )
        _wait_for_workers(address, int(workers), processes, logs, deadline)
        failed = False
        yield LoopbackCluster(address, processes, log_dir)
    finally:
        stop(processes)
        if not failed:
            shutil.rmtree(log_dir, ignore_errors=True)


def _raise_exit(signal_number, frame):
    raise SystemExit(128 + signal_number)


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="python -m pipeline.cluster",
        description="run COMMAND with a dask scheduler and workers on 127.0.0.1 "
        "({scheduler} in COMMAND is their address), then stop them",
    )
    parser.add_argument("--workers", type=int, default=2, help="dask worker processes of one thread (default 2)")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND ... ({scheduler}: the address)")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error(
            "give the command after --, e.g. -- python -m pipeline cohort raw_ct/gp-seed --scheduler {scheduler}"
        )
    if not 1 <= args.workers <= 32:
        parser.error(f"--workers must be from 1 to 32, got {args.workers}")
    for signal_number in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signal_number, _raise_exit)  # so that the cluster is stopped (the finally of loopback_cluster)
    try:
        with loopback_cluster(args.workers) as cluster:
            command = [part.replace("{scheduler}", cluster.address) for part in command]
            return subprocess.run(command, check=False).returncode  # COMMAND's status is this one's
    except ClusterError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
