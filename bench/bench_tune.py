"""`hil tune` of the 13 bundled trials: evaluations per second, against evaluating gain sets with `hil campaign`.

An evaluation is one gain set flown over the whole trial set. Side by side,
in one run:

- baseline: what one evaluation costs without `hil tune` -- a fresh
  ``hil campaign --controllers pid --no-plots --jobs N --gains G.toml``
  process per gain set (imports, kernel loads, guard, run directories,
  every score), timed once and multiplied out to the budget;
- `hil tune --controller pid --budget B --jobs N`: the search proper (each
  trial's first 15 s after 0.5 s hover, plus a 3 s hover-step check: one
  evaluation ~ 0.16 M physics ticks), warm worker processes reused for
  every batch, then the whole-trial validation of the best and the defaults.

Reported: wall time, CPU time of the process tree (user + system, wait4;
less skewed by other work on a shared machine than the wall time), and the
projection to 1,000 evaluations. Target: 1,000 evaluations under
60 s on 2 cores.
Usage: ``python -m bench tune [--budget=B] [--jobs=N]`` (default 1000, the cores).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bench

TARGET_S = 60.0
TARGET_EVALS = 1000


def _timed(cmd: list[str], stdout: Path | None = None) -> tuple[float, float, int]:
    start = time.perf_counter()
    with open(stdout or os.devnull, "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.DEVNULL)
        _, status, usage = os.wait4(proc.pid, 0)
    return time.perf_counter() - start, usage.ru_utime + usage.ru_stime, os.waitstatus_to_exitcode(status)


def _arg(argv: list[str], name: str, default: int) -> int:
    """Return ``--name=N`` (as `python -m bench` passes options) or ``--name N`` from ``argv``."""
    for k, a in enumerate(argv):
        if a.startswith(name + "="):
            return int(a.split("=", 1)[1])
        if a == name and k + 1 < len(argv):
            return int(argv[k + 1])
    return default


def main(argv: list[str]) -> None:
    """Print the tuning benchmark: campaign-per-evaluation baseline vs `hil tune`."""
    budget = _arg(argv, "--budget", TARGET_EVALS)
    jobs = _arg(argv, "--jobs", len(os.sched_getaffinity(0)))
    hil = [sys.executable, "-m", "hil"]
    with tempfile.TemporaryDirectory(prefix="bench-tune-") as tmp:
        root = Path(tmp)
        gains = root / "g.toml"
        gains.write_text('[pid]\n"posCtlPid.xKp" = 2.5\n"posCtlPid.yKp" = 2.5\n')
        subprocess.run([*hil, "campaign", "S9-T2", "--controllers", "pid", "--no-plots", "--out", str(root / "warm")],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        b_wall, b_cpu, b_rc = _timed([*hil, "campaign", "--controllers", "pid", "--no-plots", "--jobs", str(jobs),
                                      "--gains", str(gains), "--out", str(root / "base")])
        t_wall, t_cpu, t_rc = _timed([*hil, "tune", "--controller", "pid", "--budget", str(budget), "--jobs", str(jobs),
                                      "--seed", "1", "-o", str(root / "best.toml")], stdout=root / "tune.txt")
        summary = (root / "tune.txt").read_text()
    scale = TARGET_EVALS / budget
    print(f"hil tune: pid over the 13 bundled trials, {budget} evaluations on {jobs} processes")
    print(f"{'':<34} {'campaign per eval':>18} {'hil tune':>12} {'ratio':>8}")
    rows = [("wall per evaluation [ms]", b_wall * 1e3, t_wall / budget * 1e3),
            ("CPU per evaluation [ms]", b_cpu * 1e3, t_cpu / budget * 1e3),
            (f"wall for {TARGET_EVALS} evaluations [s]", b_wall * TARGET_EVALS, t_wall * scale),
            (f"CPU for {TARGET_EVALS} evaluations [s]", b_cpu * TARGET_EVALS, t_cpu * scale)]
    for label, b, t in rows:
        print(f"{label:<34} {b:>18.1f} {t:>12.1f} {b / t:>7.1f}x")
    ideal = t_cpu * scale / jobs
    bench.target(f"tune {TARGET_EVALS} evaluations wall [s]", t_wall * scale, TARGET_S, higher_is_better=False)
    print(f"{TARGET_EVALS} evaluations: {t_wall * scale:.1f} s wall (target < {TARGET_S:.0f} s: "
          f"{'met' if t_wall * scale < TARGET_S else 'NOT met'}); CPU / {jobs} cores = {ideal:.1f} s "
          f"(the wall time on an otherwise idle machine); baseline projected from one campaign; "
          f"exit codes {b_rc}/{t_rc}{'' if budget == TARGET_EVALS else f'; tune figures scaled x{scale:g} from {budget}'}")
    print("the study's result (`hil tune` output):")
    print("\n".join("  " + line for line in summary.splitlines() if "gains:" not in line))
    print(f"(machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; other work on it skews the "
          f"wall figures, less the CPU ones)")
