"""``system.taskDump``: the firmware's task dump (crazyflie-firmware src/modules/src/sysload.c), for the emulator.

A non-zero write makes the firmware print, on the console, "Task dump", a header "Load\\tStack left\\tName"
and per FreeRTOS task its share of the CPU time spent in tasks since the previous dump (%) and its
stack's unused bytes at peak; then it clears the flag. The emulator has no FreeRTOS tasks: it dumps
its own process's threads (Linux /proc/self/task: user + system CPU time; the Python thread's name) in
the same layout, the share of the process's thread CPU time since the previous dump. A Python thread has no fixed
stack to measure, so that column says "-". Where /proc is absent the dump says so.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

TASK_DIR = Path("/proc/self/task")


def _threads() -> dict[int, tuple[str, int]]:
    """Return thread id -> (name, user + system CPU clock ticks) of this process's threads."""
    out = {}
    for d in TASK_DIR.iterdir():
        try:
            stat = (d / "stat").read_text()
        except OSError:  # the thread ended between the listing and the read
            continue
        name = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        out[int(d.name)] = (name, int(fields[11]) + int(fields[12]))  # utime, stime (proc(5) fields 14, 15)
    return out


@dataclass
class TaskDump:
    """The trigger flag and the CPU times seen at the previous dump."""

    trigger: int = 0  # system.taskDump
    _previous: dict[int, int] = field(default_factory=dict)

    def poll(self) -> list[str]:
        """The firmware's 1 s timer: dump if triggered and clear the flag; return the console lines."""
        if not self.trigger:
            return []
        self.trigger = 0
        if not TASK_DIR.is_dir():
            return ["SYSLOAD: emulator: no per-thread CPU accounting on this system (no /proc)"]
        now = _threads()
        delta = {tid: ticks - self._previous.get(tid, 0) for tid, (_, ticks) in now.items()}
        total = sum(delta.values())
        self._previous = {tid: ticks for tid, (_, ticks) in now.items()}
        lines = ["SYSLOAD: Task dump", "SYSLOAD: Load\tStack left\tName"]
        named = {t.native_id: t.name for t in threading.enumerate()}  # Python's names (the OS's say "python")
        for tid, (name, _) in sorted(now.items()):
            name = named.get(tid, name)
            load = 100.0 * delta[tid] / total if total else 0.0
            lines.append(f"SYSLOAD: {load:.2f} \t- \t{name} (thread {tid})")
        return lines
