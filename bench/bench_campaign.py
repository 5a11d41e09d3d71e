"""`hil campaign` of all 13 bundled trials x {pid, mellinger, lee}: wall time and peak memory, with and without plots.

Each configuration runs as its own `python -m hil campaign` process, as a
user runs it (imports, numba cache loads, tables included). Before timing,
one short campaign warms numba's on-disk cache so no side pays compilation.
Side by side, in one run:

- baseline: ``--jobs 1`` with plots (each run's three figures and the
  per-trial comparison);
- ``--jobs N`` with plots;
- ``--jobs N --no-plots`` (tables only).

Reported per configuration: wall time of the whole command (s); CPU time of
the process tree (s, user + system, from wait4: on a shared machine the
figure that other work skews least); peak memory of the process tree,
sampled every 20 ms from /proc (summed PSS, forked workers' shared pages
counted once); the largest single process (``ru_maxrss``).

Targets: ``--no-plots`` wall < 2 s on 2 cores; with plots wall
< 15 s and peak memory < 500 MB.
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

TARGET_NO_PLOTS_S = 2.0
TARGET_WALL_S = 15.0
TARGET_MEM_MB = 500.0
CONTROLLERS = "pid,mellinger,lee"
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


def run_campaign(jobs: int, out: Path, plots: bool = True) -> dict[str, float]:
    """Run one full campaign; return wall_s, cpu_s, pss_peak_mb, rss_peak_mb, max_rss_mb, rc."""
    cmd = [sys.executable, "-m", "hil", "campaign", "--controllers", CONTROLLERS, "--jobs", str(jobs),
           "--out", str(out)] + ([] if plots else ["--no-plots"])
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
    # wait4's rusage covers the process and the children it waited for (the pool's workers)
    return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime, "pss_peak_mb": peak[0] / 1e6,
            "rss_peak_mb": peak[1] / 1e6, "max_rss_mb": usage.ru_maxrss / 1e3, "rc": float(proc.returncode)}


def main(argv: list[str]) -> None:
    """Print the campaign benchmark table: --jobs 1 with plots (baseline), --jobs N with and without plots."""
    jobs = len(os.sched_getaffinity(0))
    if "--jobs" in argv:
        jobs = int(argv[argv.index("--jobs") + 1])
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        root = Path(tmp)
        subprocess.run([sys.executable, "-m", "hil", "campaign", "S9-T2", "--controllers", CONTROLLERS, "--jobs", "1",
                        "--out", str(root / "warm")], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        runs = {"base": run_campaign(1, root / "j1"), "plots": run_campaign(jobs, root / "jn"),
                "bare": run_campaign(jobs, root / "bare", plots=False)}
    print(f"hil campaign: 13 bundled trials x {{{CONTROLLERS.replace(',', ', ')}}} = 39 runs")
    heads = ("--jobs 1 plots", f"--jobs {jobs} plots", f"--jobs {jobs} --no-plots")
    print(f"{'':<28} {heads[0]:>15} {heads[1]:>15} {heads[2]:>19}")
    rows = [("wall time [s]", "wall_s"), ("CPU time, tree [s]", "cpu_s"), ("peak memory, tree PSS [MB]", "pss_peak_mb"),
            ("tree RSS sum [MB] (upper)", "rss_peak_mb"), ("largest process RSS [MB]", "max_rss_mb")]
    for label, key in rows:
        b, p, n = (runs[k][key] for k in ("base", "plots", "bare"))
        print(f"{label:<28} {b:>15.2f} {p:>15.2f} {n:>19.2f}")
    bare, plots = runs["bare"], runs["plots"]
    ok_bare = bench.target("campaign 39 runs --no-plots wall [s]", bare["wall_s"], TARGET_NO_PLOTS_S,
                           higher_is_better=False)
    bench.target(f"campaign wall time --jobs {jobs} [s]", plots["wall_s"], TARGET_WALL_S, higher_is_better=False)
    bench.target(f"campaign peak PSS --jobs {jobs} [MB]", plots["pss_peak_mb"], TARGET_MEM_MB, higher_is_better=False)
    print(f"--no-plots: {bare['wall_s']:.2f} s wall (target < {TARGET_NO_PLOTS_S:.0f} s: "
          f"{'met' if ok_bare else 'NOT met'}), "
          f"{runs['base']['wall_s'] / bare['wall_s']:.1f}x faster than the baseline; with plots at --jobs {jobs}: "
          f"{plots['wall_s']:.2f} s (target < {TARGET_WALL_S:.0f} s), {plots['pss_peak_mb']:.0f} MB "
          f"(target < {TARGET_MEM_MB:.0f}); exit codes {[int(r['rc']) for r in runs.values()]}")
    print(f"(machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; other work on it skews the "
          f"wall figures, less the CPU ones)")
