"""`hil campaign` of all 13 bundled trials x {pid, mellinger}: wall time and peak memory, --jobs 1 vs --jobs N.

Each configuration runs as its own `python -m hil campaign` process, as a
user runs it (imports, numba cache loads, plots, tables included). Before
timing, one short campaign warms numba's on-disk cache so neither side pays
compilation. Reported per configuration:

- wall time of the whole command (s);
- peak memory of the process tree, sampled every 20 ms from /proc: the sum
  of the PSS (proportional set size, /proc/PID/smaps_rollup) of the campaign
  process and all its descendants -- what the machine must hold at once,
  with the pages forked workers share with their parent counted once -- and
  the plain RSS sum, which counts those shared pages once per process (an
  upper bound);
- the largest single process (``ru_maxrss`` from wait4).

Targets (issue 3): wall < 15 s on this 2-core machine, peak memory < 500 MB.
Usage: ``python -m bench campaign [--jobs N]`` (default N: the cores).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import bench

TARGET_WALL_S = 15.0
TARGET_MEM_MB = 500.0
_PAGE = os.sysconf("SC_PAGE_SIZE")


def _pss_bytes(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _tree_memory(root: int) -> tuple[int, int]:
    """Return (summed PSS, summed RSS) of ``root`` and its live descendants in bytes, from /proc."""
    parent: dict[int, int] = {}
    rss: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                stat = fh.read()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        pid = int(entry)
        parent[pid] = int(fields[1])
        rss[pid] = int(fields[21]) * _PAGE
    pss_total, rss_total, stack = 0, 0, [root]
    children: dict[int, list[int]] = {}
    for pid, ppid in parent.items():
        children.setdefault(ppid, []).append(pid)
    while stack:
        pid = stack.pop()
        rss_total += rss.get(pid, 0)
        pss_total += _pss_bytes(pid)
        stack.extend(children.get(pid, ()))
    return pss_total, rss_total


def run_campaign(jobs: int, out: Path) -> dict[str, float]:
    """Run one full campaign with ``--jobs jobs``; return wall_s, pss_peak_mb, rss_peak_mb, max_rss_mb, rc."""
    cmd = [sys.executable, "-m", "hil", "campaign", "--controllers", "pid,mellinger", "--jobs", str(jobs),
           "--out", str(out)]
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    peak = [0, 0]
    done = threading.Event()

    def sample() -> None:
        while not done.is_set():
            pss, rss = _tree_memory(proc.pid)
            peak[0], peak[1] = max(peak[0], pss), max(peak[1], rss)
            done.wait(0.02)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    done.set()
    sampler.join()
    return {"wall_s": wall, "pss_peak_mb": peak[0] / 1e6, "rss_peak_mb": peak[1] / 1e6, "max_rss_mb": usage.ru_maxrss / 1e3,
            "rc": float(proc.returncode)}


def main(argv: list[str]) -> None:
    """Print the campaign benchmark table: --jobs 1 (baseline) and --jobs N side by side."""
    jobs = len(os.sched_getaffinity(0))
    if "--jobs" in argv:
        jobs = int(argv[argv.index("--jobs") + 1])
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        root = Path(tmp)
        subprocess.run([sys.executable, "-m", "hil", "campaign", "S9-T2", "--jobs", "1", "--out", str(root / "warm")],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        base = run_campaign(1, root / "j1")
        par = run_campaign(jobs, root / f"j{jobs}")
    print("hil campaign: 13 bundled trials x {pid, mellinger} = 26 runs (plots and tables included)")
    print(f"{'':<30} {'--jobs 1':>10} {f'--jobs {jobs}':>10} {'ratio':>8} {'target':>10}")
    rows = [
        ("wall time [s]", "wall_s", f"< {TARGET_WALL_S:.0f}"),
        ("peak memory, tree PSS [MB]", "pss_peak_mb", f"< {TARGET_MEM_MB:.0f}"),
        ("tree RSS sum [MB] (upper)", "rss_peak_mb", ""),
        ("largest process RSS [MB]", "max_rss_mb", ""),
    ]
    for label, key, target in rows:
        ratio = par[key] / base[key] if base[key] else float("nan")
        print(f"{label:<30} {base[key]:>10.2f} {par[key]:>10.2f} {ratio:>7.2f}x {target:>10}")
    ok_wall = bench.target(f"campaign wall time --jobs {jobs} [s]", par["wall_s"], TARGET_WALL_S, higher_is_better=False)
    ok_mem = bench.target(f"campaign peak PSS --jobs {jobs} [MB]", par["pss_peak_mb"], TARGET_MEM_MB,
                          higher_is_better=False)
    ok = ok_wall and ok_mem
    print(f"speed-up --jobs {jobs} over --jobs 1: {base['wall_s'] / par['wall_s']:.2f}x; "
          f"exit codes {int(base['rc'])}/{int(par['rc'])}; targets {'met' if ok else 'NOT met'} at --jobs {jobs}")
    print(f"(machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; other work on it skews the figures)")
