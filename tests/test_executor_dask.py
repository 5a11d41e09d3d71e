"""`--executor dask://`: a real Dask scheduler and two workers (separate processes on loopback) give the same
results as local processes, and a worker killed mid-run loses no result."""

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from hil.batch.executor import DaskExecutor, LocalExecutor, WorkerError, open_executor, parse_executor
from hil.batch.tune_eval import TrialSet, evaluate_one
from hil.cli import main
from trajectories.errors import InputError

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parent.parent
TRIALS = ["S9-T2", "S7-T2"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(args, log):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", *args], stdout=log, stderr=subprocess.STDOUT, env=env,
                            cwd=str(ROOT))


def _wait_workers(address, n, timeout=60.0):
    from distributed import Client

    with Client(address, timeout=timeout) as c:
        c.wait_for_workers(n, timeout=timeout)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two single-threaded workers (no nanny: a killed worker stays dead), on loopback."""
    logs = tmp_path_factory.mktemp("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [_start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
                     "--dashboard-address", ":0", "--no-show"], open(logs / "scheduler.log", "w"))]
    try:
        workers = [_start(["distributed.cli.dask_worker", address, "--nthreads", "1", "--no-nanny",
                           "--host", "127.0.0.1", "--dashboard-address", ":0", "--name", f"w{i}"],
                          open(logs / f"worker{i}.log", "w")) for i in range(2)]
        procs += workers
        _wait_workers(address, 2)
        yield {"url": f"dask://127.0.0.1:{port}", "address": address, "workers": workers}
    finally:
        for p in procs[1:]:
            p.kill()  # workers: nothing of theirs to keep
        procs[0].terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()


def _summary_without_timing(path):
    lines = path.read_text().splitlines()
    cols = lines[0].split(",")
    drop = {cols.index("sim_wall_s"), cols.index("run_dir")}
    return [[v for k, v in enumerate(line.split(",")) if k not in drop] for line in lines]


def test_campaign_on_dask_gives_the_same_tables_and_run_directories_as_local(cluster, tmp_path, capsys):
    local, dask = tmp_path / "local", tmp_path / "dask"
    args = ["campaign", *TRIALS, "--controllers", "pid,lee", "--no-plots"]  # figures: the same path, slower
    assert main([*args, "--jobs", "2", "--out", str(local)]) == 0
    assert main([*args, "--executor", cluster["url"], "--out", str(dask)]) == 0
    assert f"on dask {cluster['address']}" in capsys.readouterr().out
    for name in ("mse.md", "dtw.md"):
        assert (dask / name).read_text() == (local / name).read_text()
    assert _summary_without_timing(dask / "summary.csv") == _summary_without_timing(local / "summary.csv")
    for run in ("S9-T2-pid", "S7-T2-lee"):  # the workers' files came back to this machine's disk
        for f in ("flight.csv", "metrics.json", "report.md"):
            assert (dask / run / f).read_bytes() == (local / run / f).read_bytes()


def test_tune_on_dask_is_the_same_study_as_local(cluster, tmp_path, capsys):
    args = ["tune", *TRIALS, "--controller", "mellinger", "--budget", "10", "--batch", "5", "--window", "4",
            "--seed", "7"]
    assert main([*args, "--jobs", "2", "-o", str(tmp_path / "local.toml")]) == 0
    assert main([*args, "--executor", cluster["url"], "-o", str(tmp_path / "dask.toml")]) == 0
    assert (tmp_path / "dask.toml").read_text() == (tmp_path / "local.toml").read_text()
    assert (tmp_path / "dask-tune" / "trials.csv").read_text() == (tmp_path / "local-tune" / "trials.csv").read_text()


def test_an_unreachable_scheduler_is_one_error_line_and_exit_2(tmp_path):
    port = _free_port()
    proc = subprocess.run([sys.executable, "-m", "hil", "campaign", "S9-T2", "--controllers", "pid", "--executor",
                           f"dask://127.0.0.1:{port}", "--out", str(tmp_path / "c")],
                          capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("error: --executor dask://127.0.0.1:") and proc.stderr.count("\n") == 1


@pytest.mark.parametrize("spec", ["dask://", "dask://host", "dask://host:0", "spark://h:1", "tcp://h:1"])
def test_malformed_executor_specs_are_refused(spec):
    with pytest.raises(InputError, match="--executor"):
        parse_executor(spec)


def test_a_worker_killed_mid_run_loses_no_result(cluster):
    """Kill one of the two workers as soon as the first result is in: its running and queued tasks are rerun."""
    ts = TrialSet(tuple(TRIALS), "pid", False, None, 6.0, 0.5, 0.01)
    items = [(ts, "mse", (("CF_PID_XY_KP", 1.0 + 0.25 * k),), ()) for k in range(12)]
    with LocalExecutor(jobs=1) as local:
        expected = local.map(evaluate_one, items)
    victim = cluster["workers"][1]
    killed = []

    def kill_once(index, result):
        if not killed:
            os.kill(victim.pid, signal.SIGKILL)
            killed.append(index)

    with open_executor(cluster["url"]) as ex:
        assert isinstance(ex, DaskExecutor) and ex.workers == 2
        got = ex.map(evaluate_one, items, chunk=1, on_result=kill_once)
    assert victim.wait(timeout=10) == -signal.SIGKILL and killed
    assert not any(isinstance(g, WorkerError) for g in got)
    assert got == expected  # every result, identical to the local run
