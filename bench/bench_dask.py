"""`--executor dask://` with 2 local workers against local processes: the same campaign and tuning study.

Starts a Dask distributed scheduler and two single-threaded workers as
separate processes on loopback (free ports), then runs, each as a `python -m
hil` process, side by side:

- `hil campaign` of 13 trials x {pid, mellinger, lee} ``--no-plots``:
  ``--jobs 2`` (baseline) and ``--executor dask://...``;
- `hil tune --controller pid --budget B`: ``--jobs 2`` and on Dask.

Reported: wall time of each and the Dask/local ratio. Target:
Dask within 20 % of local processes. The scheduler and workers are started
before timing (a lab keeps them running), so their start-up is not counted;
the workers' first kernel loads are.
Usage: ``python -m bench dask [--budget=B]`` (default 200).
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bench

TARGET_RATIO = 1.2


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wall(cmd: list[str]) -> tuple[float, int]:
    start = time.perf_counter()
    rc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
    return time.perf_counter() - start, rc


def _cluster(port: int, logs: Path) -> list[subprocess.Popen]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (os.getcwd(), os.environ.get("PYTHONPATH")) if p)}

    def start(args: list[str], name: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", *args], stdout=open(logs / name, "w"), stderr=subprocess.STDOUT,
                                env=env)

    procs = [start(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port),
                    "--dashboard-address", ":0", "--no-show"], "scheduler.log")]
    procs += [start(["distributed.cli.dask_worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1", "--no-nanny",
                     "--host", "127.0.0.1", "--dashboard-address", ":0"], f"worker{i}.log") for i in range(2)]
    from distributed import Client

    with Client(f"tcp://127.0.0.1:{port}", timeout=60) as c:
        c.wait_for_workers(2, timeout=120)
    return procs


def main(argv: list[str]) -> None:
    """Print the Dask benchmark: local processes vs 2 Dask workers, campaign and tune."""
    from bench.bench_tune import _arg

    budget = _arg(argv, "--budget", 200)
    hil = [sys.executable, "-m", "hil"]
    with tempfile.TemporaryDirectory(prefix="bench-dask-") as tmp:
        root = Path(tmp)
        port = _free_port()
        procs = _cluster(port, root)
        url = f"dask://127.0.0.1:{port}"
        try:
            camp = [*hil, "campaign", "--controllers", "pid,mellinger,lee", "--no-plots"]
            tune = [*hil, "tune", "--controller", "pid", "--budget", str(budget), "--seed", "1"]
            _wall([*camp, "S9-T2", "--executor", url, "--out", str(root / "warm")])  # the workers load the kernels
            rows = [("campaign 39 runs --no-plots", _wall([*camp, "--jobs", "2", "--out", str(root / "cl")]),
                     _wall([*camp, "--executor", url, "--out", str(root / "cd")])),
                    (f"tune {budget} evaluations", _wall([*tune, "--jobs", "2", "-o", str(root / "tl.toml")]),
                     _wall([*tune, "--executor", url, "-o", str(root / "td.toml")]))]
            pairs = [(root / "tl.toml", root / "td.toml"), (root / "cl" / "mse.md", root / "cd" / "mse.md")]
            same = all(a.is_file() and b.is_file() and a.read_text() == b.read_text() for a, b in pairs)
        finally:
            for p in procs[1:]:
                p.kill()
            procs[0].terminate()
            procs[0].wait(timeout=10)
    print("local processes (--jobs 2) vs Dask distributed (scheduler + 2 single-threaded workers on loopback)")
    print(f"{'':<30} {'local [s]':>10} {'dask [s]':>10} {'ratio':>8} {'target':>8}")
    ok = True
    for label, (lw, lrc), (dw, drc) in rows:
        ok = bench.target(f"dask/local wall, {label}", dw / lw, TARGET_RATIO, higher_is_better=False) and ok
        ok = ok and lrc == drc == 0
        print(f"{label:<30} {lw:>10.2f} {dw:>10.2f} {dw / lw:>7.2f}x {f'<= {TARGET_RATIO}x':>8}")
    print(f"results identical (mse.md, GAINS.toml): {same}; exit codes {[r[1] for row in rows for r in row[1:]]}; "
          f"target {'met' if ok else 'NOT met'}")
    print(f"(machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; other work on it skews the figures)")
